"""The control unit in the closed loop: e-stop and reset, passive stop, controlled stop
before a mode change (safety.md cases 17 and 24)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sprayarm.sim.run import RunResult, run_scenario
from sprayarm.sim.scenario import ArcPath, Event, Scenario

ARC = Scenario(
    name="arc-with-events",
    trajectory=ArcPath(station_m=8.0, from_rad=-0.8, to_rad=0.8, stand_off_m=1.5, speed_m_s=0.3),
    seed=11,
)


def at(result: RunResult, t: float) -> int:
    return int(np.searchsorted(result.time_s, t))


def joint_speed(result: RunResult) -> np.ndarray:
    dt = result.time_s[1] - result.time_s[0]
    return np.abs(np.diff(result.q, axis=0)).max(axis=1) / dt


def test_estop_while_spraying_then_reset_restarts_nothing() -> None:
    """Case 24: e-stop at 3 s with the pump on closes every valve; after the reset at 4 s
    the pump is off, the mode is OFF and the boom stays where it stopped."""
    result = run_scenario(
        dataclasses.replace(ARC, events=(Event(3.0, "emergency_stop"), Event(4.0, "reset")))
    )
    speed = joint_speed(result)
    assert speed[at(result, 2.5)] > 0.01  # moving before
    assert speed[at(result, 3.3) :].max() < 1e-3  # the spools closed within 0.3 s
    assert np.abs(result.q[at(result, 4.0) :] - result.q[at(result, 4.0)]).max() < 1e-4
    assert result.unit_final["pump_on"] is False
    assert result.unit_final["mode"] == "off"
    assert result.unit_final["motion_allowed"] is False
    assert not result.summary["completed"]
    names = [name for _, name, _ in result.unit_events]
    assert any("estop" in n or "emergency" in n for n in names)
    assert any("reset" in n for n in names)


def test_released_enable_holds_and_a_new_press_resumes() -> None:
    """Releasing the enable is a passive stop (the valves close: the nozzle coasts about
    v tau = 15 mm off the path); pressing it again resumes from where the arm is, back to
    the path, which then completes later than nominal."""
    result = run_scenario(
        dataclasses.replace(ARC, events=(Event(3.0, "release_enable"), Event(5.0, "press_enable")))
    )
    speed = joint_speed(result)
    assert speed[at(result, 3.5) : at(result, 4.9)].max() < 2e-3
    s = result.summary
    assert s["completed"]
    assert s["path_duration_s"] > s["nominal_path_duration_s"] + 1.5
    assert s["tracking_error_max_m"] < 20e-3
    end = at(result, 7.0)
    assert result.position_error_m[end:].max() < 5e-3  # back on the path


def test_mode_change_while_moving_is_a_controlled_stop() -> None:
    """Case 17: MANUAL requested at 3 s while the arm moves: the velocity scale ramps to 0
    (no jump: the joint speed falls over about a second), then the mode changes."""
    result = run_scenario(dataclasses.replace(ARC, events=(Event(3.0, "mode_manual"),)))
    speed = joint_speed(result)
    before = speed[at(result, 2.9)]
    assert speed[at(result, 3.3)] > 0.3 * before  # still slowing down, not stopped dead
    assert speed[at(result, 4.3) :].max() < 2e-3
    assert result.unit_final["mode"] == "manual"
    assert not result.summary["completed"]
    names = [name for _, name, _ in result.unit_events]
    assert any("stop" in n for n in names)


def test_unknown_action_is_rejected() -> None:
    """An event with an action the unit does not know is refused when built."""
    with pytest.raises(ValueError, match="valid"):
        Event(1.0, "launch")


def test_every_event_of_the_unit_is_recorded_once() -> None:
    """The operator's start (mode, enable, pump) and a scripted e-stop and reset: each
    event of the control unit appears once in the run's events, in time order."""
    result = run_scenario(
        dataclasses.replace(ARC, events=(Event(3.0, "emergency_stop"), Event(4.0, "reset")))
    )
    events = result.summary["unit_events"]
    keys = [(e["time_s"], e["event"], e["detail"]) for e in events]
    assert len(keys) == len(set(keys)), keys
    names = [e["event"] for e in events]
    assert names[:3] == ["mode_changed", "enabled", "pump_on"]
    assert names.count("estop") == 1 and names.count("reset") == 1
    assert [e["time_s"] for e in events] == sorted(e["time_s"] for e in events)


@pytest.mark.parametrize(
    "events",
    [
        (Event(2.0, "release_enable"), Event(3.0, "press_enable")),
        (Event(2.0, "mode_off"), Event(4.0, "mode_cartesian")),
        (Event(2.5, "emergency_stop"), Event(3.0, "reset")),
    ],
    ids=["enable", "mode-change", "estop"],
)
def test_a_batch_run_is_the_live_controller_stepped_tick_by_tick(events: tuple[Event, ...]) -> None:
    """One code path: the same scenario run in calls of up to 5000 ticks and one tick per
    call (as the live session steps the controller) gives the same run, bit for bit,
    with its events (a controlled stop, a passive stop, an e-stop) in between."""
    scenario = dataclasses.replace(ARC, events=events)
    batch = run_scenario(scenario)
    ticked = run_scenario(scenario, chunk_ticks=1)
    assert len(batch.time_s) == len(ticked.time_s)
    for name in ("q", "q_set", "x", "x_ref", "flows_m3s", "position_error_m", "sigma", "mu"):
        assert np.array_equal(getattr(batch, name), getattr(ticked, name)), name
    assert batch.unit_events == ticked.unit_events
