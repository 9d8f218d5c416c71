"""The control unit by example: modes, enabling device, pump, measuring, e-stop, reset,
controlled stop on a mode change (safety.md cases 17 and 24) and invalid requests."""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest

from sprayarm import InputError
from sprayarm.control import ControlUnit, EventName, Lamp, Mode, UnitConfig, UnitOutput, UnitState

THRESHOLD = 0.02  # normalised arm speed counted as stopped
RAMP_S = 0.5
TIMEOUT_S = 2.0
CONFIG = UnitConfig(stop_speed_threshold=THRESHOLD, stop_ramp_s=RAMP_S, stop_timeout_s=TIMEOUT_S)
SCALE_TOL = 1e-12


def names(out: UnitOutput) -> list[EventName]:
    return [event.name for event in out.events]


def moving_in(mode: Mode, *, scan: Callable[[], bool] = lambda: False) -> tuple[ControlUnit, float]:
    """A unit in `mode` with the enable accepted and the arm moving at speed 0.5; time 1 s."""
    unit = ControlUnit(scan_valid=scan, config=CONFIG)
    unit.tick(0.0, 0.0)
    assert unit.select_mode(mode, 0.1).accepted
    assert unit.set_enable(True, 0.2).accepted
    out = unit.tick(1.0, 0.5)
    assert out.motion_allowed and out.velocity_scale == 1.0 and out.state is UnitState.ACTIVE
    return unit, 1.0


def test_new_unit_is_off_and_holds() -> None:
    out = ControlUnit(config=CONFIG).tick(0.0, 0.0)
    assert out.mode is Mode.OFF and out.state is UnitState.OFF
    assert not out.motion_allowed and out.velocity_scale == 0.0
    assert not out.pump_on and not out.measuring and not out.estop_latched and out.fault is None
    assert out.lamps == frozenset({Lamp.MODE_OFF})


def test_motion_needs_a_mode_and_a_press_in_it() -> None:
    unit = ControlUnit(config=CONFIG)
    unit.tick(0.0, 0.0)
    refused = unit.set_enable(True, 0.1)  # held in mode OFF: does not count later
    assert not refused.accepted and "select a mode" in refused.reason
    unit.select_mode(Mode.MANUAL, 0.2)
    out = unit.tick(0.3, 0.0)
    assert out.mode is Mode.MANUAL and out.enable_held and not out.motion_allowed
    assert out.state is UnitState.READY and Lamp.ENABLE not in out.lamps
    unit.set_enable(False, 0.4)
    assert unit.set_enable(True, 0.5).accepted
    out = unit.tick(0.6, 0.0)
    assert out.motion_allowed and Lamp.ENABLE in out.lamps and Lamp.MODE_MANUAL in out.lamps


def test_releasing_the_enable_is_a_passive_stop() -> None:
    unit, now = moving_in(Mode.CARTESIAN)
    unit.set_enable(False, now + 0.01)
    out = unit.tick(now + 0.01, 0.5)
    assert not out.motion_allowed and out.velocity_scale == 0.0
    assert EventName.ENABLE_RELEASED in names(out)
    assert "passive stop" in out.events[-1].detail
    assert out.mode is Mode.CARTESIAN  # the mode stays; pressing again resumes
    unit.set_enable(True, now + 0.02)
    assert unit.tick(now + 0.02, 0.0).motion_allowed


# -- case 17: mode switch while moving -----------------------------------------------------


def test_mode_change_while_moving_is_a_controlled_stop_first() -> None:
    unit, now = moving_in(Mode.MANUAL)
    reply = unit.select_mode(Mode.CARTESIAN, now)
    assert reply.accepted and "controlled stop" in reply.reason
    scales = []
    for step in range(1, 5):  # 0.1 s steps while the arm slows down
        out = unit.tick(now + 0.1 * step, 0.5 / step)
        assert out.state is UnitState.STOPPING and out.stopping and out.pending_mode is Mode.CARTESIAN
        assert out.mode is Mode.MANUAL and Lamp.MODE_MANUAL in out.lamps  # old mode until stopped
        scales.append(out.velocity_scale)
    assert scales == pytest.approx([1 - 0.1 * k / RAMP_S for k in range(1, 5)], abs=SCALE_TOL)
    out = unit.tick(now + 0.5, 0.0)
    assert out.velocity_scale == 0.0 and not out.motion_allowed
    assert out.mode is Mode.CARTESIAN and not out.stopping and out.pending_mode is None
    assert EventName.MODE_CHANGED in names(out)
    # no motion carried over: the enable is still held but does not count in the new mode
    assert out.enable_held and not out.motion_allowed and out.state is UnitState.READY
    assert not unit.tick(now + 1.0, 0.0).motion_allowed
    unit.set_enable(False, now + 1.1)
    unit.set_enable(True, now + 1.2)
    assert unit.tick(now + 1.3, 0.0).motion_allowed


def test_mode_change_takes_effect_as_soon_as_the_arm_is_still() -> None:
    unit, now = moving_in(Mode.MANUAL)
    unit.select_mode(Mode.OFF, now)
    out = unit.tick(now + 0.05, THRESHOLD / 2)  # stopped before the ramp ended
    assert out.mode is Mode.OFF and not out.stopping


def test_mode_change_with_the_arm_still_is_immediate() -> None:
    unit, now = moving_in(Mode.MANUAL)
    unit.tick(now + 0.1, 0.0)
    unit.select_mode(Mode.CARTESIAN, now + 0.2)
    out = unit.snapshot()
    assert out.mode is Mode.CARTESIAN and not out.stopping and not out.motion_allowed


def test_controlled_stop_that_does_not_finish_is_a_fault() -> None:
    unit, now = moving_in(Mode.MANUAL)
    unit.pump_on(now)
    unit.select_mode(Mode.CARTESIAN, now)
    out = unit.tick(now + TIMEOUT_S - 0.01, 0.3)
    assert out.stopping and out.fault is None and out.velocity_scale == 0.0
    out = unit.tick(now + TIMEOUT_S, 0.3)
    assert out.state is UnitState.FAULT and "not finished" in (out.fault or "")
    assert not out.motion_allowed and not out.pump_on and not out.stopping
    assert out.mode is Mode.MANUAL and out.lamps == frozenset({Lamp.MODE_MANUAL, Lamp.FAULT})
    assert not unit.select_mode(Mode.CARTESIAN, now + 3).accepted
    assert unit.reset(now + 3).accepted
    assert unit.tick(now + 3, 0.0).mode is Mode.OFF


def test_unknown_arm_speed_counts_as_moving() -> None:
    unit = ControlUnit(config=CONFIG)
    unit.select_mode(Mode.MANUAL, 0.0)  # before any tick: speed unknown
    assert unit.snapshot().stopping
    out = unit.tick(0.1, math.nan)
    assert out.stopping and EventName.ARM_SPEED_INVALID in names(out)
    assert names(unit.tick(0.2, -1.0)) == []  # logged once per spell
    assert not unit.start_measuring(0.3).accepted
    assert unit.tick(0.4, 0.0).mode is Mode.MANUAL


def test_mode_request_during_a_stop_retargets_it() -> None:
    unit, now = moving_in(Mode.MANUAL)
    unit.select_mode(Mode.CARTESIAN, now)
    unit.select_mode(Mode.OFF, now + 0.1)
    assert unit.tick(now + 0.2, 0.0).mode is Mode.OFF


# -- automatic needs a scan ----------------------------------------------------------------


def test_automatic_needs_a_valid_scan() -> None:
    scan = {"valid": False}
    unit = ControlUnit(scan_valid=lambda: scan["valid"], config=CONFIG)
    unit.tick(0.0, 0.0)
    reply = unit.select_mode(Mode.AUTOMATIC, 0.1)
    assert not reply.accepted and "no valid scan" in reply.reason
    assert EventName.MODE_REFUSED in names(unit.tick(0.1, 0.0))
    scan["valid"] = True
    assert unit.select_mode(Mode.AUTOMATIC, 0.2).accepted
    assert unit.tick(0.2, 0.0).mode is Mode.AUTOMATIC


def test_automatic_refused_when_the_scan_is_lost_during_the_stop() -> None:
    scan = {"valid": True}
    unit, now = moving_in(Mode.CARTESIAN, scan=lambda: scan["valid"])
    unit.select_mode(Mode.AUTOMATIC, now)
    scan["valid"] = False
    out = unit.tick(now + 0.3, 0.0)
    assert out.mode is Mode.CARTESIAN and not out.stopping and not out.motion_allowed
    assert EventName.MODE_REFUSED in names(out)


def test_a_failing_scan_check_refuses_automatic() -> None:
    def broken() -> bool:
        raise RuntimeError("wall model not loaded")

    unit = ControlUnit(scan_valid=broken, config=CONFIG)
    reply = unit.select_mode(Mode.AUTOMATIC, 0.0)
    assert not reply.accepted and "wall model not loaded" in reply.reason


# -- pump and measuring --------------------------------------------------------------------


def test_pump_only_in_a_mode_and_off_with_mode_off() -> None:
    unit = ControlUnit(config=CONFIG)
    unit.tick(0.0, 0.0)
    assert not unit.pump_on(0.1).accepted
    unit.select_mode(Mode.MANUAL, 0.2)
    assert unit.pump_on(0.3).accepted
    out = unit.tick(0.3, 0.0)
    assert out.pump_on and Lamp.PUMP in out.lamps and EventName.PUMP_ON in names(out)
    unit.select_mode(Mode.OFF, 0.4)
    out = unit.tick(0.5, 0.0)
    assert not out.pump_on and Lamp.PUMP not in out.lamps and EventName.PUMP_OFF in names(out)


def test_measuring_only_with_the_arm_stopped() -> None:
    unit, now = moving_in(Mode.CARTESIAN)
    reply = unit.start_measuring(now)
    assert not reply.accepted and "not stopped" in reply.reason
    unit.tick(now + 0.1, 0.0)
    assert unit.start_measuring(now + 0.1).accepted
    out = unit.tick(now + 0.2, 0.0)
    assert out.measuring and Lamp.MEASURING in out.lamps
    assert not unit.select_mode(Mode.MANUAL, now + 0.3).accepted  # not while measuring
    unit.stop_measuring(now + 0.4)
    assert not unit.tick(now + 0.5, 0.0).measuring


# -- e-stop and reset (case 24) ------------------------------------------------------------


def test_estop_during_automatic_spraying_then_reset_restarts_nothing() -> None:
    """safety.md case 24: e-stop during automatic spraying with the pump on, then reset:
    neither the pump nor the boom restarts."""
    unit, now = moving_in(Mode.AUTOMATIC, scan=lambda: True)
    assert unit.pump_on(now).accepted
    out = unit.tick(now + 0.1, 0.4)
    assert out.pump_on and out.motion_allowed and out.mode is Mode.AUTOMATIC
    unit.emergency_stop(now + 0.2)
    out = unit.tick(now + 0.2, 0.4)
    assert out.estop_latched and out.state is UnitState.ESTOP
    assert not out.pump_on and not out.motion_allowed and out.velocity_scale == 0.0
    assert Lamp.ESTOP in out.lamps and Lamp.PUMP not in out.lamps and Lamp.ENABLE not in out.lamps
    assert EventName.ESTOP in names(out) and "pump" in out.events[-1].detail
    # latched: requests are refused with a reason, time passing changes nothing
    for reply in (unit.pump_on(now + 0.3), unit.select_mode(Mode.MANUAL, now + 0.3)):
        assert not reply.accepted and "emergency stop" in reply.reason
    assert unit.tick(now + 30.0, 0.0).estop_latched
    # the enable is still held through the e-stop and the reset
    assert unit.reset(now + 31.0).accepted
    for t in (now + 31.0, now + 32.0, now + 60.0):
        out = unit.tick(t, 0.0)
        assert not out.pump_on and not out.motion_allowed and not out.estop_latched
        assert out.mode is Mode.OFF and out.state is UnitState.OFF and out.enable_held
    # motion needs a mode selected and the enable released and pressed again; pump its button
    unit.select_mode(Mode.AUTOMATIC, now + 61.0)
    out = unit.tick(now + 61.0, 0.0)
    assert out.mode is Mode.AUTOMATIC and not out.motion_allowed and not out.pump_on
    unit.set_enable(False, now + 62.0)
    unit.set_enable(True, now + 62.5)
    out = unit.tick(now + 63.0, 0.0)
    assert out.motion_allowed and not out.pump_on


def test_estop_is_always_accepted_even_with_a_bad_time() -> None:
    unit, now = moving_in(Mode.MANUAL)
    assert unit.emergency_stop(math.nan).accepted
    out = unit.tick(now + 0.1, 0.0)
    assert out.estop_latched and not out.motion_allowed
    assert "request time invalid" in out.events[-1].detail
    assert unit.emergency_stop(now + 0.2).accepted  # again: stays latched


def test_reset_without_a_latch_is_refused() -> None:
    unit, now = moving_in(Mode.MANUAL)
    unit.pump_on(now)
    reply = unit.reset(now + 0.1)
    assert not reply.accepted and "nothing to reset" in reply.reason
    out = unit.tick(now + 0.1, 0.3)
    assert out.pump_on and out.motion_allowed and out.mode is Mode.MANUAL


def test_external_fault_stops_and_holds_until_reset() -> None:
    unit, now = moving_in(Mode.CARTESIAN)
    unit.pump_on(now)
    unit.set_fault(now + 0.1, "encoder q3 frozen")
    unit.set_fault(now + 0.2, "a later fault")
    out = unit.tick(now + 0.2, 0.0)
    assert out.fault == "encoder q3 frozen" and not out.pump_on and not out.motion_allowed
    assert [e.name for e in out.events].count(EventName.FAULT) == 2
    unit.set_enable(False, now + 0.3)
    reply = unit.set_enable(True, now + 0.3)
    assert not reply.accepted and "fault" in reply.reason
    assert unit.reset(now + 1.0).accepted
    out = unit.tick(now + 1.0, 0.0)
    assert out.fault is None and out.mode is Mode.OFF


# -- invalid requests never raise ----------------------------------------------------------


@pytest.mark.parametrize("bad_time", [math.nan, math.inf, -math.inf, "now", None, True, -5.0])
def test_requests_with_a_bad_time_are_refused(bad_time: object) -> None:
    unit = ControlUnit(config=CONFIG)
    unit.tick(0.0, 0.0)
    replies = [
        unit.select_mode(Mode.MANUAL, bad_time),  # type: ignore[arg-type]
        unit.set_enable(True, bad_time),  # type: ignore[arg-type]
        unit.pump_on(bad_time),  # type: ignore[arg-type]
        unit.start_measuring(bad_time),  # type: ignore[arg-type]
        unit.reset(bad_time),  # type: ignore[arg-type]
    ]
    for reply in replies:
        assert not reply.accepted and "time" in reply.reason, reply
    out = unit.tick(0.1, 0.0)
    assert out.mode is Mode.OFF and not out.motion_allowed
    assert all(event.time == 0.0 for event in out.events)  # stamped with the last valid time


def test_a_clock_going_backwards_in_the_tick_is_a_fault() -> None:
    unit, now = moving_in(Mode.MANUAL)
    out = unit.tick(now - 0.5, 0.0)
    assert out.state is UnitState.FAULT and "receiver clock" in (out.fault or "")
    assert not out.motion_allowed


@pytest.mark.parametrize("mode", ["manual", 1, None, Lamp.MODE_MANUAL])
def test_unknown_modes_are_refused(mode: object) -> None:
    unit = ControlUnit(config=CONFIG)
    reply = unit.select_mode(mode, 0.0)  # type: ignore[arg-type]
    assert not reply.accepted and "not one of" in reply.reason


@pytest.mark.parametrize("held", [1, "yes", None, 0.5])
def test_an_invalid_enable_signal_is_a_release(held: object) -> None:
    unit, now = moving_in(Mode.MANUAL)
    assert not unit.set_enable(held, now).accepted  # type: ignore[arg-type]
    out = unit.tick(now, 0.0)
    assert not out.enable_held and not out.motion_allowed


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("stop_speed_threshold", 0.0, "(0, 1]"),
        ("stop_speed_threshold", 1.5, "(0, 1]"),
        ("stop_speed_threshold", math.nan, "(0, 1]"),
        ("stop_speed_threshold", "fast", "real number"),
        ("stop_ramp_s", 0.0, "positive finite"),
        ("stop_ramp_s", math.inf, "positive finite"),
        ("stop_timeout_s", -1.0, "positive finite"),
        ("stop_timeout_s", 0.5, "at least stop_ramp_s"),
    ],
)
def test_unit_config_is_validated(field: str, value: object, message: str) -> None:
    kwargs = {"stop_speed_threshold": 0.02, "stop_ramp_s": 1.0, "stop_timeout_s": 5.0, field: value}
    with pytest.raises(InputError, match=field) as err:
        UnitConfig(**kwargs)  # type: ignore[arg-type]
    assert message in str(err.value)
