"""Ray casting against a triangle mesh through a uniform grid (kernels in _ray_kernels.py).

    index = MeshIndex(wall.mesh.vertices, wall.mesh.faces)
    hits = index.cast(origins, directions, max_distance_m=80.0)

Every triangle is listed in each grid cell that its bounding box overlaps (widened by
MARGIN_M) and whose box its plane crosses. Results are exact up to the rounding of one
ray-triangle test and independent of the grid (the tests compare with a test of every
triangle and with trimesh).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sprayarm import _validate
from sprayarm.errors import InputError
from sprayarm.tunnel import _ray_kernels as kernels

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Widening of each triangle's box when it is listed in the cells [m].
MARGIN_M = 1e-7
#: The largest number of grid cells.
MAX_CELLS = 16_000_000
#: Default cell edge, in median triangle edges.
CELL_EDGES = 2.0


def check_rays(origins: Any, directions: Any, max_distance_m: float) -> tuple[FloatArray, FloatArray]:
    """Ray origins and directions (N, 3) as finite C-contiguous arrays of equal length, and
    a positive maximum distance; raises InputError naming what is wrong."""
    origins = _validate.matrix_rows("origins", origins, 3)
    directions = _validate.matrix_rows("directions", directions, 3)
    if len(origins) != len(directions):
        raise InputError(
            f"origins and directions: {len(origins)} and {len(directions)} rows; must be the same"
        )
    if not max_distance_m > 0.0:
        raise InputError(f"max_distance_m: {max_distance_m!r}; must be > 0")
    return np.ascontiguousarray(origins), np.ascontiguousarray(directions)


class RayHits(NamedTuple):
    """Closest hits of rays; rows without a hit hold inf (distance), -1 and NaN."""

    distances_m: FloatArray  # (N,) along the unit direction
    triangles: IntArray  # (N,) index into the faces
    points: FloatArray  # (N, 3)


def _directions(directions: FloatArray) -> FloatArray:
    length = np.linalg.norm(directions, axis=1)
    bad = ~(length > 0.0)
    if bad.any():
        raise InputError(f"directions: rows {np.flatnonzero(bad)[:10].tolist()} have zero length")
    return np.ascontiguousarray(directions / length[:, None])


class MeshIndex:
    """A triangle mesh (vertices (V, 3) [m], faces (F, 3)) with a uniform grid for ray
    casting. cell_size_m: grid cell edge; None: CELL_EDGES median triangle edges."""

    def __init__(self, vertices: Any, faces: Any, *, cell_size_m: float | None = None) -> None:
        vertices = _validate.matrix_rows("vertices", vertices, 3)
        faces = np.ascontiguousarray(np.asarray(faces))
        if faces.ndim != 2 or faces.shape[1] != 3 or faces.dtype.kind not in "iu":
            raise InputError(
                f"faces: shape {faces.shape}, dtype {faces.dtype}; expected integers of shape (F, 3)"
            )
        if len(faces) == 0 or faces.min() < 0 or faces.max() >= len(vertices):
            raise InputError(
                f"faces: indices must lie in [0, {len(vertices)}) and there must be at least one face"
            )
        self.vertices = vertices
        self.faces = faces.astype(np.int64)
        self.triangles = np.ascontiguousarray(vertices[self.faces].reshape(-1, 9))  # (F, 9)
        self.triangles.setflags(write=False)
        if cell_size_m is None:
            edges = np.linalg.norm(self.triangles[:, 3:6] - self.triangles[:, 0:3], axis=1)
            cell_size_m = CELL_EDGES * float(np.median(edges))
        low = vertices.min(axis=0) - 10.0 * MARGIN_M
        high = vertices.max(axis=0) + 10.0 * MARGIN_M
        extent = high - low
        size = max(float(cell_size_m), float((np.prod(extent) / MAX_CELLS) ** (1.0 / 3.0)), 1e-6)
        counts = np.maximum(1, np.ceil(extent / size).astype(np.int64))
        self.grid = np.array([*low, size, *counts], dtype=np.float64)
        self.grid.setflags(write=False)
        self.cell_start, self.cell_items = _bin_triangles(self.triangles.reshape(-1, 3, 3), low, size, counts)

    @property
    def cell_size_m(self) -> float:
        """Grid cell edge [m]."""
        return float(self.grid[3])

    def cast(self, origins: Any, directions: Any, *, max_distance_m: float = math.inf) -> RayHits:
        """Closest hits within max_distance_m of rays (origins, directions (N, 3))."""
        origins, unit = self._rays(origins, directions, max_distance_m)
        t = np.empty(len(origins))
        tri = np.empty(len(origins), dtype=np.int64)
        kernels.cast_kernel(
            origins,
            unit,
            float(max_distance_m),
            self.triangles,
            self.grid,
            self.cell_start,
            self.cell_items,
            t,
            tri,
        )
        return RayHits(t, tri, _points(origins, unit, t, tri))

    def cast_all(
        self, origins: Any, directions: Any, *, max_distance_m: float = math.inf
    ) -> tuple[RayHits, IntArray]:
        """Every triangle tested, without the grid (slow; for tests): the closest hits and
        the number of triangles each ray crosses within max_distance_m."""
        origins, unit = self._rays(origins, directions, max_distance_m)
        n = len(origins)
        t, tri, count = np.empty(n), np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
        kernels.cast_all_kernel(origins, unit, float(max_distance_m), self.triangles, t, tri, count)
        return RayHits(t, tri, _points(origins, unit, t, tri)), count

    @staticmethod
    def _rays(origins: Any, directions: Any, max_distance_m: float) -> tuple[FloatArray, FloatArray]:
        origins, directions = check_rays(origins, directions, max_distance_m)
        return origins, _directions(directions)


def _points(origins: FloatArray, unit: FloatArray, t: FloatArray, tri: IntArray) -> FloatArray:
    points = np.full(origins.shape, np.nan)
    hit = tri >= 0
    points[hit] = origins[hit] + t[hit, None] * unit[hit]
    return points


def _bin_triangles(
    triangles: FloatArray, low: FloatArray, size: float, counts: IntArray
) -> tuple[IntArray, IntArray]:
    """(cell_start (cells + 1,), cell_items) of the triangles (F, 3, 3) on the grid."""
    lower = np.floor((triangles.min(axis=1) - MARGIN_M - low) / size).astype(np.int64)
    upper = np.floor((triangles.max(axis=1) + MARGIN_M - low) / size).astype(np.int64)
    lower = np.clip(lower, 0, counts - 1)
    upper = np.clip(upper, 0, counts - 1)
    span = upper - lower + 1  # (F, 3)
    per_triangle = span.prod(axis=1)
    owner = np.repeat(np.arange(len(triangles)), per_triangle)
    local = np.arange(len(owner)) - np.repeat(np.cumsum(per_triangle) - per_triangle, per_triangle)
    sx, sy = span[owner, 0], span[owner, 1]
    cell = np.column_stack([local % sx, (local // sx) % sy, local // (sx * sy)]) + lower[owner]
    # keep the cells whose box the triangle's plane crosses
    v0 = triangles[owner, 0]
    normal = np.cross(triangles[owner, 1] - v0, triangles[owner, 2] - v0)
    centre = low + (cell + 0.5) * size
    reach = (0.5 * size + MARGIN_M) * np.abs(normal).sum(axis=1)
    keep = np.abs(np.einsum("ij,ij->i", normal, centre - v0)) <= reach * (1.0 + 1e-9)
    owner, cell = owner[keep], cell[keep]
    flat = (cell[:, 2] * counts[1] + cell[:, 1]) * counts[0] + cell[:, 0]
    order = np.argsort(flat, kind="stable")
    cell_start = np.zeros(int(counts.prod()) + 1, dtype=np.int64)
    np.cumsum(np.bincount(flat, minlength=int(counts.prod())), out=cell_start[1:])
    items = np.ascontiguousarray(owner[order].astype(np.int64))
    cell_start.setflags(write=False)
    items.setflags(write=False)
    return cell_start, items
