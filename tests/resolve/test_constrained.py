"""Paper 3.1: static constraints (eqs. 3-5) solved with the task by Newton-Raphson."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import sprayarm
from sprayarm.resolve import reference
from sprayarm.robot.reference import task_error

RNG_SEED = 3_1


@pytest.fixture(scope="module")
def sc30() -> sprayarm.Robot:
    return sprayarm.load_robot()


def constrained_configurations(robot: sprayarm.Robot, count: int, seed: int) -> np.ndarray:
    """Random in-limit configurations that satisfy eqs. (3) and (4): q5 = -q1/3,
    q4 = (1 + q2)/6 (both inside their limits for every q1, q2 in range)."""
    rng = np.random.default_rng(seed)
    qs = rng.uniform(robot.lower, robot.upper, size=(count, robot.n_joints))
    qs[:, 4] = -qs[:, 0] / 3
    qs[:, 3] = (1 + qs[:, 1]) / 6
    assert (qs >= robot.lower).all() and (qs <= robot.upper).all()
    return qs


def test_converges_on_reachable_targets(sc30: sprayarm.Robot) -> None:
    """>= 99.9 % of 10,000 reachable targets, seeded 0.1 rad / 0.1 m away, converge to a
    residual <= 1e-10; the solution satisfies the task and all three constraints."""
    count = 10_000
    rng = np.random.default_rng(RNG_SEED)
    truth = constrained_configurations(sc30, count, RNG_SEED)
    targets, _ = sc30.task_batch(truth)
    seeds = truth + rng.choice([-0.1, 0.1], size=truth.shape)
    solver = sprayarm.ConstrainedSolver(sc30)
    good = 0
    for target, seed, q_true in zip(targets, seeds, truth, strict=True):
        result = solver.solve(target, seed, q3=q_true[2])
        if result.converged and result.residual <= 1e-10:
            good += 1
            q = result.q
            error = sc30.task(q) - target
            error[3] = (error[3] + np.pi) % (2 * np.pi) - np.pi
            assert np.abs(error).max() <= 1e-10
            assert abs(q[4] + q[0] / 3) <= 1e-10  # eq. (3)
            assert abs(q[3] - (1 + q[1]) / 6) <= 1e-10  # eq. (4)
            assert abs(q[2] - q_true[2]) <= 1e-10  # eq. (5)
    assert good / count >= 0.999, f"{good} of {count} converged"


def test_q3_defaults_to_the_seed(sc30: sprayarm.Robot) -> None:
    """q3 = None keeps telescope 1 where the seed has it (eq. 5: set before the task)."""
    q_true = constrained_configurations(sc30, 1, 7)[0]
    seed = q_true + 0.05
    result = sprayarm.solve_constrained(sc30, sc30.task(q_true), seed)
    assert result.converged
    assert result.q[2] == pytest.approx(seed[2], abs=1e-12)


def test_matches_numpy_reference(sc30: sprayarm.Robot) -> None:
    """The compiled solver and the plain NumPy Newton iteration reach the same q."""
    truth = constrained_configurations(sc30, 50, 11)
    rng = np.random.default_rng(11)
    for q_true in truth:
        target = sc30.task(q_true)
        seed = q_true + rng.uniform(-0.05, 0.05, size=8)
        ours = sprayarm.solve_constrained(sc30, target, seed, q3=q_true[2])
        q_ref, _, residual = reference.newton_solve(sc30, target, seed, q_true[2])
        assert ours.converged and residual < 1e-10
        np.testing.assert_allclose(ours.q, q_ref, atol=1e-9)


def test_alpha_error_is_wrapped(sc30: sprayarm.Robot) -> None:
    """A target alpha given as alpha + 2 pi is the same target."""
    q_true = constrained_configurations(sc30, 1, 5)[0]
    target = sc30.task(q_true)
    target[3] += 2 * np.pi
    result = sprayarm.solve_constrained(sc30, target, q_true + 0.05, q3=q_true[2])
    assert result.converged
    np.testing.assert_allclose(result.q, q_true, atol=1e-9)


def test_unreachable_target_returns_a_reason(sc30: sprayarm.Robot) -> None:
    """A target 40 m away does not raise: converged is False, with a reason."""
    result = sprayarm.solve_constrained(sc30, [40.0, 0, 3, 0, 0], np.zeros(8), q3=1.0)
    assert not result.converged
    assert result.reason and result.reason != "converged"
    assert result.residual > 1.0
    assert np.isfinite(result.q).all()


def test_step_control_prevents_divergence(sc30: sprayarm.Robot) -> None:
    """From a far seed the residual never grows (Armijo steps) and q stays finite."""
    rng = np.random.default_rng(2)
    truth = constrained_configurations(sc30, 200, 2)
    for q_true in truth:
        seed = rng.uniform(sc30.lower, sc30.upper)
        start = np.linalg.norm(
            np.r_[
                task_error(sc30.task(q_true), sc30.task(seed)),
                seed[4] + seed[0] / 3,
                seed[3] - (1 + seed[1]) / 6,
                seed[2] - q_true[2],
            ]
        )
        result = sprayarm.solve_constrained(sc30, sc30.task(q_true), seed, q3=q_true[2])
        assert np.isfinite(result.q).all()
        assert result.residual <= start + 1e-12


def test_reports_violated_limits(sc30: sprayarm.Robot) -> None:
    """A reachable target whose only constrained solution has q8 past its limit: the
    result names nozzle_tilt."""
    q = np.zeros(8)
    q[3] = 1 / 6
    q[7] = 1.7  # beyond +90 deg
    target = sc30.task(q)
    result = sprayarm.solve_constrained(sc30, target, q + 0.01, q3=0.0)
    assert result.converged
    assert "nozzle_tilt" in result.violated_limits


def test_near_singular_target_is_reported(sc30: sprayarm.Robot) -> None:
    """A target with the jet within 2.6 deg of the tunnel axis is flagged near-singular."""
    target = np.array([7.0, 0.0, 3.0, 0.0, np.radians(89.5)])
    result = sprayarm.solve_constrained(sc30, target, np.zeros(8), q3=0.5)
    assert result.near_singular
    assert "singular" in result.reason
    ordinary = sprayarm.solve_constrained(sc30, [7.0, 0.0, 3.0, 0.0, 0.3], np.zeros(8), q3=0.5)
    assert not ordinary.near_singular


@pytest.mark.parametrize(
    ("x_target", "q_seed", "q3", "name"),
    [
        ([np.nan, 0, 3, 0, 0], np.zeros(8), 0.5, "x_target"),
        ([7.0, 0, 3, np.inf, 0], np.zeros(8), 0.5, "x_target"),
        ([7.0, 0, 3, 0, 0], np.r_[np.zeros(7), np.nan], 0.5, "q_seed"),
        ([7.0, 0, 3, 0, 0], np.zeros(8), np.nan, "q3"),
        ([7.0, 0, 3, 0], np.zeros(8), 0.5, "x_target"),
        ([7.0, 0, 3, 0, 0], np.zeros(9), 0.5, "q_seed"),
        ([7.0, 0, 3, 0, 2.0], np.zeros(8), 0.5, "beta"),
        ("up", np.zeros(8), 0.5, "x_target"),
    ],
)
def test_bad_input_raises(
    sc30: sprayarm.Robot, x_target: object, q_seed: object, q3: float, name: str
) -> None:
    """NaN, inf, wrong shapes and a beta outside [-90, 90] deg raise InputError naming it."""
    with pytest.raises(sprayarm.InputError, match=name):
        sprayarm.solve_constrained(sc30, x_target, q_seed, q3=q3)


def test_bad_solver_options_raise(sc30: sprayarm.Robot) -> None:
    """Solver options out of range raise InputError naming the option."""
    for kwargs, name in (
        ({"max_iterations": 0}, "max_iterations"),
        ({"tolerance": -1.0}, "tolerance"),
        ({"max_step_rad": float("nan")}, "max_step_rad"),
    ):
        with pytest.raises(sprayarm.InputError, match=name):
            sprayarm.ConstrainedSolver(sc30, **kwargs)  # type: ignore[arg-type]


def test_bare_urdf_uses_minimum_norm_steps(tmp_path: object) -> None:
    """The bare sc30 URDF (no parameter file: 9 joints with the circling joint, no
    constraints, 9 unknowns > 5 equations) solves in the minimum-norm sense and rejects a
    q3 it has no held joint for."""
    robot = sprayarm.load_robot(sprayarm.load_robot().urdf_path)
    assert robot.n_joints == 9
    assert not robot.redundancy.static_constraints
    q_true = np.array([0.2, 0.3, 0.5, 0.2, -0.1, 1.0, 0.3, 0.2, 0.0])
    result = sprayarm.solve_constrained(robot, robot.task(q_true), q_true + 0.05)
    assert result.converged
    np.testing.assert_allclose(robot.task(result.q), robot.task(q_true), atol=1e-10)
    with pytest.raises(sprayarm.InputError, match="q3"):
        sprayarm.solve_constrained(robot, robot.task(q_true), q_true, q3=0.5)


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_result_is_consistent(seed: int) -> None:
    """For any in-limit target and seed: a finite q, a residual that matches q, and
    converged exactly when the residual is within the tolerance."""
    robot = sprayarm.load_robot()
    q_true = constrained_configurations(robot, 1, seed)[0]
    rng = np.random.default_rng(seed)
    seed_q = q_true + rng.uniform(-0.3, 0.3, size=8)
    result = sprayarm.solve_constrained(robot, robot.task(q_true), seed_q, q3=q_true[2])
    assert np.isfinite(result.q).all()
    residual = np.linalg.norm(
        np.r_[
            task_error(robot.task(result.q), robot.task(q_true)),
            result.q[4] + result.q[0] / 3,
            result.q[3] - (1 + result.q[1]) / 6,
            result.q[2] - q_true[2],
        ]
    )
    assert residual == pytest.approx(result.residual, abs=1e-12)
    assert result.converged == (result.residual <= 1e-12)


def tilt_limit_cases(robot: sprayarm.Robot, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(truth, seeds) (count, n): in-limit constrained configurations with the nozzle
    tilt q8 within 0.5 rad of one of its +-90 deg limits (one in ten exactly on it), and
    in-limit seeds 0.1 rad / 0.1 m about them with q8 on that limit, most exactly (the
    singular configuration: the jet along the head rotation's axis), the others 1e-12
    to 1e-3 rad inside it."""
    rng = np.random.default_rng(seed)
    truth = constrained_configurations(robot, count, seed)
    side = rng.choice([-1.0, 1.0], size=count)
    limit = np.where(side > 0, robot.upper[7], robot.lower[7])
    truth[:, 7] = limit - side * rng.uniform(1e-3, 0.5, count)
    truth[::10, 7] = limit[::10]
    seeds = truth + rng.uniform(-0.1, 0.1, size=truth.shape)
    inside = rng.choice([0.0, 0.0, 0.0, 1e-12, 1e-9, 1e-6, 1e-3], size=count)
    seeds[:, 7] = limit - side * inside
    seeds = np.clip(seeds, robot.lower, robot.upper)
    assert (seeds[inside == 0.0, 7] == limit[inside == 0.0]).all()
    return truth, seeds


def test_seeds_on_the_tilt_limit_converge(sc30: sprayarm.Robot) -> None:
    """1,000 seeds at and near q8 = +-pi/2 (where the head rotation moves nothing and
    the Newton system is singular) against reachable targets: no solve ends on a
    singular system, at least 99.9 % converge (as from any seed 0.1 rad / 0.1 m away:
    test_converges_on_reachable_targets), and every converged q meets the task and
    eqs. (3)-(5) to 1e-9 and the joint limits to 1e-9, or names the joints outside them
    (a few reach the mirrored solution, head rotated by pi and the tilt beyond its limit,
    as seeds 1e-6 rad inside the limit do; with the true tilt on its limit any head
    rotation is a solution, and the steps of a nearly singular system may carry it
    beyond +-pi)."""
    count = 1_000
    truth, seeds = tilt_limit_cases(sc30, count, 90)
    targets, _ = sc30.task_batch(truth)
    determined = np.abs(truth[:, 7]) < sc30.upper[7]  # the true tilt off its limit: q7 is unique
    solver = sprayarm.ConstrainedSolver(sc30)
    converged = in_limits = 0
    for target, seed, q_true, unique in zip(targets, seeds, truth, determined, strict=True):
        result = solver.solve(target, seed, q3=q_true[2])
        assert "singular system" not in result.reason, f"{result.reason} from seed {seed.tolist()}"
        if not result.converged:
            continue
        converged += 1
        q = result.q
        assert np.abs(task_error(sc30.task(q), target)).max() <= 1e-9
        assert abs(q[4] + q[0] / 3) <= 1e-9  # eq. (3)
        assert abs(q[3] - (1 + q[1]) / 6) <= 1e-9  # eq. (4)
        assert abs(q[2] - q_true[2]) <= 1e-9  # eq. (5)
        outside = (q < sc30.lower - 1e-9) | (q > sc30.upper + 1e-9)
        assert {sc30.joint_names[i] for i in np.flatnonzero(outside)} <= set(result.violated_limits)
        in_limits += bool(unique and not outside.any())
    assert converged >= 0.999 * count, f"{converged} of {count} converged"
    assert in_limits >= 0.99 * determined.sum(), f"{in_limits} of {determined.sum()} within the limits"


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), upper=st.booleans())
def test_a_seed_on_the_tilt_limit_is_never_singular(seed: int, upper: bool) -> None:
    """For any reachable target and an in-limit seed with q8 exactly on a +-90 deg limit:
    no 'singular system', and a converged q meets the task to 1e-9."""
    robot = sprayarm.load_robot()
    q_true = constrained_configurations(robot, 1, seed)[0]
    rng = np.random.default_rng(seed)
    seed_q = np.clip(q_true + rng.uniform(-0.1, 0.1, size=8), robot.lower, robot.upper)
    seed_q[7] = robot.upper[7] if upper else robot.lower[7]
    target = robot.task(q_true)
    result = sprayarm.solve_constrained(robot, target, seed_q, q3=q_true[2])
    assert "singular system" not in result.reason
    if result.converged:
        assert np.abs(task_error(robot.task(result.q), target)).max() <= 1e-9


# -- garbage the solver used to take -------------------------------------------------------

Q_EQ = np.array([0.3, 0.2, 0.6, (1 + 0.2) / 6, -0.1, 1.0, 0.2, 0.1])  # meets eqs. (3) and (4)


@pytest.mark.parametrize(
    ("kwargs", "text"),
    [
        (
            {"max_iterations": 1.7},
            "max_iterations: 1.7 is not valid; expected a whole number from 1 to 10000",
        ),
        ({"max_iterations": 50.0}, "max_iterations: 50.0 is not valid"),
        ({"max_iterations": True}, "max_iterations: True is not valid"),
        ({"max_iterations": "50"}, "max_iterations: '50' is not valid"),
        ({"max_iterations": None}, "max_iterations: None is not valid"),
        ({"tolerance": "x"}, "tolerance: 'x' is not valid; expected a finite number > 0"),
        ({"tolerance": True}, "tolerance: True is not valid"),
        ({"tolerance": [1e-9]}, "tolerance: [1e-09] is not valid"),
        ({"max_step_rad": None}, "max_step_rad: None is not valid"),
        ({"max_step_m": 10**400}, "max_step_m: 1000"),
        ({"max_step_m": np.inf}, "max_step_m: inf is not valid"),
    ],
)
def test_solver_options_of_the_wrong_type_are_input_errors(
    sc30: sprayarm.Robot, kwargs: dict[str, object], text: str
) -> None:
    """max_iterations=1.7 became 1; a string or None raised ValueError or TypeError."""
    with pytest.raises(sprayarm.InputError) as info:
        sprayarm.ConstrainedSolver(sc30, **kwargs)  # type: ignore[arg-type]
    assert str(info.value).startswith(text)


def test_numpy_integers_are_whole_numbers(sc30: sprayarm.Robot) -> None:
    assert sprayarm.ConstrainedSolver(sc30, max_iterations=np.int64(20)).max_iterations == 20


@pytest.mark.parametrize(
    ("x_target", "q_seed", "q3", "text"),
    [
        ("target", "seed", True, "q3: True is not valid; expected a length [m] or None"),
        ("target", "seed", np.True_, "q3: np.True_ is not valid"),
        ("target", "seed", False, "q3: False is not valid"),
        ("target", "seed", "0.6", "q3: '0.6' is not valid"),
        ("target", "seed", [0.6], "q3: [0.6] is not valid"),
        ("bools", "seed", 0.6, "x_target:"),
        ("target", "bool-list", 0.6, "q_seed:"),
        (
            "target",
            "bool-array",
            0.6,
            "q_seed: array([False, False, False, False, False, False, False, False]) holds booleans",
        ),
        ("masked", "seed", 0.6, "x_target: a masked array with masked entries [2]"),
        ("target", "masked", 0.6, "q_seed: a masked array with masked entries [0, 7]"),
    ],
)
def test_booleans_and_masked_entries_are_refused(
    sc30: sprayarm.Robot, x_target: str, q_seed: str, q3: object, text: str
) -> None:
    """True was taken as 1.0 (q3=True held telescope 1 at 1 m); a mask was ignored."""
    target = sc30.task(Q_EQ)
    targets = {
        "target": target,
        "bools": [True, False, True, False, False],
        "masked": np.ma.masked_array(target, mask=[0, 0, 1, 0, 0]),
    }
    seeds = {
        "seed": Q_EQ + 0.01,
        "bool-list": [True] + [0.0] * 7,
        "bool-array": np.zeros(8, dtype=bool),
        "masked": np.ma.masked_array(Q_EQ, mask=[1, 0, 0, 0, 0, 0, 0, 1]),
    }
    solver = sprayarm.ConstrainedSolver(sc30)
    for _ in range(2):  # the first call compiles nothing new; the second takes the warm path
        with pytest.raises(sprayarm.InputError) as info:
            solver.solve(targets[x_target], seeds[q_seed], q3)  # type: ignore[arg-type]
        assert str(info.value).startswith(text)


def test_a_masked_array_without_masked_entries_is_its_data(sc30: sprayarm.Robot) -> None:
    solver = sprayarm.ConstrainedSolver(sc30)
    target = sc30.task(Q_EQ)
    plain = solver.solve(target, Q_EQ + 0.01, 0.6)
    masked = solver.solve(np.ma.masked_array(target), np.ma.masked_array(Q_EQ + 0.01), 0.6)
    np.testing.assert_array_equal(masked.q, plain.q)


def long_chain_urdf(path: Path, joints: int) -> None:
    """A planar-ish chain of `joints` revolute joints j1..jN with limits of +-0.1 rad."""
    parts = ['<robot name="long"><link name="l0"/>']
    for i in range(1, joints + 1):
        axis = ("0 0 1", "0 1 0", "1 0 0")[i % 3]
        parts.append(
            f'<link name="l{i}"/><joint name="j{i}" type="revolute"><parent link="l{i - 1}"/>'
            f'<child link="l{i}"/><origin xyz="0.05 0 0.01"/><axis xyz="{axis}"/>'
            '<limit lower="-0.1" upper="0.1" velocity="1"/></joint>'
        )
    parts.append("</robot>")
    path.write_text("".join(parts), encoding="utf-8")


@pytest.mark.parametrize("joints", [8, 53, 54, 64, 70])
def test_violated_limits_of_long_chains(tmp_path: Path, joints: int) -> None:
    """The kernel's bit mask of violated joints overflows past 63 joints (j65 and j69
    came back as j1 and j5) and loses bits past 53 (a float); the names are right for
    every chain length."""
    urdf = tmp_path / "long.urdf"
    long_chain_urdf(urdf, joints)
    robot = sprayarm.load_robot(urdf)
    assert robot.n_joints == joints
    outside = sorted({0, joints - 1, min(joints - 1, 64), min(joints - 1, 68), joints // 2})
    q = np.zeros(joints)
    q[outside] = [0.5 if k % 2 else -0.5 for k in range(len(outside))]
    result = sprayarm.ConstrainedSolver(robot).solve(robot.task(q), q)
    assert result.converged and result.iterations == 0
    np.testing.assert_array_equal(result.q, q)
    assert result.violated_limits == tuple(f"j{k + 1}" for k in outside)
    assert result.violated_limits == robot.violated_limits(q)
    inside = sprayarm.ConstrainedSolver(robot).solve(robot.task(np.zeros(joints)), np.zeros(joints))
    assert inside.violated_limits == ()
