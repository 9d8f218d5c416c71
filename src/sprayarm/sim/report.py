"""report.html of a run: the closed-loop traces, one quantity per row with its own axis
and unit (joint angles, extensions, flows against the pump limit, position error, jet
angle error, oil used, path speed factor, what limits the speed), then the sections an
area run adds."""

from __future__ import annotations

import html
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sprayarm.io.thickness_map import ZONE_TABLE_CSS
from sprayarm.robot.model import load_robot
from sprayarm.runtime.figures import M3S_TO_LPM
from sprayarm.sim.run import RunResult

REPORT_POINTS = 4000  # samples per trace in report.html
LIMIT_POINTS = 2 * REPORT_POINTS  # at most this many steps of the limiting joint, else sampled as the rest
SPEED_FACTOR_RANGE = (0.0, 1.05)  # the path speed factor lies in [0, 1]


class Row(NamedTuple):
    """One subplot row of the report: its title (with the unit), the y axis title and
    its relative height."""

    title: str
    axis: str
    height: float


def limit_changes(limited_by: NDArray[np.float64]) -> NDArray[np.int64]:
    """The ticks where `limited_by` (T,) takes a new value, and the last tick: drawn as
    steps they show every change however short (a stride would drop them)."""
    if len(limited_by) == 0:
        return np.zeros(0, dtype=np.int64)
    changes = np.flatnonzero(np.diff(limited_by) != 0) + 1
    return np.unique(np.concatenate([[0], changes, [len(limited_by) - 1]])).astype(np.int64)


def _rows(prismatic: NDArray[np.bool_] | None) -> list[tuple[str, Row]]:
    """The rows of the report, by key. prismatic: Shape (n,), the kind of each joint (a
    row for the angles, one for the extensions, where the robot has them); None when the
    kinds are unknown: one row of the joint values as they are."""
    if prismatic is None:
        rows = [("joints", Row("joint positions [rad; m for prismatic joints]", "q [rad, m]", 1.2))]
    else:
        rows = [("revolute", Row("revolute joints [deg]", "angle [deg]", 1.2))] if (~prismatic).any() else []
        if prismatic.any():
            rows.append(("prismatic", Row("prismatic joints [m]", "extension [m]", 0.8)))
    return [
        *rows,
        ("flows", Row("oil flows against the pump limit [L/min]", "flow [L/min]", 1.2)),
        ("position", Row("nozzle position error [mm]", "error [mm]", 0.8)),
        ("angle", Row("jet angle error [deg]", "error [deg]", 0.8)),
        ("oil", Row("oil used [L]", "oil [L]", 0.8)),
        ("speed", Row("path speed factor (1: nominal speed) [-]", "factor [-]", 0.6)),
        ("limit", Row("what limits the nozzle speed (joint, pump or none)", "limited by", 1.0)),
    ]


def _joint_kinds(result: RunResult) -> NDArray[np.bool_] | None:
    """True for the prismatic joints of the scenario's robot; None when the run's joints
    are not that robot's (a run given another robot)."""
    robot = load_robot(result.scenario.robot)
    if robot.joint_names != result.joint_names:
        return None
    return np.asarray(robot.prismatic, dtype=np.bool_)


def run_figure(result: RunResult) -> Any:
    """The plotly figure of the run's traces, one row per quantity (see the module)."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    prismatic = _joint_kinds(result)
    rows = _rows(prismatic)
    row_of = {key: number for number, (key, _) in enumerate(rows, start=1)}
    figure = make_subplots(
        rows=len(rows),
        cols=1,
        shared_xaxes=True,
        vertical_spacing=0.03,
        row_heights=[row.height for _, row in rows],
        subplot_titles=[row.title for _, row in rows],
    )
    step = max(1, len(result.time_s) // REPORT_POINTS)
    t = result.time_s[::step]

    def add(key: str, y: Any, name: str, **options: Any) -> None:
        figure.add_trace(go.Scatter(x=options.pop("x", t), y=y, name=name, **options), row=row_of[key], col=1)

    for i, name in enumerate(result.joint_names):
        if prismatic is None:
            add("joints", result.q[::step, i], name, legendgroup="q")
        elif prismatic[i]:
            add("prismatic", result.q[::step, i], f"{name} [m]", legendgroup="q")
        else:
            add("revolute", np.degrees(result.q[::step, i]), f"{name} [deg]", legendgroup="q")
    flows = np.abs(result.flows_m3s[::step]) * M3S_TO_LPM
    for i, name in enumerate(result.joint_names):
        add("flows", flows[:, i], f"flow {name}", stackgroup="flow", legendgroup="flow")
    limit = np.full(len(t), result.pump_limit_m3s * M3S_TO_LPM)
    add("flows", limit, "pump limit", line={"dash": "dash", "color": "black"})
    add("position", result.position_error_m[::step] * 1e3, "position error [mm]")
    add("angle", np.degrees(result.angle_error_rad[::step]), "angle error [deg]")
    dt = float(result.time_s[1] - result.time_s[0]) if len(result.time_s) > 1 else 0.0
    oil = np.cumsum(np.abs(result.flows_m3s).sum(axis=1)) * dt * 1000.0
    add("oil", oil[::step], "oil used [L]")
    add("speed", (result.sigma * result.mu)[::step], "path speed factor")
    changes, name = limit_changes(result.limited_by), "limited by"
    if len(changes) > LIMIT_POINTS:
        changes, name = np.arange(0, len(result.time_s), step), "limited by (sampled)"
    add("limit", result.limited_by[changes], name, x=result.time_s[changes], line={"shape": "hv"})

    for key, row in rows:
        figure.update_yaxes(title_text=row.axis, row=row_of[key], col=1)
    figure.update_yaxes(range=list(SPEED_FACTOR_RANGE), row=row_of["speed"], col=1)
    count = len(result.joint_names)
    figure.update_yaxes(
        tickvals=list(range(-1, count + 1)),
        ticktext=["none", *result.joint_names, "pump"],
        range=[-1.5, count + 0.5],
        row=row_of["limit"],
        col=1,
    )
    figure.update_xaxes(title_text="time [s]", row=len(rows), col=1)
    title = result.scenario.name
    if result.figures is not None:
        s = result.figures
        title += (
            f": {s.method}, max error {s.tracking_error_max_m * 1e3:.2f} mm,"
            f" oil {s.oil_l:.1f} L, peak pump demand {s.peak_pump_demand_lpm:.0f} L/min"
        )
    figure.update_layout(height=int(260 * sum(row.height for _, row in rows)), title=title)
    return figure


def write_report(result: RunResult, path: Path, *, sections: tuple[str, ...] = ()) -> Path:
    """report.html: the run's traces (run_figure, div id "run"); then the HTML `sections`
    (fragments that use the page's plotly.js, their zone tables styled by the page)."""
    figure = run_figure(result)
    body = figure.to_html(full_html=False, include_plotlyjs=True, div_id="run") + "".join(sections)
    title = html.escape(result.scenario.name)
    path.write_text(
        f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>{title}</title>{ZONE_TABLE_CSS}</head>'
        f"<body>{body}</body></html>",
        encoding="utf-8",
    )
    return path
