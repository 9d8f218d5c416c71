"""The fast loop of batch runs: the named parts of one control tick composed over many
ticks in one compiled call (ARCHITECTURE.md, "One control tick").

Per tick k:
1. the reference at the path parameter s (control.kernels.path_reference_inline) and
   the nozzle's true pose (forward kinematics of the plant's joints), logged as row k;
2. the supervisor (control.kernels.supervise_inline): a fault ends the call, and the
   caller hands it to the control unit, which decides the safe state;
3. the machine reads its encoders (machine.kernels.plant_read_inline);
4. the controller step (control.kernels.controller_step_inline): the valve commands;
5. the machine applies them for one period (machine.kernels.plant_write_inline);
6. the reference advances by what the arm could follow.

The parts are compiled with inline="always", so composing them costs no call. The
control unit (Python) is consulted between calls: at every operator event and, while it
ramps a stop, every few ticks (sim.run).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple, cast

import numba as nb
import numpy as np
from numpy.typing import NDArray

from sprayarm._jit import UNCOUNTED
from sprayarm.control.kernels import (
    FAULT_NONE,
    controller_step_inline,
    path_reference_inline,
    supervise_inline,
)
from sprayarm.control.mode_kernels import (
    AUTOMATIC,
    CARTESIAN,
    MANUAL,
    PROGRAMMED,
    advance_automatic_inline,
    advance_cartesian_inline,
    advance_manual_inline,
    automatic_reference_inline,
    cartesian_reference_inline,
    manual_reference_inline,
)
from sprayarm.machine.kernels import plant_read_inline, plant_write_inline
from sprayarm.robot.kernels import chain_inline, task_rows_inline

FloatArray = NDArray[np.float64]


class PathReference(NamedTuple):
    """A programmed path as the loop reads it: poses (N, 5) and dx/ds (N, 5) at spacing
    ds [s of nominal time], and the path's concrete pump per row (N,) (1 on, 0 off)."""

    x: FloatArray
    dxds: FloatArray
    ds: float
    pump: FloatArray


class UnitCommand(NamedTuple):
    """The control unit's output for the ticks of one call."""

    speed_scale: float  # 0: no motion allowed; ramps a controlled stop
    valves_enabled: int  # 0 on e-stop or a fault: every valve closed
    pump_on: int  # 1 while the operator's concrete pump is on


class Carry(NamedTuple):
    """The loop's scalars carried from one call to the next."""

    s: float  # path parameter [s of nominal time]
    done_ticks: int  # ticks held at the path's end
    demand: float  # pump demand of the last tick [m^3/s]
    supply: float  # pump supply factor of the last tick
    sigma: float
    mu: float
    limited: int
    failed: int
    failed_ticks: int
    s_before: float  # the path parameter at the start of the previous tick
    blocked: int  # 1 when the last tick's path could not advance although it should
    blocked_ticks: int


def initial_carry() -> Carry:
    """At rest at the path's start."""
    return Carry(0.0, 0, 0.0, 1.0, 1.0, 1.0, -1, 0, 0, 0.0, 0, 0)


class Logs(NamedTuple):
    """One row per tick: the state at the start of that tick."""

    time_s: FloatArray  # (T,)
    path_s: FloatArray  # (T,) path parameter [s of nominal time]
    sigma: FloatArray  # (T,) path speed factor
    mu: FloatArray  # (T,) overall speed factor
    limited_by: FloatArray  # (T,) -1 none, joint index, n = pump
    pump_demand_m3s: FloatArray  # (T,)
    supply_factor: FloatArray  # (T,) 1: enough oil
    position_error_m: FloatArray  # (T,) |p_true - p_ref|
    angle_error_rad: FloatArray  # (T,) max(|alpha err|, |beta err|)
    solver_failed: FloatArray  # (T,) 1 when the Newton-Raphson solve failed (method 3.1)
    fault: FloatArray  # (T,) 0 running, else the supervisor's FAULT_* code
    speed_scale: FloatArray  # (T,) the control unit's velocity scale
    valves_enabled: FloatArray  # (T,) 1 valves enabled, 0 every valve closed
    pump_on: FloatArray  # (T,) 1 while concrete flows: the pump on, the path's pump on, the path advancing
    q: FloatArray  # (T, n) true joint positions
    q_set: FloatArray  # (T, n) joint setpoints
    flows_m3s: FloatArray  # (T, n) signed oil flow per joint
    valve_command: FloatArray  # (T, n) the valve commands of the tick in [-1, 1] (0 on the last row)
    x: FloatArray  # (T, 5) nozzle task pose
    x_ref: FloatArray  # (T, 5) reference pose


def empty_logs(rows: int, n: int) -> Logs:
    """Logs of `rows` ticks for n joints, zeroed."""
    series = {name: np.zeros(rows) for name in Logs._fields[:14]}
    joints = {name: np.zeros((rows, n)) for name in ("q", "q_set", "flows_m3s", "valve_command")}
    return Logs(**series, **joints, x=np.zeros((rows, 5)), x_ref=np.zeros((rows, 5)))


@nb.njit(inline="always", cache=True)
def _log_row(  # type: ignore[no-untyped-def]
    logs,
    k,
    time_s,
    carry_s,
    sigma,
    mu,
    limited,
    demand,
    supply,
    err_p,
    err_angle,
    failed,
    unit,
    plant,
    q_set,
    x_true,
    x_ref,
):  # type: ignore[no-untyped-def]
    logs.time_s[k] = time_s
    logs.path_s[k] = carry_s
    logs.sigma[k] = sigma
    logs.mu[k] = mu
    logs.limited_by[k] = limited
    logs.pump_demand_m3s[k] = demand
    logs.supply_factor[k] = supply
    logs.position_error_m[k] = err_p
    logs.angle_error_rad[k] = err_angle
    logs.solver_failed[k] = failed
    logs.speed_scale[k] = unit.speed_scale
    logs.valves_enabled[k] = unit.valves_enabled
    for i in range(q_set.shape[0]):
        logs.q[k, i] = plant.q[i]
        logs.q_set[k, i] = q_set[i]
        logs.flows_m3s[k, i] = plant.flows[i]
    for r in range(5):
        logs.x[k, r] = x_true[r]
        logs.x_ref[k, r] = x_ref[r]


@nb.njit(inline="always", cache=True)
def _concrete(reference, live_mode, unit, s, s_before):  # type: ignore[no-untyped-def]
    """1.0 while concrete flows at this tick: the operator's pump on, the path's pump on
    at s (a programmed path), and the reference advancing (a stalled path stops it)."""
    if unit.pump_on == 0 or not s > s_before:
        return 0.0
    if live_mode != PROGRAMMED:
        return 1.0
    index = min(max(int(np.rint(s / reference.ds)), 0), reference.pump.shape[0] - 1)
    return reference.pump[index]


@nb.njit(cache=True, error_model="numpy")
def run_loop(  # type: ignore[no-untyped-def]
    controller, state, work, plant_params, plant, reference, live, unit, carry, k_start, k_stop, steps,
    settle_ticks, noise, logs, row0, end_at_path, patience_ticks, external, encoders,
):  # fmt: skip
    """Ticks k_start .. k_stop - 1 (module docstring) from `carry`; the controller state,
    the live mode's state, the plant and the logs are updated in place. Log row k - row0
    is the state at the start of tick k (row0: the tick of the logs' first row). The
    controller's clock is k dt [s]: the receiver's clock of the operator's samples.
    reference: the programmed path (mode PROGRAMMED of live:
    control.mode_kernels.LiveInput), else the operator's stream drives the Cartesian,
    automatic or manual mode.

    Returns (end, carry), carry a plain tuple of Carry's fields. end: 0 when the run goes
    on (call again from k_stop), else the number of ticks logged (k + 1): the run ends
    after `steps` ticks, at a fault of the supervisor (logs.fault) while the valves are
    enabled, and, with end_at_path, when the path (or the operator's stream) is done and
    the arm has then held still for settle_ticks ticks. No motion before tick
    settle_ticks. patience_ticks: the ticks of a failed solve or a blocked path that the
    supervisor lets pass (supervise_inline). noise (>= k_stop - k_start, n): this call's
    standard normals of the encoders. external: the machine is outside (a bus): the
    caller gives its encoders (n,) in `encoders` before the call (one tick per call), and
    in plant.q the joints as they are logged and judged (the simulation's truth where
    the machine is simulated, else the encoders), and writes the valve commands of the
    tick (logs.valve_command) to the machine after; steps 3 and 5 are then the caller's."""
    n = state.q_set.shape[0]
    q_meas = np.empty(n)
    command = np.empty(n)
    x_ref = np.empty(5)
    dxds = np.empty(5)
    x_true = np.empty(5)
    jac6 = np.empty((6, n))
    jac5 = np.empty((5, n))
    dt = controller.dt
    mode = live.mode
    modes = live.state
    stream = live.stream
    s = carry.s
    s_before = carry.s_before
    done_ticks = carry.done_ticks
    demand = carry.demand
    supply = carry.supply
    sigma = carry.sigma
    mu = carry.mu
    limited = carry.limited
    failed = carry.failed
    failed_ticks = carry.failed_ticks
    blocked = carry.blocked
    blocked_ticks = carry.blocked_ticks
    end = 0
    for k in range(k_start, min(k_stop, steps) + 1):
        moving = k >= settle_ticks and unit.speed_scale > 0.0
        # 1. the reference of the active mode, and the true nozzle, logged
        row = k - row0
        if mode == PROGRAMMED:
            table_x, table_dxds, table_ds, table_s = reference.x, reference.dxds, reference.ds, s
            at_end = path_reference_inline(table_x, table_dxds, table_ds, table_s, x_ref, dxds)
        else:
            now = k * dt
            if k < k_stop and k < steps:  # once per tick that runs (not for the last row of a call)
                _live_reference(live, now, dt, moving)
            if mode == MANUAL:  # the reference: the setpoint's nozzle pose
                task_rows_inline(chain_inline(state.q_set, controller.resolver, jac6), jac6, x_ref, jac5)
                for r in range(5):
                    modes.table_x[0, r] = x_ref[r]
                    modes.table_x[1, r] = x_ref[r]
                    modes.table_dxds[0, r] = 0.0
                    modes.table_dxds[1, r] = 0.0
            table_x, table_dxds, table_ds, table_s = modes.table_x, modes.table_dxds, dt, 0.0
            path_reference_inline(table_x, table_dxds, table_ds, table_s, x_ref, dxds)
            at_end = now > stream.time_s[stream.time_s.shape[0] - 1]
        pose = chain_inline(plant.q, controller.resolver, jac6)
        task_rows_inline(pose, jac6, x_true, jac5)
        err_p = 0.0
        for r in range(3):
            err_p += (x_true[r] - x_ref[r]) ** 2
        err_p = math.sqrt(err_p)
        err_a = abs((x_true[3] - x_ref[3] + math.pi) % (2.0 * math.pi) - math.pi)
        err_b = abs(x_true[4] - x_ref[4])
        _log_row(logs, row, k * dt, s, sigma, mu, limited, demand, supply, err_p, max(err_a, err_b), failed,
                 unit, plant, state.q_set, x_true, x_ref)  # fmt: skip
        logs.pump_on[row] = _concrete(reference, mode, unit, s, s_before)
        # 2. supervisor (the first row of a later call repeats the last one: judged already)
        verdict = supervise_inline(
            err_p, failed, failed_ticks, blocked, blocked_ticks, patience_ticks, k != k_start or k == 0
        )
        failed_ticks = verdict.failed_ticks
        blocked_ticks = verdict.blocked_ticks
        logs.fault[row] = verdict.fault
        if k == steps or (verdict.fault != FAULT_NONE and unit.valves_enabled == 1):
            end = k + 1  # (with the valves closed on a fault already, the ticks go on: the arm holds)
            break
        if k == k_stop:
            end = 0  # not finished: the next call starts at tick k_stop
            break
        if at_end:
            done_ticks += 1
            if end_at_path and done_ticks > settle_ticks:
                end = k + 1
                break
        s_before = s
        # 3. encoders
        if external:
            for i in range(n):
                q_meas[i] = encoders[i]
        else:
            plant_read_inline(plant, plant_params, noise[k - k_start], q_meas)
        if mode == CARTESIAN:  # the measured nozzle pose: the frame of the mode's next tick
            measured = chain_inline(q_meas, controller.resolver, jac6)
            task_rows_inline(measured, jac6, modes.pose_meas, jac5)
        # 4. controller step
        outcome = controller_step_inline(
            controller, state, work, table_x, table_dxds, table_ds, table_s, x_ref, dxds, moving,
            unit.speed_scale, unit.valves_enabled, q_meas, command, mode == MANUAL, modes.joint_rate,
        )  # fmt: skip
        sigma, mu, limited, failed = outcome.sigma, outcome.mu, outcome.limited, outcome.failed
        blocked = 1 if moving and not at_end and outcome.advance <= 0.0 and unit.valves_enabled == 1 else 0
        for i in range(n):
            logs.valve_command[row, i] = command[i]
        # 5. the machine applies the valve commands for one period
        if not external:
            pumped = plant_write_inline(plant, plant_params, command)
            demand, supply = pumped.demand, pumped.supply
        # 6. the reference advances by what the arm could follow
        if mode == CARTESIAN:
            advance_cartesian_inline(modes, outcome.advance, dt)
        elif mode == AUTOMATIC:
            advance_automatic_inline(live.automatic, modes, outcome.advance, dt)
        elif mode == MANUAL:
            advance_manual_inline(modes, work.qdot_cmd, unit.speed_scale)
        s += outcome.advance
    # a plain tuple (the caller makes it a Carry): boxing a named tuple costs more than the tick
    carried = (s, done_ticks, demand, supply, sigma, mu, limited, failed, failed_ticks, s_before, blocked,
               blocked_ticks)  # fmt: skip
    return end, carried


# called, not inlined into run_loop's Numba IR: the live modes' references (each with the
# command watchdog) compile once, beside the tick, and a programmed path never runs them.
# Without reference counting (sprayarm._jit.UNCOUNTED: it allocates nothing): counting
# the 21 arrays of `live` in and out of each call was two thirds of its time, 0.6 us a
# tick of the Cartesian mode
@nb.njit(cache=True, error_model="numpy", **UNCOUNTED)
def _live_reference(live, now, dt, moving):  # type: ignore[no-untyped-def]
    """The live mode's reference of this tick; while no motion is allowed the input is
    still received, but the commanded motion is reset (nothing inherited on resume)."""
    modes = live.state
    if now < live.stream.start_s:  # before the operator starts
        return
    if live.mode == CARTESIAN:
        cartesian_reference_inline(live.cartesian, live.stream, now, dt, modes)
    elif live.mode == MANUAL:
        manual_reference_inline(live.manual, live.stream, now, dt, modes)
        if not moving:
            for i in range(modes.joint_rate.shape[0]):
                modes.joint_rate[i] = 0.0
        return
    else:
        automatic_reference_inline(live.automatic, live.stream, now, dt, live.cartesian.deadbands, modes)
    if not moving:
        for r in range(5):
            modes.xdot[r] = 0.0
            modes.table_x[0, r] = modes.x_cmd[r]
            modes.table_x[1, r] = modes.x_cmd[r]
            modes.table_dxds[0, r] = 0.0
            modes.table_dxds[1, r] = 0.0
        modes.wall_velocity[0] = 0.0
        modes.wall_velocity[1] = 0.0
        modes.wall_next[0] = modes.wall[0]
        modes.wall_next[1] = modes.wall[1]


# -- calling the compiled loop without Numba's typing of its arguments ----------------------

#: The entry points of run_loop's compiled overloads by the fingerprint of their arguments.
_ENTRIES: dict[tuple[Any, ...], Any] = {}
_INT64 = (-(2**63), 2**63)


class _UntypedError(Exception):
    """An argument whose Numba type the fingerprint does not determine."""


def _fingerprint(value: Any) -> Any:
    """What fixes the Numba type of a run_loop argument: an array's dtype, dimensions,
    layout (C / F / any), writeability and alignment; a tuple's class (a NamedTuple's
    fields are in it) and its members; the Python scalar types (ints within int64)."""
    if isinstance(value, np.ndarray):
        flags = value.flags  # the layout as Numba tells it: C first (a (1, 1) array is both)
        layout = "C" if flags.c_contiguous else "F" if flags.f_contiguous else "A"
        return (value.dtype.str, value.ndim, layout, flags.writeable, flags.aligned)
    if isinstance(value, tuple):
        return (type(value), *(_fingerprint(v) for v in value))
    if isinstance(value, bool | float | np.generic):
        return type(value)
    if isinstance(value, int) and _INT64[0] <= value < _INT64[1]:
        return int
    raise _UntypedError(type(value).__name__)


def call(args: tuple[Any, ...]) -> tuple[tuple[int, tuple[Any, ...]], Any]:
    """run_loop(*args) and the entry point of the compiled overload that ran (None if it
    cannot be told). Numba's dispatcher types every argument at each call: for these
    nested tuples of about 40 arrays about 1 ms, a run's largest fixed cost after its
    settling. Arguments of a fingerprint seen before go to that overload's entry point
    directly; the first of a kind through the dispatcher (which compiles it when needed)."""
    try:
        fingerprint: tuple[Any, ...] | None = tuple(_fingerprint(a) for a in args)
    except _UntypedError:
        fingerprint = None
    entry = _ENTRIES.get(fingerprint) if fingerprint is not None else None
    if entry is not None:
        return cast("tuple[int, tuple[Any, ...]]", entry(*args)), entry
    result = run_loop(*args)
    signature = tuple(run_loop.typeof_pyval(a) for a in args)
    entry = getattr(run_loop.overloads.get(signature), "entry_point", None)  # a CompileResult's
    if fingerprint is not None and entry is not None:
        _ENTRIES[fingerprint] = entry
    return result, entry
