"""Paper 3.2: the null-space method, checked through the paper's equations as properties."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize
from hypothesis import given, settings
from hypothesis import strategies as st

import sprayarm
from sprayarm.resolve import reference

RNG_SEED = 20261213
# a configuration away from the constraints' zero set, near the working pose of fig. 2
Q_WORK = np.array([0.3, 0.4, 0.6, 0.1, 0.0, 1.0, 0.2, -0.3])


@pytest.fixture(scope="module")
def sc30() -> sprayarm.Robot:
    return sprayarm.load_robot()


def working_configurations(robot: sprayarm.Robot, count: int, seed: int = RNG_SEED) -> np.ndarray:
    """Random in-limit configurations with the jet at least 25 deg from the tunnel axis."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        q = rng.uniform(robot.lower, robot.upper)
        if abs(np.cos(robot.task(q)[4])) > np.cos(np.radians(65)):
            out.append(q)
    return np.array(out)


def test_jacobian_times_weighted_pseudoinverse_is_identity(sc30: sprayarm.Robot) -> None:
    """J Jw# = I (eq. 9): with no constraint motion, step(q, e_i) is column i of Jw#."""
    resolver = sprayarm.NullSpaceResolver(sc30, gains=np.zeros(3))
    for q in working_configurations(sc30, 50):
        jw_pinv = np.column_stack([resolver.step(q, e) for e in np.eye(5)])
        np.testing.assert_allclose(sc30.task_jacobian(q) @ jw_pinv, np.eye(5), atol=1e-11)


def test_constraint_motion_lies_in_the_null_space(sc30: sprayarm.Robot) -> None:
    """J (I - J# J) phi_dot = 0: with xdot = 0 the step does not move the nozzle."""
    for motion in ("paper", "exact"):
        resolver = sprayarm.NullSpaceResolver(sc30, constraint_motion=motion)
        for q in working_configurations(sc30, 50):
            qdot = resolver.step(q, np.zeros(5))
            assert np.linalg.norm(qdot) > 1e-6  # the constraints are violated: it moves
            scale = 1.0 + np.linalg.norm(qdot)
            np.testing.assert_allclose(sc30.task_jacobian(q) @ qdot, 0.0, atol=1e-10 * scale)


def test_projector_annihilates_jacobian(sc30: sprayarm.Robot) -> None:
    """J N = 0 and N N = N for N = I - J# J with J# of eq. (8)."""
    for q in working_configurations(sc30, 20):
        jac = sc30.task_jacobian(q)
        null = np.eye(8) - jac.T @ np.linalg.solve(jac @ jac.T, jac)
        np.testing.assert_allclose(jac @ null, 0.0, atol=1e-12)
        np.testing.assert_allclose(null @ null, null, atol=1e-12)


def test_step_tracks_task_velocity(sc30: sprayarm.Robot) -> None:
    """J qdot = xdot for the full law (10), both constraint motions."""
    rng = np.random.default_rng(RNG_SEED)
    for motion in ("paper", "exact"):
        resolver = sprayarm.NullSpaceResolver(sc30, constraint_motion=motion)
        for q in working_configurations(sc30, 30):
            xdot = rng.normal(size=5) * [0.3, 0.3, 0.3, 0.2, 0.2]
            np.testing.assert_allclose(sc30.task_jacobian(q) @ resolver.step(q, xdot), xdot, atol=1e-11)


def test_weighted_step_is_the_constrained_minimum(sc30: sprayarm.Robot) -> None:
    """With no constraint motion the step minimises qdot^T W qdot subject to J qdot = xdot
    (eq. 9, cost of eq. 13), checked against SciPy's SLSQP solving that problem."""
    resolver = sprayarm.NullSpaceResolver(sc30, gains=np.zeros(3))
    weights = np.diag(sc30.redundancy.weights)
    rng = np.random.default_rng(RNG_SEED)
    for q in working_configurations(sc30, 10):
        jac = sc30.task_jacobian(q)
        xdot = rng.normal(size=5) * 0.2
        ours = resolver.step(q, xdot)
        solved = scipy.optimize.minimize(
            lambda v: v @ weights @ v,
            np.zeros(8),
            jac=lambda v: 2.0 * weights @ v,
            constraints=[
                {"type": "eq", "fun": lambda v, j=jac, x=xdot: j @ v - x, "jac": lambda v, j=jac: j}
            ],
            method="SLSQP",
            options={"ftol": 1e-14, "maxiter": 500},
        )
        assert solved.success, solved.message
        np.testing.assert_allclose(ours, solved.x, atol=1e-6)
        assert ours @ weights @ ours <= solved.x @ weights @ solved.x + 1e-12


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    scale=st.floats(1e-4, 1.0),
)
def test_any_other_solution_costs_more_oil(seed: int, scale: float) -> None:
    """Adding any null-space motion to the weighted step raises qdot^T W qdot."""
    robot = sprayarm.load_robot()
    resolver = sprayarm.NullSpaceResolver(robot, gains=np.zeros(3))
    rng = np.random.default_rng(seed)
    q = working_configurations(robot, 1, seed=seed)[0]
    jac = robot.task_jacobian(q)
    xdot = rng.normal(size=5) * 0.2
    best = resolver.step(q, xdot)
    basis = scipy.linalg.null_space(jac)  # (8, 3)
    other = best + basis @ (rng.normal(size=3) * scale)
    np.testing.assert_allclose(jac @ other, xdot, atol=1e-10)
    weights = robot.redundancy.weights
    assert (other**2 * weights).sum() > (best**2 * weights).sum()


def test_step_matches_numpy_reference(sc30: sprayarm.Robot) -> None:
    """The compiled step equals the NumPy reference (eqs. 8-10, 16), with and without the
    task feedback, for both constraint motions."""
    rng = np.random.default_rng(RNG_SEED)
    for motion in ("paper", "exact"):
        resolver = sprayarm.NullSpaceResolver(sc30, constraint_motion=motion)
        for q in working_configurations(sc30, 30):
            xdot = rng.normal(size=5) * 0.2
            x_ref = sc30.task(q) + rng.normal(size=5) * 0.01
            for ref in (None, x_ref):
                expected = reference.nullspace_step(
                    sc30,
                    q,
                    xdot,
                    weights=resolver.weights,
                    gains=resolver.gains,
                    constraint_motion=motion,
                    x_ref=ref,
                    task_feedback_gain=resolver.task_feedback_gain,
                )
                np.testing.assert_allclose(resolver.step(q, xdot, x_ref=ref), expected, atol=1e-10)


def test_paper_constraint_motion_is_equation_16(sc30: sprayarm.Robot) -> None:
    """phi_dot = [k1 (q5 + q1/3), k2 (q4 - (1 + q2)/6), k3 (q6/3 - q3/1.85), 0, 0, 0, 0, 0]."""
    gains = np.array([0.7, 1.3, 2.1])
    resolver = sprayarm.NullSpaceResolver(sc30, gains=gains)
    q = Q_WORK
    expected = np.zeros(8)
    expected[0] = gains[0] * (q[4] + q[0] / 3)
    expected[1] = gains[1] * (q[3] - (1 + q[1]) / 6)
    expected[2] = gains[2] * (q[5] / 3 - q[2] / 1.85)
    np.testing.assert_allclose(resolver.phi_dot(q), expected, atol=1e-15)
    jac = sc30.task_jacobian(q)
    null = np.eye(8) - np.linalg.pinv(jac) @ jac
    np.testing.assert_allclose(resolver.step(q, np.zeros(5)), null @ expected, atol=1e-12)


def integrate(resolver: sprayarm.NullSpaceResolver, q0: np.ndarray, seconds: float, dt: float) -> np.ndarray:
    """RK4 integration of qdot = step(q, 0, x_ref = x(q0)); the trajectory (steps + 1, n)."""
    x_ref = resolver.robot.task(q0)
    zero = np.zeros(5)
    q = q0.copy()
    path = [q.copy()]
    for _ in range(round(seconds / dt)):
        k1 = resolver.step(q, zero, x_ref=x_ref)
        k2 = resolver.step(q + dt / 2 * k1, zero, x_ref=x_ref)
        k3 = resolver.step(q + dt / 2 * k2, zero, x_ref=x_ref)
        k4 = resolver.step(q + dt * k3, zero, x_ref=x_ref)
        q = q + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        path.append(q.copy())
    return np.array(path)


def test_exact_constraint_motion_decays_at_rate_k(sc30: sprayarm.Robot) -> None:
    """ "exact": with xdot = 0, c(t) = c(0) exp(-k t) for each constraint while the nozzle
    moves less than 1e-6 m over 10 s."""
    gains = np.array([0.5, 1.0, 2.0])
    resolver = sprayarm.NullSpaceResolver(sc30, gains=gains, constraint_motion="exact")
    path = integrate(resolver, Q_WORK, 10.0, 0.01)
    c0 = resolver.constraint_residuals(Q_WORK)
    for t_index in (100, 500, 1000):
        expected = c0 * np.exp(-gains * t_index * 0.01)
        np.testing.assert_allclose(
            resolver.constraint_residuals(path[t_index]), expected, rtol=1e-6, atol=1e-12
        )
    tips = np.array([sc30.forward(q)[:3, 3] for q in path])
    assert np.linalg.norm(tips - tips[0], axis=1).max() < 1e-6


def test_paper_constraint_motion_decays_at_the_predicted_rates(sc30: sprayarm.Robot) -> None:
    """ "paper" (eq. 16): with xdot = 0 the residuals follow c_dot = C N P K c, whose rates
    scale with k (constraint_decay_rates); the nozzle moves less than 1e-6 m over 10 s."""
    q0 = Q_WORK.copy()
    q0[[4, 3, 2]] = [-q0[0] / 3 + 0.01, (1 + q0[1]) / 6 - 0.01, 0.6]  # small violations
    slow = sprayarm.NullSpaceResolver(sc30, gains=np.full(3, 0.5)).constraint_decay_rates(q0)
    fast = sprayarm.NullSpaceResolver(sc30, gains=np.full(3, 1.0)).constraint_decay_rates(q0)
    np.testing.assert_allclose(np.sort_complex(fast), np.sort_complex(2 * slow), rtol=1e-9)
    for k in (0.5, 1.0):
        resolver = sprayarm.NullSpaceResolver(sc30, gains=np.full(3, k))
        rates = resolver.constraint_decay_rates(q0)
        assert (rates.real < 0).all()
        path = integrate(resolver, q0, 10.0, 0.01)
        # linear prediction c(t) = expm(M t) c0 with M = C N P K at q0
        jac = sc30.task_jacobian(q0)
        null = np.eye(8) - np.linalg.pinv(jac) @ jac
        drive = np.zeros((8, 3))
        drive[[0, 1, 2], [0, 1, 2]] = k
        rate_matrix = resolver.constraint_matrix @ null @ drive
        c0 = resolver.constraint_residuals(q0)
        for t_index in (200, 1000):
            predicted = scipy.linalg.expm(rate_matrix * t_index * 0.01) @ c0
            measured = resolver.constraint_residuals(path[t_index])
            np.testing.assert_allclose(measured, predicted, atol=2e-3 * np.abs(c0).max())
        assert np.linalg.norm(resolver.constraint_residuals(path[-1])) < 0.5 * np.linalg.norm(c0)
        tips = np.array([sc30.forward(q)[:3, 3] for q in path])
        assert np.linalg.norm(tips - tips[0], axis=1).max() < 1e-6


def test_paper_rates_are_reported_for_the_whole_joint_box(sc30: sprayarm.Robot) -> None:
    """constraint_decay_rates agrees with the eigenvalues computed here independently."""
    resolver = sprayarm.NullSpaceResolver(sc30)
    for q in working_configurations(sc30, 10):
        jac = sc30.task_jacobian(q)
        null = scipy.linalg.null_space(jac) @ scipy.linalg.null_space(jac).T
        drive = np.zeros((8, 3))
        drive[[0, 1, 2], [0, 1, 2]] = resolver.gains
        expected = np.sort_complex(np.linalg.eigvals(resolver.constraint_matrix @ null @ drive))
        np.testing.assert_allclose(np.sort_complex(resolver.constraint_decay_rates(q)), expected, atol=1e-10)


def test_task_feedback_removes_drift(sc30: sprayarm.Robot) -> None:
    """Explicit Euler at 1 kHz along a 2 s Cartesian stroke: with x_ref the nozzle stays on
    the integrated reference; without it the error grows larger."""
    resolver = sprayarm.NullSpaceResolver(sc30)
    xdot = np.array([0.0, 0.2, 0.1, 0.05, 0.0])
    dt = 1e-3
    errors = {}
    for feedback in (False, True):
        q = Q_WORK.copy()
        x_ref = sc30.task(q)
        for _ in range(2000):  # x_ref is the reference at the start of each step
            q = q + dt * resolver.step(q, xdot, x_ref=x_ref if feedback else None)
            x_ref = x_ref + dt * xdot
        errors[feedback] = np.linalg.norm(sc30.task(q)[:3] - x_ref[:3])
    assert errors[True] < 2e-6
    assert errors[True] < errors[False] / 10


def test_singular_configuration_holds(sc30: sprayarm.Robot) -> None:
    """Jet along the tunnel axis (beta = 90 deg): the step holds (zeros) and says why."""
    q = np.zeros(8)
    q[7] = np.pi / 2
    resolver = sprayarm.NullSpaceResolver(sc30)
    result = resolver.resolve(q, np.array([0.1, 0, 0, 0, 0]))
    assert not result.ok
    assert "singular" in result.reason
    np.testing.assert_array_equal(result.qdot, 0.0)
    np.testing.assert_array_equal(resolver.step(q, np.zeros(5)), 0.0)


@pytest.mark.parametrize(
    ("q", "xdot", "x_ref", "name"),
    [
        (np.full(8, np.nan), np.zeros(5), None, "q"),
        (np.r_[np.zeros(7), np.inf], np.zeros(5), None, "q"),
        (np.zeros(8), np.r_[np.zeros(4), np.nan], None, "xdot"),
        (np.zeros(8), np.zeros(5), np.r_[np.zeros(4), -np.inf], "x_ref"),
        (np.zeros(7), np.zeros(5), None, "q"),
        (np.zeros((8, 1)), np.zeros(5), None, "q"),
        (np.zeros(8), np.zeros(6), None, "xdot"),
        ([0.0] * 8, "fast", None, "xdot"),
        (np.zeros(8), np.zeros(5), np.zeros(3), "x_ref"),
    ],
)
def test_bad_input_raises(sc30: sprayarm.Robot, q: object, xdot: object, x_ref: object, name: str) -> None:
    """NaN, inf and wrong shapes raise InputError naming the argument; never NaN out."""
    resolver = sprayarm.NullSpaceResolver(sc30)
    with pytest.raises(sprayarm.InputError, match=name):
        resolver.step(q, xdot, x_ref=x_ref)


def test_lists_are_accepted(sc30: sprayarm.Robot) -> None:
    """Python sequences take the slow path and give the same result."""
    resolver = sprayarm.NullSpaceResolver(sc30)
    xdot = [0.1, 0.0, 0.0, 0.0, 0.0]
    np.testing.assert_array_equal(resolver.step(list(Q_WORK), xdot), resolver.step(Q_WORK, np.array(xdot)))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"weights": np.ones(7)}, "weights"),
        ({"weights": np.r_[np.ones(7), 0.0]}, "weights"),
        ({"weights": np.r_[np.ones(7), np.nan]}, "weights"),
        ({"gains": np.ones(2)}, "gains"),
        ({"gains": [1.0, -1.0, 1.0], "constraint_motion": "exact"}, "gains"),
        ({"constraint_motion": "fast"}, "constraint_motion"),
        ({"task_feedback_gain": -1.0}, "task_feedback_gain"),
    ],
)
def test_bad_parameters_raise(sc30: sprayarm.Robot, kwargs: dict[str, object], match: str) -> None:
    """Out-of-range or ill-shaped resolver parameters raise InputError naming them."""
    with pytest.raises(sprayarm.InputError, match=match):
        sprayarm.NullSpaceResolver(sc30, **kwargs)  # type: ignore[arg-type]


def test_defaults_come_from_the_description(sc30: sprayarm.Robot) -> None:
    """None means the paper's values in sc30.yaml: W of eq. (14) and the file's gains."""
    resolver = sprayarm.NullSpaceResolver(sc30)
    np.testing.assert_array_equal(resolver.weights, [37, 78, 100, 39, 25, 25, 12, 9])
    np.testing.assert_array_equal(resolver.gains, [c.gain for c in sc30.redundancy.nullspace_constraints])
    np.testing.assert_array_equal(resolver.drive_joints, [0, 1, 2])


# -- garbage the resolver used to take -----------------------------------------------------


@pytest.mark.parametrize(
    "x_ref", [np.zeros(0), np.zeros(4), np.zeros(6), np.zeros((5, 1)), [], [0.0] * 4, np.zeros(5, dtype=bool)]
)
def test_an_x_ref_of_the_wrong_shape_is_refused(sc30: sprayarm.Robot, x_ref: object) -> None:
    """x_ref=np.zeros(0) meant "no reference" to the kernel and was taken silently."""
    resolver = sprayarm.NullSpaceResolver(sc30)
    for call in (resolver.step, resolver.resolve):
        with pytest.raises(sprayarm.InputError, match=r"^x_ref: "):
            call(Q_WORK, np.zeros(5), x_ref=x_ref)


@pytest.mark.parametrize(
    ("q", "xdot", "x_ref", "text"),
    [
        (np.ma.masked_array(Q_WORK, mask=[1, 0, 0, 0, 0, 0, 0, 0]), np.zeros(5), None, "q: a masked array"),
        (Q_WORK, np.ma.masked_array(np.zeros(5), mask=[0, 0, 0, 0, 1]), None, "xdot: a masked array"),
        (Q_WORK, np.zeros(5), np.ma.masked_array(np.zeros(5), mask=[0, 1, 0, 0, 0]), "x_ref: a masked array"),
        ([True] * 8, np.zeros(5), None, "q: "),
        ([*Q_WORK[:7].tolist(), True], np.zeros(5), None, "q: "),
        (
            Q_WORK,
            np.ones(5, dtype=bool),
            None,
            "xdot: array([ True,  True,  True,  True,  True]) holds booleans",
        ),
        (Q_WORK, [0.1, 0.0, 0.0, False, 0.0], None, "xdot: "),
        (Q_WORK, np.zeros(5), [7.0, 0.0, 3.0, True, 0.0], "x_ref: "),
    ],
)
def test_booleans_and_masked_entries_are_refused(
    sc30: sprayarm.Robot, q: object, xdot: object, x_ref: object, text: str
) -> None:
    """Booleans were taken as 1.0 and 0.0, and a mask was ignored (once warm, the kernel
    took a masked array as its data; cold, it raised a bare NumbaTypeError)."""
    resolver = sprayarm.NullSpaceResolver(sc30)
    for _ in range(2):
        for call in (resolver.step, resolver.resolve):
            with pytest.raises(sprayarm.InputError) as info:
                call(q, xdot, x_ref=x_ref)
            assert str(info.value).startswith(text)


@pytest.mark.parametrize(
    ("kwargs", "text"),
    [
        ({"task_feedback_gain": True}, "task_feedback_gain: True is not valid"),
        ({"task_feedback_gain": "5"}, "task_feedback_gain: '5' is not valid"),
        ({"task_feedback_gain": 10**400}, "task_feedback_gain: 1000"),
        ({"weights": [True] * 8}, "weights: "),
        ({"gains": np.ones(3, dtype=bool)}, "gains: array([ True,  True,  True]) holds booleans"),
        ({"constraint_motion": ["paper"]}, "constraint_motion: ['paper']"),
    ],
)
def test_bad_options_are_input_errors(sc30: sprayarm.Robot, kwargs: dict[str, object], text: str) -> None:
    with pytest.raises(sprayarm.InputError) as info:
        sprayarm.NullSpaceResolver(sc30, **kwargs)  # type: ignore[arg-type]
    assert str(info.value).startswith(text)


def test_a_masked_array_without_masked_entries_gives_the_same_step(sc30: sprayarm.Robot) -> None:
    resolver = sprayarm.NullSpaceResolver(sc30)
    xdot = np.array([0.1, 0.0, 0.05, 0.0, 0.0])
    np.testing.assert_array_equal(
        resolver.step(np.ma.masked_array(Q_WORK), xdot), resolver.step(Q_WORK, xdot)
    )


@pytest.mark.parametrize("motion", ["paper", "exact"])
@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), singular=st.booleans(), bad=st.sampled_from(["none", "xdot2", "xdot"]))
def test_paired_steps_are_two_steps_to_the_bit(motion: str, seed: int, singular: bool, bad: str) -> None:
    """nullspace_steps_kernel (the controller step's a and b in one call, the kinematics
    and the factorisations shared) gives what two nullspace_step_kernel calls give, bit
    for bit, with their statuses: at random configurations and task velocities, at the
    singular jet along the tunnel axis (beta = +-90 deg), and with a non-finite task
    velocity (that step's output untouched, as a single call leaves it)."""
    from sprayarm.resolve.kernels import nullspace_step_kernel, nullspace_steps_kernel

    robot = sprayarm.load_robot()
    packed = sprayarm.NullSpaceResolver(robot, constraint_motion=motion).packed
    rng = np.random.default_rng(seed)
    q = rng.uniform(robot.lower, robot.upper)
    if singular:
        q[7] = np.pi / 2 if q[7] > 0 else -np.pi / 2
    xdot, xdot2 = rng.normal(size=5), rng.normal(size=5)
    if bad == "xdot2":
        xdot2[2] = np.nan
    elif bad == "xdot":
        xdot[1] = np.inf
    x_ref = robot.task(q) + rng.normal(scale=0.01, size=5) if seed % 3 else np.empty(0)
    fill = rng.normal(size=8)  # what an untouched output keeps
    one, two = fill.copy(), fill.copy()
    status_one = nullspace_step_kernel(q, xdot, x_ref, packed, one)
    status_two = nullspace_step_kernel(q, xdot2, x_ref, packed, two)
    pair_one, pair_two = fill.copy(), fill.copy()
    statuses = nullspace_steps_kernel(q, xdot, x_ref, packed, pair_one, xdot2, pair_two, True)
    assert statuses == (status_one, status_two)
    assert pair_one.tobytes() == one.tobytes()
    assert pair_two.tobytes() == two.tobytes()
    alone = fill.copy()
    alone_two = fill.copy()
    statuses = nullspace_steps_kernel(q, xdot, x_ref, packed, alone, xdot2, alone_two, False)
    assert statuses == (status_one, 0)
    assert alone.tobytes() == one.tobytes()
    assert alone_two.tobytes() == fill.tobytes()  # not asked: untouched
