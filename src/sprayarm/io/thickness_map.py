"""Colour maps of the layer thickness for the report: the unrolled wall and a 3D view.

Thickness is shown in mm on a diverging scale centred on the target (red: under-sprayed,
blue: over-sprayed). Cells without data (NaN) stay NaN in the figure data and are drawn
grey in a trace of their own named "no data": never as 0 mm, never as full thickness.
"""

from __future__ import annotations

import html
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm import _validate
from sprayarm.errors import InputError
from sprayarm.spray.thickness import ZoneStats, zone_statistics

FloatArray = NDArray[np.float64]

#: Diverging colour scale: red below the target, white at it, blue above.
COLOR_SCALE = "RdBu"
NO_DATA_COLOR = "rgb(160,160,160)"
NO_DATA_LABEL = "no data"


def _inputs(centres: Any, thickness_m: Any, target_m: float) -> tuple[FloatArray, FloatArray]:
    points = _validate.matrix_rows("centres", centres, 3)
    thickness = np.asarray(thickness_m, dtype=float)
    if thickness.shape != (len(points),):
        raise InputError(f"thickness_m: shape {thickness.shape}; expected ({len(points)},), one per cell")
    if np.isinf(thickness).any():
        raise InputError(
            f"thickness_m: entries {np.flatnonzero(np.isinf(thickness))[:10].tolist()} are infinite"
        )
    if not (0.0 < target_m < math.inf):
        raise InputError(f"target_m: {target_m!r} must be a finite layer > 0 [m]")
    return points, thickness * 1000.0


def color_range_mm(thickness_mm: FloatArray, target_mm: float) -> tuple[float, float]:
    """(low, high) [mm] symmetric about the target, covering every value with data (at
    least +-1 mm), so that the target sits in the middle of the scale."""
    known = thickness_mm[~np.isnan(thickness_mm)]
    half = max(float(np.abs(known - target_mm).max()) if known.size else 0.0, 1.0)
    return target_mm - half, target_mm + half


def _unrolled_axes(points: FloatArray, index: NDArray[np.int64]) -> tuple[FloatArray, FloatArray]:
    """Station [m] per station index (mean x) and arc length [m] per arc index (the
    cumulative distance between the mean (y, z) of neighbouring arc columns)."""
    stations, arcs = int(index[:, 0].max()) + 1, int(index[:, 1].max()) + 1
    total = np.bincount(index[:, 0], weights=points[:, 0], minlength=stations)
    x = total / np.maximum(np.bincount(index[:, 0], minlength=stations), 1)
    counts = np.maximum(np.bincount(index[:, 1], minlength=arcs), 1)
    yz = np.column_stack(
        [np.bincount(index[:, 1], weights=points[:, k], minlength=arcs) / counts for k in (1, 2)]
    )  # (arcs, 2)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(yz, axis=0), axis=1))])
    return np.asarray(x, dtype=np.float64), np.asarray(arc, dtype=np.float64)


def unrolled_figure(centres: Any, thickness_m: Any, *, target_m: float, grid_index: Any = None) -> Any:
    """The unrolled wall: station along x [m], arc length along the profile as y [m].

    centres: Shape (M, 3) cell centres in O [m]. thickness_m: Shape (M,) [m], NaN = no data.
    grid_index: Shape (M, 2) (station index, arc index) as WallCells.grid_index; with it a
    heatmap, without it a scatter of (x, arc length about the tunnel axis through the mean
    (y, z) of the cells).
    Returns a plotly Figure: trace 0 the thickness [mm], trace 1 the "no data" cells.
    """
    import plotly.graph_objects as go

    points, thickness_mm = _inputs(centres, thickness_m, target_m)
    target_mm = target_m * 1000.0
    low, high = color_range_mm(thickness_mm, target_mm)
    colors = {"colorscale": COLOR_SCALE, "zmin": low, "zmax": high, "zmid": target_mm}
    bar = {"title": {"text": "thickness [mm]"}}
    missing = np.isnan(thickness_mm)
    figure = go.Figure()
    if grid_index is not None:
        index = np.asarray(grid_index)
        if index.shape != (len(points), 2) or index.dtype.kind not in "iu" or (index < 0).any():
            raise InputError(
                f"grid_index: shape {index.shape}, dtype {index.dtype}; expected (M, 2) indices >= 0"
            )
        index = index.astype(np.int64)
        x, arc = _unrolled_axes(points, index)
        grid = np.full((len(arc), len(x)), np.nan)  # (arcs, stations): rows are y
        grid[index[:, 1], index[:, 0]] = thickness_mm
        gap = np.full_like(grid, np.nan)
        gap[index[missing, 1], index[missing, 0]] = 0.0
        figure.add_trace(
            go.Heatmap(x=x, y=arc, z=grid, colorbar=bar, name="thickness [mm]", **colors,
                       hovertemplate="station %{x:.2f} m<br>arc %{y:.2f} m<br>%{z:.1f} mm<extra></extra>")
        )  # fmt: skip
        figure.add_trace(
            go.Heatmap(x=x, y=arc, z=gap, colorscale=[[0, NO_DATA_COLOR], [1, NO_DATA_COLOR]],
                       showscale=False, name=NO_DATA_LABEL, showlegend=True,
                       hovertemplate="station %{x:.2f} m<br>arc %{y:.2f} m<br>" + NO_DATA_LABEL
                       + "<extra></extra>")
        )  # fmt: skip
    else:
        middle = points[:, 1:].mean(axis=0)
        offset = points[:, 1:] - middle
        radius = float(np.median(np.linalg.norm(offset, axis=1)))
        arc = np.unwrap(np.arctan2(offset[:, 1], offset[:, 0])) * radius
        figure.add_trace(
            go.Scatter(x=points[:, 0], y=arc, mode="markers", name="thickness [mm]",
                       marker={"color": thickness_mm, "colorscale": COLOR_SCALE, "cmin": low,
                               "cmax": high, "cmid": target_mm, "colorbar": bar})
        )  # fmt: skip
        figure.add_trace(
            go.Scatter(x=points[missing, 0], y=arc[missing], mode="markers", name=NO_DATA_LABEL,
                       marker={"color": NO_DATA_COLOR})
        )  # fmt: skip
    figure.update_layout(
        title=f"Layer thickness, unrolled wall (target {target_mm:.0f} mm)",
        xaxis_title="station x [m]",
        yaxis_title="arc length along the profile [m]",
        legend={"orientation": "h"},
    )
    return figure


def wall_figure_3d(centres: Any, thickness_m: Any, *, target_m: float) -> Any:
    """A 3D scatter of the cell centres coloured by thickness [mm]: trace 0 the cells with
    data, trace 1 the "no data" cells in grey."""
    import plotly.graph_objects as go

    points, thickness_mm = _inputs(centres, thickness_m, target_m)
    target_mm = target_m * 1000.0
    low, high = color_range_mm(thickness_mm, target_mm)
    missing = np.isnan(thickness_mm)
    have = ~missing
    figure = go.Figure()
    figure.add_trace(
        go.Scatter3d(x=points[have, 0], y=points[have, 1], z=points[have, 2], mode="markers",
                     name="thickness [mm]", text=[f"{value:.1f} mm" for value in thickness_mm[have]],
                     marker={"size": 3, "color": thickness_mm[have], "colorscale": COLOR_SCALE,
                             "cmin": low, "cmax": high, "cmid": target_mm,
                             "colorbar": {"title": {"text": "thickness [mm]"}}})
    )  # fmt: skip
    figure.add_trace(
        go.Scatter3d(x=points[missing, 0], y=points[missing, 1], z=points[missing, 2], mode="markers",
                     name=NO_DATA_LABEL, text=[NO_DATA_LABEL] * int(missing.sum()),
                     marker={"size": 3, "color": NO_DATA_COLOR})
    )  # fmt: skip
    figure.update_layout(
        title=f"Layer thickness in frame O (target {target_mm:.0f} mm)",
        scene={"xaxis_title": "x [m]", "yaxis_title": "y [m]", "zaxis_title": "z [m]", "aspectmode": "data"},
    )
    return figure


def _millimetres(value: float) -> str:
    return "-" if math.isnan(value) else f"{value * 1000.0:.1f}"


def statistics_table(stats: Mapping[str, ZoneStats]) -> str:
    """An HTML table of the zone statistics (thicknesses in mm, areas in m^2)."""
    head = (
        "<tr><th>zone</th><th>target [mm]</th><th>mean [mm]</th><th>min [mm]</th><th>p10 [mm]</th>"
        "<th>within</th><th>under [m^2]</th><th>over [m^2]</th><th>area [m^2]</th>"
        "<th>no data [m^2]</th></tr>"
    )
    rows = []
    for name, zone in stats.items():
        within = "-" if math.isnan(zone.within_share) else f"{100.0 * zone.within_share:.0f} %"
        cells = [
            html.escape(name), _millimetres(zone.target_m), _millimetres(zone.mean_m),
            _millimetres(zone.min_m), _millimetres(zone.p10_m), within, f"{zone.under_area_m2:.2f}",
            f"{zone.over_area_m2:.2f}", f"{zone.area_m2:.2f}", f"{zone.no_data_area_m2:.2f}",
        ]  # fmt: skip
        rows.append("<tr>" + "".join(f"<td>{cell}</td>" for cell in cells) + "</tr>")
    return '<table class="zone-statistics" border="1">' + head + "".join(rows) + "</table>"


def thickness_section(
    centres: Any,
    thickness_m: Any,
    areas_m2: Any,
    *,
    target_m: float,
    grid_index: Any = None,
    zones: Mapping[str, Any] | None = None,
    tolerance: float = 0.15,
    title: str = "Layer thickness",
    prefix: str = "thickness",
    include_plotlyjs: bool = True,
) -> tuple[str, dict[str, ZoneStats]]:
    """An HTML fragment: a heading, the zone statistics table, the unrolled map and the
    3D view (div ids `<prefix>-unrolled` and `<prefix>-3d`), and the statistics per zone.
    zones: name -> mask (M,) or cell indices (default: one zone "wall" of all cells).
    include_plotlyjs: embed plotly.js (once per page)."""
    stats = {
        name: zone_statistics(thickness_m, areas_m2, target_m=target_m, zone=zone, tolerance=tolerance)
        for name, zone in (zones or {"wall": None}).items()
    }
    unrolled = unrolled_figure(centres, thickness_m, target_m=target_m, grid_index=grid_index)
    view = wall_figure_3d(centres, thickness_m, target_m=target_m)
    body = (
        f"<h2>{html.escape(title)} (target {target_m * 1000.0:.0f} mm)</h2>"
        + statistics_table(stats)
        + unrolled.to_html(full_html=False, include_plotlyjs=include_plotlyjs, div_id=f"{prefix}-unrolled")
        + view.to_html(full_html=False, include_plotlyjs=False, div_id=f"{prefix}-3d")
    )
    return body, stats


def write_thickness_html(
    path: str | os.PathLike[str],
    centres: Any,
    thickness_m: Any,
    areas_m2: Any,
    *,
    target_m: float,
    grid_index: Any = None,
    zones: Mapping[str, Any] | None = None,
    tolerance: float = 0.15,
) -> dict[str, ZoneStats]:
    """Write one self-contained HTML page: the zone statistics table, the unrolled map and
    the 3D view. zones: name -> mask (M,) or cell indices (default: one zone "wall" of all
    cells). Returns the statistics per zone."""
    body, stats = thickness_section(
        centres, thickness_m, areas_m2, target_m=target_m, grid_index=grid_index, zones=zones,
        tolerance=tolerance,
    )  # fmt: skip
    page = (
        '<!DOCTYPE html><html><head><meta charset="utf-8"><title>Layer thickness</title></head>'
        f"<body>{body}</body></html>"
    )
    Path(path).write_text(page, encoding="utf-8")
    return stats
