"""The protocol database (runtime.protocol): writer and reader round trip, readers beside
an open writer, a writer killed with SIGKILL, a locked database (the writer's stand-in for
a disk that takes no write), the full queue, the export and `sprayarm protocol`, bad files."""

from __future__ import annotations

import csv
import json
import math
import random
import re
import sqlite3
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

import sprayarm
from sprayarm.cli import main
from sprayarm.errors import InputError, SprayarmError
from sprayarm.runtime.protocol import (
    APPLICATION_ID,
    EVENT_KINDS,
    SCHEMA_VERSION,
    ProtocolReader,
    ProtocolWriter,
    SessionFigures,
    SessionInfo,
    TelemetryRecord,
    TelemetryRow,
    export,
)
from sprayarm.sim.faults.power_loss import kill_trial

HERE = Path(__file__).resolve().parent
DOC = HERE.parents[1] / "docs" / "protocol.md"
JOINTS = ("swing", "lift", "tilt", "extension", "roll", "nozzle_swing", "nozzle_tilt", "nozzle_roll")
UNITS = ("rad", "rad", "rad", "m", "rad", "rad", "rad", "rad")
LIVENESS_S = 30.0  # [s] the longest a test waits for the writer's thread before it fails


def info(**changes: object) -> SessionInfo:
    fields: dict[str, object] = {
        "machine": "sim",
        "robot": "sc30",
        "period_s": 0.001,
        "joint_names": JOINTS,
        "joint_units": UNITS,
        "site": "test tunnel, station 1200 m",
        "seed": 7,
        "parameters": {"nozzle_distance_m": 1.5, "pump_flow_lpm": 120.0},
    }
    fields.update(changes)
    return SessionInfo(**fields)  # type: ignore[arg-type]


def row(t_s: float, rng: np.random.Generator, **changes: object) -> TelemetryRow:
    n = len(JOINTS)
    values: dict[str, object] = {
        "t_s": t_s,
        "mode": "cartesian",
        "q": rng.normal(size=n),
        "q_set": rng.normal(size=n),
        "valve_command": rng.uniform(-1, 1, size=n),
        "flow_lpm": rng.uniform(0, 60, size=n),
        "pump_demand_lpm": float(rng.uniform(0, 200)),
        "tracking_error_m": float(rng.uniform(0, 0.01)),
        "angle_error_rad": float(rng.uniform(0, 0.05)),
        "limited_by": int(rng.integers(-1, n + 1)),
        "fault": None,
        "jitter_s": float(rng.normal(0, 1e-5)),
    }
    values.update(changes)
    return TelemetryRow(**values)  # type: ignore[arg-type]


def wait_until(condition: object, what: str) -> None:
    deadline = time.monotonic() + LIVENESS_S
    while not condition():  # type: ignore[operator]
        assert time.monotonic() < deadline, f"still not {what} after {LIVENESS_S} s"
        time.sleep(0.005)


@pytest.fixture
def db(tmp_path: Path) -> Path:
    return tmp_path / "protocol.db"


def assert_same_row(stored: TelemetryRecord, given: TelemetryRow) -> None:
    for name in TelemetryRow._fields:
        a, b = getattr(stored, name), getattr(given, name)
        if isinstance(b, np.ndarray):
            np.testing.assert_array_equal(a, b, err_msg=name)  # JSON text keeps every bit of a float
        elif isinstance(b, float) and math.isnan(b):
            assert math.isnan(a), name
        else:
            assert a == b, name


# -- round trip ------------------------------------------------------------------------------


def test_events_and_telemetry_round_trip(db: Path) -> None:
    rng = np.random.default_rng(1)
    rows = [row(0.001 * i, rng) for i in range(500)]
    rows[10] = rows[10]._replace(fault="following_error", limited_by=8, mode="manual")
    q = rows[11].q.copy()
    q[3] = math.nan  # an encoder that gave no value
    rows[11] = rows[11]._replace(q=q, tracking_error_m=math.nan)
    figures = SessionFigures(ticks=500, overruns=2, jitter_p50_s=4e-6, jitter_p99_s=8e-5, jitter_max_s=3e-4)
    with ProtocolWriter(db, session=info()) as writer:
        writer.event(0.1, "mode_change", who="operator", old_value="manual", new_value="cartesian")
        writer.event(
            0.2,
            "parameter_change",
            who="engineer",
            detail="nozzle_distance_m",
            old_value=1.5,
            new_value=1.6,
        )
        writer.event(0.3, "scan", who="script", measurements=np.int64(182_000), duration_s=4.5)
        writer.event(0.4, "fault", detail="following_error", joint=2, error_m=math.nan)
        for r in rows:
            writer.telemetry(r)
        writer.close(t_s=0.5, figures=figures)
        writer.close()  # idempotent, and the with block closes once more

    with ProtocolReader(db) as reader:
        (session,) = reader.sessions()
        events = reader.events()
        stored = reader.telemetry()
    assert session.machine == "sim" and session.robot == "sc30" and session.seed == 7
    assert session.joint_names == JOINTS and session.joint_units == UNITS
    assert session.parameters == {"nozzle_distance_m": 1.5, "pump_flow_lpm": 120.0}
    assert session.t_s == 0.0 and session.ended_t_s == 0.5 and session.period_s == 0.001
    assert session.figures == figures and session.telemetry_dropped == 0
    assert session.sprayarm_version == sprayarm.__version__
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3}\+00:00", session.started_at)

    kinds = [e.kind for e in events]
    assert kinds == ["session_start", "mode_change", "parameter_change", "scan", "fault", "session_end"]
    assert [e.t_s for e in events] == [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]
    assert all(e.session_id == session.id for e in events)
    assert (events[1].who, events[1].old_value, events[1].new_value) == ("operator", "manual", "cartesian")
    assert (events[2].detail, events[2].old_value, events[2].new_value) == ("nozzle_distance_m", "1.5", "1.6")
    assert events[3].data == {"measurements": 182_000, "duration_s": 4.5}
    assert events[4].data == {"joint": 2, "error_m": None}  # NaN is null in JSON

    assert len(stored) == len(rows)
    for record, given in zip(stored, rows, strict=True):
        assert record.session_id == session.id
        assert_same_row(record, given)
    assert stored[11].q[3] != stored[11].q[3]  # NaN back as NaN


def test_the_record_has_the_fields_of_the_row() -> None:
    assert TelemetryRecord._fields == ("id", "session_id", *TelemetryRow._fields)


def test_sessions_append_to_one_file_and_filter(db: Path) -> None:
    rng = np.random.default_rng(2)
    for number in range(3):
        with ProtocolWriter(db, session=info(site=f"shift {number}")) as writer:
            writer.event(1.0, "button", who="operator", detail=f"b{number}")
            for i in range(number + 1):
                writer.telemetry(row(0.01 * i, rng))
    with ProtocolReader(db) as reader:
        sessions = reader.sessions()
        assert [s.site for s in sessions] == ["shift 0", "shift 1", "shift 2"]
        second = sessions[1].id
        assert [e.detail for e in reader.events(second, "button")] == ["b1"]
        assert [e.kind for e in reader.events(kind="session_end")] == ["session_end"] * 3
        assert len(reader.telemetry(second)) == 2 and len(reader.telemetry()) == 6


def test_the_file_is_a_versioned_protocol(db: Path) -> None:
    ProtocolWriter(db, session=info()).close()
    with sqlite3.connect(db) as plain:
        assert plain.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
        assert plain.execute("PRAGMA application_id").fetchone()[0] == APPLICATION_ID
        assert plain.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert plain.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
        meta = dict(plain.execute("SELECT key, value FROM meta"))
        indexes = {name for (name,) in plain.execute("SELECT name FROM sqlite_master WHERE type = 'index'")}
    assert meta["schema_version"] == str(SCHEMA_VERSION) and meta["format"] == "sprayarm protocol"
    assert meta["sprayarm_version"] == sprayarm.__version__ and meta["created_at"].endswith("+00:00")
    assert {"events_session_t", "telemetry_session_t", "inputs_session_t"} <= indexes


# -- beside the writer -----------------------------------------------------------------------


def test_readers_see_committed_events_while_the_writer_is_open(db: Path) -> None:
    rng = np.random.default_rng(3)
    with ProtocolWriter(db, session=info()) as writer:
        writer.event(0.5, "estop", who="operator", detail="station button")
        writer.telemetry(row(0.5, rng))
        plain = sqlite3.connect(db)  # a fresh connection of its own, as any sqlite3 client
        try:
            wait_until(
                lambda: plain.execute("SELECT count(*) FROM events WHERE kind = 'estop'").fetchone()[0] == 1,
                "visible",
            )
            wait_until(lambda: plain.execute("SELECT count(*) FROM telemetry").fetchone()[0] == 1, "visible")
            assert plain.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
        finally:
            plain.close()
        with ProtocolReader(db) as reader:
            (session,) = reader.sessions()
            assert session.ended_t_s is None and session.figures is None  # still running
            assert [e.kind for e in reader.events()] == ["session_start", "estop"]
        assert writer.status().running


def test_the_caller_is_not_blocked(db: Path) -> None:
    """10,000 telemetry() calls timed one by one; nothing is asserted about the time (the
    machine is shared), the median is printed (pytest -s)."""
    rng = np.random.default_rng(4)
    rows = [row(0.001 * i, rng) for i in range(10_000)]
    took_ns = np.empty(len(rows))
    with ProtocolWriter(db, session=info()) as writer:
        for i, r in enumerate(rows):
            start = time.perf_counter_ns()
            writer.telemetry(r)
            took_ns[i] = time.perf_counter_ns() - start
    status = writer.status()
    assert status.telemetry_written + status.telemetry_dropped == len(rows)
    median_us, p99_us, max_us = np.percentile(took_ns, [50, 99, 100]) / 1e3
    print(
        f"\ntelemetry(): median {median_us:.2f} us, p99 {p99_us:.1f} us, max {max_us:.0f} us per call"
        f" ({status.telemetry_dropped} dropped)"
    )


@pytest.fixture
def locked(db: Path) -> Iterator[sqlite3.Connection]:
    """A second connection that holds the database's write lock until it commits."""
    ProtocolWriter(db, session=info()).close()  # the schema exists, so the lock can be taken
    holder = sqlite3.connect(db, isolation_level=None)
    yield holder
    holder.close()


def test_a_full_queue_drops_telemetry_and_keeps_every_event(db: Path, locked: sqlite3.Connection) -> None:
    rng = np.random.default_rng(5)
    writer = ProtocolWriter(db, session=info(), queue_size=100)
    locked.execute("BEGIN IMMEDIATE")  # from now on no write goes through
    for i in range(1000):
        writer.telemetry(row(0.001 * i, rng))
        if i % 20 == 0:
            writer.event(0.001 * i, "button", who="operator", detail=str(i))
    wait_until(lambda: writer.status().error is not None, "retrying")
    assert "locked" in str(writer.status().error)
    dropped = writer.status().telemetry_dropped
    assert dropped >= 1000 - 2 * 100  # the queue and at most one chunk in the writer's hands
    locked.execute("COMMIT")
    writer.close(t_s=1.0)
    status = writer.status()
    assert status.error is None and status.telemetry_dropped == dropped
    with ProtocolReader(db) as reader:
        session = reader.sessions()[-1]
        buttons = reader.events(session.id, "button")
        written = len(reader.telemetry(session.id))
    assert [e.detail for e in buttons] == [str(i) for i in range(0, 1000, 20)]  # every event, in order
    assert written + dropped == 1000
    assert session.telemetry_dropped == dropped


def test_an_event_waits_for_room_only_when_the_backlog_is_full(db: Path, locked: sqlite3.Connection) -> None:
    writer = ProtocolWriter(db, session=info(), queue_size=20, event_backlog=20)
    locked.execute("BEGIN IMMEDIATE")
    done = threading.Event()

    def events() -> None:
        for i in range(60):
            writer.event(0.01 * i, "button", detail=str(i))
        done.set()

    pusher = threading.Thread(target=events)
    pusher.start()
    # at most 20 in the writer's hands and 20 queued: the pusher waits at the 41st at the latest
    wait_until(lambda: writer.status().queued == 20, "full")
    assert not done.is_set()
    locked.execute("COMMIT")
    pusher.join(LIVENESS_S)
    assert done.is_set()
    writer.close()
    with ProtocolReader(db) as reader:
        details = [e.detail for e in reader.events(writer.session_id, "button")]
    assert details == [str(i) for i in range(60)]


def test_an_event_committed_before_sigkill_is_in_the_file(db: Path) -> None:
    """A recording process (sim.faults.power_loss: an event every 1 ms, telemetry every
    10 ms, each event's number printed once committed) killed with SIGKILL: the seed's
    three delays (0.76, 0.58, 0.50 s) fall 0.1 to 0.18 s into the writer's 0.2 s cycle of
    telemetry commits, so a writer that committed events only with its telemetry would
    lose printed events in each trial."""
    delays = random.Random(41)
    for trial in range(3):
        result = kill_trial(db, delays.uniform(0.3, 1.5))
        assert result.printed, "the writer printed no event in time"
        with ProtocolReader(db) as reader:
            assert len(reader.sessions()) == trial + 1  # a killed file takes the next session
        assert result.open_session and result.intact
        missing = sorted(set(result.printed) - result.stored)
        assert not missing, f"trial {trial}: {len(missing)} printed events not in the file: {missing[:10]}"


def test_a_kill_of_the_recording_process_alone_leaves_the_writer_to_finish(db: Path) -> None:
    """`kill -9` of the controller's process only: the writer's process reads the end of
    its pipe, commits what it was handed (more than what was printed) and ends; the
    session stays open, as after any kill."""
    result = kill_trial(db, 0.6, writer_too=False)
    assert result.printed and result.open_session and result.intact
    assert not result.missing
    assert len(result.stored) > len(result.printed)  # handed, not yet printed: committed too


# -- bad input -------------------------------------------------------------------------------


def empty(path: Path) -> None:
    path.write_bytes(b"")


def random_bytes(path: Path) -> None:
    path.write_bytes(np.random.default_rng(6).bytes(8192))


def other_schema(path: Path) -> None:
    with sqlite3.connect(path) as other:
        other.execute("CREATE TABLE readings (t REAL, value REAL)")


def newer_schema(path: Path) -> None:
    ProtocolWriter(path, session=info()).close()
    with sqlite3.connect(path) as plain:
        plain.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")


BAD_FILES = {
    "empty": empty,
    "random bytes": random_bytes,
    "another schema": other_schema,
    "newer": newer_schema,
}


@pytest.mark.parametrize("kind", list(BAD_FILES))
def test_a_bad_file_is_refused_naming_it(tmp_path: Path, kind: str) -> None:
    path = tmp_path / "bad.db"
    BAD_FILES[kind](path)
    with pytest.raises(InputError, match=re.escape(str(path))):
        ProtocolReader(path)
    if kind != "empty":  # an empty file is a new database for the writer
        with pytest.raises(InputError, match=re.escape(str(path))):
            ProtocolWriter(path, session=info())
    with pytest.raises(InputError, match="no such protocol file"):
        ProtocolReader(tmp_path / "missing.db")


def test_bad_json_inside_a_protocol_is_refused_naming_it(recorded: Path) -> None:
    with sqlite3.connect(recorded) as plain:
        plain.execute("UPDATE telemetry SET q = '[0.1, 0.2' WHERE id = 3")
    with ProtocolReader(recorded) as reader, pytest.raises(InputError, match=re.escape(str(recorded))):
        reader.telemetry()


def test_bad_values_are_refused_before_they_are_queued(db: Path) -> None:
    with pytest.raises(InputError, match="joint_units"):
        info(joint_units=("rad",) * 7 + ("deg",))
    with pytest.raises(InputError, match="period_s"):
        info(period_s=0.0)
    with pytest.raises(InputError, match="parameters"):
        info(parameters={"speed": object()})
    rng = np.random.default_rng(7)
    writer = ProtocolWriter(db, session=info())
    for kind in ("Mode Change", "", "x" * 41, "session_end"):
        with pytest.raises(InputError, match="kind"):
            writer.event(0.0, kind)
    with pytest.raises(InputError, match="t_s"):
        writer.event(math.nan, "button")
    with pytest.raises(InputError, match="q of shape"):
        writer.telemetry(row(0.0, rng, q=np.zeros(7)))
    with pytest.raises(InputError, match="t_s"):
        writer.telemetry(row(math.inf, rng))
    writer.close()
    with pytest.raises(SprayarmError, match="closed"):
        writer.event(1.0, "button")
    with pytest.raises(SprayarmError, match="closed"):
        writer.telemetry(row(1.0, rng))


def test_a_folder_that_does_not_exist_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "no such folder" / "protocol.db"
    with pytest.raises(InputError, match=re.escape(str(path))):
        ProtocolWriter(path, session=info())
    with pytest.raises(InputError, match="a folder"):
        ProtocolWriter(tmp_path, session=info())


def test_a_defect_in_the_writer_process_is_raised_by_close(db: Path) -> None:
    """An item the writer's process cannot write (a defect of the caller's side, handed
    past its checks) ends the process; its error is in the status, close() raises it, and
    the caller is never held meanwhile."""
    writer = ProtocolWriter(db, session=info(), queue_size=10, event_backlog=10)
    writer._hand(1, ("t", "not a row"))  # what telemetry() would never let through
    wait_until(lambda: not writer.status().running, "stopped")
    assert "ValueError" in str(writer.status().error)
    for i in range(30):  # no room is made any more: events are kept, the caller is not held
        writer.event(0.01 * i, "button")
    with pytest.raises(SprayarmError, match="writer failed"):
        writer.close()


def test_the_status_stays_current_over_thousands_of_commits(db: Path) -> None:
    """Events one at a time (a commit each, a status report after each) and no status()
    asked meanwhile: the process's status pipe (64 KiB, about 2,800 reports) must not
    fill, else its newest reports are lost and the counts read later are old ones."""
    events = 4000
    writer = ProtocolWriter(db, session=info())
    for i in range(events):
        writer.event(0.001 * i, "button", detail=str(i))
        time.sleep(0.0006)  # about one commit an event
    writer.close(t_s=5.0)
    status = writer.status()
    with ProtocolReader(db) as reader:
        stored = len(reader.events(writer.session_id, "button"))
    assert stored == events
    assert status.events_written == events + 1  # and the session's end
    assert status.queued == 0


def test_the_caller_may_reuse_its_arrays(db: Path) -> None:
    q = np.zeros(len(JOINTS))
    rng = np.random.default_rng(8)
    with ProtocolWriter(db, session=info()) as writer:
        for i in range(5):
            q[:] = i
            writer.telemetry(row(0.1 * i, rng, q=q))
    with ProtocolReader(db) as reader:
        assert [r.q[0] for r in reader.telemetry()] == [0.0, 1.0, 2.0, 3.0, 4.0]


# -- export and the command ------------------------------------------------------------------


@pytest.fixture
def recorded(db: Path) -> Path:
    rng = np.random.default_rng(9)
    with ProtocolWriter(db, session=info()) as writer:
        writer.event(0.1, "parameter_change", who="engineer", detail="speed", old_value=0.3, new_value=0.4)
        for i in range(20):
            writer.telemetry(row(0.01 * i, rng, fault="overrun" if i == 3 else None))
        writer.close(
            t_s=0.2,
            figures=SessionFigures(
                ticks=20, overruns=0, jitter_p50_s=1e-6, jitter_p99_s=2e-6, jitter_max_s=3e-6
            ),
        )
    return db


def test_csv_export_has_one_column_per_joint_with_units(recorded: Path, tmp_path: Path) -> None:
    out = tmp_path / "csv"
    out.mkdir()
    files = export(ProtocolReader(recorded), out, fmt="csv")
    assert set(files) == {"sessions", "events", "telemetry", "inputs"}
    with ProtocolReader(recorded) as reader:
        stored = reader.telemetry()
        (session,) = reader.sessions()
    with files["telemetry"].open(newline="") as file:
        table = list(csv.DictReader(file))
    header = list(table[0])
    assert header[:4] == ["id", "session_id", "t_s", "mode"]
    assert [h for h in header if h.startswith("q_") and not h.startswith("q_set")] == [
        f"q_{i}_{unit}" for i, unit in enumerate(UNITS)
    ]
    assert "q_3_m" in header and "q_set_7_rad" in header and "flow_0_lpm" in header
    assert "valve_command_7" in header
    scalars = ["pump_demand_lpm", "tracking_error_m", "angle_error_rad", "limited_by", "fault", "jitter_s"]
    assert header[-6:] == scalars and len(header) == 4 + 4 * len(JOINTS) + 6
    assert len(table) == 20
    for line, record in zip(table, stored, strict=True):
        np.testing.assert_array_equal([float(line[f"q_{i}_{u}"]) for i, u in enumerate(UNITS)], record.q)
        np.testing.assert_array_equal([float(line[f"flow_{i}_lpm"]) for i in range(8)], record.flow_lpm)
        assert float(line["pump_demand_lpm"]) == record.pump_demand_lpm
        assert int(line["limited_by"]) == record.limited_by
        assert line["fault"] == (record.fault or "")
    with files["sessions"].open(newline="") as file:
        (line,) = list(csv.DictReader(file))
    assert json.loads(line["parameters"]) == session.parameters
    assert json.loads(line["joint_units"]) == list(UNITS)
    assert (line["ticks"], line["jitter_max_s"], line["telemetry_dropped"]) == ("20", "3e-06", "0")
    with files["events"].open(newline="") as file:
        events = list(csv.DictReader(file))
    assert [e["kind"] for e in events] == ["session_start", "parameter_change", "session_end"]
    assert (events[1]["old_value"], events[1]["new_value"], events[1]["t_s"]) == ("0.3", "0.4", "0.1")


def test_json_export_reads_back(recorded: Path, tmp_path: Path) -> None:
    out = tmp_path / "json"
    out.mkdir()
    with ProtocolReader(recorded) as reader:
        files = export(reader, out, fmt="json")
        stored = reader.telemetry()
    telemetry = json.loads(files["telemetry"].read_text(encoding="utf-8"))
    assert list(telemetry[0]) == list(TelemetryRecord._fields)
    for item, record in zip(telemetry, stored, strict=True):
        assert item["q"] == record.q.tolist() and item["flow_lpm"] == record.flow_lpm.tolist()
        assert item["t_s"] == record.t_s and item["fault"] == record.fault
    (session,) = json.loads(files["sessions"].read_text(encoding="utf-8"))
    assert session["joint_units"] == list(UNITS) and session["ticks"] == 20 and session["ended_t_s"] == 0.2
    events = json.loads(files["events"].read_text(encoding="utf-8"))
    assert events[1]["data"] == {} and events[1]["who"] == "engineer"


def test_the_command_exports_and_its_exit_codes(
    recorded: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "export"
    assert main(["protocol", str(recorded), "--export", "csv", "--out", str(out)]) == 0
    assert {p.name for p in out.iterdir()} >= {"sessions.csv", "events.csv", "telemetry.csv"}
    assert main(["protocol", str(recorded), "--export", "json", "--out", str(out)]) == 0  # replaced whole
    assert {p.name for p in out.iterdir() if not p.name.startswith(".")} == {
        "sessions.json",
        "events.json",
        "telemetry.json",
        "inputs.json",
    }
    capsys.readouterr()

    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    corrupt = tmp_path / "corrupt.db"
    corrupt.write_bytes(b"SQLite format 3\x00" + bytes(range(256)) * 8)
    cases = {
        "missing.db": (tmp_path / "missing.db", tmp_path / "o1"),
        "corrupt.db": (corrupt, tmp_path / "o2"),
        "a_file": (recorded, a_file),  # --out is a file
        "cannot be created": (recorded, a_file / "inside"),
    }
    for named, (database, folder) in cases.items():
        code = main(["protocol", str(database), "--export", "csv", "--out", str(folder)])
        err = capsys.readouterr().err
        assert code == 2, named
        assert err.count("\n") == 1 and named in err, err
        assert not (tmp_path / "o1").exists() and not (tmp_path / "o2").exists()


# -- the documentation -----------------------------------------------------------------------


def test_every_column_and_event_kind_is_documented(db: Path) -> None:
    ProtocolWriter(db, session=info()).close()
    text = DOC.read_text(encoding="utf-8")
    with sqlite3.connect(db) as plain:
        tables = [name for (name,) in plain.execute("SELECT name FROM sqlite_master WHERE type = 'table'")]
        for table in tables:
            assert f"### `{table}`" in text, f"table {table} is not documented"
            section = text.split(f"### `{table}`", 1)[1].split("\n### ", 1)[0]
            for column in (c[1] for c in plain.execute(f"PRAGMA table_info({table})")):
                assert f"| `{column}` |" in section, f"{table}.{column} is not documented"
    for kind in EVENT_KINDS:
        assert f"| `{kind}` |" in text, f"event kind {kind} is not documented"


def test_input_samples_are_recorded_and_read_back(db: Path) -> None:
    with ProtocolWriter(db, session=info()) as writer:
        writer.input(0.5, 500, "axes", [0.1, 0.0, 0.0, 0.0, 0.0, float("nan")])
        writer.input(0.52, 520, "levers", [0.5] * 3)
    with ProtocolReader(db) as reader:
        samples = reader.inputs()
    assert [(s.t_s, s.tick, s.device) for s in samples] == [(0.5, 500, "axes"), (0.52, 520, "levers")]
    assert samples[0].values[0] == 0.1 and np.isnan(samples[0].values[5])  # NaN kept (as null)
    with ProtocolWriter(db, session=info()) as writer, pytest.raises(InputError, match="t_s"):
        writer.input(float("inf"), 0, "axes", [0.0])
