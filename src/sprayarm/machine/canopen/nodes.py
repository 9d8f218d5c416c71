"""Simulated CANopen nodes of the arm: one CiA 408 valve and one CiA 406 encoder per joint
and a CiA 404 pump controller, driven by the hydraulic plant and answering on a CAN bus: in
the master's process (a thread on the `virtual` bus) or in a process of their own
(nodes_process, on the pipe bus).

`SimulatedNodes` opens its own bus handle on the channel, builds a canopen `LocalNode` per
node from its EDS (SDO server, NMT slave, EMCY producer) and serves them from one thread
that reads the bus, dispatches each frame to the nodes and runs their timers (heartbeat
producers, RPDO deadlines). The nodes speak the synchronous cycle of CiA 301:

    RPDO (control word 0x6040, set-point 0x6300) -> kept by the valve until the SYNC
    SYNC -> the plant advances one period with the commands of the period just ended
            (machine.kernels.plant_write, the compiled step of the `sim` backend)
         -> the encoders sample the plant (plant_read, noise from the seed, one draw of n
            standard normals per SYNC as `sim` draws per read) and send TPDO1
            (position 0x6004 [counts], speed 0x6030 [counts/s], alarms 0x6503)
         -> the valves take the RPDOs received before this SYNC (the DSM applies the
            control word; ACTIVE opens the spool to the set-point for the next period) and
            send TPDO1 (status word 0x6041, spool actual value 0x6301)
         -> the pump controller (CiA 404, node PUMP_NODE_ID) sends TPDO1 with the plant's
            pump of the period just simulated: its pressure [bar] (profiles.pump_pressure_bar:
            nominal while it keeps up, falling with the square of the valves' share when it
            cannot) and its flow [L/min] (0x6130 sub 1 and 2, REAL32)

Between SYNCs a valve in HOLD or ACTIVE whose RPDO does not arrive within its deadline
(0x1400 sub 5, on the node's own clock) enters FAULT_REACTION -> FAULT_HOLD (spool
centred) and sends EMCY 0x8250; it leaves the fault only on a reset (profiles).

Fault injection for tests and the fault campaign: `NodeFaults` at start-up (silent nodes,
nodes that never send their first heartbeat, a wrong device type) and methods at run time
(`stop_heartbeat`, `valve_fault`, `freeze_encoder`, `jump_encoder`, `restore_encoder`,
`encoder_alarm`, `stick_joint`, `free_joint`, `set_pump_flow`).
"""

from __future__ import annotations

import gc
import math
import struct
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import canopen
import numpy as np
from canopen.nmt import NmtBase
from numpy.typing import NDArray

from sprayarm.errors import InputError
from sprayarm.hydraulics import M3S_TO_LPM, HydraulicParams, pack_hydraulics
from sprayarm.machine.canopen import profiles
from sprayarm.machine.canopen.bus import open_bus, realtime, standard_frame
from sprayarm.machine.canopen.dictionary import PdoLayout, load_dictionary, pdo_layout, shipped_eds
from sprayarm.machine.canopen.pipe_bus import PeerClosed
from sprayarm.machine.canopen.profiles import ValveState, ValveStateMachine
from sprayarm.machine.kernels import PlantParams, plant_read, plant_state, plant_write

FloatArray = NDArray[np.float64]

#: node ids of the sc30: valve of joint i at VALVE_NODE_BASE + i, its encoder at ENCODER_NODE_BASE + i,
#: the pump controller at PUMP_NODE_ID
VALVE_NODE_BASE = 0x10
ENCODER_NODE_BASE = 0x20
PUMP_NODE_ID = 0x30
NMT_OPERATIONAL = 5
NMT_PRE_OPERATIONAL = 127
_NMT_CODES = {"INITIALISING": 0, "STOPPED": 4, "OPERATIONAL": 5, "PRE-OPERATIONAL": 127}
_INT16 = (-32768, 32767)


def valve_node_ids(n: int) -> tuple[int, ...]:
    """Node ids of the n valves."""
    return tuple(VALVE_NODE_BASE + i for i in range(n))


def encoder_node_ids(n: int) -> tuple[int, ...]:
    """Node ids of the n encoders."""
    return tuple(ENCODER_NODE_BASE + i for i in range(n))


def encoder_device_type(prismatic: bool) -> int:
    """0x1000 of a joint's encoder: linear absolute on a telescope, else multi-turn rotary."""
    return profiles.LINEAR_ENCODER_DEVICE_TYPE if prismatic else profiles.ROTARY_ENCODER_DEVICE_TYPE


def _local_node(node_id: int, dictionary: canopen.ObjectDictionary) -> canopen.LocalNode:
    """A canopen LocalNode whose heartbeat this module's thread produces: canopen's NMT
    slave would start a timer thread per node when 0x1017 is written."""
    node = canopen.LocalNode(node_id, dictionary)
    setattr(node.nmt, "start_heartbeat", _no_heartbeat_thread)  # noqa: B010 (shadows the method)
    return node


def _no_heartbeat_thread(heartbeat_time_ms: int) -> None:
    """The heartbeat is sent by SimulatedNodes._timers, from the 0x1017 of the node."""


def checked_start(q0: Any, n: int, dt: float) -> FloatArray:
    """The nodes' start pose q0 as (n,) float64, and the period dt [s], checked (InputError)."""
    q_start = np.array(q0, dtype=np.float64).reshape(-1)
    if q_start.shape != (n,) or not np.isfinite(q_start).all():
        raise InputError(f"q0: {np.asarray(q0).tolist()!r} is not valid; expected {n} finite values")
    if not (math.isfinite(dt) and 0.0 < dt <= 0.1):
        raise InputError(f"dt: {dt!r} is not valid; expected a period in (0, 0.1] s")
    return q_start


@dataclass(frozen=True)
class NodeFaults:
    """Faults of the simulated nodes from their start: node ids that never answer
    (`silent`), that never send a heartbeat (`no_heartbeat`), or answer 0x1000 with
    another device type (`device_type`: node id -> value)."""

    silent: frozenset[int] = frozenset()
    no_heartbeat: frozenset[int] = frozenset()
    device_type: Mapping[int, int] = field(default_factory=dict)


def _every(tx: PdoLayout) -> int:
    """A synchronous TPDO of type k is sent at every k-th SYNC; an event-driven one never
    at the SYNC (these nodes have no events of their own)."""
    return max(tx.transmission_type, 1) if tx.synchronous else 2**62


def _position(layout: PdoLayout, key: tuple[int, int]) -> int:
    return layout.objects.index(key) if key in layout.objects else -1


class _Valve:
    def __init__(self, joint: int, node: canopen.LocalNode, rx: PdoLayout, tx: PdoLayout) -> None:
        self.joint = joint
        self.node = node
        self.node_id = int(node.id or 0)
        self.rx = rx
        self.tx = tx
        self.rx_struct = struct.Struct(rx.fmt)
        self.tx_struct = struct.Struct(tx.fmt)
        self.dsm = ValveStateMachine()
        self.control_word = profiles.CONTROL_INIT
        self.setpoint = 0  # bus units, taken at the SYNC
        self.pending: tuple[int, int] | None = None  # (control word, set-point) received, not yet taken
        self.last_rpdo_s: float | None = None  # node clock of the last RPDO
        self.deadline_s = rx.event_timer_ms / 1000.0
        self.syncs = 0
        self.deaf = False  # drops its RPDOs (fault injection)
        self.every = _every(tx)
        self.values = [0] * len(tx.objects)
        self.at_status = tx.objects.index((0x6041, 0))
        self.at_actual = _position(tx, (0x6301, 1))

    def command(self) -> float:
        """The valve command of the period now beginning, in [-1, 1]."""
        if self.dsm.state.spool_follows_setpoint:
            return profiles.spool_from_bus(self.setpoint)
        return 0.0

    def take(self, control_word: int, setpoint: int) -> None:
        self.control_word = control_word
        self.setpoint = max(-profiles.SPOOL_FULL_SCALE, min(profiles.SPOOL_FULL_SCALE, setpoint))
        self.dsm.control(control_word)


class _Encoder:
    def __init__(self, joint: int, node: canopen.LocalNode, tx: PdoLayout, step: float) -> None:
        self.joint = joint
        self.node = node
        self.node_id = int(node.id or 0)
        self.tx = tx
        self.tx_struct = struct.Struct(tx.fmt)
        self.step = step
        self.frozen: int | None = None
        self.offset_counts = 0
        self.alarms = 0
        self.syncs = 0
        self.every = _every(tx)
        self.values = [0] * len(tx.objects)
        self.at_position = tx.objects.index((0x6004, 0))
        self.at_speed = _position(tx, (0x6030, 1))
        self.at_alarms = _position(tx, (0x6503, 0))


class _Pump:
    """The pump controller (CiA 404): the plant's pump pressure and flow in TPDO1."""

    def __init__(self, node: canopen.LocalNode, tx: PdoLayout) -> None:
        self.node = node
        self.node_id = int(node.id or 0)
        self.tx = tx
        self.tx_struct = struct.Struct(tx.fmt)
        self.syncs = 0
        self.every = _every(tx)
        self.values = [0.0] * len(tx.objects)
        self.at_pressure = tx.objects.index((0x6130, 1))
        self.at_flow = tx.objects.index((0x6130, 2))
        self.pressure_bar = 0.0
        self.flow_lpm = 0.0


class SimulatedNodes:
    """The valves and encoders of an arm with its hydraulic plant, on bus `channel` of
    python-can interface `interface` (the `virtual` one by default), served by one thread.

    hydraulics, q0 (n,), dt [s], substeps, seed: as `SimulatedMachine` (the plant starts
    at rest at q0, one period of dt per SYNC). Call `start()` to boot the nodes (boot-up
    messages, then heartbeats) and `stop()` to end; a context manager does both.
    realtime_priority: run the nodes' thread SCHED_FIFO at this priority (1-99) when the
    system allows it (`realtime_policy` says what it got); None: the default scheduling.
    bus: an opened bus to serve instead of interface and channel (the nodes' process
    serves its end of the pipe bus, nodes_process); the nodes own it (stop closes it)."""

    def __init__(
        self,
        hydraulics: HydraulicParams,
        q0: Any,
        *,
        dt: float,
        substeps: int = 4,
        seed: int = 0,
        interface: str = "virtual",
        channel: str = "sprayarm",
        valve_eds: str | Path | None = None,
        encoder_eds: str | Path | None = None,
        pump_eds: str | Path | None = None,
        faults: NodeFaults | None = None,
        realtime_priority: int | None = None,
        bus: can.BusABC | None = None,
    ) -> None:
        self.n = hydraulics.n_joints
        if realtime_priority is not None and not (
            isinstance(realtime_priority, int) and 1 <= realtime_priority <= 99
        ):
            raise InputError(f"realtime_priority: {realtime_priority!r}; valid: None or an integer 1-99")
        self.realtime_priority = realtime_priority
        self.realtime_policy = "default"
        q_start = checked_start(q0, self.n, dt)
        self.hydraulics = hydraulics
        self.params = PlantParams(pack_hydraulics(hydraulics), float(dt), int(substeps))
        self.plant = plant_state(q_start)
        self._rng = np.random.default_rng(seed)
        self._q_meas = np.empty(self.n)
        self._command = np.zeros(self.n)
        self.faults = faults if faults is not None else NodeFaults()
        self.sync_count = 0
        self.send_errors = 0
        self._operational: set[int] = set()  # node ids in NMT OPERATIONAL
        self._muted: set[int] = set()
        self.true_q: list[FloatArray] = []  # the plant's joints at every SYNC, before sampling
        self.record_truth = False
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._heartbeat_due: dict[int, float] = {}
        self._heartbeat_off: set[int] = set(self.faults.no_heartbeat)
        self._sync_callbacks: list[Callable[[int], None]] = []
        valve_file = Path(valve_eds) if valve_eds is not None else shipped_eds("valve")
        encoder_file = Path(encoder_eds) if encoder_eds is not None else shipped_eds("encoder")
        pump_file = Path(pump_eds) if pump_eds is not None else shipped_eds("pump")
        self._stuck: dict[int, float] = {}  # joint -> the position it is jammed at
        self._warm_up()
        self.bus = bus if bus is not None else open_bus(interface, channel)
        self.network = canopen.Network(self.bus)
        self.valves: list[_Valve] = []
        self.encoders: list[_Encoder] = []
        self._devices: list[_Valve | _Encoder | _Pump] = []
        try:
            for joint, node_id in enumerate(valve_node_ids(self.n)):
                dictionary = load_dictionary(valve_file, node_id, "valve")
                node = _local_node(node_id, dictionary)
                valve = _Valve(
                    joint,
                    node,
                    pdo_layout(dictionary, "rx", 1, file=valve_file),
                    pdo_layout(dictionary, "tx", 1, file=valve_file),
                )
                self.valves.append(valve)
            for joint, node_id in enumerate(encoder_node_ids(self.n)):
                dictionary = load_dictionary(encoder_file, node_id, "encoder")
                node = _local_node(node_id, dictionary)
                step = float(hydraulics.encoder_step[joint])
                encoder = _Encoder(joint, node, pdo_layout(dictionary, "tx", 1, file=encoder_file), step)
                prismatic = bool(hydraulics.prismatic[joint])
                node.data_store[0x1000] = {0: struct.pack("<I", encoder_device_type(prismatic))}
                if prismatic:
                    node.data_store[0x6005] = {1: struct.pack("<I", round(step * 1e9))}
                else:
                    node.data_store[0x6001] = {0: struct.pack("<I", round(2.0 * math.pi / step))}
                self.encoders.append(encoder)
            dictionary = load_dictionary(pump_file, PUMP_NODE_ID, "pump")
            tx = pdo_layout(dictionary, "tx", 1, file=pump_file)
            self.pump = _Pump(_local_node(PUMP_NODE_ID, dictionary), tx)
            self.pump.pressure_bar = profiles.pump_pressure_bar(hydraulics.pump.pressure_pa, 1.0)
        except BaseException:
            self.bus.shutdown()
            raise
        self._devices = [*self.valves, *self.encoders, self.pump]
        for node_id, value in self.faults.device_type.items():
            self._node(node_id).data_store[0x1000] = {0: struct.pack("<I", value)}
        for valve in self.valves:
            self._attach(valve.node)
            self.network.subscribe(valve.rx.cob_id, self._rpdo_handler(valve))
            valve.node.add_read_callback(self._valve_reader(valve))  # type: ignore[no-untyped-call]
            valve.node.add_write_callback(self._valve_writer(valve))  # type: ignore[no-untyped-call]
        for encoder in self.encoders:
            self._attach(encoder.node)
            encoder.node.add_read_callback(self._encoder_reader(encoder))  # type: ignore[no-untyped-call]
        self._attach(self.pump.node)
        self.pump.node.add_read_callback(self._pump_reader(self.pump))  # type: ignore[no-untyped-call]
        self.network.subscribe(0x080, self._on_sync)
        self.network.subscribe(0x000, self._on_nmt)

    # -- set-up ---------------------------------------------------------------------------

    def _warm_up(self) -> None:
        """Load the compiled plant step before the nodes serve (a first call compiles or
        loads it from the cache, which would hold a SYNC for up to seconds)."""
        scratch = plant_state(self.plant.q.copy())
        plant_write(scratch, self.params, np.zeros(self.n))
        plant_read(scratch, self.params, np.zeros(self.n), np.empty(self.n))

    def _node(self, node_id: int) -> canopen.LocalNode:
        for item in self._devices:
            if item.node_id == node_id:
                node: canopen.LocalNode = item.node
                return node
        raise InputError(f"node id 0x{node_id:02X} is not a node of this arm")

    def _attach(self, node: canopen.LocalNode) -> None:
        if node.id in self.faults.silent:
            return  # a node that never answers: not on the bus at all
        self.network.add_node(node)

    def _live(self, node: canopen.LocalNode) -> bool:
        return node.id not in self.faults.silent

    def __enter__(self) -> SimulatedNodes:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        """Boot every node (boot-up message, PRE-OPERATIONAL, heartbeats) and serve the bus.

        The objects of the process so far (modules, compiled kernels, the arm's models) are
        moved out of the garbage collector's reach (gc.freeze): its full collections of
        them took 140 to 170 ms on the 2-core machine, during which these nodes, standing
        for hardware but sharing the process, would send no heartbeat (the master's
        consumer time is 150 ms by default)."""
        if self._thread is not None:
            return
        gc.freeze()
        now = time.monotonic()
        for item in self._devices:
            if not self._live(item.node):
                continue
            NmtBase.send_command(item.node.nmt, 0x80)  # INITIALISING -> PRE-OPERATIONAL, no timer thread
            self.network.send_message(0x700 + item.node_id, b"\x00")
            self._heartbeat_due[item.node_id] = now
        self._thread = threading.Thread(target=self._serve, name="canopen-nodes", daemon=True)
        self._thread.start()

    def wait_closed(self, timeout_s: float) -> None:
        """Wait up to timeout_s [s] for the serving thread to end by itself: on a pipe bus
        when the master closed its end, after the frames it sent before were served."""
        if self._thread is not None:
            self._thread.join(timeout=timeout_s)

    def stop(self) -> None:
        """Stop serving and close the bus handle (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self.bus is not None:
            self.bus.shutdown()

    # -- fault injection ------------------------------------------------------------------

    def stop_heartbeat(self, node_id: int) -> None:
        """Node `node_id` stops sending heartbeats (it keeps answering PDOs and SDOs)."""
        with self._lock:
            self._heartbeat_off.add(node_id)

    def mute(self, node_id: int) -> None:
        """Node `node_id` falls silent (a broken cable or a crash): no heartbeat, no PDO."""
        with self._lock:
            self._heartbeat_off.add(node_id)
            self._muted.add(node_id)

    def drop_rpdos(self, joint: int) -> None:
        """The valve of `joint` no longer receives its RPDOs (the controller stops sending
        to it, seen from the valve)."""
        with self._lock:
            self.valves[joint].deaf = True

    def valve_fault(self, joint: int, code: int = profiles.EMCY_DEVICE_HARDWARE) -> None:
        """The valve of `joint` detects a device fault (EMCY `code`); it stays pending
        until `clear_valve_fault`."""
        with self._lock:
            self._fault(self.valves[joint], code)

    def clear_valve_fault(self, joint: int, code: int = profiles.EMCY_DEVICE_HARDWARE) -> None:
        """The cause of the valve's fault is gone (the fault state stays until a reset)."""
        with self._lock:
            self.valves[joint].dsm.clear(code)

    def freeze_encoder(self, joint: int) -> None:
        """The encoder of `joint` keeps sending its present position."""
        with self._lock:
            encoder = self.encoders[joint]
            encoder.frozen = self._counts(encoder)

    def jump_encoder(self, joint: int, counts: int) -> None:
        """The encoder of `joint` jumps by `counts` from now on."""
        with self._lock:
            self.encoders[joint].offset_counts += int(counts)

    def restore_encoder(self, joint: int) -> None:
        """The encoder of `joint` reads its joint again (no longer frozen, no jump)."""
        with self._lock:
            encoder = self.encoders[joint]
            encoder.frozen = None
            encoder.offset_counts = 0

    def stick_joint(self, joint: int) -> None:
        """Joint `joint` jams where it stands (a stuck cylinder): its valve still passes oil
        into it, the joint no longer moves; the encoder reads the truth."""
        with self._lock:
            self._stuck[joint] = float(self.plant.q[joint])

    def free_joint(self, joint: int) -> None:
        """Joint `joint` moves again."""
        with self._lock:
            self._stuck.pop(joint, None)

    def set_pump_flow(self, max_flow_m3s: float) -> None:
        """The plant's pump gives at most `max_flow_m3s` [m^3/s] from the next SYNC on (a
        worn pump, a pressure drop; the master is not told)."""
        if not (math.isfinite(max_flow_m3s) and max_flow_m3s >= 0.0):
            raise InputError(f"max_flow_m3s: {max_flow_m3s!r} is not valid; expected a flow >= 0")
        packed = self.params.hydraulics.copy()
        packed[1] = float(max_flow_m3s)  # hydraulics.pack_hydraulics: the pump's flow limit
        packed.setflags(write=False)
        with self._lock:
            self.params = self.params._replace(hydraulics=packed)

    def encoder_alarm(self, joint: int) -> None:
        """The encoder of `joint` raises its position alarm (0x6503 bit 0) and sends EMCY."""
        with self._lock:
            encoder = self.encoders[joint]
            encoder.alarms |= profiles.ALARM_POSITION_ERROR
            if self._live(encoder.node):
                encoder.node.emcy.send(profiles.EMCY_POSITION_ERROR, 0x01)

    def add_sync_callback(self, callback: Callable[[int], None]) -> None:
        """Call `callback(sync_count)` in the nodes' thread after each SYNC was served."""
        self._sync_callbacks.append(callback)

    def valve_state(self, joint: int) -> ValveState:
        """The DSM state of the valve of `joint`."""
        return self.valves[joint].dsm.state

    # -- the bus --------------------------------------------------------------------------

    def _serve(self) -> None:
        # the nodes stand for hardware: with a priority they answer as promptly as the loop runs
        self.realtime_policy = realtime(self.realtime_priority)
        next_timer = 0.0
        while not self._stop.is_set():
            try:
                message = self.bus.recv(timeout=max(min(next_timer - time.monotonic(), 0.01), 0.0))
                with self._lock:
                    while message is not None:  # the frames waiting, then the timers
                        if not message.is_error_frame:
                            self.network.notify(message.arbitration_id, message.data, message.timestamp)
                        message = self.bus.recv(timeout=0.0)
                    now = time.monotonic()
                    if now >= next_timer:
                        next_timer = self._timers(now)
            except PeerClosed:
                if getattr(self.bus, "eof", True):
                    return  # the master closed its end of the pipe bus and every frame is served
                continue  # a send to a master that closed its end (canopen's own sends: SDO, EMCY)
            except can.CanError:
                continue

    def _timers(self, now: float) -> float:
        """Send the heartbeats due, check the RPDO deadlines; returns when to come back."""
        next_timer = now + 0.01
        for item in self._devices:
            node = item.node
            due = self._heartbeat_due.get(item.node_id)
            if due is None:
                continue
            if now >= due:
                period_s = struct.unpack("<H", node.get_data(0x1017, 0))[0] / 1000.0
                due = now + period_s if period_s > 0 else math.inf
                self._heartbeat_due[item.node_id] = due
                if period_s > 0 and item.node_id not in self._heartbeat_off:
                    self._send(0x700 + item.node_id, bytes([self._nmt_state(node)]))
            next_timer = min(next_timer, due)
        for valve in self.valves:
            if valve.deadline_s <= 0 or valve.last_rpdo_s is None or valve.dsm.state.is_fault:
                continue
            if valve.node_id not in self._operational:
                continue
            expires = valve.last_rpdo_s + valve.deadline_s
            if now > expires:
                self._fault(valve, profiles.EMCY_RPDO_TIMEOUT)
            else:
                next_timer = min(next_timer, expires + 1e-4)
        return next_timer

    def _fault(self, valve: _Valve, code: int) -> None:
        if valve.dsm.fault(code) and self._live(valve.node):
            valve.node.emcy.send(code, 0x11 if code >= 0x8000 else 0x01)
        valve.dsm.control(valve.control_word)  # FAULT_REACTION -> FAULT_HOLD / FAULT_DISABLED

    @staticmethod
    def _nmt_state(node: canopen.LocalNode) -> int:
        return _NMT_CODES.get(node.nmt.state, 0)

    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        self._operational = {
            item.node_id
            for item in self._devices
            if self._live(item.node) and self._nmt_state(item.node) == NMT_OPERATIONAL
        }
        for valve in self.valves:
            if self._live(valve.node) and valve.node_id not in self._operational:
                valve.pending = None
                valve.last_rpdo_s = None
                valve.take(min(valve.control_word, profiles.CONTROL_DISABLED), 0)

    def _rpdo_handler(self, valve: _Valve) -> Callable[[int, bytearray, float], None]:
        control_at = valve.rx.objects.index((0x6040, 0))
        setpoint_at = valve.rx.objects.index((0x6300, 1))
        unpack = valve.rx_struct.unpack
        size = valve.rx_struct.size

        def on_rpdo(can_id: int, data: bytearray, timestamp: float) -> None:
            if valve.node_id not in self._operational or len(data) != size or valve.deaf:
                return
            values = unpack(bytes(data))
            received = (int(values[control_at]), int(values[setpoint_at]))
            valve.last_rpdo_s = time.monotonic()
            valve.dsm.clear(profiles.EMCY_RPDO_TIMEOUT)
            if valve.rx.synchronous:
                valve.pending = received
            else:
                valve.take(*received)

        return on_rpdo

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if self.sync_count > 0:
            for valve in self.valves:
                self._command[valve.joint] = valve.command()
            outcome = plant_write(self.plant, self.params, self._command)
            for joint, held in self._stuck.items():
                self.plant.q[joint] = held
                self.plant.qdot[joint] = 0.0
            pump = self.pump
            pump.pressure_bar = profiles.pump_pressure_bar(self.hydraulics.pump.pressure_pa, outcome.supply)
            pump.flow_lpm = outcome.demand * outcome.supply * M3S_TO_LPM
        self.sync_count += 1
        if self.record_truth:
            self.true_q.append(self.plant.q.copy())
        plant_read(self.plant, self.params, self._rng.standard_normal(self.n), self._q_meas)
        operational = self._operational - self._muted
        qdot = self.plant.qdot.tolist()
        answers: list[can.Message] = []
        for encoder in self.encoders:
            encoder.syncs += 1
            if encoder.node_id not in operational or encoder.syncs % encoder.every:
                continue
            speed = max(_INT16[0], min(_INT16[1], round(qdot[encoder.joint] / encoder.step)))
            values = encoder.values
            values[encoder.at_position] = self._counts(encoder)
            if encoder.at_speed >= 0:
                values[encoder.at_speed] = speed
            if encoder.at_alarms >= 0:
                values[encoder.at_alarms] = encoder.alarms
            answers.append(standard_frame(encoder.tx.cob_id, encoder.tx_struct.pack(*values)))
        spool = self.plant.spool.tolist()
        for valve in self.valves:
            valve.syncs += 1
            if valve.pending is not None:
                valve.take(*valve.pending)
                valve.pending = None
            if valve.node_id not in operational or valve.syncs % valve.every:
                continue
            values = valve.values
            values[valve.at_status] = valve.dsm.status_word
            if valve.at_actual >= 0:
                values[valve.at_actual] = profiles.spool_to_bus(spool[valve.joint])
            answers.append(standard_frame(valve.tx.cob_id, valve.tx_struct.pack(*values)))
        pump = self.pump  # last: the master does not wait for it (its figures may be a SYNC older)
        pump.syncs += 1
        if pump.node_id in operational and not pump.syncs % pump.every:
            pump.values[pump.at_pressure] = pump.pressure_bar
            pump.values[pump.at_flow] = pump.flow_lpm
            answers.append(standard_frame(pump.tx.cob_id, pump.tx_struct.pack(*pump.values)))
        self._send_answers(answers)
        for callback in self._sync_callbacks:
            callback(self.sync_count)

    def _send(self, cob_id: int, data: bytes) -> None:
        """A frame straight to the bus (canopen's send_message adds a checked Message and a
        lock that only this thread would take)."""
        try:
            self.bus.send(standard_frame(cob_id, data))
        except can.CanError:
            self.send_errors += 1

    def _send_answers(self, answers: list[can.Message]) -> None:
        """The TPDOs that answer one SYNC: in one batch on a bus that sends frames together
        (pipe_bus.PipeBus.send_many: these nodes in their own process), else one by one."""
        send_many = getattr(self.bus, "send_many", None)
        if send_many is None:
            for message in answers:
                try:
                    self.bus.send(message)
                except can.CanError:
                    self.send_errors += 1
            return
        try:
            send_many(answers)
        except can.CanError:
            self.send_errors += len(answers)

    def _counts(self, encoder: _Encoder) -> int:
        if encoder.frozen is not None:
            return encoder.frozen
        counts = math.floor(self._q_meas[encoder.joint] / encoder.step + 0.5)
        return int(counts) + encoder.offset_counts

    # -- the object dictionaries as SDO sees them -------------------------------------------

    def _valve_reader(self, valve: _Valve) -> Callable[..., int | None]:
        def read(index: int, subindex: int, od: object) -> int | None:
            if index == 0x6041:
                return valve.dsm.status_word
            if index == 0x6040:
                return valve.control_word
            if index == 0x6300 and subindex == 1:
                return valve.setpoint
            if index == 0x6301 and subindex == 1:
                return profiles.spool_to_bus(float(self.plant.spool[valve.joint]))
            return None

        return read

    def _valve_writer(self, valve: _Valve) -> Callable[..., None]:
        def write(index: int, subindex: int, od: object, data: bytes) -> None:
            if index == 0x6040:
                valve.take(struct.unpack("<H", data)[0], valve.setpoint)
            elif index == 0x1400 and subindex == 5:
                valve.deadline_s = struct.unpack("<H", data)[0] / 1000.0

        return write

    def _pump_reader(self, pump: _Pump) -> Callable[..., float | None]:
        def read(index: int, subindex: int, od: object) -> float | None:
            if index == 0x6130 and subindex in (1, 2):
                return pump.pressure_bar if subindex == 1 else pump.flow_lpm
            return None

        return read

    def _encoder_reader(self, encoder: _Encoder) -> Callable[..., int | None]:
        def read(index: int, subindex: int, od: object) -> int | None:
            if index == 0x6004:
                return self._counts(encoder)
            if index == 0x6503:
                return encoder.alarms
            return None

        return read
