"""Rebound: the fraction of the concrete reaching the wall that bounces off.

    R = clip(R_orient(n_up) + R_angle(cos theta) + R_distance(l), 0, maximum)

R_orient blends the ACI 506 figures by the wall normal's upward component n_up = n . up
(n points into the tunnel, so the crown has n_up = -1 and the floor n_up = +1):

    R_orient = (1 - |n_up|) wall + max(-n_up, 0) overhead + max(n_up, 0) floor

R_angle adds rebound for a jet that is not square to the wall: nothing while the angle
theta from the normal is below the knee (incidence above 70 deg, vendor figure), then
linear in cos theta, reaching `reference_extra` at `reference_rad`:

    R_angle = reference_extra * max(cos knee - cos theta, 0) / (cos knee - cos reference)

R_distance adds rebound outside the recommended nozzle distance [near, far]:

    R_distance = near_slope * max(near - l, 0) + far_slope * max(l - far, 0)

Sources (reference/process.md) and what is assumed:
- floor 10 %, wall 22.5 %, overhead 37.5 %: the middles of ACI 506's ranges (floors
  5-15 %, walls 15-30 %, overhead 25-50 %).
- knee 20 deg from the normal: "below about 70 deg incidence rebound climbs" (vendor).
- +17.5 % at 45 deg from the normal: takes a wall from 22.5 % to 40 %, the middle of the
  vendor's 30-50 %; where in 45-70 deg incidence the figure is reached is not published
  (assumption), and so is the continuation beyond 45 deg (the same line in cos theta:
  +70 % at grazing incidence, cut by `maximum`).
- distance band 1-2 m: the recommended nozzle distance; 0.15 per metre outside it is an
  assumption (a wrong distance "raises rebound", no figure given).
- maximum 95 %: keeps R < 1 (some concrete always sticks).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class ReboundCurve:
    """Rebound fraction by orientation, incidence and distance (module docstring)."""

    floor: float = 0.10  # ACI 506 floors 5-15 %
    wall: float = 0.225  # ACI 506 walls 15-30 %
    overhead: float = 0.375  # ACI 506 overhead 25-50 %
    knee_rad: float = math.radians(20.0)  # angle from the normal where R_angle starts
    reference_rad: float = math.radians(45.0)  # angle from the normal of reference_extra
    reference_extra: float = 0.175  # R_angle at reference_rad
    near_m: float = 1.0  # recommended nozzle distance [m], lower end
    far_m: float = 2.0  # upper end [m]
    near_slope_per_m: float = 0.15  # R_distance per metre closer than near_m [1/m]
    far_slope_per_m: float = 0.15  # R_distance per metre further than far_m [1/m]
    maximum: float = 0.95  # upper clip of R, < 1

    def __post_init__(self) -> None:
        for name in ("floor", "wall", "overhead", "reference_extra"):
            value = getattr(self, name)
            if not (0.0 <= value < 1.0):
                raise InputError(f"{name}: {value!r} must be a fraction in [0, 1)")
        if not (0.0 < self.maximum < 1.0):
            raise InputError(f"maximum: {self.maximum!r} must be in (0, 1)")
        if not (0.0 <= self.knee_rad < self.reference_rad < 0.5 * math.pi):
            raise InputError(
                f"knee_rad, reference_rad: ({self.knee_rad!r}, {self.reference_rad!r}) must satisfy"
                " 0 <= knee < reference < pi/2"
            )
        if not (0.0 < self.near_m <= self.far_m < math.inf):
            raise InputError(f"near_m, far_m: ({self.near_m!r}, {self.far_m!r}) must satisfy 0 < near <= far")
        for name in ("near_slope_per_m", "far_slope_per_m"):
            value = getattr(self, name)
            if not (0.0 <= value < math.inf):
                raise InputError(f"{name}: {value!r} must be finite and >= 0 [1/m]")

    @classmethod
    def zero(cls) -> ReboundCurve:
        """No rebound at all: every bit of concrete that reaches the wall sticks."""
        return cls(
            floor=0.0, wall=0.0, overhead=0.0, reference_extra=0.0, near_slope_per_m=0.0, far_slope_per_m=0.0
        )

    @property
    def angle_gain(self) -> float:
        """R_angle per unit of (cos knee - cos theta)."""
        return self.reference_extra / (math.cos(self.knee_rad) - math.cos(self.reference_rad))

    def orientation(self, normal_up: Any) -> FloatArray:
        """R_orient of walls whose normals have upward components `normal_up` in [-1, 1]."""
        n_up = np.clip(np.asarray(normal_up, dtype=float), -1.0, 1.0)
        return np.asarray(
            (1.0 - np.abs(n_up)) * self.wall
            + np.maximum(-n_up, 0.0) * self.overhead
            + np.maximum(n_up, 0.0) * self.floor,
            dtype=np.float64,
        )

    def fraction(self, cos_theta: Any, distance_m: Any, normal_up: Any) -> FloatArray:
        """R for incidence cos(theta) (1: square to the wall), along-jet distance l [m]
        and the wall normal's upward component; arrays broadcast."""
        return self.clipped(self.orientation(normal_up), cos_theta, distance_m)

    def clipped(self, orientation: Any, cos_theta: Any, distance_m: Any) -> FloatArray:
        """R from a precomputed R_orient (what the kernels do per cell)."""
        cos_t = np.asarray(cos_theta, dtype=float)
        distance = np.asarray(distance_m, dtype=float)
        total = (
            np.asarray(orientation, dtype=float)
            + self.angle_gain * np.maximum(math.cos(self.knee_rad) - cos_t, 0.0)
            + self.near_slope_per_m * np.maximum(self.near_m - distance, 0.0)
            + self.far_slope_per_m * np.maximum(distance - self.far_m, 0.0)
        )
        return np.asarray(np.clip(total, 0.0, self.maximum), dtype=np.float64)
