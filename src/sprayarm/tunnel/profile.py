"""Tunnel cross-sections in the (y, z) plane of frame O: builders and the Norwegian road
tunnel profiles.

Builders: `circular_profile` (TBM), `horseshoe_profile` (vertical walls and a half-circle
crown), `two_radius_profile` and `t_profile` (T8.5 to T14.0). A polyline from a CSV file:
`sprayarm.tunnel.load_profile_csv`. The curve itself (`Profile`, `Segment`) and its
orientation are described in _curve.py.

How the T-profile table (process.md: X, Yv, Rv, Yh, Rh) is read, checked numerically
(tests/test_tunnel_profile.py):

- X is the horizontal distance between the two wall-arc centres: each centre is X/2 from
  the axis, at height Yv; the crown arc of radius Rh is centred on the axis at Yh; the
  road is at z = 0. With that reading every row closes: the width at the road,
  2 (X/2 + sqrt(Rv^2 - Yv^2)), is the name of the profile to 0.8 mm (8.5000, 9.5008,
  10.5008, 12.5008, 14.0008 m), and the centre distance is |Rh - Rv| (the wall circle
  touches the crown circle) to 1.4 mm (T8.5), 0.01 mm (T9.5), 0.37, 0.51 and 0.25 mm.
- The side follows from the touching: for T9.5 to T14.0 Rh > Rv and each wall centre lies
  on its own wall's side; for T8.5 Rh < Rv (4.50 < 4.79 m), the crown circle lies inside
  the wall circle and each wall centre lies on the opposite side (the centres cross).
- Readings that do not fit: "X from the axis, opposite side" gives road widths of 8.10,
  8.15, 6.15, 2.15 and -0.85 m; "X from the axis, own side" 9.71, 9.95, 11.95, 15.95 and
  18.95 m; both miss the touching by 0.15 to 1.9 m.
- The arcs are joined where the circles meet: near the touching point, with a kink of
  0.3 to 0.5 deg from the rounding of the table (T8.5, T10.5, T12.5, T14.0). T9.5's circles
  miss each other by 0.01 mm; its arcs end at the touching point (same tangent) and a
  radial step of 0.01 mm closes the chain.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from sprayarm.errors import InputError
from sprayarm.tunnel._curve import ARC, LINE, Join, Profile, Segment, arc, line

#: Largest miss [m] between the wall and crown circles of a two-radius profile that is
#: still read as touching (the table's rounding gives at most 1.4 mm).
TWO_RADIUS_TOL_M = 0.005


class TProfileRow(NamedTuple):
    """One row of the Norwegian T-profile table [m] (process.md)."""

    width_m: float
    x_m: float  # distance between the two wall-arc centres
    yv_m: float  # height of the wall-arc centres
    rv_m: float  # wall radius
    yh_m: float  # height of the crown-arc centre (on the axis)
    rh_m: float  # crown radius


T_PROFILES: dict[str, TProfileRow] = {
    "T8.5": TProfileRow(8.5, 0.402, 1.77, 4.79, 1.981, 4.500),
    "T9.5": TProfileRow(9.5, 0.450, 1.57, 4.79, 1.213, 5.212),
    "T10.5": TProfileRow(10.5, 1.450, 1.57, 4.79, 0.664, 5.950),
    "T12.5": TProfileRow(12.5, 3.450, 1.57, 4.79, -0.466, 7.458),
    "T14.0": TProfileRow(14.0, 4.950, 1.57, 4.79, -1.294, 8.575),
}


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise InputError(f"{name}: {value!r}; must be a positive finite length [m]")
    return value


def _clockwise_sweep(from_rad: float, to_rad: float) -> float:
    """Signed sweep from one angle to another going clockwise, in (-2 pi, 0]."""
    return -((from_rad - to_rad) % (2.0 * math.pi))


def _clockwise_arc(centre: tuple[float, float], radius: float, start: np.ndarray, end: np.ndarray) -> Segment:
    psi0 = math.atan2(start[1] - centre[1], start[0] - centre[0])
    psi1 = math.atan2(end[1] - centre[1], end[0] - centre[0])
    # the given end points exactly, so that the chain closes bit for bit
    return Segment(
        ARC,
        (float(start[0]), float(start[1])),
        (float(end[0]), float(end[1])),
        (float(centre[0]), float(centre[1])),
        float(radius),
        _clockwise_sweep(psi0, psi1),
    )


def circular_profile(diameter_m: float, centre_height_m: float, *, name: str | None = None) -> Profile:
    """A circle of the given diameter, centre on the tunnel axis at `centre_height_m`
    above the road, cut by the road at z = 0 (which must cross the circle)."""
    radius = _positive("diameter_m", diameter_m) / 2.0
    height = float(centre_height_m)
    if not abs(height) < radius:
        raise InputError(
            f"centre_height_m: {height!r}; the road (z = 0) must cut the circle: |h| < {radius:g} m"
        )
    half = math.sqrt(radius * radius - height * height)
    right, left = np.array([-half, 0.0]), np.array([half, 0.0])
    crown = _clockwise_arc((0.0, height), radius, right, left)
    return Profile(
        name or f"circle D{diameter_m:g} h{height:g}",
        (crown, line(crown.end, crown.start)),
        f"circular_profile(diameter_m={diameter_m!r}, centre_height_m={centre_height_m!r})",
    )


def horseshoe_profile(width_m: float, wall_height_m: float, *, name: str | None = None) -> Profile:
    """Vertical walls of `wall_height_m` and a half-circle crown of diameter `width_m`."""
    half = _positive("width_m", width_m) / 2.0
    wall = _positive("wall_height_m", wall_height_m)
    crown = _clockwise_arc((0.0, wall), half, np.array([-half, wall]), np.array([half, wall]))
    return Profile(
        name or f"horseshoe W{width_m:g} H{wall_height_m:g}",
        (
            line((-half, 0.0), (-half, wall)),
            crown,
            line((half, wall), (half, 0.0)),
            line((half, 0.0), (-half, 0.0)),
        ),
        f"horseshoe_profile(width_m={width_m!r}, wall_height_m={wall_height_m!r})",
    )


def _circle_meeting(
    wall_centre: np.ndarray, wall_radius: float, crown_centre: np.ndarray, crown_radius: float
) -> tuple[np.ndarray, np.ndarray, float]:
    """(end of the right wall arc, start of the crown arc, miss [m]) of the right-hand
    join; the two points are the same where the circles meet."""
    large, small = (crown_centre, wall_centre) if crown_radius > wall_radius else (wall_centre, crown_centre)
    distance = float(np.linalg.norm(small - large))
    miss = distance - abs(crown_radius - wall_radius)
    if distance == 0.0 or abs(miss) > TWO_RADIUS_TOL_M:
        raise InputError(
            f"two-radius profile: the wall circle (centre {wall_centre.tolist()}, R {wall_radius:g})"
            f" and the crown circle (centre {crown_centre.tolist()}, R {crown_radius:g}) are"
            f" {distance:.4f} m apart, not |Rh - Rv| = {abs(crown_radius - wall_radius):.4f} m"
            f" (tolerance {TWO_RADIUS_TOL_M:g} m): they do not touch"
        )
    direction = (small - large) / distance  # from the larger centre towards the touching point
    if direction[0] >= 0.0:
        raise InputError(
            "two-radius profile: the right wall circle touches the crown circle on the left side;"
            " check the side of X"
        )
    if miss < 0.0:  # one circle inside the other: end both arcs at the touching point
        return wall_centre + wall_radius * direction, crown_centre + crown_radius * direction, miss
    # the circles cross near the touching point: the crossing closer to it
    along = (wall_radius**2 - crown_radius**2 + distance**2) / (2.0 * distance)
    across = math.sqrt(max(wall_radius**2 - along**2, 0.0))
    axis = (crown_centre - wall_centre) / distance
    normal = np.array([-axis[1], axis[0]])
    touching = large + max(wall_radius, crown_radius) * direction
    crossings = [wall_centre + along * axis + sign * across * normal for sign in (1.0, -1.0)]
    point = min(crossings, key=lambda p: float(np.linalg.norm(p - touching)))
    return point, point, miss


def two_radius_profile(
    centre_separation_m: float,
    wall_centre_height_m: float,
    wall_radius_m: float,
    crown_centre_height_m: float,
    crown_radius_m: float,
    *,
    name: str | None = None,
    source: str = "",
) -> Profile:
    """Two wall arcs of radius Rv, centres `centre_separation_m` (X) apart at height Yv,
    a crown arc of radius Rh centred on the axis at height Yh, the road at z = 0.

    Each wall centre lies X/2 from the axis, on its own wall's side when Rh > Rv and on
    the opposite side when Rh < Rv (so that the wall and crown circles touch). The arcs
    are joined where the circles meet (module docstring).
    """
    separation = float(centre_separation_m)
    if not (math.isfinite(separation) and separation >= 0.0):
        raise InputError(f"centre_separation_m: {separation!r}; must be a finite length >= 0 [m]")
    yv, yh = float(wall_centre_height_m), float(crown_centre_height_m)
    rv, rh = _positive("wall_radius_m", wall_radius_m), _positive("crown_radius_m", crown_radius_m)
    if not (math.isfinite(yv) and math.isfinite(yh)):
        raise InputError(f"centre heights: Yv = {yv!r}, Yh = {yh!r}; must be finite [m]")
    if rh == rv:
        raise InputError("two-radius profile: Rh = Rv is one circle; use circular_profile")
    if not abs(yv) < rv:
        raise InputError(
            f"wall_centre_height_m: {yv!r}; the road (z = 0) must cut the wall circle: |Yv| < Rv"
        )
    side = 1.0 if rh > rv else -1.0
    wall_centre = np.array([-side * separation / 2.0, yv])
    crown_centre = np.array([0.0, yh])
    corner = np.array([wall_centre[0] - math.sqrt(rv * rv - yv * yv), 0.0])
    wall_end, crown_start, miss = _circle_meeting(wall_centre, rv, crown_centre, rh)
    mirror = np.array([-1.0, 1.0])
    right_wall = _clockwise_arc((wall_centre[0], yv), rv, corner, wall_end)
    crown = _clockwise_arc((0.0, yh), rh, crown_start, crown_start * mirror)
    left_wall = _clockwise_arc((-wall_centre[0], yv), rv, wall_end * mirror, corner * mirror)
    segments = [right_wall]
    if miss < 0.0:
        segments.append(line(right_wall.end, crown.start))
    segments.append(crown)
    if miss < 0.0:
        segments.append(line(crown.end, left_wall.start))
    segments += [left_wall, line(left_wall.end, right_wall.start)]
    return Profile(
        name or f"two-radius X{separation:g} Yv{yv:g} Rv{rv:g} Yh{yh:g} Rh{rh:g}",
        tuple(segments),
        source or f"two_radius_profile({separation!r}, {yv!r}, {rv!r}, {yh!r}, {rh!r})",
    )


def t_profile(name: str) -> Profile:
    """A Norwegian road tunnel profile by name: "T8.5", "T9.5", "T10.5", "T12.5", "T14.0"
    (also "T14", "t10.5")."""
    text = str(name).strip().upper()
    try:
        width = float(text[1:]) if text.startswith("T") else math.nan
    except ValueError:
        width = math.nan
    for key, row in T_PROFILES.items():
        if row.width_m == width:
            return two_radius_profile(
                row.x_m, row.yv_m, row.rv_m, row.yh_m, row.rh_m, name=key, source=f"T-profile table {key}"
            )
    raise InputError(f"t_profile: {name!r} is not a known profile; valid: {sorted(T_PROFILES)}")


__all__ = [
    "ARC",
    "LINE",
    "T_PROFILES",
    "Join",
    "Profile",
    "Segment",
    "TProfileRow",
    "arc",
    "circular_profile",
    "horseshoe_profile",
    "line",
    "t_profile",
    "two_radius_profile",
]
