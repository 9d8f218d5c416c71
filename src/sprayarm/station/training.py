"""Training exercises for new operators, each with a score stored in the protocol: bring
the nozzle to a target in the Cartesian mode, or spray a patch of the wall to the layer
target.

An `Exercise` names a target relative to the nozzle's position when it starts (so it
fits wherever the arm stands), a tolerance and a time limit. A `TrainingRun` judges the
nozzle's positions as they come: done when the nozzle stays within the tolerance of the
target for HOLD_S, failed at the time limit or on a fault. Its `Score`: completed, time,
the final distance, the path's efficiency (straight distance / path length) and the
points, 0 unless completed, else 100 less up to 50 for the time used and up to 30 for a
detour:

    points = 100 - 50 * time_s / time_limit_s - 30 * (1 - efficiency)

A `SprayExercise` names a patch of the wall, centred where the jet meets the rock when it
starts: length_m along the tunnel, width_m along the wall. A `SprayRun` judges the layer
on the patch's cells (the wall mesh's triangles whose centres lie in it) as it grows:
done when COVERED of the patch's area is within the band (target +- TOLERANCE), failed
at the time limit (with what it covered) or on a fault. Its score: the coverage (area
within the band), the area above it (concrete wasted), and the points

    points = 100 * coverage - 30 * over - 20 * time_s / time_limit_s   (>= 0; completed or not)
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
#: A spraying exercise is done when this share of the patch is within the band ...
COVERED = 0.9
#: ... of the target +- this share of it (the reports' +-15 %).
TOLERANCE = 0.15


@dataclass(frozen=True)
class Exercise:
    """name, a description for the page, the target's offset (3,) [m] from the nozzle's
    start position (x along the tunnel, y left, z up), tolerance [m], time limit [s]."""

    name: str
    description: str
    offset_m: tuple[float, float, float]
    tolerance_m: float
    time_limit_s: float


@dataclass(frozen=True)
class SprayExercise:
    """name, a description for the page, the patch's length_m along the tunnel and
    width_m along the wall [m], the time limit [s] (module docstring)."""

    name: str
    description: str
    length_m: float
    width_m: float
    time_limit_s: float


EXERCISES: dict[str, Exercise | SprayExercise] = {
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
        SprayExercise(
            "spray a patch",
            "spray the 1 m x 1 m patch where the jet points to the layer target: 90 % of it within +-15 %",
            1.0,
            1.0,
            300.0,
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
    efficiency: float  # straight distance / path length, in [0, 1] (NaN for spraying)
    points: float
    coverage: float | None = None  # spraying: the patch's area within the band, in [0, 1]
    over: float | None = None  # spraying: the patch's area above it, in [0, 1]

    def fields(self) -> dict[str, Any]:
        """The score as the protocol event's data."""
        fields = {
            "exercise": self.exercise, "completed": self.completed, "reason": self.reason,
            "time_s": round(self.time_s, 3), "points": round(self.points, 1),
        }  # fmt: skip
        if self.coverage is None:
            fields.update(
                final_distance_m=round(self.final_distance_m, 4), efficiency=round(self.efficiency, 3)
            )
        else:
            fields.update(coverage=round(self.coverage, 3), over=round(float(self.over or 0.0), 3))
        return fields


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


def patch_cells(centres: Any, pole: Any, aim: Any, length_m: float, width_m: float) -> NDArray[np.bool_]:
    """The cells (centres (F, 3) [m]) of the patch around the aim (3,) on the wall: within
    length_m / 2 along the tunnel and width_m / 2 along the wall (the arc at the aim's
    distance from the profile's pole (y, z))."""
    points = np.asarray(centres, dtype=np.float64)
    y0, z0 = float(pole[0]), float(pole[1])
    aim = np.asarray(aim, dtype=np.float64)
    radius = math.hypot(aim[1] - y0, aim[2] - z0)
    angle0 = math.atan2(aim[1] - y0, aim[2] - z0)
    angles = np.arctan2(points[:, 1] - y0, points[:, 2] - z0)
    arc = radius * ((angles - angle0 + math.pi) % (2.0 * math.pi) - math.pi)
    return np.asarray((np.abs(points[:, 0] - aim[0]) <= length_m / 2.0) & (np.abs(arc) <= width_m / 2.0))


@dataclass
class SprayRun:
    """One attempt at a SprayExercise from start_s [s]: the patch's cells (a mask over
    the wall's cells) with their areas (F,) [m^2], and the layer target [m]."""

    exercise: SprayExercise
    who: str
    start_s: float
    cells: NDArray[np.bool_]
    areas: FloatArray
    target_layer_m: float
    score: Score | None = None
    target_m: None = None  # no point to reach (the page shows none)

    def __post_init__(self) -> None:
        if not self.cells.any():
            raise InputError("the patch holds no cell of the wall: aim the jet at the wall first")
        if not (math.isfinite(self.target_layer_m) and self.target_layer_m > 0.0):
            raise InputError(f"layer target: {self.target_layer_m!r}; expected a layer > 0 [m]")

    def figures(self, thickness_m: Any) -> tuple[float, float]:
        """(the patch's area within the band, the area above it), as shares of the patch."""
        layer = np.asarray(thickness_m, dtype=np.float64)[self.cells]
        area = self.areas[self.cells]
        band = np.abs(layer - self.target_layer_m) <= TOLERANCE * self.target_layer_m
        above = layer > (1.0 + TOLERANCE) * self.target_layer_m
        total = float(area.sum())
        return float(area[band].sum() / total), float(area[above].sum() / total)

    def update(self, t_s: float, thickness_m: Any, fault: str | None = None) -> Score | None:
        """The layer (F,) [m] at t_s [s]; the score once the attempt ends (then always that score)."""
        if self.score is not None:
            return self.score
        elapsed = t_s - self.start_s
        coverage, over = self.figures(thickness_m)
        if fault is not None:
            return self._end(False, f"fault: {fault}", elapsed, coverage, over)
        if coverage >= COVERED:
            return self._end(True, "covered", elapsed, coverage, over)
        if elapsed >= self.exercise.time_limit_s:
            return self._end(False, "time limit", elapsed, coverage, over)
        return None

    def _end(self, completed: bool, reason: str, elapsed: float, coverage: float, over: float) -> Score:
        time_share = min(elapsed / self.exercise.time_limit_s, 1.0)
        points = max(0.0, 100.0 * coverage - 30.0 * over - 20.0 * time_share)
        self.score = Score(
            self.exercise.name,
            self.who,
            completed,
            reason,
            elapsed,
            math.nan,
            math.nan,
            points,
            coverage,
            over,
        )
        return self.score
