"""Compiled scalar helpers of one actuator (Numba, inline="always", no allocation): the
building blocks of the plant kernels in kernels.py, for other kernels too.

They take scalars, not the packed array: an array argument of an inlined helper with
branches makes Numba count references (atomic NRT_incref/decref) on every call, which
cost more than the arithmetic. The NumPy reference of the same formulas is geometry.py
and reference.py.
"""

from __future__ import annotations

import math

import numba as nb

from sprayarm.hydraulics.geometry import LEVER


@nb.njit(cache=True, inline="always")
def length_rate_of(geometry, lever_sum, lever_product, offset, q_i):  # type: ignore[no-untyped-def]
    """dL/dq at q_i [m/rad] of a lever (0 where L = 0); 1 for telescopes and rotary
    actuators. Arguments: the joint's GEOMETRY, LEVER_SUM, LEVER_PROD, OFFSET entries."""
    rate = 1.0
    if geometry == LEVER:
        theta = q_i + offset
        squared = lever_sum - lever_product * math.cos(theta)
        rate = 0.5 * lever_product * math.sin(theta) / math.sqrt(squared) if squared > 0.0 else 0.0
    return rate


@nb.njit(cache=True, inline="always")
def displacement_of(geometry, extend, retract, lever_sum, lever_product, offset, q_i, direction):  # type: ignore[no-untyped-def]
    """D(q_i, sign(direction)) > 0 [m^3/rad] or [m^3/m] (direction >= 0 is positive): the
    EXTEND entry when the motion extends the cylinder, else RETRACT, times |dL/dq|."""
    rate = length_rate_of(geometry, lever_sum, lever_product, offset, q_i)
    area = extend if (direction >= 0.0) == (rate >= 0.0) else retract
    return area * abs(rate)


@nb.njit(cache=True, inline="always")
def spool_target_of(command, deadband, inv_span):  # type: ignore[no-untyped-def]
    """The spool position a command in [-1, 1] asks for: 0 inside the deadband (and for
    NaN), rising linearly from 0 at the deadband to +-1 at the saturation (continuous),
    +-1 beyond. inv_span = 1 / (saturation - deadband)."""
    magnitude = abs(command)
    opening = 0.0
    if magnitude > deadband:
        opening = min((magnitude - deadband) * inv_span, 1.0)
    return opening if command > 0.0 else -opening


@nb.njit(cache=True, inline="always")
def valve_flow_of(rated, lower, upper, spool_i, q_i):  # type: ignore[no-untyped-def]
    """Demanded flow rated * spool [m^3/s]; 0 when the joint pushes against a hard stop."""
    flow = rated * spool_i
    if (flow > 0.0 and q_i >= upper) or (flow < 0.0 and q_i <= lower):
        flow = 0.0
    return flow
