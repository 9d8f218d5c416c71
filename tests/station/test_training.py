"""Training exercises: the judging of an attempt and its score."""

from __future__ import annotations

import numpy as np
import pytest

from sprayarm.errors import InputError
from sprayarm.station.training import (
    EXERCISES,
    HOLD_S,
    Exercise,
    SprayExercise,
    SprayRun,
    TrainingRun,
    patch_cells,
)

FORWARD = EXERCISES["forward"]
assert isinstance(FORWARD, Exercise)
START = np.array([8.0, 0.0, 5.5])


def run_path(run: TrainingRun, positions: np.ndarray, dt: float = 0.01, fault_at: int = -1, after: int = 0):  # type: ignore[no-untyped-def]
    """Feed positions (N, 3) every dt [s], the first `after` steps after the start."""
    for i, position in enumerate(positions):
        t_s = run.start_s + (after + i + 1) * dt
        score = run.update(t_s, position, "following error" if i == fault_at else None)
        if score is not None:
            return score
    return None


def straight(to: np.ndarray, steps: int, hold: int) -> np.ndarray:
    path = START + np.linspace(0.0, 1.0, steps)[:, None] * (to - START)
    return np.vstack([path, np.repeat(to[None, :], hold, axis=0)])


def test_a_straight_quick_attempt_scores_high() -> None:
    run = TrainingRun(FORWARD, "operator 1", 2.0, START)
    target = START + np.array(FORWARD.offset_m)
    score = run_path(run, straight(target, 300, int(HOLD_S / 0.01) + 5))
    assert score is not None and score.completed and score.reason == "reached"
    assert score.efficiency == pytest.approx(1.0, abs=1e-9)
    entered_s = 3.0 * (1.0 - FORWARD.tolerance_m / 0.3)  # the tolerance reached before the target
    assert score.time_s == pytest.approx(entered_s + HOLD_S, abs=0.02)
    assert score.points == pytest.approx(100 - 50 * score.time_s / FORWARD.time_limit_s, abs=1e-9)


def test_a_detour_costs_points_and_leaving_the_target_restarts_the_hold() -> None:
    target = START + np.array(FORWARD.offset_m)
    aside = START + np.array([0.15, 0.3, 0.0])
    detour = np.vstack([straight(aside, 100, 0), aside + np.linspace(0, 1, 100)[:, None] * (target - aside)])
    brief_visit = np.vstack(
        [detour, np.repeat(target[None, :], 50, axis=0), np.repeat(aside[None, :], 1, axis=0)]
    )
    run = TrainingRun(FORWARD, "operator 1", 0.0, START)
    assert run_path(run, brief_visit) is None  # 0.5 s within: not enough
    score = run_path(run, np.repeat(target[None, :], 150, axis=0), after=len(brief_visit))
    assert score is not None and score.completed
    assert score.efficiency < 0.6
    assert score.points < 100 - 50 * score.time_s / FORWARD.time_limit_s - 10


def test_time_limit_and_fault_end_an_attempt_with_no_points() -> None:
    run = TrainingRun(FORWARD, "operator 1", 0.0, START)
    score = run_path(run, np.repeat(START[None, :], 100, axis=0), dt=FORWARD.time_limit_s / 50)
    assert score is not None and not score.completed and score.reason == "time limit" and score.points == 0.0
    run = TrainingRun(FORWARD, "operator 1", 0.0, START)
    score = run_path(run, straight(START + np.array(FORWARD.offset_m), 100, 200), fault_at=10)
    assert score is not None and score.reason == "fault: following error" and score.points == 0.0
    assert run.update(99.0, START) is score  # an ended attempt keeps its score


def test_every_exercise_target_is_a_move_of_its_own() -> None:
    for exercise in EXERCISES.values():
        if isinstance(exercise, SprayExercise):
            assert exercise.length_m > 0 and exercise.width_m > 0 and exercise.time_limit_s >= 60
            continue
        assert np.linalg.norm(exercise.offset_m) > 10 * exercise.tolerance_m
        assert 0 < exercise.tolerance_m <= 0.02 and exercise.time_limit_s >= 30


def _patch() -> tuple[SprayRun, np.ndarray]:
    """A 1 m x 1 m patch on the crown of a check tunnel's cells."""
    from sprayarm.spray import triangle_cells
    from sprayarm.station.scene import tunnel_wall

    wall = tunnel_wall()
    mesh = wall.mesh
    cells = triangle_cells(mesh.vertices, mesh.faces, flip_normals=True)
    aim = wall.cast(np.array([[8.0, 0.0, 5.5]]), np.array([[0.0, 0.0, 1.0]])).points[0]
    exercise = EXERCISES["spray a patch"]
    assert isinstance(exercise, SprayExercise)
    patch = patch_cells(cells.centres, wall.pole, aim, exercise.length_m, exercise.width_m)
    return SprayRun(exercise, "operator 1", 0.0, patch, np.asarray(cells.areas), 0.1), cells.centres


def test_the_patch_is_the_cells_around_the_aim() -> None:
    run, centres = _patch()
    inside = centres[run.cells]
    assert 8 <= run.cells.sum() <= 40  # about 1 m^2 of 0.35 m triangles
    assert np.abs(inside[:, 0] - 8.0).max() <= 0.5 and np.abs(inside[:, 1]).max() <= 0.55
    assert run.areas[run.cells].sum() == pytest.approx(1.0, rel=0.35)


def test_a_patch_sprayed_to_the_target_scores_high_and_a_thin_one_runs_out_of_time() -> None:
    run, _ = _patch()
    layer = np.zeros(len(run.cells))
    layer[run.cells] = 0.1
    layer[~run.cells] = 0.2  # outside the patch: not counted
    assert run.update(1.0, layer * 0.5) is None  # half the target: not within the band
    score = run.update(60.0, layer)
    assert score is not None and score.completed and score.reason == "covered"
    assert score.coverage == pytest.approx(1.0) and score.over == 0.0
    assert score.points == pytest.approx(100.0 - 20.0 * 60.0 / 300.0)
    assert score.fields()["coverage"] == 1.0 and "final_distance_m" not in score.fields()
    thin, _ = _patch()
    half = np.where(thin.cells & (np.arange(len(thin.cells)) % 2 == 0), 0.1, 0.0)
    score = thin.update(300.0, half)
    assert score is not None and not score.completed and score.reason == "time limit"
    assert 0.2 < score.coverage < 0.8 and score.points == pytest.approx(100 * score.coverage - 20.0)
    too_thick, _ = _patch()
    score = too_thick.update(400.0, np.where(too_thick.cells, 0.3, 0.0))
    assert score is not None and score.coverage == 0.0 and score.over == 1.0 and score.points == 0.0


def test_an_empty_patch_is_refused() -> None:
    run, _ = _patch()
    with pytest.raises(InputError, match="aim the jet"):
        SprayRun(run.exercise, "operator 1", 0.0, np.zeros_like(run.cells), run.areas, 0.1)
