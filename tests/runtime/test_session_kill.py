"""A whole live session killed with SIGKILL in its middle leaves a protocol that passes
SQLite's integrity check, holds every event up to its last committed telemetry, in the
order of an uninterrupted session, and replays to its last row; a finished session (the
built-in operator's, with its measuring run and the automatic mode on the measured wall)
replays to 0 deviation."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sprayarm.runtime.replay import replay
from sprayarm.runtime.session import BUILT_IN_DURATION_S, run_headless

EVENT_COLUMNS = "kind, who, t_s, detail, old_value, new_value"
KILL_AFTER_S = 7.0  # session time of the newest committed telemetry row at the kill: manual mode


def events(path: Path) -> list[tuple[object, ...]]:
    """The session's events but its overruns (a paced session records those of the wall
    clock; the reference, ticked as fast as it goes, has none)."""
    with sqlite3.connect(path) as db:
        query = f"SELECT {EVENT_COLUMNS} FROM events WHERE kind != 'overrun' ORDER BY id"
        return db.execute(query).fetchall()


def newest_row_s(path: Path) -> float:
    if not path.exists():
        return -1.0
    try:
        with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as db:
            value = db.execute("SELECT max(t_s) FROM telemetry").fetchone()[0]
    except sqlite3.Error:
        return -1.0
    return -1.0 if value is None else float(value)


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same built-in session, not killed (ticked as fast as it goes: the same ticks)."""
    out = tmp_path_factory.mktemp("reference")
    run_headless(BUILT_IN_DURATION_S, out, paced=False)
    return out / "protocol.sqlite"


def test_a_finished_session_replays_exactly(reference: Path, tmp_path: Path) -> None:
    summary = replay(reference, tmp_path / "replay")
    assert summary["reproduced"] and summary["max_deviation"] == 0.0
    assert summary["rows_compared"] == summary["recorded_rows"] == round(BUILT_IN_DURATION_S * 100)
    kinds = {kind for kind, *_ in events(reference)}
    assert {"mode_change", "button", "parameter_change", "spray_pass", "session_end"} <= kinds
    assert {"measuring_started", "scan_started", "scan", "measuring_stopped"} <= kinds
    with sqlite3.connect(reference) as db:
        (scan,) = db.execute("SELECT detail, data FROM events WHERE kind = 'scan'").fetchall()
        modes = [new for (new,) in db.execute("SELECT new_value FROM events WHERE kind = 'mode_change'")]
        automatic = db.execute("SELECT count(*) FROM telemetry WHERE mode = 'automatic'").fetchone()[0]
    assert '"completed": true' in scan[1] and "measurements valid" in scan[0]
    assert modes[-1] == "automatic" and automatic > 400  # 5 s of the automatic mode, at 100 Hz


def test_a_session_killed_in_its_middle_keeps_its_protocol(reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "killed"
    database = out / "protocol.sqlite"
    argv = ["demo", "--headless", "--duration", "20", "--out", str(out)]
    code = f"from sprayarm.cli import main; raise SystemExit(main({argv!r}))"
    process = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 600  # the first run may compile the kernels
        while newest_row_s(database) < KILL_AFTER_S:
            assert process.poll() is None, "the session ended before the kill"
            assert time.monotonic() < deadline, "the session did not reach the kill time"
            time.sleep(0.05)
        os.kill(process.pid, signal.SIGKILL)
        process.wait(timeout=30)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == -signal.SIGKILL
    with sqlite3.connect(database) as db:
        assert db.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
        assert db.execute("SELECT ended_t_s FROM sessions").fetchall() == [(None,)]
        newest = db.execute("SELECT max(t_s) FROM telemetry").fetchone()[0]
    found, expected = events(database), events(reference)
    assert found == expected[: len(found)]  # the same events, in the same order, none lost between
    # every event of the session up to 0.1 s before its newest committed telemetry row is in
    # the file (events are committed first, within 50 ms)
    due = [e for e in expected if float(e[2]) <= newest - 0.1]  # type: ignore[arg-type]
    assert len(found) >= len(due) and newest >= KILL_AFTER_S
    summary = replay(database, tmp_path / "replay")
    assert summary["reproduced"] and summary["rows_compared"] == summary["recorded_rows"]
