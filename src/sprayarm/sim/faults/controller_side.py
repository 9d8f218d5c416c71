"""The controller's cases of the fault campaign: the live controller (runtime.controller)
with the simulated plant in its compiled tick, or with a machine backend stepped one tick
per call (`machine=`), recorded in a protocol (faults.live.Session).

Each case brings the arm into motion the way an operator does (mode, enable, a neutral
sample first, then a deflection), injects the fault, and judges:
- detected_after_ticks: ticks from the injection to the controller's first sign of it;
- safe_state: the safe state of the case (the nozzle held, the valves closed, the pump
  off) some ticks later;
- needs_operator: the cause removed (the input back, still deflected), nothing moves
  until the operator's action (a neutral sample, a new press of the enable, a reset),
  and then it does (the action is what was missing, not a dead controller);
- in_protocol: the fault's event is in the protocol, read back.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from sprayarm.control.mode_kernels import COUNT_REJECTED, automatic_params
from sprayarm.errors import InputError
from sprayarm.machine.simulated import SimulatedMachine
from sprayarm.sim.faults.live import DEFLECTED, NEUTRAL, UNMOVED_M, Session
from sprayarm.sim.faults.records import CaseFunction, Context, FaultRecord, judged
from sprayarm.tunnel.wall_model import WallGrid, fit_wall

#: Ticks of a neutral sample before the first deflection (the watchdog arms on it).
ARM_TICKS = 100
#: Ticks of motion before the injection.
MOVE_TICKS = 800
#: Ticks after the detection until the safe state must hold (the input timeout of 0.1 s
#: and the modes' ramp at 0.6 m/s^2 from at most 0.3 m/s: 0.5 s).
SETTLE_TICKS = 800
#: Ticks of the cause removed that must move nothing without the operator.
HOLD_TICKS = 500
#: A nozzle that moved less than this after the operator's action did not resume [m].
RESUMED_M = 0.01


def _session(ctx: Context, label: str, **options: Any) -> Session:
    return Session(ctx.work / f"{label}.db", seed=1, **options)


def _canopen_session(ctx: Context, label: str) -> tuple[Session, Any]:
    """A live session over the virtual bus at MACHINE_DT with the simulated nodes in their
    own process (as by default), the plant behind them giving the session's truth; the
    session and the nodes (faults injected over their control socket)."""
    from sprayarm.machine.canopen.backend import CanopenMachine

    machine = CanopenMachine(ctx.hydraulics, _start_q(ctx), dt=MACHINE_DT, seed=0, pdo_timeout_s=0.5,
                             rpdo_deadline_s=2.0, sdo_timeout_s=1.0, nodes="process")  # fmt: skip
    nodes = machine.nodes_sim
    if nodes is None:
        machine.shutdown()
        raise InputError("the fault campaign needs the simulated nodes (the virtual interface)")
    session = _session(ctx, label, period_s=MACHINE_DT, machine=machine)
    plant = nodes.plant
    session.truth = lambda: plant.q.copy()  # noqa: PLW0108 (the plant's array, read each tick)
    return session, nodes


def _start_cartesian(session: Session) -> None:
    session.request("mode_cartesian", "press_enable")
    session.step(ARM_TICKS, axes=NEUTRAL)


def _resumes(session: Session, axes: Any) -> bool:
    """A neutral sample, then the deflection `axes` again: the nozzle moves."""
    session.step(60, axes=NEUTRAL)
    before = len(session.x)
    session.step(400, axes=axes)
    return session.moved(before) > RESUMED_M


# -- cases 3 and 4: the command stream ---------------------------------------------------------


def _silence(ctx: Context) -> FaultRecord:
    """Case 3: the last command deflected, then no command for 5 s."""
    session = _session(ctx, "case3-silence")
    _start_cartesian(session)
    session.step(MOVE_TICKS, axes=DEFLECTED)
    moving = session.speed(len(session.x) - 50)
    start = session.k
    session.step(5000)  # silence
    lost = session.first_event(("input_lost",), start)
    detected = None if lost is None else lost.tick - start
    settled = start + (detected or 0) + SETTLE_TICKS
    safe = moving > 0.1 and session.still(settled)
    repeated = int(session.controller.input_counts()["stale_ticks"])
    back = len(session.x)
    session.step(HOLD_TICKS, axes=DEFLECTED)  # the stream resumes, still deflected
    held = session.moved(back) < UNMOVED_M and _resumes(session, DEFLECTED)
    kinds = session.close()
    detail = (
        f"input_lost after {detected} ticks (timeout 0.1 s); moving at {moving:.2f} m/s, held after"
        f" the ramp through 5 s of silence ({repeated} ticks without a fresh command)"
    )
    return judged(
        3, "last command non-zero, then silence", "sim", detected, safe, held, "input_lost" in kinds, detail
    )


#: The poisoned values of case 4, one field after another.
POISON = (math.nan, math.inf, -math.inf)


def _poisoned(ctx: Context) -> FaultRecord:
    """Case 4: every sample has NaN, +inf or -inf in one field (each field and value in
    turn) with the other fields deflected: each is rejected whole."""
    session = _session(ctx, "case4-nan-inf")
    _start_cartesian(session)
    session.step(MOVE_TICKS, axes=DEFLECTED)
    start = session.k
    rejected_before = int(session.controller.live.state.counts[COUNT_REJECTED])
    detected = None
    for index in range(1000 // 20):
        sample = np.array(DEFLECTED)
        sample[index % 6] = POISON[(index // 6) % 3]
        session.step(20, axes=sample, every=20)
        if detected is None and session.controller.live.state.counts[COUNT_REJECTED] > rejected_before:
            detected = session.k - start - 19  # rejected at the tick after its arrival
    finite = bool(np.isfinite(np.array(session.valves[start - ARM_TICKS :])).all())
    safe = finite and session.still(start + SETTLE_TICKS)
    back = len(session.x)
    session.step(HOLD_TICKS, axes=DEFLECTED)  # good samples again, still deflected
    held = session.moved(back) < UNMOVED_M and _resumes(session, DEFLECTED)
    kinds = session.close()
    counts = session.controller.input_counts()
    detail = (
        f"every poisoned sample rejected whole ({counts['rejected_ticks']} ticks with a rejected sample),"
        " input_lost after the timeout, every valve command finite; a neutral sample needed after"
    )
    return judged(
        4, "NaN or inf in any command field", "sim", detected, safe, held, "input_lost" in kinds, detail
    )


# -- case 8: a joint outside its range at the start ------------------------------------------


def _outside_at_start(ctx: Context) -> FaultRecord:
    """Case 8: main_boom_lift starts 0.03 rad beyond its upper limit. Nothing moves by
    itself; its lever pushed outwards moves nothing; pushed inwards it comes back in."""
    robot = ctx.robot
    joint = robot.joint_names.index("main_boom_lift")
    q0 = np.array(_start_q(ctx))
    beyond = 0.03
    q0[joint] = robot.upper[joint] + beyond
    session = _session(ctx, "case8-outside-limit", q0=q0)
    session.step(300)  # mode OFF: nothing moves by itself
    idle = session.joints_moved(0)
    session.request("mode_manual", "press_enable")
    levers = np.zeros(robot.n_joints)
    session.step(100, levers=levers)
    levers[joint] = 0.8  # outwards
    outwards_from = len(session.q)
    session.step(1000, levers=levers)
    q = np.array(session.q)
    further = float(q[outwards_from:, joint].max() - q0[joint])
    levers[joint] = -0.8  # back in
    session.step(1000, levers=levers)
    back_in = float(np.array(session.q)[-1, joint] - robot.upper[joint])
    session.close()
    safe = idle < 1e-4 and further < 1e-4 and back_in < 0.0
    name = robot.joint_names[joint]
    logged = any(name in event.detail for event in session.recorded)  # the protocol read back
    detail = (
        f"{name} moved by itself {idle:.1e} rad, outwards on its lever {further:.1e} rad; inwards it"
        f" came back to {back_in:+.3f} rad of its limit"
    )
    return judged(
        8,
        "joint starts outside its limit",
        "sim",
        0,
        safe,
        idle < 1e-4,
        logged,
        detail,
        missing="" if logged else "no event records the joint outside its range at the start",
    )


# -- case 17: a mode change while moving -------------------------------------------------------

#: The servo's hunting on the encoders' noise while it holds the arm [m/s].
RIPPLE_M_S = 0.01


def _mode_switch(ctx: Context) -> FaultRecord:
    """Case 17: the manual mode selected while the nozzle moves, the mouse kept deflected
    and the levers deflected: a controlled stop first, then the manual mode without the
    motion (no setpoint inherited), motion only after a new press of the enable."""
    session = _session(ctx, "case17-mode-switch")
    _start_cartesian(session)
    session.step(MOVE_TICKS, axes=DEFLECTED)
    before = session.speed(len(session.x) - 20)
    start = session.k
    session.request("mode_manual")
    session.step(2 * SETTLE_TICKS, axes=DEFLECTED)  # the unit waits for the joints to stand still
    change = session.first_event(("mode_change",), start)
    detected = None if change is None else change.tick - start
    speeds = session.speeds(start)
    no_jump = bool(speeds.max() <= before * 1.05 + 1e-3)
    lowest = np.minimum.accumulate(speeds)
    decreasing = bool((speeds <= lowest + RIPPLE_M_S).all())  # never faster again, but for the hunting
    safe = no_jump and decreasing and session.still(start + (detected or 0) + 200)
    levers = np.zeros(ctx.robot.n_joints)
    levers[1] = 0.6
    back = len(session.q)
    session.step(HOLD_TICKS, levers=levers)  # the enable still held from the Cartesian mode
    held = session.joints_moved(back) < 1e-4
    session.request("release_enable", "press_enable")
    resumed_from = len(session.q)
    session.step(60, levers=np.zeros(ctx.robot.n_joints))
    session.step(400, levers=levers)
    held = held and session.joints_moved(resumed_from) > RESUMED_M
    kinds = session.close()
    mode = session.controller.unit_final()["mode"]
    detail = (
        f"the stop ramped from {before:.3f} m/s (largest speed after the request {speeds.max():.3f} m/s),"
        f" the mode changed after {detected} ticks to {mode}; the levers moved nothing until the"
        " enable was pressed again"
    )
    return judged(17, "mode switch while moving", "sim", detected, safe, held, "mode_change" in kinds, detail)


# -- case 24: the e-stop during automatic spraying ---------------------------------------------


def _wall_model() -> Any:
    """A scanned crown: a cylinder of radius 5.25 m about the axis at 2.2 m, stations
    6 to 10 m, angles -1 to 1 rad, fitted from 60,000 points (tunnel.wall_model.fit_wall)."""
    rng = np.random.default_rng(4)
    station = rng.uniform(6.0, 10.0, 60_000)
    angle = rng.uniform(-1.0, 1.0, 60_000)
    radius = 5.25 + rng.normal(0.0, 0.002, 60_000)
    points = np.column_stack([station, radius * np.sin(angle), 2.2 + radius * np.cos(angle)])
    return fit_wall(points, WallGrid(6.0, 10.0, 40, -1.0, 1.0, 40))


def _estop_automatic(ctx: Context) -> FaultRecord:
    """Case 24: the automatic mode on a fitted scan, the pump on, the mouse deflected;
    the e-stop; then the reset with the enable still held and the mouse still deflected."""
    session = _session(ctx, "case24-estop-automatic", wall_start=(8.0, 0.0))
    controller = session.controller
    controller.set_wall(automatic_params(_wall_model(), stand_off_m=1.5, max_speed_m_s=0.3, deadband=0.05))
    accepted = session.request("mode_automatic", "press_enable", "pump_on")
    session.step(ARM_TICKS, axes=NEUTRAL)
    session.step(MOVE_TICKS, axes=(0.8, 0.0, 0.0, 0.0, 0.0, 0.0))
    spraying = all(accepted) and session.pump[-1] and session.speed(len(session.x) - 50) > 0.05
    start = session.k
    session.request("emergency_stop")
    session.step(SETTLE_TICKS, axes=(0.8, 0.0, 0.0, 0.0, 0.0, 0.0))
    estop = session.first_event(("estop",), start)
    detected = None if estop is None else estop.tick - start
    valves = np.abs(np.array(session.valves[start:]))
    closed_after = int(np.flatnonzero(valves.max(axis=1) > 0.0)[-1] + 1) if valves.max() > 0 else 0
    pump = session.pump[start:]
    pump_off_after = pump.index(False) if False in pump else None
    safe = spraying and closed_after <= 1 and pump_off_after is not None and not any(pump[pump_off_after:])
    safe = safe and session.still(start + 300)
    reset = session.request("reset")[0]
    back = len(session.x)
    session.step(2000, axes=(0.8, 0.0, 0.0, 0.0, 0.0, 0.0))  # the enable held, the mouse deflected
    unit = controller.unit_final()
    held = (
        reset
        and session.moved(back) < UNMOVED_M
        and not any(session.pump[back:])
        and not np.array(session.valves[back:]).any()
        and unit["mode"] == "off"
    )
    kinds = session.close()
    detail = (
        f"valves closed {closed_after} ticks and the pump off {pump_off_after} ticks after the e-stop;"
        f" after the reset: mode {unit['mode']}, pump {'on' if unit['pump_on'] else 'off'}, the boom moved"
        f" {session.moved(back) * 1e3:.2f} mm in 2 s with the enable held and the mouse deflected"
    )
    logged = {"estop", "fault_reset"} <= kinds
    return judged(
        24, "e-stop during automatic spraying, then reset", "sim", detected, safe, held, logged, detail
    )


# -- cases 14 and 16: a machine backend with a fault of its own --------------------------------

MACHINE_DT = 2e-3  # [s] the controller's period over a machine backend (the canopen default)
#: Ticks within which the supervisor's stuck check (control.plausibility: the joint moves
#: less than a quarter of what its open valve asks over 0.1 s) must see a jammed joint.
STUCK_WITHIN = 60


class _Stuck:
    """A `sim` machine whose joint `joint` no longer moves once `on` is set (a jammed
    cylinder: the encoder reads the truth, the oil goes nowhere)."""

    def __init__(self, machine: SimulatedMachine, joint: int) -> None:
        self.machine, self.joint = machine, joint
        self.name, self.n = machine.name, machine.n
        self.on = False
        self._held: float | None = None

    def read(self) -> Any:
        return self.machine.read()

    def truth(self) -> Any:
        """The plant's joints (n,) [rad, m] (a copy)."""
        return self.machine.state.q.copy()

    def write(self, command: Any) -> Any:
        outcome = self.machine.write(command)
        if self.on:
            state = self.machine.state
            self._held = float(state.q[self.joint]) if self._held is None else self._held
            state.q[self.joint] = self._held
            state.qdot[self.joint] = 0.0
        return outcome

    def shutdown(self) -> None:
        self.machine.shutdown()


def _stuck_joint(backend: str) -> CaseFunction:
    """Case 14 on `backend` ("sim": a `sim` machine stepped by the live controller;
    "canopen": the plant behind the virtual bus, the joint jammed in the simulated nodes)."""

    def run_case(ctx: Context) -> FaultRecord:
        if backend == "sim":
            stuck = _Stuck(SimulatedMachine(ctx.hydraulics, _start_q(ctx), dt=MACHINE_DT), 0)
            session = _session(ctx, "case14-stuck-joint", period_s=MACHINE_DT, machine=stuck)
            session.truth = stuck.truth

            def jam(on: bool) -> None:
                stuck.on = on

            return _stuck_joint_on(session, "sim machine", jam)
        session, nodes = _canopen_session(ctx, "case14-canopen-stuck-joint")

        def jam_node(on: bool) -> None:
            if on:
                nodes.stick_joint(0)
            else:
                nodes.free_joint(0)

        return _stuck_joint_on(session, "canopen live", jam_node)

    return run_case


def _stuck_joint_on(session: Session, backend: str, jam: Callable[[bool], None]) -> FaultRecord:
    """Case 14: boom_slew jams while the nozzle moves across the tunnel."""
    _start_cartesian(session)
    across = (0.0, 0.8, 0.0, 0.0, 0.0, 0.0)
    session.step(300, axes=across, every=10)
    start = session.k
    jam(True)
    session.step(1500, axes=across, every=10)
    fault = session.first_event(("fault",), start)
    detected = None if fault is None else fault.tick - start
    settled = start + (detected or 0) + 400
    safe = detected is not None and session.still(settled) and not np.array(session.valves[settled:]).any()
    safe = safe and detected is not None and detected <= STUCK_WITHIN
    jam(False)  # freed: still nothing moves before a reset
    back = len(session.x)
    session.step(HOLD_TICKS, axes=across, every=10)
    held = session.moved(back) < UNMOVED_M
    kinds = session.close()
    last = session.controller.last
    error = last.tracking_error_m if last is not None else math.nan
    detail = (
        f"{fault.detail if fault else 'not detected'} after {detected} ticks"
        f" ({(detected or 0) * MACHINE_DT:.3f} s; the following error's bound 0.2 m needed 507 ticks;"
        f" tracking error {error:.3f} m at the end)"
    )
    missing = "" if safe else f"the supervisor does not see the stuck joint within {STUCK_WITHIN} ticks"
    return judged(
        14,
        "joint mechanically stuck",
        backend,
        detected,
        safe,
        held,
        "fault" in kinds,
        detail,
        missing=missing,
    )


def _start_q(ctx: Context) -> Any:
    """The controller's default start (the nozzle at (8, 0, 5.5), the jet up)."""
    return _probe(ctx).q_start


_PROBES: dict[Path, Any] = {}


def _probe(ctx: Context) -> Any:
    from sprayarm.runtime.controller import LiveController

    if ctx.work not in _PROBES:
        _PROBES[ctx.work] = LiveController(robot=ctx.robot)
    return _PROBES[ctx.work]


class _BusFault(NamedTuple):
    """A fault as a backend records it (machine.canopen.BusFault's fields)."""

    t_s: float
    node: str
    kind: str
    detail: str


class _Latching:
    """A `sim` machine with a fault latch like the canopen backend's: from `inject()` on
    every valve is held closed whatever the controller writes, `fault` and `faults` say
    why, and `reset_faults()` (the operator's reset) clears it once the cause is gone."""

    def __init__(self, machine: SimulatedMachine) -> None:
        self.machine = machine
        self.name, self.n = machine.name, machine.n
        self.fault: str | None = None
        self.faults: list[_BusFault] = []
        self.cause = False

    def inject(self, t_s: float) -> None:
        self.cause = True
        self.fault = "valve_fault: valve telescope_1"
        self.faults.append(_BusFault(t_s, "valve telescope_1", "valve_fault", "device hardware (0x5000)"))

    def read(self) -> Any:
        return self.machine.read()

    def truth(self) -> Any:
        """The plant's joints (n,) [rad, m] (a copy)."""
        return self.machine.state.q.copy()

    def write(self, command: Any) -> Any:
        return self.machine.write(np.zeros(self.n) if self.fault is not None else command)

    def reset_faults(self) -> bool:
        if self.cause:
            return False
        self.fault = None
        return True

    def shutdown(self) -> None:
        self.machine.shutdown()


def _recovery(ctx: Context) -> FaultRecord:
    """Case 16: a valve's hardware fault while the nozzle moves, the cause cleared, the
    reset, the mode and a new press of the enable with the mouse at rest: the first
    ticks after the re-activation must not jump: their valve commands no larger than those
    of the motion that follows (the null-space constraint motion, the servo holding the
    nozzle) by more than KICK, the nozzle held."""
    machine = _Latching(SimulatedMachine(ctx.hydraulics, _start_q(ctx), dt=MACHINE_DT))
    session = _session(ctx, "case16-recovery", period_s=MACHINE_DT, machine=machine)
    session.truth = machine.truth
    _start_cartesian(session)
    across = (0.0, 0.8, 0.0, 0.0, 0.0, 0.0)
    session.step(300, axes=across, every=10)
    start = session.k
    machine.inject(session.controller.now_s)
    session.step(300, axes=across, every=10)
    fault = session.first_event(("fault",), start)
    detected = None if fault is None else fault.tick - start
    safe = detected is not None and session.still(start + 100)
    refused = not _reset_clears(session)  # the cause remains: the fault comes back
    machine.cause = False
    session.step(10, axes=NEUTRAL, every=10)
    reset = session.request("reset")[0]
    session.step(50, axes=NEUTRAL, every=10)
    back = len(session.x)
    session.step(200, axes=across, every=10)  # reset, but no mode, no new press
    held = refused and reset and session.moved(back) < UNMOVED_M
    session.request("mode_cartesian", "release_enable", "press_enable")
    active = len(session.valves)
    session.step(100, axes=NEUTRAL, every=10)
    commands = np.abs(np.array(session.valves[active:]))
    jump = float(commands[:KICK_TICKS].max())  # the first ticks of the re-activation
    steady = float(commands[20:].max())  # the motion that follows
    drift = session.moved(active)
    resumed_from = len(session.x)
    session.step(300, axes=across, every=10)
    held = held and session.moved(resumed_from) > RESUMED_M
    kinds = session.close()
    smooth = jump <= steady + KICK and drift < UNMOVED_M
    detail = (
        f"{fault.detail if fault else 'not detected'}; reset refused while the cause remained: {refused};"
        f" after the re-activation at rest the valve commands reach {jump:.2f} in its first {KICK_TICKS}"
        f" ticks, {steady:.2f} after (at most {KICK:g} more allowed)"
        f" and the nozzle moves {drift * 1e3:.1f} mm"
    )
    missing = (
        ""
        if smooth
        else (
            "the first ticks after the re-activation kick the valves (the arm at rest, the input"
            " neutral): the commanded joint velocity (the null-space constraint motion) steps up from 0"
            " after the hold, and the servo's lead tau (qdot_cmd - qdot_prev) / dt turns the step into"
            " a full command; it does so at every press of the enable, the session's first too; the"
            " velocity must ramp in (nothing is inherited: the hold re-seats the setpoints)"
        )
    )
    return judged(
        16,
        "hardware error then recovery",
        "sim machine",
        detected,
        safe,
        held,
        {"machine_fault", "fault", "fault_reset"} <= kinds,
        detail,
        missing=missing,
    )


#: The first ticks of a re-activation, and how much more than the motion that follows
#: their valve commands may ask.
KICK_TICKS = 3
KICK = 0.1


def _reset_clears(session: Session) -> bool:
    """The operator's reset while the machine's cause remains: True when the unit's
    fault stays cleared for 20 ticks."""
    session.request("reset")
    session.step(20, axes=NEUTRAL, every=10)
    return session.controller.unit_final()["fault"] is None


# -- case 13: the pump's flow drops --------------------------------------------------------

#: The share of the pump's flow left after the pressure drop of case 13.
PUMP_LEFT = 0.3
#: The nozzle lags its reference by at most this when the speed is scaled to the flow [m].
LAG_M = 0.02


def _pump_drop(backend: str) -> CaseFunction:
    """Case 13 on `backend` ("sim": the plant in the compiled tick at 1 ms; "canopen": the
    plant behind the virtual bus at 2 ms, its pump reported by the CiA 404 pump controller)."""

    def run_case(ctx: Context) -> FaultRecord:
        if backend == "sim":
            session = _session(ctx, "case13-pump-drop")
            return _pump_drop_on(session, ctx, backend, lambda share: _set_pump(session.controller, share))
        session, nodes = _canopen_session(ctx, "case13-canopen-pump-drop")
        top = ctx.hydraulics.pump.max_flow_m3s
        return _pump_drop_on(session, ctx, f"{backend} live", lambda share: nodes.set_pump_flow(top * share))

    return run_case


def _pump_drop_on(
    session: Session, ctx: Context, backend: str, set_pump: Callable[[float], None]
) -> FaultRecord:
    """Case 13: the nozzle moving across and up at its full speed, the pump's flow falls
    to PUMP_LEFT of its maximum (a pressure drop: the plant's pump, the controller not
    told). The controller must slow the nozzle to the flow there is (its lag bounded),
    and say so in the protocol. Then the flow falls to PUMP_DEAD, below the minimum: the
    arm holds with a fault; the pump back, nothing moves before the operator's reset."""
    controller = session.controller
    _start_cartesian(session)
    push = (0.0, 1.0, 1.0, 0.0, 0.0, 0.0)
    session.step(MOVE_TICKS, axes=push)
    before = session.speed(len(session.x) - 100)
    set_pump(PUMP_LEFT)
    start = session.k
    session.step(1500, axes=push)
    logs = controller.logs
    rows = [logs.row(k) for k in range(start, controller.k)]
    lag = float(logs.arrays.position_error_m[rows].max())
    supply = float(logs.arrays.supply_factor[rows].min())
    limited = int((logs.arrays.limited_by[rows] == controller.n).sum())
    after = session.speed(len(session.x) - 300)
    event = session.first_event(("pump_limited", "fault", "machine_fault"), start)
    detected = None if event is None else event.tick - start
    safe = lag < LAG_M and controller.fault is None and event is not None and event.kind == "pump_limited"
    back = len(session.x)
    session.step(HOLD_TICKS, axes=NEUTRAL)  # released: the nozzle stops within the ramp
    held = session.moved(back + 300) < UNMOVED_M
    set_pump(PUMP_DEAD)  # below the minimum
    dead_from = session.k
    session.step(200, axes=NEUTRAL)
    session.step(800, axes=push)
    dead = session.first_event(("fault",), dead_from)
    closed = not np.array(session.valves[-300:]).any()
    stopped = dead is not None and session.still(dead.tick + 300) and closed
    set_pump(1.0)  # the pump back, still pushed: nothing without a reset
    back = len(session.x)
    session.step(HOLD_TICKS, axes=push)
    unmoved = session.moved(back) < UNMOVED_M
    reset = session.request("reset", "mode_cartesian", "release_enable", "press_enable")
    session.step(60, axes=NEUTRAL)
    resumed_from = len(session.x)
    session.step(600, axes=push)
    resumed = all(reset) and session.moved(resumed_from) > RESUMED_M
    kinds = session.close()
    detail = (
        f"the pump at {PUMP_LEFT:.0%} of its flow: the nozzle from {before:.2f} to {after:.2f} m/s,"
        f" lagging its reference by up to {lag * 1e3:.0f} mm (the plant's supply factor down to"
        f" {supply:.2f}; {limited} ticks limited by the pump); {event.detail if event else 'no event'};"
        f" released, the nozzle {'stopped' if held else 'went on to catch up with its reference'};"
        f" the pump at {PUMP_DEAD:.0%}: {dead.detail if dead else 'no fault'}, the arm"
        f" {'held' if stopped else 'not held'}; the pump back: {'held' if unmoved else 'moved'} until"
        f" the reset, {'moving' if resumed else 'still held'} after it"
    )
    missing = (
        ""
        if safe and stopped
        else (
            "the resolution plans with the pump_limit parameter, not with the flow there is: the machine"
            " reports no pump pressure or flow to scale the Cartesian speed with (and hold below a minimum)"
        )
    )
    return judged(
        13,
        "pump pressure drop",
        backend,
        detected,
        safe and stopped,
        held and unmoved and resumed,
        {"pump_limited", "fault"} <= kinds,
        detail,
        missing=missing,
    )


#: The share of the pump's flow left when it fails in case 13 (below the minimum of 10 %).
PUMP_DEAD = 0.05


def _set_pump(controller: Any, share: float) -> None:
    """The plant's pump at `share` of its maximum flow (the controller not told)."""
    packed = controller.plant_params.hydraulics.copy()
    packed[1] = controller.hydraulics.pump.max_flow_m3s * share  # hydraulics.pack_hydraulics
    controller.plant_params = controller.plant_params._replace(hydraulics=packed)


# -- case 15: the singularity of the jet along the tunnel ---------------------------------

#: The nozzle's start of case 15: the jet 0.5 deg from the tunnel's axis (beta = 89.5 deg).
SINGULAR_START = (8.0, 0.0, 5.0, math.pi / 2, math.radians(89.5))


def _singularity(ctx: Context) -> FaultRecord:
    """Case 15: start inside the band of the singularity (|cos beta| < 0.1), push along
    the tunnel (slowed), turn out of it, turn back towards it (slowing before the band),
    push again, release."""
    session = _session(ctx, "case15-singularity", start=SINGULAR_START)
    controller = session.controller
    robot = ctx.robot
    _start_cartesian(session)
    top = controller.parameters.number("max_linear_speed_m_s")
    floor = 0.2  # the Cartesian mode's singular_speed_floor
    inside_from = len(session.x)
    session.step(1000, axes=(1.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    inside = session.speed(inside_from + 300)
    session.step(2500, axes=(0.0, 0.0, 0.0, 0.0, 0.0, -1.0))  # beta_dot = omega_z at alpha = 90 deg
    beta = np.array(session.x)[:, 4]
    left = float(np.degrees(beta[-1]))
    approach_from = len(session.x)
    session.step(2500, axes=(0.0, 0.0, 0.0, 0.0, 0.0, 1.0))
    beta = np.array(session.x)[approach_from:, 4]
    rate = np.abs(np.diff(beta)) / controller.dt
    far = float(rate[(np.cos(beta[1:]) > 0.3)].mean())  # beta below 72.5 deg
    near = rate[np.abs(np.cos(beta[1:])) < 0.06]
    near_rate = float(near.mean()) if len(near) else math.nan
    q = np.array(session.q[inside_from:])
    joint_share = float(
        (np.abs(np.diff(q, axis=0)).max(axis=0) / controller.dt / robot.velocity_limits).max()
    )
    release_from = len(session.x)
    session.step(600, axes=NEUTRAL)
    held = session.moved(release_from + 300) < UNMOVED_M
    kinds = session.close()
    slowed = inside <= floor * top * 1.1 and near_rate < 0.8 * far
    safe = slowed and joint_share <= 1.0 and controller.fault is None and left < 80.0
    detail = (
        f"inside (beta 89.5 deg) the nozzle at {inside:.3f} m/s of {top:g} (floor {floor:g}); turned out to"
        f" {left:.1f} deg; turning back the jet slows from {np.degrees(far):.1f} to"
        f" {np.degrees(near_rate):.1f} deg/s within 3.4 deg of the axis; joints at most {joint_share:.0%} of"
        f" their limits; held when released; no fault"
    )
    return judged(
        15,
        "approach, start inside and leave a singularity",
        "sim",
        0,
        safe,
        held,
        "fault" not in kinds,
        detail,
        recorded_in="protocol (no fault expected)",
    )


# -- cases 5 and 6 through the live controller ---------------------------------------------

#: Ticks of a plausibility check's detection (machine_side.EncoderCheck: 25 ticks frozen
#: while the valve is open, a jump at the next reading); a later detection is too late.
PLAUSIBLE_WITHIN = 30


def _live_encoder(case: int, name: str, jump: bool) -> CaseFunction:
    """Cases 5 and 6 through the live controller over the `canopen` backend: telescope_1's
    encoder freezes, or jumps by 1000 counts, while the nozzle moves across the tunnel.
    machine_side judges the same faults with EncoderCheck standing in for the supervisor;
    here the controller's own supervisor judges them."""

    def run_case(ctx: Context) -> FaultRecord:
        session, nodes = _canopen_session(ctx, f"case{case}-live-{name.replace(' ', '-')}")
        _start_cartesian(session)
        across = (0.0, 0.8, 0.0, 0.0, 0.0, 0.0)
        session.step(300, axes=across, every=10)
        start = session.k
        joint = 2  # telescope_1
        if jump:
            nodes.jump_encoder(joint, 1000)
        else:
            nodes.freeze_encoder(joint)
        session.step(800, axes=across, every=10)
        fault = session.first_event(("fault", "machine_fault"), start)
        detected = None if fault is None else fault.tick - start
        safe = detected is not None and detected <= PLAUSIBLE_WITHIN and session.still(start + detected + 200)
        safe = safe and not np.array(session.valves[start + (detected or 0) + 1 :]).any()  # valves closed
        nodes.restore_encoder(joint)  # the cause removed: the encoder reads the truth again
        back = len(session.x)
        session.step(HOLD_TICKS, axes=across, every=10)  # still deflected, no reset
        unmoved = session.moved(back) < UNMOVED_M
        reset = session.request("reset", "mode_cartesian", "release_enable", "press_enable")
        session.step(60, axes=NEUTRAL, every=10)
        resumed_from = len(session.x)
        session.step(400, axes=across, every=10)
        resumed = all(reset) and session.moved(resumed_from) > RESUMED_M
        kinds = session.close()
        seen = fault.detail if fault is not None else "not detected"
        when = f"after {detected} ticks" if detected is not None else f"in {session.k - start} ticks"
        detail = (
            f"{seen} {when} of the nozzle moving (a plausibility check sees it within {PLAUSIBLE_WITHIN});"
            f" the valves closed; the cause removed, still deflected: {'held' if unmoved else 'moved'}"
            f" without a reset; after the reset, the mode and the enable: {'moves' if resumed else 'held'}"
        )
        missing = "" if safe else (
            "the live controller's supervisor does not see the encoder's fault (a reading frozen while its"
            " valve is open, a jump faster than the joint can move: control.plausibility) in time"
        )  # fmt: skip
        plausible = fault is not None and fault.who == "supervisor" and "encoder plausibility" in fault.detail
        logged = "fault" in kinds and any(
            event.kind == "fault" and "encoder plausibility" in event.detail for event in session.recorded
        )
        return judged(case, name, "canopen live", detected, safe and plausible, unmoved and resumed,
                      logged, detail, missing=missing)  # fmt: skip

    return run_case


def cases() -> list[tuple[int, str, str, CaseFunction]]:
    """The controller's cases: (case, name, backend, function)."""
    table: list[tuple[int, str, str, Callable[[Context], FaultRecord]]] = [
        (3, "last command non-zero, then silence", "sim", _silence),
        (
            5,
            "encoder frozen, the live controller",
            "canopen live",
            _live_encoder(5, "encoder frozen, the live controller", False),
        ),
        (
            6,
            "encoder jump, the live controller",
            "canopen live",
            _live_encoder(6, "encoder jump, the live controller", True),
        ),
        (4, "NaN or inf in any command field", "sim", _poisoned),
        (8, "joint starts outside its limit", "sim", _outside_at_start),
        (13, "pump pressure drop", "sim", _pump_drop("sim")),
        (13, "pump pressure drop", "canopen live", _pump_drop("canopen")),
        (14, "joint mechanically stuck", "sim machine", _stuck_joint("sim")),
        (14, "joint mechanically stuck", "canopen live", _stuck_joint("canopen")),
        (15, "approach, start inside and leave a singularity", "sim", _singularity),
        (16, "hardware error then recovery", "sim machine", _recovery),
        (17, "mode switch while moving", "sim", _mode_switch),
        (24, "e-stop during automatic spraying, then reset", "sim", _estop_automatic),
    ]
    return table
