"""The triangle mesh of a RockWall: a grid in (station, design arc length) on the wall,
rings on the flat face (and on the start when closed), shared vertices throughout.

A wall with `mesh_stations` (a run that needs a part of a long tunnel) is meshed only
there: the rings of the whole tunnel's grid that cover those stations, the same vertices
and triangles in the same order, and the face (the start) only when it lies inside.
Vertices on the wall lie exactly on the analytic wall (the same kernel evaluates both).
Triangles are wound with their normals out of the tunnel (into the rock), so a closed
tunnel is a positive volume for trimesh. Segment joins with a kink of more than
CORNER_DEG (the road corners) get a ring sample of their own, so the mesh keeps them.
"""

from __future__ import annotations

import itertools
import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sprayarm.tunnel import _wall_kernels as kernels

if TYPE_CHECKING:
    from sprayarm.tunnel.wall import RockWall

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

CORNER_DEG = 1.0


class WallMesh(NamedTuple):
    """A triangle mesh in frame O."""

    vertices: FloatArray  # (V, 3) [m]
    faces: IntArray  # (F, 3) vertex indices, normals out of the tunnel
    surfaces: IntArray  # (F,) WALL, FACE or START of each triangle
    stations: FloatArray  # (Nx,) stations of the wall rings [m]
    arc_lengths: FloatArray  # (Ns,) design arc length of the ring samples [m]


def _ring_samples(wall: RockWall, count: int) -> FloatArray:
    """count design arc lengths from 0 (straight below the pole), with the corners."""
    perimeter = wall.chain.perimeter_m
    s = perimeter * np.arange(count) / count
    starts = np.cumsum([0.0] + [segment.length_m for segment in wall.chain.segments])
    snapped = {0}
    for k, join in enumerate(wall.chain.joins()):
        if join.kink_deg <= CORNER_DEG:
            continue
        corner = starts[k + 1] % perimeter
        j = round(corner / perimeter * count) % count
        if j not in snapped:
            snapped.add(j)
            s[j] = corner
    return s


def _polar_of(wall: RockWall, s: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Wall angles theta and design radii of design arc lengths s."""
    points, _ = wall.chain.points_at(s)
    relative = points - wall.pole
    return np.arctan2(relative[:, 0], relative[:, 1]), np.hypot(relative[:, 0], relative[:, 1])


def _radii(wall: RockWall, stations: FloatArray, theta: FloatArray) -> FloatArray:
    """R (len(stations), len(theta)) on the grid."""
    x, th = np.meshgrid(
        np.asarray(stations, dtype=np.float64), np.asarray(theta, dtype=np.float64), indexing="ij"
    )
    out = np.empty((x.size, 6))
    kernels.wall_eval_kernel(
        np.ascontiguousarray(x.ravel()), np.ascontiguousarray(th.ravel()), wall.packed, out
    )
    return out[:, 3].reshape(x.shape)


def _stitch(
    inner: IntArray, inner_s: FloatArray, outer: IntArray, outer_s: FloatArray, perimeter: float
) -> IntArray:
    """Triangles between two closed rings ordered by design arc length (both from 0),
    counter-clockwise in (y, z): normals along +x."""
    n, m = len(inner), len(outer)
    triangles = []
    if n == 1:
        return np.array([(inner[0], outer[(j + 1) % m], outer[j]) for j in range(m)], dtype=np.int64)
    i = j = 0
    while i < n or j < m:
        next_inner = inner_s[i + 1] if i + 1 < n else perimeter
        next_outer = outer_s[j + 1] if j + 1 < m else perimeter
        if j >= m or (i < n and next_inner <= next_outer):
            triangles.append((inner[i % n], inner[(i + 1) % n], outer[j % m]))
            i += 1
        else:
            triangles.append((inner[i % n], outer[(j + 1) % m], outer[j % m]))
            j += 1
    return np.array(triangles, dtype=np.int64)


def _cap(
    wall: RockWall, station: float, ring: IntArray, ring_s: FloatArray, first_index: int
) -> tuple[FloatArray, IntArray]:
    """Vertices and triangles (normals +x) of a flat cap inside a wall ring."""
    spacing = wall.mesh_spacing_m
    perimeter = wall.chain.perimeter_m
    outer_theta, _ = _polar_of(wall, ring_s)
    reach = float(_radii(wall, np.array([station]), outer_theta).max())
    rings = max(1, round(reach / spacing))
    vertices = [np.array([[station, wall.pole[0], wall.pole[1]]])]
    previous, previous_s = np.array([first_index]), np.array([0.0])
    next_index = first_index + 1
    triangles = []
    for k in range(1, rings):
        fraction = k / rings
        count = max(6, round(len(ring) * fraction))
        s = perimeter * np.arange(count) / count
        theta, _ = _polar_of(wall, s)
        radius = fraction * _radii(wall, np.array([station]), theta)[0]
        vertices.append(
            np.column_stack(
                [
                    np.full(count, station),
                    wall.pole[0] + radius * np.sin(theta),
                    wall.pole[1] + radius * np.cos(theta),
                ]
            )
        )
        current = np.arange(next_index, next_index + count)
        triangles.append(_stitch(previous, previous_s, current, s, perimeter))
        previous, previous_s, next_index = current, s, next_index + count
    triangles.append(_stitch(previous, previous_s, ring, ring_s, perimeter))
    return np.concatenate(vertices), np.concatenate(triangles)


class Rings(NamedTuple):
    """The wall rings of a mesh: their stations and whether they reach the tunnel's ends."""

    stations: FloatArray  # (Nx,) [m]
    at_start: bool  # the first ring is the start station
    at_face: bool  # the last ring is the face station


def ring_stations(wall: RockWall) -> Rings:
    """The stations of the wall rings: of the whole tunnel's rings (start to face, about
    mesh_spacing_m apart, the values of np.linspace over the tunnel), those from the last
    at or before wall.mesh_stations[0] to the first at or after wall.mesh_stations[1]."""
    alignment = wall.alignment
    start, face = alignment.start_station_m, alignment.face_station_m
    count = max(2, math.ceil(alignment.length_m / wall.mesh_spacing_m) + 1)
    step = (face - start) / (count - 1)  # as np.linspace: ring k at k * step + start

    def at(k: int) -> float:
        return face if k == count - 1 else k * step + start

    low, high = wall.mesh_stations
    first = min(max(math.floor((low - start) / step), 0), count - 2)
    while first > 0 and at(first) > low:
        first -= 1
    while first < count - 2 and at(first + 1) <= low:
        first += 1
    last = max(min(math.ceil((high - start) / step), count - 1), first + 1)
    while last < count - 1 and at(last) < high:
        last += 1
    while last > first + 1 and at(last - 1) >= high:
        last -= 1
    stations = np.arange(first, last + 1, dtype=np.float64) * step + start
    if last == count - 1:
        stations[-1] = face
    return Rings(stations, first == 0, last == count - 1)


def build_mesh(wall: RockWall) -> WallMesh:
    """The mesh of a RockWall at its mesh spacing, over its mesh stations (module
    docstring)."""
    spacing = wall.mesh_spacing_m
    alignment = wall.alignment
    count = max(8, math.ceil(wall.chain.perimeter_m / spacing))
    s = _ring_samples(wall, count)
    theta, _ = _polar_of(wall, s)
    rings = ring_stations(wall)
    stations = rings.stations
    radius = _radii(wall, stations, theta)  # (Nx, Ns)
    grid = np.stack(
        [
            np.broadcast_to(stations[:, None], radius.shape),
            wall.pole[0] + radius * np.sin(theta),
            wall.pole[1] + radius * np.cos(theta),
        ],
        axis=-1,
    )
    nx = len(stations)
    index = np.arange(nx * count).reshape(nx, count)
    a, b = index[:-1], index[1:]
    c, d = np.roll(b, -1, axis=1), np.roll(a, -1, axis=1)
    wall_faces = np.concatenate(
        [np.stack([a, b, c], axis=-1).reshape(-1, 3), np.stack([a, c, d], axis=-1).reshape(-1, 3)]
    )
    vertices = [grid.reshape(-1, 3)]
    faces = [wall_faces]
    surfaces = [np.full(len(wall_faces), kernels.WALL)]
    first = nx * count
    if rings.at_face:
        face_vertices, face_faces = _cap(wall, alignment.face_station_m, index[-1], s, first)
        vertices.append(face_vertices)
        faces.append(face_faces)
        surfaces.append(np.full(len(face_faces), kernels.FACE))
        first += len(face_vertices)
    if wall.close_start and rings.at_start:
        start_vertices, start_faces = _cap(wall, alignment.start_station_m, index[0], s, first)
        vertices.append(start_vertices)
        faces.append(start_faces[:, ::-1])  # normals along -x
        surfaces.append(np.full(len(start_faces), kernels.START))
    return WallMesh(
        np.ascontiguousarray(np.concatenate(vertices)),
        np.ascontiguousarray(np.concatenate(faces).astype(np.int64)),
        np.concatenate(surfaces).astype(np.int64),
        stations,
        s,
    )


class MeshSize(NamedTuple):
    """How big build_mesh's mesh of a wall is."""

    vertices: int
    faces: int


def mesh_size(wall: RockWall) -> MeshSize:
    """The vertices and triangles build_mesh makes for the wall, counted without building
    them (for a run's budget)."""
    spacing = wall.mesh_spacing_m
    count = max(8, math.ceil(wall.chain.perimeter_m / spacing))
    rings = ring_stations(wall)
    nx = len(rings.stations)
    vertices, faces = nx * count, 2 * (nx - 1) * count
    capped = [wall.alignment.face_station_m] if rings.at_face else []
    if wall.close_start and rings.at_start:
        capped.append(wall.alignment.start_station_m)
    for station in capped:  # as _cap: rings of 1, ..., count vertices, stitched pairwise
        outer_theta, _ = _polar_of(wall, _ring_samples(wall, count))
        reach = float(_radii(wall, np.array([station]), outer_theta).max())
        cap_rings = max(1, round(reach / spacing))
        sizes = [1] + [max(6, round(count * k / cap_rings)) for k in range(1, cap_rings)] + [count]
        vertices += sum(sizes[:-1])
        faces += sizes[1] + sum(a + b for a, b in itertools.pairwise(sizes[1:]))
    return MeshSize(vertices, faces)


def chordal_error(wall: RockWall) -> float:
    """Largest |rho - R(x, theta)| [m] over the centroids and edge midpoints of the wall
    triangles: how far the flat triangles stray from the analytic wall, radially."""
    mesh = wall.mesh
    triangles = mesh.vertices[mesh.faces[mesh.surfaces == kernels.WALL]]  # (F, 3, 3)
    samples = np.concatenate(
        [
            triangles.mean(axis=1),
            0.5 * (triangles[:, 0] + triangles[:, 1]),
            0.5 * (triangles[:, 1] + triangles[:, 2]),
            0.5 * (triangles[:, 2] + triangles[:, 0]),
        ]
    )
    relative = samples[:, 1:] - wall.pole
    rho = np.hypot(relative[:, 0], relative[:, 1])
    theta = np.arctan2(relative[:, 0], relative[:, 1])
    out = np.empty((len(samples), 6))
    kernels.wall_eval_kernel(
        np.ascontiguousarray(samples[:, 0]), np.ascontiguousarray(theta), wall.packed, out
    )
    return float(np.abs(rho - out[:, 3]).max())
