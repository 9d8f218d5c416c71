"""The closed loop of one scenario as a compiled kernel: reference, redundancy resolution,
saturation, joint servos, hydraulic plant and encoders, tick by tick.

One control tick (period dt) with the null-space method (paper 3.2):
1. encoders: q_meas = quantised true q + noise (pre-drawn, so a seed fixes the run);
2. reference at the path parameter s: x_ref(s), and the nominal task velocity dx/ds;
3. resolution at the joint setpoint q_set: a = step(q_set, 0, x_ref) (internal motion
   and task feedback) and b = step(q_set, dx/ds, x_ref) - a (the motion along the path);
4. saturation: the largest sigma, and mu, keeping mu (a + sigma b) within each joint's
   velocity cap and the pump's supply (resolve.saturation); the path parameter advances
   by sigma dt, so a slowed nozzle stays on the path;
5. setpoint: q_set += qdot_cmd dt;
6. joint servos: valve command for qdot_cmd + tau d(qdot_cmd)/dt + K (q_set - q_meas)
   (feed-forward with a lead of the spool time constant tau, plus position feedback on
   the encoders), through the valves' inverse model;
7. plant: valves, pump with flow sharing and cylinders advance the true q by dt in
   substeps.
With the static constraints (paper 3.1) steps 3-5 are instead: solve Newton-Raphson for
x_ref(s + dt) from q_set, qdot_cmd = (q_new - q_set) / dt, and when that is beyond a cap
or the pump, the step along the path is shortened by the same kind of factor and solved
again.

Everything is logged per tick into preallocated arrays (LOG_* columns below).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from sprayarm.hydraulics.kernels import (
    encoder_read_inline,
    flow_for_velocity_inline,
    plant_advance_inline,
    valve_command_for_velocity_inline,
    velocity_capacity_inline,
)
from sprayarm.resolve.kernels import newton_kernel, nullspace_step_kernel
from sprayarm.resolve.saturation import task_scale
from sprayarm.robot.kernels import chain_inline, task_rows_inline

# scalar log columns
LOG_T = 0  # time [s]
LOG_S = 1  # path parameter [s of nominal time]
LOG_SIGMA = 2  # path speed factor
LOG_MU = 3  # overall speed factor
LOG_LIMITED_BY = 4  # -1 none, joint index, n = pump
LOG_PUMP_DEMAND = 5  # [m^3/s]
LOG_SUPPLY = 6  # pump supply factor (1: enough oil)
LOG_POS_ERROR = 7  # |p_true - p_ref| [m]
LOG_ANGLE_ERROR = 8  # max(|alpha err|, |beta err|) [rad]
LOG_SOLVER_FAIL = 9  # 1 when the Newton-Raphson solve of this tick failed (method 3.1)
LOG_FAULT = 10  # 0 running; FAULT_* once the supervisor stopped the run
LOG_SPEED_SCALE = 11  # the control unit's velocity scale (0: no motion allowed)
LOG_VALVES = 12  # 1 valves enabled, 0 disabled (e-stop, fault: every valve closed)
SCALAR_COLUMNS = 13

# why the supervisor stops a run early
FAULT_NONE = 0
FAULT_FOLLOWING_ERROR = 1  # the nozzle left the path by more than FOLLOWING_ERROR_M
FAULT_UNREACHABLE = 2  # Newton-Raphson found no in-limit solution for settle_steps ticks
FOLLOWING_ERROR_M = 0.2

NULLSPACE = 0
CONSTRAINED = 1


@nb.njit(inline="always", cache=True)
def _reference(path_x, path_dxds, ds, s, x_ref, dxds):  # type: ignore[no-untyped-def]
    """Linear interpolation of the path table at s (clamped to its ends)."""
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


# loop state carried between chunks: scalars, then q_true, qdot_true, spool, q_set, flows,
# the previous tick's qdot_cmd
STATE_S = 0
STATE_DONE_TICKS = 1
STATE_DEMAND = 2
STATE_SUPPLY = 3
STATE_SIGMA = 4
STATE_MU = 5
STATE_LIMITED = 6
STATE_FAILED = 7
STATE_FAILED_TICKS = 8
STATE_SCALARS = 9


def initial_state(q0: np.ndarray) -> np.ndarray:
    """The loop state at rest at q0 (true and setpoint)."""
    n = len(q0)
    state = np.zeros(STATE_SCALARS + 6 * n)
    state[STATE_SUPPLY] = 1.0
    state[STATE_SIGMA] = 1.0
    state[STATE_MU] = 1.0
    state[STATE_LIMITED] = -1.0
    state[STATE_SCALARS : STATE_SCALARS + n] = q0
    state[STATE_SCALARS + 3 * n : STATE_SCALARS + 4 * n] = q0
    return state


@nb.njit(cache=True)
def run_loop(  # type: ignore[no-untyped-def]
    method,
    path_x,
    path_dxds,
    ds,
    settle_steps,
    state,
    k_start,
    k_stop,
    dt,
    substeps,
    resolver_packed,
    newton_packed,
    hold_value,
    hyd_packed,
    joint_caps,
    pump_limit,
    servo_gain,
    spool_lead,
    speed_scale,
    valves_enabled,
    steps,
    noise,
    scalars,
    q_true_log,
    q_set_log,
    flows_log,
    x_log,
    x_ref_log,
):
    """Run ticks k_start .. k_stop - 1 from `state` (updated in place; see initial_state).
    Log row k is the state at the start of tick k. Returns 0 when the run goes on (call
    again from k_stop), else the number of log rows: the run ends after `steps` ticks,
    when the path is done and the arm has then held its end pose for settle_steps ticks,
    or when the supervisor stops it (LOG_FAULT: the nozzle more than FOLLOWING_ERROR_M off
    the path, or no in-limit Newton-Raphson solution for settle_steps ticks)."""
    n = q_set_log.shape[1]  # noise (>= k_stop - k_start, n): this chunk's standard normals
    o = STATE_SCALARS
    q_true = state[o : o + n]
    qdot_true = state[o + n : o + 2 * n]
    spool = state[o + 2 * n : o + 3 * n]
    q_set = state[o + 3 * n : o + 4 * n]
    flows = state[o + 4 * n : o + 5 * n]
    qdot_prev = state[o + 5 * n : o + 6 * n]
    q_meas = np.empty(n)
    a = np.empty(n)
    b = np.empty(n)
    qdot_cmd = np.empty(n)
    servo = np.empty(n)
    command = np.empty(n)
    cap = np.empty(n)
    d_extend = np.empty(n)
    d_retract = np.empty(n)
    ones = np.ones(n)
    minus = -np.ones(n)
    q_new = np.empty(n)
    x_ref = np.empty(5)
    x_next = np.empty(5)
    dxds = np.empty(5)
    zero5 = np.zeros(5)
    x_true = np.empty(5)
    jac6 = np.empty((6, n))
    jac5 = np.empty((5, n))
    s = state[STATE_S]
    done_ticks = int(state[STATE_DONE_TICKS])
    demand = state[STATE_DEMAND]
    supply = state[STATE_SUPPLY]
    sigma = state[STATE_SIGMA]
    mu = state[STATE_MU]
    limited = int(state[STATE_LIMITED])
    failed = int(state[STATE_FAILED])
    failed_ticks = int(state[STATE_FAILED_TICKS])
    fault = FAULT_NONE
    end = 0
    for k in range(k_start, min(k_stop, steps) + 1):
        # log the state at the start of tick k
        at_end = _reference(path_x, path_dxds, ds, s, x_ref, dxds)
        pose = chain_inline(q_true, resolver_packed, jac6)
        task_rows_inline(pose, jac6, x_true, jac5)
        err_p = 0.0
        for r in range(3):
            err_p += (x_true[r] - x_ref[r]) ** 2
        err_a = abs((x_true[3] - x_ref[3] + math.pi) % (2.0 * math.pi) - math.pi)
        err_b = abs(x_true[4] - x_ref[4])
        scalars[k, LOG_T] = k * dt
        scalars[k, LOG_S] = s
        scalars[k, LOG_SIGMA] = sigma
        scalars[k, LOG_MU] = mu
        scalars[k, LOG_LIMITED_BY] = limited
        scalars[k, LOG_PUMP_DEMAND] = demand
        scalars[k, LOG_SUPPLY] = supply
        scalars[k, LOG_POS_ERROR] = math.sqrt(err_p)
        scalars[k, LOG_ANGLE_ERROR] = max(err_a, err_b)
        scalars[k, LOG_SOLVER_FAIL] = failed
        if k != k_start or k == 0:  # the first row of a later chunk repeats the last one
            failed_ticks = failed_ticks + 1 if failed == 1 else 0
        if math.sqrt(err_p) > FOLLOWING_ERROR_M:
            fault = FAULT_FOLLOWING_ERROR
        elif failed_ticks > settle_steps:
            fault = FAULT_UNREACHABLE
        scalars[k, LOG_FAULT] = fault
        scalars[k, LOG_SPEED_SCALE] = speed_scale
        scalars[k, LOG_VALVES] = valves_enabled
        for i in range(n):
            q_true_log[k, i] = q_true[i]
            q_set_log[k, i] = q_set[i]
            flows_log[k, i] = flows[i]
        for r in range(5):
            x_log[k, r] = x_true[r]
            x_ref_log[k, r] = x_ref[r]
        if k == steps or fault != FAULT_NONE:
            end = k + 1
            break
        if k == k_stop:
            end = 0  # not finished: the next chunk starts at tick k_stop
            break
        if at_end:
            done_ticks += 1
            if done_ticks > settle_steps:
                end = k + 1
                break
        moving = k >= settle_steps and speed_scale > 0.0
        # 1. encoders
        encoder_read_inline(q_true, noise[k - k_start], hyd_packed, q_meas)
        if valves_enabled == 0 or speed_scale <= 0.0:
            # e-stop or fault (valve enable off), or no motion allowed (enable released,
            # mode off): every valve closed, the boom holds on its valves; the setpoint
            # follows the measurement so that nothing is inherited when motion resumes
            for i in range(n):
                command[i] = 0.0
                q_set[i] = q_meas[i]
                qdot_prev[i] = 0.0
            sigma = 0.0
            mu = 0.0
            limited = -1
            failed = 0
            demand, supply = plant_advance_inline(
                q_true, qdot_true, spool, command, dt, substeps, hyd_packed, flows
            )
            continue
        # 2-4. resolution and saturation at the setpoint
        velocity_capacity_inline(q_meas, hyd_packed, cap)
        for i in range(n):
            cap[i] = min(cap[i], joint_caps[i])
        flow_for_velocity_inline(q_meas, ones, hyd_packed, d_extend)
        flow_for_velocity_inline(q_meas, minus, hyd_packed, d_retract)
        failed = 0
        if method == NULLSPACE:
            nullspace_step_kernel(q_set, zero5, x_ref, resolver_packed, a)
            if moving:
                nullspace_step_kernel(q_set, dxds, x_ref, resolver_packed, b)
                for i in range(n):
                    b[i] -= a[i]
            else:
                for i in range(n):
                    b[i] = 0.0
            sigma, mu, limited = task_scale(a, b, cap, d_extend, d_retract, pump_limit)
            for i in range(n):  # the control unit's scale ramps a controlled stop
                qdot_cmd[i] = speed_scale * mu * (a[i] + sigma * b[i])
            if moving:
                s += speed_scale * sigma * mu * dt
        else:
            sigma = speed_scale if moving else 0.0
            mu = 1.0
            limited = -1
            for i in range(n):
                a[i] = 0.0
            for attempt in range(3):  # shorten the step along the path until it is feasible
                _reference(path_x, path_dxds, ds, s + sigma * dt, x_next, dxds)
                result = newton_kernel(x_next, q_set, hold_value, newton_packed, q_new)
                if result[0] != 0.0 or result[4] != 0.0:  # no solution, or one beyond a limit
                    failed = 1
                    break
                for i in range(n):
                    qdot_cmd[i] = (q_new[i] - q_set[i]) / dt
                scale, _, which = task_scale(a, qdot_cmd, cap, d_extend, d_retract, pump_limit)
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
            elif moving:
                s += sigma * dt
        # 5. setpoint
        for i in range(n):
            q_set[i] += qdot_cmd[i] * dt
        # 6. joint servos: feed-forward (with a lead of the spool time constant) plus
        #    position feedback on the encoders
        for i in range(n):
            lead = spool_lead[i] * (qdot_cmd[i] - qdot_prev[i]) / dt
            servo[i] = qdot_cmd[i] + lead + servo_gain * (q_set[i] - q_meas[i])
            qdot_prev[i] = qdot_cmd[i]
        valve_command_for_velocity_inline(q_meas, servo, hyd_packed, command)
        # 7. plant
        demand, supply = plant_advance_inline(
            q_true, qdot_true, spool, command, dt, substeps, hyd_packed, flows
        )
    state[STATE_S] = s
    state[STATE_DONE_TICKS] = done_ticks
    state[STATE_DEMAND] = demand
    state[STATE_SUPPLY] = supply
    state[STATE_SIGMA] = sigma
    state[STATE_MU] = mu
    state[STATE_LIMITED] = limited
    state[STATE_FAILED] = failed
    state[STATE_FAILED_TICKS] = failed_ticks
    return end
