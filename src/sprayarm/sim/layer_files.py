"""The layer between two scan files (`sprayarm layer`): read the point clouds (LAS, PLY,
CSV), fit both on one grid and measure the layer (spray.layer). The summary's "warnings"
lists what makes the result doubtful (spray.layer.layer_warnings: a mostly negative layer,
scans that hardly overlap; and two LAS files that declare different coordinate systems);
printing them is the caller's part."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError
from sprayarm.spray.layer import Area, Layer, LayerFigures, layer_figures, layer_warnings, measure_layer
from sprayarm.tunnel.wall_model import WallGrid, WallModel, fit_wall

FloatArray = NDArray[np.float64]

POINT_CLOUD_SUFFIXES = (".las", ".ply", ".csv")


def read_points(path: str | Path) -> tuple[Any, FloatArray]:
    """A point cloud file (LAS, PLY or CSV, by its suffix) and its measured points (M, 3):
    the rows with finite coordinates that the scanner marked valid (when it did)."""
    from sprayarm.io import read_csv, read_las, read_ply

    file = Path(path)
    readers = {".las": read_las, ".ply": read_ply, ".csv": read_csv}
    reader = readers.get(file.suffix.lower())
    if reader is None:
        raise InputError(
            f"{file}: suffix {file.suffix!r}; valid point cloud files: {', '.join(POINT_CLOUD_SUFFIXES)}"
        )
    cloud = reader(file)
    keep = cloud.finite if cloud.valid is None else cloud.finite & cloud.valid
    return cloud, np.asarray(cloud.points[keep])


@dataclass(frozen=True, eq=False)
class MeasuredLayer:
    """The layer from two scan files: the fits, the layer, the after cloud, the figures."""

    area: Area
    grid: WallGrid
    before: WallModel
    after: WallModel
    layer: Layer
    after_cloud: Any
    figures: LayerFigures
    summary: dict[str, Any]  # summary.json: the files, the warnings and figures.as_dict()


def measure_files(
    before_path: str | Path,
    after_path: str | Path,
    area: Area,
    grid: WallGrid,
    *,
    target_m: float,
) -> MeasuredLayer:
    """Fit both scans on `grid` and measure the layer over the selected area (module
    docstring). Corrupt, truncated or wrong-unit files raise InputError naming the file;
    a scan that measured none of the area raises InputError."""
    if not (math.isfinite(target_m) and target_m > 0.0):
        raise InputError(f"target_m: {target_m!r}; the nominal layer must be > 0 [m]")
    before_cloud, points_before = read_points(before_path)
    after_cloud, points_after = read_points(after_path)
    before = fit_wall(points_before, grid)
    after = fit_wall(points_after, grid)
    empty = np.zeros(grid.station_cells * grid.angle_cells, dtype=np.bool_)
    layer = measure_layer(before, after, area) if before.coverage.any() else None
    selected = layer.selected if layer is not None else empty
    for name, model, path in (("before", before, before_path), ("after", after, after_path)):
        if not model.coverage.ravel()[selected].any():
            raise InputError(
                f"{path}: the scan {name} has no points in the selected area, stations"
                f" {area.station_from_m:g}..{area.station_to_m:g} m,"
                f" angles {math.degrees(area.from_rad):.3g}..{math.degrees(area.to_rad):.3g} deg about the"
                f" axis (y {grid.centre_y_m:g} m, z {grid.centre_z_m:g} m)"
            )
    if layer is None:  # pragma: no cover - the check above raised for an empty before scan
        raise InputError(f"{before_path}: the scan before has no points in the selected area")
    warnings = layer_warnings(layer)
    systems = (before_cloud.crs_wkt, after_cloud.crs_wkt)
    if None not in systems and systems[0] != systems[1]:
        warnings.append(
            "the scans before and after declare different coordinate systems (their LAS WKT records"
            " differ); the layer is only right if both hold the same coordinates"
        )
    figures = layer_figures(layer, area, grid, target_m)
    summary = {
        "selected_area": {
            "station_from_m": area.station_from_m,
            "station_to_m": area.station_to_m,
            "from_rad": area.from_rad,
            "to_rad": area.to_rad,
        },
        "target_thickness_mm": target_m * 1e3,
        "before": {
            "file": str(before_path),
            "points": len(points_before),
            "coverage": before.covered_fraction,
        },
        "after": {"file": str(after_path), "points": len(points_after), "coverage": after.covered_fraction},
        **figures.as_dict(),
        "warnings": warnings,
    }
    return MeasuredLayer(area, grid, before, after, layer, after_cloud, figures, summary)
