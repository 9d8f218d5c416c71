"""Plain NumPy (and Python fractions) references of the tunnel kernels, for tests: slow,
written for clarity and from the geometry rather than from the packed tables.

- exact_sign, hit_triangles, cast_rays: the watertight ray-triangle test of
  _ray_kernels.py with exact rational arithmetic, every triangle tested.
- design_polar, field, wall_radius: the analytic wall of _wall_kernels.py from the
  profile's segments (derivatives by finite differences).
- cast_wall: the first crossing of a ray with the analytic wall by marching and
  bisection.
"""

from __future__ import annotations

import math
from fractions import Fraction
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from sprayarm.tunnel._polar import ray_hit

if TYPE_CHECKING:
    from sprayarm.tunnel.wall import RockWall

FloatArray = NDArray[np.float64]


def exact_sign(a: float, b: float, c: float, d: float) -> int:
    """The sign of a * b - c * d in exact rational arithmetic."""
    value = Fraction(a) * Fraction(b) - Fraction(c) * Fraction(d)
    return (value > 0) - (value < 0)


def _shear(direction: FloatArray) -> tuple[int, int, int, float, float, float]:
    kz = int(np.argmax(np.abs(direction)))
    kx, ky = (kz + 1) % 3, (kz + 2) % 3
    if direction[kz] < 0.0:
        kx, ky = ky, kx
    return kx, ky, kz, direction[kx] / direction[kz], direction[ky] / direction[kz], 1.0 / direction[kz]


def _tie(py: FloatArray, qy: FloatArray, px: FloatArray, qx: FloatArray) -> FloatArray:
    """Sign of an exactly-zero edge function once the point moves by (eps, eps^2)."""
    return np.where(py != qy, np.sign(py - qy), np.sign(qx - px))


def hit_triangles(origin: FloatArray, direction: FloatArray, triangles: FloatArray) -> FloatArray:
    """Distance t (units of |direction|) from the origin to each triangle (F, 9); NaN for
    a miss. Same rules as _ray_kernels.hit_triangle; exact signs from fractions."""
    kx, ky, kz, sx, sy, sz = _shear(direction)
    vertices = triangles.reshape(-1, 3, 3) - origin  # (F, 3 vertices, 3)
    x = vertices[:, :, kx] - sx * vertices[:, :, kz]  # (F, 3)
    y = vertices[:, :, ky] - sy * vertices[:, :, kz]
    z = sz * vertices[:, :, kz]
    # edge functions U = cross(C, B), V = cross(A, C), W = cross(B, A)
    pairs = ((2, 1), (0, 2), (1, 0))
    values = np.stack([x[:, p] * y[:, q] - y[:, p] * x[:, q] for p, q in pairs], axis=1)
    signs = np.sign(values)
    doubtful = np.abs(values) <= 4.0 * 2.0**-53 * np.stack(
        [np.abs(x[:, p] * y[:, q]) + np.abs(y[:, p] * x[:, q]) for p, q in pairs], axis=1
    )
    for f, e in zip(*np.nonzero(doubtful), strict=True):
        p, q = pairs[e]
        signs[f, e] = exact_sign(x[f, p], y[f, q], y[f, p], x[f, q])
    mixed = (signs < 0).any(axis=1) & (signs > 0).any(axis=1)
    orientation = np.sign(signs.sum(axis=1))
    ties = np.stack([_tie(y[:, p], y[:, q], x[:, p], x[:, q]) for p, q in pairs], axis=1)
    tie_fails = ((signs == 0) & (ties != orientation[:, None])).any(axis=1)
    hit = ~mixed & (orientation != 0) & ~tie_fails
    det = values.sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (values * z).sum(axis=1) / det
        normal = np.cross(vertices[:, 1] - vertices[:, 0], vertices[:, 2] - vertices[:, 0])
        plane_t = np.einsum("ij,ij->i", normal, vertices[:, 0]) / (normal @ direction)
    t = np.where((det != 0.0) & (np.sign(det) == orientation), t, plane_t)
    return np.where(hit, t, np.nan)


def cast_rays(
    origins: FloatArray, directions: FloatArray, triangles: FloatArray, max_distance: float = math.inf
) -> tuple[FloatArray, NDArray[np.int64], NDArray[np.int64]]:
    """(distance [m], triangle, crossings) of each ray: the closest hit in
    (0, max_distance) along the unit direction (inf and -1 for none) and the number of
    triangles crossed there."""
    distances = np.full(len(origins), np.inf)
    which = np.full(len(origins), -1, dtype=np.int64)
    crossings = np.zeros(len(origins), dtype=np.int64)
    for i, (origin, direction) in enumerate(zip(origins, directions, strict=True)):
        unit = direction / np.linalg.norm(direction)
        t = hit_triangles(origin, unit, triangles)
        inside = (t > 0.0) & (t < max_distance)
        crossings[i] = int(inside.sum())
        if inside.any():
            which[i] = int(np.flatnonzero(inside)[np.argmin(t[inside])])
            distances[i] = t[which[i]]
    return distances, which, crossings


def design_polar(
    wall: RockWall, theta: FloatArray, step: float = 1e-6, *, derivative: bool = True
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(r, dr/dtheta, s) of the design profile at wall angles theta, from the segments of
    the polar chain (dr by central differences; NaN unless derivative)."""
    theta = np.asarray(theta, dtype=np.float64)
    wrapped = (theta + math.pi) % (2.0 * math.pi) - math.pi
    starts = np.cumsum([0.0] + [segment.length_m for segment in wall.chain.segments])

    def radius_and_s(angle: float) -> tuple[float, float]:
        """The segment the ray meets within its length (the least outside of them)."""
        best = (math.inf, math.nan, math.nan)
        for k, segment in enumerate(wall.chain.segments):
            r, along = ray_hit(segment, wall.pole, angle)
            if not r > 0.0:
                continue
            outside = max(-along, along - segment.length_m, 0.0)
            if outside < best[0]:
                best = (outside, r, starts[k] + along)
        return best[1], best[2]

    r = np.empty(wrapped.size)
    s = np.empty(wrapped.size)
    dr = np.empty(wrapped.size)
    for i, angle in enumerate(wrapped.ravel()):
        r[i], s[i] = radius_and_s(float(angle))
        if derivative:
            dr[i] = (radius_and_s(float(angle) + step)[0] - radius_and_s(float(angle) - step)[0]) / (
                2.0 * step
            )
        else:
            dr[i] = math.nan
    shape = wrapped.shape
    return r.reshape(shape), dr.reshape(shape), s.reshape(shape)


def field(wall: RockWall, x: FloatArray, s: FloatArray) -> FloatArray:
    """The offset field delta(x, s) (before the road taper)."""
    amplitude, kx, ks, phase = wall.modes.T
    arguments = np.multiply.outer(np.asarray(x), kx) + np.multiply.outer(np.asarray(s), ks) + phase
    return np.asarray(wall.roughness.mean_m + (amplitude * np.cos(arguments)).sum(axis=-1))


def wall_radius(wall: RockWall, x: FloatArray, theta: FloatArray) -> FloatArray:
    """R(x, theta) = r + w delta, w the smoothstep over road_taper_m above the road."""
    x, theta = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(theta, dtype=np.float64))
    r, _, s = design_polar(wall, theta, derivative=False)
    taper = wall.roughness.road_taper_m
    if taper is None:
        weight = np.ones_like(r)
    else:
        u = np.clip((wall.pole[1] + r * np.cos(theta)) / taper, 0.0, 1.0)
        weight = u * u * (3.0 - 2.0 * u)
    return np.asarray(r + weight * field(wall, x, s))


def cast_wall(
    wall: RockWall, origin: FloatArray, direction: FloatArray, *, step_m: float = 0.02, reach_m: float = 20.0
) -> float:
    """Distance [m] along the unit direction to the first crossing of the analytic wall
    (face and start ignored), by marching at step_m and bisecting; inf for none within
    reach_m."""
    unit = np.asarray(direction, dtype=np.float64) / np.linalg.norm(direction)
    origin = np.asarray(origin, dtype=np.float64)

    def level(t: FloatArray) -> FloatArray:
        points = origin + np.multiply.outer(t, unit)
        relative = points[..., 1:] - wall.pole
        rho = np.hypot(relative[..., 0], relative[..., 1])
        return np.asarray(
            rho - wall_radius(wall, points[..., 0], np.arctan2(relative[..., 0], relative[..., 1]))
        )

    ts = np.arange(0.0, reach_m, step_m)
    values = level(ts)
    outside = np.flatnonzero(values >= 0.0)
    if len(outside) == 0:
        return math.inf
    lo, hi = float(ts[outside[0] - 1]), float(ts[outside[0]])
    while hi - lo > 1e-12:
        mid = 0.5 * (lo + hi)
        if level(np.array([mid]))[0] < 0.0:
            lo = mid
        else:
            hi = mid
    return hi
