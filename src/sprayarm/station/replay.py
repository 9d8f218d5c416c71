"""Replay a recorded session of the protocol in the station's scene: play, pause and a
time slider over its telemetry (`sprayarm demo --replay DB`).

`load_recording` reads a session's telemetry and events (the newest session with
telemetry unless one is named); `ReplayClock` is the replay's time (play, pause, seek,
speed); `ReplayPage` draws the state at that time on a viser server: the arm at the
recorded joint values, the jet while the pump ran (from the pump events), the mode's
lamp, the fault and the events up to that time.
"""

from __future__ import annotations

import html
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import viser
from numpy.typing import NDArray

from sprayarm.errors import InputError
from sprayarm.robot import load_robot
from sprayarm.runtime.protocol import Event, ProtocolReader
from sprayarm.station.page import SCENE_HZ, lamps_html
from sprayarm.station.view import TunnelView

FloatArray = NDArray[np.float64]
#: Replay speeds offered on the page.
SPEEDS = ("0.25", "0.5", "1", "2", "4")
EVENT_LINES = 12


@dataclass(frozen=True)
class Recording:
    """One session's telemetry: times (N,) [s], joint values (N, n) [rad, m], modes (N,),
    faults (N,) (None without), the pump's on intervals [(from, to)] [s], its events."""

    session_id: int
    robot: str
    joint_names: tuple[str, ...]
    t_s: FloatArray
    q: FloatArray
    modes: tuple[str, ...]
    faults: tuple[str | None, ...]
    pump_on: tuple[tuple[float, float], ...]
    events: tuple[Event, ...]

    def index(self, t_s: float) -> int:
        """The row in force at t_s [s]: the last one at or before it (the first before)."""
        return max(int(np.searchsorted(self.t_s, t_s, side="right")) - 1, 0)

    def pump_at(self, t_s: float) -> bool:
        """The pump ran at t_s [s]."""
        return any(start <= t_s < end for start, end in self.pump_on)


def load_recording(path: str | Path, session_id: int | None = None) -> Recording:
    """The session's telemetry and events; InputError for a missing file, a file that is
    not a protocol, or a session without telemetry."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"replay: {path} is not a file; give a protocol database (protocol.sqlite)")
    reader = ProtocolReader(path)
    try:
        sessions = {s.id: s for s in reader.sessions()}
        if session_id is not None and session_id not in sessions:
            raise InputError(f"replay: session {session_id} is not in {path}; it holds {sorted(sessions)}")
        candidates = [session_id] if session_id is not None else sorted(sessions, reverse=True)
        for sid in candidates:
            rows = reader.telemetry(sid)
            if rows:
                session, events = sessions[sid], tuple(reader.events(sid))
                break
        else:
            raise InputError(f"replay: {path} holds no session with telemetry")
    finally:
        reader.close()
    t_s = np.array([row.t_s for row in rows])
    order = np.argsort(t_s, kind="stable")
    end = float(t_s[order[-1]]) + 1.0
    switches = sorted((e.t_s, e.kind == "pump_on") for e in events if e.kind in ("pump_on", "pump_off"))
    intervals, since = [], None
    for t, on in switches:
        if on and since is None:
            since = t
        elif not on and since is not None:
            intervals.append((since, t))
            since = None
    if since is not None:
        intervals.append((since, end))
    return Recording(
        session_id=session.id, robot=session.robot, joint_names=session.joint_names, t_s=t_s[order],
        q=np.array([rows[i].q for i in order]), modes=tuple(rows[i].mode for i in order),
        faults=tuple(rows[i].fault for i in order), pump_on=tuple(intervals), events=events,
    )  # fmt: skip


class ReplayClock:
    """The replay's time [s] within [start, end]: paused at the start; `advance(wall_s)`
    moves it by wall_s * speed while playing and pauses at the end."""

    def __init__(self, start_s: float, end_s: float) -> None:
        self.start_s, self.end_s = float(start_s), float(end_s)
        self.t_s = self.start_s
        self.playing = False
        self.speed = 1.0

    def play(self) -> None:
        """Play on (from the start again when at the end)."""
        if self.t_s >= self.end_s:
            self.t_s = self.start_s
        self.playing = True

    def pause(self) -> None:
        self.playing = False

    def seek(self, t_s: float) -> None:
        """Jump to t_s [s] (clipped to the recording)."""
        self.t_s = float(np.clip(t_s, self.start_s, self.end_s))

    def advance(self, wall_s: float) -> None:
        if self.playing:
            self.t_s = min(self.t_s + wall_s * self.speed, self.end_s)
            if self.t_s >= self.end_s:
                self.playing = False


class ReplayPage:
    """The replay on a viser server (module docstring); start() draws, stop() ends."""

    def __init__(self, recording: Recording, server: viser.ViserServer) -> None:
        robot = load_robot()
        if tuple(robot.joint_names) != tuple(recording.joint_names):
            raise InputError(
                f"replay: the session's joints {recording.joint_names} are not those of the robot"
                f" {robot.name} {robot.joint_names}"
            )
        self.recording, self.server = recording, server
        self.clock = ReplayClock(float(recording.t_s[0]), float(recording.t_s[-1]))
        self.view = TunnelView(server)
        self.view.add_arm(robot)
        gui = server.gui
        self._status = gui.add_markdown("**sprayarm replay**")
        self._lamps = gui.add_html(lamps_html(frozenset(), None))
        play, pause = gui.add_button("Play"), gui.add_button("Pause")
        play.on_click(lambda _: self.clock.play())
        pause.on_click(lambda _: self.clock.pause())
        self._slider = gui.add_slider(
            "Time [s]", min=self.clock.start_s, max=max(self.clock.end_s, self.clock.start_s + 0.01),
            step=0.01, initial_value=self.clock.start_s,
        )  # fmt: skip
        self._speed = gui.add_dropdown("Speed", SPEEDS, initial_value="1")
        self._events = gui.add_markdown("")
        self._setting = False  # the slider is moved by the replay, not by a page

        @self._slider.on_update
        def _(_: Any) -> None:
            if not self._setting:
                self.clock.seek(float(self._slider.value))

        @self._speed.on_update
        def _(_: Any) -> None:
            self.clock.speed = float(self._speed.value)

        self.shown_index = -1
        self._shown_t = self.clock.t_s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.show()

    def show(self) -> None:
        """Draw the state at the clock's time."""
        recording, t_s = self.recording, self.clock.t_s
        index = recording.index(t_s)
        with self.server.atomic():
            self.view.draw(recording.q[index], spraying=recording.pump_at(t_s))
        mode, fault = recording.modes[index], recording.faults[index]
        lamps = frozenset({f"mode_{mode}"} | ({"pump"} if recording.pump_at(t_s) else set()))
        self._lamps.content = lamps_html(lamps, fault)
        state = "playing" if self.clock.playing else "paused"
        self._status.content = (
            f"**sprayarm replay** of session {recording.session_id} ({html.escape(recording.robot)}):"
            f" t = {t_s:.2f} s of {self.clock.end_s:.2f} s, {state}, mode **{mode}**"
        )
        past = [e for e in recording.events if e.t_s <= t_s][-EVENT_LINES:]
        rows = [
            f"| {e.t_s:.3f} | {e.kind} | {html.escape(e.who)} | {html.escape(e.detail)[:80]} |" for e in past
        ]
        self._events.content = "| t [s] | kind | who | detail |\n|---|---|---|---|\n" + "\n".join(
            reversed(rows)
        )
        self.shown_index = index

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="sprayarm-replay", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def _run(self) -> None:
        period = 1.0 / SCENE_HZ
        last = time.monotonic()
        while not self._stop.wait(period):
            now = time.monotonic()
            self.clock.advance(now - last)
            last = now
            try:
                if self.clock.playing or self.clock.t_s != self._shown_t:
                    self._shown_t = self.clock.t_s
                    self.show()
                if self.clock.playing:
                    self._setting = True
                    self._slider.value = round(self.clock.t_s, 2)  # type: ignore[misc]
            except Exception:  # a failed update is retried by the next one
                pass
            finally:
                self._setting = False
