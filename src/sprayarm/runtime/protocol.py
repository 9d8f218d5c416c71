"""The protocol of the operation cycle: one SQLite database (WAL) holding the sessions of a
live controller, their events and their telemetry. The schema is in docs/protocol.md.

    info = SessionInfo(machine="sim", robot="sc30", period_s=0.001, joint_names=names, joint_units=units)
    with ProtocolWriter("protocol.db", session=info) as protocol:
        protocol.event(1.25, "mode_change", who="operator", old_value="manual", new_value="cartesian")
        protocol.telemetry(TelemetryRow(t_s=1.25, mode="cartesian", q=q, ...))
        protocol.close(t_s=600.0, figures=SessionFigures(...))

`event`, `input` and `telemetry` only check their arguments and hand them to the
writer's own process (runtime._protocol_writer, started with the writer; a few
microseconds: one frame into a pipe), which encodes and commits them beside the tick. A
process, not a thread: a thread of the tick's process shares its interpreter lock, and
its Python work and its returns from SQLite delayed the tick's wake-up by a millisecond
and more (docs/protocol.md, the measurement).

- events are committed with `synchronous=FULL` as soon as the process reads them (within
  50 ms of their arrival on a disk that keeps up): an event committed is in the file
  after a kill of the process or a power cut;
- telemetry rows are committed in chunks (TELEMETRY_CHUNK) at least every
  TELEMETRY_COMMIT_S, with `synchronous=NORMAL` (safe against a kill; a power cut may
  lose the rows since the last event's commit);
- operator input samples (`input`: the space mouse's axes, the levers, as the controller
  received them, with their tick) are committed with the telemetry and never dropped:
  a replay feeds them back;
- When `queue_size` telemetry rows wait for their commit, a new row is dropped and
  counted (`status().telemetry_dropped`, and `telemetry_dropped` in the session's
  figures). An event (or input sample) is never dropped: `event` waits for room only
  when `event_backlog` events wait (100,000: minutes of a disk that takes no write).
- a kill of the recording process leaves the writer's process to commit what it was
  handed and end (the session then has no end, as after any kill); a power cut ends both.

A locked database or a failing disk is retried with the batch in hand (`status().error`
says why); the counts bound what waits meanwhile.
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import json
import math
import os
import re
import select
import socket
import sqlite3
import subprocess
import sys
import threading
import time
import weakref
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError, SprayarmError
from sprayarm.runtime import _protocol_writer as _child

FloatArray = NDArray[np.float64]

SCHEMA_VERSION = 2  # PRAGMA user_version (2: the inputs table)
APPLICATION_ID = 0x53505241  # PRAGMA application_id, "SPRA": the file is a sprayarm protocol
QUEUE_SIZE = 10_000  # telemetry rows waiting beyond which a new one is dropped
EVENT_BACKLOG = 100_000  # events waiting beyond which `event` waits for room
TELEMETRY_COMMIT_S = 0.2  # [s] the longest a telemetry row waits for its commit on a free disk
TELEMETRY_CHUNK = 200  # telemetry rows at most in one commit (a few ms of the process's work)
BUSY_TIMEOUT_S = 0.1  # [s] the wait on a locked database before the batch is retried
RETRY_MAX_S = 1.0  # [s] the longest pause between two tries of a batch
PIPE_BYTES = 1 << 20  # the pipe to the writer's process (Linux: F_SETPIPE_SZ; 64 KiB elsewhere)
#: items handed between two reads of the process's status pipe: it never fills (a full pipe
#: drops the newest status, and counts read later would be stale)
STATUS_EVERY = 64
#: The event kinds sprayarm knows (docs/protocol.md says what their columns hold); any
#: other short identifier is accepted too.
EVENT_KINDS = (
    "session_start",
    "session_end",
    "mode_change",
    "button",
    "parameter_change",
    "parameter_refused",
    "fault",
    "fault_reset",
    "scan",
    "spray_pass",
    "estop",
    "input_lost",
    "access_refused",
)
_KIND = re.compile(r"[a-z][a-z0-9_]{0,39}")
_OWN_KINDS = frozenset({"session_start", "session_end"})
JOINT_UNITS = ("rad", "m")
EXPORT_FORMATS = ("csv", "json")

_SCHEMA = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE sessions (
    id INTEGER PRIMARY KEY, started_at TEXT NOT NULL, t_s REAL NOT NULL DEFAULT 0.0, ended_t_s REAL,
    machine TEXT NOT NULL, robot TEXT NOT NULL, site TEXT NOT NULL, period_s REAL NOT NULL, seed INTEGER,
    host TEXT NOT NULL, sprayarm_version TEXT NOT NULL, joint_names TEXT NOT NULL, joint_units TEXT NOT NULL,
    parameters TEXT NOT NULL);
CREATE TABLE events (
    id INTEGER PRIMARY KEY, session_id INTEGER NOT NULL REFERENCES sessions(id), t_s REAL NOT NULL,
    kind TEXT NOT NULL, who TEXT NOT NULL, detail TEXT NOT NULL, old_value TEXT, new_value TEXT,
    data TEXT NOT NULL);
CREATE INDEX events_session_t ON events (session_id, t_s);
CREATE TABLE telemetry (
    id INTEGER PRIMARY KEY, session_id INTEGER NOT NULL REFERENCES sessions(id), t_s REAL NOT NULL,
    mode TEXT NOT NULL, q TEXT NOT NULL, q_set TEXT NOT NULL, valve_command TEXT NOT NULL,
    flow_lpm TEXT NOT NULL, pump_demand_lpm REAL, tracking_error_m REAL, angle_error_rad REAL,
    limited_by INTEGER NOT NULL, fault TEXT, jitter_s REAL);
CREATE INDEX telemetry_session_t ON telemetry (session_id, t_s);
CREATE TABLE inputs (
    id INTEGER PRIMARY KEY, session_id INTEGER NOT NULL REFERENCES sessions(id), t_s REAL NOT NULL,
    tick INTEGER NOT NULL, device TEXT NOT NULL, axes TEXT NOT NULL);
CREATE INDEX inputs_session_t ON inputs (session_id, t_s);
CREATE TABLE session_figures (
    session_id INTEGER PRIMARY KEY REFERENCES sessions(id), t_s REAL NOT NULL, ticks INTEGER,
    overruns INTEGER, jitter_p50_s REAL, jitter_p99_s REAL, jitter_max_s REAL,
    telemetry_dropped INTEGER NOT NULL);
"""
_TELEMETRY_COLUMNS = _child.TELEMETRY_COLUMNS
_EVENT_COLUMNS = _child.EVENT_COLUMNS
_INPUT_COLUMNS = _child.INPUT_COLUMNS
_OWN_EVENT = _child.OWN_EVENT


def _installed_version() -> str:
    try:
        return metadata.version("sprayarm")
    except metadata.PackageNotFoundError:
        return "unknown"


@dataclass(frozen=True, kw_only=True)
class SessionInfo:
    """What a session records at its start (the `sessions` table).

    machine: the machine backend ("sim", "canopen"); robot: its name; site: free text
    (tunnel, station, shift); period_s: the control period [s]; seed: of the simulated
    machine (None on a real one); joint_names, joint_units: the n joints and the unit of
    each ("rad" or "m"), shape (n,); parameters: the host parameters at the start (JSON).
    """

    machine: str
    robot: str
    period_s: float
    joint_names: tuple[str, ...]
    joint_units: tuple[str, ...]
    site: str = ""
    seed: int | None = None
    parameters: Mapping[str, Any] = field(default_factory=dict)
    host: str = field(default_factory=socket.gethostname)
    sprayarm_version: str = field(default_factory=_installed_version)

    def __post_init__(self) -> None:
        for name in ("machine", "robot", "site", "host", "sprayarm_version"):
            if not isinstance(getattr(self, name), str):
                raise InputError(f"session {name} {getattr(self, name)!r}: expected text")
        if not isinstance(self.period_s, int | float) or not (0.0 < self.period_s < math.inf):
            raise InputError(f"session period_s {self.period_s!r}: expected a positive number of seconds")
        if self.seed is not None and (not isinstance(self.seed, int) or isinstance(self.seed, bool)):
            raise InputError(f"session seed {self.seed!r}: expected an integer or None")
        if len(self.joint_names) != len(self.joint_units) or not self.joint_names:
            raise InputError(
                f"session joint_names {self.joint_names!r} and joint_units {self.joint_units!r}:"
                " expected one unit for each of the joints (at least one)"
            )
        bad = [unit for unit in self.joint_units if unit not in JOINT_UNITS]
        if bad:
            raise InputError(f"session joint_units {bad!r}: valid {', '.join(JOINT_UNITS)}")
        try:
            _json(dict(self.parameters))
        except (TypeError, ValueError) as err:
            raise InputError(f"session parameters: not JSON data ({err})") from None


@dataclass(frozen=True, kw_only=True)
class SessionFigures:
    """The session's summary figures, written by `ProtocolWriter.close`: control ticks,
    overruns (ticks that missed their period), the tick's period error (jitter) [s]."""

    ticks: int
    overruns: int
    jitter_p50_s: float
    jitter_p99_s: float
    jitter_max_s: float


_FIGURE_FIELDS = list(SessionFigures.__dataclass_fields__)


class TelemetryRow(NamedTuple):
    """One tick's telemetry: t_s [s since the session start], the mode's name, joint values
    q and setpoints q_set (n,) [rad, m], valve commands (n,) in [-1, 1], the joints' flows
    (n,) [L/min], the pump demand [L/min], tracking error [m], nozzle angle error [rad],
    limited_by (-1 none, 0..n-1 the joint, n the pump), the fault (None when there is
    none), jitter_s: the tick's period error [s]."""

    t_s: float
    mode: str
    q: FloatArray
    q_set: FloatArray
    valve_command: FloatArray
    flow_lpm: FloatArray
    pump_demand_lpm: float
    tracking_error_m: float
    angle_error_rad: float
    limited_by: int
    fault: str | None = None
    jitter_s: float = 0.0


class TelemetryRecord(NamedTuple):
    """A telemetry row as read back: its id, its session and the fields of TelemetryRow
    (a missing number is NaN)."""

    id: int
    session_id: int
    t_s: float
    mode: str
    q: FloatArray
    q_set: FloatArray
    valve_command: FloatArray
    flow_lpm: FloatArray
    pump_demand_lpm: float
    tracking_error_m: float
    angle_error_rad: float
    limited_by: int
    fault: str | None
    jitter_s: float


class Event(NamedTuple):
    """An event as read back; `data` holds the further fields given to `event`."""

    id: int
    session_id: int
    t_s: float
    kind: str
    who: str
    detail: str
    old_value: str | None
    new_value: str | None
    data: dict[str, Any]


class InputRecord(NamedTuple):
    """An operator input sample as read back: t_s [s], the controller's tick it arrived
    before, the device ("axes": six space-mouse or jog axes, "levers": one per joint) and
    its values."""

    id: int
    session_id: int
    t_s: float
    tick: int
    device: str
    values: FloatArray


@dataclass(frozen=True, kw_only=True)
class Session:
    """A session as read back: SessionInfo's fields, started_at (ISO 8601, UTC), ended_t_s
    [s] (None while it runs, or when its process was killed), and the figures and dropped
    telemetry rows written by `close` (None before)."""

    id: int
    started_at: str
    t_s: float
    ended_t_s: float | None
    machine: str
    robot: str
    site: str
    period_s: float
    seed: int | None
    host: str
    sprayarm_version: str
    joint_names: tuple[str, ...]
    joint_units: tuple[str, ...]
    parameters: dict[str, Any]
    figures: SessionFigures | None
    telemetry_dropped: int | None


_SESSION_COLUMNS = [
    name for name in Session.__dataclass_fields__ if name not in ("figures", "telemetry_dropped")
]


class WriterStatus(NamedTuple):
    """The writer's state: items waiting, rows committed, telemetry rows dropped, the last
    error of the disk (None when the last batch went through), whether its thread runs."""

    queued: int
    events_written: int
    telemetry_written: int
    telemetry_dropped: int
    error: str | None
    running: bool


def _json(value: Any) -> str:
    """JSON text; NaN and infinities become null, numpy values plain numbers and lists."""

    def plain(item: Any) -> Any:
        if isinstance(item, np.ndarray | np.generic):
            return item.tolist()
        raise TypeError(f"{type(item).__name__} {item!r} is not JSON data")

    def finite(item: Any) -> Any:
        if isinstance(item, float) and not math.isfinite(item):
            return None
        if isinstance(item, dict):
            return {key: finite(v) for key, v in item.items()}
        if isinstance(item, list | tuple):
            return [finite(v) for v in item]
        return item

    try:
        return json.dumps(value, default=plain, allow_nan=False)
    except ValueError:
        return json.dumps(finite(json.loads(json.dumps(value, default=plain))), allow_nan=False)


def _schema_of(db: sqlite3.Connection, path: Path) -> bool:
    """True for a sprayarm protocol, False for an empty database; InputError otherwise."""
    try:
        application_id = db.execute("PRAGMA application_id").fetchone()[0]
        version = db.execute("PRAGMA user_version").fetchone()[0]
        tables = db.execute("SELECT count(*) FROM sqlite_master").fetchone()[0]
    except sqlite3.DatabaseError as err:
        raise InputError(f"{path}: not a sprayarm protocol: {err}") from None
    if application_id == 0 and version == 0 and tables == 0:
        return False
    if application_id != APPLICATION_ID:
        raise InputError(f"{path}: not a sprayarm protocol (a SQLite database of another schema)")
    if version != SCHEMA_VERSION:
        raise InputError(
            f"{path}: a sprayarm protocol of schema version {version}; this sprayarm reads version"
            f" {SCHEMA_VERSION}"
        )
    return True


class ProtocolWriter:
    """Record a session into the protocol database at `path` (created when missing, a new
    session appended otherwise). InputError, before the session starts, when the file
    cannot be written or is not a sprayarm protocol. Module docstring: the writer's
    process, the commits and what is dropped; close() (or the `with` block) ends the
    session. The methods may be called from several threads."""

    def __init__(
        self,
        path: str | Path,
        *,
        session: SessionInfo,
        queue_size: int = QUEUE_SIZE,
        event_backlog: int = EVENT_BACKLOG,
    ) -> None:
        if not (isinstance(queue_size, int) and isinstance(event_backlog, int) and queue_size >= 1):
            raise InputError(f"queue_size {queue_size!r}: expected an integer of at least 1")
        if event_backlog < queue_size:
            raise InputError(f"event_backlog {event_backlog!r}: expected at least queue_size {queue_size}")
        self.path = Path(path)
        self._joints = len(session.joint_names)
        self._queue_size, self._event_backlog = queue_size, event_backlog
        db = self._open()
        try:
            self.session_id = self._start(db, session)
        finally:
            db.close()
        self._t0 = time.monotonic()
        self._lock = threading.Lock()
        self._closed = False
        self._dropped = 0
        self._accepted = [0, 0, 0]  # events, telemetry rows, inputs handed to the process
        self._status: tuple[Any, ...] = (0, 0, 0, None, None)  # the process's newest status
        self._status_buffer = bytearray()
        self._outbox = bytearray()  # frames not yet taken by the pipe
        self._process, self._items_fd, self._status_fd = self._spawn()
        self._finalizer = weakref.finalize(self, _abandon, self._process, self._items_fd, self._status_fd)

    def _open(self) -> sqlite3.Connection:
        if self.path.is_dir():
            raise InputError(f"{self.path}: a folder; the protocol is a file")
        try:
            db = sqlite3.connect(self.path, timeout=BUSY_TIMEOUT_S, isolation_level=None)
        except sqlite3.Error as err:
            raise InputError(f"{self.path}: cannot be opened for writing: {err}") from None
        try:
            created = not _schema_of(db, self.path)
            if db.execute("PRAGMA journal_mode=WAL").fetchone()[0] != "wal":
                raise InputError(f"{self.path}: cannot be written in WAL mode")
            db.execute("PRAGMA synchronous=FULL")
            db.execute("PRAGMA foreign_keys=ON")
            if created:
                db.execute("BEGIN IMMEDIATE")
                for statement in _SCHEMA.split(";"):
                    if statement.strip():
                        db.execute(statement)
                meta = {
                    "format": "sprayarm protocol",
                    "schema_version": str(SCHEMA_VERSION),
                    "sprayarm_version": _installed_version(),
                    "created_at": datetime.now(UTC).isoformat(timespec="milliseconds"),
                }
                db.executemany("INSERT INTO meta VALUES (?, ?)", meta.items())
                db.execute(f"PRAGMA application_id={APPLICATION_ID}")
                db.execute(f"PRAGMA user_version={SCHEMA_VERSION}")
                db.execute("COMMIT")
        except sqlite3.Error as err:
            db.close()
            raise InputError(f"{self.path}: cannot be written: {err}") from None
        except InputError:
            db.close()
            raise
        return db

    def _start(self, db: sqlite3.Connection, info: SessionInfo) -> int:
        row = (
            datetime.now(UTC).isoformat(timespec="milliseconds"),
            info.machine,
            info.robot,
            info.site,
            float(info.period_s),
            info.seed,
            info.host,
            info.sprayarm_version,
            _json(list(info.joint_names)),
            _json(list(info.joint_units)),
            _json(dict(info.parameters)),
        )
        try:
            db.execute("BEGIN IMMEDIATE")
            cursor = db.execute(
                "INSERT INTO sessions (started_at, machine, robot, site, period_s, seed, host,"
                " sprayarm_version, joint_names, joint_units, parameters) VALUES (?,?,?,?,?,?,?,?,?,?,?)",
                row,
            )
            session_id = int(cursor.lastrowid or 0)
            db.execute(_OWN_EVENT, (session_id, 0.0, "session_start"))
            db.execute("COMMIT")
        except sqlite3.Error as err:
            raise InputError(f"{self.path}: cannot be written: {err}") from None
        return session_id

    def _spawn(self) -> tuple[subprocess.Popen[bytes], int, int]:
        """The writer's process (runtime._protocol_writer), fed through a pipe."""
        items_read, items_write = os.pipe()
        status_read, status_write = os.pipe()
        with contextlib.suppress(OSError, AttributeError):  # Linux: room for seconds of items
            fcntl.fcntl(items_write, fcntl.F_SETPIPE_SZ, PIPE_BYTES)  # type: ignore[attr-defined]
        chunk = max(1, min(TELEMETRY_CHUNK, self._queue_size // 2))  # telemetry rows a commit takes
        settings = (self.session_id, chunk, TELEMETRY_COMMIT_S, BUSY_TIMEOUT_S, RETRY_MAX_S)
        command = [sys.executable, "-I", "-S", str(_child.__file__), str(items_read), str(status_write),
                   str(self.path), *map(repr, settings)]  # fmt: skip
        try:
            process = subprocess.Popen(command, pass_fds=(items_read, status_write), stdin=subprocess.DEVNULL)
        except OSError as err:
            for fd in (items_read, items_write, status_read, status_write):
                os.close(fd)
            raise SprayarmError(f"{self.path}: the protocol writer's process cannot start: {err}") from err
        os.close(items_read)
        os.close(status_write)
        os.set_blocking(items_write, False)
        os.set_blocking(status_read, False)
        return process, items_write, status_read

    # -- the caller's side: check, hand to the process, return -----------------------------

    def event(
        self,
        t_s: float,
        kind: str,
        *,
        who: str = "",
        detail: str = "",
        old_value: object = None,
        new_value: object = None,
        **fields: Any,
    ) -> None:
        """Record an event at t_s [s since the session start]: kind (a short identifier,
        EVENT_KINDS), who caused it, a detail text, old and new value (parameter changes;
        text, other values as JSON), any further fields as the JSON object `data`. Never
        dropped; waits only when `event_backlog` events wait (module docstring)."""
        if not isinstance(kind, str) or not _KIND.fullmatch(kind) or kind in _OWN_KINDS:
            raise InputError(
                f"event kind {kind!r}: expected a short identifier (a-z, 0-9, _; 1 to 40 characters),"
                " not session_start or session_end (the writer's own)"
            )
        try:
            time_s = float(t_s)
        except (TypeError, ValueError):
            time_s = math.nan
        if not math.isfinite(time_s):
            raise InputError(f"event {kind} t_s {t_s!r}: expected a finite number of seconds")
        if not isinstance(who, str) or not isinstance(detail, str):
            raise InputError(f"event {kind}: who {who!r} and detail {detail!r} must be text")
        try:
            values = [v if v is None or isinstance(v, str) else _json(v) for v in (old_value, new_value)]
            data = _json(fields) if fields else "{}"
        except TypeError as err:
            raise InputError(f"event {kind}: {err}") from None
        self._hand(0, ("e", time_s, kind, who, detail, values[0], values[1], data))

    def input(self, t_s: float, tick: int, device: str, values: Any) -> None:
        """Record one operator input sample (module docstring): t_s [s], the tick, the
        device name and its values (a few numbers in [-1, 1], NaN and inf kept as null).
        Never dropped; waits only when `event_backlog` samples wait."""
        try:
            axes = _child.float_list(np.asarray(values, float).tolist())
            item = ("i", float(t_s), int(tick), str(device), axes)
        except (TypeError, ValueError) as err:
            raise InputError(f"input at {t_s!r} s: {err}") from None
        if not math.isfinite(item[1]):
            raise InputError(f"input t_s {t_s!r}: expected a finite number of seconds")
        self._hand(2, item)

    def telemetry(self, row: TelemetryRow) -> None:
        """Record one tick's telemetry (TelemetryRow, its arrays copied); dropped and counted
        when `queue_size` rows wait."""
        n, joint_values = self._joints, self._joint_values
        try:
            t_s = float(row.t_s)
            item = (
                "t",
                t_s,
                str(row.mode),
                joint_values("q", row.q, n),
                joint_values("q_set", row.q_set, n),
                joint_values("valve_command", row.valve_command, n),
                joint_values("flow_lpm", row.flow_lpm, n),
                float(row.pump_demand_lpm),
                float(row.tracking_error_m),
                float(row.angle_error_rad),
                int(row.limited_by),
                None if row.fault is None else str(row.fault),
                float(row.jitter_s),
            )
        except (TypeError, ValueError, AttributeError) as err:
            raise InputError(f"telemetry row {row!r:.80}: {err}") from None
        if not math.isfinite(t_s):
            raise InputError(f"telemetry t_s {t_s!r}: expected a finite number of seconds")
        self._hand(1, item)

    @staticmethod
    def _joint_values(name: str, values: Any, n: int) -> list[float]:
        """A copy of the (n,) values, as a list (the caller may reuse its array)."""
        if type(values) is not np.ndarray or values.dtype != np.float64:
            values = np.asarray(values, dtype=np.float64)
        if values.shape != (n,):
            raise ValueError(f"{name} of shape {values.shape}, expected ({n},)")
        return values.tolist()  # type: ignore[no-any-return]

    def _hand(self, kind: int, item: tuple[Any, ...]) -> None:
        """The item to the process: a telemetry row (kind 1) dropped when `queue_size` rows
        wait, an event (0) or input (2) held until fewer than `event_backlog` of its kind
        wait (or the process is gone: then it is kept, never sent)."""
        limit = self._queue_size if kind == 1 else self._event_backlog
        with self._lock:
            self._check_open()
            if self._accepted[kind] - self._status[kind] >= limit or sum(self._accepted) % STATUS_EVERY == 0:
                self._read_status()
            if kind == 1:
                if self._accepted[1] - self._status[1] >= limit:
                    self._dropped += 1
                    return
            else:
                while self._accepted[kind] - self._status[kind] >= limit and self._process.poll() is None:
                    self._lock.release()
                    try:
                        select.select([self._status_fd], [], [], 0.1)
                    finally:
                        self._lock.acquire()
                    self._read_status()
                    self._send()
            self._accepted[kind] += 1
            self._outbox += _child.frame(item)
            self._send()

    def _send(self) -> None:
        """As much of the outbox as the pipe takes now (the lock held)."""
        if not self._outbox:
            return
        try:
            written = os.write(self._items_fd, self._outbox)
        except BlockingIOError:
            return
        except (BrokenPipeError, OSError):  # the process is gone; close() says why
            return
        del self._outbox[:written]

    def _read_status(self) -> None:
        """The process's newest status from its pipe (the lock held)."""
        try:
            while data := os.read(self._status_fd, 1 << 16):
                self._status_buffer += data
        except (BlockingIOError, OSError):
            pass
        reports = _child.frames(self._status_buffer)
        if reports:
            self._status = reports[-1]

    def _check_open(self) -> None:
        if self._closed:
            raise SprayarmError(f"{self.path}: session {self.session_id} is closed; open a new writer")

    def status(self) -> WriterStatus:
        """The writer's state now (WriterStatus)."""
        with self._lock:
            self._send()
            self._read_status()
            events, rows, inputs, error, failure = self._status
            queued = sum(self._accepted) - events - rows - inputs
            running = self._process.poll() is None
            dropped = self._dropped
        return WriterStatus(max(queued, 0), events, rows, dropped, failure or error, running)

    def close(self, *, t_s: float | None = None, figures: SessionFigures | None = None) -> None:
        """End the session at t_s [s] (by default the writer's clock since it started the
        session): write what waits, the session_end event, `sessions.ended_t_s` and the
        session's figures, then close the file. Waits for the disk; idempotent. Raises
        SprayarmError when the writer's process failed (a defect: what it had not written
        is lost)."""
        end_s = time.monotonic() - self._t0 if t_s is None else t_s
        if not isinstance(end_s, int | float) or not math.isfinite(end_s):
            raise InputError(f"close t_s {t_s!r}: expected a finite number of seconds")
        numbers: tuple[Any, ...] = (None,) * 5
        if figures is not None:
            try:
                numbers = (
                    int(figures.ticks),
                    int(figures.overruns),
                    float(figures.jitter_p50_s),
                    float(figures.jitter_p99_s),
                    float(figures.jitter_max_s),
                )
            except (TypeError, ValueError, AttributeError) as err:
                raise InputError(f"close figures {figures!r}: {err}") from None
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._accepted[0] += 1  # session_end
            self._outbox += _child.frame(("end", float(end_s), numbers, self._dropped))
            os.set_blocking(self._items_fd, True)
            with contextlib.suppress(BrokenPipeError, OSError):
                while self._outbox:
                    del self._outbox[: os.write(self._items_fd, self._outbox)]
            os.close(self._items_fd)
            self._process.wait()
            os.set_blocking(self._status_fd, False)
            self._read_status()
            os.close(self._status_fd)
            self._finalizer.detach()
        failure = self._status[4]
        if self._process.returncode != 0 or failure is not None:
            why = failure or f"its process ended with {self._process.returncode}"
            raise SprayarmError(
                f"{self.path}: the protocol writer failed ({why}); session {self.session_id}"
                " lacks what was handed to it after the failure"
            )

    def __enter__(self) -> ProtocolWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _abandon(process: subprocess.Popen[bytes], items_fd: int, status_fd: int) -> None:
    """A writer dropped without close(): its pipe closed, so that its process commits what
    it has and ends (the session keeps no end, as after a kill)."""
    for fd in (items_fd, status_fd):
        with contextlib.suppress(OSError):
            os.close(fd)
    with contextlib.suppress(Exception):
        process.wait(timeout=10.0)


# -- reading ---------------------------------------------------------------------------------


def _number(value: float | None) -> float:
    return math.nan if value is None else float(value)


class ProtocolReader:
    """Read a protocol database, opened read-only (also while a writer records into it:
    it sees what is committed). InputError naming the file when it is missing, not a
    SQLite database, not a sprayarm protocol or of another schema version."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise InputError(f"{self.path}: no such protocol file")
        if self.path.stat().st_size == 0:
            raise InputError(f"{self.path}: not a sprayarm protocol (an empty file)")
        try:
            self._db = sqlite3.connect(f"{self.path.resolve().as_uri()}?mode=ro", uri=True)
        except sqlite3.Error as err:
            raise InputError(f"{self.path}: cannot be opened: {err}") from None
        try:
            if not _schema_of(self._db, self.path):
                raise InputError(f"{self.path}: not a sprayarm protocol (an empty database)")
        except InputError:
            self._db.close()
            raise

    def _json(self, text: str) -> Any:
        try:
            return json.loads(text)
        except (TypeError, ValueError):
            raise InputError(f"{self.path}: not JSON where the schema has JSON: {text!r:.60}") from None

    def _array(self, text: str) -> FloatArray:
        return np.array(self._json(text), dtype=np.float64)  # null (a NaN written) -> NaN

    def _rows(self, sql: str, arguments: Sequence[Any] = ()) -> Iterator[tuple[Any, ...]]:
        try:
            yield from self._db.execute(sql, arguments)
        except sqlite3.Error as err:
            raise InputError(f"{self.path}: cannot be read: {err}") from None

    @staticmethod
    def _where(session_id: int | None, kind: str | None = None) -> tuple[str, list[Any]]:
        clauses, arguments = [], []
        for column, value in (("session_id", session_id), ("kind", kind)):
            if value is not None:
                clauses.append(f"{column} = ?")
                arguments.append(value)
        return (" WHERE " + " AND ".join(clauses) if clauses else ""), arguments

    def sessions(self) -> list[Session]:
        """Every session, oldest first."""
        found = []
        for row in self._rows(
            f"SELECT {', '.join('s.' + name for name in _SESSION_COLUMNS)}, f.session_id,"
            f" {', '.join(_FIGURE_FIELDS)}, telemetry_dropped"
            " FROM sessions s LEFT JOIN session_figures f ON f.session_id = s.id ORDER BY s.id"
        ):
            record = dict(zip(_SESSION_COLUMNS, row, strict=False))
            for name in ("joint_names", "joint_units"):
                record[name] = tuple(self._json(record[name]))
            record["parameters"] = self._json(record["parameters"])
            ticks, overruns, p50, p99, top = row[len(record) + 1 : -1]
            figures = SessionFigures(
                ticks=ticks,
                overruns=overruns,
                jitter_p50_s=_number(p50),
                jitter_p99_s=_number(p99),
                jitter_max_s=_number(top),
            )
            found.append(
                Session(
                    **record,
                    figures=None if row[len(record)] is None else figures,
                    telemetry_dropped=row[-1],
                )
            )
        return found

    def events(self, session_id: int | None = None, kind: str | None = None) -> list[Event]:
        """The events (of one session, of one kind), in the order they were queued."""
        where, arguments = self._where(session_id, kind)
        sql = f"SELECT id, {_EVENT_COLUMNS} FROM events{where} ORDER BY id"
        return [Event._make((*row[:8], self._json(row[8]))) for row in self._rows(sql, arguments)]

    def inputs(self, session_id: int | None = None) -> list[InputRecord]:
        """The operator input samples (of one session), in the order they arrived."""
        where, arguments = self._where(session_id)
        sql = f"SELECT id, {_INPUT_COLUMNS} FROM inputs{where} ORDER BY id"
        return [InputRecord._make((*row[:5], self._array(row[5]))) for row in self._rows(sql, arguments)]

    def iter_telemetry(self, session_id: int | None = None) -> Iterator[TelemetryRecord]:
        """The telemetry rows (of one session) in the order they were queued, one at a time."""
        where, arguments = self._where(session_id)
        for row in self._rows(
            f"SELECT id, {_TELEMETRY_COLUMNS} FROM telemetry{where} ORDER BY id", arguments
        ):
            yield TelemetryRecord._make(
                (
                    *row[:4],
                    *(self._array(text) for text in row[4:8]),
                    *(_number(value) for value in row[8:11]),
                    *row[11:13],
                    _number(row[13]),
                )
            )

    def telemetry(self, session_id: int | None = None) -> list[TelemetryRecord]:
        """The telemetry rows (of one session) as a list (iter_telemetry for long sessions)."""
        return list(self.iter_telemetry(session_id))

    def close(self) -> None:
        """Close the file (idempotent)."""
        self._db.close()

    def __enter__(self) -> ProtocolReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# -- export ----------------------------------------------------------------------------------

_ARRAYS = {
    "q": "q_{i}{unit}",
    "q_set": "q_set_{i}{unit}",
    "valve_command": "valve_command_{i}",
    "flow_lpm": "flow_{i}_lpm",
}


def _cell(value: Any) -> Any:
    """A CSV cell: empty for a missing value or NaN, JSON for lists and mappings."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if isinstance(value, dict | list | tuple):
        return _json(value)
    return value


def _plain(value: Any) -> Any:
    """A JSON value: NaN as null, arrays as lists."""
    if isinstance(value, np.ndarray):
        return [None if not math.isfinite(v) else v for v in value.tolist()]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _session_record(session: Session) -> dict[str, Any]:
    record = {name: getattr(session, name) for name in _SESSION_COLUMNS}
    figures = asdict(session.figures) if session.figures is not None else dict.fromkeys(_FIGURE_FIELDS)
    return {**record, **figures, "telemetry_dropped": session.telemetry_dropped}


def _joint_headers(sessions: Sequence[Session]) -> dict[str, list[str]]:
    """The CSV columns of each telemetry array: one per joint, q_3_m when every session's
    joint 3 is prismatic, q_3 when the sessions differ (their joint_units say)."""
    n = max((len(s.joint_units) for s in sessions), default=0)
    suffixes = []
    for i in range(n):
        units = {s.joint_units[i] for s in sessions if i < len(s.joint_units)}
        suffixes.append(f"_{units.pop()}" if len(units) == 1 else "")
    return {name: [form.format(i=i, unit=suffixes[i]) for i in range(n)] for name, form in _ARRAYS.items()}


def export(reader: ProtocolReader, folder: str | Path, *, fmt: str = "csv") -> dict[str, Path]:
    """Write the sessions (with their figures), events, telemetry and input samples of the
    protocol into `folder` (which must exist), as sessions.csv, events.csv, telemetry.csv
    (arrays one column per joint, units in the headers), inputs.csv (values as a JSON
    list), or as one JSON file per table (a list of objects, arrays as lists, NaN as
    null). Returns {table: path}."""
    if fmt not in EXPORT_FORMATS:
        raise InputError(f"export format {fmt!r}: valid {', '.join(EXPORT_FORMATS)}")
    folder = Path(folder)
    sessions = reader.sessions()
    tables: dict[str, tuple[list[str], Iterator[dict[str, Any]]]] = {
        "sessions": (
            [*_SESSION_COLUMNS, *_FIGURE_FIELDS, "telemetry_dropped"],
            (_session_record(s) for s in sessions),
        ),
        "events": (list(Event._fields), (e._asdict() for e in reader.events())),
        "telemetry": (list(TelemetryRecord._fields), (t._asdict() for t in reader.iter_telemetry())),
        "inputs": (list(InputRecord._fields), (i._asdict() for i in reader.inputs())),
    }
    headers = _joint_headers(sessions)
    paths: dict[str, Path] = {}
    for table, (columns, records) in tables.items():
        path = paths.setdefault(table, folder / f"{table}.{fmt}")
        with path.open("w", encoding="utf-8", newline="") as file:
            if fmt == "json":
                _write_json(file, records)
            else:
                _write_csv(file, columns, records, headers if table == "telemetry" else {})
    return paths


def _write_json(file: Any, records: Iterator[dict[str, Any]]) -> None:
    file.write("[")
    for count, record in enumerate(records):
        file.write(",\n" if count else "\n")
        file.write(json.dumps({key: _plain(value) for key, value in record.items()}, allow_nan=False))
    file.write("\n]\n")


def _write_csv(
    file: Any, columns: list[str], records: Iterator[dict[str, Any]], arrays: Mapping[str, list[str]]
) -> None:
    writer = csv.writer(file)
    writer.writerow([header for name in columns for header in arrays.get(name, [name])])
    for record in records:
        cells = []
        for name in columns:
            if name in arrays:
                values = record[name].tolist()
                cells += [_cell(v) for v in values] + [""] * (len(arrays[name]) - len(values))
            else:
                cells.append(_cell(record[name]))
        writer.writerow(cells)
