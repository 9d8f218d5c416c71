"""A headless live session on the wall clock (`sprayarm demo --headless`): the protocol
database read back with sqlite3, the summary's keys, the scripted operator's motion."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest

from sprayarm.cli import main
from sprayarm.errors import InputError
from sprayarm.runtime.session import TELEMETRY_EVERY, run_headless

KEYS = ("ticks", "period_s", "jitter_p50_s", "jitter_p99_s", "jitter_max_s", "overruns", "wall_s")


def test_a_headless_session_writes_its_protocol_and_summary(tmp_path: Path) -> None:
    summary = run_headless(2.0, tmp_path / "s")
    assert set(KEYS) <= set(summary) and summary["ticks"] == 2000 and summary["fault"] is None
    on_disk = json.loads((tmp_path / "s" / "summary.json").read_text(encoding="utf-8"))
    assert on_disk["ticks"] == 2000
    db = sqlite3.connect(tmp_path / "s" / "protocol.sqlite")
    assert db.execute("PRAGMA integrity_check").fetchone() == ("ok",)
    rows, first, last = db.execute("SELECT count(*), min(t_s), max(t_s) FROM telemetry").fetchone()
    assert rows == 2000 // TELEMETRY_EVERY and last - first > 1.9  # 100 Hz over the session
    kinds = [k for (k,) in db.execute("SELECT kind FROM events ORDER BY id")]
    assert kinds[0] == "session_start" and kinds[-1] == "session_end"
    assert "mode_changed" in kinds and "enabled" in kinds
    ticks, overruns = db.execute("SELECT ticks, overruns FROM session_figures").fetchone()
    assert ticks == 2000 and overruns == summary["overruns"]
    # the built-in operator pushes along the tunnel from 0.5 s: the nozzle moved
    xs = [json.loads(q) for (q,) in db.execute("SELECT q FROM telemetry ORDER BY t_s")]
    assert xs[0] != xs[-1]
    with pytest.raises(InputError, match="exists"):
        run_headless(1.0, tmp_path / "s")


def test_the_cli_runs_a_headless_session(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--headless", "--duration", "0.5", "--out", str(tmp_path / "d")]) == 0
    assert "live session: 500 ticks" in capsys.readouterr().out
    assert main(["demo", "--headless", "--duration", "0.5"]) == 2
    assert main(["demo", "--headless", "--duration", "-1", "--out", str(tmp_path / "e")]) == 2
