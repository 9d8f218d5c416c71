"""A live session without a station: the live controller with the simulated machine,
paced on the wall clock, driven by a scripted operator, with the protocol of the session
in SQLite (`sprayarm demo --headless`).

Per tick: wait for the tick's deadline (runtime.pacing), hand the controller the
operator's samples that are due, advance one tick (runtime.controller), and every
TELEMETRY_EVERY ticks queue a telemetry row for the protocol writer (runtime.protocol,
which never blocks the tick). The operator selects the Cartesian mode and presses the
enable at the start; the control unit's events go to the protocol as they happen.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm.control import Mode
from sprayarm.errors import InputError
from sprayarm.runtime.controller import LiveController
from sprayarm.runtime.pacing import Pacer
from sprayarm.runtime.protocol import ProtocolWriter, SessionFigures, SessionInfo, TelemetryRow

FloatArray = NDArray[np.float64]
#: Telemetry rows per second at 1 kHz: one every this many ticks.
TELEMETRY_EVERY = 10
M3S_TO_LPM = 60_000.0
#: The built-in operator: (from [s], the six deflections): along the tunnel, rest, across.
BUILT_IN_SCRIPT: tuple[tuple[float, tuple[float, ...]], ...] = (
    (0.0, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
    (0.5, (0.6, 0.0, 0.0, 0.0, 0.0, 0.0)),
    (2.5, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
    (3.5, (0.0, -0.5, 0.0, 0.0, 0.0, 0.0)),
    (5.5, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
)
#: The pacer asks for this SCHED_FIFO priority (kept as "default" where it is refused).
REALTIME_PRIORITY = 50
#: The interpreter's switch interval during a session [s]: the protocol writer's thread
#: must not hold the interpreter for the default 5 ms, a tick is 1 ms.
SWITCH_INTERVAL_S = 1e-4
#: The operator sends a sample this often [s] (a space mouse's report rate).
SAMPLE_PERIOD_S = 0.02


@dataclass(frozen=True)
class Script:
    """Operator samples: receiver times (N,) [s from the session start] and deflections (N, 6)."""

    time_s: FloatArray
    samples: FloatArray

    @classmethod
    def built_in(cls, duration_s: float) -> Script:
        """BUILT_IN_SCRIPT sampled every SAMPLE_PERIOD_S over duration_s [s]."""
        times = np.arange(0.0, duration_s, SAMPLE_PERIOD_S)
        starts = np.array([t for t, _ in BUILT_IN_SCRIPT])
        values = np.array([v for _, v in BUILT_IN_SCRIPT])
        return cls(times, values[np.searchsorted(starts, times, side="right") - 1])

    @classmethod
    def from_file(cls, path: Path) -> Script:
        """A recorded stream (io.streams CSV), its first sample at the session start."""
        from sprayarm.io.streams import read_stream

        stream = read_stream(path)
        return cls(stream.time_s - stream.time_s[0], stream.deflections)


def run_headless(
    duration_s: float, out: Path, *, script: Script | None = None, period_s: float = 1e-3, seed: int = 0
) -> dict[str, Any]:
    """Run a live session for duration_s [s] on the wall clock; write out/protocol.sqlite
    and out/summary.json (out is created; it must not hold a protocol already). Returns
    the summary."""
    if not (math.isfinite(duration_s) and 0.0 < duration_s <= 3600.0):
        raise InputError(f"duration: {duration_s!r} s is not valid; expected 0 to 3600 s")
    out = Path(out)
    database = out / "protocol.sqlite"
    if database.exists():
        raise InputError(f"{database} exists; a session writes a new protocol")
    out.mkdir(parents=True, exist_ok=True)
    script = script if script is not None else Script.built_in(duration_s)
    LiveController(period_s=period_s, seed=seed).tick()  # load the compiled tick before the clock runs
    controller = LiveController(period_s=period_s, seed=seed)
    robot = controller.robot
    units = tuple("m" if p else "rad" for p in robot.prismatic)
    info = SessionInfo(
        machine="sim", robot=robot.name, period_s=period_s, joint_names=robot.joint_names, joint_units=units,
        seed=seed,
    )  # fmt: skip
    ticks = round(duration_s / period_s)
    errors: list[float] = []
    with ProtocolWriter(database, session=info) as writer:
        unit = controller.unit
        unit.select_mode(Mode.CARTESIAN, 0.0)
        unit.set_enable(True, 0.0)
        pacer = Pacer(period_s, realtime_priority=REALTIME_PRIORITY)
        switch = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)  # the writer thread hands the interpreter back soon
        try:
            next_sample = _loop(controller, writer, pacer, script, ticks, errors)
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
        "duration_s": controller.now_s,
        "machine": "sim",
        "method": "nullspace",
        "fault": controller.fault,
        "completed": controller.fault is None,
        "tracking_error_max_m": float(max(errors)) if errors else 0.0,
        "final_pose": None if last is None else [float(v) for v in last.x],
        "samples": int(next_sample),
        "protocol": str(database),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return summary


def _loop(
    controller: LiveController,
    writer: ProtocolWriter,
    pacer: Pacer,
    script: Script,
    ticks: int,
    errors: list[float],
) -> int:
    """The paced ticks; returns how many of the script's samples were handed over."""
    next_sample = 0
    with pacer:
        for _ in range(ticks):
            tick = pacer.wait()
            now = controller.now_s
            while next_sample < len(script.time_s) and script.time_s[next_sample] <= now + 1e-9:
                controller.submit(script.samples[next_sample])
                next_sample += 1
            telemetry = controller.tick()
            for event in controller.output.events:
                writer.event(event.time, str(event.name), who="operator", detail=event.detail)
            errors.append(telemetry.tracking_error_m)
            if controller.k % TELEMETRY_EVERY == 1:
                writer.telemetry(_row(telemetry, tick.lateness_s))
    return next_sample


def _row(telemetry: Any, lateness_s: float) -> TelemetryRow:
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
