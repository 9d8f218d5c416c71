"""The compiled parts of one control tick: the reference, the controller step and the
supervisor (ARCHITECTURE.md, "One control tick").

    reference (the active mode) -> controller_step -> supervisor -> machine

- `path_reference_inline`: x_ref and dx/ds at the path parameter s of a path table
  (linear interpolation, clamped at the end). A programmed path is a table; the live
  modes (control.mode_kernels) hand the step a two-row table of this tick.
- `controller_step_inline`: resolution at the joint setpoint (paper 3.2 null space or
  3.1 static constraints with Newton-Raphson), path-keeping saturation (resolve.saturation),
  setpoint, joint servos and the valves' inverse model: the valve commands of this tick
  from the measured joints. Its outcome says how far the reference advanced.
- `supervise_inline`: the following error and the solver failures -> a fault code. The
  fault goes to the control unit, which decides the safe state (valves closed).

Each is compiled with inline="always" and allocates nothing, so a fast loop composes
them without a call between them (runtime.loop), and the live controller steps the same
functions one tick at a time. `control.reference` holds their NumPy references.

With the null-space method one tick is (paper eqs. 10, 14, 15, 16):
1. a = step(q_set, 0, x_ref) (internal motion and task feedback) and
   b = step(q_set, dx/ds, x_ref) - a (the motion along the path);
2. the largest sigma, and mu, keeping mu (a + sigma b) within each joint's velocity cap
   and the pump's supply; the path parameter advances by speed_scale sigma mu dt, so a
   slowed nozzle stays on the path;
3. q_set += qdot_cmd dt;
4. servo: qdot_cmd + tau d(qdot_cmd)/dt + K (q_set - q_meas) through the valves' inverse
   model (feed-forward with a lead of the spool time constant tau, position feedback on
   the encoders); the first tick after a hold has no lead (no jump on re-activation).
In the manual mode (one lever per joint) steps 1-2 are: the levers' joint velocities,
each within its velocity bounds (caps, braking towards the limits), and all of them
scaled down together where they would need more oil than the pump supplies.
With the static constraints, steps 1-2 are: Newton-Raphson for x_ref(s + sigma dt) from
q_set, qdot_cmd = (q_new - q_set) / dt, and when that is beyond a cap or the pump, the
step along the path is shortened by the same kind of factor and solved again.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np
from numpy.typing import NDArray

from sprayarm.hydraulics._joint import displacement_of
from sprayarm.hydraulics.kernels import (
    DEADBAND,
    EXTEND,
    GEOMETRY,
    HEADER,
    JOINT_STRIDE,
    LEVER_PROD,
    LEVER_SUM,
    OFFSET,
    RATED,
    RETRACT,
    SATURATION,
)
from sprayarm.resolve.kernels import newton_kernel, nullspace_steps_kernel
from sprayarm.resolve.limits import limits_step_kernel
from sprayarm.resolve.saturation import task_scale_bounded

FloatArray = NDArray[np.float64]

NULLSPACE = 0
CONSTRAINED = 1
LIMITS = 2  # beyond the paper: one QP per tick within the joint and pump limits (resolve.limits)

# fault codes of the supervisor
FAULT_NONE = 0
FAULT_FOLLOWING_ERROR = 1  # the nozzle left the path by more than FOLLOWING_ERROR_M
FAULT_UNREACHABLE = 2  # Newton-Raphson found no in-limit solution for settle ticks
FAULT_BLOCKED = 3  # the path could not advance for settle ticks (a joint at its limit, the pump)
#: The supervisor's fault codes by name, as runs and the protocol report them.
FAULT_NAMES = {
    FAULT_FOLLOWING_ERROR: "following error",
    FAULT_UNREACHABLE: "unreachable",
    FAULT_BLOCKED: "blocked",  # the path could not advance: a joint at its limit, or the pump
}
#: The following-error bound of the supervisor [m].
FOLLOWING_ERROR_M = 0.2


class ControllerParams(NamedTuple):
    """What the controller step needs besides its state (SI units)."""

    method: int  # NULLSPACE or CONSTRAINED
    resolver: FloatArray  # NullSpaceResolver.packed
    newton: FloatArray  # ConstrainedSolver.packed
    hold_value: float  # the held joint's value of eq. 5 [m]
    hydraulics: FloatArray  # hydraulics.pack_hydraulics
    joint_caps: FloatArray  # (n,) velocity caps [rad/s, m/s]
    pump_limit: float  # oil supply the resolution may use [m^3/s]
    servo_gain: float  # K of the position feedback [1/s]
    spool_lead: FloatArray  # (n,) tau, the spool time constants [s]
    dt: float  # control period [s]
    lower: FloatArray  # (n,) the setpoints' lowest values: the joint limits and a margin
    upper: FloatArray  # (n,) their highest values
    braking: FloatArray  # (n,) the deceleration the setpoint may ask near a limit [rad/s^2, m/s^2]


class ControllerState(NamedTuple):
    """The controller's memory between ticks (updated in place)."""

    q_set: FloatArray  # (n,) joint setpoints [rad, m]
    qdot_prev: FloatArray  # (n,) the previous tick's commanded velocity; NaN after a hold (none)


class ControllerWork(NamedTuple):
    """Scratch arrays of the controller step, allocated once (controller_work)."""

    a: FloatArray  # (n,) internal motion and task feedback
    b: FloatArray  # (n,) motion along the path
    qdot_cmd: FloatArray  # (n,) commanded joint velocity
    servo: FloatArray  # (n,) velocity asked of the valves
    cap: FloatArray  # (n,) velocity caps at q_meas
    d_extend: FloatArray  # (n,) oil per unit of motion, extending
    d_retract: FloatArray  # (n,) and retracting
    low: FloatArray  # (n,) the lowest velocity of this tick (cap, braking towards the lower limit)
    ones: FloatArray  # (n,) +1
    minus: FloatArray  # (n,) -1
    zero: FloatArray  # (n,) 0
    q_new: FloatArray  # (n,) Newton-Raphson solution
    zero5: FloatArray  # (5,) 0
    x_next: FloatArray  # (5,) reference ahead
    dxds_next: FloatArray  # (5,)


def controller_work(n: int) -> ControllerWork:
    """Scratch arrays for a chain of n joints."""
    return ControllerWork(
        a=np.empty(n), b=np.empty(n), qdot_cmd=np.empty(n), servo=np.empty(n), cap=np.empty(n),
        d_extend=np.empty(n), d_retract=np.empty(n), low=np.empty(n), ones=np.ones(n), minus=-np.ones(n),
        zero=np.zeros(n), q_new=np.empty(n), zero5=np.zeros(5), x_next=np.empty(5), dxds_next=np.empty(5),
    )  # fmt: skip


class StepOutcome(NamedTuple):
    """What one controller step did."""

    sigma: float  # path speed factor in [0, 1]
    mu: float  # overall speed factor in [0, 1]
    limited: int  # -1 none, the joint index, n = the pump
    failed: int  # 1 when the Newton-Raphson solve failed (method 3.1): hold
    advance: float  # how far the path parameter moved this tick [s of nominal time]


class SupervisorOutcome(NamedTuple):
    """The supervisor's verdict on one tick."""

    fault: int  # FAULT_*
    failed_ticks: int  # consecutive ticks with a failed solve
    blocked_ticks: int  # consecutive ticks in which the path could not advance


@nb.njit(inline="always", cache=True)
def path_reference_inline(path_x, path_dxds, ds, s, x_ref, dxds):  # type: ignore[no-untyped-def]
    """x_ref (5,) and dx/ds (5,) of the path table (rows at spacing ds [s]) at s, by
    linear interpolation; at or beyond the last row its pose and dx/ds = 0. Returns True
    there (the path is done)."""
    last = path_x.shape[0] - 1
    position = s / ds
    if position >= last:
        for r in range(5):
            x_ref[r] = path_x[last, r]
            dxds[r] = 0.0
        return True
    index = int(position)
    frac = position - index
    for r in range(5):
        x_ref[r] = path_x[index, r] + frac * (path_x[index + 1, r] - path_x[index, r])
        dxds[r] = path_dxds[index, r] + frac * (path_dxds[index + 1, r] - path_dxds[index, r])
    return False


@nb.njit(inline="always", cache=True)
def _hold(state, q_meas, command):  # type: ignore[no-untyped-def]
    """Valves closed, the setpoint on the measurement (nothing inherited on resume), no
    previous commanded velocity (NaN: the first tick after the hold has no lead)."""
    for i in range(q_meas.shape[0]):
        command[i] = 0.0
        state.q_set[i] = q_meas[i]
        state.qdot_prev[i] = math.nan
    return StepOutcome(0.0, 0.0, -1, 0, 0.0)


@nb.njit(inline="always", cache=True)
def _nullspace(params, state, work, x_ref, dxds, moving, speed_scale):  # type: ignore[no-untyped-def]
    a, b, qdot_cmd = work.a, work.b, work.qdot_cmd
    n = a.shape[0]
    # a = step(q_set, 0, x_ref) and, moving, b = step(q_set, dx/ds, x_ref): one call, the
    # kinematics and the factorisations shared
    nullspace_steps_kernel(state.q_set, work.zero5, x_ref, params.resolver, a, dxds, b, moving)
    if moving:
        for i in range(n):
            b[i] -= a[i]
    else:
        for i in range(n):
            b[i] = 0.0
    sigma, mu, limited = task_scale_bounded(
        a, b, work.low, work.cap, work.d_extend, work.d_retract, params.pump_limit
    )
    for i in range(n):  # the control unit's scale ramps a controlled stop
        qdot_cmd[i] = speed_scale * mu * (a[i] + sigma * b[i])
    advance = speed_scale * sigma * mu * params.dt if moving else 0.0
    return StepOutcome(sigma, mu, limited, 0, advance)


@nb.njit(inline="always", cache=True)
def _limits(params, state, work, x_ref, dxds, moving, speed_scale):  # type: ignore[no-untyped-def]
    """resolve.limits at the setpoint; params.resolver holds its settings after the
    resolver's. A failed solve (task angles undefined) holds, like method 3.1's."""
    qdot_cmd = work.qdot_cmd
    status, mu, sigma, limited, _ = limits_step_kernel(
        state.q_set, x_ref, dxds, moving, params.resolver, work.low, work.cap, work.d_extend,
        work.d_retract, params.pump_limit, params.lower, params.upper, qdot_cmd,
    )  # fmt: skip
    for i in range(qdot_cmd.shape[0]):  # the control unit's scale ramps a controlled stop
        qdot_cmd[i] *= speed_scale
    failed = 0 if status == 0 else 1
    advance = speed_scale * sigma * params.dt if moving else 0.0
    return StepOutcome(sigma, mu, limited, failed, advance)


# the rarely used branches of the step (the static constraints, the manual mode) are
# called, not inlined into the step's Numba IR: they compile once, and the tick of the
# null-space method stays small; the loop's error model (numpy: a division by zero gives
# inf, not an exception)
@nb.njit(cache=True, error_model="numpy")
def _constrained(params, state, work, path_x, path_dxds, ds, s, moving, speed_scale):  # type: ignore[no-untyped-def]
    qdot_cmd, q_new, x_next = work.qdot_cmd, work.q_new, work.x_next
    n = qdot_cmd.shape[0]
    dt = params.dt
    sigma = speed_scale if moving else 0.0
    mu = 1.0
    limited = -1
    failed = 0
    for attempt in range(3):  # shorten the step along the path until it is feasible
        path_reference_inline(path_x, path_dxds, ds, s + sigma * dt, x_next, work.dxds_next)
        result = newton_kernel(x_next, state.q_set, params.hold_value, params.newton, q_new)
        if result[0] != 0.0 or result[4] != 0.0:  # no solution, or one beyond a limit
            failed = 1
            break
        for i in range(n):
            qdot_cmd[i] = (q_new[i] - state.q_set[i]) / dt
        scale, _, which = task_scale_bounded(
            work.zero, qdot_cmd, work.low, work.cap, work.d_extend, work.d_retract, params.pump_limit
        )
        if scale >= 0.999:
            break
        limited = which
        if attempt == 2:  # still too fast: slow the joints, leaving the path a little
            for i in range(n):
                qdot_cmd[i] *= scale
            mu = scale
            break
        sigma *= scale
    if failed == 1:  # unreachable or not converged: hold
        for i in range(n):
            qdot_cmd[i] = 0.0
        sigma = 0.0
    advance = sigma * dt if moving and failed == 0 else 0.0
    return StepOutcome(sigma, mu, limited, failed, advance)


@nb.njit(cache=True, error_model="numpy")
def _manual(params, work, joint_rate, speed_scale):  # type: ignore[no-untyped-def]
    """The levers' joint velocities joint_rate (n,) within this tick's bounds and the pump."""
    qdot_cmd = work.qdot_cmd
    n = qdot_cmd.shape[0]
    limited = -1
    for i in range(n):
        wanted = speed_scale * joint_rate[i]
        bounded = min(max(wanted, work.low[i]), work.cap[i])
        if bounded != wanted:
            limited = i
        qdot_cmd[i] = bounded
    scale, _, which = task_scale_bounded(
        work.zero, qdot_cmd, work.low, work.cap, work.d_extend, work.d_retract, params.pump_limit
    )
    if scale < 1.0:
        for i in range(n):
            qdot_cmd[i] *= scale
        limited = which
    # the mode's time advances while motion is allowed (the supervisor: never "blocked")
    return StepOutcome(1.0, min(scale, 1.0), limited, 0, speed_scale * params.dt)


@nb.njit(inline="always", cache=True)
def _braking_speed(distance, decel, dt, cap):  # type: ignore[no-untyped-def]
    """The speed, at most cap, towards a limit `distance` away that can still stop before
    it within one period (distance / dt) and at the deceleration decel
    (sqrt(2 decel distance)); far from the limit (both at least cap) it is cap, without a
    root or a division."""
    if distance <= 0.0:
        return 0.0
    if distance >= cap * dt and 2.0 * decel * distance >= cap * cap:
        return cap
    return min(cap, distance / dt, math.sqrt(2.0 * decel * distance))


@nb.njit(inline="always", cache=True)
def velocity_bounds_inline(params, q_set, high, low):  # type: ignore[no-untyped-def]
    """The velocity bounds of this tick from the caps in `high` (n,): low_i = -cap_i and
    high_i = cap_i, tightened near the setpoint limits so that the setpoint never passes
    them and brakes towards them (0 at a limit: the joint may only move away)."""
    dt = params.dt
    for i in range(q_set.shape[0]):
        cap = high[i]
        decel = params.braking[i]
        low[i] = -_braking_speed(q_set[i] - params.lower[i], decel, dt, cap)
        high[i] = _braking_speed(params.upper[i] - q_set[i], decel, dt, cap)


@nb.njit(inline="always", cache=True)
def _displacement(packed, b, q_i, direction):  # type: ignore[no-untyped-def]
    """D(q_i, sign(direction)) of the joint whose entries start at packed[b]."""
    return displacement_of(
        packed[b + GEOMETRY], packed[b + EXTEND], packed[b + RETRACT], packed[b + LEVER_SUM],
        packed[b + LEVER_PROD], packed[b + OFFSET], q_i, direction,
    )  # fmt: skip


@nb.njit(inline="always", cache=True)
def oil_per_motion_inline(q, packed, cap, d_extend, d_retract):  # type: ignore[no-untyped-def]
    """At the measured joints q (n,): the oil per unit of motion extending and retracting
    into d_extend, d_retract (n,) [m^3/rad, m^3/m] and the velocity at full valve
    opening into cap (n,) [rad/s, m/s] (0 at a dead point), each joint's displacement
    evaluated once. The same values as hydraulics.kernels' flow_for_velocity_inline of
    +1 and -1 and velocity_capacity_inline (packed: hydraulics.pack_hydraulics)."""
    for i in range(q.shape[0]):
        b = HEADER + JOINT_STRIDE * i
        extend = _displacement(packed, b, q[i], 1.0)
        retract = _displacement(packed, b, q[i], -1.0)
        d_extend[i] = extend
        d_retract[i] = retract
        largest = max(extend, retract)
        cap[i] = packed[b + RATED] / largest if largest > 0.0 else 0.0


@nb.njit(inline="always", cache=True)
def valve_commands_inline(packed, wanted, d_extend, d_retract, out):  # type: ignore[no-untyped-def]
    """hydraulics.kernels.valve_command_for_velocity_inline with the displacements of this
    tick's joints (oil_per_motion_inline): per joint the command in [-1, 1] whose steady
    spool gives the velocity wanted (n,), deadband compensated, into out (n,); 0 for 0
    (or NaN)."""
    for i in range(out.shape[0]):
        b = HEADER + JOINT_STRIDE * i
        velocity = wanted[i]
        if not (velocity > 0.0 or velocity < 0.0):
            out[i] = 0.0
            continue
        displacement = d_extend[i] if velocity > 0.0 else d_retract[i]
        opening = abs(velocity) * displacement / packed[b + RATED]
        opening = min(opening, 1.0)
        command = packed[b + DEADBAND] + opening * (packed[b + SATURATION] - packed[b + DEADBAND])
        command = min(command, 1.0)
        out[i] = command if velocity > 0.0 else -command


@nb.njit(inline="always", cache=True)
def controller_step_inline(  # type: ignore[no-untyped-def]
    params,
    state,
    work,
    path_x,
    path_dxds,
    ds,
    s,
    x_ref,
    dxds,
    moving,
    speed_scale,
    valves_enabled,
    q_meas,
    command,
    manual,
    joint_rate,
):
    """One controller step: the valve commands (n,) in [-1, 1] of this tick into `command`.

    params: ControllerParams; state: ControllerState (updated); the reference: the path
    table (path_x, path_dxds at spacing ds) at parameter s, with x_ref and dxds its pose
    and slope there (path_reference_inline); moving: the path may advance; speed_scale:
    the control unit's velocity scale (0: no motion); valves_enabled: 0 on e-stop or a
    fault; q_meas: the encoders (n,); work: ControllerWork; manual: the manual mode, the
    joints at the levers' velocities joint_rate (n,) instead of the reference. Returns a
    StepOutcome."""
    n = q_meas.shape[0]
    if valves_enabled == 0 or speed_scale <= 0.0:
        # e-stop or fault (valve enable off), or no motion allowed (enable released,
        # mode off): every valve closed, the boom holds on its valves
        return _hold(state, q_meas, command)
    hydraulics = params.hydraulics
    cap, qdot_cmd, servo = work.cap, work.qdot_cmd, work.servo
    oil_per_motion_inline(q_meas, hydraulics, cap, work.d_extend, work.d_retract)
    for i in range(n):
        cap[i] = min(cap[i], params.joint_caps[i])
    velocity_bounds_inline(params, state.q_set, cap, work.low)  # cap becomes the upper bound
    if manual:
        outcome = _manual(params, work, joint_rate, speed_scale)
    elif params.method == NULLSPACE:
        outcome = _nullspace(params, state, work, x_ref, dxds, moving, speed_scale)
    elif params.method == LIMITS:
        outcome = _limits(params, state, work, x_ref, dxds, moving, speed_scale)
    else:
        outcome = _constrained(params, state, work, path_x, path_dxds, ds, s, moving, speed_scale)
    dt = params.dt
    for i in range(n):  # setpoint
        state.q_set[i] += qdot_cmd[i] * dt
    for i in range(n):  # servo: feed-forward with a lead, position feedback on the encoders
        # no lead on the first tick after a hold (qdot_prev NaN): the velocity that the
        # re-activation starts (the null-space motion at rest) would be a step, and the
        # lead tau (qdot_cmd - 0) / dt a full valve command for one tick; the spool's
        # own lag ramps it in instead (fault case 16: no jump on re-activation)
        prev = state.qdot_prev[i] if state.qdot_prev[i] == state.qdot_prev[i] else qdot_cmd[i]
        lead = params.spool_lead[i] * (qdot_cmd[i] - prev) / dt
        servo[i] = qdot_cmd[i] + lead + params.servo_gain * (state.q_set[i] - q_meas[i])
        state.qdot_prev[i] = qdot_cmd[i]
    valve_commands_inline(hydraulics, servo, work.d_extend, work.d_retract, command)
    return outcome


@nb.njit(inline="always", cache=True)
def supervise_inline(  # type: ignore[no-untyped-def]
    position_error_m, failed, failed_ticks, blocked, blocked_ticks, settle_ticks, count_tick
):
    """The supervisor on one tick: FAULT_FOLLOWING_ERROR when the nozzle is more than
    FOLLOWING_ERROR_M [m] off its reference, FAULT_UNREACHABLE when the solve failed for
    more than settle_ticks ticks in a row, FAULT_BLOCKED when the path could not advance
    (blocked: 1) for more than settle_ticks ticks in a row (it cannot be followed: a joint
    at its limit, the pump). count_tick: False when this tick was judged already (the
    first row of a later chunk repeats the last one)."""
    if count_tick:
        failed_ticks = failed_ticks + 1 if failed == 1 else 0
        blocked_ticks = blocked_ticks + 1 if blocked == 1 else 0
    fault = FAULT_NONE
    if position_error_m > FOLLOWING_ERROR_M:
        fault = FAULT_FOLLOWING_ERROR
    elif failed_ticks > settle_ticks:
        fault = FAULT_UNREACHABLE
    elif blocked_ticks > settle_ticks:
        fault = FAULT_BLOCKED
    return SupervisorOutcome(fault, failed_ticks, blocked_ticks)


@nb.njit(cache=True, error_model="numpy")
def controller_step(  # type: ignore[no-untyped-def]
    params, state, work, path_x, path_dxds, ds, s, moving, speed_scale, valves_enabled, q_meas, command,
    manual=False, joint_rate=None,
):  # fmt: skip
    """Entry point of one controller step from Python (the reference taken at s): the
    outcome and whether the path is done. manual, joint_rate (n,): the manual mode."""
    x_ref = np.empty(5)
    dxds = np.empty(5)
    at_end = path_reference_inline(path_x, path_dxds, ds, s, x_ref, dxds)
    rates = work.zero if joint_rate is None else joint_rate
    outcome = controller_step_inline(
        params, state, work, path_x, path_dxds, ds, s, x_ref, dxds, moving, speed_scale, valves_enabled,
        q_meas, command, manual, rates,
    )  # fmt: skip
    return outcome, at_end
