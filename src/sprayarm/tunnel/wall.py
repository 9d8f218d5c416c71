"""The rock wall of a straight tunnel: the design profile plus a random overbreak field,
analytic (fast queries) and as a triangle mesh.

The tunnel runs along +x of frame O (x forward along the tunnel axis, y left, z up, the
road at z = 0, the axis at y = 0) from the start station to the face, a flat wall
closing the tunnel at the face station. Wall angles theta follow the profile's
orientation (_curve.py): 0 at the crown, +pi/2 towards +y, about the pole (a point of
the cross-section that sees the whole profile; the area centroid by default). The
offset is radial from the pole: R(x, theta) = r(theta) + offset(x, theta), positive
offsets being overbreak.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sprayarm import _validate
from sprayarm.errors import InputError
from sprayarm.tunnel import _wall_kernels as kernels
from sprayarm.tunnel._curve import Profile
from sprayarm.tunnel._polar import SEG_STRIDE, polar_chain, segment_table
from sprayarm.tunnel.raycast import check_rays
from sprayarm.tunnel.roughness import Roughness, field_bounds

if TYPE_CHECKING:
    import trimesh

    from sprayarm.tunnel.mesh import WallMesh

FloatArray = NDArray[np.float64]

#: Safety factor on the sampled bounds of the profile's polar derivatives.
_BOUND_MARGIN = 1.1
#: Wall-angle bins of the local bounds of the ray search.
BOUND_BINS = 128


@dataclass(frozen=True)
class Alignment:
    """A straight tunnel along +x of frame O from `start_station_m` to the face at
    `face_station_m` [m]."""

    start_station_m: float = 0.0
    face_station_m: float = 30.0

    def __post_init__(self) -> None:
        start, face = float(self.start_station_m), float(self.face_station_m)
        object.__setattr__(self, "start_station_m", start)
        object.__setattr__(self, "face_station_m", face)
        if not (math.isfinite(start) and math.isfinite(face) and face - start >= 0.1):
            raise InputError(
                f"alignment: start {start!r} m, face {face!r} m;"
                " the face must lie at least 0.1 m beyond the start"
            )

    @property
    def length_m(self) -> float:
        """Tunnel length from the start to the face [m]."""
        return self.face_station_m - self.start_station_m


class WallHits(NamedTuple):
    """First hits of rays with the wall. Rows without a hit hold NaN."""

    distances_m: FloatArray  # (N,) along the unit direction
    points: FloatArray  # (N, 3) in frame O
    normals: FloatArray  # (N, 3) unit, pointing into the tunnel
    surfaces: NDArray[np.int64]  # (N,) WALL, FACE, START, MISS, OUTSIDE or NOT_CONVERGED


def _centroid(profile: Profile) -> FloatArray:
    points = profile.polyline(0.01)
    following = np.roll(points, -1, axis=0)
    cross = points[:, 0] * following[:, 1] - following[:, 0] * points[:, 1]
    area = 0.5 * cross.sum()
    centroid = np.array(
        [((points[:, 0] + following[:, 0]) * cross).sum(), ((points[:, 1] + following[:, 1]) * cross).sum()]
    )
    return np.asarray(centroid / (6.0 * area), dtype=np.float64)


class RockWall:
    """The rock surface of a straight tunnel (module docstring).

    profile: the design cross-section. alignment: start and face stations.
    roughness: the offset field (Roughness(); SMOOTH for the design line).
    pole: (y, z) [m] of the polar form; None: the area centroid. mesh_spacing_m: edge
    length of the mesh [m]. close_start: close the tunnel at the start station too (a
    watertight mesh). mesh_stations: (from, to) [m], mesh only the wall between these
    stations (clipped to the tunnel; the face, and a closed start, only where inside),
    for a run that needs a part of a long tunnel: the mesh is then the whole tunnel's
    mesh there, vertex for vertex, and costs what that part costs; None: the whole
    tunnel. The analytic queries cover the whole tunnel either way.
    """

    def __init__(
        self,
        profile: Profile,
        *,
        alignment: Alignment | None = None,
        roughness: Roughness | None = None,
        pole: Any = None,
        mesh_spacing_m: float = 0.1,
        close_start: bool = False,
        mesh_stations: tuple[float, float] | None = None,
    ) -> None:
        self.profile = profile
        self.alignment = alignment or Alignment()
        self.roughness = roughness or Roughness()
        self.pole = (
            _centroid(profile) if pole is None else _validate.vector("pole", pole, 2, what="(y, z) [m]")
        )
        if not (math.isfinite(mesh_spacing_m) and 0.01 <= mesh_spacing_m <= 2.0):
            raise InputError(f"mesh_spacing_m: {mesh_spacing_m!r}; must be between 0.01 and 2 m")
        self.mesh_spacing_m = float(mesh_spacing_m)
        self.close_start = bool(close_start)
        self.mesh_stations = _mesh_stations(mesh_stations, self.alignment)
        self.chain = polar_chain(profile, self.pole)  # starts straight below the pole
        self.modes = self.roughness.mode_table(self.chain.perimeter_m)
        self.modes.setflags(write=False)
        self.packed = _pack(self)
        self.packed.setflags(write=False)

    def __repr__(self) -> str:
        meshed = ""
        if self.mesh_stations != (self.alignment.start_station_m, self.alignment.face_station_m):
            meshed = f", meshed {self.mesh_stations[0]:g}..{self.mesh_stations[1]:g} m"
        return (
            f"RockWall({self.profile.name!r}, stations {self.alignment.start_station_m:g}"
            f"..{self.alignment.face_station_m:g} m{meshed}, {self.roughness})"
        )

    # -- analytic queries -----------------------------------------------------------------

    def _evaluate(self, stations: Any, angles: Any, *, radius_only: bool = False) -> FloatArray:
        """wall_eval_kernel's rows (..., 6), or wall_radius_kernel's (..., 2)."""
        x, theta = np.broadcast_arrays(
            np.asarray(stations, dtype=np.float64), np.asarray(angles, dtype=np.float64)
        )
        flat_x = _finite("stations", x.ravel())
        flat_theta = _finite("angles", theta.ravel())
        columns = 2 if radius_only else 6
        out = np.empty((flat_x.size, columns))
        kernel = kernels.wall_radius_kernel if radius_only else kernels.wall_eval_kernel
        status = kernel(flat_x, flat_theta, self.packed, out)
        if status:  # pragma: no cover - shapes are made consistent above
            raise InputError(f"wall evaluation: status {status}")
        return out.reshape((*x.shape, columns))

    def design_radius(self, angles: Any) -> FloatArray:
        """Distance [m] from the pole to the design line at wall angles [rad]."""
        return self._evaluate(0.0, angles, radius_only=True)[..., 0]

    def radial_offset(self, stations: Any, angles: Any) -> FloatArray:
        """Radial offset [m] of the rock from the design line at stations [m] and wall
        angles [rad] (broadcast): overbreak > 0, underbreak < 0, 0 on the road."""
        values = self._evaluate(stations, angles, radius_only=True)
        return values[..., 1] - values[..., 0]

    def wall_radius(self, stations: Any, angles: Any) -> FloatArray:
        """Distance R [m] from the pole to the rock at stations [m] and angles [rad]."""
        return self._evaluate(stations, angles, radius_only=True)[..., 1]

    def wall_points(self, stations: Any, angles: Any) -> tuple[FloatArray, FloatArray]:
        """Rock points (..., 3) in frame O and unit normals (..., 3) into the tunnel."""
        values = self._evaluate(stations, angles)
        x, theta = np.broadcast_arrays(
            np.asarray(stations, dtype=np.float64), np.asarray(angles, dtype=np.float64)
        )
        radius, r_x, r_theta = values[..., 3], values[..., 4], values[..., 5]
        su, cu = np.sin(theta), np.cos(theta)
        points = np.stack([x, self.pole[0] + radius * su, self.pole[1] + radius * cu], axis=-1)
        k = r_theta / radius
        gradient = np.stack([-r_x, su - k * cu, cu + k * su], axis=-1)
        normals = -gradient / np.linalg.norm(gradient, axis=-1, keepdims=True)
        return points, normals

    def design_points(self, stations: Any, angles: Any) -> tuple[FloatArray, FloatArray]:
        """Design-line points (..., 3) in frame O and unit normals (..., 3) into the tunnel."""
        values = self._evaluate(0.0, angles)
        x, theta = np.broadcast_arrays(
            np.asarray(stations, dtype=np.float64), np.asarray(angles, dtype=np.float64)
        )
        radius, dr = values[..., 0], values[..., 1]
        su, cu = np.sin(theta), np.cos(theta)
        points = np.stack([x, self.pole[0] + radius * su, self.pole[1] + radius * cu], axis=-1)
        k = dr / radius
        gradient = np.stack([np.zeros_like(su), su - k * cu, cu + k * su], axis=-1)
        return points, -gradient / np.linalg.norm(gradient, axis=-1, keepdims=True)

    def angles_of(self, points: Any) -> FloatArray:
        """Wall angles [rad] of points (..., 3) or (..., 2) (y, z) about the pole."""
        array = np.asarray(points, dtype=np.float64)
        yz = array[..., 1:3] if array.shape[-1] == 3 else array
        return np.asarray(np.arctan2(yz[..., 0] - self.pole[0], yz[..., 1] - self.pole[1]))

    def cast(self, origins: Any, directions: Any, *, max_distance_m: float = math.inf) -> WallHits:
        """First hits of rays (origins, directions (N, 3), directions of any length) from
        inside the tunnel with the analytic wall, the face and (closed) the start."""
        origins, directions = check_rays(origins, directions, max_distance_m)
        n = len(origins)
        distances, points, normals = np.empty(n), np.empty((n, 3)), np.empty((n, 3))
        surfaces = np.empty(n, dtype=np.int64)
        kernels.wall_cast_kernel(
            origins, directions, float(max_distance_m), self.packed, distances, points, normals, surfaces
        )
        return WallHits(distances, points, normals, surfaces)

    # -- the mesh -------------------------------------------------------------------------

    @cached_property
    def mesh(self) -> WallMesh:
        """The triangle mesh of the wall, the face and (closed) the start."""
        from sprayarm.tunnel.mesh import build_mesh

        return build_mesh(self)

    def to_trimesh(self) -> trimesh.Trimesh:
        """The mesh as a trimesh.Trimesh (needs the trimesh package)."""
        import trimesh

        return trimesh.Trimesh(self.mesh.vertices, self.mesh.faces, process=False)

    @cached_property
    def chordal_error_m(self) -> float:
        """Largest radial distance [m] between the mesh and the analytic wall, over the
        centroids and edge midpoints of the wall triangles."""
        from sprayarm.tunnel.mesh import chordal_error

        return chordal_error(self)


def _mesh_stations(stations: Any, alignment: Alignment) -> tuple[float, float]:
    """The stations to mesh, (from, to) [m] within the tunnel; None: the whole tunnel."""
    start, face = alignment.start_station_m, alignment.face_station_m
    if stations is None:
        return start, face
    try:
        low, high = (float(v) for v in stations)
    except (TypeError, ValueError):
        raise InputError(f"mesh_stations: {stations!r}; expected (from, to) [m] or None") from None
    if not (math.isfinite(low) and math.isfinite(high) and low < high):
        raise InputError(f"mesh_stations: {stations!r}; expected finite (from, to) [m] with from < to")
    if not (low < face and high > start):
        raise InputError(
            f"mesh_stations: {low:g}..{high:g} m lie outside the tunnel, stations {start:g}..{face:g} m"
        )
    return max(low, start), min(high, face)


def _finite(name: str, values: FloatArray) -> FloatArray:
    if not np.isfinite(values).all():
        raise InputError(
            f"{name}: {int((~np.isfinite(values)).sum())} values are not finite; all must be finite"
        )
    return np.ascontiguousarray(values)


def _pack(wall: RockWall) -> FloatArray:
    """The packed array of the kernels (_wall_kernels.py)."""
    table = segment_table(wall.chain, wall.pole)
    modes = wall.modes
    header = np.zeros(kernels.HEADER)
    roughness = wall.roughness
    header[kernels.H_SEGMENTS], header[kernels.H_MODES] = len(table), len(modes)
    header[kernels.H_POLE_Y], header[kernels.H_POLE_Z] = wall.pole
    header[kernels.H_PERIMETER] = wall.chain.perimeter_m
    header[kernels.H_MEAN] = roughness.mean_m
    header[kernels.H_TAPER] = roughness.road_taper_m if roughness.road_taper_m is not None else 0.0
    header[kernels.H_ROAD_Z] = 0.0
    header[kernels.H_START] = wall.alignment.start_station_m
    header[kernels.H_FACE] = wall.alignment.face_station_m
    header[kernels.H_CLOSED_START] = float(wall.close_start)
    packed = np.concatenate([header, table.ravel(), modes.ravel()])
    # bounds for the ray search (_wall_kernels.py): sampled design, bounded field
    deviation, lip_x, lip_s = field_bounds(
        modes, wall.alignment.start_station_m, wall.alignment.face_station_m, wall.chain.perimeter_m
    )
    peak = abs(header[kernels.H_MEAN]) + deviation
    packed[kernels.H_LIP_X] = lip_x
    edges = np.linspace(-math.pi, math.pi, BOUND_BINS + 1)
    theta = np.concatenate([np.linspace(edges[:-1], edges[1:], 33).T.ravel(), table[:, 1], table[:, 9]])
    theta = np.clip(theta, -math.pi, math.pi - 1e-12)
    design = np.empty((theta.size, 6))
    kernels.wall_eval_kernel(np.zeros(theta.size), np.ascontiguousarray(theta), packed, design)
    r, dr = design[:, 0], design[:, 1]
    taper, slope = np.ones_like(r), np.zeros_like(r)
    if header[kernels.H_TAPER] > 0.0:
        u = np.clip((wall.pole[1] + r * np.cos(theta)) / header[kernels.H_TAPER], 0.0, 1.0)
        taper = u * u * (3.0 - 2.0 * u)
        slope = 6.0 * u * (1.0 - u) / header[kernels.H_TAPER] * (dr * np.cos(theta) - r * np.sin(theta))
    local = np.abs(dr) + np.abs(slope) * peak + taper * np.hypot(r, dr) * lip_s
    which = np.minimum(((theta + math.pi) / (2.0 * math.pi) * BOUND_BINS).astype(np.int64), BOUND_BINS - 1)
    bounds = np.zeros(BOUND_BINS)
    np.maximum.at(bounds, which, local * _BOUND_MARGIN)
    packed = np.concatenate([packed, bounds])
    packed[kernels.H_BINS] = BOUND_BINS
    inwards = max(0.0, deviation - header[kernels.H_MEAN])
    inner = 0.95 * (r.min() - inwards)
    if not inner > 0.05:
        raise InputError(
            f"roughness: offsets up to {inwards:.3g} m inwards against a design"
            f" radius of {r.min():.3g} m from the pole; reduce rms_m or the number of modes"
        )
    packed[kernels.H_INNER] = inner
    return packed


__all__ = ["SEG_STRIDE", "Alignment", "RockWall", "WallHits"]
