"""Velocity saturation that keeps the path: scale the task velocity, not the joints.

The resolved joint velocity is affine in the scale sigma of the task velocity,

    qdot(sigma) = a + sigma b,

with a the part that does not move the nozzle along the path (the null-space motion and
the task-error feedback) and b the part that does (eq. 10 is linear in xdot). The paper's
"velocity of the end-effector is limited by the slowest actuator", made explicit: sigma
is the largest value in [0, 1] for which every joint stays within its velocity cap and
the oil flow of all joints within the pump's supply. The nozzle then slows down along the
path instead of leaving it. Should even sigma = 0 be infeasible (the internal motion
alone too fast), the whole velocity is scaled by mu < 1 as well.

    flow(qdot) = sum_i D_i |qdot_i|,  D_i = d_extend_i (qdot_i > 0) or d_retract_i

is convex and piecewise linear in sigma, so the pump limit is found by bisection.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numba as nb
import numpy as np
from numpy.typing import NDArray

from sprayarm import _validate
from sprayarm.errors import InputError

FloatArray = NDArray[np.float64]
BISECTION_STEPS = 40


class Scaling(NamedTuple):
    """qdot = mu (a + sigma b): sigma scales the path velocity, mu everything."""

    sigma: float  # in [0, 1]: 1 = full speed along the path
    mu: float  # in [0, 1]: < 1 only when the internal motion alone exceeds a limit
    limited_by: int  # -1 none, 0..n-1 the joint, n the pump


@nb.njit(inline="always", cache=True)
def _flow(a, b, sigma, d_extend, d_retract):  # type: ignore[no-untyped-def]
    total = 0.0
    for i in range(a.shape[0]):
        v = a[i] + sigma * b[i]
        total += d_extend[i] * v if v > 0.0 else -d_retract[i] * v
    return total


# called, not inlined into the callers' Numba IR: the controller step has it twice (both
# methods), and inlining it there cost compile time on a first run; LLVM still inlines
# the compiled code where it pays (every division is guarded: no error model to match)
@nb.njit(cache=True)
def task_scale_bounded(a, b, low, high, d_extend, d_retract, pump):  # type: ignore[no-untyped-def]
    """(sigma, mu, limited_by) for qdot = mu (a + sigma b) with low_i <= qdot_i <= high_i
    (low_i <= 0 <= high_i [rad/s, m/s]: the caps, and near a joint's position limit the
    braking bound towards it); d_extend, d_retract (n,) oil per unit of joint motion
    [m^3/rad, m^3/m] >= 0; pump the oil supply [m^3/s] (inf: no limit)."""
    n = a.shape[0]
    sigma = 1.0
    mu = 1.0
    limited_by = -1
    for i in range(n):  # sigma = 0 must be feasible, else scale the internal motion
        scale = 1.0
        if a[i] > high[i]:
            scale = high[i] / a[i]
        elif a[i] < low[i]:
            scale = low[i] / a[i]
        if scale < mu:
            mu = scale
            limited_by = i
    if mu < 1.0:
        sigma = 0.0
    else:
        for i in range(n):  # low_i <= a_i + sigma b_i <= high_i
            if b[i] > 0.0:
                upper = (high[i] - a[i]) / b[i]
            elif b[i] < 0.0:
                upper = (low[i] - a[i]) / b[i]
            else:
                continue
            if upper < sigma:
                sigma = max(upper, 0.0)
                limited_by = i
    if pump < np.inf and _flow(a, b, sigma, d_extend, d_retract) * mu > pump:
        base = _flow(a, b, 0.0, d_extend, d_retract) * mu
        if base >= pump:
            mu = mu * pump / base if base > 0.0 else mu
            sigma = 0.0
        else:
            low, high = 0.0, sigma
            for _ in range(BISECTION_STEPS):
                mid = 0.5 * (low + high)
                if _flow(a, b, mid, d_extend, d_retract) * mu > pump:
                    high = mid
                else:
                    low = mid
            sigma = low
        limited_by = n
    return sigma, mu, limited_by


@nb.njit(inline="always", cache=True)
def task_scale(a, b, cap, d_extend, d_retract, pump):  # type: ignore[no-untyped-def]
    """task_scale_bounded with symmetric caps (n,) > 0: |qdot_i| <= cap_i."""
    return task_scale_bounded(a, b, -cap, cap, d_extend, d_retract, pump)


# compiled at its first call (scale_task_velocity), not at import: the controller step
# calls task_scale_bounded, and a run never needs this entry point
@nb.njit(cache=True)
def task_scale_kernel(a, b, cap, d_extend, d_retract, pump):  # type: ignore[no-untyped-def]
    """Entry point of `task_scale` from Python."""
    return task_scale(a, b, cap, d_extend, d_retract, pump)


def scale_task_velocity(
    a: Any, b: Any, cap: Any, *, d_extend: Any = None, d_retract: Any = None, pump_m3s: float = np.inf
) -> Scaling:
    """The largest path scale sigma in [0, 1] (and mu) keeping mu (a + sigma b) within the
    joint caps and the pump supply. Shapes (n,); SI units."""
    a = _validate.vector("a", a, len(np.atleast_1d(a)))
    n = len(a)
    b = _validate.vector("b", b, n)
    cap = _validate.vector("cap", cap, n)
    if (cap <= 0).any():
        raise InputError(f"cap: {cap.tolist()} must all be positive")
    zeros = np.zeros(n)
    d_extend = zeros if d_extend is None else _validate.vector("d_extend", d_extend, n)
    d_retract = d_extend if d_retract is None else _validate.vector("d_retract", d_retract, n)
    if (d_extend < 0).any() or (d_retract < 0).any():
        raise InputError("d_extend, d_retract: oil per unit of motion must be >= 0")
    if not (pump_m3s > 0):
        raise InputError(f"pump_m3s: {pump_m3s!r} must be positive (inf for no limit)")
    sigma, mu, limited_by = task_scale_kernel(a, b, cap, d_extend, d_retract, float(pump_m3s))
    return Scaling(float(sigma), float(mu), int(limited_by))
