"""Files of a run: the time series (CSV or Parquet), summary.json and report.html.

The writers write into the folder they are given (created if needed). The commands
write into a fresh folder from `sim.outdir.output_folder` and call `check_writers`
first, so that a missing optional package is reported before any work."""

from __future__ import annotations

import importlib
import json
import math
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError
from sprayarm.runtime.figures import M3S_TO_LPM
from sprayarm.sim.report import write_report
from sprayarm.sim.run import RunResult

if TYPE_CHECKING:
    from sprayarm.sim.area_run import AreaRun
    from sprayarm.sim.layer_files import MeasuredLayer

AREA_TIMESERIES_EVERY = 10  # an area run's time series is written at a tenth of the control rate
FORMATS = ("csv", "parquet")  # time-series formats
#: the packages behind each kind of file, and what to install when one is missing
_NEEDS = {
    "parquet": (
        ("pyarrow", "pyarrow.parquet"),
        "Parquet time series (--format parquet) need pyarrow: pip install 'sprayarm[parquet]'",
    ),
    "report": (("plotly",), "report.html needs plotly: pip install plotly (part of the base install)"),
    "point_clouds": (
        ("laspy", "trimesh"),
        "the scans and the layer (LAS, PLY) need laspy and trimesh: pip install laspy trimesh"
        " (part of the base install)",
    ),
}


def check_writers(*, fmt: str | None = None, point_clouds: bool = False, report: bool = True) -> None:
    """Raise InputError when the files asked for cannot be written here: an unknown
    time-series format, or a package a writer needs is not installed (pyarrow for
    Parquet, laspy and trimesh for point clouds, plotly for the reports)."""
    kinds = ["report"] if report else []
    if fmt is not None:
        if fmt not in FORMATS:
            raise InputError(f"--format {fmt!r}: valid {', '.join(FORMATS)}")
        if fmt == "parquet":
            kinds.append("parquet")
    if point_clouds:
        kinds.append("point_clouds")
    for kind in kinds:
        modules, advice = _NEEDS[kind]
        for module in modules:
            try:
                importlib.import_module(module)
            except ImportError:
                raise InputError(advice) from None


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


def write_timeseries(result: RunResult, path: Path, *, fmt: str = "csv", every: int = 1) -> Path:
    """Write the time series as CSV (always available) or Parquet (needs pyarrow), every
    `every`-th control tick."""
    check_writers(fmt=fmt, report=False)
    data = {name: values[::every] for name, values in columns(result).items()}
    if fmt == "parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        target = path.with_suffix(".parquet")
        pq.write_table(pa.table(data), target)
        return target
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


def write_run(result: RunResult, out_dir: Path, *, fmt: str = "csv") -> dict[str, Path]:
    """All files of a run into out_dir (created)."""
    check_writers(fmt=fmt)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = {
        "timeseries": write_timeseries(result, out_dir / "timeseries", fmt=fmt),
        "summary": write_summary(result.summary, out_dir / "summary.json"),
        "report": write_report(result, out_dir / "report.html"),
    }
    return files


def write_area_run(area_run: AreaRun, out_dir: Path, *, fmt: str = "csv") -> dict[str, Path]:
    """All files of an area run into out_dir (created): the scan before (LAS); for a
    sprayed area also the time series, the scan after with the measured layer per point
    (LAS, PLY and CSV), and report.html with the thickness maps (measured by the scans,
    and deposited). summary.json in every case."""
    from sprayarm.io import PointCloud, write_csv, write_las, write_ply
    from sprayarm.io.thickness_map import thickness_section
    from sprayarm.sim.area_run import target_thickness
    from sprayarm.spray.layer import layer_at_points

    check_writers(fmt=fmt, point_clouds=True)
    out_dir.mkdir(parents=True, exist_ok=True)
    before = area_run.scan_before
    files = {
        "scan_before_las": write_las(
            out_dir / "scan_before.las",
            PointCloud(before.points, scan_index=before.scan_index, beam_angle_rad=before.beam_angles_rad),
        ).path
    }
    if area_run.scan_after is not None:
        raw = area_run.scan_after
        files["scan_after_las"] = write_las(
            out_dir / "scan_after.las",
            PointCloud(raw.points, scan_index=raw.scan_index, beam_angle_rad=raw.beam_angles_rad),
        ).path
    summary = area_run.summary or {}
    layer, run, after = area_run.layer, area_run.run, area_run.scan_after
    sections: tuple[str, ...] = ()
    if layer is not None and after is not None:
        target = target_thickness(area_run.scenario)
        per_point = layer_at_points(layer, area_run.grid, after.points)
        cloud = PointCloud(after.points, thickness_m=per_point, scan_index=after.scan_index)
        files["thickness_las"] = write_las(out_dir / "thickness.las", cloud).path
        files["thickness_ply"] = write_ply(out_dir / "thickness.ply", cloud).path
        files["thickness_csv"] = write_csv(out_dir / "thickness.csv", cloud).path
        zones = area_zones(area_run)
        measured, _ = thickness_section(
            layer.centres, layer.scanned_m, layer.areas_m2, target_m=target, grid_index=layer.grid_index,
            zones=zones, title="Layer measured by scanning before and after", prefix="scanned",
            include_plotlyjs=False,
        )  # fmt: skip
        deposited, _ = thickness_section(
            layer.centres, layer.deposited_m, layer.areas_m2, target_m=target, grid_index=layer.grid_index,
            zones=zones, title="Layer deposited (simulation)", prefix="deposited", include_plotlyjs=False,
        )  # fmt: skip
        sections = (measured, deposited)
    if run is not None:
        files["timeseries"] = write_timeseries(
            run, out_dir / "timeseries", fmt=fmt, every=AREA_TIMESERIES_EVERY
        )
    files["summary"] = write_summary(summary, out_dir / "summary.json")
    if run is not None:
        files["report"] = write_report(
            replace(run, summary=summary), out_dir / "report.html", sections=sections
        )
    return files


def area_zones(area_run: AreaRun) -> dict[str, NDArray[np.bool_]]:
    from sprayarm.spray.layer import zones

    if area_run.layer is None:
        return {}
    return zones(area_run.layer, area_run.scenario.trajectory, area_run.grid)  # type: ignore[arg-type]


def write_layer_files(measured: MeasuredLayer, out_dir: Path) -> dict[str, Path]:
    """The files of `sprayarm layer`: summary.json, the after scan with the layer per
    point (thickness.las, .ply, .csv) and thickness.html (the zone table and the maps)."""
    from sprayarm.io import PointCloud, write_csv, write_las, write_ply, write_thickness_html
    from sprayarm.spray.layer import layer_at_points, zones

    check_writers(point_clouds=True)
    out_dir.mkdir(parents=True, exist_ok=True)
    layer = measured.layer
    points = np.asarray(measured.after_cloud.points)
    cloud = PointCloud(points, thickness_m=layer_at_points(layer, measured.grid, points))
    files = {
        "summary": write_summary(measured.summary, out_dir / "summary.json"),
        "thickness_las": write_las(
            out_dir / "thickness.las", cloud, crs_wkt=measured.after_cloud.crs_wkt
        ).path,
        "thickness_ply": write_ply(out_dir / "thickness.ply", cloud).path,
        "thickness_csv": write_csv(out_dir / "thickness.csv", cloud).path,
    }
    target = measured.summary["target_thickness_mm"] / 1e3
    write_thickness_html(
        out_dir / "thickness.html", layer.centres, layer.scanned_m, layer.areas_m2, target_m=target,
        grid_index=layer.grid_index, zones=zones(layer, measured.area, measured.grid),
    )  # fmt: skip
    files["thickness_html"] = out_dir / "thickness.html"
    return files
