"""A headless live session on the wall clock (`sprayarm demo --headless`): the protocol
database read back with sqlite3, the summary's keys, the scripted operator's motion."""

from __future__ import annotations

import itertools
import json
import sqlite3
import time
from pathlib import Path

import numpy as np
import pytest

from sprayarm import load_robot
from sprayarm.cli import main
from sprayarm.errors import InputError
from sprayarm.io.devices import InputSample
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
    assert "mode_change" in kinds and "enabled" in kinds and "button" in kinds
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


class _Unplugged:
    """A device deflected along x for `polls` polls, then unplugged (polls None)."""

    name = "test device"

    def __init__(self, polls: int) -> None:
        self.left = polls
        self.connected = True

    def poll(self) -> object:
        from sprayarm.io.devices import InputSample

        if self.left <= 0:
            self.connected = False
            return None
        self.left -= 1
        axes = np.zeros(6) if self.left > 1900 else np.array([0.8, 0, 0, 0, 0, 0])  # neutral first
        return InputSample(t_s=0.0, axes=axes, buttons=(), source=self.name)

    def close(self) -> None:
        self.connected = False


def test_a_device_unplugged_while_deflected_stops_the_arm(tmp_path: Path) -> None:
    """The session polls the device every tick; unplugged at 2 s while deflected, the
    watchdog stops the arm: no fresh sample within 0.1 s, then the mode's ramp."""
    summary = run_headless(4.0, tmp_path / "u", device=_Unplugged(2000), paced=False)
    assert summary["input"]["losses"] == 1
    db = sqlite3.connect(tmp_path / "u" / "protocol.sqlite")
    robot = load_robot()
    rows = [
        (t, robot.task(json.loads(q))[:3]) for t, q in db.execute("SELECT t_s, q FROM telemetry ORDER BY t_s")
    ]
    # the nozzle (the joints go on settling onto the null-space constraints while it holds)
    moving = [t for (t, x), (_, x_next) in itertools.pairwise(rows) if np.linalg.norm(x_next - x) > 1e-4]
    assert moving and 1.5 < max(moving) < 2.0 + 0.1 + 1.0  # stopped within the timeout and the ramp
    kinds = [k for (k,) in db.execute("SELECT kind FROM events")]
    assert "input_lost" in kinds


class _Stalling:
    """A device at rest, whose poll at tick 300 holds the loop for 0.15 s; short holds
    before it (5 ms at ticks 50 and 100: overruns, no stall; the second's event is held
    back by the rate limit) add to the missed deadlines that the stall's event reports, as
    on a loaded machine."""

    name = "stalling device"

    def __init__(self) -> None:
        self.polls = 0
        self.connected = True

    def poll(self) -> object:
        self.polls += 1
        if self.polls in (50, 100):
            time.sleep(0.005)
        if self.polls == 300:
            time.sleep(0.15)
        return InputSample(t_s=0.0, axes=np.zeros(6), buttons=(), source=self.name)

    def close(self) -> None:
        self.connected = False


def test_a_stall_longer_than_the_input_timeout_stops_the_arm_and_replays(tmp_path: Path) -> None:
    """0.15 s without a tick (the input timeout is 0.1 s): an overrun event and a fault of
    the pacer, the valves closed; the replay of the session gives the same fault at the
    same tick."""
    from sprayarm.runtime.replay import replay

    summary = run_headless(0.8, tmp_path / "s", device=_Stalling())
    assert summary["fault"] is not None and "stalled" in summary["fault"]
    db = sqlite3.connect(tmp_path / "s" / "protocol.sqlite")
    rows = db.execute("SELECT kind, who, data FROM events WHERE kind IN ('overrun', 'fault')").fetchall()
    stalls = [row for row in rows if row[0] == "overrun" and '"stall": true' in row[2]]
    assert len(stalls) == 1 and 150 <= json.loads(stalls[0][2])["late"] <= 160  # 0.15 s at 1 kHz
    assert ("fault", "pacer") in [row[:2] for row in rows]
    assert summary["unit_final"]["fault"] is not None and not summary["unit_final"]["motion_allowed"]
    result = replay(tmp_path / "s" / "protocol.sqlite", tmp_path / "r")
    assert result["reproduced"] and result["fault_mismatches"] == 0


def test_short_overruns_are_recorded_at_most_once_a_second() -> None:
    from sprayarm.runtime.controller import LiveController

    controller = LiveController()
    for k in range(3000):
        if k % 100 == 5:
            controller.report_overrun(2)  # 2 ms late, 30 times
        controller.tick()
    overruns = [e for e in controller.events if e.kind == "overrun"]
    assert [e.data["missed"] for e in overruns] == [2, 20, 20]  # the first, then what a second gathered
    assert all(not e.data["stall"] for e in overruns) and controller.fault is None


def test_a_stall_after_short_overruns_replays_with_its_own_deadlines() -> None:
    """Short overruns gathered (not yet recorded) before a stall: the stall's event counts
    them all in `missed`, and keeps its own deadlines in `late`, which the replay feeds
    back: the replayed fault says the same stall (it said 154 ms for a 150 ms stall, so
    that a loaded machine's session did not replay)."""
    from sprayarm.runtime.controller import LiveController

    live, replayed = LiveController(), LiveController()
    for k in range(400):
        if k in (1, 100, 200):
            live.report_overrun(2)  # the first recorded, the others gathered
        if k == 300:
            live.report_overrun(150)
            stall = [e for e in live.events if e.kind == "overrun"][-1]
            assert stall.data["stall"] and stall.data["missed"] == 154 and stall.data["late"] == 150
            replayed.report_overrun(int(stall.data["late"]))  # what replay feeds back
        live.tick()
        replayed.tick()
    assert live.fault == replayed.fault == "control loop stalled 150 ms: longer than the input timeout"
