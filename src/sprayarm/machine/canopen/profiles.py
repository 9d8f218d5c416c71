"""What the device profiles define: the CiA 408 valve's device state machine, the CiA 406
encoder's words, the emergency (EMCY) codes and the scaling of values on the bus.

CiA 408 device state machine (DSM), as the valve's control word 0x6040 and status word
0x6041 speak it (bits 0-3: D disabled, H hold, M device mode active; R is "reset fault"
in the control word and "ready" in the status word):

    state            status RMHD   spool
    INIT             1000          fail-safe (centred)
    DISABLED         1001          fail-safe (centred)
    HOLD             1011          hold set-point 0x6314 (centred)
    ACTIVE           1111          set-point 0x6300 from the bus
    FAULT_REACTION   0111          centred; EMCY sent on entering
    FAULT_HOLD       0011          hold set-point (centred)
    FAULT_DISABLED   0001          fail-safe (centred)
    FAULT_INIT       0000          fail-safe (centred)

Outside the fault states the state follows the control word: MHD = 111 ACTIVE, x11 HOLD,
xx1 DISABLED, else INIT. A fault (an RPDO deadline missed, a device fault) goes through
FAULT_REACTION to FAULT_HOLD (to FAULT_DISABLED from DISABLED or INIT). In a fault state
the control word can lower the state but never raise it; the fault is left only on a
rising edge of R with no fault pending; the state then follows the control word again
(at most HOLD, see below). sprayarm adds one rule
for the machine's safety: after a fault reset the valve enters ACTIVE only after the
control word has stopped asking for ACTIVE (MHD = 111) and asked again, so that a reset
alone never opens a valve.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

#: device type 0x1000: profile number in bits 0-15, additional information in 16-31
PROFILE_VALVE = 408
PROFILE_ENCODER = 406
ENCODER_ROTARY_MULTI_TURN = 0x0002  # CiA 406 additional information
ENCODER_LINEAR_ABSOLUTE = 0x0007
VALVE_DEVICE_TYPE = PROFILE_VALVE
ROTARY_ENCODER_DEVICE_TYPE = (ENCODER_ROTARY_MULTI_TURN << 16) | PROFILE_ENCODER
LINEAR_ENCODER_DEVICE_TYPE = (ENCODER_LINEAR_ABSOLUTE << 16) | PROFILE_ENCODER
#: the pump controller: a CiA 404 measuring device (two analog inputs: pressure, flow)
PROFILE_MEASURING = 404
PUMP_DEVICE_TYPE = PROFILE_MEASURING

#: spool set-point and actual value on the bus: 0x4000 = 100 % (CiA 408)
SPOOL_FULL_SCALE = 0x4000
#: device mode 0x6042: set-point input via the bus
DEVICE_MODE_BUS = 1

# control word 0x6040 bits
CW_DISABLED = 0x0001
CW_HOLD = 0x0002
CW_ACTIVE = 0x0004
CW_RESET_FAULT = 0x0008
#: control words for the three operating levels
CONTROL_INIT = 0x0000
CONTROL_DISABLED = CW_DISABLED
CONTROL_HOLD = CW_DISABLED | CW_HOLD
CONTROL_ACTIVE = CW_DISABLED | CW_HOLD | CW_ACTIVE

# CiA 406 alarms 0x6503
ALARM_POSITION_ERROR = 0x0001


class ValveState(enum.IntEnum):
    """States of the CiA 408 device state machine; the value is the status word's RMHD."""

    INIT = 0b1000
    DISABLED = 0b1001
    HOLD = 0b1011
    ACTIVE = 0b1111
    FAULT_REACTION = 0b0111
    FAULT_HOLD = 0b0011
    FAULT_DISABLED = 0b0001
    FAULT_INIT = 0b0000

    @property
    def is_fault(self) -> bool:
        """True in the four fault states (status bit R clear)."""
        return not self.value & 0b1000

    @property
    def spool_follows_setpoint(self) -> bool:
        """Only ACTIVE opens the valve to the bus set-point; every other state centres it."""
        return self is ValveState.ACTIVE


_FAULT_OF = {
    ValveState.INIT: ValveState.FAULT_INIT,
    ValveState.DISABLED: ValveState.FAULT_DISABLED,
    ValveState.HOLD: ValveState.FAULT_HOLD,
}
_LEVEL = (ValveState.INIT, ValveState.DISABLED, ValveState.HOLD, ValveState.ACTIVE)


def requested_state(control_word: int) -> ValveState:
    """The operating state the control word's MHD bits ask for."""
    bits = control_word & 0b111
    if bits == 0b111:
        return ValveState.ACTIVE
    if bits & 0b011 == 0b011:
        return ValveState.HOLD
    if bits & 0b001:
        return ValveState.DISABLED
    return ValveState.INIT


class ValveStateMachine:
    """The CiA 408 DSM of one valve. `control(word)` applies a control word, `fault(code)`
    a detected fault, `clear(code)` its cause gone; `state` is the present state."""

    def __init__(self) -> None:
        self.state = ValveState.INIT
        self.pending: set[int] = set()  # EMCY codes of faults whose cause is still there
        self._reset_bit = False
        self._needs_rearm = False  # after a fault reset: ACTIVE must be asked for anew
        self._before_fault = ValveState.INIT

    @property
    def status_word(self) -> int:
        """0x6041: the RMHD bits of the state."""
        return int(self.state.value)

    def control(self, word: int) -> ValveState:
        """Apply control word 0x6040; returns the new state."""
        reset_edge = bool(word & CW_RESET_FAULT) and not self._reset_bit
        self._reset_bit = bool(word & CW_RESET_FAULT)
        wanted = requested_state(word)
        if wanted is not ValveState.ACTIVE:
            self._needs_rearm = False
        if self.state is ValveState.FAULT_REACTION:
            self.state = _FAULT_OF[_LEVEL[min(_LEVEL.index(self._before_fault), 2)]]
        if self.state.is_fault:
            if not (reset_edge and not self.pending):
                lowered = _FAULT_OF[_LEVEL[min(_LEVEL.index(wanted), 2)]]
                self.state = min(self.state, lowered, key=_FAULT_RANK.__getitem__)
                return self.state
            self._needs_rearm = wanted is ValveState.ACTIVE
        if wanted is ValveState.ACTIVE and self._needs_rearm:
            wanted = ValveState.HOLD
        self.state = wanted
        return self.state

    def fault(self, code: int) -> bool:
        """A fault with EMCY `code` was detected; returns True when it is new (an EMCY is due).
        The valve enters FAULT_REACTION (spool centred); the next `control` settles it in
        FAULT_HOLD (FAULT_DISABLED from DISABLED, FAULT_INIT from INIT)."""
        new = code not in self.pending
        self.pending.add(code)
        if not self.state.is_fault:
            self._before_fault = self.state
            self.state = ValveState.FAULT_REACTION
        return new

    def clear(self, code: int) -> None:
        """The cause of fault `code` is gone; the fault state stays until a reset."""
        self.pending.discard(code)


_FAULT_RANK = {ValveState.FAULT_INIT: 0, ValveState.FAULT_DISABLED: 1, ValveState.FAULT_HOLD: 2}


# -- emergency messages -----------------------------------------------------------------------

EMCY_RESET = 0x0000
EMCY_DEVICE_HARDWARE = 0x5000
EMCY_HEARTBEAT = 0x8130
EMCY_RPDO_TIMEOUT = 0x8250
EMCY_POSITION_ERROR = 0xFF01  # manufacturer-specific: an encoder's position alarm (0x6503 bit 0)

#: EMCY error code -> fault name (the codes of CiA 301 and of these nodes)
EMCY_FAULTS: dict[int, str] = {
    0x1000: "generic_error",
    0x2310: "output_current",
    0x3100: "supply_voltage",
    0x4200: "device_temperature",
    EMCY_DEVICE_HARDWARE: "device_hardware",
    0x8110: "can_overrun",
    0x8120: "can_error_passive",
    EMCY_HEARTBEAT: "heartbeat_error",
    0x8140: "bus_off_recovered",
    0x8210: "pdo_length",
    EMCY_RPDO_TIMEOUT: "rpdo_timeout",
    EMCY_POSITION_ERROR: "encoder_position_error",
}


@dataclass(frozen=True)
class Emergency:
    """An EMCY message decoded: code 0x603F-style, error register 0x1001, the fault name."""

    node_id: int
    code: int
    register: int
    data: bytes
    name: str  # EMCY_FAULTS[code], "error_reset" for 0x0000, else "emcy_0xXXXX"

    @property
    def is_reset(self) -> bool:
        """The node reports its errors gone (code 0x0000)."""
        return self.code == EMCY_RESET


def decode_emergency(node_id: int, code: int, register: int, data: bytes) -> Emergency:
    """An EMCY frame's fields as an Emergency with its fault name."""
    name = "error_reset" if code == EMCY_RESET else EMCY_FAULTS.get(code, f"emcy_0x{code:04X}")
    return Emergency(node_id, code, register, bytes(data), name)


def spool_to_bus(command: float) -> int:
    """A valve command in [-1, 1] as the INTEGER16 set-point (0x4000 = 100 %)."""
    return max(-SPOOL_FULL_SCALE, min(SPOOL_FULL_SCALE, round(command * SPOOL_FULL_SCALE)))


def spool_from_bus(value: int) -> float:
    """The INTEGER16 set-point or actual value as a fraction in [-1, 1]."""
    return value / SPOOL_FULL_SCALE


# -- the pump controller's process values ---------------------------------------------------------


def pump_pressure_bar(nominal_pa: float, supply: float) -> float:
    """The simulated pump's outlet pressure [bar] for its supply factor (1: it keeps up).

    A load-sensing pump holds its pressure while it delivers what the valves ask; at its
    flow limit the valves share less oil than they ask and the pressure across them falls
    with the square of that share (the orifice law, flow ~ sqrt(pressure)):
    p = p_nominal * supply^2. `supply_from_pressure` is its inverse, the master's side."""
    share = min(max(supply, 0.0), 1.0)
    return nominal_pa * share * share / 1e5


def supply_from_pressure(nominal_pa: float, pressure_bar: float) -> float:
    """The supply factor in [0, 1] that the pump's pressure [bar] reveals (the inverse of
    `pump_pressure_bar`; 1 at or above the nominal pressure)."""
    ratio = pressure_bar * 1e5 / nominal_pa
    return 1.0 if ratio >= 1.0 else (max(ratio, 0.0) ** 0.5)
