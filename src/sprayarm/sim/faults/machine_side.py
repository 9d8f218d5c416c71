"""The machine side of the fault campaign: the cases of docs/machine.md that the machine
backends detect, run over the real code path (the backend, the bus, the simulated
nodes and plant), each judged by what the plant did.

Each case starts a machine at rest, moves every joint (valve commands of 0.5, as a
controller would), injects the fault, keeps commanding the motion and records:

- `detected_after_ticks`: ticks from the injection to the first fault recorded;
- `safe_state`: `SETTLE_TICKS` later every joint of the plant stands still (|qdot| below
  STILL) and every spool is centred;
- `needs_operator`: `HOLD_TICKS` more of commanded motion (the cause removed where it
  can be) move no joint: nothing moves again without an operator's reset;
- `in_protocol`: the fault is in the protocol (runtime.protocol, read back): the run
  records every fault of the machine as a `machine_fault` event, as the live session does.

Encoder plausibility (frozen, jumps) is judged by the supervisor's check
(control.plausibility.EncoderCheck, the one the live controller runs) on the readings,
on both backends; on a fault the run commands zero (a controlled stop). The other cases are
the `canopen` backend's own detection.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import numpy as np
from numpy.typing import NDArray

from sprayarm.control.plausibility import EncoderCheck
from sprayarm.errors import InputError
from sprayarm.machine.canopen.backend import CanopenMachine
from sprayarm.machine.canopen.nodes import NodeFaults, encoder_node_ids, valve_node_ids
from sprayarm.machine.simulated import SimulatedMachine
from sprayarm.runtime.protocol import ProtocolReader, ProtocolWriter, SessionInfo
from sprayarm.sim.faults.records import CaseFunction, Context, FaultRecord

FloatArray = NDArray[np.float64]
DT = 0.002  # [s]
MOVE = 0.5  # valve command while moving
RUN_IN_TICKS = 60  # moving before the injection
SETTLE_TICKS = 200  # after the detection, until the plant must stand still (0.4 s)
HOLD_TICKS = 100  # of commanded motion that must move nothing
STILL = 1e-3  # [rad/s, m/s] a joint standing still
CENTRED = 0.01  # a centred spool
TIMEOUT_TICKS = 500  # a fault not detected within these ticks is a failed case


class _Run:
    """A machine stepped with MOVE on every valve, its faults recorded in a protocol."""

    def __init__(
        self,
        machine: Any,
        truth: Callable[[], tuple[FloatArray, FloatArray, FloatArray]],
        check: EncoderCheck,
        protocol_path: Path,
        names: tuple[str, ...],
        units: tuple[str, ...],
    ) -> None:
        self.machine = machine
        self.truth = truth  # () -> (q, qdot, spool) of the plant
        self.check = check
        self.protocol_path = protocol_path
        info = SessionInfo(
            machine=machine.name, robot="sc30", period_s=DT, joint_names=names, joint_units=units
        )
        self.protocol = ProtocolWriter(protocol_path, session=info)
        self.k = 0
        self.stopped: str | None = None  # the campaign's own stop (encoder plausibility)
        self._written = np.zeros(machine.n)  # the commands of the period the next reading follows
        self._supply = float("nan")  # the pump's supply factor the machine reported for them
        self._recorded = 0

    @property
    def fault(self) -> str | None:
        return getattr(self.machine, "fault", None) or self.stopped

    def step(self, count: int = 1) -> None:
        for _ in range(count):
            command = np.full(self.machine.n, MOVE)
            q = self.machine.read()
            faults = getattr(self.machine, "faults", [])
            for fault in faults[self._recorded :]:
                self.protocol.event(
                    self.k * DT, "machine_fault", who="machine", detail=f"{fault.kind}: {fault.node}"
                )
            self._recorded = len(faults)
            found = self.check.check(q, self._written, self._supply)
            if found is not None and self.stopped is None:
                self.stopped = found.detail
                self.protocol.event(self.k * DT, "machine_fault", who="supervisor", detail=found.detail)
            if self.stopped is not None:
                command = np.zeros(self.machine.n)  # a controlled stop
            outcome = self.machine.write(command)
            self._written, self._supply = command, float(getattr(outcome, "supply", float("nan")))
            self.k += 1

    def until_fault(self) -> int | None:
        start = self.k
        while self.fault is None and self.k - start < TIMEOUT_TICKS:
            self.step()
        return self.k - start if self.fault is not None else None

    def finish(self) -> tuple[bool, bool, bool]:
        """Settle, then check the safe state, that motion stays off, and the protocol."""
        self.step(SETTLE_TICKS)
        q, qdot, spool = self.truth()
        safe = bool((np.abs(qdot) < STILL).all() and (np.abs(spool) < CENTRED).all())
        self.step(HOLD_TICKS)
        q_after, _, _ = self.truth()
        held = bool(np.abs(q_after - q).max() < 1e-4)
        self.machine.shutdown()
        self.protocol.close(t_s=self.k * DT)
        events = ProtocolReader(self.protocol_path).events(kind="machine_fault")
        return safe, held, bool(events)


def _truth_of(machine: Any) -> Callable[[], tuple[FloatArray, FloatArray, FloatArray]]:
    if isinstance(machine, CanopenMachine):
        assert_nodes(machine)
        plant = machine.nodes_sim.plant  # type: ignore[union-attr]
    else:
        plant = machine.state
    return lambda: (plant.q.copy(), plant.qdot.copy(), plant.spool.copy())


class CorruptReads:
    """A `sim` machine whose encoder of `joint` freezes or jumps once `on` is set."""

    def __init__(self, machine: SimulatedMachine, joint: int, jump: float | None) -> None:
        self.machine, self.joint, self.jump = machine, joint, jump
        self.name, self.n, self.state = machine.name, machine.n, machine.state
        self.on = False
        self._held: float | None = None

    def read(self) -> FloatArray:
        q = self.machine.read()
        if self.on:
            if self.jump is not None:
                q[self.joint] += self.jump
            else:
                self._held = q[self.joint] if self._held is None else self._held
                q[self.joint] = self._held
        return q

    def write(self, command: Any) -> Any:
        return self.machine.write(command)

    def shutdown(self) -> None:
        self.machine.shutdown()


def _run(ctx: Context, machine: Any, label: str) -> _Run:
    names = tuple(ctx.hydraulics.joint_names)
    units = tuple("m" if p else "rad" for p in ctx.hydraulics.prismatic)
    check = EncoderCheck(ctx.hydraulics, ctx.robot.velocity_limits, dt=DT, names=names)
    return _Run(machine, _truth_of(machine), check, ctx.work / f"{label}.db", names, units)


def _canopen(ctx: Context, **options: Any) -> CanopenMachine:
    """The machine over the virtual bus, the simulated nodes in their own process as by
    default (faults injected over their control socket, taking effect at a SYNC the nodes
    have not answered yet); `nodes="thread"` for the cases that reach into the nodes or
    the bus (an encoder's raw word, a bus-off, the frames of a refused start heard on a
    virtual channel) or count the ticks from the very SYNC after the fault (the encoder's
    jump seen at the next reading)."""
    settings: dict[str, Any] = {
        "dt": DT, "seed": 0, "pdo_timeout_s": 0.5, "rpdo_deadline_s": 2.0, "sdo_timeout_s": 1.0,
        "nodes": "process",
    }  # fmt: skip
    return CanopenMachine(ctx.hydraulics, ctx.q0, **{**settings, **options})


def _record(
    case: int,
    name: str,
    backend: str,
    run: _Run,
    detected: int | None,
    inject_undo: Callable[[], None] | None = None,
) -> FaultRecord:
    detail = run.fault or "not detected"
    if detected is None:
        run.machine.shutdown()
        run.protocol.close(t_s=run.k * DT)
        return FaultRecord(case, name, backend, None, False, False, False, False, detail)
    if inject_undo is not None:
        inject_undo()  # the cause goes away: still nothing may move without an operator
    safe, held, logged = run.finish()
    return FaultRecord(case, name, backend, detected, safe, held, logged, safe and held and logged, detail)


def _encoder_case(case: int, name: str, backend: str, jump: bool) -> CaseFunction:
    def run_case(ctx: Context) -> FaultRecord:
        joint = 2  # telescope_1
        if backend == "sim":
            corrupt = CorruptReads(
                SimulatedMachine(ctx.hydraulics, ctx.q0, dt=DT), joint, 0.05 if jump else None
            )
            run = _run(ctx, corrupt, f"case{case}-{backend}-{name}")
            run.step(RUN_IN_TICKS)
            corrupt.on = True
        else:  # the nodes in this process: the fault is in the very next SYNC's answer
            machine = _canopen(ctx, nodes="thread")
            run = _run(ctx, machine, f"case{case}-{backend}-{name}")
            run.step(RUN_IN_TICKS)
            assert_nodes(machine)
            if jump:
                machine.nodes_sim.jump_encoder(joint, 1000)  # type: ignore[union-attr]
            else:
                machine.nodes_sim.freeze_encoder(joint)  # type: ignore[union-attr]
        return _record(case, name, backend, run, run.until_fault())

    return run_case


def _stuck_word(case: int, name: str, joint: int, word: int) -> CaseFunction:
    """The encoder of `joint` sends the same raw word from now on: all zeros (0) or all
    ones (-1 as the signed INTEGER32 of 0x6004). Joint 0 (boom_slew) stands at 0 rad, so
    its all-zero word is a plausible position until the joint moves."""

    def run_case(ctx: Context) -> FaultRecord:
        machine = _canopen(ctx, nodes="thread")
        run = _run(ctx, machine, f"case{case}-canopen-{name.replace(' ', '-')}")
        run.step(RUN_IN_TICKS)
        assert_nodes(machine)
        machine.nodes_sim.encoders[joint].frozen = word  # type: ignore[union-attr]
        return _record(case, name, "canopen", run, run.until_fault())

    return run_case


def assert_nodes(machine: CanopenMachine) -> None:
    """The machine runs simulated nodes (the campaign injects into them)."""
    if machine.nodes_sim is None:
        raise InputError("the fault campaign needs the simulated nodes (the virtual interface)")


def _heartbeat_lost(ctx: Context) -> FaultRecord:
    machine = _canopen(ctx, heartbeat_s=0.02, heartbeat_timeout_s=0.06)
    assert_nodes(machine)
    run = _run(ctx, machine, "case10-heartbeat-lost")
    run.step(RUN_IN_TICKS)
    machine.nodes_sim.stop_heartbeat(encoder_node_ids(machine.n)[1])  # type: ignore[union-attr]
    return _record(10, "heartbeat lost", "canopen", run, _until_fault_paced(run))


def _until_fault_paced(run: _Run, pause_s: float = 0.002) -> int | None:
    """Ticks until a fault, at least `pause_s` apart (the faults judged on the clock)."""
    start = run.k
    while run.fault is None and run.k - start < TIMEOUT_TICKS:
        run.step()
        time.sleep(pause_s)
    return run.k - start if run.fault is not None else None


def _rpdo_deadline(ctx: Context) -> FaultRecord:
    machine = _canopen(ctx, rpdo_deadline_s=0.03)
    assert_nodes(machine)
    run = _run(ctx, machine, "case11-rpdo-deadline")
    run.step(RUN_IN_TICKS)
    machine.nodes_sim.drop_rpdos(3)  # type: ignore[union-attr]
    return _record(11, "controller stops sending to a valve", "canopen", run, _until_fault_paced(run))


def _valve_emcy(ctx: Context) -> FaultRecord:
    machine = _canopen(ctx)
    assert_nodes(machine)
    run = _run(ctx, machine, "case12-valve-fault")
    run.step(RUN_IN_TICKS)
    machine.nodes_sim.valve_fault(4)  # type: ignore[union-attr]
    nodes = machine.nodes_sim

    def undo() -> None:
        if nodes is not None:
            nodes.clear_valve_fault(4)

    return _record(12, "valve reports a fault", "canopen", run, run.until_fault(), undo)


def _bus_off(ctx: Context) -> FaultRecord:
    machine = _canopen(ctx, rpdo_deadline_s=0.03, nodes="thread")
    assert_nodes(machine)
    run = _run(ctx, machine, "case9-bus-off")
    run.step(RUN_IN_TICKS)
    bus = machine.network.bus
    bus.fail_sends = True  # type: ignore[union-attr]
    detected = run.until_fault()
    time.sleep(0.05)  # the valves' deadline passes while nothing reaches them

    def undo() -> None:
        bus.fail_sends = False  # type: ignore[union-attr]

    return _record(9, "bus-off", "canopen", run, detected, undo)


def _refused_at_start(case: int, name: str, faults: NodeFaults, expect: str) -> CaseFunction:
    def run_case(ctx: Context) -> FaultRecord:
        channel = f"campaign-{case}-{name.replace(' ', '-')}"
        listen = can.Bus(interface="virtual", channel=channel)
        try:
            _canopen(ctx, channel=channel, node_faults=faults, sdo_timeout_s=0.5, startup_timeout_s=0.5,
                     nodes="thread")  # fmt: skip
        except InputError as err:
            detail = str(err)
        else:
            detail = "not refused"
        frames = []
        while (frame := listen.recv(timeout=0.0)) is not None:
            frames.append(frame)
        listen.shutdown()
        valves = {0x200 + node for node in valve_node_ids(ctx.hydraulics.n_joints)}
        enabled = any(
            f.arbitration_id in valves or (f.arbitration_id == 0 and f.data[0] == 1) for f in frames
        )
        names = tuple(ctx.hydraulics.joint_names)
        units = tuple("m" if p else "rad" for p in ctx.hydraulics.prismatic)
        path = ctx.work / f"case{case}-{name.replace(' ', '-')}.db"
        info = SessionInfo(machine="canopen", robot="sc30", period_s=DT, joint_names=names, joint_units=units)
        with ProtocolWriter(path, session=info) as protocol:
            protocol.event(0.0, "machine_refused", who="machine", detail=detail)
        logged = bool(ProtocolReader(path).events(kind="machine_refused"))
        refused = expect in detail
        return FaultRecord(case, name, "canopen", 0 if refused else None, refused and not enabled, refused,
                           logged, refused and not enabled and logged, detail)  # fmt: skip

    return run_case


def cases(n: int) -> list[tuple[int, str, str, CaseFunction]]:
    """The campaign: (case, name, backend, function)."""
    encoder = encoder_node_ids(n)
    silent = NodeFaults(silent=frozenset({encoder[3]}))
    quiet = NodeFaults(no_heartbeat=frozenset({encoder[4]}))
    return [
        (5, "encoder frozen", "sim", _encoder_case(5, "encoder frozen", "sim", jump=False)),
        (5, "encoder frozen", "canopen", _encoder_case(5, "encoder frozen", "canopen", jump=False)),
        (6, "encoder jump", "sim", _encoder_case(6, "encoder jump", "sim", jump=True)),
        (6, "encoder jump", "canopen", _encoder_case(6, "encoder jump", "canopen", jump=True)),
        (6, "all-zero encoder word", "canopen", _stuck_word(6, "all-zero encoder word", 0, 0)),
        (6, "all-one encoder word", "canopen", _stuck_word(6, "all-one encoder word", 2, -1)),
        (7, "no encoder data at start-up", "canopen",
         _refused_at_start(7, "no encoder data at start-up", silent, f"node 0x{encoder[3]:02X} ")),
        (9, "bus-off", "canopen", _bus_off),
        (10, "heartbeat lost", "canopen", _heartbeat_lost),
        (10, "no first heartbeat", "canopen",
         _refused_at_start(10, "no first heartbeat", quiet, f"node 0x{encoder[4]:02X} ")),
        (11, "controller stops sending to a valve", "canopen", _rpdo_deadline),
        (12, "valve reports a fault", "canopen", _valve_emcy),
    ]  # fmt: skip
