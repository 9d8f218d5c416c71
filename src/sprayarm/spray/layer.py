"""The layer measured by scanning before and after spraying (process.md: thickness by
scanning, per-zone average and minimum against the nominal, under- and over-sprayed
area, concrete volume per tunnel metre).

Both scans are fitted on the same grid (tunnel.fit_wall). Per cell the layer is the fall
of the fitted radius from before to after, projected on the wall's normal: for the wall
S(x, t) = (x, c_y + r sin t, c_z + r cos t) the normal's cosine to the radial direction
is r / sqrt(r^2 (1 + r_x^2) + r_t^2). A cell without data in either scan has no layer:
never 0, never the target. Used by the simulated area runs (sim.area_run) and for two
real scans read from files (`sprayarm layer`, sim.layer_files).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError
from sprayarm.spray import WallCells, ZoneStats, zone_statistics
from sprayarm.tunnel.wall_model import WallGrid, WallModel

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class Area(Protocol):
    """The selected area: stations [m] and wall angles from the crown towards +y [rad]."""

    @property
    def station_from_m(self) -> float: ...
    @property
    def station_to_m(self) -> float: ...
    @property
    def from_rad(self) -> float: ...
    @property
    def to_rad(self) -> float: ...


@dataclass(frozen=True, eq=False)
class Layer:
    """The layer per cell of the wall model (station_cells, angle_cells) [m]; NaN: no data."""

    scanned_m: FloatArray  # the fall of the fitted radius, projected on the normal
    deposited_m: FloatArray  # area-weighted mean of the deposited thickness of the triangles in the cell
    centres: FloatArray  # (cells, 3) the wall before at each cell centre (filled radius where unknown)
    areas_m2: FloatArray  # (cells,) cell areas on the wall before
    selected: BoolArray  # (cells,) the cell's centre lies in the selected area
    grid_index: NDArray[np.int64]  # (cells, 2) station and angle index


def filled_radius(model: WallModel) -> FloatArray:
    """The model's radius with each cell without data given the median measured radius of
    its angle column (of all cells if the column has none): for cell areas and map
    positions only, never for a layer."""
    radius = np.array(model.radius_m)
    known = np.isfinite(radius)
    if not known.any():
        raise InputError("the scan before measured no wall in the selected area: no layer can be measured")
    overall = float(np.median(radius[known]))
    for j in range(radius.shape[1]):
        column = radius[:, j]
        have = np.isfinite(column)
        column[~have] = float(np.median(column[have])) if have.any() else overall
    return radius


def measured_slope(radius: FloatArray, step: float, axis: int) -> FloatArray:
    """dr/d(axis) from measured cells only (NaN: no data): central differences where both
    neighbours are measured, one-sided where one is, 0 where none is (never through a
    filled-in value, which would make a slope where the rock has none)."""
    r = np.moveaxis(np.asarray(radius, dtype=np.float64), axis, 0)
    out = np.zeros_like(r)
    if len(r) < 2:
        return np.moveaxis(out, 0, axis)
    forward = np.full_like(r, np.nan)
    backward = np.full_like(r, np.nan)
    forward[:-1] = (r[1:] - r[:-1]) / step
    backward[1:] = (r[1:] - r[:-1]) / step
    central = 0.5 * (forward + backward)
    out = np.where(np.isfinite(central), central, np.where(np.isfinite(forward), forward, backward))
    out = np.where(np.isfinite(out), out, 0.0)
    return np.moveaxis(out, 0, axis)


def _cell_geometry(model: WallModel) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.int64]]:
    """Per cell, row-major: the wall point at the cell centre (cells without data at the
    filled radius), the cosine between the wall's normal and the radial direction, the
    cell's area on the wall, and the (station, angle) index."""
    grid = model.grid
    hx = (grid.station_to_m - grid.station_from_m) / grid.station_cells
    ht = (grid.angle_to_rad - grid.angle_from_rad) / grid.angle_cells
    i, j = np.meshgrid(np.arange(grid.station_cells), np.arange(grid.angle_cells), indexing="ij")
    radius = filled_radius(model)
    dr_dx = measured_slope(model.radius_m, hx, 0)
    dr_dt = measured_slope(model.radius_m, ht, 1)
    # S = (x, c_y + r sin t, c_z + r cos t): |S_x x S_t| = sqrt(r^2 (1 + r_x^2) + r_t^2) and
    # (S_x x S_t) . e_r = r, so the normal's cosine to the radial direction is r / that
    density = np.sqrt(radius**2 * (1.0 + dr_dx**2) + dr_dt**2)
    theta = grid.angle_from_rad + ht * (j + 0.5)
    centres = np.column_stack(
        [
            (grid.station_from_m + hx * (i + 0.5)).ravel(),
            (grid.centre_y_m + radius * np.sin(theta)).ravel(),
            (grid.centre_z_m + radius * np.cos(theta)).ravel(),
        ]
    )
    index = np.column_stack([i.ravel(), j.ravel()]).astype(np.int64)
    return centres, (radius / density).ravel(), (density * hx * ht).ravel(), index


def measure_layer(
    before: WallModel,
    after: WallModel,
    area: Area,
    cells: WallCells | None = None,
    deposited_m: FloatArray | None = None,
) -> Layer:
    """The layer per cell of the wall model, scanned and deposited: the scanned layer is
    the fall of the cell's fitted radius from before to after, projected on the wall's
    normal; NaN where either scan has no data for the cell."""
    grid = before.grid
    if after.grid != grid:
        raise InputError(f"after: a wall model on {after.grid}; the layer needs the grid of before, {grid}")
    centres, cosine, areas, index = _cell_geometry(before)
    count = len(centres)
    scanned = ((before.radius_m - after.radius_m).ravel()) * cosine
    if cells is None or deposited_m is None:  # two real scans: no deposited layer to compare
        deposited = np.full(count, np.nan)
    else:
        deposited = _binned(grid, cells, deposited_m, count)
    hx = (grid.station_to_m - grid.station_from_m) / grid.station_cells
    ht = (grid.angle_to_rad - grid.angle_from_rad) / grid.angle_cells
    centre_x = grid.station_from_m + hx * (index[:, 0] + 0.5)
    centre_t = grid.angle_from_rad + ht * (index[:, 1] + 0.5)
    selected = (
        (centre_x > area.station_from_m)
        & (centre_x < area.station_to_m)
        & (centre_t > area.from_rad)
        & (centre_t < area.to_rad)
    )
    return Layer(scanned, deposited, centres, areas, selected, index)


def cell_of(grid: WallGrid, points: FloatArray) -> tuple[NDArray[np.int64], BoolArray]:
    """The row-major cell index of each point (N, 3) and whether it lies in the grid (the
    index is only meaningful there)."""
    u = (points[:, 0] - grid.station_from_m) / (grid.station_to_m - grid.station_from_m) * grid.station_cells
    theta = np.arctan2(points[:, 1] - grid.centre_y_m, points[:, 2] - grid.centre_z_m)
    v = (theta - grid.angle_from_rad) / (grid.angle_to_rad - grid.angle_from_rad) * grid.angle_cells
    i, j = np.floor(u).astype(np.int64), np.floor(v).astype(np.int64)
    inside = (i >= 0) & (i < grid.station_cells) & (j >= 0) & (j < grid.angle_cells)
    return i * grid.angle_cells + j, np.asarray(inside, dtype=np.bool_)


def _binned(grid: WallGrid, cells: WallCells, deposited_m: FloatArray, count: int) -> FloatArray:
    """The area-weighted mean of the deposited layer of the triangles (cells) whose
    centroid lies in each grid cell; NaN for grid cells without triangles."""
    index, inside = cell_of(grid, cells.centres)
    flat = index[inside]
    weight = np.bincount(flat, weights=cells.areas[inside], minlength=count)
    volume = np.bincount(flat, weights=(cells.areas * deposited_m)[inside], minlength=count)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.asarray(np.where(weight > 0.0, volume / weight, np.nan), dtype=np.float64)


@dataclass(frozen=True)
class ZoneFigures:
    """The thickness figures of one zone against the target, in summary.json's one naming
    scheme (the whole selected area, each zone, the deposited truth alike) [mm, m^2].
    NaN statistics when no cell of the zone has data."""

    mean_mm: float
    min_mm: float
    p10_mm: float  # 10 % of the area with data is thinner than this
    within_15pct: float  # share of the area with data within the tolerance band
    under_area_m2: float  # thinner than the band
    over_area_m2: float  # thicker than the band
    area_m2: float  # with data
    no_data_area_m2: float

    @classmethod
    def of(cls, stats: ZoneStats) -> ZoneFigures:
        return cls(
            stats.mean_m * 1e3, stats.min_m * 1e3, stats.p10_m * 1e3, stats.within_share,
            stats.under_area_m2, stats.over_area_m2, stats.area_m2, stats.no_data_area_m2,
        )  # fmt: skip

    def as_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class MetreVolume:
    """The concrete of one tunnel metre of the area (a lower bound where it has no-data area)."""

    from_m: float
    to_m: float
    m3_per_m: float
    no_data_area_m2: float


@dataclass(frozen=True)
class LayerFigures:
    """The measured layer's figures over the selected area (layer_figures)."""

    layer: ZoneFigures  # the whole selected area
    volume_per_metre: tuple[MetreVolume, ...]
    zones: dict[str, ZoneFigures]

    def as_dict(self) -> dict[str, Any]:
        """The summary.json keys: `layer`, `volume_per_metre_m3`, `zones`."""
        return {
            "layer": self.layer.as_dict(),
            "volume_per_metre_m3": [dataclasses.asdict(v) for v in self.volume_per_metre],
            "zones": {name: zone.as_dict() for name, zone in self.zones.items()},
        }


def _metre_edges(area: Area) -> list[float]:
    """The area's stations cut at whole tunnel metres: [from, next whole metre, ..., to]."""
    edges = [float(area.station_from_m)]
    while edges[-1] < area.station_to_m - 1e-9:
        edges.append(float(min(math.floor(edges[-1] + 1.0 + 1e-9), area.station_to_m)))
    return edges


def zones(layer: Layer, area: Area, grid: WallGrid) -> dict[str, BoolArray]:
    """The selected area and one zone per started tunnel metre of it."""
    hx = (grid.station_to_m - grid.station_from_m) / grid.station_cells
    x = grid.station_from_m + hx * (layer.grid_index[:, 0] + 0.5)
    out = {"selected area": layer.selected}
    edges = _metre_edges(area)
    for start, stop in itertools.pairwise(edges):
        out[f"stations {start:g}-{stop:g} m"] = layer.selected & (x >= start) & (x < stop)
    return out


def layer_figures(layer: Layer, area: Area, grid: WallGrid, target_m: float) -> LayerFigures:
    """The measured layer's figures over the selected area: thickness statistics, under-
    and over-sprayed and no-data area, volume per tunnel metre, zones."""
    scanned = zone_statistics(layer.scanned_m, layer.areas_m2, target_m=target_m, zone=layer.selected)
    metres = _metre_edges(area)
    hx = (grid.station_to_m - grid.station_from_m) / grid.station_cells
    x = grid.station_from_m + hx * (layer.grid_index[:, 0] + 0.5)
    have = np.isfinite(layer.scanned_m)
    per_metre = []
    for start, stop in itertools.pairwise(metres):
        zone = layer.selected & (x >= start) & (x < stop)
        volume = float((layer.scanned_m * layer.areas_m2)[zone & have].sum())
        per_metre.append(
            MetreVolume(start, stop, volume / (stop - start), float(layer.areas_m2[zone & ~have].sum()))
        )
    return LayerFigures(
        layer=ZoneFigures.of(scanned),
        volume_per_metre=tuple(per_metre),
        zones={
            name: ZoneFigures.of(
                zone_statistics(layer.scanned_m, layer.areas_m2, target_m=target_m, zone=mask)
            )
            for name, mask in zones(layer, area, grid).items()
        },
    )


#: A cell's layer below this is negative [m]: spraying only adds, so a layer this far
#: below zero is a wall that lost rock, or scans before and after swapped.
NEGATIVE_LAYER_M = -0.005
#: The share of the selected area where both scans measured, below which they hardly overlap.
MIN_OVERLAP_SHARE = 0.5


def layer_warnings(layer: Layer) -> list[str]:
    """What makes a measured layer doubtful over the selected area, as sentences for the
    summary's "warnings" (empty: nothing found): more than half of the measured area
    below NEGATIVE_LAYER_M (are the scans swapped?), or both scans measured on less than
    MIN_OVERLAP_SHARE of the selected area. Shares are of the cell areas on the wall."""
    selected_m2 = float(layer.areas_m2[layer.selected].sum())
    measured = layer.selected & np.isfinite(layer.scanned_m)
    measured_m2 = float(layer.areas_m2[measured].sum())
    warnings = []
    if measured_m2 > 0.0:
        negative = measured & (np.nan_to_num(layer.scanned_m, nan=0.0) < NEGATIVE_LAYER_M)
        share = float(layer.areas_m2[negative].sum()) / measured_m2
        if share > 0.5:
            mean_mm = float(layer.scanned_m[measured] @ layer.areas_m2[measured]) / measured_m2 * 1e3
            warnings.append(
                "the layer is mostly negative: are the scans before and after swapped?"
                f" {100 * share:.0f} % of the measured area is below {NEGATIVE_LAYER_M * 1e3:g} mm"
                f" (mean {mean_mm:.1f} mm)"
            )
    overlap = measured_m2 / selected_m2 if selected_m2 > 0.0 else 0.0
    if overlap < MIN_OVERLAP_SHARE:
        warnings.append(
            f"the scans before and after overlap on {100 * overlap:.0f} % of the selected area"
            f" ({measured_m2:.2f} of {selected_m2:.2f} m2); the layer is measured there only"
        )
    return warnings


def layer_at_points(layer: Layer, grid: WallGrid, points: FloatArray) -> FloatArray:
    """The measured layer [m] of the cell each point (N, 3) lies in; NaN for invalid
    points, points outside the grid and cells without data."""
    out = np.full(len(points), np.nan)
    good = np.isfinite(points).all(axis=1)
    index, inside = cell_of(grid, points[good])
    values = np.full(int(good.sum()), np.nan)
    values[inside] = layer.scanned_m[index[inside]]
    out[good] = values
    return out


def layer_grid(
    area: Area, *, cell_m: float, margin_m: float, centre_y_m: float, centre_z_m: float, radius_m: float
) -> WallGrid:
    """The grid of a layer measurement: the selected area and `margin_m` around it, cells
    of about cell_m [m], about the axis (centre_y_m, centre_z_m); radius_m converts
    lengths along the wall into angles."""
    if not (math.isfinite(radius_m) and radius_m > 0.0):
        raise InputError(f"radius_m: {radius_m!r}; expected the wall's distance from the axis [m] > 0")
    if not (math.isfinite(cell_m) and cell_m > 0.0) or not (math.isfinite(margin_m) and margin_m >= 0.0):
        raise InputError(f"cell_m {cell_m!r} must be > 0 and margin_m {margin_m!r} >= 0 [m]")
    stations = (area.station_from_m - margin_m, area.station_to_m + margin_m)
    angles = (area.from_rad - margin_m / radius_m, area.to_rad + margin_m / radius_m)
    return WallGrid(
        stations[0],
        stations[1],
        max(1, round((stations[1] - stations[0]) / cell_m)),
        angles[0],
        angles[1],
        max(1, round(radius_m * (angles[1] - angles[0]) / cell_m)),
        centre_y_m=float(centre_y_m),
        centre_z_m=float(centre_z_m),
    )


@dataclass(frozen=True)
class Selection:
    """A selected area (Area) given by its numbers."""

    station_from_m: float
    station_to_m: float
    from_rad: float
    to_rad: float

    def __post_init__(self) -> None:
        values = (self.station_from_m, self.station_to_m, self.from_rad, self.to_rad)
        if not all(math.isfinite(v) for v in values):
            raise InputError(f"the selected area {values!r} holds a value that is not finite")
        if not (self.station_from_m < self.station_to_m and self.from_rad < self.to_rad):
            raise InputError(
                f"the selected area: stations {self.station_from_m:g}..{self.station_to_m:g} m, angles"
                f" {self.from_rad:g}..{self.to_rad:g} rad; each 'from' must be less than its 'to'"
            )
