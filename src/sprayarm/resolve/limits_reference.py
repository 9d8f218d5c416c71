"""Plain NumPy reference of resolve.limits: the QP of one tick built from the NumPy
kinematics, and solved by the same dual active-set method written for clarity (a dense
solve of the active rows' system at every step, no factor updates, the facets of the
oil epigraph kept in a list). Used by the tests beside SciPy."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sprayarm.resolve.limits import (
    FLOW_CURVATURE,
    JOINT_REGULARISATION,
    MIN_COS_BETA,
    N_EQ,
    SHARE_CURVATURE,
    LimitsProblem,
    LimitsSettings,
    LimitsTick,
    TickInput,
)
from sprayarm.resolve.reference import task_and_jacobian
from sprayarm.robot import reference as kin
from sprayarm.robot.model import Robot

FloatArray = NDArray[np.float64]
FEASIBILITY = 1e-10


def tick_problem(
    robot: Robot, tick: TickInput, settings: LimitsSettings, task_feedback_gain: float
) -> LimitsProblem | None:
    """The QP of resolve.limits for this tick (None where the task angles are undefined)."""
    q = np.asarray(tick.q, dtype=float)
    n = len(q)
    x, jac = task_and_jacobian(robot, q)
    if not math.hypot(*robot.forward(q)[1:3, 2]) > MIN_COS_BETA:
        return None
    feedback = task_feedback_gain * kin.task_error(np.asarray(tick.x_ref, dtype=float), x)
    path = np.asarray(tick.dxds, dtype=float) if tick.moving else np.zeros(5)
    scale = tick.pump if math.isfinite(tick.pump) else 1.0
    d_plus = np.asarray(tick.d_extend, dtype=float) / scale
    d_minus = np.asarray(tick.d_retract, dtype=float) / scale
    dbar = 0.5 * (d_plus + d_minus)
    lower, upper = np.asarray(tick.lower, dtype=float), np.asarray(tick.upper, dtype=float)
    zone = settings.limit_zone * (upper - lower)
    below = lower + zone - q  # > 0 inside the zone at the lower limit
    above = q - (upper - zone)
    depth = np.where(below > 0.0, np.minimum(below / zone, 1.0), np.where(above > 0.0, above / zone, 0.0))
    depth = np.minimum(np.where(np.isfinite(zone), depth, 0.0), 1.0)
    weight = settings.limit_weight * dbar**2 * depth
    target = np.where(below > 0.0, settings.limit_gain * below, -settings.limit_gain * above)
    target = np.where(depth > 0.0, target, 0.0)
    h = np.concatenate(
        [settings.oil_quadratic * dbar**2 + weight + JOINT_REGULARISATION, [SHARE_CURVATURE] * 2]
    )
    h = np.append(h, FLOW_CURVATURE)
    path_reward = settings.path_priority if tick.moving else 0.0
    g = np.concatenate([-weight * target, [-settings.feedback_priority, -path_reward, 1.0]])
    eye = np.eye(n + 3)
    rows = [np.concatenate([jac[r], [-feedback[r], -path[r], 0.0]]) for r in range(N_EQ)]
    rhs = [0.0] * N_EQ
    for i in range(n):
        rows += [eye[i], -eye[i]]
        rhs += [float(tick.low[i]), -float(tick.high[i])]
    rows += [eye[n], -eye[n], eye[n + 1], -eye[n + 1], -eye[n + 2]]
    rhs += [0.0, -1.0, 0.0, -1.0, -1.0 if math.isfinite(tick.pump) else -math.inf]
    return LimitsProblem(h, g, np.array(rows), np.array(rhs), d_plus, d_minus)


def _facet_row(x: FloatArray, d_plus: FloatArray, d_minus: FloatArray) -> FloatArray:
    """T - sum_j s_j d_j(s_j) x_j >= 0 for the sign pattern s of x."""
    n = len(d_plus)
    row = np.zeros(len(x))
    row[:n] = np.where(x[:n] >= 0.0, -d_plus, d_minus)
    row[-1] = 1.0
    return row


def solve_problem(problem: LimitsProblem, *, max_steps: int = 200) -> tuple[FloatArray, bool]:
    """(x, solved) of the QP by the dual active-set method (resolve._active_set)."""
    h, g = problem.h, problem.g
    hinv = 1.0 / h
    rows = [r for r in problem.rows]
    rhs = list(problem.rhs)
    x = -g * hinv
    active: list[int] = []
    u: list[float] = []

    def directions(p: int) -> tuple[FloatArray, FloatArray]:
        if not active:
            return hinv * rows[p], np.zeros(0)
        a = np.array([rows[i] for i in active])
        r = np.linalg.solve((a * hinv) @ a.T, (a * hinv) @ rows[p])
        return hinv * (rows[p] - a.T @ r), r

    for p in range(N_EQ):
        z, r = directions(p)
        slack = rows[p] @ x - rhs[p]
        if z @ rows[p] <= 1e-12 * (rows[p] * hinv) @ rows[p]:
            if abs(slack) > 1e-9:
                return x, False
            continue
        t = -slack / (z @ rows[p])
        x = x + t * z
        u = [ui - t * ri for ui, ri in zip(u, r, strict=True)] + [t]
        active.append(p)
    n_eq = len(active)
    for _ in range(max_steps):
        slacks = [(rows[i] @ x - rhs[i], i) for i in range(N_EQ, len(rows)) if i not in active]
        facet = _facet_row(x, problem.d_plus, problem.d_minus)
        worst, p = min(slacks, default=(math.inf, -1))
        if facet @ x < min(worst, -FEASIBILITY):
            if not any(np.array_equal(facet, rows[i]) for i in range(len(problem.rows), len(rows))):
                rows.append(facet)
                rhs.append(0.0)
            p = next(i for i in range(len(problem.rows), len(rows)) if np.array_equal(facet, rows[i]))
        elif worst >= -FEASIBILITY:
            break
        u_p = 0.0
        while True:
            z, r = directions(p)
            candidates = [(u[q] / r[q], q) for q in range(n_eq, len(active)) if r[q] > 0.0]
            partial, leaving = min(candidates, default=(math.inf, -1))
            slack = rows[p] @ x - rhs[p]
            zz = z @ rows[p]
            if zz <= 1e-12 * (rows[p] * hinv) @ rows[p]:
                if leaving < 0:
                    return x, False
                u = [ui - partial * ri for ui, ri in zip(u, r, strict=True)]
                u_p += partial
            else:
                t = min(-slack / zz, partial)
                x = x + t * z
                u = [ui - t * ri for ui, ri in zip(u, r, strict=True)]
                u_p += t
                if -slack / zz <= partial:
                    active.append(p)
                    u.append(u_p)
                    break
            del active[leaving], u[leaving]
    else:
        return x, False
    a = np.array([rows[i] for i in active])
    multipliers = np.linalg.solve((a * hinv) @ a.T, np.array([rhs[i] for i in active]) + (a * hinv) @ g)
    return hinv * (a.T @ multipliers - g), True


def limits_step(
    robot: Robot, tick: TickInput, *, settings: LimitsSettings | None = None, task_feedback_gain: float
) -> LimitsTick:
    """resolve.limits.limits_step_inline in NumPy: the tick's joint velocities, mu, sigma.
    limited_by and steps are not computed here (-1, 0)."""
    settings = settings if settings is not None else LimitsSettings()
    n = len(tick.q)
    problem = tick_problem(robot, tick, settings, task_feedback_gain)
    if problem is None:
        return LimitsTick(np.zeros(n), 0.0, 0.0, -1, 3, 0)
    x, solved = solve_problem(problem)
    if not solved:
        return LimitsTick(np.zeros(n), 0.0, 0.0, -1, 5, 0)
    qdot = np.clip(x[:n], tick.low, tick.high)
    sigma = float(np.clip(x[n + 1], 0.0, 1.0)) if tick.moving else 0.0
    return LimitsTick(qdot, float(np.clip(x[n], 0.0, 1.0)), sigma, -1, 0, 0)
