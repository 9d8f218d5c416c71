"""The wall as the spray model sees it: surface cells in frame O.

A cell is a small piece of the wall: its centre [m], its unit normal pointing into the
tunnel (towards the nozzle) and its area [m^2]. The deposition is evaluated at the
centres, so the cells should be smaller than the footprint (sigma about 0.15 m: cells of
2-5 cm). Optional grid indices (station index, arc index) place a cell in a 2D map.

`flat_wall` and `cylinder_patch` build test walls that need nothing else;
`triangle_cells` turns a triangle mesh into cells (one per triangle).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm import _validate
from sprayarm.errors import InputError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: |n| may differ from 1 by this much; a normal further off is a caller's error.
UNIT_TOLERANCE = 1e-6


def _readonly(array: NDArray[Any]) -> NDArray[Any]:
    array = np.array(array)
    array.setflags(write=False)
    return array


def unit_rows(name: str, value: Any, what: str) -> FloatArray:
    """(count, 3) finite rows of length 1 within UNIT_TOLERANCE (InputError otherwise)."""
    rows = _validate.matrix_rows(name, value, 3)
    norms = np.sqrt(np.einsum("ij,ij->i", rows, rows))
    bad = np.flatnonzero(np.abs(norms - 1.0) > UNIT_TOLERANCE)
    if bad.size:
        raise InputError(
            f"{name}: rows {bad[:10].tolist()} have lengths {np.round(norms[bad[:10]], 9).tolist()};"
            f" {what} must be unit vectors (|length - 1| <= {UNIT_TOLERANCE:g})"
        )
    return rows


@dataclass(frozen=True, eq=False)
class WallCells:
    """M surface cells of a wall in frame O (arrays read-only).

    centres: Shape (M, 3), cell centres [m].
    normals: Shape (M, 3), unit normals pointing into the tunnel, towards the nozzle.
    areas: Shape (M,), cell areas [m^2] > 0.
    grid_index: Shape (M, 2) or None, (station index, arc index) of each cell, >= 0 and
        unique; `to_grid` lays per-cell values out as a map with it.
    """

    centres: FloatArray
    normals: FloatArray
    areas: FloatArray
    grid_index: IntArray | None = field(default=None)

    def __post_init__(self) -> None:
        centres = _validate.matrix_rows("centres", self.centres, 3)
        count = len(centres)
        if count == 0:
            raise InputError("centres: no cells given; a wall needs at least one cell")
        normals = unit_rows("normals", self.normals, "wall normals")
        if len(normals) != count:
            raise InputError(f"normals: {len(normals)} rows for {count} centres; expected one per cell")
        areas = _validate.vector("areas", self.areas, count, what="one area [m^2] per cell")
        bad = np.flatnonzero(~(areas > 0.0))
        if bad.size:
            raise InputError(
                f"areas: entries {bad[:10].tolist()} are {areas[bad[:10]].tolist()};"
                " every area must be > 0 [m^2]"
            )
        object.__setattr__(self, "centres", _readonly(centres))
        object.__setattr__(self, "normals", _readonly(normals))
        object.__setattr__(self, "areas", _readonly(areas))
        if self.grid_index is not None:
            object.__setattr__(self, "grid_index", _readonly(_grid_index(self.grid_index, count)))

    @property
    def count(self) -> int:
        """Number of cells M."""
        return len(self.areas)

    @property
    def total_area_m2(self) -> float:
        """Sum of the cell areas [m^2]."""
        return float(self.areas.sum())

    @property
    def grid_shape(self) -> tuple[int, int]:
        """(stations, arcs) of the map `to_grid` returns; InputError without grid indices."""
        index = self._require_grid()
        return int(index[:, 0].max()) + 1, int(index[:, 1].max()) + 1

    def to_grid(self, values: Any, *, fill: float = math.nan) -> FloatArray:
        """Per-cell values (M,) as a map (stations, arcs); `fill` where no cell is."""
        index = self._require_grid()
        values = np.asarray(values, dtype=float)
        if values.shape != (self.count,):
            raise InputError(f"values: shape {values.shape} is not valid; expected ({self.count},)")
        grid = np.full(self.grid_shape, fill)
        grid[index[:, 0], index[:, 1]] = values
        return grid

    def stations(
        self, *, axis: Sequence[float] = (1.0, 0.0, 0.0), origin: Sequence[float] = (0.0, 0.0, 0.0)
    ) -> FloatArray:
        """Along-tunnel coordinate of every cell centre, (centre - origin) . axis [m], (M,)."""
        direction = unit_rows("axis", np.reshape(np.asarray(axis, dtype=float), (1, 3)), "the tunnel axis")[0]
        start = _validate.vector("origin", origin, 3)
        return np.asarray((self.centres - start) @ direction, dtype=np.float64)

    def _require_grid(self) -> IntArray:
        if self.grid_index is None:
            raise InputError("grid_index: these cells have no grid indices; build them with grid_index=")
        return self.grid_index


def _grid_index(value: Any, count: int) -> IntArray:
    raw = np.asarray(value)
    if raw.shape != (count, 2) or raw.dtype.kind not in "iu":
        raise InputError(
            f"grid_index: shape {raw.shape}, dtype {raw.dtype} is not valid; expected integers ({count}, 2)"
        )
    index = raw.astype(np.int64)
    if (index < 0).any():
        raise InputError(
            f"grid_index: rows {np.flatnonzero((index < 0).any(axis=1))[:10].tolist()} are negative"
        )
    if len(np.unique(index, axis=0)) != count:
        raise InputError("grid_index: two cells share a (station, arc) index; each must be unique")
    return index


def _frame(normal: FloatArray, up: FloatArray) -> tuple[FloatArray, FloatArray]:
    """In-plane unit axes (across, upward) of a plane with this normal."""
    reference = up if abs(float(normal @ up)) < 0.99 else np.array([1.0, 0.0, 0.0])
    upward = reference - (reference @ normal) * normal
    upward /= np.linalg.norm(upward)
    across = np.cross(upward, normal)
    return across, upward


def flat_wall(
    *,
    width_m: float,
    height_m: float,
    cell_m: float,
    centre: Sequence[float] = (0.0, 0.0, 0.0),
    normal: Sequence[float] = (-1.0, 0.0, 0.0),
    up: Sequence[float] = (0.0, 0.0, 1.0),
) -> WallCells:
    """A flat rectangle of square cells (about `cell_m` wide) centred at `centre` [m].

    The rectangle spans `width_m` along the in-plane axis `across = upward x normal` and
    `height_m` along `upward`, the projection of `up` on the plane (x when the plane is
    horizontal). Grid index: (column across, row upward).
    """
    normal_row = unit_rows("normal", np.reshape(np.asarray(normal, dtype=float), (1, 3)), "the wall normal")[
        0
    ]
    up_row = unit_rows("up", np.reshape(np.asarray(up, dtype=float), (1, 3)), "the up direction")[0]
    middle = _validate.vector("centre", centre, 3)
    columns, rows = _cell_counts(("width_m", width_m), ("height_m", height_m), cell_m)
    across, upward = _frame(normal_row, up_row)
    u = (np.arange(columns) + 0.5) * (width_m / columns) - 0.5 * width_m  # (columns,)
    w = (np.arange(rows) + 0.5) * (height_m / rows) - 0.5 * height_m  # (rows,)
    uu, ww = np.meshgrid(u, w, indexing="ij")  # (columns, rows)
    centres = middle + uu.reshape(-1, 1) * across + ww.reshape(-1, 1) * upward
    ii, jj = np.meshgrid(np.arange(columns), np.arange(rows), indexing="ij")
    return WallCells(
        centres=centres,
        normals=np.tile(normal_row, (len(centres), 1)),
        areas=np.full(len(centres), (width_m / columns) * (height_m / rows)),
        grid_index=np.column_stack([ii.ravel(), jj.ravel()]),
    )


def cylinder_patch(
    *,
    radius_m: float,
    length_m: float,
    arc_from_rad: float,
    arc_to_rad: float,
    cell_m: float,
    axis_y_m: float = 0.0,
    axis_z_m: float = 0.0,
    start_x_m: float = 0.0,
) -> WallCells:
    """The inside of a circular tunnel of radius `radius_m` around an axis along x through
    (y, z) = (axis_y_m, axis_z_m), from x = start_x_m over `length_m`, for polar angles
    phi in [arc_from_rad, arc_to_rad]: a point is (x, y0 + R cos phi, z0 + R sin phi), so
    phi = pi/2 is the crown. Normals point to the axis. Grid index: (station along x, arc
    step along phi). Areas are exact (R dphi dx).
    """
    for name, value in (("radius_m", radius_m), ("axis_y_m", axis_y_m), ("axis_z_m", axis_z_m)):
        _validate.vector(name, [value], 1)
    if not radius_m > 0.0:
        raise InputError(f"radius_m: {radius_m!r} must be > 0 [m]")
    if not (math.isfinite(arc_from_rad) and math.isfinite(arc_to_rad) and arc_to_rad > arc_from_rad):
        raise InputError(
            f"arc_from_rad, arc_to_rad: ({arc_from_rad!r}, {arc_to_rad!r}) must be finite, from < to"
        )
    stations, arcs = _cell_counts(
        ("length_m", length_m), ("arc length", radius_m * (arc_to_rad - arc_from_rad)), cell_m
    )
    dx = length_m / stations
    dphi = (arc_to_rad - arc_from_rad) / arcs
    x = start_x_m + (np.arange(stations) + 0.5) * dx
    phi = arc_from_rad + (np.arange(arcs) + 0.5) * dphi
    xx, pp = np.meshgrid(x, phi, indexing="ij")  # (stations, arcs)
    cos_p, sin_p = np.cos(pp.ravel()), np.sin(pp.ravel())
    centres = np.column_stack([xx.ravel(), axis_y_m + radius_m * cos_p, axis_z_m + radius_m * sin_p])
    normals = np.column_stack([np.zeros_like(cos_p), -cos_p, -sin_p])
    ii, jj = np.meshgrid(np.arange(stations), np.arange(arcs), indexing="ij")
    return WallCells(
        centres=centres,
        normals=normals,
        areas=np.full(len(centres), radius_m * dphi * dx),
        grid_index=np.column_stack([ii.ravel(), jj.ravel()]),
    )


def triangle_cells(vertices: Any, faces: Any, *, flip_normals: bool = False) -> WallCells:
    """One cell per triangle of a mesh: centroid, unit normal (right-handed winding, or
    reversed with flip_normals, e.g. for a mesh wound with its normals into the rock) and
    area. vertices: Shape (V, 3) [m]; faces: Shape (F, 3) vertex indices."""
    points = _validate.matrix_rows("vertices", vertices, 3)
    corners = np.asarray(faces)
    if corners.ndim != 2 or corners.shape[1] != 3 or corners.dtype.kind not in "iu":
        raise InputError(f"faces: shape {corners.shape}, dtype {corners.dtype}; expected integers (F, 3)")
    if corners.size and (corners.min() < 0 or corners.max() >= len(points)):
        raise InputError(f"faces: vertex indices outside [0, {len(points)})")
    a, b, c = (points[corners[:, k]] for k in range(3))
    cross = np.cross(b - a, c - a)  # (F, 3), |cross| = 2 area
    doubled = np.linalg.norm(cross, axis=1)
    flat = np.flatnonzero(~(doubled > 0.0))
    if flat.size:
        raise InputError(f"faces: triangles {flat[:10].tolist()} have no area; every cell needs one")
    normals = cross / doubled[:, None]
    return WallCells(
        centres=(a + b + c) / 3.0, normals=-normals if flip_normals else normals, areas=0.5 * doubled
    )


def _cell_counts(first: tuple[str, float], second: tuple[str, float], cell_m: float) -> tuple[int, int]:
    """Cells along two sides given as (name, length [m])."""
    first_m, second_m = first[1], second[1]
    for name, value in (first, second, ("cell_m", cell_m)):
        if not (math.isfinite(value) and value > 0.0):
            raise InputError(f"{name}: {value!r} must be a finite length > 0 [m]")
    counts = (max(round(first_m / cell_m), 1), max(round(second_m / cell_m), 1))
    if counts[0] * counts[1] > 50_000_000:
        raise InputError(f"cell_m: {cell_m!r} gives {counts[0] * counts[1]} cells; at most 5e7 are accepted")
    return counts
