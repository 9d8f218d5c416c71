"""Resolution that respects the joint and pump limits and spends the redundancy on least
oil: one small QP per tick (method "limits", beyond the paper).

Variables of a tick: the joint velocities qdot (n,), the share mu in [0, 1] of the task
feedback e = k_task (x_ref - x(q)) and the share sigma in [0, 1] of the path velocity
v = dx/ds that the tick realises, and the total flow T (in units of the pump's supply):

    minimise   T + lambda/2 sum_i (dbar_i qdot_i)^2 + kappa_i/2 (qdot_i - r_i)^2
               - M_mu mu - M_sigma sigma  (+ small squares of mu, sigma, T)
    subject to J(q) qdot = mu e + sigma v                    the nozzle stays on the path
               low_i <= qdot_i <= high_i                     caps; braking towards a limit
               T >= sum_i d_i(sign qdot_i) |qdot_i|          the flow of all actuators
               T <= 1                                        within the pump's supply
               0 <= mu, sigma <= 1

- d_i = D_i(q_i, sign qdot_i) / P: the oil per unit of motion of each actuator (extending
  or retracting, hydraulics.flow_for_velocity) over the supply P: the physical form of
  the paper's oil model (eq. 11, Q_i = w_i |qdot_i|), weighed over the whole motion, not
  only a particular solution; dbar_i their mean. The flow sum is the cost itself; the
  squares (lambda, eq. 13 in physical units) make the optimum unique and continuous from
  tick to tick.
- M_mu >> M_sigma >> the oil: the feedback first (the nozzle never leaves the path), then
  the largest speed along the path, then least oil. When the limits do not allow the
  whole path velocity, sigma < 1 slows the nozzle along its direction.
- kappa_i, r_i: inside a zone at the ends of a joint's range (limit_zone of the range)
  the joint is drawn away from its limit at r_i = limit_gain * depth [rad/s, m/s], with a
  weight rising from 0 at the zone's edge to limit_weight dbar_i^2 at the limit.

The QP is solved by resolve._active_set (dual active set, oil epigraph as implicit
facets). Its NumPy reference is resolve.limits_reference; the tests check both against
SciPy on the split-variable form of the flow constraint.
"""

from __future__ import annotations

import math
from dataclasses import astuple, dataclass
from typing import NamedTuple

import numba as nb
import numpy as np
from numpy.typing import NDArray

from sprayarm._jit import njit_on_first_call
from sprayarm.resolve._active_set import MAX_FACETS, OK, SINGULAR, solve_oil_qp
from sprayarm.robot.kernels import (
    F1,
    IN1,
    JOINT_STRIDE,
    MODEL,
    TIP_STRIDE,
    chain_inline,
    task_rows_inline,
)

FloatArray = NDArray[np.float64]

#: Regularisation of each joint velocity in the objective [1 / (rad/s)^2, 1 / (m/s)^2].
JOINT_REGULARISATION = 1e-6
#: Curvature of the objective in mu, sigma and T (their squares), small against the rest.
SHARE_CURVATURE = 1.0
FLOW_CURVATURE = 1e-3
#: Below this cos(beta) the task angles are undefined: hold.
MIN_COS_BETA = 1e-6
#: The equality rows of a tick and the fixed rows beyond the joint bounds (mu, sigma, pump).
N_EQ = 5
N_SHARES = 5


@dataclass(frozen=True)
class LimitsSettings:
    """The weights of the limits method's objective (module docstring)."""

    oil_quadratic: float = 1.0  # lambda: weight of the squared flows against the flow sum
    path_priority: float = 1e3  # M_sigma, per unit of sigma, in units of the pump's supply
    feedback_priority: float = 1e5  # M_mu
    limit_zone: float = 0.1  # share of each joint's range at either end where it is pushed away
    limit_gain: float = 2.0  # [1/s]: the velocity away from a limit per unit of depth in the zone
    limit_weight: float = 10.0  # the pull's weight at the limit, in units of dbar_i^2

    def packed(self) -> FloatArray:
        """The settings as the kernels read them."""
        return np.array(astuple(self), dtype=np.float64)


SETTINGS_LENGTH = len(astuple(LimitsSettings()))


def problem_sizes(n: int) -> tuple[int, int, int]:
    """(variables, fixed rows, row capacity) of the QP of n joints."""
    nv = n + 3
    fixed = N_EQ + 2 * n + N_SHARES
    return nv, fixed, fixed + MAX_FACETS


def settings_offset(packed: FloatArray) -> int:
    """Where the limits settings start in a resolver's packed array (model, null-space
    parameters of resolve.kernels.pack_nullspace, then the settings)."""
    n = int(packed[0])
    base = 1 + JOINT_STRIDE * n + TIP_STRIDE
    m = int(packed[base])
    return base + 3 + n + m * n + 3 * m


@nb.njit(cache=True, inline="always")
def _offset(packed):  # type: ignore[no-untyped-def]
    n = int(packed[0])
    base = 1 + JOINT_STRIDE * n + TIP_STRIDE
    m = int(packed[base])
    return base, base + 3 + n + m * n + 3 * m


@nb.njit(cache=True, inline="always")
def limits_problem_inline(  # type: ignore[no-untyped-def]
    q, x_ref, dxds, moving, packed, low, high, d_extend, d_retract, pump, lower, upper,
    h, g, rows, rhs, d_plus, d_minus, jac6, jac, x_task,
):  # fmt: skip
    """Fill the QP of one tick (module docstring): h, g (nv,), the first fixed rows of
    rows (capacity, nv) and rhs, d_plus, d_minus (n,); jac6 (6, n), jac (5, n), x_task (5,)
    scratch. packed: the resolver's packed array followed by LimitsSettings.packed().
    Returns SINGULAR when the task angles are undefined at q, else OK."""
    n = q.shape[0]
    nv = n + 3
    base, offset = _offset(packed)
    task_gain = packed[base + 2]
    oil_quadratic = packed[offset]
    path_priority = packed[offset + 1]
    feedback_priority = packed[offset + 2]
    zone_share = packed[offset + 3]
    limit_gain = packed[offset + 4]
    limit_weight = packed[offset + 5]
    pose = chain_inline(q, packed, jac6)
    cosb = task_rows_inline(pose, jac6, x_task, jac)
    if not cosb > MIN_COS_BETA:
        return SINGULAR
    scale = pump if pump < math.inf else 1.0
    for r in range(N_EQ):  # J qdot - mu e - sigma v = 0
        err = x_ref[r] - x_task[r]
        if r == 3:
            err = (err + math.pi) % (2.0 * math.pi) - math.pi
        for i in range(n):
            rows[r, i] = jac[r, i]
        rows[r, n] = -task_gain * err
        rows[r, n + 1] = -dxds[r] if moving else 0.0
        rows[r, n + 2] = 0.0
        rhs[r] = 0.0
    for k in range(N_EQ, N_EQ + 2 * n + N_SHARES):
        for i in range(nv):
            rows[k, i] = 0.0
    for i in range(n):
        k = N_EQ + 2 * i
        rows[k, i] = 1.0  # qdot_i >= low_i
        rhs[k] = low[i]
        rows[k + 1, i] = -1.0  # -qdot_i >= -high_i
        rhs[k + 1] = -high[i]
        d_plus[i] = d_extend[i] / scale
        d_minus[i] = d_retract[i] / scale
        dbar = 0.5 * (d_plus[i] + d_minus[i])
        weight = 0.0
        target = 0.0
        span = upper[i] - lower[i]
        if span < math.inf:
            zone = zone_share * span
            below = lower[i] + zone - q[i]
            above = q[i] - (upper[i] - zone)
            if below > 0.0:
                depth = min(below / zone, 1.0)
                weight = limit_weight * dbar * dbar * depth
                target = limit_gain * below
            elif above > 0.0:
                depth = min(above / zone, 1.0)
                weight = limit_weight * dbar * dbar * depth
                target = -limit_gain * above
        h[i] = oil_quadratic * dbar * dbar + weight + JOINT_REGULARISATION
        g[i] = -weight * target
    k = N_EQ + 2 * n
    rows[k, n] = 1.0  # mu >= 0
    rhs[k] = 0.0
    rows[k + 1, n] = -1.0  # mu <= 1
    rhs[k + 1] = -1.0
    rows[k + 2, n + 1] = 1.0  # sigma >= 0
    rhs[k + 2] = 0.0
    rows[k + 3, n + 1] = -1.0  # sigma <= 1
    rhs[k + 3] = -1.0
    rows[k + 4, n + 2] = -1.0  # T <= 1: the pump
    rhs[k + 4] = -1.0 if pump < math.inf else -math.inf
    h[n] = SHARE_CURVATURE
    g[n] = -feedback_priority
    h[n + 1] = SHARE_CURVATURE
    g[n + 1] = -path_priority if moving else 0.0
    h[n + 2] = FLOW_CURVATURE
    g[n + 2] = 1.0
    return OK


@nb.njit(cache=True, inline="always")
def limits_step_inline(  # type: ignore[no-untyped-def]
    q, x_ref, dxds, moving, packed, low, high, d_extend, d_retract, pump, lower, upper, qdot
):
    """One tick of the limits method at the setpoint q (n,): qdot (n,) into `qdot`, and
    (status, mu, sigma, limited_by, steps). limited_by: -1 when sigma = 1 (or nothing is
    moving), n when the pump bounds it, else the first joint at a bound. On a status
    other than OK, qdot = 0 (hold). Arguments as limits_problem_inline; pump [m^3/s]."""
    n = q.shape[0]
    nv = n + 3
    fixed = N_EQ + 2 * n + N_SHARES
    capacity = fixed + MAX_FACETS
    buffer = np.empty(capacity * (nv + 1) + 3 * nv + 13 * n + 5 + nv * (2 * nv + 7))
    start = 0
    rows = buffer[start : start + capacity * nv].reshape((capacity, nv))
    start += capacity * nv
    rhs = buffer[start : start + capacity]
    start += capacity
    h = buffer[start : start + nv]
    start += nv
    g = buffer[start : start + nv]
    start += nv
    x = buffer[start : start + nv]
    start += nv
    d_plus = buffer[start : start + n]
    start += n
    d_minus = buffer[start : start + n]
    start += n
    jac6 = buffer[start : start + 6 * n].reshape((6, n))
    start += 6 * n
    jac = buffer[start : start + 5 * n].reshape((5, n))
    start += 5 * n
    x_task = buffer[start : start + 5]
    start += 5
    work = buffer[start : start + nv * (2 * nv + 7)]
    active = np.empty(nv + capacity, dtype=np.int64)
    for i in range(n):
        qdot[i] = 0.0
    status = limits_problem_inline(
        q, x_ref, dxds, moving, packed, low, high, d_extend, d_retract, pump, lower, upper,
        h, g, rows, rhs, d_plus, d_minus, jac6, jac, x_task,
    )  # fmt: skip
    if status != OK:
        return status, 0.0, 0.0, -1, 0
    status, steps, k = solve_oil_qp(
        h, g, rows, rhs, N_EQ, N_EQ + 2 * n, N_EQ + 2 * n + 4, fixed, n, d_plus, d_minus, x, work, active
    )
    if status != OK:
        return status, 0.0, 0.0, -1, steps
    for i in range(n):
        qdot[i] = min(max(x[i], low[i]), high[i])  # the polished solution, rounding clipped
    mu = min(max(x[n], 0.0), 1.0)
    sigma = min(max(x[n + 1], 0.0), 1.0) if moving else 0.0
    limited = -1
    if moving and sigma < 1.0 - 1e-9:
        for q_index in range(k):
            if active[q_index] == fixed - 1:  # the pump row (the flow's facets are always active)
                limited = n
                break
        if limited < 0:
            for q_index in range(k):
                row = active[q_index]
                if N_EQ <= row < N_EQ + 2 * n:
                    limited = (row - N_EQ) // 2
                    break
    return OK, mu, sigma, limited, steps


TICK_RESULT = nb.types.Tuple((nb.int64, nb.float64, nb.float64, nb.int64, nb.int64))  # type: ignore[no-untyped-call]


# the controller step (control.kernels) calls this compiled kernel rather than inlining
# limits_step_inline: the QP compiles once; the fast loop's error model (numpy: a
# division by zero gives inf, not an exception)
@njit_on_first_call(
    TICK_RESULT(IN1, IN1, IN1, nb.boolean, MODEL, IN1, IN1, IN1, IN1, nb.float64, IN1, IN1, F1),
    live=True,
    error_model="numpy",
)
def limits_step_kernel(  # type: ignore[no-untyped-def]
    q, x_ref, dxds, moving, packed, low, high, d_extend, d_retract, pump, lower, upper, qdot
):
    """Entry point of limits_step_inline from Python, and the controller step's call."""
    return limits_step_inline(
        q, x_ref, dxds, moving, packed, low, high, d_extend, d_retract, pump, lower, upper, qdot
    )


# compiled at its first call (tick_problem), not at import: a run never needs it
@nb.njit(cache=True)
def limits_problem_kernel(  # type: ignore[no-untyped-def]
    q, x_ref, dxds, moving, packed, low, high, d_extend, d_retract, pump, lower, upper, h, g, rows, rhs,
    d_plus, d_minus,
):  # fmt: skip
    """Entry point of limits_problem_inline from Python (scratch allocated here)."""
    n = q.shape[0]
    return limits_problem_inline(
        q, x_ref, dxds, moving, packed, low, high, d_extend, d_retract, pump, lower, upper, h, g, rows, rhs,
        d_plus, d_minus, np.empty((6, n)), np.empty((5, n)), np.empty(5),
    )  # fmt: skip


class LimitsTick(NamedTuple):
    """One tick of the limits method."""

    qdot: FloatArray  # (n,) joint velocities [rad/s, m/s]
    mu: float  # share of the task feedback realised, [0, 1]
    sigma: float  # share of the path velocity realised, [0, 1]
    limited_by: int  # -1 none, the joint index, n the pump
    status: int  # 0 ok, else resolve._active_set's code (qdot = 0)
    steps: int  # active-set steps


class LimitsProblem(NamedTuple):
    """The QP of one tick as the kernel builds it (module docstring; scaled units)."""

    h: FloatArray  # (nv,) diagonal of the Hessian, nv = n + 3: [qdot, mu, sigma, T]
    g: FloatArray  # (nv,) linear term
    rows: FloatArray  # (fixed, nv): N_EQ equality rows, then rows . x >= rhs
    rhs: FloatArray  # (fixed,)
    d_plus: FloatArray  # (n,) flow per unit of extending motion over the supply
    d_minus: FloatArray  # (n,) and of retracting motion


class TickInput(NamedTuple):
    """What one tick of the limits method reads (SI units; shapes (n,) unless noted)."""

    q: FloatArray  # the setpoint [rad, m]
    x_ref: FloatArray  # (5,) the reference pose
    dxds: FloatArray  # (5,) the path velocity at nominal speed
    moving: bool
    low: FloatArray  # velocity bounds of the tick (<= 0)
    high: FloatArray  # (>= 0)
    d_extend: FloatArray  # oil per unit of motion [m^3/rad, m^3/m], extending
    d_retract: FloatArray  # and retracting
    pump: float  # supply the resolution may use [m^3/s]
    lower: FloatArray  # the setpoints' limits
    upper: FloatArray


def _arrays(tick: TickInput) -> tuple[FloatArray, ...]:
    fields = (tick.q, tick.x_ref, tick.dxds, tick.low, tick.high, tick.d_extend, tick.d_retract)
    return tuple(np.ascontiguousarray(v, dtype=np.float64) for v in (*fields, tick.lower, tick.upper))


def solve_tick(packed: FloatArray, tick: TickInput) -> LimitsTick:
    """One tick by the compiled kernel. packed: resolver packed + LimitsSettings.packed()."""
    q, x_ref, dxds, low, high, d_extend, d_retract, lower, upper = _arrays(tick)
    qdot = np.empty(len(q))
    status, mu, sigma, limited, steps = limits_step_kernel(
        q, x_ref, dxds, bool(tick.moving), packed, low, high, d_extend, d_retract, float(tick.pump), lower,
        upper, qdot,
    )  # fmt: skip
    return LimitsTick(qdot, float(mu), float(sigma), int(limited), int(status), int(steps))


def tick_problem(packed: FloatArray, tick: TickInput) -> LimitsProblem:
    """The QP the kernel solves for this tick."""
    q, x_ref, dxds, low, high, d_extend, d_retract, lower, upper = _arrays(tick)
    n = len(q)
    nv, fixed, capacity = problem_sizes(n)
    h, g, rhs = np.empty(nv), np.empty(nv), np.empty(capacity)
    rows = np.empty((capacity, nv))
    d_plus, d_minus = np.empty(n), np.empty(n)
    limits_problem_kernel(
        q, x_ref, dxds, bool(tick.moving), packed, low, high, d_extend, d_retract, float(tick.pump), lower,
        upper, h, g, rows, rhs, d_plus, d_minus,
    )  # fmt: skip
    return LimitsProblem(h, g, rows[:fixed].copy(), rhs[:fixed].copy(), d_plus, d_minus)


def limits_packed(resolver_packed: FloatArray, settings: LimitsSettings | None = None) -> FloatArray:
    """The array the limits kernels read: a NullSpaceResolver's packed array (the model,
    k_task) followed by the settings (LimitsSettings() when None), read-only."""
    settings = settings if settings is not None else LimitsSettings()
    packed = np.concatenate([np.asarray(resolver_packed, dtype=np.float64), settings.packed()])
    packed.setflags(write=False)
    return packed
