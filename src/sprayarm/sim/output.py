"""Files of a run: the time series (CSV or Parquet), summary.json and report.html."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm.sim.run import M3S_TO_LPM, RunResult

REPORT_POINTS = 4000  # samples per trace in report.html


def columns(result: RunResult) -> dict[str, NDArray[np.float64]]:
    """The time series as named columns, units in the names."""
    out: dict[str, NDArray[np.float64]] = {
        "time_s": result.time_s,
        "path_s": result.path_s,
        "sigma": result.sigma,
        "mu": result.mu,
        "limited_by": result.limited_by,
        "pump_demand_lpm": result.pump_demand_m3s * M3S_TO_LPM,
        "supply_factor": result.supply_factor,
        "position_error_m": result.position_error_m,
        "angle_error_rad": result.angle_error_rad,
        "solver_failed": result.solver_failed,
    }
    for i, name in enumerate(result.joint_names):
        out[f"q_{name}"] = result.q[:, i]
    for i, name in enumerate(result.joint_names):
        out[f"q_set_{name}"] = result.q_set[:, i]
    for i, name in enumerate(result.joint_names):
        out[f"flow_{name}_lpm"] = result.flows_m3s[:, i] * M3S_TO_LPM
    for r, name in enumerate(("x_m", "y_m", "z_m", "alpha_rad", "beta_rad")):
        out[name] = result.x[:, r]
    for r, name in enumerate(("x_ref_m", "y_ref_m", "z_ref_m", "alpha_ref_rad", "beta_ref_rad")):
        out[name] = result.x_ref[:, r]
    return out


def write_timeseries(result: RunResult, path: Path, *, fmt: str = "csv") -> Path:
    """Write the time series as CSV (always available) or Parquet (needs pyarrow)."""
    data = columns(result)
    if fmt == "parquet":
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError as err:
            raise RuntimeError("Parquet output needs pyarrow: pip install 'sprayarm[parquet]'") from err
        target = path.with_suffix(".parquet")
        pq.write_table(pa.table(data), target)
        return target
    if fmt != "csv":
        raise ValueError(f"format {fmt!r}; valid: 'csv', 'parquet'")
    target = path.with_suffix(".csv")
    table = np.column_stack(list(data.values()))
    np.savetxt(target, table, delimiter=",", header=",".join(data), comments="", fmt="%.9g")
    return target


def _finite(value: Any) -> Any:
    """JSON cannot hold NaN or inf: they become null."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, (np.floating, np.integer)):
        return _finite(value.item())
    if isinstance(value, Path):
        return str(value)
    return value


def write_summary(summary: dict[str, Any], path: Path) -> Path:
    """summary.json, strict JSON (no NaN)."""
    path.write_text(json.dumps(_finite(summary), indent=2, allow_nan=False) + "\n", encoding="utf-8")
    return path


def write_report(result: RunResult, path: Path) -> Path:
    """report.html: joints, flows against the pump limit, tracking error, oil."""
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
    figure.write_html(path, include_plotlyjs=True, full_html=True)
    return path


def write_run(result: RunResult, out_dir: Path, *, fmt: str = "csv") -> dict[str, Path]:
    """All files of a run into out_dir (created)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    files = {
        "timeseries": write_timeseries(result, out_dir / "timeseries", fmt=fmt),
        "summary": write_summary(result.summary, out_dir / "summary.json"),
        "report": write_report(result, out_dir / "report.html"),
    }
    return files
