"""The station's controller in a process of its own: the live controller paced at its
period with the protocol writer beside it, as in a headless session, so that the page's
threads (viser's event loop, the publisher, the callbacks) never hold the interpreter
lock a tick waits for.

    parent (station.server)                      child (run_engine)
    commands  --- pipe: (id, kind, ...) --->     executed between two ticks, replies back
    jog       --- shared: seqlock, axes (6), the time of the last hold message
    frame     <-- shared: seqlock, the newest tick's telemetry and control unit
    events    <-- pipe: ("event", t, kind, who, detail); the child writes the protocol
    scans     <-- pipe: ("scan", points (M, 3), model vertices (V, 3), faces (F, 3))
    layer     <-- pipe: ("layer", sprayed wall triangles (S,), their thickness (S,) [m],
                  the target [m]), every LAYER_EVERY ticks while it grows

Every event of the controller (buttons, mode changes, parameter changes, faults, scans,
spray passes) and every input sample go to the protocol through a listener of the
controller, as in a headless session, so a station's session replays too.

The child judges the page's jog by the time of its last hold message (CLOCK_MONOTONIC,
one clock for both processes): older than jog.RELEASE_S is released, so a parent that
hangs stops the arm too; without samples the controller's watchdog stops it anyway. A
closed pipe (the parent gone) ends the child's session.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm._warmup import progress as compile_progress
from sprayarm.control import Lamp, Mode, UnitState
from sprayarm.machine import MachineSettings, open_machine
from sprayarm.runtime.controller import ControllerEvent, LiveController, Telemetry
from sprayarm.runtime.measuring import Site
from sprayarm.runtime.pacing import LOOP_CPU_LATENCY_US, Pacer
from sprayarm.runtime.protocol import ProtocolWriter, SessionFigures, SessionInfo
from sprayarm.runtime.session import REALTIME_PRIORITY, SWITCH_INTERVAL_S, recorder, telemetry_row
from sprayarm.station import jog
from sprayarm.station.adapter import ControllerLink, UnitView
from sprayarm.station.scene import model_mesh

FloatArray = NDArray[np.float64]
TELEMETRY_EVERY = 10  # telemetry rows to the protocol: one every this many ticks
SAMPLE_EVERY = 10  # while a jog button is held, a fresh sample every this many ticks
SCAN_POINTS_EVERY = 2  # every this many measured points of a scan go to the scene
LAYER_EVERY = 500  # the sprayed layer to the scene at most every this many ticks
COMPILES_EVERY_S = 0.5  # the compiles reported this often while the controller is built
HELPERS_PRIORITY = REALTIME_PRIORITY - 1  # SCHED_FIFO of the process's other threads (lift_helpers)
LIFT_EVERY = 1000  # new threads of the process are looked for every this many ticks
MODEL_INWARD_M = 0.045  # the wall model is drawn this far in front of the rock it fits [m]
# (in front of the page's coarser wall, scene.WALL_SHOWN_SPACING_M, behind the layer)
MODES = (*(mode.value for mode in Mode), "programmed")
STATES = tuple(state.value for state in UnitState)
LAMPS = tuple(lamp.value for lamp in Lamp)
JOG_SLOTS = 9  # seq, last hold [monotonic s], axes (6), spare


class FrameLayout:
    """Offsets of the shared frame for n joints: seq, k, t, lateness, pump demand,
    tracking error, angle error, limited_by, mode, state, lamps (bits), motion allowed,
    pump, measuring, e-stop, fault (1 with one), q, q_set, valve command, flows (n each),
    x, x_ref (5 each), jog (6)."""

    SCALARS = 16

    def __init__(self, n: int) -> None:
        self.n = n
        base = self.SCALARS
        self.q = slice(base, base + n)
        self.q_set = slice(base + n, base + 2 * n)
        self.valve = slice(base + 2 * n, base + 3 * n)
        self.flows = slice(base + 3 * n, base + 4 * n)
        self.x = slice(base + 4 * n, base + 4 * n + 5)
        self.x_ref = slice(base + 4 * n + 5, base + 4 * n + 10)
        self.jog = slice(base + 4 * n + 10, base + 4 * n + 16)
        self.size = base + 4 * n + 16

    def write(
        self,
        buffer: FloatArray,
        k: int,
        telemetry: Telemetry,
        unit: UnitView,
        lateness: float,
        axes: FloatArray,
    ) -> None:
        """The tick into the buffer under its seqlock (odd while writing)."""
        mode = MODES.index(unit.mode) if unit.mode in MODES else 0
        state = STATES.index(unit.state) if unit.state in STATES else 0
        lamps = sum(1 << LAMPS.index(lamp) for lamp in unit.lamps if lamp in LAMPS)
        flags = (
            unit.motion_allowed,
            unit.pump_on,
            unit.measuring,
            unit.estop_latched,
            unit.fault is not None,
        )
        buffer[0] += 1.0
        buffer[1:11] = (
            k, telemetry.t_s, lateness, telemetry.pump_demand_m3s, telemetry.tracking_error_m,
            telemetry.angle_error_rad, telemetry.limited_by, mode, state, lamps,
        )  # fmt: skip
        buffer[11:16] = flags
        buffer[self.q], buffer[self.q_set] = telemetry.q, telemetry.q_set
        buffer[self.valve], buffer[self.flows] = telemetry.valve_command, telemetry.flows_m3s
        buffer[self.x], buffer[self.x_ref], buffer[self.jog] = telemetry.x, telemetry.x_ref, axes
        buffer[0] += 1.0

    def read(self, buffer: FloatArray) -> FloatArray | None:
        """A consistent copy of the buffer, or None before the first tick."""
        for _ in range(1000):
            seq = buffer[0]
            copy = np.array(buffer)
            if seq == buffer[0] and int(seq) % 2 == 0:
                return copy if seq > 0 else None
        return None


def unit_of(copy: FloatArray, fault: str | None) -> UnitView:
    """The control unit of a frame copy (the fault's name comes by the pipe)."""
    bits = int(copy[10])
    return UnitView(
        mode=MODES[int(copy[8])], state=STATES[int(copy[9])],
        lamps=frozenset(lamp for i, lamp in enumerate(LAMPS) if bits >> i & 1),
        motion_allowed=bool(copy[11]), pump_on=bool(copy[12]), measuring=bool(copy[13]),
        estop_latched=bool(copy[14]), fault=fault if copy[15] else None,
    )  # fmt: skip


def telemetry_of(copy: FloatArray, layout: FrameLayout, mode: str, fault: str | None) -> Telemetry:
    """The telemetry of a frame copy."""
    return Telemetry(
        t_s=float(copy[2]), mode=mode, q=copy[layout.q].copy(), q_set=copy[layout.q_set].copy(),
        valve_command=copy[layout.valve].copy(), flows_m3s=copy[layout.flows].copy(),
        pump_demand_m3s=float(copy[4]), tracking_error_m=float(copy[5]), angle_error_rad=float(copy[6]),
        limited_by=int(copy[7]), fault=fault, x=copy[layout.x].copy(), x_ref=copy[layout.x_ref].copy(),
    )  # fmt: skip


def run_engine(
    conn: Connection, frame: Any, jog_state: Any, database: str, period_s: float, seed: int,
    device_name: str | None = None, device_options: dict[str, Any] | None = None,
    site_file: Path | None = None, machine: MachineSettings | None = None, can_log: Path | None = None,
) -> None:  # fmt: skip
    """The child's main: build the controller, tell the parent, pace the ticks until told
    to stop or the parent is gone, close the protocol, send the figures. Ctrl-C in the
    terminal reaches the whole process group: the parent decides, the engine ignores it.
    device_name: an input device (io.devices, opened here, where it is polled) whose
    newest sample is the operator's every tick, in place of the page's jog. site_file: a
    site file of host parameters; machine: the backend (None: sim, the plant in the tick),
    started here with its bus and closed at the end; can_log: a file of its bus traffic."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    device = None
    if device_name is not None:
        from sprayarm.errors import SprayarmError
        from sprayarm.io.devices import open_device

        try:
            device = open_device(device_name, **(device_options or {}))
        except SprayarmError as err:
            conn.send(("error", f"the input device: {err}"))
            return
    done = threading.Event()
    reporter = threading.Thread(
        target=_report_compiles, args=(conn, done), name="sprayarm-compiles", daemon=True
    )
    reporter.start()
    try:
        LiveController(period_s=period_s, seed=seed).tick()  # the compiled tick loaded first
        probe = LiveController(period_s=period_s, seed=seed)
        site = Site.check_tunnel(probe.robot, seed=seed)
        parameters = probe.parameters.with_site_file(site_file) if site_file is not None else probe.parameters
        chosen = machine if machine is not None else MachineSettings()
        backend = open_machine(
            chosen, probe.hydraulics, probe.q_start, dt=period_s, seed=seed, can_log=can_log,
            nodes_priority=HELPERS_PRIORITY,
        )  # fmt: skip
        try:
            controller = LiveController(
                robot=probe.robot,
                period_s=period_s,
                seed=seed,
                site=site,
                parameters=parameters,
                machine=backend,
            )
            controller.warm()
        except BaseException:
            if backend is not None:
                backend.shutdown()
            raise
    except Exception as err:
        done.set()
        reporter.join()
        conn.send(("error", f"the controller could not start: {err}"))
        return
    done.set()
    reporter.join()  # no compile message after "ready"
    try:
        _session(conn, controller, frame, jog_state, database, period_s, seed, device, chosen)
    finally:
        controller.shutdown()  # the valves closed, the bus and the scanner's thread stopped


def _session(
    conn: Connection, controller: LiveController, frame: Any, jog_state: Any, database: str,
    period_s: float, seed: int, device: Any, chosen: MachineSettings,
) -> None:  # fmt: skip
    """run_engine's session on its started controller."""
    robot = controller.robot
    link = ControllerLink(controller)
    pending: list[ControllerEvent] = []
    controller.add_listener(pending.append)  # taken after each call, in the order they came
    layout = FrameLayout(robot.n_joints)
    shared = np.frombuffer(frame, dtype=np.float64)
    jogs = np.frombuffer(jog_state, dtype=np.float64)
    info = SessionInfo(
        machine=chosen.backend, robot=robot.name, period_s=period_s, joint_names=robot.joint_names,
        joint_units=tuple("m" if p else "rad" for p in robot.prismatic), seed=seed,
        site=controller.site.name if controller.site is not None else "",
    )  # fmt: skip
    with ProtocolWriter(database, session=info) as writer:
        conn.send(("ready", link.parameters))
        pacer = Pacer(period_s, realtime_priority=REALTIME_PRIORITY, cpu_latency_us=LOOP_CPU_LATENCY_US)
        switch = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        try:
            _loop(conn, link, writer, pacer, layout, shared, jogs, pending, device)
        finally:
            sys.setswitchinterval(switch)
            if device is not None:
                device.close()
            figures = pacer.figures()
            writer.close(
                t_s=link.now_s,
                figures=SessionFigures(
                    ticks=figures.ticks, overruns=figures.overruns, jitter_p50_s=figures.jitter_p50_s,
                    jitter_p99_s=figures.jitter_p99_s, jitter_max_s=figures.jitter_max_s,
                ),
            )  # fmt: skip
            with contextlib.suppress(OSError):  # the parent may be gone
                conn.send(("figures", figures))


def lift_helpers(priority: int, lifted: set[int]) -> set[int]:
    """Run this process's Python threads other than the caller (the scanner's worker; the
    protocol writer is a process of its own) SCHED_FIFO at `priority`, below the tick's:
    the tick waits for the interpreter lock that one of them may hold, and a holder
    preempted by the browser's threads (software WebGL keeps both cores busy) would hold
    it for a scheduler slice, milliseconds. Lifted, it runs until it lets the lock go.
    Threads in `lifted` (native ids) are skipped, a refusal (no permission) leaves a thread
    as it was; the ids tried."""
    me = threading.get_native_id()
    for thread in threading.enumerate():
        native = thread.native_id
        if native is None or native == me or native in lifted:
            continue
        lifted.add(native)
        with contextlib.suppress(OSError, AttributeError):  # not Linux, no permission, thread ended
            os.sched_setscheduler(native, os.SCHED_FIFO, os.sched_param(priority))
    return lifted


def _report_compiles(conn: Connection, done: threading.Event) -> None:
    """While the controller is built: the kernels compiled so far and the one compiling
    now (sprayarm._warmup), every COMPILES_EVERY_S, for the page that waits."""
    while not done.wait(COMPILES_EVERY_S):
        progress = compile_progress()
        if progress.kernels or progress.current:
            conn.send(("compiling", progress.kernels, progress.seconds, progress.current))


def _loop(conn: Connection, link: ControllerLink, writer: ProtocolWriter, pacer: Pacer, layout: FrameLayout,
          shared: FloatArray, jogs: FloatArray, pending: list[ControllerEvent],
          device: Any) -> None:  # fmt: skip
    last_sent = np.zeros(6)  # the deflection the controller has
    page_axes = np.zeros(6)  # the deflection of the page's held buttons
    seen_seq = 0.0
    fault: str | None = None
    layer_blocks = 0  # the sprayed blocks of the layer last sent
    lifted: set[int] = set()
    threads = 0
    with pacer:
        realtime = pacer.stats.realtime_policy.startswith("SCHED_FIFO")
        while True:
            tick = pacer.wait()
            if tick.missed:
                link.controller.report_overrun(tick.missed)
            try:
                while conn.poll():
                    message = conn.recv()
                    if message[0] == "stop":
                        return
                    _execute(conn, link, writer, message)
                    _forward(conn, writer, link, pending)
            except (EOFError, OSError):
                return  # the parent is gone
            k = link.controller.k
            if realtime and k % LIFT_EVERY == 0 and threading.active_count() != threads:
                threads = threading.active_count()
                lifted = lift_helpers(HELPERS_PRIORITY, lifted)
            if device is not None:  # the device is the operator's input; the jog is off
                sample = device.poll()
                if sample is not None:
                    link.submit(sample.axes)
                    last_sent = np.asarray(sample.axes, dtype=np.float64)
            seq = jogs[0]
            changed = device is None and seq != seen_seq and int(seq) % 2 == 0
            if changed:  # the page's buttons changed: at once
                seen_seq, page_axes = seq, jogs[2:8].copy()
            if device is None and (changed or k % SAMPLE_EVERY == 0):
                fresh = time.monotonic() - jogs[1] <= jog.RELEASE_S  # else the page went silent
                wanted = page_axes if fresh else np.zeros(6)
                if not np.array_equal(wanted, last_sent):
                    if not np.any(last_sent) and np.any(wanted):
                        link.submit(np.zeros(6))  # the pad was at rest before this press
                    link.submit(wanted)
                    last_sent = wanted
                elif np.any(last_sent):
                    link.submit(last_sent)  # still held: a fresh sample for the watchdog
            telemetry = link.tick()
            unit = link.unit_view()
            if pending:
                _forward(conn, writer, link, pending)
            if unit.fault != fault:
                fault = unit.fault
                conn.send(("fault", fault))
            if k % TELEMETRY_EVERY == 0:
                writer.telemetry(telemetry_row(telemetry, tick.lateness_s))
            spray = link.controller.spray
            if k % LAYER_EVERY == 0 and spray is not None and spray.blocks != layer_blocks:
                layer_blocks = spray.blocks
                sprayed = np.flatnonzero(spray.thickness_m > 0.0)
                target = link.parameters.number("layer_target_m")
                conn.send(
                    ("layer", sprayed.astype(np.int32), spray.thickness_m[sprayed].astype(np.float32), target)
                )
            layout.write(shared, k + 1, telemetry, unit, tick.lateness_s, last_sent)


def _execute(
    conn: Connection, link: ControllerLink, writer: ProtocolWriter, message: tuple[Any, ...]
) -> None:
    kind = message[0]
    if kind == "event":  # an event of the parent's (access, logins): into the protocol
        _, kind_name, who, detail, fields = message
        writer.event(link.now_s, kind_name, who=who, detail=detail, **fields)
        return
    ident, who, role = message[1], message[2], message[3]
    if kind == "action":  # the controller records the button (its listener, _forward)
        reply = link.request(message[4], who=who)
        conn.send(("reply", ident, reply.accepted, reply.reason, None))
    else:
        reply = link.set_parameter(message[4], message[5], who=who, role=role)
        conn.send(("reply", ident, reply.accepted, reply.reason, link.parameters if reply.accepted else None))


def _forward(
    conn: Connection, writer: ProtocolWriter, link: ControllerLink, pending: list[ControllerEvent]
) -> None:
    """The controller's events since the last call into the protocol and to the parent
    (input samples into the protocol only); a finished measuring run's points and wall
    model to the parent's scene."""
    events = pending[:]
    pending.clear()
    record = recorder(writer)
    for event in events:
        record(event)
        if event.kind == "input":
            continue
        conn.send(("event", event.t_s, event.kind, event.who, event.detail))
        controller = link.controller
        if event.kind == "scan" and event.data.get("completed") and controller.scan_cloud is not None:
            points = controller.scan_cloud.valid_points()[::SCAN_POINTS_EVERY].astype(np.float32)
            model = controller.wall_model
            empty = (np.zeros((0, 3)), np.zeros((0, 3)))
            vertices, faces = model_mesh(model, inward_m=MODEL_INWARD_M) if model is not None else empty
            conn.send(("scan", points, vertices.astype(np.float32), faces.astype(np.uint32)))
