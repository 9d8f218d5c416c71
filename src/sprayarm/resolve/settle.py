"""Move a start pose onto the null-space constraints with the nozzle held (compiled).

`settle_on_constraints` integrates the exact constraint motion of `NullSpaceResolver`
(c_dot = -k c, see resolve/nullspace.py) with a zero task velocity and task feedback on
x_ref, in explicit Euler steps:

    q_{j+1} = q_j + dt * qdot(q_j, xdot = 0, x_ref)        j = 0 .. steps - 1

It is the loop `q = q + dt * exact.step(q, zeros(5), x_ref=x_ref)` in Python (kept as
`settle_on_constraints_reference` for the tests), run in one compiled call: the same
kernel (`nullspace_step_kernel`) on the same packed arrays, the same operations in the
same order, so the two agree to the last bit (the tests allow 1e-12). The kernel stops
when a step leaves q unchanged to the bit (from there every step repeats it: the result
is the same as after all `steps`); from a start pose off the constraints by up to the
joints' ranges that takes about 1,500 to 2,000 of the default 3,000 steps.
"""

from __future__ import annotations

from typing import Any

import numba as nb
import numpy as np
from numpy.typing import NDArray

from sprayarm import _validate
from sprayarm._jit import njit_on_first_call
from sprayarm.errors import InputError
from sprayarm.resolve.kernels import nullspace_step_kernel
from sprayarm.resolve.nullspace import NullSpaceResolver
from sprayarm.robot.kernels import F1, I64, IN1, MODEL, OK

FloatArray = NDArray[np.float64]
MAX_STEPS = 10_000_000


@njit_on_first_call(I64(F1, IN1, MODEL, I64, nb.float64), live=False)
def settle_kernel(q, x_ref, packed, steps, dt):  # type: ignore[no-untyped-def]
    """q (n,) moved in place by `steps` Euler steps of dt [s] of the null-space step with
    xdot = 0 and the reference x_ref (5,). Returns OK, or the first step's input status
    (q, x_ref not finite: status + 10 * argument index, as nullspace_step_kernel)."""
    n = q.shape[0]
    qdot = np.empty(n)
    zero = np.zeros(5)
    for _ in range(steps):
        status = nullspace_step_kernel(q, zero, x_ref, packed, qdot)
        if status % 10 == 1 or status % 10 == 2:  # BAD_LENGTH, NOT_FINITE: bad input
            return status
        moved = False
        for i in range(n):
            after = q[i] + dt * qdot[i]
            moved = moved or after != q[i]
            q[i] = after
        if not moved:  # a fixed point in floating point: every further step repeats this one
            break
    return OK


def _exact_resolver(resolver: NullSpaceResolver, gain: float) -> NullSpaceResolver:
    """The resolver's robot, weights and task feedback with exact constraint motion at
    the decay rate `gain` [1/s] for every constraint."""
    return NullSpaceResolver(
        resolver.robot,
        resolver.weights,
        np.full(len(resolver.gains), gain),
        constraint_motion="exact",
        task_feedback_gain=resolver.task_feedback_gain,
    )


def _checked(
    resolver: Any, q: Any, x_ref: Any, steps: Any, dt: Any, gain: Any
) -> tuple[NullSpaceResolver, FloatArray, FloatArray, int, float]:
    if not isinstance(resolver, NullSpaceResolver):
        raise InputError(f"resolver: {type(resolver).__name__}; expected a NullSpaceResolver")
    q = _validate.vector("q", q, resolver.robot.n_joints, what="joint values")
    x_ref = _validate.vector("x_ref", x_ref, 5, what="[x, y, z, alpha, beta]")
    steps = _validate.whole_number("steps", steps, low=0, high=MAX_STEPS)
    dt = _validate.real_number("dt", dt, low=0.0, high=1.0, unit="s")
    gain = _validate.real_number("gain", gain, low=0.0, high=_validate.MAX_MAGNITUDE, unit="1/s")
    return resolver, q, x_ref, steps, dt


def settle_on_constraints(
    resolver: NullSpaceResolver,
    q: Any,
    x_ref: Any,
    *,
    steps: int = 3000,
    dt: float = 0.01,
    gain: float = 2.0,
) -> FloatArray:
    """The configuration q (n,) moved onto the null-space constraints (eqs. 3, 4, 15)
    with the nozzle held at x_ref (5,) [m, rad]: `steps` Euler steps of dt [s] of the
    exact constraint motion, every constraint decaying at `gain` [1/s] (the defaults:
    30 s at 2 1/s). The resolver's robot, weights and task feedback gain are used; its
    own constraint motion and gains are not. Returns a new array (q is not changed).

    Raises InputError for a q or x_ref of the wrong shape or not finite, steps outside
    0 .. MAX_STEPS, dt outside [0, 1] s or a negative gain. The result may lie beyond
    the joint limits (`resolver.robot.violated_limits` tells).
    """
    resolver, q, x_ref, steps, dt = _checked(resolver, q, x_ref, steps, dt, gain)
    exact = _exact_resolver(resolver, float(gain))
    moved = np.array(q, dtype=np.float64)  # a writable copy, C-contiguous
    status = settle_kernel(moved, np.ascontiguousarray(x_ref), exact.packed, steps, dt)
    if status != OK:  # the inputs were checked: the motion ran off to non-finite values
        raise InputError(f"settle_on_constraints: q or x_ref not finite during the motion (status {status})")
    return moved


def settle_on_constraints_reference(
    resolver: NullSpaceResolver,
    q: Any,
    x_ref: Any,
    *,
    steps: int = 3000,
    dt: float = 0.01,
    gain: float = 2.0,
) -> FloatArray:
    """`settle_on_constraints` as a Python loop over `NullSpaceResolver.step` (slow; the
    reference of the tests)."""
    resolver, q, x_ref, steps, dt = _checked(resolver, q, x_ref, steps, dt, gain)
    exact = _exact_resolver(resolver, float(gain))
    zero = np.zeros(5)
    for _ in range(steps):
        q = q + dt * exact.step(q, zero, x_ref=x_ref)
    return np.asarray(q, dtype=np.float64)
