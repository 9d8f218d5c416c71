"""A live session without a station: the controller with the simulated machine in the
check tunnel (runtime.measuring), paced on the wall clock, driven by a scripted operator
or an input device, with the protocol of the session in SQLite (`sprayarm demo
--headless`).

Per tick: wait for the tick's deadline (runtime.pacing), hand the controller the
operator's buttons, parameter changes and samples that are due (the script's, or the
newest sample of the device), advance one tick (runtime.controller), and every
TELEMETRY_EVERY ticks queue a telemetry row for the protocol writer (runtime.protocol,
which never blocks the tick). Every event of the controller (buttons, mode changes,
parameter changes, faults and resets, spray passes, lost input) and every input sample
go to the protocol as they happen, so that `replay` can feed the session back.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError
from sprayarm.machine import MachineSettings, open_machine
from sprayarm.machine import settings as machine_settings
from sprayarm.runtime.controller import ControllerEvent, LiveController, Telemetry
from sprayarm.runtime.figures import M3S_TO_LPM
from sprayarm.runtime.measuring import Site
from sprayarm.runtime.pacing import LOOP_CPU_LATENCY_US, Pacer
from sprayarm.runtime.parameters import HostParameters, site_machine
from sprayarm.runtime.protocol import ProtocolWriter, SessionFigures, SessionInfo, TelemetryRow

FloatArray = NDArray[np.float64]
#: Telemetry rows per second at 1 kHz: one every this many ticks.
TELEMETRY_EVERY = 10
#: The built-in operator's space mouse: (from [s], the six deflections).
BUILT_IN_AXES: tuple[tuple[float, tuple[float, ...]], ...] = (
    (0.0, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
    (0.5, (0.6, 0.0, 0.0, 0.0, 0.0, 0.0)),
    (2.5, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
    (3.5, (0.0, -0.5, 0.0, 0.0, 0.0, 0.0)),
    (5.5, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
)
#: ... and in the automatic mode after the measuring run: along the wall, down it, stop.
BUILT_IN_WALL_AXES: tuple[tuple[float, tuple[float, ...]], ...] = (
    (21.5, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
    (22.2, (-0.6, 0.0, 0.0, 0.0, 0.0, 0.0)),
    (24.2, (0.0, 0.5, 0.0, 0.0, 0.0, 0.0)),
    (26.0, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
)
#: The built-in operator's levers in the manual mode: (from [s], one per joint).
BUILT_IN_LEVERS: tuple[tuple[float, tuple[float, ...]], ...] = (
    (6.0, (0.0,) * 8),
    (7.0, (0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
    (8.5, (0.0,) * 8),
)
#: The built-in operator's buttons and host parameter changes: (at [s], what, argument).
BUILT_IN_ACTIONS: tuple[tuple[float, str, Any], ...] = (
    (0.0, "request", "mode_cartesian"),
    (0.0, "request", "press_enable"),
    (1.0, "request", "pump_on"),
    (2.0, "parameter", ("max_linear_speed_m_s", "0.25 m/s")),
    (2.2, "request", "pump_off"),
    (6.0, "request", "release_enable"),
    (6.2, "request", "mode_manual"),
    (6.4, "request", "press_enable"),
    (9.0, "request", "release_enable"),
    (9.2, "request", "mode_cartesian"),
    (9.4, "request", "press_enable"),
    (10.0, "request", "release_enable"),
    (10.1, "parameter", ("scan_width_rad", "30 deg")),
    (10.5, "request", "start_measuring"),
    (10.6, "request", "press_enable"),  # the measuring run: about 10 s
    (21.5, "request", "release_enable"),
    (21.7, "request", "mode_automatic"),
    (21.9, "request", "press_enable"),
    (22.5, "request", "pump_on"),
    (25.5, "request", "pump_off"),
    (26.5, "request", "release_enable"),
)
#: The built-in operator's session lasts this long [s] (the default of --duration).
BUILT_IN_DURATION_S = 27.0
#: The pacer asks for this SCHED_FIFO priority (kept as "default" where it is refused).
REALTIME_PRIORITY = 50
#: The interpreter's switch interval during a session [s]: another thread of the process
#: (the scanner's worker) must not hold the interpreter for the default 5 ms, a tick is 1 ms.
SWITCH_INTERVAL_S = 1e-4
#: The operator sends a sample this often [s] (a space mouse's report rate).
SAMPLE_PERIOD_S = 0.02


def _sampled(
    table: tuple[tuple[float, tuple[float, ...]], ...], start_s: float, end_s: float
) -> tuple[FloatArray, FloatArray]:
    times = np.arange(start_s, end_s, SAMPLE_PERIOD_S)
    starts = np.array([t for t, _ in table])
    values = np.array([v for _, v in table])
    return times, values[np.searchsorted(starts, times, side="right") - 1]


@dataclass(frozen=True)
class Script:
    """The operator of a session: space-mouse samples at receiver times (N,) [s from the
    session start] with deflections (N, 6); lever samples (M,) with (M, n); actions
    (at [s], "request" with a button of runtime.controller.ACTIONS, or "parameter" with
    (name, value)), in time order."""

    time_s: FloatArray
    samples: FloatArray
    lever_time_s: FloatArray
    levers: FloatArray
    actions: tuple[tuple[float, str, Any], ...]

    @classmethod
    def built_in(cls, duration_s: float, n_joints: int = 8) -> Script:
        """The built-in operator over duration_s [s]: the Cartesian mode along the tunnel
        and across it, the pump on for a spray pass, a speed cap lowered, the manual mode
        with one lever, back to the Cartesian mode, a measuring run of the wall where the
        jet points (30 deg wide), and the automatic mode along the measured wall with the
        pump on."""
        times, samples = _sampled(BUILT_IN_AXES, 0.0, min(duration_s, 6.3))  # until in manual
        late_times, late = _sampled(BUILT_IN_AXES[:1], 9.1, min(duration_s, 21.5))  # neutral from Cartesian
        wall_times, wall = _sampled(BUILT_IN_WALL_AXES, 21.5, duration_s)
        late_times, late = np.concatenate([late_times, wall_times]), np.vstack([late, wall])
        lever_times, levers = _sampled(BUILT_IN_LEVERS, 6.0, min(duration_s, 9.3))
        if n_joints != 8:
            levers = np.zeros((len(lever_times), n_joints))
        return cls(
            np.concatenate([times, late_times]),
            np.vstack([samples, late]) if len(late) else samples,
            lever_times,
            levers.reshape(len(lever_times), n_joints),
            tuple(a for a in BUILT_IN_ACTIONS if a[0] < duration_s),
        )

    @classmethod
    def from_file(cls, path: Path, n_joints: int = 8) -> Script:
        """A recorded stream (io.streams CSV) in the Cartesian mode, its first sample at the
        session start."""
        from sprayarm.io.streams import read_stream

        stream = read_stream(path)
        return cls(
            stream.time_s - stream.time_s[0], stream.deflections, np.zeros(0), np.zeros((0, n_joints)),
            ((0.0, "request", "mode_cartesian"), (0.0, "request", "press_enable")),
        )  # fmt: skip


def run_headless(
    duration_s: float,
    out: Path,
    *,
    script: Script | None = None,
    period_s: float = 1e-3,
    seed: int = 0,
    site_file: Path | None = None,
    device: Any = None,
    paced: bool = True,
    machine: str | MachineSettings | None = None,
    can_log: Path | None = None,
) -> dict[str, Any]:
    """Run a live session for duration_s [s] on the wall clock; write out/protocol.sqlite
    and out/summary.json (out is created; it must not hold a protocol already). device:
    an opened input device (io.devices) whose newest sample is the operator's every tick,
    with the Cartesian mode selected and the enable pressed at the start. paced: False
    runs the ticks as fast as they go (a scripted session; the jitter figures then
    measure nothing). machine: the backend's name ("sim": the plant in the compiled tick;
    "canopen": valves and encoders over a CAN bus, the virtual one with nodes driven by the
    plant by default) or whole settings; None: the site file's `machine:`, else "sim".
    can_log: a file of all bus traffic (canopen). Returns the summary."""
    if not (isinstance(duration_s, int | float) and math.isfinite(duration_s) and 0.0 < duration_s <= 3600.0):
        raise InputError(f"duration: {duration_s!r} s is not valid; expected 0 to 3600 s")
    out = Path(out)
    database = out / "protocol.sqlite"
    if database.exists():
        raise InputError(f"{database} exists; a session writes a new protocol")
    probe = LiveController(period_s=period_s, seed=seed)
    probe.tick()  # the compiled tick loaded before anything else
    site = Site.check_tunnel(probe.robot, seed=seed)
    parameters = probe.parameters.with_site_file(site_file) if site_file is not None else probe.parameters
    if isinstance(machine, MachineSettings):
        chosen = machine  # a command's, its site file read already
    else:
        chosen = machine_settings(machine, site_machine(site_file) if site_file is not None else None)
    backend = open_machine(
        chosen, probe.hydraulics, probe.q_start, dt=period_s, seed=seed, can_log=can_log,
        nodes_priority=REALTIME_PRIORITY - 1 if paced else None,
    )  # fmt: skip
    controller = None
    try:
        controller = LiveController(
            robot=probe.robot, period_s=period_s, seed=seed, parameters=parameters, machine=backend, site=site
        )
        controller.warm()
        summary = _session(controller, duration_s, out, database, script, device, paced, period_s, seed)
    finally:
        if controller is not None:
            controller.shutdown()  # the valves closed, the scanner's thread stopped
        elif backend is not None:
            backend.shutdown()
    return summary


def _session(
    controller: LiveController,
    duration_s: float,
    out: Path,
    database: Path,
    script: Script | None,
    device: Any,
    paced: bool,
    period_s: float,
    seed: int,
) -> dict[str, Any]:
    """The session of run_headless on its controller."""
    robot = controller.robot
    if script is None:
        script = (
            Script(
                np.zeros(0),
                np.zeros((0, 6)),
                np.zeros(0),
                np.zeros((0, robot.n_joints)),
                ((0.0, "request", "mode_cartesian"), (0.0, "request", "press_enable")),
            )
            if device is not None
            else Script.built_in(duration_s, robot.n_joints)
        )
    out.mkdir(parents=True, exist_ok=True)
    units = tuple("m" if p else "rad" for p in robot.prismatic)
    machine = controller.machine.name if controller.machine is not None else "sim"
    info = SessionInfo(
        machine=machine, robot=robot.name, period_s=period_s, joint_names=robot.joint_names,
        joint_units=units, seed=seed, parameters=_parameters_record(controller.parameters),
        site=controller.site.name if controller.site is not None else "",
    )  # fmt: skip
    ticks = round(duration_s / period_s)
    with ProtocolWriter(database, session=info) as writer:
        controller.add_listener(recorder(writer))
        pacer = Pacer(period_s, realtime_priority=REALTIME_PRIORITY, cpu_latency_us=LOOP_CPU_LATENCY_US)
        switch = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)  # another thread hands the interpreter back soon
        try:
            _loop(controller, writer, pacer if paced else None, script, ticks, device)
        finally:
            sys.setswitchinterval(switch)
        figures = pacer.figures()
        session = SessionFigures(
            ticks=figures.ticks, overruns=figures.overruns, jitter_p50_s=figures.jitter_p50_s,
            jitter_p99_s=figures.jitter_p99_s, jitter_max_s=figures.jitter_max_s,
        )  # fmt: skip
        writer.close(t_s=controller.now_s, figures=session)
    last = controller.last
    summary: dict[str, Any] = {
        "ticks": figures.ticks,
        "period_s": period_s,
        "jitter_p50_s": figures.jitter_p50_s,
        "jitter_p99_s": figures.jitter_p99_s,
        "jitter_max_s": figures.jitter_max_s,
        "overruns": figures.overruns,
        "wall_s": figures.wall_s,
        "cpu_share": figures.cpu_share,
        "realtime_policy": figures.realtime_policy,
        **_run_keys(controller),
        "machine": machine,
        **(
            {"bus": dataclasses.asdict(controller.machine.figures())}
            if controller.machine is not None and hasattr(controller.machine, "figures")
            else {}
        ),
        "final_pose": None if last is None else [float(v) for v in last.x],
        "protocol": str(database),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return summary


def _run_keys(controller: LiveController) -> dict[str, Any]:
    """The keys of `sprayarm run`'s summary that a live session has."""
    return {
        "duration_s": controller.now_s,
        "method": controller.parameters.choice("method"),
        "fault": controller.fault,
        "completed": controller.fault is None,
        **controller.figures(),
        "input": controller.input_counts(),
        "unit_final": controller.unit_final(),
        "events": len(controller.events),
        "scans": [e.data for e in controller.events if e.kind == "scan"],
        "spray": controller.spray.figures() if controller.spray is not None else None,
    }


def _parameters_record(parameters: HostParameters) -> dict[str, Any]:
    return {name: list(value) if isinstance(value, tuple) else value for name, value in parameters.items()}


def recorder(writer: ProtocolWriter) -> Callable[[ControllerEvent], None]:
    """The controller's events into the protocol (input samples into its inputs table)."""

    def record(event: ControllerEvent) -> None:
        if event.kind == "input":
            writer.input(event.t_s, event.tick, event.detail, event.data["values"])
            return
        writer.event(
            event.t_s, event.kind, who=event.who, detail=event.detail, old_value=event.old_value,
            new_value=event.new_value, tick=event.tick, **event.data,
        )  # fmt: skip

    return record


def apply_action(controller: LiveController, what: str, argument: Any, who: str = "operator") -> None:
    """One scripted action: a button ("request") or a parameter change ("parameter")."""
    if what == "request":
        controller.request(str(argument), who=who)
    elif what == "parameter":
        name, value = argument
        controller.set_parameter(str(name), value, who="engineer", role="engineer")
    else:
        raise InputError(f"script action {what!r}: expected 'request' or 'parameter'")


def _loop(
    controller: LiveController,
    writer: ProtocolWriter,
    pacer: Pacer | None,
    script: Script,
    ticks: int,
    device: Any,
) -> None:
    """The paced ticks (pacer None: as fast as they go)."""
    next_sample = next_lever = next_action = 0
    times, levers, actions = script.time_s, script.lever_time_s, script.actions
    with pacer if pacer is not None else contextlib.nullcontext():
        for _ in range(ticks):
            lateness = 0.0
            if pacer is not None:
                paced = pacer.wait()
                lateness = paced.lateness_s
                if paced.missed:
                    controller.report_overrun(paced.missed)
            now = controller.now_s + 1e-9
            while next_action < len(actions) and actions[next_action][0] <= now:
                _, what, argument = actions[next_action]
                apply_action(controller, what, argument)
                next_action += 1
            while next_sample < len(times) and times[next_sample] <= now:
                controller.submit(script.samples[next_sample])
                next_sample += 1
            while next_lever < len(levers) and levers[next_lever] <= now:
                controller.submit_levers(script.levers[next_lever])
                next_lever += 1
            if device is not None:
                sample = device.poll()
                if sample is not None:
                    controller.submit(sample.axes)
            telemetry = controller.tick()
            if controller.k % TELEMETRY_EVERY == 1:
                writer.telemetry(telemetry_row(telemetry, lateness))


def telemetry_row(telemetry: Telemetry, lateness_s: float = 0.0) -> TelemetryRow:
    """The protocol's row of one tick's telemetry."""
    return TelemetryRow(
        t_s=telemetry.t_s,
        mode=telemetry.mode,
        q=telemetry.q,
        q_set=telemetry.q_set,
        valve_command=telemetry.valve_command,
        flow_lpm=telemetry.flows_m3s * M3S_TO_LPM,
        pump_demand_lpm=telemetry.pump_demand_m3s * M3S_TO_LPM,
        tracking_error_m=telemetry.tracking_error_m,
        angle_error_rad=telemetry.angle_error_rad,
        limited_by=telemetry.limited_by,
        fault=telemetry.fault,
        jitter_s=lateness_s,
    )
