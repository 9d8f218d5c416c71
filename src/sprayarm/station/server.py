"""The station's server side: one live controller paced at its period in a thread of its
own, the page's requests judged by the access rules and queued for the controller, and
the newest state for the page (latest value wins).

    page (viser callbacks, any thread) --access--> command queue --+
                                                                   v
    controller thread: pacer.wait() -> commands -> jog sample -> tick -> protocol
                                                                   |
    page publisher (station.page, SCENE_HZ) <---- newest Frame ----+

The controller thread never waits for the page: a request waits in the queue (at most one
tick) and its caller waits for the reply; the page reads the newest `Frame` whenever it
draws. The controller is built inside the thread (the first run compiles its kernels, for
minutes), so the page is served at once and shows that it is starting.
"""

from __future__ import annotations

import collections
import math
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError
from sprayarm.runtime.controller import LiveController, Telemetry
from sprayarm.runtime.pacing import Pacer, PacingFigures
from sprayarm.runtime.protocol import ProtocolWriter, SessionFigures, SessionInfo, TelemetryRow
from sprayarm.runtime.session import REALTIME_PRIORITY, SWITCH_INTERVAL_S
from sprayarm.station import jog
from sprayarm.station.access import Access, Verdict
from sprayarm.station.adapter import ACTIONS, ControllerLink, Reply, UnitView
from sprayarm.station.training import EXERCISES, Score, TrainingRun

FloatArray = NDArray[np.float64]
#: Telemetry rows to the protocol: one every this many ticks (100 Hz at 1 kHz).
TELEMETRY_EVERY = 10
M3S_TO_LPM = 60_000.0
#: While a jog button is held, a fresh sample to the controller every this many ticks
#: (its watchdog judges the station; the station judges the page by jog.RELEASE_S).
SAMPLE_EVERY = 10
#: The longest a request waits for the controller's reply [s].
REPLY_TIMEOUT_S = 2.0
#: Protocol lines the page can show.
PROTOCOL_LINES = 500


class Frame(NamedTuple):
    """The newest state for the page: tick number, telemetry, the control unit, how late
    the tick started [s] and the jog deflection last submitted (6,)."""

    k: int
    telemetry: Telemetry
    unit: UnitView
    lateness_s: float
    jog: FloatArray


class ProtocolLine(NamedTuple):
    """One protocol event as the page lists it."""

    t_s: float
    kind: str
    who: str
    detail: str


@dataclass
class _Command:
    kind: str  # "action" or "parameter"
    who: str
    role: str
    action: str = ""
    name: str = ""
    value: object = None
    reply: Reply | None = None
    done: threading.Event | None = None


@dataclass(frozen=True, kw_only=True)
class StationConfig:
    """host, port: where the page is served; out: the folder of the protocol
    (out/protocol.sqlite); token: the access key (module station.access); period_s:
    the control period [s]; seed: of the simulated machine."""

    host: str = "127.0.0.1"
    port: int = 8080
    out: Path = Path("station-out")
    token: str | None = None
    period_s: float = 1e-3
    seed: int = 0


class Station:
    """The live controller, its thread and the rules of the page's requests (module
    docstring). `start()` starts the controller thread; `stop()` ends the session and
    closes the protocol (idempotent). The page (station.page) calls `press`, `jog`,
    `set_parameter`, `login`, and reads `frame`, `protocol_lines`, `status`."""

    def __init__(self, config: StationConfig) -> None:
        if not (isinstance(config.port, int) and 0 <= config.port <= 65535):
            raise InputError(f"port: {config.port!r} is not valid; expected 0 to 65535")
        self.config = config
        self.access = Access(host=config.host, token=config.token)
        self.database = Path(config.out) / "protocol.sqlite"
        if self.database.exists():
            raise InputError(f"{self.database} exists; a station session writes a new protocol")
        self.link: ControllerLink | None = None
        self.frame: Frame | None = None
        self.status = "starting: loading the controller's compiled kernels (the first run compiles them)"
        self.error: str | None = None
        self.figures: PacingFigures | None = None
        self.protocol_count = 0  # protocol lines so far (the page refreshes when it grows)
        self._lines: collections.deque[ProtocolLine] = collections.deque(maxlen=PROTOCOL_LINES)
        self._early: list[tuple[float, str, str, str]] = []  # events before the writer opens
        self._writer: ProtocolWriter | None = None
        self._commands: collections.deque[_Command] = collections.deque()
        self._lock = threading.Lock()  # access rules, jog state, protocol lines
        self._held: dict[str, float] = {}  # jog button label -> last hold message [monotonic s]
        self._jog_holder: int | None = None
        self._jog_seq = 0
        self._jog_axes = np.zeros(6)
        self._last_sent = np.zeros(6)  # the deflection the controller has (controller thread)
        self.jog_speed = 0.5
        self.training: TrainingRun | None = None  # the attempt under way
        self.attempts: list[Score] = []  # the attempts of this session, oldest first
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._thread: threading.Thread | None = None
        self.started_at = time.monotonic()

    # -- life -------------------------------------------------------------------------

    def start(self) -> None:
        """Start the controller thread (it builds the controller, then paces it)."""
        if self._thread is not None:
            return
        Path(self.config.out).mkdir(parents=True, exist_ok=True)
        self._thread = threading.Thread(target=self._run, name="sprayarm-controller", daemon=True)
        self._thread.start()

    def wait_ready(self, timeout_s: float) -> bool:
        """Wait until the controller ticks (or failed: `error`); True when it ticks."""
        self._ready.wait(timeout_s)
        return self.link is not None and self.error is None

    def stop(self) -> None:
        """End the session: stop the controller thread, close the protocol."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10.0)

    @property
    def running(self) -> bool:
        """The controller thread ticks."""
        return self._thread is not None and self._thread.is_alive() and self.frame is not None

    # -- requests from the page (any thread) ------------------------------------------

    def login(self, client_id: int, role: str, key: str = "") -> Reply:
        """Take a role (station.access)."""
        with self._lock:
            before = self.access.who(client_id)
            verdict = self.access.login(client_id, role, key)
        if not verdict.allowed:
            self._event("access_refused", before, f"login as {role}: {verdict.reason}")
        else:
            self._event("login", self.access.who(client_id), verdict.reason)
            self._release_jog_of(client_id)
        return Reply(verdict.allowed, verdict.reason)

    def connect(self, client_id: int) -> None:
        """A page opened."""
        with self._lock:
            self.access.connect(client_id)

    def disconnect(self, client_id: int) -> None:
        """A page closed: its jog buttons and its motion hold are released."""
        with self._lock:
            who = self.access.who(client_id)
            held = self.access.disconnect(client_id)
        self._release_jog_of(client_id)
        if held:
            self._event("input_lost", who, "page closed: motion released")
            self._queue(_Command("action", who, "operator", action="release_enable"), wait=False)

    def release_motion(self, client_id: int) -> Reply:
        """Give the motion hold back (the enable is released with it)."""
        with self._lock:
            who = self.access.who(client_id)
            held = self.access.release(client_id)
        if not held:
            return Reply(False, "this page does not hold motion")
        self._release_jog_of(client_id)
        self._queue(_Command("action", who, "operator", action="release_enable"), wait=False)
        return Reply(True, "motion released")

    def press(self, client_id: int, action: str) -> Reply:
        """A button of the control unit (adapter.ACTIONS), judged by the access rules."""
        if action not in ACTIONS:
            raise InputError(f"action {action!r} is not valid; expected one of {', '.join(ACTIONS)}")
        verdict, who, role = self._check(client_id, action)
        if not verdict.allowed:
            return Reply(False, verdict.reason)
        return self._queue(_Command("action", who, role, action=action), wait=True)

    def set_parameter(self, client_id: int, name: str, value: object) -> Reply:
        """Change a host parameter (engineer), through the controller's checks."""
        verdict, who, role = self._check(client_id, "parameter")
        if not verdict.allowed:
            return Reply(False, verdict.reason)
        return self._queue(_Command("parameter", who, role, name=name, value=value), wait=True)

    def jog(self, client_id: int, label: str) -> Reply:
        """A hold message of a jog button (station.jog): the button counts as held for
        jog.RELEASE_S more."""
        if label not in _JOG_LABELS:
            raise InputError(f"jog button {label!r} is not valid; expected one of {sorted(_JOG_LABELS)}")
        verdict, _, _ = self._check(client_id, "jog")
        if not verdict.allowed:
            return Reply(False, verdict.reason)
        with self._lock:
            if self._jog_holder not in (None, client_id):
                self._held.clear()
            self._jog_holder = client_id
            self._held[label] = time.monotonic()
            self._update_jog()
        return Reply(True, "jog")

    def jog_release(self, client_id: int, label: str) -> None:
        """A jog button let go (its click, or the key's release): released at once."""
        with self._lock:
            if self._jog_holder == client_id and self._held.pop(label, None) is not None:
                self._update_jog()

    # -- training ---------------------------------------------------------------------

    def start_training(self, client_id: int, name: str) -> Reply:
        """Start an exercise (station.training) from the nozzle's position now."""
        if name not in EXERCISES:
            return Reply(False, f"exercise {name!r} is not known; valid: {', '.join(EXERCISES)}")
        verdict, who, _ = self._check(client_id, "training")
        if not verdict.allowed:
            return Reply(False, verdict.reason)
        frame = self.frame
        if frame is None:
            return Reply(False, "the controller is starting")
        exercise = EXERCISES[name]
        with self._lock:
            self.training = TrainingRun(exercise, who, frame.telemetry.t_s, frame.telemetry.x[:3])
        self._event("training_start", who, f"{name}: {exercise.description}", exercise=name)
        return Reply(True, f"{name}: {exercise.description}")

    def training_step(self, frame: Frame) -> Score | None:
        """Judge the attempt under way on a frame; its score when it ends (logged)."""
        run = self.training
        if run is None:
            return None
        telemetry = frame.telemetry
        score = run.update(telemetry.t_s, telemetry.x[:3], telemetry.fault)
        if score is None:
            return None
        with self._lock:
            self.training = None
            self.attempts.append(score)
        detail = f"{score.exercise}: {score.reason}, {score.points:.0f} points in {score.time_s:.1f} s"
        self._event("training", score.who, detail, **score.fields())
        return score

    def _check(self, client_id: int, request: str) -> tuple[Verdict, str, str]:
        with self._lock:
            verdict = self.access.check(client_id, request)
            who, role = self.access.who(client_id), self.access.role(client_id)
        if not verdict.allowed:
            self._event("access_refused", who, verdict.reason)
        return verdict, who, role

    def _queue(self, command: _Command, *, wait: bool) -> Reply:
        if self.link is None:
            return Reply(False, "the controller is starting: " + self.status)
        if not self.running:
            return Reply(False, f"the controller does not run: {self.error or 'stopped'}")
        command.done = threading.Event()
        self._commands.append(command)
        if not wait:
            return Reply(True, "queued")
        if not command.done.wait(REPLY_TIMEOUT_S) or command.reply is None:
            return Reply(False, "the controller did not answer in time")
        return command.reply

    # -- jog state (under self._lock) --------------------------------------------------

    def _update_jog(self) -> None:
        axes = jog.deflection(set(self._held), self.jog_speed)
        if not np.array_equal(axes, self._jog_axes):
            self._jog_axes = axes
            self._jog_seq += 1

    def _release_jog_of(self, client_id: int) -> None:
        with self._lock:
            if self._jog_holder == client_id:
                self._held.clear()
                self._update_jog()

    def _expire_jog(self, now: float) -> None:
        with self._lock:
            gone = [label for label, t in self._held.items() if now - t > jog.RELEASE_S]
            for label in gone:
                del self._held[label]
            if gone:
                self._update_jog()

    # -- protocol ---------------------------------------------------------------------

    def _event(self, kind: str, who: str, detail: str, **fields: Any) -> None:
        t_s = self.link.now_s if self.link is not None else 0.0
        with self._lock:
            self._lines.append(ProtocolLine(t_s, kind, who, detail))
            self.protocol_count += 1
            writer = self._writer
            if writer is None:
                self._early.append((t_s, kind, who, detail))
                return
        writer.event(t_s, kind, who=who, detail=detail, **fields)

    def protocol_lines(self, count: int) -> list[ProtocolLine]:
        """The newest `count` protocol lines, newest last."""
        with self._lock:
            return list(self._lines)[-count:]

    # -- the controller thread ----------------------------------------------------------

    def _run(self) -> None:
        try:
            controller = LiveController(period_s=self.config.period_s, seed=self.config.seed)
            controller.tick()  # the compiled tick loaded before the clock runs
            controller = LiveController(period_s=self.config.period_s, seed=self.config.seed)
        except Exception as err:  # shown on the page; the thread ends
            self.error = self.status = f"the controller could not start: {err}"
            self._ready.set()
            raise
        robot = controller.robot
        info = SessionInfo(
            machine="sim", robot=robot.name, period_s=self.config.period_s, joint_names=robot.joint_names,
            joint_units=tuple("m" if p else "rad" for p in robot.prismatic), seed=self.config.seed,
            site="station",
        )  # fmt: skip
        link = ControllerLink(controller)
        with ProtocolWriter(self.database, session=info) as writer:
            with self._lock:
                self._writer = writer
                early, self._early = self._early, []
            for t_s, kind, who, detail in early:
                writer.event(t_s, kind, who=who, detail=detail)
            self.link = link
            self.status = "running"
            pacer = Pacer(self.config.period_s, realtime_priority=REALTIME_PRIORITY)
            switch = sys.getswitchinterval()
            sys.setswitchinterval(SWITCH_INTERVAL_S)
            try:
                self._loop(link, writer, pacer)
            finally:
                self._ready.set()
                sys.setswitchinterval(switch)
                self.figures = figures = pacer.figures()
                self.status = "stopped"
                writer.close(
                    t_s=link.now_s,
                    figures=SessionFigures(
                        ticks=figures.ticks, overruns=figures.overruns, jitter_p50_s=figures.jitter_p50_s,
                        jitter_p99_s=figures.jitter_p99_s, jitter_max_s=figures.jitter_max_s,
                    ),
                )  # fmt: skip
                with self._lock:
                    self._writer = None

    def _loop(self, link: ControllerLink, writer: ProtocolWriter, pacer: Pacer) -> None:
        submitted = self._jog_seq
        commands = self._commands
        with pacer:
            while not self._stop.is_set():
                tick = pacer.wait()
                while commands:
                    self._execute(link, commands.popleft())
                refresh = link.controller.k % SAMPLE_EVERY == 0
                if refresh:
                    self._expire_jog(time.monotonic())
                if self._jog_seq != submitted:  # a button pressed or released: at once
                    with self._lock:
                        submitted, axes = self._jog_seq, self._jog_axes
                    if not np.any(self._last_sent) and np.any(axes):
                        link.submit(np.zeros(6))  # the pad was at rest before this press
                    link.submit(axes)
                    self._last_sent = axes
                elif refresh and np.any(self._last_sent):
                    link.submit(self._last_sent)  # still held: a fresh sample for the watchdog
                telemetry = link.tick()
                unit = link.unit_view()
                for event in link.unit_events():
                    self._event(event.name, "control unit", event.detail)
                if link.controller.k % TELEMETRY_EVERY == 1:
                    writer.telemetry(_row(telemetry, tick.lateness_s))
                self.frame = Frame(link.controller.k, telemetry, unit, tick.lateness_s, self._last_sent)
                if not self._ready.is_set():
                    self._ready.set()  # the first frame is there
            while commands:  # nobody waits in vain
                command = commands.popleft()
                command.reply = Reply(False, "the station stopped")
                if command.done is not None:
                    command.done.set()

    def _execute(self, link: ControllerLink, command: _Command) -> None:
        if command.kind == "action":
            reply = link.request(command.action, who=command.who)
            self._event(
                "button", command.who, f"{command.action}: {'accepted' if reply.accepted else 'refused'}:"
                f" {reply.reason}", action=command.action, accepted=reply.accepted,
            )  # fmt: skip
        else:
            reply = link.set_parameter(command.name, command.value, who=command.who, role=command.role)
            kind = "parameter_change" if reply.accepted else "parameter_refused"
            self._event(kind, command.who, reply.reason, name=command.name, value=str(command.value))
        command.reply = reply
        if command.done is not None:
            command.done.set()


_JOG_LABELS = frozenset(button.label for button in jog.JOG_BUTTONS)


def _row(telemetry: Telemetry, lateness_s: float) -> TelemetryRow:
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
        jitter_s=lateness_s if math.isfinite(lateness_s) else 0.0,
    )
