"""Colour maps of the layer thickness for the report: the unrolled wall and a 3D view.

Thickness is shown in mm on one colour scale per target (`thickness_color_scale`): fixed
from 0 to twice the target, red below the tolerance band, blue above it, the band itself
one flat light colour with sharp edges. The same scale colours the area run's report.html
and `sprayarm layer`'s thickness.html.
Cells without data (NaN) stay NaN in the figure data and are drawn grey in a trace of their
own named "no data": never as 0 mm, never as full thickness. Cells outside the selected
area (the margin around it) are drawn light grey in a trace "outside the selected area",
the selected cells are outlined, and the zone table counts selected cells only.
"""

from __future__ import annotations

import html
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm import _validate
from sprayarm.errors import InputError
from sprayarm.spray.thickness import ZoneStats, zone_statistics

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

NO_DATA_COLOR = "rgb(160,160,160)"
NO_DATA_LABEL = "no data"
MARGIN_COLOR = "rgb(215,215,215)"
MARGIN_LABEL = "outside the selected area"
OUTLINE_LABEL = "selected area"
OUTLINE_COLOR = "rgb(0,0,0)"
BAND_COLOR = "rgb(247,247,247)"

#: The style of the zone tables; pages holding `statistics_table` put it in their head.
ZONE_TABLE_CSS = (
    "<style>"
    "table.zone-statistics{border-collapse:collapse;margin:0.5em 0 1em;font:13px sans-serif}"
    "table.zone-statistics th,table.zone-statistics td{border:1px solid #999;padding:3px 8px}"
    "table.zone-statistics th{background:#e8e8e8;text-align:center}"
    "table.zone-statistics td{text-align:right;font-variant-numeric:tabular-nums}"
    "table.zone-statistics td.zone{text-align:left}"
    "</style>"
)


@dataclass(frozen=True)
class ThicknessScale:
    """The colour scale of the layer thickness for one target [mm].

    colorscale: plotly stops (position in [0, 1], colour) over [low_mm, high_mm]; values
    beyond the range take the end colours. tick_values_mm / tick_labels: the colour bar's
    ticks (0, the band edges, the target, twice the target).
    """

    target_mm: float
    tolerance: float
    low_mm: float
    high_mm: float
    colorscale: tuple[tuple[float, str], ...]
    tick_values_mm: tuple[float, ...]
    tick_labels: tuple[str, ...]

    def colorbar(self) -> dict[str, Any]:
        return {
            "title": {"text": "thickness [mm]"},
            "tickvals": list(self.tick_values_mm),
            "ticktext": list(self.tick_labels),
        }

    def heatmap(self) -> dict[str, Any]:
        """Keyword arguments of a plotly Heatmap."""
        return {
            "colorscale": [list(stop) for stop in self.colorscale],
            "zmin": self.low_mm,
            "zmax": self.high_mm,
            "colorbar": self.colorbar(),
        }

    def marker(self) -> dict[str, Any]:
        """Entries of a plotly marker (Scatter, Scatter3d); the caller adds `color`."""
        return {
            "colorscale": [list(stop) for stop in self.colorscale],
            "cmin": self.low_mm,
            "cmax": self.high_mm,
            "colorbar": self.colorbar(),
        }


def thickness_color_scale(target_m: float, *, tolerance: float = 0.15) -> ThicknessScale:
    """The one colour scale of a layer with target `target_m` [m]: from 0 to 2 target [mm],
    the target in the middle; red (dark at 0) up to (1 - tolerance) target, the band
    |h - target| <= tolerance target one flat light colour, blue above (dark at 2 target)."""
    if not (0.0 < target_m < math.inf):
        raise InputError(f"target_m: {target_m!r} must be a finite layer > 0 [m]")
    if not (0.0 <= tolerance < 1.0):
        raise InputError(f"tolerance: {tolerance!r} must be a fraction in [0, 1)")
    target_mm = target_m * 1000.0
    below, above = (1.0 - tolerance) / 2.0, (1.0 + tolerance) / 2.0  # band edges on [0, 1]
    stops = (
        (0.0, "rgb(103,0,31)"),
        (below / 2.0, "rgb(214,96,77)"),
        (below, "rgb(244,165,130)"),
        (below, BAND_COLOR),
        (above, BAND_COLOR),
        (above, "rgb(146,197,222)"),
        ((above + 1.0) / 2.0, "rgb(67,147,195)"),
        (1.0, "rgb(5,48,97)"),
    )
    percent = f"{100.0 * tolerance:g} %"
    return ThicknessScale(
        target_mm=target_mm,
        tolerance=tolerance,
        low_mm=0.0,
        high_mm=2.0 * target_mm,
        colorscale=stops,
        tick_values_mm=(0.0, (1.0 - tolerance) * target_mm, target_mm, (1.0 + tolerance) * target_mm,
                        2.0 * target_mm),
        tick_labels=("0", f"{(1.0 - tolerance) * target_mm:.0f} (-{percent})", f"{target_mm:.0f} target",
                     f"{(1.0 + tolerance) * target_mm:.0f} (+{percent})", f"{2.0 * target_mm:.0f}"),
    )  # fmt: skip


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


def _cell_mask(name: str, value: Any, count: int) -> BoolArray:
    """A selection of cells, a boolean mask (M,) or cell indices, as a mask (M,)."""
    raw = np.asarray(value)
    if raw.dtype == np.bool_ and raw.shape == (count,):
        return np.asarray(raw, dtype=np.bool_)
    if raw.dtype.kind not in "iu" or raw.ndim != 1 or (raw.size and (raw.min() < 0 or raw.max() >= count)):
        raise InputError(
            f"{name}: {raw.dtype} array of shape {raw.shape}; expected a boolean mask ({count},)"
            f" or cell indices in [0, {count})"
        )
    mask = np.zeros(count, dtype=np.bool_)
    mask[raw] = True
    return mask


def _selection(selected: Any, count: int) -> BoolArray:
    return np.ones(count, dtype=np.bool_) if selected is None else _cell_mask("selected", selected, count)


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


def _brick_edges(centres: FloatArray) -> FloatArray:
    """Edges (K + 1,) of the heatmap bricks around K centres, as plotly draws them: half-way
    between neighbours, the ends half a neighbouring step out (+-0.5 for one centre)."""
    if len(centres) == 1:
        return np.array([centres[0] - 0.5, centres[0] + 0.5])
    middle = (centres[1:] + centres[:-1]) / 2.0
    return np.concatenate([[2 * centres[0] - middle[0]], middle, [2 * centres[-1] - middle[-1]]])


def _outline_segments(
    inside: BoolArray, x_edges: FloatArray, y_edges: FloatArray
) -> tuple[list[float | None], list[float | None]]:
    """The boundary of the cells `inside` (rows y, columns x) as polyline coordinates
    (x, y), segments separated by None: every brick edge between an inside cell and an
    outside one or the grid's border, runs of collinear edges joined into one segment."""
    padded = np.pad(inside, 1)  # (rows + 2, columns + 2)
    xs: list[float | None] = []
    ys: list[float | None] = []

    def runs(flags: BoolArray) -> list[tuple[int, int]]:
        change = np.flatnonzero(np.diff(np.concatenate([[0], flags.astype(np.int8), [0]])))
        return list(zip(change[::2].tolist(), change[1::2].tolist(), strict=True))

    vertical = padded[1:-1, 1:] != padded[1:-1, :-1]  # (rows, columns + 1): edge left of column i
    for column in range(vertical.shape[1]):
        for start, stop in runs(vertical[:, column]):
            xs += [float(x_edges[column]), float(x_edges[column]), None]
            ys += [float(y_edges[start]), float(y_edges[stop]), None]
    horizontal = padded[1:, 1:-1] != padded[:-1, 1:-1]  # (rows + 1, columns): edge below row j
    for row in range(horizontal.shape[0]):
        for start, stop in runs(horizontal[row]):
            xs += [float(x_edges[start]), float(x_edges[stop]), None]
            ys += [float(y_edges[row]), float(y_edges[row]), None]
    return xs, ys


def unrolled_figure(
    centres: Any,
    thickness_m: Any,
    *,
    target_m: float,
    grid_index: Any = None,
    selected: Any = None,
    tolerance: float = 0.15,
) -> Any:
    """The unrolled wall: station along x [m], arc length along the profile as y [m].

    centres: Shape (M, 3) cell centres in O [m]. thickness_m: Shape (M,) [m], NaN = no data.
    grid_index: Shape (M, 2) (station index, arc index) as WallCells.grid_index; with it a
    heatmap, without it a scatter of (x, arc length about the tunnel axis through the mean
    (y, z) of the cells).
    selected: the cells of the selected area, mask (M,) or indices (default all); the others
    are margin. tolerance: the band drawn flat in the colour scale (fraction of the target).
    Returns a plotly Figure: trace 0 the thickness [mm] of the selected cells with data,
    trace 1 the selected cells without data, trace 2 the margin cells; with grid_index
    trace 3 the outline of the selected area.
    """
    import plotly.graph_objects as go

    points, thickness_mm = _inputs(centres, thickness_m, target_m)
    scale = thickness_color_scale(target_m, tolerance=tolerance)
    inside = _selection(selected, len(points))
    shown = np.where(inside, thickness_mm, np.nan)
    missing = inside & np.isnan(thickness_mm)
    margin = ~inside
    margin_text = np.array(
        [NO_DATA_LABEL if math.isnan(value) else f"{value:.1f} mm" for value in thickness_mm], dtype=object
    )
    figure = go.Figure()
    if grid_index is not None:
        index = np.asarray(grid_index)
        if index.shape != (len(points), 2) or index.dtype.kind not in "iu" or (index < 0).any():
            raise InputError(
                f"grid_index: shape {index.shape}, dtype {index.dtype}; expected (M, 2) indices >= 0"
            )
        index = index.astype(np.int64)
        x, arc = _unrolled_axes(points, index)

        def on_grid(values: Any, cells: BoolArray, fill: Any = np.nan) -> Any:
            grid = np.full((len(arc), len(x)), fill, dtype=np.asarray(values).dtype)  # (arcs, stations)
            grid[index[cells, 1], index[cells, 0]] = np.asarray(values)[cells]
            return grid

        everywhere = np.ones(len(points), dtype=np.bool_)
        where = "station %{x:.2f} m<br>arc %{y:.2f} m<br>"
        figure.add_trace(
            go.Heatmap(x=x, y=arc, z=on_grid(shown, everywhere), name="thickness [mm]", **scale.heatmap(),
                       hovertemplate=where + "%{z:.1f} mm<extra></extra>")
        )  # fmt: skip
        figure.add_trace(
            go.Heatmap(x=x, y=arc, z=on_grid(np.zeros(len(points)), missing),
                       colorscale=[[0, NO_DATA_COLOR], [1, NO_DATA_COLOR]], showscale=False,
                       name=NO_DATA_LABEL, showlegend=True,
                       hovertemplate=where + NO_DATA_LABEL + "<extra></extra>")
        )  # fmt: skip
        figure.add_trace(
            go.Heatmap(x=x, y=arc, z=on_grid(np.zeros(len(points)), margin),
                       text=on_grid(margin_text, margin, ""),
                       colorscale=[[0, MARGIN_COLOR], [1, MARGIN_COLOR]], showscale=False,
                       name=MARGIN_LABEL, showlegend=True,
                       hovertemplate=where + MARGIN_LABEL + ": %{text}<extra></extra>")
        )  # fmt: skip
        outline_x, outline_y = _outline_segments(
            on_grid(inside, everywhere, False).astype(np.bool_), _brick_edges(x), _brick_edges(arc)
        )
        figure.add_trace(
            go.Scatter(x=outline_x, y=outline_y, mode="lines", name=OUTLINE_LABEL, hoverinfo="skip",
                       line={"color": OUTLINE_COLOR, "width": 2})
        )  # fmt: skip
    else:
        middle = points[:, 1:].mean(axis=0)
        offset = points[:, 1:] - middle
        radius = float(np.median(np.linalg.norm(offset, axis=1)))
        arc = np.unwrap(np.arctan2(offset[:, 1], offset[:, 0])) * radius
        figure.add_trace(
            go.Scatter(x=points[inside, 0], y=arc[inside], mode="markers", name="thickness [mm]",
                       marker={"color": shown[inside], **scale.marker()})
        )  # fmt: skip
        figure.add_trace(
            go.Scatter(x=points[missing, 0], y=arc[missing], mode="markers", name=NO_DATA_LABEL,
                       marker={"color": NO_DATA_COLOR})
        )  # fmt: skip
        figure.add_trace(
            go.Scatter(x=points[margin, 0], y=arc[margin], mode="markers", name=MARGIN_LABEL,
                       text=margin_text[margin], marker={"color": MARGIN_COLOR})
        )  # fmt: skip
    figure.update_layout(
        title=f"Layer thickness, unrolled wall (target {scale.target_mm:.0f} mm)",
        xaxis_title="station x [m]",
        yaxis_title="arc length along the profile [m]",
        legend={"orientation": "h"},
    )
    return figure


def wall_figure_3d(
    centres: Any, thickness_m: Any, *, target_m: float, selected: Any = None, tolerance: float = 0.15
) -> Any:
    """A 3D scatter of the cell centres coloured by thickness [mm]: trace 0 the selected
    cells with data, trace 1 the selected cells without data (grey), trace 2 the margin
    cells outside `selected` (mask (M,) or indices; default all cells), light grey."""
    import plotly.graph_objects as go

    points, thickness_mm = _inputs(centres, thickness_m, target_m)
    scale = thickness_color_scale(target_m, tolerance=tolerance)
    inside = _selection(selected, len(points))
    missing = inside & np.isnan(thickness_mm)
    have = inside & ~missing
    margin = ~inside
    figure = go.Figure()
    figure.add_trace(
        go.Scatter3d(x=points[have, 0], y=points[have, 1], z=points[have, 2], mode="markers",
                     name="thickness [mm]", text=[f"{value:.1f} mm" for value in thickness_mm[have]],
                     marker={"size": 3, "color": thickness_mm[have], **scale.marker()})
    )  # fmt: skip
    figure.add_trace(
        go.Scatter3d(x=points[missing, 0], y=points[missing, 1], z=points[missing, 2], mode="markers",
                     name=NO_DATA_LABEL, text=[NO_DATA_LABEL] * int(missing.sum()),
                     marker={"size": 3, "color": NO_DATA_COLOR})
    )  # fmt: skip
    figure.add_trace(
        go.Scatter3d(x=points[margin, 0], y=points[margin, 1], z=points[margin, 2], mode="markers",
                     name=MARGIN_LABEL, marker={"size": 2, "color": MARGIN_COLOR},
                     text=[NO_DATA_LABEL if math.isnan(v) else f"{v:.1f} mm" for v in thickness_mm[margin]])
    )  # fmt: skip
    figure.update_layout(
        title=f"Layer thickness in frame O (target {scale.target_mm:.0f} mm)",
        scene={"xaxis_title": "x [m]", "yaxis_title": "y [m]", "zaxis_title": "z [m]", "aspectmode": "data"},
    )
    return figure


def _millimetres(value: float) -> str:
    return "-" if math.isnan(value) else f"{value * 1000.0:.1f}"


def statistics_table(stats: Mapping[str, ZoneStats]) -> str:
    """An HTML table of the zone statistics (thicknesses in mm, areas in m^2, the share
    within the tolerance band in % of the area with data); styled by ZONE_TABLE_CSS.
    Every zone must share one tolerance (the header states it)."""
    tolerances = sorted({zone.tolerance for zone in stats.values()})
    if len(tolerances) > 1:
        raise InputError(f"stats: zones with different tolerances {tolerances}; one table needs one")
    band = f"{100.0 * (tolerances[0] if tolerances else 0.15):g} %"
    columns = (
        "zone", "target [mm]", "mean [mm]", "min [mm]", "p10 [mm]", f"within +-{band} [% of area]",
        f"under (below -{band}) [m^2]", f"over (above +{band}) [m^2]", "area with data [m^2]",
        "no data [m^2]",
    )  # fmt: skip
    head = "<thead><tr>" + "".join(f"<th>{html.escape(name)}</th>" for name in columns) + "</tr></thead>"
    rows = []
    for name, zone in stats.items():
        within = "-" if math.isnan(zone.within_share) else f"{100.0 * zone.within_share:.0f}"
        numbers = [
            _millimetres(zone.target_m), _millimetres(zone.mean_m), _millimetres(zone.min_m),
            _millimetres(zone.p10_m), within, f"{zone.under_area_m2:.2f}", f"{zone.over_area_m2:.2f}",
            f"{zone.area_m2:.2f}", f"{zone.no_data_area_m2:.2f}",
        ]  # fmt: skip
        rows.append(
            f'<tr><td class="zone">{html.escape(name)}</td>'
            + "".join(f"<td>{cell}</td>" for cell in numbers)
            + "</tr>"
        )
    return '<table class="zone-statistics">' + head + "<tbody>" + "".join(rows) + "</tbody></table>"


def thickness_section(
    centres: Any,
    thickness_m: Any,
    areas_m2: Any,
    *,
    target_m: float,
    grid_index: Any = None,
    zones: Mapping[str, Any] | None = None,
    selected: Any = None,
    tolerance: float = 0.15,
    title: str = "Layer thickness",
    prefix: str = "thickness",
    include_plotlyjs: bool = True,
) -> tuple[str, dict[str, ZoneStats]]:
    """An HTML fragment: a heading, the zone statistics table, the unrolled map and the
    3D view (div ids `<prefix>-unrolled` and `<prefix>-3d`), and the statistics per zone.
    zones: name -> mask (M,) or cell indices (default: one zone "selected area").
    selected: the selected area, mask (M,) or indices (default: the union of the zones, all
    cells without zones); the cells outside it are margin: drawn grey and left out of
    every zone. The page puts ZONE_TABLE_CSS in its head.
    include_plotlyjs: embed plotly.js (once per page)."""
    count = len(_validate.matrix_rows("centres", centres, 3))
    masks = {name: _cell_mask(f"zones[{name!r}]", zone, count) for name, zone in (zones or {}).items()}
    if selected is not None:
        inside = _cell_mask("selected", selected, count)
    elif masks:
        inside = np.logical_or.reduce(list(masks.values()))
    else:
        inside = np.ones(count, dtype=np.bool_)
    stats = {
        name: zone_statistics(
            thickness_m, areas_m2, target_m=target_m, zone=mask & inside, tolerance=tolerance
        )
        for name, mask in (masks or {OUTLINE_LABEL: inside}).items()
    }
    unrolled = unrolled_figure(
        centres, thickness_m, target_m=target_m, grid_index=grid_index, selected=inside, tolerance=tolerance
    )
    view = wall_figure_3d(centres, thickness_m, target_m=target_m, selected=inside, tolerance=tolerance)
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
    selected: Any = None,
    tolerance: float = 0.15,
) -> dict[str, ZoneStats]:
    """Write one self-contained HTML page: the zone statistics table, the unrolled map and
    the 3D view (see thickness_section for zones and selected). Returns the statistics
    per zone."""
    body, stats = thickness_section(
        centres, thickness_m, areas_m2, target_m=target_m, grid_index=grid_index, zones=zones,
        selected=selected, tolerance=tolerance,
    )  # fmt: skip
    page = (
        '<!DOCTYPE html><html><head><meta charset="utf-8"><title>Layer thickness</title>'
        f"{ZONE_TABLE_CSS}</head><body>{body}</body></html>"
    )
    Path(path).write_text(page, encoding="utf-8")
    return stats
