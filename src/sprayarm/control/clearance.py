"""Wall clearance: the nozzle's distance to the wall model (the scan), the supervisor's
slow-down of the approach near it and its stop at the minimum distance.

The distance is measured from the nozzle to the closest point of the wall model (the
fitted radii r(station, angle) about the tunnel's axis, tunnel.wall_model): from the
wall point radially outward of the nozzle, a few fixed-point steps along the wall's
normal find the foot of the perpendicular (exact for a smooth wall; the bilinear model
is smooth between its cells). Unknown cells give no distance (NaN): the check says
nothing there, and the automatic mode refuses them anyway.

Near the wall the speed of the approach (the nozzle's commanded velocity against the
wall's normal) is limited: full speed at `minimum_m + slowdown_m` and farther, falling
linearly towards zero at `minimum_m` (but never below CREEP_M_S before it, so that the
nozzle gets there); motion along the wall or away from it is not slowed.
The motion as a whole is scaled so that its approach keeps that limit (the nozzle stays
on its line). At the minimum, while the operator still asks to approach (the intent: the
velocity the newest input asks for, which a hold does not reset), the motion stops.
Closer than the minimum by more than TOLERANCE_M (the stop did not hold, or a new wall
model came closer) is a breach: the caller's fault.

Plain Python between the compiled ticks: a few wall queries a tick.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError
from sprayarm.tunnel.wall_model import surface_kernel

FloatArray = NDArray[np.float64]

#: The band before the minimum distance over which the approach slows to a stop [m].
SLOWDOWN_M = 0.4
#: Closer than the minimum by more than this is a breach [m].
TOLERANCE_M = 0.05
#: An approach slower than this is none (the servo's hunting) [m/s].
APPROACHING_M_S = 1e-3
#: The slowest approach allowed before the minimum [m/s].
CREEP_M_S = 0.02
#: Fixed-point steps towards the foot of the perpendicular.
FOOT_STEPS = 4


class ClearanceState(NamedTuple):
    """The judgement of one tick: distance_m [m] to the wall model (NaN: unknown),
    approach_m_s [m/s] (the commanded speed towards the wall), scale in [0, 1] of the
    motion allowed, stopped (the approach held at the minimum), breached."""

    distance_m: float
    approach_m_s: float
    scale: float
    stopped: bool
    breached: bool


class WallClearance:
    """The clearance to one wall model: radii (stations, angles) [m] and its packed grid
    (tunnel.wall_model.WallModel.packed_grid, control.mode_kernels.AutomaticParams);
    minimum_m, slowdown_m [m]."""

    def __init__(self, radii: Any, grid: Any, *, minimum_m: float, slowdown_m: float = SLOWDOWN_M) -> None:
        for label, value in (("minimum_m", minimum_m), ("slowdown_m", slowdown_m)):
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise InputError(f"{label}: {value!r} is not valid; expected a positive distance [m]")
        self.radii = np.array(radii, dtype=np.float64, order="C")
        self.grid = np.array(grid, dtype=np.float64, order="C")
        if self.radii.ndim != 2 or self.grid.shape != (8,):
            raise InputError(
                f"wall model: radii {self.radii.shape}, grid {self.grid.shape}; expected (S, A), (8,)"
            )
        self.radii.setflags(write=False)
        self.grid.setflags(write=False)
        self.minimum_m = float(minimum_m)
        self.slowdown_m = float(slowdown_m)
        self._point = np.empty(3)
        self._normal = np.empty(3)

    def closest(self, position: Any) -> tuple[float, FloatArray]:
        """The signed distance [m] of `position` (3,) to the wall model (negative beyond
        the wall) and the wall's inward normal (3,) there; (NaN, NaN) where unknown."""
        p = np.asarray(position, dtype=np.float64)
        centre_y, centre_z = self.grid[6], self.grid[7]
        station, angle = float(p[0]), math.atan2(p[1] - centre_y, p[2] - centre_z)
        point, normal = self._point, self._normal
        for _ in range(FOOT_STEPS):
            if not surface_kernel(self.radii, self.grid, station, angle, point, normal):
                return math.nan, np.full(3, math.nan)
            along = float(np.dot(p - point, normal))
            foot = p - along * normal  # on the wall's tangent plane, below the nozzle
            station, angle = float(foot[0]), math.atan2(foot[1] - centre_y, foot[2] - centre_z)
        if not surface_kernel(self.radii, self.grid, station, angle, point, normal):
            return math.nan, np.full(3, math.nan)
        offset = p - point
        distance = math.copysign(float(np.linalg.norm(offset)), float(np.dot(offset, normal)))
        return distance, normal.copy()

    def judge(self, position: Any, velocity: Any, top_speed_m_s: float, intent: Any = None) -> ClearanceState:
        """The tick's clearance for the nozzle at `position` (3,) [m] commanded at
        `velocity` (3,) [m/s] (the scale applies to it); top_speed_m_s: the mode's top
        speed, the approach allowed at the edge of the slow-down band; intent (3,)
        [m/s]: what the operator asks for (default: velocity)."""
        distance, normal = self.closest(position)
        if not math.isfinite(distance):
            return ClearanceState(math.nan, math.nan, 1.0, False, False)
        approach = -float(np.dot(np.asarray(velocity, dtype=np.float64), normal))
        wanted = approach if intent is None else -float(np.dot(np.asarray(intent, dtype=np.float64), normal))
        room = min(max((distance - self.minimum_m) / self.slowdown_m, 0.0), 1.0)
        allowed = max(float(top_speed_m_s) * room, CREEP_M_S)
        scale = 1.0
        if room == 0.0 and wanted > APPROACHING_M_S:
            scale = 0.0  # at the minimum and still pushed towards the wall: stop
        elif room < 1.0 and approach > APPROACHING_M_S and approach > allowed:  # in the band
            scale = allowed / approach
        stopped = scale == 0.0
        breached = distance < self.minimum_m - TOLERANCE_M
        return ClearanceState(distance, max(approach, wanted), scale, stopped, breached)

    def near(self, distance_m: float, margin_m: float) -> bool:
        """Within the slow-down band plus margin_m [m] of the minimum (NaN: no)."""
        return bool(distance_m < self.minimum_m + self.slowdown_m + margin_m)
