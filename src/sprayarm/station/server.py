"""The station's server side: the live controller paced at its period in a process of
its own (station.engine), the page's requests judged by the access rules and sent to it,
and the newest state for the page (latest value wins).

    page (viser callbacks, any thread) --access--> pipe --> controller process
    page publisher (station.page, SCENE_HZ) <-- shared memory: the newest Frame

The controller never waits for the page: a request waits in the pipe (at most one tick)
and its caller waits for the reply; the page reads the newest `Frame` whenever it draws.
In a process of its own the controller's ticks do not wait for the interpreter lock of
the page's threads. It is built there (the first run compiles its kernels, for minutes),
so the page is served at once and shows that it is starting.
"""

from __future__ import annotations

import collections
import itertools
import multiprocessing
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError
from sprayarm.robot import Robot
from sprayarm.robot.jet import jets_of
from sprayarm.runtime.controller import ACTIONS, Telemetry
from sprayarm.runtime.measuring import AIM_REACH_M
from sprayarm.runtime.pacing import PacingFigures
from sprayarm.runtime.parameters import HostParameters, ParameterRow
from sprayarm.spray import WallCells, triangle_cells
from sprayarm.station import engine, jog
from sprayarm.station.access import Access, Verdict
from sprayarm.station.adapter import Reply, UnitView
from sprayarm.station.scene import tunnel_wall
from sprayarm.station.training import EXERCISES, Score, SprayExercise, SprayRun, TrainingRun, patch_cells
from sprayarm.tunnel import RockWall

FloatArray = NDArray[np.float64]
#: The longest a request waits for the controller's reply [s].
REPLY_TIMEOUT_S = 2.0
#: Protocol lines the page can show.
PROTOCOL_LINES = 500


class Scanned(NamedTuple):
    """A finished measuring run as the scene shows it: the measured points (M, 3) and the
    wall model's mesh, vertices (V, 3) and faces (F, 3), in frame O [m]."""

    points: NDArray[np.float32]
    vertices: NDArray[np.float32]
    faces: NDArray[np.uint32]


class Sprayed(NamedTuple):
    """The layer sprayed so far as the scene shows it: the wall mesh's triangles that
    have concrete (S,), their thickness (S,) [m], and the target [m]."""

    faces: NDArray[np.int32]
    thickness_m: NDArray[np.float32]
    target_m: float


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
    the control period [s]; seed: of the simulated machine; device: an input device of
    io.devices (its name, and its options) that is the Cartesian and automatic modes'
    input instead of the page's jog pad and keys; jog_port: the port of the pages' jog
    channel on the same host (station.jog_channel; 0 any free one, None none: the keys
    then press the jog buttons). site: a site file (its host parameters); machine: the
    backend and its bus (machine.MachineSettings; None: sim); can_log: a file of all bus
    traffic (a machine on a bus)."""

    host: str = "127.0.0.1"
    port: int = 8080
    out: Path = Path("station-out")
    token: str | None = None
    period_s: float = 1e-3
    seed: int = 0
    device: str | None = None
    device_options: tuple[tuple[str, Any], ...] = ()
    jog_port: int | None = 0
    site: Path | None = None
    machine: Any = None
    can_log: Path | None = None


class Station:
    """The live controller, its process and the rules of the page's requests (module
    docstring). `start()` starts the controller's process; `stop()` ends the session and
    closes the protocol (idempotent). The page (station.page) calls `press`, `jog`,
    `set_parameter`, `login`, and reads `frame`, `protocol_lines`, `status`."""

    def __init__(self, config: StationConfig) -> None:
        if not (isinstance(config.port, int) and 0 <= config.port <= 65535):
            raise InputError(f"port: {config.port!r} is not valid; expected 0 to 65535")
        if config.jog_port is not None and not (
            isinstance(config.jog_port, int) and 0 <= config.jog_port <= 65535
        ):
            raise InputError(f"jog_port: {config.jog_port!r} is not valid; expected 0 to 65535 or None")
        self.config = config
        self.access = Access(host=config.host, token=config.token)
        self.database = Path(config.out) / "protocol.sqlite"
        if self.database.exists():
            raise InputError(f"{self.database} exists; a station session writes a new protocol")
        self.link: RemoteLink | None = None
        self.robot: Robot | None = None
        self.status = "starting: loading the controller's compiled kernels (the first run compiles them)"
        self.error: str | None = None
        self.figures: PacingFigures | None = None
        self.protocol_count = 0  # protocol lines so far (the page refreshes when it grows)
        self._lines: collections.deque[ProtocolLine] = collections.deque(maxlen=PROTOCOL_LINES)
        self._early: list[tuple[float, str, str, str]] = []  # events before the engine runs
        self._waiting: dict[int, _Command] = {}  # requests by id, until their reply
        self._ids = itertools.count(1)
        self._conn: Any = None  # the pipe to the engine
        self._send_lock = threading.Lock()
        self._process: Any = None
        self._layout: engine.FrameLayout | None = None
        self._shared: FloatArray | None = None  # the newest frame (engine.FrameLayout)
        self._jogs: FloatArray | None = None  # the page's jog for the engine (engine.JOG_SLOTS)
        self._fault: str | None = None
        self.scan: Scanned | None = None  # the newest measuring run's, for the scene
        self.scans = 0  # measuring runs finished in this session
        self.layer: Sprayed | None = None  # the newest layer the engine sent
        self._rock: RockWall | None = None  # the check tunnel, once a spraying exercise needs it
        self._wall_cells: WallCells | None = None
        self.layers = 0
        self._lock = threading.Lock()  # access rules, jog state, protocol lines
        self._held: dict[str, float] = {}  # jog button label -> last hold message [monotonic s]
        self._jog_holder: int | None = None
        self._channel_held: frozenset[str] = frozenset()  # the holder's buttons held by its jog channel
        self._channel_refused: dict[int, frozenset[str]] = {}  # the set last refused, per client
        self._jog_axes = np.zeros(6)
        self.jog_speed = 0.5
        self.jog_hold_messages = 0  # the jog buttons' hold messages taken (viser's path)
        self.training: TrainingRun | SprayRun | None = None  # the attempt under way
        self.attempts: list[Score] = []  # the attempts of this session, oldest first
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._thread: threading.Thread | None = None
        self.started_at = time.monotonic()

    # -- life -------------------------------------------------------------------------

    def start(self) -> None:
        """Start the controller process and the thread that takes its messages."""
        if self._thread is not None:
            return
        Path(self.config.out).mkdir(parents=True, exist_ok=True)
        self._thread = threading.Thread(target=self._run, name="sprayarm-engine-pipe", daemon=True)
        self._thread.start()

    def wait_ready(self, timeout_s: float) -> bool:
        """Wait until the controller ticks (or failed: `error`); True when it ticks."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and self.error is None:
            if self.link is not None and self.frame is not None:
                return True
            time.sleep(0.01)
        return False

    def stop(self, wait_s: float = 30.0) -> None:
        """End the session: the engine closes the protocol with its figures (idempotent);
        an engine that has not ended within wait_s [s] is terminated (a start given up:
        the engine still compiling)."""
        self._stop.set()
        self._send(("stop",))
        if self._thread is not None:
            self._thread.join(timeout=wait_s)
        if self._process is not None and self._process.is_alive():
            self._process.terminate()

    @property
    def running(self) -> bool:
        """The controller ticks."""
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
        self.jog_hold_messages += 1
        verdict, _, _ = self._check(client_id, "jog")
        if not verdict.allowed:
            return Reply(False, verdict.reason)
        if self.config.device is not None:
            return Reply(False, f"the input is the {self.config.device} (--device): the jog pad is off")
        with self._lock:
            self._hold(client_id, frozenset({label}))
        return Reply(True, "jog")

    def jog_hold(self, client_id: int, labels: frozenset[str]) -> Reply:
        """The jog buttons a page's jog channel (station.jog_channel) holds now: those
        not in `labels` that it held before are released at once, those in it count as
        held for jog.RELEASE_S more. The access rules are the buttons'; a refused set is
        logged once, not with every message that repeats it."""
        unknown = sorted(labels - _JOG_LABELS)
        if unknown:
            valid = sorted(_JOG_LABELS)
            return Reply(False, f"jog buttons {unknown} are not valid; expected some of {valid}")
        if not labels:
            self.jog_channel_closed(client_id)  # letting go is never refused
            return Reply(True, "released")
        with self._lock:
            repeated = self._channel_refused.get(client_id) == labels
        verdict, _, _ = self._check(client_id, "jog", log=not repeated)
        if not verdict.allowed:
            with self._lock:
                self._channel_refused[client_id] = labels
            return Reply(False, verdict.reason)
        if self.config.device is not None:
            return Reply(False, f"the input is the {self.config.device} (--device): the jog pad is off")
        with self._lock:
            self._channel_refused.pop(client_id, None)
            self._hold(client_id, labels, released=self._channel_held - labels)
            self._channel_held = labels
        return Reply(True, "jog")

    def _hold(self, client_id: int, labels: frozenset[str], released: frozenset[str] = frozenset()) -> None:
        """Under the lock: client_id holds motion (another holder's buttons let go), the
        buttons `released` let go, those of `labels` held for jog.RELEASE_S more, and a
        button whose hold messages stopped that long released."""
        if self._jog_holder not in (None, client_id):
            self._held.clear()
            self._channel_held = frozenset()
        self._jog_holder = client_id
        now = time.monotonic()
        for label in released:
            self._held.pop(label, None)
        for label in labels:
            self._held[label] = now
        for stale in [other for other, t in self._held.items() if now - t > jog.RELEASE_S]:
            del self._held[stale]
        self._update_jog()

    def jog_channel_closed(self, client_id: int) -> None:
        """A page's jog channel let go of everything (or closed): its buttons released."""
        with self._lock:
            self._channel_refused.pop(client_id, None)
            if self._jog_holder == client_id and self._channel_held:
                for label in self._channel_held:
                    self._held.pop(label, None)
                self._channel_held = frozenset()
                self._update_jog()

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
        if isinstance(exercise, SprayExercise):
            try:
                run: TrainingRun | SprayRun = self._spray_run(exercise, who, frame)
            except InputError as err:
                return Reply(False, f"{name}: {err}")
        else:
            run = TrainingRun(exercise, who, frame.telemetry.t_s, frame.telemetry.x[:3])
        with self._lock:
            self.training = run
        self._event("training_start", who, f"{name}: {exercise.description}", exercise=name)
        return Reply(True, f"{name}: {exercise.description}")

    def training_step(self, frame: Frame) -> Score | None:
        """Judge the attempt under way on a frame; its score when it ends (logged)."""
        run = self.training
        if run is None:
            return None
        telemetry = frame.telemetry
        if isinstance(run, SprayRun):
            score = run.update(telemetry.t_s, self.layer_cells(), telemetry.fault)
        else:
            score = run.update(telemetry.t_s, telemetry.x[:3], telemetry.fault)
        if score is None:
            return None
        with self._lock:
            self.training = None
            self.attempts.append(score)
        detail = f"{score.exercise}: {score.reason}, {score.points:.0f} points in {score.time_s:.1f} s"
        self._event("training", score.who, detail, **score.fields())
        return score

    def _spray_run(self, exercise: SprayExercise, who: str, frame: Frame) -> SprayRun:
        """A spraying attempt on the patch where the jet now meets the rock."""
        wall = self._wall()
        x = frame.telemetry.x
        hit = wall.cast(x[None, :3], jets_of(x[None, :]), max_distance_m=AIM_REACH_M).points[0]
        if not np.isfinite(hit).all():
            raise InputError("the jet meets no wall: aim it at the wall first")
        cells = self._cells()
        patch = patch_cells(cells.centres, wall.pole, hit, exercise.length_m, exercise.width_m)
        target = self.link.parameters.number("layer_target_m") if self.link is not None else 0.1
        return SprayRun(exercise, who, frame.telemetry.t_s, patch, np.asarray(cells.areas), target)

    def _wall(self) -> RockWall:
        if self._rock is None:
            self._rock = tunnel_wall()
        return self._rock

    def _cells(self) -> WallCells:
        """The cells the engine sprays on (runtime.spraying: one per triangle of the wall)."""
        if self._wall_cells is None:
            mesh = self._wall().mesh
            self._wall_cells = triangle_cells(mesh.vertices, mesh.faces, flip_normals=True)
        return self._wall_cells

    def layer_cells(self) -> FloatArray:
        """The newest layer on every cell of the wall (F,) [m] (0 where nothing was sprayed)."""
        layer = self.layer
        thickness = np.zeros(self._cells().count)
        if layer is not None:
            thickness[np.asarray(layer.faces, dtype=np.int64)] = layer.thickness_m
        return thickness

    def _check(self, client_id: int, request: str, *, log: bool = True) -> tuple[Verdict, str, str]:
        with self._lock:
            verdict = self.access.check(client_id, request)
            who, role = self.access.who(client_id), self.access.role(client_id)
        if not verdict.allowed and log:
            self._event("access_refused", who, verdict.reason)
        return verdict, who, role

    def _queue(self, command: _Command, *, wait: bool) -> Reply:
        if self.link is None:
            return Reply(False, "the controller is starting: " + self.status)
        if not self.running:
            return Reply(False, f"the controller does not run: {self.error or 'stopped'}")
        command.done = threading.Event()
        ident = next(self._ids)
        if wait:
            with self._lock:
                self._waiting[ident] = command
        if command.kind == "action":
            message: tuple[Any, ...] = ("action", ident, command.who, command.role, command.action)
        else:
            message = ("parameter", ident, command.who, command.role, command.name, command.value)
        if not self._send(message):
            return Reply(False, "the controller does not run")
        if not wait:
            return Reply(True, "sent")
        if not command.done.wait(REPLY_TIMEOUT_S) or command.reply is None:
            with self._lock:
                self._waiting.pop(ident, None)
            return Reply(False, "the controller did not answer in time")
        return command.reply

    # -- jog state (under self._lock) --------------------------------------------------

    def _update_jog(self) -> None:
        """The held buttons' deflection and the newest hold time to the engine."""
        jogs = self._jogs
        axes = jog.deflection(set(self._held), self.jog_speed)
        if jogs is None:
            return
        jogs[1] = max(self._held.values(), default=0.0)
        if not np.array_equal(axes, self._jog_axes):
            self._jog_axes = axes
            jogs[0] += 1.0  # odd while writing (the engine reads even ones only)
            jogs[2:8] = axes
            jogs[0] += 1.0

    def _release_jog_of(self, client_id: int) -> None:
        with self._lock:
            if self._jog_holder == client_id:
                self._held.clear()
                self._channel_held = frozenset()
                self._update_jog()

    # -- protocol ---------------------------------------------------------------------

    def _event(self, kind: str, who: str, detail: str, **fields: Any) -> None:
        t_s = self.link.now_s if self.link is not None else 0.0
        with self._lock:
            self._lines.append(ProtocolLine(t_s, kind, who, detail))
            self.protocol_count += 1
            if self.link is None:
                self._early.append((t_s, kind, who, detail))
                return
        self._send(("event", kind, who, detail, fields))  # the engine writes the protocol

    def protocol_lines(self, count: int) -> list[ProtocolLine]:
        """The newest `count` protocol lines, newest last."""
        with self._lock:
            return list(self._lines)[-count:]

    # -- the controller process (station.engine) and its pipe ---------------------------

    def _run(self) -> None:
        """Start the engine, then take its messages until it ends."""
        from sprayarm.robot import load_robot

        context = multiprocessing.get_context("spawn")  # no fork of the page's threads
        robot = load_robot()
        self.robot = robot
        self._layout = engine.FrameLayout(robot.n_joints)
        frame = context.RawArray("d", self._layout.size)
        jogs = context.RawArray("d", engine.JOG_SLOTS)
        self._shared, self._jogs = (
            np.frombuffer(frame, dtype=np.float64),
            np.frombuffer(jogs, dtype=np.float64),
        )
        ours, theirs = context.Pipe()
        self._conn = ours
        process = context.Process(
            target=engine.run_engine, name="sprayarm-controller", daemon=True,
            args=(theirs, frame, jogs, str(self.database), self.config.period_s, self.config.seed,
                  self.config.device, dict(self.config.device_options), self.config.site,
                  self.config.machine, self.config.can_log),
        )  # fmt: skip
        process.start()
        theirs.close()
        self._process = process
        try:
            while True:
                try:
                    message = ours.recv()
                except (EOFError, OSError):
                    break
                if not self._take(message, robot):
                    break
        finally:
            if self.error is None and self.link is None:
                self.error = self.status = "the controller process ended before it ran"
            self.status = "stopped" if self.error is None else self.status
            self._ready.set()
            with self._lock:
                waiting, self._waiting = self._waiting, {}
            for command in waiting.values():
                command.reply = Reply(False, "the station stopped")
                if command.done is not None:
                    command.done.set()
            process.join(timeout=10.0)

    def _take(self, message: tuple[Any, ...], robot: Robot) -> bool:
        """One message of the engine; False when it ends."""
        kind = message[0]
        if kind == "ready":
            self.link = RemoteLink(self, robot, message[1])
            with self._lock:
                early, self._early = self._early, []
            for _, event, who, detail in early:
                self._send(("event", event, who, detail, {}))
            self.status = "running"
        elif kind == "event":
            _, t_s, event, who, detail = message
            with self._lock:
                self._lines.append(ProtocolLine(t_s, event, who, detail))
                self.protocol_count += 1
        elif kind == "fault":
            self._fault = message[1]
        elif kind == "compiling":  # the first run: the controller's kernels compile
            _, kernels, seconds, current = message
            now = f", now {current}" if current else ""
            self.status = (
                f"starting: compiling kernels (first run only): {kernels} done in {seconds:.0f} s{now}"
            )
        elif kind == "scan":  # a measuring run's points and wall model, for the scene
            self.scan = Scanned(message[1], message[2], message[3])
            self.scans += 1
        elif kind == "layer":  # the sprayed layer so far, for the scene
            self.layer = Sprayed(message[1], message[2], float(message[3]))
            self.layers += 1
        elif kind == "reply":
            _, ident, accepted, reason, parameters = message
            if parameters is not None and self.link is not None:
                self.link.parameters = parameters
            with self._lock:
                command = self._waiting.pop(ident, None)
            if command is not None:
                command.reply = Reply(bool(accepted), str(reason))
                if command.done is not None:
                    command.done.set()
        elif kind == "figures":
            self.figures = message[1]
            return False
        elif kind == "error":
            self.error = self.status = message[1]
            return False
        return True

    @property
    def frame(self) -> Frame | None:
        """The newest tick (latest value wins), None before the first."""
        layout, shared = self._layout, self._shared
        if layout is None or shared is None:
            return None
        copy = layout.read(shared)
        if copy is None:
            return None
        if not self._ready.is_set():
            self._ready.set()
        unit = engine.unit_of(copy, self._fault)
        telemetry = engine.telemetry_of(copy, layout, unit.mode, unit.fault)
        return Frame(int(copy[1]), telemetry, unit, float(copy[3]), copy[layout.jog].copy())

    def _send(self, message: tuple[Any, ...]) -> bool:
        conn = self._conn
        if conn is None:
            return False
        try:
            with self._send_lock:
                conn.send(message)
        except (OSError, ValueError):
            return False
        return True


class RemoteLink:
    """The parent's view of the engine's controller: the robot, the host parameters in
    force (sent by the engine after each accepted change), its clock."""

    def __init__(self, station: Station, robot: Robot, parameters: HostParameters) -> None:
        self._station, self.robot, self.parameters = station, robot, parameters

    @property
    def now_s(self) -> float:
        frame = self._station.frame
        return frame.telemetry.t_s if frame is not None else 0.0

    def parameter_rows(self) -> tuple[ParameterRow, ...]:
        return self.parameters.as_rows()


_JOG_LABELS = frozenset(button.label for button in jog.JOG_BUTTONS)
