"""Scan programs (paper 5): the arm poses from which the scanner measures an area of the
wall, solved with the static constraints (paper 3.1)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError
from sprayarm.resolve import constrained_seed, solve_constrained
from sprayarm.robot import Robot
from sprayarm.robot.jet import task_pose
from sprayarm.tunnel.wall import RockWall

FloatArray = NDArray[np.float64]


class ScanProgram(NamedTuple):
    """Arm poses that aim the jet at points of the design wall from a stand-off."""

    stations_m: FloatArray  # (P,) aim points on the wall
    angles_rad: FloatArray  # (P,) wall angles of the aim points
    targets: FloatArray  # (P, 5) task poses [x, y, z, alpha, beta]
    qs: FloatArray  # (P, n) joint values (the last iterate where not converged)
    converged: NDArray[np.bool_]  # (P,)
    reasons: tuple[str, ...]  # (P,) the solver's outcome

    @property
    def reachable(self) -> FloatArray:
        """The joint values of the poses that were reached within the limits."""
        return self.qs[self.converged]


def scan_program(
    robot: Robot,
    wall: RockWall,
    *,
    stations_m: tuple[float, float],
    angles_rad: tuple[float, float],
    station_step_m: float = 0.5,
    angle_step_rad: float = math.radians(30.0),
    stand_off_m: float = 1.5,
    q3: float = 0.6,
) -> ScanProgram:
    """Poses over an area of the wall (stations x wall angles, both ends included): the
    nozzle at stand_off_m from the design line, the jet along its normal; solved with
    sprayarm.solve_constrained (paper 3.1, q3 the telescope), from the crown outwards so
    that each solve starts from its neighbour (or the same angle one station back). A
    pose counts as converged only within the joint limits."""
    for name, value in (
        ("station_step_m", station_step_m),
        ("angle_step_rad", angle_step_rad),
        ("stand_off_m", stand_off_m),
    ):
        if not (math.isfinite(value) and value > 0.0):
            raise InputError(f"{name}: {value!r}; must be positive")
    stations = _steps(stations_m, station_step_m, "stations_m")
    angles = _steps(angles_rad, angle_step_rad, "angles_rad")
    order = np.argsort(np.abs(angles), kind="stable")  # from the crown outwards
    rows = []
    seed = constrained_seed(robot, q3)
    previous: dict[int, FloatArray] = {}
    for station in stations:
        back, previous = previous, {}
        for k in order:
            neighbour = int(k + 1 if angles[k] < 0 else k - 1)
            q_seed = previous.get(neighbour, back.get(int(k), seed))
            point, normal = wall.design_points(station, angles[k])
            nozzle = point + stand_off_m * normal
            jet = -normal
            target = task_pose(nozzle, jet)
            result = solve_constrained(robot, target, q_seed, q3=q3)
            ok = result.converged and not result.violated_limits
            if ok:
                previous[int(k)] = result.q
            reason = (
                result.reason
                if not result.violated_limits
                else f"{result.reason}; outside {result.violated_limits}"
            )
            rows.append((station, angles[k], target, result.q, ok, reason))
    return ScanProgram(
        np.array([r[0] for r in rows]),
        np.array([r[1] for r in rows]),
        np.array([r[2] for r in rows]),
        np.array([r[3] for r in rows]),
        np.array([r[4] for r in rows], dtype=bool),
        tuple(r[5] for r in rows),
    )


def _steps(bounds: tuple[float, float], step: float, name: str) -> FloatArray:
    low, high = (float(v) for v in bounds)
    if not (math.isfinite(low) and math.isfinite(high) and low <= high):
        raise InputError(f"{name}: {bounds!r}; expected (low, high) with low <= high")
    count = max(1, math.floor((high - low) / step + 1e-9) + 1)
    values = low + step * np.arange(count, dtype=np.float64)
    if values[-1] < high - 1e-9:
        values = np.append(values, high)
    return np.asarray(values, dtype=np.float64)
