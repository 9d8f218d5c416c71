"""Compiled kernels of the analytic rock wall (Numba, cached); NumPy reference in
reference.py, the tests hold the two together.

The wall in polar form about the pole (py, pz), at station x and wall angle theta
(direction u = (sin theta, cos theta) in (y, z), see _polar.py):

    R(x, theta) = r(theta) + w(theta) delta(x, s(theta))

r the design radius, s the design arc length, w the road taper, delta the offset field
(roughness.py). The wall point is (x, py + R sin theta, pz + R cos theta). With
F = rho - R(x, theta), the gradient is (-R_x, u - (R_theta / rho) t), t = (cos theta,
-sin theta); the inward normal (into the tunnel) is -grad F / |grad F|.

Packed layout (`pack_wall` in wall.py):
    packed[0..HEADER)   see the H_* indices below
    then n segment rows of SEG_STRIDE (_polar.py), then M mode rows
    [amplitude, kx, ks, phase] (roughness.py), then B bounds of |R_theta| [m/rad], one
    per wall-angle bin of width 2 pi / B from -pi

The ray search is sphere tracing with a local Lipschitz bound of F: a step of length
dt <= rho sin(2 pi STEP_BINS / B) turns the wall angle by at most STEP_BINS bins and keeps
rho >= (1 - sin(...)) rho, so |dF/dt| <= sqrt(1 + lip_x^2 + (max |R_theta| / rho)^2) over
the bins within reach; then Newton's method, bracketed.

The batch kernels (wall_eval_kernel, wall_radius_kernel, wall_cast_kernel) run without
the interpreter lock: the live controller's scanner thread calls them (a measuring run's
plan evaluates the wall for about 10 ms) while the tick's thread needs the lock.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from sprayarm._jit import njit_on_first_call
from sprayarm.tunnel._polar import SEG_STRIDE

H_SEGMENTS, H_MODES, H_POLE_Y, H_POLE_Z, H_PERIMETER, H_MEAN = 0, 1, 2, 3, 4, 5
H_TAPER, H_ROAD_Z, H_START, H_FACE, H_CLOSED_START = 6, 7, 8, 9, 10
H_LIP_X, H_INNER, H_BINS = 11, 13, 14
HEADER = 16
MODE_STRIDE = 4
LINE_CODE = 0.0

# surfaces of a hit
WALL = 0
FACE = 1
START = 2
MISS = 3  # nothing within the distance, or out through the open start of the tunnel
OUTSIDE = 4  # the ray starts outside the tunnel
NOT_CONVERGED = 5  # a grazing ray the root search gave up on

OK = 0
BAD_SHAPE = 1

#: Sphere tracing hands over to the bracketed Newton search within this of the wall [m].
NEAR_M = 1e-4
MAX_STEPS = 20_000
STEP_BINS = 2
MAX_NEWTON = 200
#: |F| [m] taken as on the wall.
ROOT_TOL_M = 1e-12
#: Longest Newton step before the root is bracketed [m].
MAX_NEWTON_STEP_M = 0.01

I64 = nb.int64
F64 = nb.float64
F1 = nb.float64[::1]
F2 = nb.float64[:, ::1]
I1 = nb.int64[::1]
IN1 = nb.types.Array(nb.float64, 1, "C", readonly=True)
IN2 = nb.types.Array(nb.float64, 2, "C", readonly=True)

TWO_PI = 2.0 * math.pi


@nb.njit(cache=True)
def design_at(theta, packed):  # type: ignore[no-untyped-def]
    """(r, dr/dtheta, s) of the design profile at wall angle theta (any real)."""
    n_seg = int(packed[H_SEGMENTS])
    py, pz = packed[H_POLE_Y], packed[H_POLE_Z]
    th = theta - TWO_PI * math.floor((theta + math.pi) / TWO_PI)
    lo, hi = 0, n_seg - 1
    while lo < hi:  # the last segment starting at or before th
        mid = (lo + hi + 1) // 2
        if packed[HEADER + SEG_STRIDE * mid + 1] <= th:
            lo = mid
        else:
            hi = mid - 1
    b = HEADER + SEG_STRIDE * lo
    su, cu = math.sin(th), math.cos(th)  # u = (su, cu), du/dtheta = (cu, -su)
    if packed[b] == LINE_CODE:
        ay, az = packed[b + 4] - py, packed[b + 5] - pz
        ey, ez = packed[b + 6], packed[b + 7]
        across = su * ez - cu * ey  # cross(u, e)
        r = (ay * ez - az * ey) / across
        along = (ay * cu - az * su) / across
        dr = -r * (cu * ez + su * ey) / across
        return r, dr, packed[b + 2] + along
    cy, cz, radius, psi0, sign = packed[b + 4], packed[b + 5], packed[b + 6], packed[b + 7], packed[b + 8]
    length = packed[b + 3]
    dy, dz = py - cy, pz - cz
    half_b = su * dy + cu * dz
    disc = half_b * half_b - (dy * dy + dz * dz - radius * radius)
    root = math.sqrt(disc) if disc > 0.0 else 0.0
    best_r, best_along, best_out = -half_b + root, 0.0, math.inf
    for k in range(2):
        r = -half_b + root if k == 0 else -half_b - root
        qy, qz = dy + r * su, dz + r * cu
        along = ((math.atan2(qz, qy) - psi0) * sign) % TWO_PI
        if along * radius > length and along > math.pi + 0.5 * length / radius:
            along -= TWO_PI
        along *= radius
        out = max(-along, along - length, 0.0)
        if r > 0.0 and out < best_out:
            best_r, best_along, best_out = r, along, out
    r = best_r
    qy, qz = dy + r * su, dz + r * cu
    dr = -r * (qy * cu - qz * su) / (qy * su + qz * cu)
    return r, dr, packed[b + 2] + best_along


@nb.njit(cache=True)
def taper_at(theta, r, dr, packed):  # type: ignore[no-untyped-def]
    """(w, dw/dtheta): the offset's fade-in over the height packed[H_TAPER] above the road."""
    taper = packed[H_TAPER]
    if taper <= 0.0:
        return 1.0, 0.0
    c, s = math.cos(theta), math.sin(theta)
    u = (packed[H_POLE_Z] + r * c - packed[H_ROAD_Z]) / taper
    if u <= 0.0:
        return 0.0, 0.0
    if u >= 1.0:
        return 1.0, 0.0
    return u * u * (3.0 - 2.0 * u), 6.0 * u * (1.0 - u) / taper * (dr * c - r * s)


@nb.njit(cache=True)
def field_at(x, s, packed):  # type: ignore[no-untyped-def]
    """(delta, d delta/dx, d delta/ds) of the offset field."""
    n_seg, n_modes = int(packed[H_SEGMENTS]), int(packed[H_MODES])
    base = HEADER + SEG_STRIDE * n_seg
    value, d_x, d_s = packed[H_MEAN], 0.0, 0.0
    for k in range(n_modes):
        m = base + MODE_STRIDE * k
        a, kx, ks = packed[m], packed[m + 1], packed[m + 2]
        arg = kx * x + ks * s + packed[m + 3]
        c, sn = math.cos(arg), math.sin(arg)
        value += a * c
        d_x -= a * kx * sn
        d_s -= a * ks * sn
    return value, d_x, d_s


@nb.njit(cache=True)
def field_value_at(x, s, packed):  # type: ignore[no-untyped-def]
    """delta alone."""
    n_seg, n_modes = int(packed[H_SEGMENTS]), int(packed[H_MODES])
    base = HEADER + SEG_STRIDE * n_seg
    value = packed[H_MEAN]
    for k in range(n_modes):
        m = base + MODE_STRIDE * k
        value += packed[m] * math.cos(packed[m + 1] * x + packed[m + 2] * s + packed[m + 3])
    return value


@nb.njit(cache=True)
def wall_at(x, theta, packed):  # type: ignore[no-untyped-def]
    """(r, dr, s, R, R_x, R_theta) at station x and wall angle theta."""
    r, dr, s = design_at(theta, packed)
    w, dw = taper_at(theta, r, dr, packed)
    if w == 0.0 and dw == 0.0:
        return r, dr, s, r, 0.0, dr
    value, d_x, d_s = field_at(x, s, packed)
    s_dot = math.sqrt(r * r + dr * dr)
    return r, dr, s, r + w * value, w * d_x, dr + dw * value + w * d_s * s_dot


@nb.njit(cache=True)
def wall_radius_at(x, theta, packed):  # type: ignore[no-untyped-def]
    """R alone."""
    r, dr, s = design_at(theta, packed)
    w, _ = taper_at(theta, r, dr, packed)
    if w == 0.0:
        return r
    return r + w * field_value_at(x, s, packed)


@njit_on_first_call(I64(IN1, IN1, IN1, F2), live=True, parallel=True, nogil=True)
def wall_eval_kernel(stations, angles, packed, out):  # type: ignore[no-untyped-def]
    """Rows [r, dr/dtheta, s, R, R_x, R_theta] (N, 6) at N (station, angle) pairs."""
    n = stations.shape[0]
    if angles.shape[0] != n or out.shape[0] != n or out.shape[1] != 6:
        return BAD_SHAPE
    for i in nb.prange(n):
        r, dr, s, radius, r_x, r_t = wall_at(stations[i], angles[i], packed)
        out[i, 0], out[i, 1], out[i, 2] = r, dr, s
        out[i, 3], out[i, 4], out[i, 5] = radius, r_x, r_t
    return OK


@njit_on_first_call(I64(IN1, IN1, IN1, F2), live=True, parallel=True, nogil=True)
def wall_radius_kernel(stations, angles, packed, out):  # type: ignore[no-untyped-def]
    """Rows [r, R] (N, 2) at N (station, angle) pairs: wall_eval_kernel's columns 0 and 3
    for half the work."""
    n = stations.shape[0]
    if angles.shape[0] != n or out.shape[0] != n or out.shape[1] != 2:
        return BAD_SHAPE
    for i in nb.prange(n):
        theta = angles[i]
        r, dr, s = design_at(theta, packed)
        w, _ = taper_at(theta, r, dr, packed)
        out[i, 0] = r
        out[i, 1] = r if w == 0.0 else r + w * field_value_at(stations[i], s, packed)
    return OK


@nb.njit(cache=True)
def _level(px, py, pz, packed):  # type: ignore[no-untyped-def]
    """(F = rho - R, rho, theta) at a point."""
    ry, rz = py - packed[H_POLE_Y], pz - packed[H_POLE_Z]
    rho = math.sqrt(ry * ry + rz * rz)
    theta = math.atan2(ry, rz)
    return rho - wall_radius_at(px, theta, packed), rho, theta


@nb.njit(cache=True)
def _gradient(px, theta, rho, packed):  # type: ignore[no-untyped-def]
    """grad F at a point (x, theta, rho)."""
    _, _, _, _, r_x, r_t = wall_at(px, theta, packed)
    su, cu = math.sin(theta), math.cos(theta)
    k = r_t / rho
    return -r_x, su - k * cu, cu + k * su


@nb.njit(cache=True)
def _safe_step(level, rho, theta, packed):  # type: ignore[no-untyped-def]
    """A step along any ray from a point inside (F = level < 0) that cannot cross the wall."""
    bins = int(packed[H_BINS])
    base = HEADER + SEG_STRIDE * int(packed[H_SEGMENTS]) + MODE_STRIDE * int(packed[H_MODES])
    here = int((theta + math.pi) / TWO_PI * bins)
    bound_t = 0.0
    for k in range(here - STEP_BINS - 1, here + STEP_BINS + 2):
        bound_t = max(bound_t, packed[base + k % bins])
    reach = math.sin(TWO_PI * STEP_BINS / bins)
    lip_x = packed[H_LIP_X]
    slope = math.sqrt(1.0 + lip_x * lip_x + (bound_t / ((1.0 - reach) * rho)) ** 2)
    return min(-level / slope, reach * rho)


@nb.njit(cache=True)
def _cast_one(ox, oy, oz, dx, dy, dz, max_distance, packed):  # type: ignore[no-untyped-def]
    """(t, surface) of one ray, unit direction; t = NaN unless surface is WALL, FACE or START."""
    x_start, x_face = packed[H_START], packed[H_FACE]
    py, pz = packed[H_POLE_Y], packed[H_POLE_Z]
    inner = packed[H_INNER]
    level, rho, theta = _level(ox, oy, oz, packed)
    if not (x_start <= ox <= x_face) or not level < 0.0:
        return math.nan, OUTSIDE
    t_plane, plane = math.inf, MISS
    if dx > 0.0:
        t_plane, plane = (x_face - ox) / dx, FACE
    elif dx < 0.0:
        t_plane = (x_start - ox) / dx
        plane = START if packed[H_CLOSED_START] != 0.0 else MISS
    t_end = min(t_plane, max_distance)
    ey, ez = oy - py, oz - pz
    a = dy * dy + dz * dz
    t = 0.0
    for _ in range(MAX_STEPS):
        if t > t_end:
            break
        if rho < inner:  # inside the inner cylinder: skip to where the ray leaves it
            if a == 0.0:
                t = math.inf
                break
            b = ey * dy + ez * dz
            c = ey * ey + ez * ez - inner * inner
            exit_t = (-b + math.sqrt(max(b * b - a * c, 0.0))) / a
            t = max(t, exit_t) * (1.0 + 1e-15) + 1e-12
            level, rho, theta = _level(ox + t * dx, oy + t * dy, oz + t * dz, packed)
            continue
        if level > -NEAR_M:
            break
        t += _safe_step(level, rho, theta, packed)
        level, rho, theta = _level(ox + t * dx, oy + t * dy, oz + t * dz, packed)
    else:
        return math.nan, NOT_CONVERGED
    if t > t_end:
        if t_plane <= max_distance and plane != MISS:
            return t_plane, plane
        return math.nan, MISS
    # Newton, bracketed once a point outside is found: lo inside (F < 0), hi outside
    lo, hi = t, math.inf
    for _ in range(MAX_NEWTON):
        px, ppy, ppz = ox + t * dx, oy + t * dy, oz + t * dz
        level, rho, theta = _level(px, ppy, ppz, packed)
        if level < 0.0:
            lo = t
        else:
            hi = t
        if abs(level) <= ROOT_TOL_M:
            hi = t
            break
        if hi - lo <= ROOT_TOL_M * (1.0 + t):
            break
        gx, gy, gz = _gradient(px, theta, rho, packed)
        slope = gx * dx + gy * dy + gz * dz
        if hi == math.inf:  # not bracketed: Newton forward, at most MAX_NEWTON_STEP_M
            safe = _safe_step(level, rho, theta, packed)
            t += max(min(-level / slope, MAX_NEWTON_STEP_M), safe) if slope > 0.0 else safe
        else:
            guess = t - level / slope if slope != 0.0 else math.nan
            t = guess if lo < guess < hi else 0.5 * (lo + hi)
        if t > t_end:
            break
    else:
        if hi == math.inf:
            return math.nan, NOT_CONVERGED
    if t > t_end or hi > t_end:
        if t_plane <= max_distance and plane != MISS:
            return t_plane, plane
        return math.nan, MISS
    return hi, WALL


@njit_on_first_call(I64(IN2, IN2, F64, IN1, F1, F2, F2, I1), live=True, parallel=True, nogil=True)
def wall_cast_kernel(  # type: ignore[no-untyped-def]
    origins, directions, max_distance, packed, distance_out, points_out, normals_out, surface_out
):
    """First hit of N rays (origins, directions (N, 3), any length) with the analytic
    wall and the face (and the start when closed): distance [m] along the unit
    direction, point, inward unit normal and surface code (WALL, FACE, START, MISS,
    OUTSIDE, NOT_CONVERGED); NaN where there is no hit."""
    n = origins.shape[0]
    if (
        origins.shape[1] != 3
        or directions.shape[0] != n
        or directions.shape[1] != 3
        or distance_out.shape[0] != n
        or points_out.shape[0] != n
        or normals_out.shape[0] != n
        or surface_out.shape[0] != n
    ):
        return BAD_SHAPE
    for i in nb.prange(n):
        dx, dy, dz = directions[i, 0], directions[i, 1], directions[i, 2]
        norm = math.sqrt(dx * dx + dy * dy + dz * dz)
        if not norm > 0.0 or not math.isfinite(norm):
            t, surface = math.nan, OUTSIDE
        else:
            dx, dy, dz = dx / norm, dy / norm, dz / norm
            t, surface = _cast_one(
                origins[i, 0], origins[i, 1], origins[i, 2], dx, dy, dz, max_distance, packed
            )
        distance_out[i] = t
        surface_out[i] = surface
        if surface > START:
            for k in range(3):
                points_out[i, k] = math.nan
                normals_out[i, k] = math.nan
            continue
        px, py, pz = origins[i, 0] + t * dx, origins[i, 1] + t * dy, origins[i, 2] + t * dz
        points_out[i, 0], points_out[i, 1], points_out[i, 2] = px, py, pz
        if surface == WALL:
            ry, rz = py - packed[H_POLE_Y], pz - packed[H_POLE_Z]
            rho = math.sqrt(ry * ry + rz * rz)
            gx, gy, gz = _gradient(px, math.atan2(ry, rz), rho, packed)
            g = math.sqrt(gx * gx + gy * gy + gz * gz)
            normals_out[i, 0], normals_out[i, 1], normals_out[i, 2] = -gx / g, -gy / g, -gz / g
        else:
            normals_out[i, 0] = -1.0 if surface == FACE else 1.0
            normals_out[i, 1] = 0.0
            normals_out[i, 2] = 0.0
    return OK


__all__ = [
    "FACE",
    "HEADER",
    "MISS",
    "MODE_STRIDE",
    "NOT_CONVERGED",
    "OUTSIDE",
    "START",
    "WALL",
    "np",
    "wall_cast_kernel",
    "wall_eval_kernel",
    "wall_radius_kernel",
]
