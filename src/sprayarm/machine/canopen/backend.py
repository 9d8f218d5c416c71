"""The `canopen` machine backend: the arm's valves, encoders and pump controller over a CAN bus.

`CanopenMachine` is the CANopen master of the arm. Start-up, before any valve is enabled:

1. the EDS files are read and checked (dictionary.load_dictionary);
2. the bus is opened (python-can interface and channel by name; `virtual` by default,
   where the simulated nodes of machine.canopen.nodes answer: by default in a process of
   their own on a pipe bus (nodes_process), with `nodes="thread"` in a thread of this
   process on a virtual channel);
3. NMT PRE-OPERATIONAL to all; each node's device type 0x1000 is read by SDO and checked
   (a CiA 408 valve, a CiA 406 encoder of the joint's kind: rotary or linear, the CiA 404
   pump controller), the
   encoders' resolution (0x6001 or 0x6005) against the description's, the valves' RPDO
   deadline (0x1400 sub 5) and every node's heartbeat time (0x1017) written;
4. the first heartbeat of every node is awaited (heartbeat consumer, receiver's clock);
5. NMT OPERATIONAL and the first SYNC: every node must answer with its TPDO1 (the
   encoders with their position) before the machine is handed out. The valves stay in
   INIT (centred) until the first write.

A silent node, a wrong device type, a node that never sends its first heartbeat or its
first position raise InputError naming the node and the object, and the bus is closed.

Each tick, as the `sim` backend: `read()` returns the encoders' positions (n,) [rad, m]
from the TPDOs of the last SYNC; `write(command)` puts the valve set-points (n,) in [-1, 1]
into the valves' RPDOs (control word ACTIVE) and sends the SYNC, at which the valves take
them (synchronous RPDOs) and the encoders sample. The plant therefore sees a command one
period later than with `sim`: the bus adds exactly one period of delay. The pump
controller (node 0x30) answers each SYNC with the pump's pressure [bar] and flow [L/min];
read() does not wait for its TPDO (it takes the newest: this SYNC's or the one before),
turns it into the pump's figures as `sim` reports them (`pump`, a PlantOutcome: the
supply factor its pressure reveals, profiles.supply_from_pressure, and the demand it is
the share of), and write() returns them for the supervisor's pump monitor.

Faults are results, not exceptions: a lost heartbeat (or a first one that never came), an
EMCY, a valve reporting a fault state, a missing TPDO (the joint reads NaN: never a stale
value), an encoder alarm, a send error are recorded in `faults` (BusFault); a TPDO missing for
one or two SYNCs reads NaN but is only counted, the third in a row is a fault. The first
fault latches `fault`, from then on every valve is commanded HOLD (spool centred) until an
operator's `reset_faults()`. `figures()` gives the bus counts (BusFigures). `shutdown()`
commands every valve HOLD, then DISABLED, stops the nodes and closes the bus; idempotent.
"""

from __future__ import annotations

import contextlib
import gc
import math
import struct
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import count
from pathlib import Path
from typing import Any

import can
import canopen
import numpy as np
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError
from numpy.typing import NDArray

from sprayarm import _validate
from sprayarm.errors import InputError
from sprayarm.hydraulics import M3S_TO_LPM, HydraulicParams
from sprayarm.machine import BITRATE_RANGE_BPS
from sprayarm.machine.canopen import profiles
from sprayarm.machine.canopen.bus import BusRecorder, frame_bits, open_bus, standard_frame
from sprayarm.machine.canopen.dictionary import PdoLayout, load_dictionary, pdo_layout, shipped_eds
from sprayarm.machine.canopen.nodes import (
    NMT_OPERATIONAL,
    PUMP_NODE_ID,
    NodeFaults,
    SimulatedNodes,
    encoder_device_type,
    encoder_node_ids,
    valve_node_ids,
)
from sprayarm.machine.canopen.nodes_process import NodesProcess
from sprayarm.machine.canopen.profiles import ValveState
from sprayarm.machine.kernels import PlantOutcome

FloatArray = NDArray[np.float64]
#: file extensions can.Logger writes (and can.LogReader reads back)
LOG_SUFFIXES = (".asc", ".blf", ".log", ".csv", ".trc")
_channels = count(1)
#: where the simulated nodes run: a process of their own on a pipe bus, or a thread of the
#: master's process on the virtual bus (the fault campaign reaches into their internals)
NODES_PLACES = ("process", "thread")


@dataclass(frozen=True)
class BusFault:
    """A fault the backend detected. t_s: on the backend's monotonic clock since start [s]."""

    t_s: float
    node_id: int  # 0 for the bus itself
    node: str  # "valve boom_slew", "encoder telescope_1", "bus"
    kind: str  # heartbeat_lost, heartbeat_never, emcy, valve_fault, pdo_timeout, encoder_alarm, bus_error
    detail: str


@dataclass(frozen=True)
class BusFigures:
    """What the backend counted on the bus since its start."""

    frames_sent: int
    frames_received: int
    syncs: int
    rpdos_sent: int
    tpdos_received: int
    heartbeats_received: int
    emergencies: int
    sdo_timeouts: int
    pdo_timeouts: int  # TPDOs of a SYNC that had not arrived when read() needed them
    bus_errors: int  # send errors and error frames
    faults: int
    cycle_bits: int  # the longest the frames of one SYNC cycle take on the bus [bit times]
    bitrate_bps: int | None  # the bus's bit rate [bit/s] (None: not given, a virtual bus)
    bus_load: float | None  # share of the bit rate the loop's traffic needs at most (None: no rate)


@dataclass
class _Node:
    node_id: int
    label: str
    kind: str  # "valve", "encoder" or "pump"
    joint: int  # -1 for the pump controller
    remote: canopen.RemoteNode
    tx: PdoLayout
    rx: PdoLayout | None
    device_type: int
    heartbeat_s: float | None = None  # receiver's clock of the last heartbeat
    heartbeat_state: int | None = None
    values: tuple[Any, ...] | None = None  # the last TPDO's mapped values
    sync: int = -1  # the SYNC number the last TPDO answered
    at_value: int = 0  # where the position (encoder) or status word (valve) is in the TPDO
    at_flags: int = -1  # where the alarms are (encoder), -1: not mapped
    alarmed: bool = False  # a fault of the node's own report is recorded
    missed: int = 0  # SYNCs in a row without its TPDO
    booted: bool = False  # its boot-up message was seen


class _Network(canopen.Network):
    """canopen's Network, counting the frames it sends (SDO, NMT, SYNC, EMCY)."""

    sent = 0

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        super().send_message(can_id, data, remote)
        self.sent += 1


_Dictionary = tuple[Any, Path, int, str, int]  # object dictionary, its file, node id, kind, joint


def _eds_files(
    valve: str | Path | None, encoder: str | Path | None, pump: str | Path | None
) -> tuple[Path, Path, Path]:
    """The EDS files of the valves, the encoders and the pump controller (None: the sc30's)."""
    return (
        Path(valve) if valve is not None else shipped_eds("valve"),
        Path(encoder) if encoder is not None else shipped_eds("encoder"),
        Path(pump) if pump is not None else shipped_eds("pump"),
    )


def _dictionaries(n: int, valve_file: Path, encoder_file: Path, pump_file: Path) -> list[_Dictionary]:
    """The object dictionary of every node of an arm of n joints, from its EDS file."""
    return (
        [
            (load_dictionary(valve_file, node_id, "valve"), valve_file, node_id, "valve", joint)
            for joint, node_id in enumerate(valve_node_ids(n))
        ]
        + [
            (load_dictionary(encoder_file, node_id, "encoder"), encoder_file, node_id, "encoder", joint)
            for joint, node_id in enumerate(encoder_node_ids(n))
        ]
        + [(load_dictionary(pump_file, PUMP_NODE_ID, "pump"), pump_file, PUMP_NODE_ID, "pump", -1)]
    )


def _traffic(
    dictionaries: list[_Dictionary], dt: float, heartbeat_s: float, bitrate_bps: int | None
) -> tuple[int, float | None]:
    """The longest a SYNC cycle's frames take (the SYNC, each node's TPDO1, each valve's
    RPDO1) [bit times] and the share of the bit rate the loop needs with the heartbeats
    (None without a bit rate); InputError when it does not fit, naming what would."""
    valves = sum(1 for *_, kind, _ in dictionaries if kind == "valve")
    cycle_bits = frame_bits(0) + sum(
        frame_bits(pdo_layout(d, "tx", 1, file=f).size) for d, f, *_ in dictionaries
    )
    cycle_bits += sum(
        frame_bits(pdo_layout(d, "rx", 1, file=f).size)
        for d, f, _, kind, _ in dictionaries
        if kind == "valve"
    )
    if bitrate_bps is None:
        return cycle_bits, None
    heartbeats_bps = len(dictionaries) * frame_bits(1) / heartbeat_s
    need_bps = cycle_bits / dt + heartbeats_bps
    load = need_bps / bitrate_bps
    if load > 1.0:
        shortest = cycle_bits / max(bitrate_bps - heartbeats_bps, 1.0)
        raise InputError(
            f"the loop's traffic does not fit the bus: each period of {dt * 1e3:g} ms its SYNC,"
            f" {valves} RPDOs and {len(dictionaries)} TPDOs take up to {cycle_bits} bit times, with the"
            f" heartbeats {need_bps / 1e6:.2f} Mbit/s, {100 * load:.0f} % of the bus's"
            f" {bitrate_bps / 1e3:g} kbit/s; valid: a period of at least {shortest * 1e3:.2f} ms"
            f" ({1.0 / shortest:.0f} Hz) at this bit rate, or a faster bus"
        )
    return cycle_bits, load


def check_traffic(
    n_joints: int,
    *,
    dt: float,
    bitrate: int | None,
    heartbeat_s: float = 0.05,
    valve_eds: str | Path | None = None,
    encoder_eds: str | Path | None = None,
    pump_eds: str | Path | None = None,
) -> float | None:
    """The share of the bit rate a loop of an arm of n_joints at the period dt needs (None
    without a bit rate), from the EDS files alone, without a bus: InputError when it does
    not fit, as CanopenMachine refuses it (for a command to say so before it starts)."""
    files = _eds_files(valve_eds, encoder_eds, pump_eds)
    return _traffic(_dictionaries(n_joints, *files), dt, heartbeat_s, _bitrate(bitrate))[1]


def _bitrate(value: object) -> int | None:
    if value is None:
        return None
    low, high = BITRATE_RANGE_BPS
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise InputError(
            f"bitrate: {value!r} is not valid; expected None or {low} to {high} bit/s (classic CAN)"
        )
    return value


class _Counter(can.Listener):
    def __init__(self) -> None:
        self.received = 0
        self.error_frames = 0

    def on_message_received(self, msg: can.Message) -> None:
        self.received += 1
        if msg.is_error_frame:
            self.error_frames += 1


class CanopenMachine:
    """The arm's CiA 408 valves and CiA 406 encoders over CAN (see the module docstring).

    hydraulics, q0 (n,), dt [s], substeps, seed: as `SimulatedMachine`; they drive the
    simulated nodes (`simulate`, by default on the `virtual` interface only). interface,
    channel: python-can's names (a fresh virtual channel by default). can_log: a file that
    records every frame, its format by its extension (.asc, .blf, .log, .csv, .trc).
    heartbeat_s: the nodes' producer time; heartbeat_timeout_s: the consumer's (default 3x);
    rpdo_deadline_s: the valves' RPDO deadline (default 10 periods, at least 50 ms);
    pdo_timeout_s: how long read() waits for the TPDOs of the last SYNC (default dt); a
    joint whose TPDO is missing reads NaN, and pdo_misses_allowed + 1 misses in a row of a
    node are a fault (default: the third).
    nodes_priority: SCHED_FIFO priority of the simulated nodes' thread, and one less for the
    bus recorder's (None: the default scheduling).
    nodes: where the simulated nodes run on the virtual interface: "process" (default: a
    process of their own on a pipe bus, the bus log written there; nodes_process) or
    "thread" (this process, a virtual channel; the fault campaign reaches into them).
    bitrate: the bus's bit rate [bit/s], handed to the interface (socketcan's is set with
    `ip link`); the traffic of a SYNC cycle at the period dt (SYNC, RPDOs, TPDOs, at their
    longest with stuff bits) and the heartbeats must fit in it, or InputError before the bus
    is opened. None: not checked (the virtual bus has no bit rate)."""

    name = "canopen"

    def __init__(
        self,
        hydraulics: HydraulicParams,
        q0: Any,
        *,
        dt: float,
        substeps: int = 4,
        seed: int = 0,
        interface: str = "virtual",
        channel: str | None = None,
        simulate: bool | None = None,
        can_log: str | Path | None = None,
        valve_eds: str | Path | None = None,
        encoder_eds: str | Path | None = None,
        pump_eds: str | Path | None = None,
        node_faults: NodeFaults | None = None,
        heartbeat_s: float = 0.05,
        heartbeat_timeout_s: float | None = None,
        rpdo_deadline_s: float | None = None,
        pdo_timeout_s: float | None = None,
        pdo_misses_allowed: int = 2,
        sdo_timeout_s: float = 0.5,
        startup_timeout_s: float = 1.0,
        nodes_priority: int | None = None,
        nodes: str = "process",
        bitrate: int | None = None,
    ) -> None:
        self.n = hydraulics.n_joints
        self.hydraulics = hydraulics
        q_start = _validate.vector("q0", q0, self.n)
        if not (math.isfinite(dt) and 0.0 < dt <= 0.1):
            raise InputError(f"dt: {dt!r} is not valid; expected a period in (0, 0.1] s")
        if not isinstance(interface, str) or interface not in can.interfaces.VALID_INTERFACES:
            open_bus(interface, "")  # raises InputError listing the valid interfaces
        for label, value, low, high in (
            ("heartbeat_s", heartbeat_s, 0.001, 65.0),
            ("sdo_timeout_s", sdo_timeout_s, 0.001, 10.0),
            ("startup_timeout_s", startup_timeout_s, 0.001, 60.0),
        ):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and low <= value <= high):
                raise InputError(f"{label}: {value!r} is not valid; expected {low} to {high} s")
        self.dt = float(dt)
        self.heartbeat_s = float(heartbeat_s)
        self.heartbeat_timeout_s = float(heartbeat_timeout_s or 3.0 * heartbeat_s)
        self.rpdo_deadline_s = float(rpdo_deadline_s or max(10 * self.dt, 0.05))
        self.pdo_timeout_s = float(pdo_timeout_s if pdo_timeout_s is not None else self.dt)
        if (
            isinstance(pdo_misses_allowed, bool)
            or not isinstance(pdo_misses_allowed, int)
            or pdo_misses_allowed < 0
        ):
            raise InputError(
                f"pdo_misses_allowed: {pdo_misses_allowed!r} is not valid; expected an integer >= 0"
            )
        self.pdo_misses_allowed = pdo_misses_allowed
        if not 0.001 <= self.rpdo_deadline_s <= 65.0:
            raise InputError(f"rpdo_deadline_s: {rpdo_deadline_s!r} is not valid; expected 0.001 to 65 s")
        if channel is None:
            channel = f"sprayarm-{next(_channels)}" if interface == "virtual" else None
        if channel is None:
            raise InputError(f"can_channel: none given; the {interface!r} interface needs one (e.g. 'can0')")
        self.interface = interface
        self.channel = str(channel)
        log_path = Path(can_log) if can_log is not None else None
        if log_path is not None and log_path.suffix.lower() not in LOG_SUFFIXES:
            valid = ", ".join(LOG_SUFFIXES)
            raise InputError(f"can_log: {str(log_path)!r}: the extension is not valid; valid: {valid}")
        simulate = interface == "virtual" if simulate is None else simulate
        if nodes not in NODES_PLACES:
            raise InputError(f"nodes: {nodes!r} is not valid; valid: {', '.join(NODES_PLACES)}")
        in_process = simulate and nodes == "process" and interface == "virtual"
        valve_file, encoder_file, pump_file = _eds_files(valve_eds, encoder_eds, pump_eds)
        names = list(hydraulics.joint_names)
        dictionaries = _dictionaries(self.n, valve_file, encoder_file, pump_file)
        self.bitrate_bps = _bitrate(bitrate)
        self.cycle_bits, self.bus_load = _traffic(dictionaries, self.dt, self.heartbeat_s, self.bitrate_bps)

        self.closed = False
        self.faults: list[BusFault] = []
        self.fault: str | None = None
        self._lock = threading.Condition(threading.RLock())
        self._clock0 = time.monotonic()
        self._sync = 0  # SYNCs sent
        self._sent = 0
        self._rpdos = 0
        self._tpdos = 0
        self._heartbeats = 0
        self._emergencies = 0
        self._sdo_timeouts = 0
        self._pdo_timeouts = 0
        self._send_errors = 0
        self._reset_pending = False
        self._reset_sync = 0  # valve states reported before this SYNC predate the last reset
        self._monitor_start_s = 0.0
        self._operational = False
        self._polling = False  # read() takes the frames from the bus itself (after start-up)
        self._bus_gone = False  # the bus can no longer be read (the nodes' process ended)
        self._answered = 0  # nodes whose TPDO answered the last SYNC
        self._awaited = 0  # the nodes whose TPDO read() waits for (set with the nodes)
        self._counter = _Counter()
        self._q = np.full(self.n, np.nan)
        self._nominal_pa = float(hydraulics.pump.pressure_pa)
        self.pump = PlantOutcome(math.nan, math.nan)  # the pump's figures of the last SYNC (NaN: none)
        self._freeze_at_first_write = bool(simulate)
        self.emergencies: list[profiles.Emergency] = []
        self.nodes_sim: SimulatedNodes | NodesProcess | None = None
        self.recorder: BusRecorder | None = None
        self.network = _Network()
        self.network.NOTIFIER_SHUTDOWN_TIMEOUT = 1.0
        self.network.NOTIFIER_CYCLE = 0.02  # the start-up notifier stops within this
        self.network.listeners.append(self._counter)  # type: ignore[arg-type]  # any can.Listener
        try:
            if in_process:  # the nodes (and the bus log) in their own process, on a pipe bus
                self.nodes_sim = NodesProcess(
                    hydraulics, q_start, dt=self.dt, substeps=substeps, seed=seed, valve_eds=valve_file,
                    encoder_eds=encoder_file, pump_eds=pump_file, faults=node_faults,
                    realtime_priority=nodes_priority, can_log=log_path,
                )  # fmt: skip
                self.channel = self.nodes_sim.bus.channel_info
                self.network.bus = self.nodes_sim.bus
            else:
                if log_path is not None:
                    self._open_log(log_path, None if nodes_priority is None else max(nodes_priority - 1, 1))
                bus_options = (
                    {}
                    if self.bitrate_bps is None or interface == "virtual"
                    else {"bitrate": self.bitrate_bps}
                )
                self.network.bus = open_bus(interface, self.channel, **bus_options)
            self.network.connect()
            self.nodes: list[_Node] = []
            for dictionary, file, node_id, kind, joint in dictionaries:
                remote = self.network.add_node(node_id, dictionary)
                remote.sdo.RESPONSE_TIMEOUT = float(sdo_timeout_s)
                remote.sdo.MAX_RETRIES = 1  # one attempt (0 would retry for ever)
                tx = pdo_layout(dictionary, "tx", 1, file=file)
                rx = pdo_layout(dictionary, "rx", 1, file=file) if kind == "valve" else None
                if kind == "valve":
                    expected = profiles.VALVE_DEVICE_TYPE
                elif kind == "encoder":
                    expected = encoder_device_type(bool(hydraulics.prismatic[joint]))
                else:
                    expected = profiles.PUMP_DEVICE_TYPE
                label = f"{kind} {names[joint]}" if joint >= 0 else "pump controller"
                node = _Node(node_id, label, kind, joint, remote, tx, rx, expected)
                if kind == "encoder":
                    node.at_value = tx.objects.index((0x6004, 0))
                    node.at_flags = tx.objects.index((0x6503, 0)) if (0x6503, 0) in tx.objects else -1
                elif kind == "pump":
                    node.at_value = tx.objects.index((0x6130, 1))
                    node.at_flags = tx.objects.index((0x6130, 2))
                else:
                    node.at_value = tx.objects.index((0x6041, 0))
                self.nodes.append(node)
                self.network.subscribe(0x700 + node_id, self._heartbeat_handler(node))
                self.network.subscribe(0x080 + node_id, self._emcy_handler(node))
                self.network.subscribe(tx.cob_id, self._tpdo_handler(node))
            self.valves = [node for node in self.nodes if node.kind == "valve"]
            self.encoders = [node for node in self.nodes if node.kind == "encoder"]
            self.pump_node = next(node for node in self.nodes if node.kind == "pump")
            # the SYNC's answers read() waits for: the encoders' and valves'; the pump
            # controller's is taken when it is there (its figures may be a SYNC older)
            self._awaited = len(self.nodes) - 1
            self._rx_layouts = [node.rx for node in self.valves if node.rx is not None]
            self._rx_structs = [struct.Struct(rx.fmt) for rx in self._rx_layouts]
            self._rx_at = [
                (rx.objects.index((0x6040, 0)), rx.objects.index((0x6300, 1))) for rx in self._rx_layouts
            ]
            self._steps = np.asarray(hydraulics.encoder_step, dtype=np.float64)
            if simulate and not in_process:
                self.nodes_sim = SimulatedNodes(
                    hydraulics, q_start, dt=self.dt, substeps=substeps, seed=seed, interface=interface,
                    channel=self.channel, valve_eds=valve_file, encoder_eds=encoder_file, pump_eds=pump_file,
                    faults=node_faults,
                    realtime_priority=nodes_priority,
                )  # fmt: skip
            if self.nodes_sim is not None:
                self.nodes_sim.start()
            self._start_up(float(startup_timeout_s))
        except BaseException:
            self._close()
            raise

    # -- start-up -------------------------------------------------------------------------

    def _open_log(self, path: Path, priority: int | None) -> None:
        # a passive handle on the same channel sees every frame of every node and of the master
        self.recorder = BusRecorder(path, self.interface, self.channel, priority=priority)

    def _sdo(self, node: _Node, index: int, subindex: int, name: str) -> int:
        try:
            raw = node.remote.sdo.upload(index, subindex)
        except SdoCommunicationError as err:
            self._sdo_timeouts += 1
            raise InputError(
                f"node 0x{node.node_id:02X} ({node.label}) does not answer: SDO upload of object "
                f"0x{index:04X} sub {subindex} ({name}) failed: {err}"
            ) from err
        except SdoAbortedError as err:
            raise InputError(
                f"node 0x{node.node_id:02X} ({node.label}) refused SDO upload of object "
                f"0x{index:04X} sub {subindex} ({name}): {err}"
            ) from err
        return int.from_bytes(raw[:4].ljust(4, b"\x00"), "little")

    def _sdo_write(self, node: _Node, index: int, subindex: int, value: int, size: int, name: str) -> None:
        try:
            node.remote.sdo.download(index, subindex, value.to_bytes(size, "little"))
        except SdoCommunicationError as err:
            self._sdo_timeouts += 1
            raise InputError(
                f"node 0x{node.node_id:02X} ({node.label}) does not answer: SDO download of object "
                f"0x{index:04X} sub {subindex} ({name}) failed: {err}"
            ) from err
        except SdoAbortedError as err:
            raise InputError(
                f"node 0x{node.node_id:02X} ({node.label}) refused object 0x{index:04X} sub {subindex} "
                f"({name}) = {value}: {err}"
            ) from err

    def _start_up(self, timeout_s: float) -> None:
        self._nmt(0x80)  # all nodes PRE-OPERATIONAL
        for node in self.nodes:
            found = self._sdo(node, 0x1000, 0, "device type")
            if found != node.device_type:
                raise InputError(
                    f"node 0x{node.node_id:02X} ({node.label}): object 0x1000 (device type) is "
                    f"0x{found:08X}; expected 0x{node.device_type:08X}"
                )
            if node.kind == "encoder":
                self._check_resolution(node)
            elif node.kind == "valve":
                deadline_ms = max(1, round(self.rpdo_deadline_s * 1000))
                self._sdo_write(node, 0x1400, 5, deadline_ms, 2, "RPDO1 deadline")
            self._sdo_write(node, 0x1017, 0, max(1, round(self.heartbeat_s * 1000)), 2, "heartbeat time")
        with self._lock:
            self._monitor_start_s = time.monotonic()
        self._lock.acquire()
        try:
            end = time.monotonic() + max(timeout_s, 2.0 * self.heartbeat_s + 0.05)
            while any(node.heartbeat_s is None for node in self.nodes) and time.monotonic() < end:
                self._lock.wait(timeout=max(end - time.monotonic(), 0.0))
            silent = [node for node in self.nodes if node.heartbeat_s is None]
        finally:
            self._lock.release()
        if silent:
            node = silent[0]
            raise InputError(
                f"node 0x{node.node_id:02X} ({node.label}) never sent its first heartbeat "
                f"(object 0x1017, producer time {self.heartbeat_s * 1000:.0f} ms)"
            )
        self._nmt(0x01)  # all nodes OPERATIONAL; the valves stay in INIT (centred) until the first write
        with self._lock:
            self._operational = True
        self._send_sync()
        self._stop_notifier()
        self._await(self._sync, timeout_s)
        end = time.monotonic() + timeout_s
        while self.pump_node.sync != self._sync and time.monotonic() < end:  # not awaited by _await
            time.sleep(0.001)
            self._await(self._sync, 0.0)
        with self._lock:
            missing = [node for node in self.nodes if node.sync != self._sync]
        if missing:
            node = missing[0]
            what = {
                "encoder": "position (object 0x6004)", "valve": "status word (object 0x6041)",
                "pump": "pressure and flow (object 0x6130)",
            }[node.kind]  # fmt: skip
            raise InputError(
                f"node 0x{node.node_id:02X} ({node.label}) sent no TPDO1 with its {what} at start-up "
                f"within {timeout_s} s"
            )

    def _stop_notifier(self) -> None:
        """From now on the frames are taken from the bus by read() in the loop's thread."""
        notifier = self.network.notifier
        if notifier is not None:
            notifier.stop(timeout=1.0)
            self.network.notifier = None
        with self._lock:
            self._polling = True

    def _check_resolution(self, node: _Node) -> None:
        step = float(self._steps[node.joint])
        if bool(self.hydraulics.prismatic[node.joint]):
            found_nm = self._sdo(node, 0x6005, 1, "linear measuring step")
            expected_nm = round(step * 1e9)
            ok = found_nm == expected_nm
            detail = f"object 0x6005 sub 1 (measuring step) is {found_nm} nm; expected {expected_nm} nm"
        else:
            found = self._sdo(node, 0x6001, 0, "measuring units per revolution")
            expected = round(2.0 * math.pi / step)
            ok = found == expected
            detail = f"object 0x6001 (measuring units per revolution) is {found}; expected {expected}"
        if not ok:
            raise InputError(f"node 0x{node.node_id:02X} ({node.label}): {detail} (the joint's encoder_step)")

    def _nmt(self, command: int) -> None:
        self._send(0x000, bytes([command, 0]))

    # -- the bus --------------------------------------------------------------------------

    def _send(self, cob_id: int, data: bytes) -> bool:
        try:
            self.network.send_message(cob_id, data)
        except (can.CanError, RuntimeError) as err:
            self._send_errors += 1
            self._record(0, "bus", "bus_error", f"sending 0x{cob_id:03X} failed: {err}")
            return False
        return True

    def _rpdo_messages(self, command: FloatArray, control_word: int) -> list[can.Message]:
        """The valves' RPDOs: `control_word` and the spool set-points `command` (n,) in [-1, 1]."""
        full = profiles.SPOOL_FULL_SCALE
        messages = []
        layouts = zip(self._rx_layouts, self._rx_structs, self._rx_at, command.tolist(), strict=True)
        for rx, packer, (at_control, at_setpoint), value in layouts:
            fields = [0] * len(rx.objects)
            fields[at_control] = control_word
            fields[at_setpoint] = max(-full, min(full, round(value * full)))
            messages.append(standard_frame(rx.cob_id, packer.pack(*fields)))
        return messages

    def _send_cycle(self, command: FloatArray, control_word: int) -> None:
        """The valves' RPDOs, then the SYNC at which they take effect. On a bus that sends
        frames together (pipe_bus.PipeBus.send_many: the nodes in their own process) all of
        them go in one batch, else frame by frame."""
        bus = self.network.bus
        if bus is None:  # disconnected: the SYNC's send records the bus error
            self._send_sync()
            return
        rpdos = self._rpdo_messages(command, control_word)
        send_many = getattr(bus, "send_many", None)
        if send_many is None:
            for message in rpdos:
                try:
                    bus.send(message)
                except can.CanError as err:
                    self._send_errors += 1
                    detail = f"sending RPDO 0x{message.arbitration_id:03X} failed: {err}"
                    self._record(0, "bus", "bus_error", detail)
                    continue
                self._sent += 1
                self._rpdos += 1
            self._send_sync()
            return
        self._next_sync()
        try:
            send_many([*rpdos, standard_frame(0x080, b"")])
        except can.CanError as err:
            self._send_errors += 1
            self._record(0, "bus", "bus_error", f"sending the RPDOs and the SYNC failed: {err}")
            return
        self._sent += len(rpdos) + 1
        self._rpdos += len(rpdos)

    def _send_sync(self) -> None:
        """The next SYNC alone."""
        self._next_sync()
        self._send(0x080, b"")

    def _next_sync(self) -> None:
        """Count the next SYNC. A TPDO counts as the answer to the last SYNC sent before it
        was taken from the bus, so the frames received so far are taken first."""
        with self._lock:
            if self._polling:
                self._await(self._sync, 0.0)
            self._sync += 1
            self._answered = 0

    def _complete(self, sync: int) -> bool:
        return sync == self._sync and self._answered == self._awaited

    def _heartbeat_handler(self, node: _Node) -> Any:
        def on_heartbeat(can_id: int, data: bytearray, timestamp: float) -> None:
            state = data[0] & 0x7F if data else None
            with self._lock:
                self._heartbeats += 1
                if state == 0:  # a boot-up message: the node starts, it is not a heartbeat
                    node.booted = True
                    if self._operational:
                        self._record(node.node_id, node.label, "nmt_state", "the node booted again")
                    return
                node.heartbeat_s = time.monotonic()
                if self._operational and state != NMT_OPERATIONAL and node.heartbeat_state == NMT_OPERATIONAL:
                    detail = f"the node left OPERATIONAL (state {state})"
                    self._record(node.node_id, node.label, "nmt_state", detail)
                node.heartbeat_state = state
                self._lock.notify_all()

        return on_heartbeat

    def _emcy_handler(self, node: _Node) -> Any:
        def on_emcy(can_id: int, data: bytearray, timestamp: float) -> None:
            if len(data) < 3:
                return
            code, register = struct.unpack_from("<HB", data)
            emergency = profiles.decode_emergency(node.node_id, code, register, bytes(data[3:8]))
            with self._lock:
                self._emergencies += 1
                self.emergencies.append(emergency)
                if not emergency.is_reset:
                    detail = f"EMCY 0x{code:04X} ({emergency.name}), register 0x{register:02X}"
                    self._record(node.node_id, node.label, "emcy", detail)

        return on_emcy

    def _tpdo_handler(self, node: _Node) -> Any:
        unpacker = struct.Struct(node.tx.fmt)
        waited = 0 if node.kind == "pump" else 1

        def on_tpdo(can_id: int, data: bytearray, timestamp: float) -> None:
            if len(data) != unpacker.size:
                return
            values = unpacker.unpack(bytes(data))
            with self._lock:
                node.values = values
                if node.sync != self._sync:
                    node.sync = self._sync
                    self._answered += waited
                self._tpdos += 1
                if self._answered == self._awaited:
                    self._lock.notify_all()

        return on_tpdo

    def _record(self, node_id: int, label: str, kind: str, detail: str) -> None:
        fault = BusFault(time.monotonic() - self._clock0, node_id, label, kind, detail)
        self.faults.append(fault)
        if self.fault is None:
            self.fault = kind

    # -- the machine interface ------------------------------------------------------------

    def read(self) -> FloatArray:
        """The encoders' positions (n,) [rad, m] from the TPDOs of the last SYNC (a copy);
        a joint whose TPDO has not arrived within pdo_timeout_s reads NaN. Checks the
        heartbeats and the nodes' reports and records any fault."""
        with self._lock:
            if not self.closed:
                self._await(self._sync, self.pdo_timeout_s)
            q = self._q
            for node in self.encoders:
                values = node.values
                if node.sync == self._sync and values is not None:
                    q[node.joint] = values[node.at_value] * self._steps[node.joint]
                    alarms = int(values[node.at_flags]) if node.at_flags >= 0 else 0
                    if alarms and not node.alarmed:
                        node.alarmed = True
                        detail = f"alarms 0x6503 = 0x{alarms:04X}"
                        self._record(node.node_id, node.label, "encoder_alarm", detail)
                else:
                    q[node.joint] = np.nan
            pump = self.pump_node
            if pump.sync >= self._sync - 1 and pump.values is not None:  # this SYNC's or the one before
                pressure, flow = float(pump.values[pump.at_value]), float(pump.values[pump.at_flags])
                self.pump = self._pump_figures(pressure, flow)
            else:
                self.pump = PlantOutcome(math.nan, math.nan)
            for node in self.valves:
                if node.sync == self._sync and node.values is not None and self._sync >= self._reset_sync:
                    state = _valve_state(int(node.values[node.at_value]))
                    if state is not None and state.is_fault and not node.alarmed:
                        node.alarmed = True
                        self._record(node.node_id, node.label, "valve_fault", f"state {state.name}")
            for node in self.nodes:
                late = 1 if node.kind == "pump" else 0  # the pump controller's answer may come after read()
                if node.sync >= self._sync - late or self.closed:
                    node.missed = 0
                    continue
                self._pdo_timeouts += 1
                node.missed += 1
                if node.missed == self.pdo_misses_allowed + 1:
                    detail = f"no TPDO1 for {node.missed} SYNCs in a row (up to SYNC {self._sync})"
                    self._record(node.node_id, node.label, "pdo_timeout", detail)
            self._check_heartbeats(time.monotonic())
            return q.copy()

    def _pump_figures(self, pressure_bar: float, flow_lpm: float) -> PlantOutcome:
        """The pump controller's pressure [bar] and flow [L/min] as the plant reports its
        pump: the supply factor the pressure reveals (profiles.supply_from_pressure) and the
        demand it was the share of (the flow delivered / the factor)."""
        if not (math.isfinite(pressure_bar) and math.isfinite(flow_lpm)):
            return PlantOutcome(math.nan, math.nan)
        supply = profiles.supply_from_pressure(self._nominal_pa, pressure_bar)
        flow_m3s = max(flow_lpm, 0.0) / M3S_TO_LPM
        if supply <= 0.0:  # no pressure at all: whatever was asked, nothing is delivered
            return PlantOutcome(max(flow_m3s, 1e-12), 0.0)
        return PlantOutcome(flow_m3s / supply, supply)

    def _check_heartbeats(self, now: float) -> None:
        for node in self.nodes:
            last = node.heartbeat_s
            if last is None and now - self._monitor_start_s > self.heartbeat_timeout_s:
                node.heartbeat_s = math.inf  # reported once
                self._record(node.node_id, node.label, "heartbeat_never", "no heartbeat since start-up")
            elif last is not None and math.isfinite(last) and now - last > self.heartbeat_timeout_s:
                node.heartbeat_s = -math.inf  # reported once; a new heartbeat re-arms the consumer
                self._record(
                    node.node_id, node.label, "heartbeat_lost",
                    f"no heartbeat for {(now - last) * 1000:.0f} ms (consumer time "
                    f"{self.heartbeat_timeout_s * 1000:.0f} ms)",
                )  # fmt: skip

    def write(self, command: Any) -> PlantOutcome:
        """Put the valve commands (n,) in [-1, 1] into the valves' RPDOs and send the SYNC.
        After a fault, or after shutdown, every valve is commanded HOLD (centred). Returns
        the pump's figures as its controller reported them in its newest TPDO at the last
        read (`pump`: one or two periods before these commands; NaN when missing)."""
        checked = _validate.vector("command", command, self.n)
        if (np.abs(checked) > 1.0).any():
            raise InputError(f"command: {checked.tolist()} is not valid; expected values in [-1, 1]")
        if self.closed:
            return PlantOutcome(math.nan, math.nan)
        if self._freeze_at_first_write:  # the controller is built: its objects too (SimulatedNodes.start)
            self._freeze_at_first_write = False
            gc.freeze()
        with self._lock:
            holding = self.fault is not None
            reset = self._reset_pending
            self._reset_pending = False
        if reset:
            self._send_cycle(np.zeros(self.n), profiles.CONTROL_HOLD | profiles.CW_RESET_FAULT)
        elif holding:
            self._send_cycle(np.zeros(self.n), profiles.CONTROL_HOLD)
        else:
            self._send_cycle(checked, profiles.CONTROL_ACTIVE)
        return self.pump

    def reset_faults(self) -> bool:
        """An operator's fault reset: clears the latched fault when no cause is left (every
        heartbeat fresh) and sends the valves a rising edge of the reset bit with the next
        write (they stay in HOLD until commanded ACTIVE again). Returns whether it cleared."""
        with self._lock:
            now = time.monotonic()
            causes = [
                node for node in self.nodes
                if node.heartbeat_s is None or not math.isfinite(node.heartbeat_s)
                or now - node.heartbeat_s > self.heartbeat_timeout_s
            ]  # fmt: skip
            if causes:
                return False
            for node in self.nodes:
                node.alarmed = False
            self.fault = None
            self._reset_pending = True
            self._reset_sync = self._sync + 1  # the SYNC after the reset's RPDOs: the first answer to it
            return True

    def figures(self) -> BusFigures:
        """The counts since start."""
        with self._lock:
            return BusFigures(
                frames_sent=self._sent + self.network.sent,
                frames_received=self._counter.received,
                syncs=self._sync,
                rpdos_sent=self._rpdos,
                tpdos_received=self._tpdos,
                heartbeats_received=self._heartbeats,
                emergencies=self._emergencies,
                sdo_timeouts=self._sdo_timeouts,
                pdo_timeouts=self._pdo_timeouts,
                bus_errors=self._send_errors + self._counter.error_frames,
                faults=len(self.faults),
                cycle_bits=self.cycle_bits,
                bitrate_bps=self.bitrate_bps,
                bus_load=self.bus_load,
            )

    def valve_states(self) -> Sequence[ValveState | None]:
        """The valves' DSM states as their last TPDO reported them (None before any)."""
        with self._lock:
            states: list[ValveState | None] = []
            for node in self.valves:
                if node.values is None:
                    states.append(None)
                    continue
                states.append(_valve_state(int(node.values[node.at_value])))
            return states

    def shutdown(self) -> None:
        """Command every valve HOLD, then DISABLED (spools centred), NMT PRE-OPERATIONAL,
        stop the simulated nodes and close the bus and the log (idempotent)."""
        if self.closed:
            return
        self.closed = True
        try:
            if self.network.bus is not None:
                self._send_cycle(np.zeros(self.n), profiles.CONTROL_HOLD)
                self._send_cycle(np.zeros(self.n), profiles.CONTROL_DISABLED)
                self._await(self._sync, 0.1)
                self._nmt(0x80)
        finally:
            self._close()

    def _await(self, sync: int, timeout_s: float) -> None:
        """Take the frames received and wait up to timeout_s for every TPDO of SYNC `sync`:
        after start-up from the bus's queue in the calling thread (no thread hand-over),
        before it from canopen's notifier."""
        end = time.monotonic() + timeout_s
        with self._lock:
            bus = self.network.bus
            if not self._polling or bus is None:
                while not self._complete(sync) and time.monotonic() < end:
                    self._lock.wait(timeout=max(end - time.monotonic(), 0.0))
                return
            notify = self.network.notify
            while not self._bus_gone:
                try:
                    message = bus.recv(timeout=0.0)
                    if message is None:
                        remaining = end - time.monotonic()
                        if self._complete(sync) or remaining <= 0.0:
                            return
                        message = bus.recv(timeout=remaining)
                        if message is None:
                            return
                except can.CanError as err:  # the nodes' process ended: its end of the pipe closed
                    self._bus_lost(err)
                    return
                self._counter.received += 1
                if message.is_error_frame:
                    self._counter.error_frames += 1
                    continue
                notify(message.arbitration_id, message.data, message.timestamp)

    def _bus_lost(self, err: can.CanError) -> None:
        """A bus that can no longer be read: one bus error, then no more reads (the
        heartbeats and TPDOs missing from then on are the faults they are)."""
        self._send_errors += 1
        self._record(0, "bus", "bus_error", f"receiving failed: {err}")
        self._bus_gone = True

    def _close(self) -> None:
        self.closed = True
        with contextlib.suppress(can.CanError, RuntimeError):
            self.network.disconnect()
        if self.nodes_sim is not None:
            self.nodes_sim.stop()
        if self.recorder is not None:
            self.recorder.stop()

    def __enter__(self) -> CanopenMachine:
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown()


def _valve_state(status_word: int) -> ValveState | None:
    try:
        return ValveState(status_word & 0x0F)
    except ValueError:
        return None
