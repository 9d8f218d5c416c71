"""The curve of a tunnel cross-section: a closed chain of lines and circular arcs in the
(y, z) plane of frame O (y left, z up, the road at z = 0, the tunnel axis at y = 0).

A profile runs in the order of the wall angle theta of `sprayarm.plan.paths.Wall`
(0 at the crown, positive towards +y): from the road up the right wall (-y), over the
crown and down the left wall (+y). In a plot with y to the right and z up that is
clockwise, so the signed area of the chain is negative.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError

FloatArray = NDArray[np.float64]

LINE = 0
ARC = 1
#: Largest gap [m] between the end of one segment and the start of the next.
CLOSURE_TOL_M = 1e-9


@dataclass(frozen=True)
class Segment:
    """A line or a circular arc from `start` to `end` [m], points (y, z).

    Arcs: `centre` (y, z) [m], `radius_m`, `sweep_rad` signed (negative: clockwise in a
    (y right, z up) plot). Angles psi about the centre are atan2(z - cz, y - cy).
    """

    kind: int
    start: tuple[float, float]
    end: tuple[float, float]
    centre: tuple[float, float] = (0.0, 0.0)
    radius_m: float = 0.0
    sweep_rad: float = 0.0

    @property
    def length_m(self) -> float:
        """Arc length [m]."""
        if self.kind == ARC:
            return abs(self.sweep_rad) * self.radius_m
        return math.dist(self.start, self.end)

    @property
    def start_angle_rad(self) -> float:
        """Arcs: psi of the start point about the centre [rad]."""
        return math.atan2(self.start[1] - self.centre[1], self.start[0] - self.centre[0])

    def points(self, distance_m: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Points (N, 2) and unit tangents (N, 2) at distances (N,) [m] from the start."""
        u = np.asarray(distance_m, dtype=np.float64)
        if self.kind == ARC:
            sign = math.copysign(1.0, self.sweep_rad)
            psi = self.start_angle_rad + sign * u / self.radius_m
            cos, sin = np.cos(psi), np.sin(psi)
            points = np.column_stack(
                [self.centre[0] + self.radius_m * cos, self.centre[1] + self.radius_m * sin]
            )
            return points, sign * np.column_stack([-sin, cos])
        direction = (np.array(self.end) - np.array(self.start)) / self.length_m
        return np.array(self.start) + u[:, None] * direction, np.tile(direction, (len(u), 1))

    def signed_area_term(self) -> float:
        """This segment's share of the closed-curve integral 1/2 (y dz - z dy) [m^2]."""
        (y0, z0), (y1, z1) = self.start, self.end
        if self.kind == LINE:
            return 0.5 * (y0 * z1 - y1 * z0)
        (cy, cz), radius = self.centre, self.radius_m
        psi0 = self.start_angle_rad
        psi1 = psi0 + self.sweep_rad
        return 0.5 * (
            radius * cy * (math.sin(psi1) - math.sin(psi0))
            - radius * cz * (math.cos(psi1) - math.cos(psi0))
            + radius * radius * self.sweep_rad
        )


def line(start: tuple[float, float], end: tuple[float, float]) -> Segment:
    """A straight segment."""
    return Segment(LINE, (float(start[0]), float(start[1])), (float(end[0]), float(end[1])))


def arc(centre: tuple[float, float], radius_m: float, from_rad: float, sweep_rad: float) -> Segment:
    """A circular arc from the angle `from_rad` about `centre` through `sweep_rad`."""
    cy, cz = float(centre[0]), float(centre[1])
    to_rad = from_rad + sweep_rad
    return Segment(
        ARC,
        (cy + radius_m * math.cos(from_rad), cz + radius_m * math.sin(from_rad)),
        (cy + radius_m * math.cos(to_rad), cz + radius_m * math.sin(to_rad)),
        (cy, cz),
        float(radius_m),
        float(sweep_rad),
    )


class Join(NamedTuple):
    """Where segment k ends and segment k + 1 starts."""

    point: tuple[float, float]  # (y, z) [m]
    gap_m: float  # distance between the end and the next start
    kink_deg: float  # angle between the two tangents (0: tangent continuity)


@dataclass(frozen=True)
class Profile:
    """A closed tunnel cross-section (see the module docstring for the orientation)."""

    name: str
    segments: tuple[Segment, ...]
    source: str = ""  # where the profile comes from (a table row, a file)

    def __post_init__(self) -> None:
        if len(self.segments) < 2:
            raise InputError(
                f"profile {self.name!r}: {len(self.segments)} segments; a closed profile needs 2 or more"
            )
        for k, join in enumerate(self.joins()):
            if join.gap_m > CLOSURE_TOL_M:
                raise InputError(
                    f"profile {self.name!r}: segment {k} ends {join.gap_m:.3g} m from the start of the next;"
                    f" the chain must be closed within {CLOSURE_TOL_M:g} m"
                )
        if not self.signed_area_m2 < 0.0:
            raise InputError(
                f"profile {self.name!r}: signed area {self.signed_area_m2:.6g} m^2;"
                " the chain must run from the road up the right wall (-y), over the crown and down"
                " the left wall (negative signed area)"
            )

    @property
    def signed_area_m2(self) -> float:
        """Signed area [m^2] (negative in the profile's orientation)."""
        return math.fsum(segment.signed_area_term() for segment in self.segments)

    @property
    def area_m2(self) -> float:
        """Cross-section area [m^2]."""
        return -self.signed_area_m2

    @property
    def perimeter_m(self) -> float:
        """Length of the closed curve [m]."""
        return math.fsum(segment.length_m for segment in self.segments)

    def joins(self) -> tuple[Join, ...]:
        """The join of each segment k with segment k + 1 (the last with the first)."""
        joins = []
        for k, segment in enumerate(self.segments):
            following = self.segments[(k + 1) % len(self.segments)]
            end_tangent = segment.points(np.array([segment.length_m]))[1][0]
            start_tangent = following.points(np.array([0.0]))[1][0]
            cos = float(np.clip(end_tangent @ start_tangent, -1.0, 1.0))
            joins.append(
                Join(segment.end, math.dist(segment.end, following.start), math.degrees(math.acos(cos)))
            )
        return tuple(joins)

    def polyline(self, max_chord_m: float = 0.05) -> FloatArray:
        """Points (N, 2) along the profile, every segment cut into pieces of at most
        `max_chord_m` [m] of arc length; each segment's start is included, the chain is
        not repeated at its end."""
        if not max_chord_m > 0.0:
            raise InputError(f"max_chord_m: {max_chord_m!r}; must be a positive length [m]")
        parts = []
        for segment in self.segments:
            count = max(1, math.ceil(segment.length_m / max_chord_m))
            parts.append(segment.points(np.linspace(0.0, segment.length_m, count, endpoint=False))[0])
        return np.concatenate(parts)

    def bounds(self) -> tuple[float, float, float, float]:
        """(y_min, z_min, y_max, z_max) [m] (from a 5 mm polyline)."""
        points = self.polyline(0.005)
        return (
            float(points[:, 0].min()),
            float(points[:, 1].min()),
            float(points[:, 0].max()),
            float(points[:, 1].max()),
        )

    def width_at(self, height_m: float) -> float:
        """Horizontal width [m] of the section at a height z [m] (0 where it has none)."""
        crossings: list[float] = []
        for segment in self.segments:
            crossings.extend(_crossings_at_height(segment, float(height_m)))
        return max(crossings) - min(crossings) if crossings else 0.0

    def points_at(self, arc_length_m: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Points (N, 2) and unit tangents (N, 2) at arc lengths (N,) [m] from the start of
        the first segment (taken modulo the perimeter)."""
        s = np.mod(np.asarray(arc_length_m, dtype=np.float64), self.perimeter_m)
        starts = np.concatenate([[0.0], np.cumsum([segment.length_m for segment in self.segments])])
        which = np.clip(np.searchsorted(starts, s, side="right") - 1, 0, len(self.segments) - 1)
        points = np.empty((len(s), 2))
        tangents = np.empty((len(s), 2))
        for k, segment in enumerate(self.segments):
            mask = which == k
            if mask.any():
                points[mask], tangents[mask] = segment.points(
                    np.minimum(s[mask] - starts[k], segment.length_m)
                )
        return points, tangents


def _crossings_at_height(segment: Segment, height: float) -> list[float]:
    (y0, z0), (y1, z1) = segment.start, segment.end
    if segment.kind == LINE:
        if min(z0, z1) <= height <= max(z0, z1):
            if z0 == z1:
                return [y0, y1]
            return [y0 + (y1 - y0) * (height - z0) / (z1 - z0)]
        return []
    (cy, cz), radius = segment.centre, segment.radius_m
    dz = height - cz
    if abs(dz) > radius:
        return []
    found = []
    half = math.sqrt(radius * radius - dz * dz)
    for y in (cy - half, cy + half):
        psi = math.atan2(dz, y - cy)
        along = ((psi - segment.start_angle_rad) * math.copysign(1.0, segment.sweep_rad)) % (2.0 * math.pi)
        if along <= abs(segment.sweep_rad) + 1e-12 or along >= 2.0 * math.pi - 1e-12:
            found.append(y)
    return found
