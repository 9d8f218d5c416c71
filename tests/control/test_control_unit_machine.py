"""The control unit as a hypothesis state machine: every input in any order, with the
safety invariants of safety.md checked after each step."""

from __future__ import annotations

import math

from hypothesis import event, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

from sprayarm.control import ControlUnit, Lamp, Mode, UnitConfig, UnitOutput, UnitState

CONFIG = UnitConfig(stop_speed_threshold=0.02, stop_ramp_s=0.5, stop_timeout_s=2.0)
MODE_LAMPS = {
    Mode.OFF: Lamp.MODE_OFF,
    Mode.MANUAL: Lamp.MODE_MANUAL,
    Mode.CARTESIAN: Lamp.MODE_CARTESIAN,
    Mode.AUTOMATIC: Lamp.MODE_AUTOMATIC,
}
RARE = st.integers(0, 4)  # disruptive rules act on 0 only, so that long runs of operation occur
SPEEDS = st.one_of(
    st.sampled_from([0.0, 0.0, 0.0, 0.01, 0.019, 0.02, 0.5, 1.0, math.nan, math.inf, -1.0]),
    st.floats(min_value=0.0, max_value=2.0),
)


class ControlUnitMachine(RuleBasedStateMachine):
    """The model tracks only what the operator did; the invariants compare it with the unit."""

    @initialize()
    def start(self) -> None:
        self.scan_ok = False
        self.unit = ControlUnit(scan_valid=lambda: self.scan_ok, config=CONFIG)
        self.now = 0.0
        self.unit.pump_off(self.now)  # sets the unit's clock; changes nothing else
        self.held = False  # the physical enabling device
        self.estop = False  # model of the latch
        self.reset_seen = False
        self.pump_requested_since_reset = False
        self.selected_since_reset = False
        self.enable_pressed_since_reset = False
        self.last_rule = "init"
        self.previous = self.unit.snapshot()

    # -- time and the tick ---------------------------------------------------------------

    @rule(dt=st.sampled_from([0.0, 0.01, 0.01, 0.1, 0.1, 0.3, 0.6, 1.5, 2.5]))
    def advance(self, dt: float) -> None:
        self.now += dt
        self.last_rule = "advance"

    @rule(speed=SPEEDS)
    def tick(self, speed: float) -> None:
        out = self.unit.tick(self.now, speed)
        times = [event.time for event in out.events]
        assert times == sorted(times)
        assert all(t <= out.time for t in times)
        self.last_rule = "tick"

    @rule(
        mode=st.sampled_from(Mode),
        dt=st.sampled_from([0.05, 0.2, 0.4]),
        speed=st.sampled_from([0.0, 0.3, 1.0]),
    )
    def drive_then_switch(self, mode: Mode, dt: float, speed: float) -> None:
        """A tick with the arm moving, a mode request, time, and a tick at `speed`."""
        self.unit.tick(self.now, 0.5)
        reply = self.unit.select_mode(mode, self.now)
        self.selected_since_reset |= reply.accepted
        self.now += dt
        self.unit.tick(self.now, speed)
        self.last_rule = "drive_then_switch"

    # -- requests ------------------------------------------------------------------------

    @rule(mode=st.sampled_from(Mode))
    def select(self, mode: Mode) -> None:
        reply = self.unit.select_mode(mode, self.now)
        if reply.accepted:
            self.selected_since_reset = True
        self.last_rule = "select"

    @rule(held=st.booleans())
    def enable(self, held: bool) -> None:
        edge = held and not self.held
        self.unit.set_enable(held, self.now)
        if edge:
            self.enable_pressed_since_reset = True
        self.held = held
        self.last_rule = "enable" if edge else "enable_level"

    @rule()
    def pump_on(self) -> None:
        self.unit.pump_on(self.now)
        self.pump_requested_since_reset = True
        self.last_rule = "pump_on"

    @rule()
    def pump_off(self) -> None:
        self.unit.pump_off(self.now)
        self.last_rule = "pump_off"

    @rule()
    def start_measuring(self) -> None:
        self.unit.start_measuring(self.now)
        self.last_rule = "start_measuring"

    @rule()
    def stop_measuring(self) -> None:
        self.unit.stop_measuring(self.now)
        self.last_rule = "stop_measuring"

    @rule(dice=RARE)
    def emergency_stop(self, dice: int) -> None:
        if dice:
            return
        assert self.unit.emergency_stop(self.now).accepted
        self.estop = True
        self.last_rule = "estop"

    @rule()
    def reset(self) -> None:
        latched = self.estop or self.unit.snapshot().fault is not None
        reply = self.unit.reset(self.now)
        assert reply.accepted == latched, reply
        if reply.accepted:
            self.estop = False
            self.reset_seen = True
            self.pump_requested_since_reset = False
            self.selected_since_reset = False
            self.enable_pressed_since_reset = False
        self.last_rule = "reset"

    @rule(dice=RARE)
    def fault(self, dice: int) -> None:
        if dice:
            return
        self.unit.set_fault(self.now, "injected")
        self.last_rule = "fault"

    @rule(valid=st.booleans())
    def scan(self, valid: bool) -> None:
        self.scan_ok = valid
        self.last_rule = "scan"

    @rule(
        request=st.sampled_from(["select", "enable", "pump_on", "measure", "reset"]),
        when=st.sampled_from([-1.0, math.nan, math.inf, "soon"]),
        dice=RARE,
    )
    def bad_time(self, request: str, when: object, dice: int) -> None:
        """A request with a time that is earlier, not finite or not a number: refused."""
        if dice:
            return
        now = self.unit.snapshot().time + when if isinstance(when, float) else when
        calls = {
            "select": lambda: self.unit.select_mode(Mode.MANUAL, now),  # type: ignore[arg-type]
            "enable": lambda: self.unit.set_enable(True, now),  # type: ignore[arg-type]
            "pump_on": lambda: self.unit.pump_on(now),  # type: ignore[arg-type]
            "measure": lambda: self.unit.start_measuring(now),  # type: ignore[arg-type]
            "reset": lambda: self.unit.reset(now),  # type: ignore[arg-type]
        }
        reply = calls[request]()
        if request != "enable" or self.held:
            assert not reply.accepted or reply.reason.startswith("already"), reply
        elif not self.held:
            assert not reply.accepted
            self.held = True  # the device is held, but the press did not count
        self.last_rule = "bad_time"

    @rule(value=st.sampled_from(["manual", 1, None, 2.5]), dice=RARE)
    def bad_arguments(self, value: object, dice: int) -> None:
        if dice:
            return
        assert not self.unit.select_mode(value, self.now).accepted  # type: ignore[arg-type]
        assert not self.unit.set_enable(value, self.now).accepted  # type: ignore[arg-type]
        self.held = False  # an invalid enable signal counts as released
        self.last_rule = "bad_arguments"

    # -- invariants ----------------------------------------------------------------------

    @invariant()
    def safety(self) -> None:
        if not hasattr(self, "unit"):
            return
        out = self.unit.snapshot()
        before = self.previous
        # motion only with the enable held, no e-stop, a mode, no fault
        if out.motion_allowed:
            assert out.enable_held and self.held
            assert not out.estop_latched and out.mode is not Mode.OFF and out.fault is None
        # motion and the pump never start but by their own request
        if out.motion_allowed and not before.motion_allowed:
            assert self.last_rule == "enable", self.last_rule
        if out.pump_on and not before.pump_on:
            assert self.last_rule == "pump_on", self.last_rule
        if out.measuring and not before.measuring:
            assert self.last_rule == "start_measuring", self.last_rule
        # a mode change never leaves motion enabled: no motion is carried over
        if out.mode is not before.mode:
            assert not out.motion_allowed
            if out.mode is Mode.AUTOMATIC:
                assert self.scan_ok
        # after a reset nothing until new explicit requests
        if self.reset_seen:
            assert not out.pump_on or self.pump_requested_since_reset
            if out.motion_allowed:
                assert self.selected_since_reset and self.enable_pressed_since_reset
        # the e-stop latch
        assert out.estop_latched == self.estop
        if out.estop_latched or out.fault is not None:
            assert not out.pump_on and not out.measuring and not out.motion_allowed and not out.stopping
        if out.pump_on:
            assert out.mode is not Mode.OFF
        self.check_scale(out)
        self.check_lamps(out)
        self.check_state(out)
        event(f"{out.state.name} scale<1={0 < out.velocity_scale < 1} pump={out.pump_on}")
        self.previous = out

    @staticmethod
    def check_scale(out: UnitOutput) -> None:
        assert 0.0 <= out.velocity_scale <= 1.0
        assert (out.velocity_scale > 0.0) == out.motion_allowed
        if out.motion_allowed and not out.stopping:
            assert out.velocity_scale == 1.0

    @staticmethod
    def check_lamps(out: UnitOutput) -> None:
        expected = {MODE_LAMPS[out.mode]}
        for lamp, on in (
            (Lamp.PUMP, out.pump_on),
            (Lamp.MEASURING, out.measuring),
            (Lamp.ESTOP, out.estop_latched),
            (Lamp.ENABLE, out.motion_allowed),
            (Lamp.FAULT, out.fault is not None),
        ):
            if on:
                expected.add(lamp)
        assert out.lamps == frozenset(expected)

    @staticmethod
    def check_state(out: UnitOutput) -> None:
        if out.estop_latched:
            assert out.state is UnitState.ESTOP
        elif out.fault is not None:
            assert out.state is UnitState.FAULT
        elif out.stopping:
            assert out.state is UnitState.STOPPING and out.pending_mode is not None
        elif out.motion_allowed:
            assert out.state is UnitState.ACTIVE
        else:
            assert out.state is (UnitState.OFF if out.mode is Mode.OFF else UnitState.READY)
        assert out.stopping == (out.pending_mode is not None)


ControlUnitMachine.TestCase.settings = settings(
    max_examples=1000, stateful_step_count=100, deadline=None, derandomize=True, database=None
)
TestControlUnitMachine = ControlUnitMachine.TestCase
