"""The protocol writer's own process: it reads the session's items from a pipe and commits
them into the protocol database (runtime.protocol.ProtocolWriter starts it and feeds it).

It runs as a script of the standard library only (`python -I -S this_file ...`): no
sprayarm, no NumPy, started in tens of milliseconds, and a process of its own, so that
its Python work never holds the interpreter lock of the controller's tick (a writer
thread in the tick's process delayed ticks by a millisecond and more; docs/protocol.md).

Items come as frames: a 4-byte little-endian length, then `marshal` data of a tuple:
  ("e", t_s, kind, who, detail, old_value, new_value, data)   an event (texts encoded)
  ("t", t_s, mode, q, q_set, valve_command, flow_lpm, pump_demand_lpm, tracking_error_m,
        angle_error_rad, limited_by, fault, jitter_s)          a telemetry row (lists)
  ("i", t_s, tick, device, axes)                              an input sample (JSON text)
  ("end", t_s, (ticks, overruns, p50, p99, max), dropped)      the session's end
Events are committed as soon as they are read (`synchronous=FULL`), telemetry rows in
chunks at least every `commit_s` (`synchronous=NORMAL`), inputs with them, the end once
nothing else waits. After each commit, and while a batch is retried, the process writes
its status to the status pipe in the same framing: (events_written, telemetry_written,
inputs_written, error or None, failure or None). At the end of its input (the end item, or
the feeding process gone: its pipe closed) it commits what it holds and exits; a session
whose process was killed keeps no session_end. SIGINT is ignored: a Ctrl-C in a terminal
reaches the whole process group, and the controller, not this process, ends the session.
"""

from __future__ import annotations

import contextlib
import json
import marshal
import math
import os
import select
import signal
import sqlite3
import struct
import sys
import time
from typing import Any

HEADER = struct.Struct("<I")
TELEMETRY_COLUMNS = (
    "session_id, t_s, mode, q, q_set, valve_command, flow_lpm, pump_demand_lpm, tracking_error_m,"
    " angle_error_rad, limited_by, fault, jitter_s"
)
EVENT_COLUMNS = "session_id, t_s, kind, who, detail, old_value, new_value, data"
INPUT_COLUMNS = "session_id, t_s, tick, device, axes"
OWN_EVENT = f"INSERT INTO events ({EVENT_COLUMNS}) VALUES (?, ?, ?, '', '', NULL, NULL, '{{}}')"
Item = tuple[Any, ...]
ORPHAN_RETRY_S = 10.0  # [s] how long a batch is retried once the feeding process is gone


def frame(item: tuple[Any, ...]) -> bytes:
    """One item as a frame of the pipe."""
    data = marshal.dumps(item)
    return HEADER.pack(len(data)) + data


def frames(buffer: bytearray) -> list[tuple[Any, ...]]:
    """The complete frames at the start of buffer, removed from it (a cut frame stays)."""
    items, at, size = [], 0, len(buffer)
    while at + HEADER.size <= size:
        (length,) = HEADER.unpack_from(buffer, at)
        if at + HEADER.size + length > size:
            break
        items.append(marshal.loads(bytes(buffer[at + HEADER.size : at + HEADER.size + length])))
        at += HEADER.size + length
    del buffer[:at]
    return items


def float_list(values: list[float]) -> str:
    """JSON text of a list of numbers; NaN and infinities become null."""
    text = json.dumps(values)
    if "N" in text or "I" in text:  # NaN, Infinity
        text = json.dumps([v if math.isfinite(v) else None for v in values])
    return text


class Writer:
    """The commits of one session (module docstring)."""

    def __init__(self, db: sqlite3.Connection, session_id: int, status_fd: int, *, chunk: int,
                 commit_s: float, retry_max_s: float) -> None:  # fmt: skip
        self.db, self.session_id, self.status_fd = db, session_id, status_fd
        self.chunk, self.commit_s, self.retry_max_s = chunk, commit_s, retry_max_s
        self.events: list[tuple[Any, ...]] = []
        self.rows: list[tuple[Any, ...]] = []  # telemetry, in order
        self.inputs: list[tuple[Any, ...]] = []
        self.end: tuple[Any, ...] | None = None
        self.written = [0, 0, 0]  # events, telemetry rows, inputs
        self.error: str | None = None
        self.synchronous = "FULL"
        self.due: float | None = None  # when the oldest waiting row must be committed
        self.orphan = False  # the feeding process is gone

    def take(self, item: tuple[Any, ...]) -> None:
        kind = item[0]
        if kind == "e":
            self.events.append(item)
        elif kind == "t":
            if not self.rows:
                self.due = time.monotonic() + self.commit_s
            self.rows.append(item)
        elif kind == "i":
            self.inputs.append(item)
        elif kind == "end":
            self.end = item
        else:
            raise ValueError(f"unknown item {kind!r}")

    def urgent(self) -> bool:
        return bool(
            self.events
            or self.end is not None
            or len(self.rows) >= self.chunk
            or (self.rows and self.due is not None and time.monotonic() >= self.due)
            or (self.orphan and (self.rows or self.inputs))
        )

    def waiting(self) -> bool:
        return bool(self.events or self.rows or self.inputs or self.end is not None)

    def commit_batch(self) -> None:
        """Every event, a chunk of rows with every input, the end once no row waits."""
        events, self.events = self.events, []
        rows, self.rows = self.rows[: self.chunk], self.rows[self.chunk :]
        inputs, self.inputs = self.inputs, []
        end = self.end if not self.rows else None
        if end is not None:
            self.end = None
        self.due = time.monotonic() + self.commit_s if self.rows else None
        self._write(events, rows, inputs, end)

    def _write(
        self, events: list[Any], rows: list[Any], inputs: list[Any], end: tuple[Any, ...] | None
    ) -> None:
        pause, given_up_at = 0.01, None
        while True:
            try:
                self._commit(events, rows, inputs, end)
                self.error = None
                self.report()
                return
            except sqlite3.Error as err:
                self.error = f"{type(err).__name__}: {err}"
                with contextlib.suppress(sqlite3.Error):
                    self.db.execute("ROLLBACK")
                self.report()
                if self.orphan:
                    given_up_at = given_up_at or time.monotonic() + ORPHAN_RETRY_S
                    if time.monotonic() > given_up_at:
                        raise
                time.sleep(pause)
                pause = min(2.0 * pause, self.retry_max_s)

    def _commit(
        self, events: list[Any], rows: list[Any], inputs: list[Any], end: tuple[Any, ...] | None
    ) -> None:
        sid, db = self.session_id, self.db
        if not (events or rows or inputs or end):
            return
        synchronous = "FULL" if events or end else "NORMAL"
        if synchronous != self.synchronous:
            db.execute(f"PRAGMA synchronous={synchronous}")
            self.synchronous = synchronous
        db.execute("BEGIN IMMEDIATE")
        db.executemany(
            f"INSERT INTO events ({EVENT_COLUMNS}) VALUES (?,?,?,?,?,?,?,?)",
            [(sid, *item[1:]) for item in events],
        )
        db.executemany(
            f"INSERT INTO telemetry ({TELEMETRY_COLUMNS}) VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?)",
            [self._encoded(item) for item in rows],
        )
        db.executemany(
            f"INSERT INTO inputs ({INPUT_COLUMNS}) VALUES (?,?,?,?,?)", [(sid, *item[1:]) for item in inputs]
        )
        if end is not None:
            _, t_s, numbers, dropped = end
            db.execute(OWN_EVENT, (sid, t_s, "session_end"))
            db.execute("UPDATE sessions SET ended_t_s = ? WHERE id = ?", (t_s, sid))
            db.execute("INSERT INTO session_figures VALUES (?,?,?,?,?,?,?,?)", (sid, t_s, *numbers, dropped))
        db.execute("COMMIT")
        self.written[0] += len(events) + (end is not None)
        self.written[1] += len(rows)
        self.written[2] += len(inputs)

    def _encoded(self, item: tuple[Any, ...]) -> tuple[Any, ...]:
        _, t_s, mode, q, q_set, valve, flow, pump, tracking, angle, limited_by, fault, jitter = item
        arrays = (float_list(q), float_list(q_set), float_list(valve), float_list(flow))
        return (self.session_id, t_s, mode, *arrays, pump, tracking, angle, limited_by, fault, jitter)

    def report(self, failure: str | None = None) -> None:
        """The status, to the feeding process (skipped when its pipe is full or gone: it
        reads the newest status only)."""
        with contextlib.suppress(OSError):  # BlockingIOError, BrokenPipeError
            os.write(self.status_fd, frame((*self.written, self.error, failure)))


def run(items_fd: int, status_fd: int, path: str, session_id: int, *, chunk: int, commit_s: float,
        busy_timeout_s: float, retry_max_s: float) -> int:  # fmt: skip
    """Write the session's items until the end item or the end of the pipe (module
    docstring); 0, or 1 after a defect (reported as the status's failure)."""
    os.set_blocking(status_fd, False)
    db = sqlite3.connect(path, timeout=busy_timeout_s, isolation_level=None)
    writer = Writer(db, session_id, status_fd, chunk=chunk, commit_s=commit_s, retry_max_s=retry_max_s)
    buffer = bytearray()
    try:
        db.execute("PRAGMA synchronous=FULL")
        db.execute("PRAGMA foreign_keys=ON")
        finished = False
        while not finished:
            if not writer.orphan and not writer.urgent():
                timeout = None if writer.due is None else max(0.0, writer.due - time.monotonic())
                readable, _, _ = select.select([items_fd], [], [], timeout)
                if readable:
                    data = os.read(items_fd, 1 << 20)
                    if data:
                        buffer += data
                        for item in frames(buffer):
                            writer.take(item)
                    else:
                        writer.orphan = writer.end is None
                        finished = True
            ended = writer.end is not None
            while writer.urgent():
                writer.commit_batch()
            if ended and writer.end is None and not writer.waiting():
                return 0
            if finished:
                while writer.waiting():
                    writer.commit_batch()
        return 0
    except BaseException as err:  # a defect: reported, then the exit status says it
        writer.report(failure=repr(err))
        return 1
    finally:
        with contextlib.suppress(sqlite3.Error):
            db.close()


def main(argv: list[str]) -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    items_fd, status_fd, path, session_id, chunk, commit_s, busy_s, retry_s = argv
    return run(
        int(items_fd), int(status_fd), path, int(session_id), chunk=int(chunk), commit_s=float(commit_s),
        busy_timeout_s=float(busy_s), retry_max_s=float(retry_s),
    )  # fmt: skip


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
