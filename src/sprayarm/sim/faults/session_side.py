"""The session's cases of the fault campaign: a whole headless live session
(runtime.session.run_headless) with its protocol, the operator's space mouse an
io.devices.SpaceMouse whose HID reports come from a scripted backend (the decoding, the
hot plugging and the session's polling are the real ones).

Cases 1 and 2: the mouse deflected along the tunnel, unplugged, plugged in again still
deflected, released, deflected again; case 2 with the device's clock (the samples'
t_s) 10 s ahead or behind. Judged from the protocol read back: the telemetry rows (the
plant's joints every 10 ticks, the nozzle by forward kinematics) and the events.
"""

from __future__ import annotations

import math
import struct
import time
from pathlib import Path
from typing import Any

import numpy as np

from sprayarm.errors import DeviceNotFoundError
from sprayarm.io.devices.spacemouse import SPACEMOUSE_COMPACT, ReportLayout, SpaceMouse
from sprayarm.runtime.protocol import ProtocolReader
from sprayarm.runtime.session import run_headless
from sprayarm.sim.faults.live import UNMOVED_M
from sprayarm.sim.faults.records import CaseFunction, Context, FaultRecord, judged

PERIOD_S = 1e-3  # the session's control period [s]
REPORT_EVERY = 8  # ticks between two reports of a deflected SpaceMouse (8 ms)
FULL_SCALE = 350  # counts
#: The session's script in ticks: at rest, deflected, unplugged, back deflected, at rest, deflected.
REST_UNTIL, UNPLUG_AT, REPLUG_AT, RELEASE_AT, DEFLECT_AT, END = 300, 1500, 2500, 3000, 3100, 3600
DEFLECTION = 0.8  # of full scale, along the tunnel (+vx)


def _report(report_id: int, *values: int) -> bytes:
    return bytes([report_id]) + b"".join(struct.pack("<h", v) for v in values)


class _ScriptedHid:
    """A HidBackend whose reports follow the script of the module docstring at the tick
    `ticker.tick`: a deflected cap reports every REPORT_EVERY ticks, a cap at rest once
    after a change; unplugged between UNPLUG_AT and REPLUG_AT (read raises OSError as a
    HID read of a removed device does, open finds nothing)."""

    def __init__(self, ticker: _Ticked) -> None:
        self.ticker = ticker
        self.queue: list[bytes] = []
        self.last: float | None = None
        self.last_tick = -1

    def _deflection(self, tick: int) -> float:
        deflected = REST_UNTIL <= tick < UNPLUG_AT or REPLUG_AT <= tick < RELEASE_AT or tick >= DEFLECT_AT
        return DEFLECTION if deflected else 0.0

    def _plugged(self, tick: int) -> bool:
        return not UNPLUG_AT <= tick < REPLUG_AT

    def open(self) -> ReportLayout:
        if not self._plugged(self.ticker.tick):
            raise DeviceNotFoundError("spacemouse: no device plugged in (scripted)")
        self.queue, self.last = [], None
        return SPACEMOUSE_COMPACT

    def read(self, size: int) -> bytes:
        tick = self.ticker.tick
        if not self._plugged(tick):
            raise OSError(19, "No such device")
        if tick != self.last_tick:
            self.last_tick = tick
            value = self._deflection(tick)
            if value != self.last or (value and tick % REPORT_EVERY == 0):
                counts = round(value * FULL_SCALE)
                # vx = -Y of the HID axes; the Compact's Y is bytes 3-4 with sign -1
                self.queue += [_report(1, 0, counts, 0), _report(2, 0, 0, 0)]
                self.last = value
        return self.queue.pop(0)[:size] if self.queue else b""

    def close(self) -> None:
        self.queue = []


class _Ticked:
    """The SpaceMouse polled once a tick by the session; its clock the tick's time plus
    `offset_s` (the device's own clock, which the session must not trust)."""

    def __init__(self, offset_s: float) -> None:
        self.tick = -1
        self.offset_s = offset_s
        self.mouse = SpaceMouse(backend=_ScriptedHid(self), clock=self._clock, retry_interval_s=0.05)
        self.name = self.mouse.name
        self.stamps: list[float] = []

    def _clock(self) -> float:
        return self.tick * PERIOD_S + self.offset_s

    @property
    def connected(self) -> bool:
        return self.mouse.connected

    def poll(self) -> Any:
        self.tick += 1
        sample = self.mouse.poll()
        if sample is not None and len(self.stamps) < 5:
            self.stamps.append(float(sample.t_s))
        return sample

    def close(self) -> None:
        self.mouse.close()


def _nozzle(ctx: Context, database: Path) -> tuple[np.ndarray, np.ndarray, list[Any]]:
    """(times (T,) [s], nozzle positions (T, 3) [m], events) of the protocol."""
    with ProtocolReader(database) as reader:
        rows = reader.telemetry()
        events = reader.events()
    times = np.array([row.t_s for row in rows])
    positions = np.array([ctx.robot.task(np.asarray(row.q))[:3] for row in rows])
    return times, positions, events


def _moved(times: np.ndarray, x: np.ndarray, start_tick: int, stop_tick: int) -> float:
    inside = (times >= start_tick * PERIOD_S) & (times < stop_tick * PERIOD_S)
    part = x[inside]
    return (
        float(np.linalg.norm(part - part[0], axis=1).max()) if len(part) else math.nan
    )  # neither held nor moved


def _unplugged(case: int, name: str, offset_s: float) -> CaseFunction:
    def run_case(ctx: Context) -> FaultRecord:
        label = f"case{case}-{name.replace(' ', '-')}"
        device = _Ticked(offset_s)
        out = ctx.work / label
        summary = run_headless(END * PERIOD_S, out, device=device, paced=False)
        times, x, events = _nozzle(ctx, out / "protocol.sqlite")
        lost = [e for e in events if e.kind == "input_lost"]
        detected = round(lost[0].t_s / PERIOD_S) - UNPLUG_AT if lost else None
        moving = _moved(times, x, UNPLUG_AT - 200, UNPLUG_AT) > 0.02
        safe = moving and _moved(times, x, UNPLUG_AT + (detected or 0) + 700, REPLUG_AT) < UNMOVED_M
        held = _moved(times, x, REPLUG_AT, RELEASE_AT) < UNMOVED_M  # plugged in again, still deflected
        resumed = _moved(times, x, DEFLECT_AT, END) > 0.02  # after the cap was at rest once
        stamps = ", ".join(f"{t:+.3f}" for t in device.stamps[:2])
        detail = (
            f"input_lost {detected} ticks after the unplug (timeout 0.1 s); held through the"
            f" {(REPLUG_AT - UNPLUG_AT) * PERIOD_S:g} s unplugged and the"
            f" {(RELEASE_AT - REPLUG_AT) * PERIOD_S:g} s plugged in again deflected; moving again after"
            f" the cap was at rest once: {resumed};"
            f" {summary['input']['losses']} loss of the input; the device's first stamps {stamps} s"
        )
        return judged(case, name, "sim session", detected, safe, held and resumed, bool(lost), detail)

    return run_case


# -- case 18: a stalled loop --------------------------------------------------------------

STALL_AT, STALL_S, STALL_END = 700, 0.3, 1400  # the tick of the stall, its length [s], the session's ticks


class _Stalling:
    """An input device at rest for 100 polls, then deflected along the tunnel, whose
    poll at STALL_AT takes STALL_S (the loop's thread held up: a page fault, a driver)."""

    name = "stalling device"

    def __init__(self) -> None:
        self.polls = 0
        self.connected = True

    def poll(self) -> Any:
        from sprayarm.io.devices import InputSample

        self.polls += 1
        if self.polls == STALL_AT:
            time.sleep(STALL_S)
        axes = np.zeros(6) if self.polls < 100 else np.array([DEFLECTION, 0.0, 0.0, 0.0, 0.0, 0.0])
        return InputSample(t_s=self.polls * PERIOD_S, axes=axes, buttons=(), source=self.name)

    def close(self) -> None:
        self.connected = False


def _overrun(ctx: Context) -> FaultRecord:
    """Case 18: a paced session whose loop stalls for STALL_S while the nozzle moves."""
    out = ctx.work / "case18-overrun"
    summary = run_headless(STALL_END * PERIOD_S, out, device=_Stalling(), paced=True)
    times, x, events = _nozzle(ctx, out / "protocol.sqlite")
    with ProtocolReader(out / "protocol.sqlite") as reader:
        figures = reader.sessions()[-1].figures
    steps = np.linalg.norm(np.diff(x, axis=0), axis=1)  # per telemetry row (10 ticks)
    moving = steps[(times[1:] > 0.3) & (times[1:] < STALL_AT * PERIOD_S - 0.02)]
    across = steps[(times[1:] >= STALL_AT * PERIOD_S - 0.01) & (times[1:] <= STALL_AT * PERIOD_S + 0.03)]
    no_burst = bool(len(moving) and len(across) and across.max() <= 1.2 * moving.max())
    counted = figures is not None and figures.overruns >= 1
    overrun_events = [e for e in events if "overrun" in e.kind or "overrun" in e.detail]
    detail = (
        f"a {STALL_S:g} s stall at tick {STALL_AT}: {summary['overruns']} overruns counted (session figures:"
        f" {figures.overruns if figures else '-'}), the largest lateness of a tick's start"
        f" {summary['jitter_max_s'] * 1e6:.0f} us (the missed deadlines skipped); the"
        f" nozzle's steps across the stall at most {across.max() * 1e3 if len(across) else math.nan:.1f} mm"
        f" per 10 ticks ({moving.max() * 1e3 if len(moving) else math.nan:.1f} mm while moving): no catch-up"
        f" burst; {len(overrun_events)} events of the overrun"
    )
    missing = (
        ""
        if overrun_events
        else (
            "an overrun is only counted (in the session's figures, written at its end); no event records"
            " it when it happens, and no rule stops the arm when the loop cannot keep its period (many"
            " overruns in a row, a stall beyond the input timeout); on the bus the valves' RPDO deadline"
            " does (case 11)"
        )
    )
    return judged(
        18,
        "control-loop overrun and jitter",
        "sim session",
        0 if counted else None,
        no_burst,
        no_burst,
        counted,
        detail,
        missing=missing,
    )


def cases() -> list[tuple[int, str, str, CaseFunction]]:
    """The session's cases: (case, name, backend, function)."""
    return [
        (
            1,
            "space mouse unplugged while deflected",
            "sim session",
            _unplugged(1, "space mouse unplugged while deflected", 0.0),
        ),
        (2, "sender clock +10 s", "sim session", _unplugged(2, "sender clock +10 s", 10.0)),
        (2, "sender clock -10 s", "sim session", _unplugged(2, "sender clock -10 s", -10.0)),
        (18, "control-loop overrun and jitter", "sim session", _overrun),
    ]
