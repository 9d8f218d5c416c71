"""The whole fault campaign (sim.faults, `sprayarm faults`): each of the 24 fault-injection
cases has a record, the records that pass and those that fail are the ones known (a regression of a
passing case, and a fix of a failing one, show here), each failing record says what is
missing; the campaign's harness can fail (a fault never injected is not a detection,
valid readings are not a classified fault, a lost committed event is a failed case)."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest

import sprayarm
from sprayarm.cli import main
from sprayarm.hydraulics import load_hydraulics
from sprayarm.sim.faults import Context, FaultRecord, run_campaign, scan_side, session_side
from sprayarm.sim.faults.live import DEFLECTED, NEUTRAL, Session
from sprayarm.sim.faults.power_loss import KillTrial
from sprayarm.sim.faults.records import judged

#: The records that fail today, each for a behaviour the controller does not have yet
#: (the record's detail says which): none since the encoder plausibility, the pump
#: monitor, the servo without a lead after a hold and the site file's end marker.
FAILING: set[tuple[int, str]] = set()


@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[FaultRecord]]:
    out = tmp_path_factory.mktemp("faults")
    return out, run_campaign(out)


def test_every_case_has_a_record_and_the_known_ones_fail(campaign: tuple[Path, list[FaultRecord]]) -> None:
    out, records = campaign
    assert {r.case for r in records} == set(range(1, 25))
    written = json.loads((out / "faults.json").read_text())
    assert [FaultRecord(**item) for item in written] == records
    table = (out / "faults.md").read_text()
    assert table.count("\n| ") == len(records) + 1  # the header and one row a record
    assert f"{len(records) - len(FAILING)} of {len(records)} records passed" in table
    failing = {(r.case, r.name) for r in records if not r.passed}
    assert failing == FAILING, [(r.case, r.name, r.detail) for r in records if (r.case, r.name) in failing]
    for r in records:
        assert ("; missing: " in r.detail) == (not r.passed), r  # a failed case says what is missing


def test_what_the_passing_cases_measured(campaign: tuple[Path, list[FaultRecord]]) -> None:
    _, records = campaign
    by_name = {(r.case, r.name): r for r in records}
    unplugged = by_name[(1, "space mouse unplugged while deflected")].detected_after_ticks
    # the last report 0 to 8 ms before the unplug, then the input timeout of 0.1 s
    assert unplugged is not None and 92 <= unplugged <= 101
    for name in ("sender clock +10 s", "sender clock -10 s"):  # the device's clock is never used
        assert by_name[(2, name)].detected_after_ticks == unplugged
    assert by_name[(3, "last command non-zero, then silence")].detected_after_ticks == 81  # 20 + 61 ticks
    assert by_name[(4, "NaN or inf in any command field")].detected_after_ticks == 1
    estop = by_name[(24, "e-stop during automatic spraying, then reset")]
    assert (
        estop.detected_after_ticks == 0 and "valves closed 0 ticks and the pump off 0 ticks" in estop.detail
    )
    stop = by_name[(17, "mode switch while moving")].detected_after_ticks
    assert stop is not None and stop > 300  # the mode changes after the controlled stop, not at once
    assert "0 of them missing" in by_name[(23, "power loss while logging")].detail
    # a stuck joint: the supervisor's stuck check (encoder plausibility), not the following
    # error after 507 ticks, on the sim machine and over the bus
    stuck = [r for r in records if r.case == 14]
    assert {r.backend for r in stuck} == {"sim machine", "canopen live"}
    for record in stuck:
        assert record.detected_after_ticks is not None and record.detected_after_ticks <= 60, record
        assert "moves less than its valve asks (stuck)" in record.detail
    # the pump's drop seen on both backends: over the bus by its CiA 404 pump controller
    pump = {r.backend: r for r in records if r.case == 13}
    assert set(pump) == {"sim", "canopen live"} and all(r.passed for r in pump.values())


def test_the_cli_writes_the_table_and_says_how_many_passed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from sprayarm.sim.faults import campaign as module

    monkeypatch.setattr(module, "cases", lambda n: session_side.cases()[:1])
    assert main(["faults", "--out", str(tmp_path / "f")]) == 0
    assert "1 of 1 fault cases passed" in capsys.readouterr().out
    assert (tmp_path / "f" / "faults.md").exists() and (tmp_path / "f" / "faults.json").exists()


@pytest.mark.parametrize("flags", list(itertools.product([False, True], repeat=4)))
def test_a_record_passes_only_when_every_criterion_holds(flags: tuple[bool, ...]) -> None:
    detected, safe, held, logged = flags
    record = judged(1, "case", "sim", 0 if detected else None, safe, held, logged, "detail")
    assert record.passed == all(flags)
    missing = judged(1, "case", "sim", 0, True, True, True, "detail", missing="a behaviour")
    assert not missing.passed and missing.detail == "detail; missing: a behaviour"


@pytest.fixture(scope="module")
def context(tmp_path_factory: pytest.TempPathFactory) -> Context:
    robot = sprayarm.load_robot()
    hydraulics = load_hydraulics(robot)
    q0 = 0.5 * (np.asarray(hydraulics.lower) + np.asarray(hydraulics.upper))
    return Context(robot, hydraulics, q0, tmp_path_factory.mktemp("harness"))


def test_a_mouse_never_unplugged_is_not_a_detection(
    context: Context, monkeypatch: pytest.MonkeyPatch
) -> None:
    end = session_side.END
    monkeypatch.setattr(session_side, "UNPLUG_AT", end)
    monkeypatch.setattr(session_side, "REPLUG_AT", end)
    record = session_side._unplugged(1, "never unplugged", 0.0)(context)
    assert record.detected_after_ticks is None and not record.passed
    assert not record.needs_operator  # plugged in and deflected all along: it kept moving


def test_valid_readings_are_not_a_classified_fault(context: Context, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(scan_side, "BAD_READINGS", (1.8, 1.8, 1.8, 1.8))
    record = scan_side._bad_returns(context)
    assert not record.in_protocol and not record.passed


def test_a_committed_event_missing_after_the_kill_is_seen() -> None:
    trial = KillTrial([1, 2, 3], {1, 3}, intact=True, open_session=True)
    assert trial.missing == [2]


def test_the_session_harness_sees_a_moving_nozzle(context: Context) -> None:
    session = Session(context.work / "moving.db", seed=1)
    session.request("mode_cartesian", "press_enable")
    session.step(100, axes=NEUTRAL)
    start = len(session.x)
    session.step(600, axes=DEFLECTED)
    assert not session.still(start) and session.moved(start) > 0.05
    assert session.speed(start) == pytest.approx(math.hypot(0.8, 0.3) * 0.3, rel=0.1)  # full speed 0.3 m/s
    assert "mode_change" in session.close()
