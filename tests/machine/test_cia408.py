"""The CiA 408 device state machine of the valves: the control word's levels, the fault
states, a fault reset only on a rising edge of R with no fault pending, and no valve
opening again without a new ACTIVE command after a reset. Examples, then hypothesis."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from sprayarm.machine.canopen import profiles
from sprayarm.machine.canopen.profiles import (
    CONTROL_ACTIVE,
    CONTROL_DISABLED,
    CONTROL_HOLD,
    CONTROL_INIT,
    CW_RESET_FAULT,
    EMCY_RPDO_TIMEOUT,
    ValveState,
    ValveStateMachine,
)

RESET = CW_RESET_FAULT


def test_the_state_follows_the_control_word() -> None:
    dsm = ValveStateMachine()
    assert dsm.state is ValveState.INIT and dsm.status_word == 0b1000
    assert dsm.control(CONTROL_DISABLED) is ValveState.DISABLED and dsm.status_word == 0b1001
    assert dsm.control(CONTROL_HOLD) is ValveState.HOLD and dsm.status_word == 0b1011
    assert dsm.control(CONTROL_ACTIVE) is ValveState.ACTIVE and dsm.status_word == 0b1111
    assert dsm.control(CONTROL_HOLD) is ValveState.HOLD
    assert dsm.control(CONTROL_INIT) is ValveState.INIT
    assert dsm.control(0b0101) is ValveState.DISABLED  # M without H: not more than DISABLED
    assert dsm.control(CONTROL_ACTIVE) is ValveState.ACTIVE  # from INIT straight up


def test_a_fault_holds_the_valve_until_a_reset_edge() -> None:
    dsm = ValveStateMachine()
    dsm.control(CONTROL_ACTIVE)
    assert dsm.fault(EMCY_RPDO_TIMEOUT) is True
    assert dsm.state is ValveState.FAULT_REACTION and dsm.status_word == 0b0111
    assert dsm.fault(EMCY_RPDO_TIMEOUT) is False  # the same fault again: no second EMCY
    assert dsm.control(CONTROL_ACTIVE) is ValveState.FAULT_HOLD
    assert not dsm.state.spool_follows_setpoint
    dsm.clear(EMCY_RPDO_TIMEOUT)
    assert dsm.control(CONTROL_ACTIVE) is ValveState.FAULT_HOLD  # no automatic reset
    assert dsm.control(CONTROL_ACTIVE | RESET) is ValveState.HOLD  # the edge: reset, but not ACTIVE
    assert dsm.control(CONTROL_ACTIVE | RESET) is ValveState.HOLD  # R held: nothing more
    assert dsm.control(CONTROL_ACTIVE) is ValveState.HOLD  # M must drop first
    assert dsm.control(CONTROL_HOLD) is ValveState.HOLD
    assert dsm.control(CONTROL_ACTIVE) is ValveState.ACTIVE


def test_a_reset_with_the_fault_still_pending_does_nothing() -> None:
    dsm = ValveStateMachine()
    dsm.control(CONTROL_HOLD)
    dsm.fault(profiles.EMCY_DEVICE_HARDWARE)
    dsm.control(CONTROL_HOLD)
    assert dsm.control(CONTROL_HOLD | RESET) is ValveState.FAULT_HOLD
    dsm.clear(profiles.EMCY_DEVICE_HARDWARE)
    assert dsm.control(CONTROL_HOLD | RESET) is ValveState.FAULT_HOLD  # R still high: no new edge
    assert dsm.control(CONTROL_HOLD) is ValveState.FAULT_HOLD
    assert dsm.control(CONTROL_HOLD | RESET) is ValveState.HOLD


def test_the_control_word_lowers_a_fault_state_but_never_raises_it() -> None:
    dsm = ValveStateMachine()
    dsm.control(CONTROL_DISABLED)
    dsm.fault(profiles.EMCY_DEVICE_HARDWARE)
    assert dsm.control(CONTROL_ACTIVE) is ValveState.FAULT_DISABLED  # from DISABLED
    dsm = ValveStateMachine()
    dsm.control(CONTROL_ACTIVE)
    dsm.fault(profiles.EMCY_DEVICE_HARDWARE)
    assert dsm.control(CONTROL_DISABLED) is ValveState.FAULT_DISABLED
    assert dsm.control(CONTROL_ACTIVE) is ValveState.FAULT_DISABLED
    assert dsm.control(CONTROL_INIT) is ValveState.FAULT_INIT and dsm.status_word == 0


def test_scaling_of_the_spool_values() -> None:
    assert profiles.spool_to_bus(1.0) == 0x4000 and profiles.spool_to_bus(-1.0) == -0x4000
    assert profiles.spool_to_bus(2.0) == 0x4000  # clamped
    assert profiles.spool_from_bus(0x2000) == 0.5
    assert profiles.spool_from_bus(profiles.spool_to_bus(0.3)) == round(0.3 * 0x4000) / 0x4000


def test_emergency_codes_are_named() -> None:
    assert profiles.decode_emergency(0x12, 0x8250, 0x11, b"").name == "rpdo_timeout"
    assert profiles.decode_emergency(0x12, 0x0000, 0x00, b"").is_reset
    assert profiles.decode_emergency(0x12, 0x1234, 0x01, b"\x01").name == "emcy_0x1234"


EVENTS = st.one_of(
    st.tuples(st.just("word"), st.integers(0, 15)),
    st.tuples(st.just("fault"), st.sampled_from([EMCY_RPDO_TIMEOUT, profiles.EMCY_DEVICE_HARDWARE])),
    st.tuples(st.just("clear"), st.sampled_from([EMCY_RPDO_TIMEOUT, profiles.EMCY_DEVICE_HARDWARE])),
)


@settings(max_examples=400, deadline=None)
@given(st.lists(EVENTS, max_size=40))
def test_the_valve_opens_only_as_commanded(events: list[tuple[str, int]]) -> None:
    """For any sequence of control words, faults and cleared causes: ACTIVE only when the
    last word asked for it; after a fault never ACTIVE again before a rising edge of R
    with no fault pending and, after that edge, a word that does not ask for ACTIVE; and a
    fault state is
    never left without such an edge."""
    dsm = ValveStateMachine()
    last_word = 0
    previous_r = False
    faulted = False  # a fault not yet reset
    rearmed = True  # after the last reset, M was seen low
    for kind, value in events:
        if kind == "fault":
            dsm.fault(value)
            faulted = True
            assert dsm.state.is_fault
            continue
        if kind == "clear":
            dsm.clear(value)
            continue
        edge = bool(value & RESET) and not previous_r
        previous_r = bool(value & RESET)
        was_fault = dsm.state.is_fault
        pending = set(dsm.pending)
        state = dsm.control(value)
        last_word = value
        if was_fault and not (edge and not pending):
            assert state.is_fault, (events, state)
        if was_fault and edge and not pending:
            assert not state.is_fault
            faulted = False
            rearmed = value & 0b111 != 0b111
        elif value & 0b111 != 0b111:
            rearmed = True
        if state is ValveState.ACTIVE:
            assert last_word & 0b111 == 0b111
            assert not faulted and rearmed, (events, state)
        assert state.spool_follows_setpoint == (state is ValveState.ACTIVE)
