"""The limits method's QP per tick (resolve.limits): the compiled kernel against its
NumPy reference, and both against SciPy on the split-variable form of the flow
constraint (qdot = p - m, p, m >= 0): same optimum, constraints held."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog, lsq_linear, minimize

import sprayarm
from sprayarm.control.params import CAP_MARGIN, setpoint_limits
from sprayarm.control.reference import velocity_bounds
from sprayarm.hydraulics import load_hydraulics
from sprayarm.hydraulics import reference as hyd
from sprayarm.resolve import NullSpaceResolver
from sprayarm.resolve import limits_reference as ref
from sprayarm.resolve.limits import (
    N_EQ,
    LimitsProblem,
    LimitsSettings,
    TickInput,
    limits_packed,
    solve_tick,
    tick_problem,
)

N = 8
DT = 1e-3


@functools.cache
def _setup() -> tuple[sprayarm.Robot, object, np.ndarray, dict[str, np.ndarray], np.ndarray, float]:
    robot = sprayarm.load_robot()
    hydraulics = load_hydraulics(robot)
    resolver = NullSpaceResolver(robot)
    limits = setpoint_limits(robot)
    caps = robot.velocity_limits * CAP_MARGIN
    return robot, hydraulics, resolver.packed, limits, caps, hydraulics.pump.max_flow_m3s * CAP_MARGIN


def random_tick(
    seed: int,
    *,
    speed: float | None = None,
    near_limit: bool = False,
    cos_beta: tuple[float, float] = (0.3, 1.0),
) -> TickInput:
    """A tick as the controller sees it: a setpoint in the limits with |cos beta| within
    `cos_beta`, the reference a little off, a path velocity of `speed` [m/s] (random up
    to 2 m/s) in a random direction, the bounds and flows of the hydraulics at q."""
    robot, hydraulics, _, limits, caps, pump = _setup()
    rng = np.random.default_rng(seed)
    lower, upper = limits["lower"], limits["upper"]
    while True:
        q = lower + rng.uniform(0.02, 0.98, N) * (upper - lower)
        if near_limit:  # some joints within a few mm or mrad of a limit
            pick = rng.random(N) < 0.4
            q = np.where(pick, np.where(rng.random(N) < 0.5, lower, upper) + rng.uniform(-3e-3, 3e-3, N), q)
            q = np.clip(q, lower, upper)
        x = robot.task(q)
        if cos_beta[0] <= abs(np.cos(x[4])) <= cos_beta[1]:
            break
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    speed = rng.uniform(0.05, 2.0) if speed is None else speed
    dxds = np.concatenate([direction * speed, rng.normal(scale=0.1, size=2)])
    cap = np.minimum(hyd.velocity_capacity(hydraulics, q), caps)
    low, high = velocity_bounds(q, cap, lower, upper, limits["braking"], DT)
    d_extend = hyd.flow_for_velocity(hydraulics, q, np.ones(N))[0]
    d_retract = hyd.flow_for_velocity(hydraulics, q, -np.ones(N))[0]
    x_ref = x + rng.normal(scale=2e-3, size=5)
    return TickInput(q, x_ref, dxds, True, low, high, d_extend, d_retract, pump, lower, upper)


def packed(settings_: LimitsSettings | None = None) -> np.ndarray:
    return limits_packed(_setup()[2], settings_)


def flow(qdot: np.ndarray, tick: TickInput) -> float:
    return float(np.sum(np.where(qdot > 0, tick.d_extend * qdot, -tick.d_retract * qdot)))


def objective(problem: LimitsProblem, x: np.ndarray) -> float:
    return float(0.5 * problem.h @ x**2 + problem.g @ x)


def assert_feasible(tick: TickInput, qdot: np.ndarray, mu: float, sigma: float, feedback_gain: float) -> None:
    """J qdot = mu e + sigma v (1e-7 m/s, rad/s: the rounding of the priority weights,
    about 1e5, in the multipliers), the bounds, the pump (1e-9 relative)."""
    robot = _setup()[0]
    x = robot.task(tick.q)
    error = tick.x_ref - x
    error[3] = (error[3] + np.pi) % (2 * np.pi) - np.pi
    residual = robot.task_jacobian(tick.q) @ qdot - (mu * feedback_gain * error + sigma * tick.dxds)
    assert np.abs(residual).max() <= 1e-7
    assert (qdot >= tick.low - 1e-12).all() and (qdot <= tick.high + 1e-12).all()
    assert flow(qdot, tick) <= tick.pump * (1 + 1e-9)
    assert 0.0 <= mu <= 1.0 and 0.0 <= sigma <= 1.0


def split_form(problem: LimitsProblem) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The QP with split variables y = [p (n), m (n), mu, sigma, T], qdot = p - m:
    (expand with x = expand @ y, equality rows, inequality rows, their rhs) with p, m >= 0
    and T >= d_plus . p + d_minus . m among the inequality rows, and the gradient map."""
    n = len(problem.d_plus)
    expand = np.zeros((n + 3, 2 * n + 3))
    expand[:n, :n] = np.eye(n)
    expand[:n, n : 2 * n] = -np.eye(n)
    expand[n:, 2 * n :] = np.eye(3)
    rows_in = problem.rows[N_EQ:] @ expand
    rhs_in = problem.rhs[N_EQ:]
    finite = np.isfinite(rhs_in)
    epigraph = np.concatenate([-problem.d_plus, -problem.d_minus, [0.0, 0.0, 1.0]])
    positive = np.hstack([np.eye(2 * n), np.zeros((2 * n, 3))])
    rows_in = np.vstack([rows_in[finite], epigraph, positive])
    rhs_in = np.concatenate([rhs_in[finite], np.zeros(1 + 2 * n)])
    return expand, problem.rows[:N_EQ] @ expand, rows_in, rhs_in, finite


def scipy_split_solution(problem: LimitsProblem, scale: float) -> tuple[np.ndarray, float]:
    """The QP on the split form by SLSQP: (x as [qdot, mu, sigma, T], objective). SLSQP's
    line search needs the objective scaled (`scale`) and fails on the default priorities
    (values near 1e5); the test that uses it takes moderate ones."""
    expand, rows_eq, rows_in, rhs_in, _ = split_form(problem)
    n = len(problem.d_plus)
    rows_in, rhs_in = rows_in[: -2 * n], rhs_in[: -2 * n]  # p, m >= 0 as bounds
    h, g = problem.h * scale, problem.g * scale

    def f(y: np.ndarray) -> float:
        x = expand @ y
        return float(0.5 * h @ x**2 + g @ x)

    def grad(y: np.ndarray) -> np.ndarray:
        return np.asarray(expand.T @ (h * (expand @ y) + g))

    constraints = [
        {"type": "eq", "fun": lambda y: rows_eq @ y, "jac": lambda y: rows_eq},
        {"type": "ineq", "fun": lambda y: rows_in @ y - rhs_in, "jac": lambda y: rows_in},
    ]
    bounds = [(0.0, None)] * (2 * n) + [(None, None)] * 3
    result = minimize(f, np.zeros(expand.shape[1]), jac=grad, bounds=bounds, constraints=constraints,
                      method="SLSQP", options={"ftol": 1e-14, "maxiter": 1000})  # fmt: skip
    assert result.success, result.message
    return expand @ result.x, float(result.fun) / scale


def kkt_residual(problem: LimitsProblem, qdot: np.ndarray, mu: float, sigma: float) -> float:
    """Optimality of the kernel's point on the split form, by SciPy's bounded least
    squares (lsq_linear): the smallest |grad F - A_eq^T l - A_act^T v| over free l and
    v >= 0 on the inequalities active at the point (slack <= 1e-9), relative to |grad F|.
    Near 0 with the point feasible: the optimum of the (convex) QP."""
    oil = float(np.sum(np.where(qdot > 0, problem.d_plus * qdot, -problem.d_minus * qdot)))
    y = np.concatenate([np.maximum(qdot, 0.0), np.maximum(-qdot, 0.0), [mu, sigma, oil]])
    expand, rows_eq, rows_in, rhs_in, _ = split_form(problem)
    gradient = expand.T @ (problem.h * (expand @ y) + problem.g)
    active = rows_in @ y - rhs_in <= 1e-9
    basis = np.hstack([rows_eq.T, rows_in[active].T])
    lower = np.concatenate([np.full(N_EQ, -np.inf), np.zeros(int(active.sum()))])
    fit = lsq_linear(basis, gradient, bounds=(lower, np.inf), tol=1e-14, max_iter=5000)
    return float(np.linalg.norm(basis @ fit.x - gradient) / np.linalg.norm(gradient))


def largest_sigma(problem: LimitsProblem, mu: float) -> float:
    """max sigma by linprog over the split variables, with the feedback share mu fixed."""
    n = len(problem.d_plus)
    # variables [p, m, sigma]; J (p - m) - sigma v = mu e
    jac, feedback, path = problem.rows[:N_EQ, :n], -problem.rows[:N_EQ, n], -problem.rows[:N_EQ, n + 1]
    low = problem.rhs[N_EQ : N_EQ + 2 * n : 2]
    high = -problem.rhs[N_EQ + 1 : N_EQ + 2 * n : 2]
    a_eq = np.hstack([jac, -jac, -path[:, None]])
    flow_row = np.concatenate([problem.d_plus, problem.d_minus, [0.0]])
    velocity = np.hstack([np.eye(n), -np.eye(n), np.zeros((n, 1))])
    a_ub = np.vstack([flow_row, velocity, -velocity])
    b_ub = np.concatenate([[1.0], high, -low])
    cost = np.zeros(2 * n + 1)
    cost[-1] = -1.0
    bounds = [(0.0, None)] * (2 * n) + [(0.0, 1.0)]
    result = linprog(cost, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=mu * feedback, bounds=bounds, method="highs")
    assert result.status == 0, result.message
    return float(result.x[-1])


SEEDS = range(40)


@pytest.mark.parametrize("seed", SEEDS)
def test_kernel_builds_the_reference_problem(seed: int) -> None:
    """The compiled assembly of the QP equals the NumPy one (1e-10)."""
    tick = random_tick(seed, near_limit=seed % 3 == 0)
    robot = _setup()[0]
    kernel = tick_problem(packed(), tick)
    numpy = ref.tick_problem(robot, tick, LimitsSettings(), robot.redundancy.task_feedback_gain)
    assert numpy is not None
    for name, a, b in zip(LimitsProblem._fields, kernel, numpy, strict=True):
        finite = np.isfinite(b)
        assert np.array_equal(finite, np.isfinite(a)), name
        np.testing.assert_allclose(a[finite], b[finite], rtol=1e-10, atol=1e-10, err_msg=name)


@pytest.mark.parametrize("seed", SEEDS)
def test_kernel_matches_reference_and_scipy(seed: int) -> None:
    """Same optimum as the NumPy reference (1e-8); feasible, and optimal by the KKT
    conditions on the split form checked with SciPy (kkt_residual <= 1e-9)."""
    tick = random_tick(seed, near_limit=seed % 3 == 0)
    robot = _setup()[0]
    gain = robot.redundancy.task_feedback_gain
    result = solve_tick(packed(), tick)
    assert result.status == 0
    assert_feasible(tick, result.qdot, result.mu, result.sigma, gain)
    numpy = ref.limits_step(robot, tick, task_feedback_gain=gain)
    assert numpy.status == 0
    np.testing.assert_allclose(result.qdot, numpy.qdot, atol=1e-8)
    assert result.mu == pytest.approx(numpy.mu, abs=1e-8) and result.sigma == pytest.approx(
        numpy.sigma, abs=1e-8
    )
    problem = tick_problem(packed(), tick)
    assert kkt_residual(problem, result.qdot, result.mu, result.sigma) <= 1e-9


MODERATE = LimitsSettings(path_priority=100.0, feedback_priority=1e4)


@pytest.mark.parametrize("seed", range(12))
def test_same_optimum_as_slsqp(seed: int) -> None:
    """With moderate priorities (SLSQP fails on the defaults, see scipy_split_solution):
    the same optimum as SLSQP on the split form (objective within 1e-10 relative, qdot
    within 1e-7 rad/s or m/s)."""
    tick = random_tick(seed, near_limit=seed % 3 == 0)
    moderate = packed(MODERATE)
    result = solve_tick(moderate, tick)
    assert result.status == 0
    problem = tick_problem(moderate, tick)
    x_scipy, f_scipy = scipy_split_solution(problem, 1e-4)
    x_kernel = np.concatenate([result.qdot, [result.mu, result.sigma, flow(result.qdot, tick) / tick.pump]])
    assert objective(problem, x_kernel) == pytest.approx(f_scipy, rel=1e-10)
    np.testing.assert_allclose(result.qdot, x_scipy[:N], atol=1e-7)


@pytest.mark.parametrize("seed", SEEDS)
def test_path_speed_is_the_largest_feasible(seed: int) -> None:
    """sigma is the largest share of the path velocity that the bounds and the pump allow
    (linprog), within 1e-3: the priority of the path over the oil is a weight (100 pump
    supplies per unit of sigma), not a strict order."""
    tick = random_tick(seed, speed=1.5 + seed * 0.05, near_limit=seed % 3 == 0)
    result = solve_tick(packed(), tick)
    assert result.status == 0
    best = largest_sigma(tick_problem(packed(), tick), result.mu)
    assert best - 1e-3 <= result.sigma <= best + 1e-9


def test_the_pump_bounds_a_fast_path() -> None:
    """A path too fast for the pump: the flow is the supply, sigma < 1, limited_by = n."""
    found = 0
    for seed in range(200):
        tick = random_tick(seed, speed=2.0)
        result = solve_tick(packed(), tick)
        if result.limited_by == N:
            assert result.sigma < 1.0
            assert flow(result.qdot, tick) == pytest.approx(tick.pump, rel=1e-6)
            found += 1
    assert found >= 5


def test_oil_is_spent_where_it_is_cheapest() -> None:
    """At a slow tick the flow is within 2 % of the least flow that realises the same
    mu and sigma (linprog on the split form): the squares that make the optimum unique
    cost little oil."""
    no_pull = packed(LimitsSettings(limit_weight=0.0))  # the pull from the limits costs oil too
    for seed in range(20):
        tick = random_tick(seed, speed=0.3)
        result = solve_tick(no_pull, tick)
        problem = tick_problem(no_pull, tick)
        n = N
        jac, feedback, path = problem.rows[:N_EQ, :n], -problem.rows[:N_EQ, n], -problem.rows[:N_EQ, n + 1]
        low = problem.rhs[N_EQ : N_EQ + 2 * n : 2]
        high = -problem.rhs[N_EQ + 1 : N_EQ + 2 * n : 2]
        least = linprog(
            np.concatenate([problem.d_plus, problem.d_minus]),
            A_eq=np.hstack([jac, -jac]),
            b_eq=result.mu * feedback + result.sigma * path,
            A_ub=np.vstack([np.hstack([np.eye(n), -np.eye(n)]), np.hstack([-np.eye(n), np.eye(n)])]),
            b_ub=np.concatenate([high, -low]),
            bounds=[(0.0, None)] * (2 * n),
            method="highs",
        )
        assert least.status == 0
        assert flow(result.qdot, tick) / tick.pump <= least.fun * 1.02 + 1e-9


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), speed=st.floats(0.0, 3.0), near=st.booleans())
# a vertex held by as many rows as variables where the rounding of the large multipliers
# once left the bound mu >= 0 violated by 4.5e-9 and dependent: reported infeasible
@example(seed=921238966, speed=2.0, near=True)
def test_random_ticks_hold_every_limit(seed: int, speed: float, near: bool) -> None:
    """Any tick: solved, on the path (J qdot = mu e + sigma v), within the bounds and the pump."""
    tick = random_tick(seed, speed=speed, near_limit=near)
    result = solve_tick(packed(), tick)
    assert result.status == 0
    assert_feasible(tick, result.qdot, result.mu, result.sigma, _setup()[0].redundancy.task_feedback_gain)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), speed=st.floats(0.05, 2.0))
def test_near_the_singular_jet_the_path_slows_within_the_limits(seed: int, speed: float) -> None:
    """The jet within 1 to 6 deg of the tunnel axis (|cos beta| 0.02 to 0.1: the rows of
    alpha grow as 1 / cos beta): the tick still solves, stays on the path and within every
    bound and the pump; the speed along the path is what the caps allow (sigma <= 1),
    never joint rates beyond them."""
    tick = random_tick(seed, speed=speed, cos_beta=(0.02, 0.1))
    result = solve_tick(packed(), tick)
    assert result.status == 0
    assert_feasible(tick, result.qdot, result.mu, result.sigma, _setup()[0].redundancy.task_feedback_gain)


def test_no_posture_singularity_inside_the_limits() -> None:
    """What the limits method has to stay away from: the task Jacobian, each column
    scaled by its joint's velocity cap, over 20,000 random configurations within the
    limits (NumPy's SVD). Its smallest singular value is smallest with the nozzle tilt
    at its +-90 deg limit (where the head rotation no longer turns the jet), which the
    limit zone keeps away from (down to 0.034 there, in units of the caps: m/s, rad/s);
    outside that zone and the singular band of the jet (|cos beta| < 0.1) it stays above
    0.15 (seed 20261224): no rank loss in between."""
    robot, _, _, limits, caps, _ = _setup()
    rng = np.random.default_rng(20261224)
    lower, upper = limits["lower"], limits["upper"]
    zone = LimitsSettings().limit_zone * (upper[7] - lower[7])
    weakest_inside, weakest_zone = np.inf, np.inf
    for _ in range(20_000):
        q = rng.uniform(lower, upper)
        x, jac = robot.task_and_jacobian(q)
        if abs(np.cos(x[4])) < 0.1:
            continue
        smallest = np.linalg.svd(jac * caps, compute_uv=False)[-1]
        if min(q[7] - lower[7], upper[7] - q[7]) < zone:
            weakest_zone = min(weakest_zone, smallest)
        else:
            weakest_inside = min(weakest_inside, smallest)
    assert weakest_inside > 0.1
    assert weakest_zone < 0.5 * weakest_inside  # the weakest postures lie in the nozzle tilt's zone


def test_a_joint_in_its_limit_zone_is_drawn_away() -> None:
    """Holding still (no path, no task error) near telescope 2's upper limit, the joint
    moves away from it; in the middle of its range nothing moves."""
    robot, *_ = _setup()
    tick = random_tick(3, speed=0.0)
    middle = 0.5 * (tick.lower + tick.upper)
    q = middle.copy()
    for position, expect in ((middle[5], 0.0), (tick.upper[5] - 0.01, -1.0)):
        q[5] = position
        still = tick._replace(
            q=q.copy(), x_ref=robot.task(q), moving=False, low=-np.full(N, 0.1), high=np.full(N, 0.1)
        )
        result = solve_tick(packed(), still)
        assert result.status == 0
        if expect == 0.0:
            assert np.abs(result.qdot).max() <= 1e-9
        else:
            assert result.qdot[5] < -1e-3


def test_the_kkt_check_rejects_a_point_that_is_not_optimal() -> None:
    """The certificate of test_kernel_matches_reference_and_scipy can fail: the kernel's
    point moved a little in the null space of J (the nozzle velocity unchanged) is not
    optimal."""
    robot = _setup()[0]
    for seed in range(5):
        tick = random_tick(seed, speed=0.3)
        result = solve_tick(packed(), tick)
        problem = tick_problem(packed(), tick)
        null = np.linalg.svd(robot.task_jacobian(tick.q))[2][-1]  # (n,) J null = 0
        moved = result.qdot + 1e-3 * null
        assert kkt_residual(problem, result.qdot, result.mu, result.sigma) <= 1e-9
        assert kkt_residual(problem, moved, result.mu, result.sigma) > 1e-6


def test_controller_params_take_the_limits_method() -> None:
    """method "limits": code 2, the settings after the resolver's packed array; an
    unknown method names the valid ones."""
    from sprayarm.control.kernels import LIMITS
    from sprayarm.control.params import controller_params
    from sprayarm.errors import InputError

    robot, hydraulics, *_ = _setup()
    resolver = NullSpaceResolver(robot)
    options = {"resolver": resolver, "hold_value": 0.6, "servo_gain": 8.0, "dt": DT}
    params = controller_params(robot, hydraulics, method="limits", **options)
    assert params.method == LIMITS
    np.testing.assert_array_equal(params.resolver, packed())
    assert not params.resolver.flags.writeable
    with pytest.raises(
        InputError, match="'fastest' is not valid; expected one of 'nullspace', 'constrained', 'limits'"
    ):
        controller_params(robot, hydraulics, method="fastest", **options)
