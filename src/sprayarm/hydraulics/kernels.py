"""Compiled hydraulic plant kernels (Numba, cached): valves, cylinders, pump, encoders.

Every function named `*_inline` is compiled with inline="always" and allocates nothing,
so that another Numba kernel (the simulation loop) can call it without a call boundary
(the scalar helpers of one actuator, `length_rate_of`, `displacement_of`,
`spool_target_of` and `valve_flow_of`, are in _joint.py and importable from here).
The thin entry points without the suffix have explicit signatures and can be called
from Python and from Numba alike:

    plant_advance(q, qdot, spool, command, dt, substeps, packed, flows)
        -> (pump_demand_m3s, supply_factor)
    valve_command_for_velocity(q, qdot_wanted, packed, out) -> status
    velocity_capacity(q, packed, out) -> status
    flow_for_velocity(q, qdot, packed, out) -> total flow [m^3/s]
    encoder_read(q, noise, packed, out) -> status

Arrays are float64, C-contiguous, shape (n,); read-only arrays are accepted where the
kernel only reads. A bad call (an array not of length n, dt not in (0, MAX_DT]) leaves
the outputs untouched and returns NaN (plant_advance: (NaN, NaN); flow_for_velocity: NaN)
or BAD_LENGTH + 10 * (index of the argument) as status. A NaN valve command counts as 0
(the valve's neutral position); +-inf clips to +-1. q must be finite (the Python `Plant`
checks it). The mathematics is that of
reference.py; the tests hold the two to 1e-12.

Packed layout (`pack_hydraulics`), n kinematic joints, JOINT_STRIDE = 16 numbers a joint:
    packed[0]                  n
    packed[1]                  pump flow limit [m^3/s]
    packed[2]                  pump pressure [Pa] (not used by the kernels)
    packed[3 + 16 i + k]       joint i, field k:
      0  GEOMETRY     ROTARY (0), LEVER (1) or TELESCOPE (2)
      1  EXTEND       piston area [m^2]; rotary: displacement [m^3/rad]
      2  RETRACT      annulus area [m^2]; rotary: displacement [m^3/rad]
      3  LEVER_SUM    lever: r_a^2 + r_b^2 [m^2]; telescope: L0 [m]; rotary: 0
      4  LEVER_PROD   lever: 2 r_a r_b [m^2]; else 0
      5  OFFSET       lever: phi0 [rad]; else 0
      6  RATED        valve rated flow [m^3/s]
      7  DEADBAND     valve deadband, fraction of command
      8  SATURATION   command at which the spool is fully open, fraction
      9  INV_SPAN     1 / (SATURATION - DEADBAND)
      10 INV_TAU      1 / spool time constant [1/s]
      11 LOWER        joint lower limit [rad] or [m] (may be -inf for a rotary joint)
      12 UPPER        joint upper limit
      13 STEP         encoder resolution [rad] or [m]
      14 INV_STEP     1 / STEP
      15 SIGMA        encoder noise sigma [rad] or [m]
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

from sprayarm._jit import njit_on_first_call
from sprayarm.hydraulics._joint import displacement_of, length_rate_of, spool_target_of, valve_flow_of
from sprayarm.hydraulics.geometry import LEVER, ROTARY, TELESCOPE
from sprayarm.hydraulics.params import HydraulicParams

HEADER = 3
JOINT_STRIDE = 16
GEOMETRY, EXTEND, RETRACT, LEVER_SUM, LEVER_PROD, OFFSET = 0, 1, 2, 3, 4, 5
RATED, DEADBAND, SATURATION, INV_SPAN, INV_TAU = 6, 7, 8, 9, 10
LOWER, UPPER, STEP, INV_STEP, SIGMA = 11, 12, 13, 14, 15

OK = 0
BAD_LENGTH = 1
MAX_DT = 10.0  # [s] longest dt plant_advance accepts in one call

F1 = nb.float64[::1]
RO1 = nb.types.Array(nb.float64, 1, "C", readonly=True)
PACKED = RO1
I64 = nb.int64
F64 = nb.float64
PAIR = nb.types.UniTuple(nb.float64, 2)  # type: ignore[no-untyped-call]

__all__ = [
    "HEADER",
    "JOINT_STRIDE",
    "LEVER",
    "ROTARY",
    "TELESCOPE",
    "displacement_of",
    "encoder_read",
    "flow_for_velocity",
    "length_rate_of",
    "pack_hydraulics",
    "packed_length",
    "plant_advance",
    "spool_target_of",
    "valve_command_for_velocity",
    "valve_flow_of",
    "velocity_capacity",
]


def packed_length(n: int) -> int:
    """Length of the packed parameters of n joints."""
    return HEADER + JOINT_STRIDE * n


def pack_hydraulics(params: HydraulicParams) -> NDArray[np.float64]:
    """The parameters packed for the kernels (layout: module docstring), read-only."""
    n = params.n_joints
    packed = np.zeros(packed_length(n))
    packed[0], packed[1], packed[2] = n, params.pump.max_flow_m3s, params.pump.pressure_pa
    for i in range(n):
        row = packed[HEADER + JOINT_STRIDE * i : HEADER + JOINT_STRIDE * (i + 1)]
        code = int(params.geometry[i])
        row[GEOMETRY] = code
        if code == ROTARY:
            row[EXTEND] = row[RETRACT] = params.rotary_displacement_m3_per_rad[i]
        else:
            row[EXTEND], row[RETRACT] = params.piston_area_m2[i], params.annulus_area_m2[i]
        if code == LEVER:
            ra, rb = params.base_pivot_m[i], params.rod_pivot_m[i]
            row[LEVER_SUM], row[LEVER_PROD] = ra * ra + rb * rb, 2.0 * ra * rb
            row[OFFSET] = params.angle_offset_rad[i]
        elif code == TELESCOPE:
            row[LEVER_SUM] = params.length_at_zero_m[i]
        row[RATED] = params.rated_flow_m3s[i]
        row[DEADBAND], row[SATURATION] = params.deadband[i], params.saturation[i]
        row[INV_SPAN] = 1.0 / (params.saturation[i] - params.deadband[i])
        row[INV_TAU] = 1.0 / params.spool_time_constant_s[i]
        row[LOWER], row[UPPER] = params.lower[i], params.upper[i]
        row[STEP], row[INV_STEP] = params.encoder_step[i], 1.0 / params.encoder_step[i]
        row[SIGMA] = params.encoder_noise_sigma[i]
    packed.setflags(write=False)
    return packed


@nb.njit(cache=True, inline="always")
def _displacement(packed, b, q_i, direction):  # type: ignore[no-untyped-def]
    """displacement_of the joint whose entries start at packed[b]."""
    return displacement_of(
        packed[b + GEOMETRY],
        packed[b + EXTEND],
        packed[b + RETRACT],
        packed[b + LEVER_SUM],
        packed[b + LEVER_PROD],
        packed[b + OFFSET],
        q_i,
        direction,
    )


# -- whole-plant helpers, callable from other kernels ------------------------------------------


@nb.njit(cache=True, inline="always")
def plant_advance_inline(q, qdot, spool, command, dt, substeps, packed, flows):  # type: ignore[no-untyped-def]
    """Advance q, qdot, spool (n,) in place by dt [s] in `substeps` explicit sub-steps.

    Per sub-step h = dt / substeps, for every joint i:
      spool_i += (target(command_i) - spool_i) min(h / tau_i, 1)   (first-order spool)
      Q_i = rated_i spool_i, 0 when pushing against a hard stop      (demand)
    then, with demand = sum |Q_i| and supply factor s = min(1, pump / demand) (flow
    sharing, the same for every joint):
      qdot_i = s Q_i / D_i(q_i, sign Q_i),  q_i += qdot_i h
    and a joint that would pass its limit stops on it (qdot_i and its flow cut to the
    travel left). flows (n,) gets the signed flow per joint averaged over dt [m^3/s].
    Returns (pump demand averaged over dt [m^3/s], supply factor averaged over the
    sub-steps), or (NaN, NaN) for a bad call (nothing changed then).
    """
    n = int(packed[0])
    if (
        q.shape[0] != n
        or qdot.shape[0] != n
        or spool.shape[0] != n
        or command.shape[0] != n
        or flows.shape[0] != n
        or not (dt > 0.0 and dt <= MAX_DT)
    ):
        return math.nan, math.nan
    count = substeps if substeps >= 1 else 1
    h = dt / count
    pump = packed[1]
    for i in range(n):
        flows[i] = 0.0
    demand_total = 0.0
    factor_total = 0.0
    for _ in range(count):
        demand = 0.0
        for i in range(n):
            b = HEADER + JOINT_STRIDE * i
            command_i = command[i]
            if command_i > 1.0:
                command_i = 1.0
            elif command_i < -1.0:
                command_i = -1.0
            gain = min(h * packed[b + INV_TAU], 1.0)
            target = spool_target_of(command_i, packed[b + DEADBAND], packed[b + INV_SPAN])
            spool[i] += (target - spool[i]) * gain
            demand += abs(
                valve_flow_of(packed[b + RATED], packed[b + LOWER], packed[b + UPPER], spool[i], q[i])
            )
        factor = 1.0
        if demand > pump:
            factor = pump / demand
        for i in range(n):
            b = HEADER + JOINT_STRIDE * i
            flow = valve_flow_of(packed[b + RATED], packed[b + LOWER], packed[b + UPPER], spool[i], q[i])
            flow *= factor
            velocity = 0.0
            if flow != 0.0:
                d = _displacement(packed, b, q[i], flow)
                if d > 0.0:
                    velocity = flow / d
                else:  # a lever at its dead point: the joint cannot move
                    flow = 0.0
            moved = q[i] + velocity * h
            if velocity > 0.0 and moved > packed[b + UPPER]:
                moved = packed[b + UPPER]
                actual = (moved - q[i]) / h
                flow *= actual / velocity
                velocity = actual
            elif velocity < 0.0 and moved < packed[b + LOWER]:
                moved = packed[b + LOWER]
                actual = (moved - q[i]) / h
                flow *= actual / velocity
                velocity = actual
            q[i] = moved
            qdot[i] = velocity
            flows[i] += flow
        demand_total += demand
        factor_total += factor
    inverse = 1.0 / count
    for i in range(n):
        flows[i] *= inverse
    return demand_total * inverse, factor_total * inverse


@nb.njit(cache=True, inline="always")
def valve_command_for_velocity_inline(q, qdot_wanted, packed, out):  # type: ignore[no-untyped-def]
    """The steady-state inverse: per joint the command in [-1, 1] whose steady spool gives
    qdot_wanted at q (deadband compensated, no flow sharing, no stops), into out (n,).
    0 for qdot_wanted 0 (or NaN). Returns a status."""
    n = int(packed[0])
    if q.shape[0] != n:
        return BAD_LENGTH
    if qdot_wanted.shape[0] != n:
        return BAD_LENGTH + 10
    if out.shape[0] != n:
        return BAD_LENGTH + 30
    for i in range(n):
        b = HEADER + JOINT_STRIDE * i
        wanted = qdot_wanted[i]
        if not (wanted > 0.0 or wanted < 0.0):
            out[i] = 0.0
            continue
        opening = abs(wanted) * _displacement(packed, b, q[i], wanted) / packed[b + RATED]
        opening = min(opening, 1.0)
        command = packed[b + DEADBAND] + opening * (packed[b + SATURATION] - packed[b + DEADBAND])
        command = min(command, 1.0)
        out[i] = command if wanted > 0.0 else -command
    return OK


@nb.njit(cache=True, inline="always")
def velocity_capacity_inline(q, packed, out):  # type: ignore[no-untyped-def]
    """Per joint the velocity at full valve opening at q, the smaller of the two
    directions [rad/s] or [m/s], into out (n,) (0 at a dead point). Returns a status."""
    n = int(packed[0])
    if q.shape[0] != n:
        return BAD_LENGTH
    if out.shape[0] != n:
        return BAD_LENGTH + 20
    for i in range(n):
        b = HEADER + JOINT_STRIDE * i
        largest = max(_displacement(packed, b, q[i], 1.0), _displacement(packed, b, q[i], -1.0))
        out[i] = packed[b + RATED] / largest if largest > 0.0 else 0.0
    return OK


@nb.njit(cache=True, inline="always")
def flow_for_velocity_inline(q, qdot, packed, out):  # type: ignore[no-untyped-def]
    """Per joint the oil flow |Q_i| = D_i(q_i, sign qdot_i) |qdot_i| [m^3/s] that qdot
    needs at q, into out (n,); returns the sum (NaN for a bad call)."""
    n = int(packed[0])
    if q.shape[0] != n or qdot.shape[0] != n or out.shape[0] != n:
        return math.nan
    total = 0.0
    for i in range(n):
        b = HEADER + JOINT_STRIDE * i
        flow = abs(qdot[i]) * _displacement(packed, b, q[i], qdot[i])
        out[i] = flow
        total += flow
    return total


@nb.njit(cache=True, inline="always")
def encoder_read_inline(q, noise, packed, out):  # type: ignore[no-untyped-def]
    """Encoder readings: q quantized to the resolution (nearest count, halves up) plus
    noise_i * sigma_i, noise (n,) pre-drawn standard normal values. Returns a status."""
    n = int(packed[0])
    if q.shape[0] != n:
        return BAD_LENGTH
    if noise.shape[0] != n:
        return BAD_LENGTH + 10
    if out.shape[0] != n:
        return BAD_LENGTH + 30
    for i in range(n):
        b = HEADER + JOINT_STRIDE * i
        counts = math.floor(q[i] * packed[b + INV_STEP] + 0.5)
        out[i] = counts * packed[b + STEP] + noise[i] * packed[b + SIGMA]
    return OK


# -- typed entry points --------------------------------------------------------------------------


@njit_on_first_call(PAIR(F1, F1, F1, RO1, F64, I64, PACKED, F1))
def plant_advance(q, qdot, spool, command, dt, substeps, packed, flows):  # type: ignore[no-untyped-def]
    """See `plant_advance_inline`."""
    return plant_advance_inline(q, qdot, spool, command, dt, substeps, packed, flows)


@njit_on_first_call(I64(RO1, RO1, PACKED, F1))
def valve_command_for_velocity(q, qdot_wanted, packed, out):  # type: ignore[no-untyped-def]
    """See `valve_command_for_velocity_inline`."""
    return valve_command_for_velocity_inline(q, qdot_wanted, packed, out)


@njit_on_first_call(I64(RO1, PACKED, F1))
def velocity_capacity(q, packed, out):  # type: ignore[no-untyped-def]
    """See `velocity_capacity_inline`."""
    return velocity_capacity_inline(q, packed, out)


@njit_on_first_call(F64(RO1, RO1, PACKED, F1))
def flow_for_velocity(q, qdot, packed, out):  # type: ignore[no-untyped-def]
    """See `flow_for_velocity_inline`."""
    return flow_for_velocity_inline(q, qdot, packed, out)


@njit_on_first_call(I64(RO1, RO1, PACKED, F1))
def encoder_read(q, noise, packed, out):  # type: ignore[no-untyped-def]
    """See `encoder_read_inline`."""
    return encoder_read_inline(q, noise, packed, out)
