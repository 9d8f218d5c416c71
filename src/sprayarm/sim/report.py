"""report.html of a run: the closed-loop traces (joints, flows against the pump limit,
tracking error, oil and path speed), then the sections an area run adds."""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np

from sprayarm.sim.run import M3S_TO_LPM, RunResult

REPORT_POINTS = 4000  # samples per trace in report.html


def write_report(result: RunResult, path: Path, *, sections: tuple[str, ...] = ()) -> Path:
    """report.html: joints, flows against the pump limit, tracking error, oil; then the
    HTML `sections` (fragments that use the page's plotly.js)."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    step = max(1, len(result.time_s) // REPORT_POINTS)
    t = result.time_s[::step]
    figure = make_subplots(
        rows=4,
        cols=1,
        shared_xaxes=True,
        vertical_spacing=0.05,
        subplot_titles=(
            "joint positions [rad, m]",
            "oil flows against the pump limit [L/min]",
            "tracking error [mm] and jet angle error [deg]",
            "oil used [L] and path speed factor",
        ),
    )
    for i, name in enumerate(result.joint_names):
        figure.add_trace(go.Scatter(x=t, y=result.q[::step, i], name=name, legendgroup="q"), row=1, col=1)
    flows = np.abs(result.flows_m3s[::step]) * M3S_TO_LPM
    for i, name in enumerate(result.joint_names):
        figure.add_trace(
            go.Scatter(x=t, y=flows[:, i], name=f"flow {name}", stackgroup="flow", legendgroup="flow"),
            row=2,
            col=1,
        )
    limit = np.full(len(t), result.pump_limit_m3s * M3S_TO_LPM)
    figure.add_trace(
        go.Scatter(x=t, y=limit, name="pump limit", line={"dash": "dash", "color": "black"}), row=2, col=1
    )
    figure.add_trace(
        go.Scatter(x=t, y=result.position_error_m[::step] * 1e3, name="position error [mm]"), row=3, col=1
    )
    figure.add_trace(
        go.Scatter(x=t, y=np.degrees(result.angle_error_rad[::step]), name="angle error [deg]"), row=3, col=1
    )
    dt = float(result.time_s[1] - result.time_s[0]) if len(result.time_s) > 1 else 0.0
    oil = np.cumsum(np.abs(result.flows_m3s).sum(axis=1)) * dt * 1000.0
    figure.add_trace(go.Scatter(x=t, y=oil[::step], name="oil used [L]"), row=4, col=1)
    figure.add_trace(
        go.Scatter(x=t, y=(result.sigma * result.mu)[::step], name="path speed factor"), row=4, col=1
    )
    figure.update_xaxes(title_text="time [s]", row=4, col=1)
    summary = result.summary
    figure.update_layout(
        height=1400,
        title=(
            f"{result.scenario.name}: {summary['method']},"
            f" max error {summary['tracking_error_max_m'] * 1e3:.2f} mm,"
            f" oil {summary['oil_l']:.1f} L, peak pump demand {summary['peak_pump_demand_lpm']:.0f} L/min"
        ),
    )
    body = figure.to_html(full_html=False, include_plotlyjs=True, div_id="run") + "".join(sections)
    title = html.escape(result.scenario.name)
    path.write_text(
        f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>{title}</title></head>'
        f"<body>{body}</body></html>",
        encoding="utf-8",
    )
    return path
