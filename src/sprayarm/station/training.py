"""Training exercises for new operators: bring the nozzle to a target in the Cartesian
mode, with a score stored in the protocol.

An `Exercise` names a target relative to the nozzle's position when it starts (so it
fits wherever the arm stands), a tolerance and a time limit. A `TrainingRun` judges the
nozzle's positions as they come: done when the nozzle stays within the tolerance of the
target for HOLD_S, failed at the time limit or on a fault. Its `Score`: completed, time,
the final distance, the path's efficiency (straight distance / path length) and the
points, 0 unless completed, else 100 less up to 50 for the time used and up to 30 for a
detour:

    points = 100 - 50 * time_s / time_limit_s - 30 * (1 - efficiency)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError

FloatArray = NDArray[np.float64]
#: The nozzle must stay within the tolerance this long [s].
HOLD_S = 1.0


@dataclass(frozen=True)
class Exercise:
    """name, a description for the page, the target's offset (3,) [m] from the nozzle's
    start position (x along the tunnel, y left, z up), tolerance [m], time limit [s]."""

    name: str
    description: str
    offset_m: tuple[float, float, float]
    tolerance_m: float
    time_limit_s: float


EXERCISES: dict[str, Exercise] = {
    e.name: e
    for e in (
        Exercise(
            "forward", "move the nozzle 0.3 m along the tunnel, within 20 mm", (0.3, 0.0, 0.0), 0.02, 60.0
        ),
        Exercise(
            "left and up",
            "move the nozzle 0.3 m left and 0.2 m up, within 20 mm",
            (0.0, 0.3, 0.2),
            0.02,
            90.0,
        ),
        Exercise(
            "diagonal", "0.2 m back, 0.2 m right, 0.1 m down, within 15 mm", (-0.2, -0.2, -0.1), 0.015, 90.0
        ),
    )
}


@dataclass(frozen=True)
class Score:
    """The result of one attempt (module docstring)."""

    exercise: str
    who: str
    completed: bool
    reason: str  # "reached", "time limit", or the fault
    time_s: float
    final_distance_m: float
    efficiency: float  # straight distance / path length, in [0, 1]
    points: float

    def fields(self) -> dict[str, Any]:
        """The score as the protocol event's data."""
        return {
            "exercise": self.exercise, "completed": self.completed, "reason": self.reason,
            "time_s": round(self.time_s, 3), "final_distance_m": round(self.final_distance_m, 4),
            "efficiency": round(self.efficiency, 3), "points": round(self.points, 1),
        }  # fmt: skip


@dataclass
class TrainingRun:
    """One attempt at an exercise from start_s [s] and the nozzle's start position (3,) [m]."""

    exercise: Exercise
    who: str
    start_s: float
    start_m: FloatArray
    target_m: FloatArray = field(init=False)
    path_m: float = 0.0
    within_since_s: float | None = None
    score: Score | None = None
    _last: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        start = np.asarray(self.start_m, dtype=np.float64)
        if start.shape != (3,) or not np.all(np.isfinite(start)):
            raise InputError(f"training start position: {start!r}; expected three finite numbers [m]")
        self.start_m = start
        self.target_m = start + np.asarray(self.exercise.offset_m)
        self._last = start.copy()

    def update(self, t_s: float, position_m: Any, fault: str | None = None) -> Score | None:
        """The nozzle at t_s [s]; the score once the attempt ends (then always that score)."""
        if self.score is not None:
            return self.score
        position = np.asarray(position_m, dtype=np.float64)
        self.path_m += float(np.linalg.norm(position - self._last))
        self._last = position.copy()
        elapsed = t_s - self.start_s
        distance = float(np.linalg.norm(position - self.target_m))
        if fault is not None:
            return self._end(False, f"fault: {fault}", elapsed, distance)
        if distance <= self.exercise.tolerance_m:
            if self.within_since_s is None:
                self.within_since_s = t_s
            if t_s - self.within_since_s >= HOLD_S:
                return self._end(True, "reached", elapsed, distance)
        else:
            self.within_since_s = None
        if elapsed >= self.exercise.time_limit_s:
            return self._end(False, "time limit", elapsed, distance)
        return None

    def _end(self, completed: bool, reason: str, elapsed: float, distance: float) -> Score:
        straight = float(np.linalg.norm(self.target_m - self.start_m))
        efficiency = min(1.0, straight / self.path_m) if self.path_m > 0.0 else 0.0
        limit = self.exercise.time_limit_s
        points = 100.0 - 50.0 * min(elapsed / limit, 1.0) - 30.0 * (1.0 - efficiency) if completed else 0.0
        self.score = Score(
            self.exercise.name, self.who, completed, reason, elapsed, distance, efficiency,
            max(0.0, points) if math.isfinite(points) else 0.0,
        )  # fmt: skip
        return self.score
