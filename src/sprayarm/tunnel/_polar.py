"""A profile seen from a pole inside it: the design radius r(theta) of the polar form
and the table the wall kernels read.

theta is the wall angle of the profile's orientation: direction (sin theta, cos theta)
in (y, z) from the pole, 0 up, +pi/2 towards +y, -pi straight down. The profile must be
star-shaped about the pole: every ray from the pole meets it once, at an angle of at
least MIN_RAY_ANGLE_DEG to the curve.

Segment rows of the table (SEG_STRIDE numbers, from theta = -pi upwards):
    0 kind (LINE, ARC)   1 theta at the start   2 arc length s at the start [m]
    3 length [m]         4, 5 line: start (y, z) | arc: centre (y, z)
    6, 7 line: unit direction (y, z) | arc: radius [m], start angle psi0 [rad]
    8 arc: sign of the sweep          9 theta at the end
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError
from sprayarm.tunnel._curve import ARC, LINE, Profile, Segment

SEG_STRIDE = 10
#: Smallest angle between a ray from the pole and the profile [deg].
MIN_RAY_ANGLE_DEG = 2.0
_SAMPLES = 64


def _cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.asarray(a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0])


def _check_star(profile: Profile, pole: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unwrapped theta at _SAMPLES + 1 points of every segment, shape (n, _SAMPLES + 1);
    raises InputError when the profile is not star-shaped about the pole."""
    thetas = []
    limit = math.sin(math.radians(MIN_RAY_ANGLE_DEG))
    for k, segment in enumerate(profile.segments):
        points, tangents = segment.points(np.linspace(0.0, segment.length_m, _SAMPLES + 1))
        relative = points - pole
        rho = np.hypot(relative[:, 0], relative[:, 1])
        # d theta / ds = -cross(relative, tangent) / rho^2 > 0 in the profile's orientation
        sine = -_cross(relative, tangents) / np.maximum(rho, 1e-300)
        if not (rho > 1e-6).all() or not (sine >= limit).all():
            worst = int(np.argmin(np.where(rho > 1e-6, sine, -np.inf)))
            raise InputError(
                f"profile {profile.name!r}: not star-shaped about the pole {pole.tolist()}: segment {k} at"
                f" {points[worst].round(4).tolist()} is seen at"
                f" {math.degrees(math.asin(np.clip(sine[worst], -1, 1))):.2f}"
                f" deg from the ray (at least {MIN_RAY_ANGLE_DEG:g} deg needed); choose another pole"
            )
        thetas.append(np.arctan2(relative[:, 0], relative[:, 1]))
    flat = np.unwrap(np.concatenate(thetas))
    total = flat[-1] - flat[0] + _angle_step(thetas[-1][-1], thetas[0][0])
    if abs(total - 2.0 * math.pi) > 1e-6:
        raise InputError(
            f"profile {profile.name!r}: turns {math.degrees(total):.1f} deg about the pole {pole.tolist()};"
            " the pole must lie inside the profile"
        )
    return flat.reshape(len(profile.segments), _SAMPLES + 1)


def _angle_step(a: float, b: float) -> float:
    return (b - a + math.pi) % (2.0 * math.pi) - math.pi


def ray_hit(segment: Segment, pole: NDArray[np.float64], theta: float) -> tuple[float, float]:
    """(radius r from the pole, distance along the segment) where the ray at theta meets
    the segment's line or circle (NaN when it does not)."""
    u = np.array([math.sin(theta), math.cos(theta)])
    if segment.kind == LINE:
        start = np.array(segment.start)
        direction = (np.array(segment.end) - start) / segment.length_m
        across = float(_cross(u, direction))
        if across == 0.0:
            return math.nan, math.nan
        offset = start - pole
        return float(_cross(offset, direction)) / across, float(_cross(offset, u)) / across
    centre = np.array(segment.centre)
    d = pole - centre
    b = float(u @ d)
    disc = b * b - (float(d @ d) - segment.radius_m**2)
    if disc < 0.0:
        return math.nan, math.nan
    best = (math.nan, math.nan, math.inf)
    for r in (-b + math.sqrt(disc), -b - math.sqrt(disc)):
        q = d + r * u
        along = (math.atan2(q[1], q[0]) - segment.start_angle_rad) * math.copysign(1.0, segment.sweep_rad)
        along = along % (2.0 * math.pi)
        if along > abs(segment.sweep_rad) and along > math.pi + abs(segment.sweep_rad) / 2.0:
            along -= 2.0 * math.pi
        outside = max(-along, along - abs(segment.sweep_rad), 0.0)
        if r > 0.0 and outside < best[2]:
            best = (r, along * segment.radius_m, outside)
    return best[0], best[1]


def _split(segment: Segment, distance: float) -> tuple[Segment, Segment]:
    point = segment.points(np.array([distance]))[0][0]
    split = (float(point[0]), float(point[1]))
    if segment.kind == LINE:
        return Segment(LINE, segment.start, split), Segment(LINE, split, segment.end)
    first = math.copysign(distance / segment.radius_m, segment.sweep_rad)
    return (
        Segment(ARC, segment.start, split, segment.centre, segment.radius_m, first),
        Segment(ARC, split, segment.end, segment.centre, segment.radius_m, segment.sweep_rad - first),
    )


def polar_chain(profile: Profile, pole: NDArray[np.float64]) -> Profile:
    """The profile's segments reordered (and one split) to start straight below the pole
    (theta = -pi); raises InputError unless the profile is star-shaped about the pole."""
    thetas = _check_star(profile, pole)
    start = float(thetas[0, 0])
    target = start + (math.pi - start) % (2.0 * math.pi)  # the first theta = pi (mod 2 pi) on the way
    k = min(int(np.searchsorted(thetas[:, -1], target, side="left")), len(profile.segments) - 1)
    segment = profile.segments[k]
    _, distance = ray_hit(segment, pole, -math.pi)
    segments = list(profile.segments)
    if not math.isfinite(distance) or distance <= 1e-12:
        ordered = segments[k:] + segments[:k]
    elif distance >= segment.length_m - 1e-12:
        ordered = segments[k + 1 :] + segments[: k + 1]
    else:
        first, second = _split(segment, distance)
        ordered = [second, *segments[k + 1 :], *segments[:k], first]
    return Profile(profile.name, tuple(ordered), profile.source)


def segment_table(chain: Profile, pole: NDArray[np.float64]) -> NDArray[np.float64]:
    """The (n, SEG_STRIDE) table of a chain from polar_chain."""
    rows = np.zeros((len(chain.segments), SEG_STRIDE))
    theta = -math.pi
    s = 0.0
    for k, segment in enumerate(chain.segments):
        row = rows[k]
        row[0], row[1], row[2], row[3] = segment.kind, theta, s, segment.length_m
        if segment.kind == LINE:
            direction = (np.array(segment.end) - np.array(segment.start)) / segment.length_m
            row[4:6], row[6:8] = segment.start, direction
        else:
            row[4:6] = segment.centre
            row[6], row[7], row[8] = (
                segment.radius_m,
                segment.start_angle_rad,
                math.copysign(1.0, segment.sweep_rad),
            )
        end = np.array(segment.end) - pole
        theta += (
            (math.atan2(end[0], end[1]) - theta) % (2.0 * math.pi) if k < len(chain.segments) - 1 else 0.0
        )
        row[9] = theta if k < len(chain.segments) - 1 else math.pi
        s += segment.length_m
    return rows
