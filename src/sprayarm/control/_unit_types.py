"""The vocabulary of the control unit: modes, states, lamps, events and its output."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum, StrEnum
from typing import Any, NamedTuple

import numpy as np

from sprayarm.control._commands import check_positive, check_real
from sprayarm.errors import InputError


class Mode(Enum):
    """Operating modes, one button each on the control unit (paper 5)."""

    OFF = "off"
    MANUAL = "manual"  # each actuator on its own, like the original control unit
    CARTESIAN = "cartesian"  # the nozzle guided with the space mouse
    AUTOMATIC = "automatic"  # wall following on a valid scan
    PROGRAMMED = "programmed"  # a loaded path (a scenario's, the area planner's)


class UnitState(Enum):
    """Where the unit's state machine is (derived; for display and tests)."""

    OFF = "off"  # mode OFF, no fault, no e-stop
    READY = "ready"  # a mode selected, motion not enabled
    ACTIVE = "active"  # motion allowed
    STOPPING = "stopping"  # controlled stop before a mode change
    FAULT = "fault"  # stopped on a fault; needs a reset
    ESTOP = "estop"  # emergency stop latched; needs a reset


class Lamp(Enum):
    """Lamps of the control unit: "the chosen functions are confirmed by lighting of the
    corresponding buttons" (paper 5)."""

    MODE_OFF = "mode_off"
    MODE_MANUAL = "mode_manual"
    MODE_CARTESIAN = "mode_cartesian"
    MODE_AUTOMATIC = "mode_automatic"
    MODE_PROGRAMMED = "mode_programmed"
    PUMP = "pump"  # the concrete pump is on
    MEASURING = "measuring"  # the scan program runs
    ESTOP = "estop"  # the emergency stop is latched
    ENABLE = "enable"  # motion is allowed (the enabling device was accepted)
    FAULT = "fault"  # a fault holds the unit


MODE_LAMPS = {
    Mode.OFF: Lamp.MODE_OFF,
    Mode.MANUAL: Lamp.MODE_MANUAL,
    Mode.CARTESIAN: Lamp.MODE_CARTESIAN,
    Mode.AUTOMATIC: Lamp.MODE_AUTOMATIC,
    Mode.PROGRAMMED: Lamp.MODE_PROGRAMMED,
}


class EventName(StrEnum):
    """Names of the protocol events of the unit."""

    MODE_CHANGED = "mode_changed"
    MODE_REFUSED = "mode_refused"
    STOP_STARTED = "stop_started"  # controlled stop before a mode change
    ENABLED = "enabled"
    ENABLE_REFUSED = "enable_refused"
    ENABLE_RELEASED = "enable_released"  # passive stop
    PUMP_ON = "pump_on"
    PUMP_OFF = "pump_off"
    PUMP_REFUSED = "pump_refused"
    MEASURING_STARTED = "measuring_started"
    MEASURING_STOPPED = "measuring_stopped"
    MEASURING_REFUSED = "measuring_refused"
    ESTOP = "estop"
    RESET = "reset"
    RESET_REFUSED = "reset_refused"
    FAULT = "fault"
    ARM_SPEED_INVALID = "arm_speed_invalid"
    REQUEST_INVALID = "request_invalid"  # a request with a bad time or argument


class UnitEvent(NamedTuple):
    """One protocol record: receiver time [s], what happened, and why or with what."""

    time: float
    name: EventName
    detail: str


class Reply(NamedTuple):
    """The unit's answer to one request."""

    accepted: bool
    reason: str


@dataclass(frozen=True)
class UnitOutput:
    """What the unit decides for one control tick."""

    time: float  # [s] receiver time of this output
    mode: Mode  # the mode in effect (during STOPPING: the old one)
    state: UnitState
    motion_allowed: bool  # the arm may move (scaled by velocity_scale)
    velocity_scale: float  # in [0, 1]: 1 normal, ramping to 0 in a controlled stop, 0 if no motion
    pump_on: bool
    measuring: bool
    estop_latched: bool
    stopping: bool  # a controlled stop before a mode change is in progress
    pending_mode: Mode | None  # the mode that takes effect once the arm has stopped
    enable_held: bool  # the enabling device as last reported
    fault: str | None  # why the unit holds in FAULT, None without a fault
    lamps: frozenset[Lamp]
    events: tuple[UnitEvent, ...]  # since the previous tick


@dataclass(frozen=True)
class UnitConfig:
    """stop_speed_threshold: normalised arm speed (e.g. max |qdot_i| / v_max_i) in (0, 1]
    below which the arm counts as stopped. stop_ramp_s [s]: time of the velocity_scale ramp
    from 1 to 0 in a controlled stop. stop_timeout_s [s] (>= stop_ramp_s): a controlled stop
    not finished by then is a fault."""

    stop_speed_threshold: float = 0.02
    stop_ramp_s: float = 1.0
    stop_timeout_s: float = 5.0

    def __post_init__(self) -> None:
        threshold = check_real("stop_speed_threshold", self.stop_speed_threshold)
        if not (math.isfinite(threshold) and 0.0 < threshold <= 1.0):
            raise InputError(
                f"stop_speed_threshold: {self.stop_speed_threshold!r} is not valid;"
                " expected a value in (0, 1]"
            )
        ramp = check_positive("stop_ramp_s", self.stop_ramp_s, "s")
        timeout = check_positive("stop_timeout_s", self.stop_timeout_s, "s")
        if timeout < ramp:
            raise InputError(
                f"stop_timeout_s: {timeout!r} is not valid; expected at least stop_ramp_s = {ramp!r} [s]"
            )


# -- helpers of the unit: parsing its inputs and deriving what it shows ---------------------

_REAL = (int, float, np.integer, np.floating)


def time_problem(now: Any, previous: float | None) -> str | None:
    """What is wrong with a receiver time [s] given the previous one; None if it is valid
    (a finite number, not before the previous one)."""
    if isinstance(now, bool) or not isinstance(now, _REAL):
        return f"time {now!r} is not a number"
    if not math.isfinite(float(now)):
        return f"time {now!r} is not finite"
    if previous is not None and float(now) < previous:
        return f"time {float(now)!r} is before the previous {previous!r}"
    return None


def speed_or_none(arm_speed: Any) -> float | None:
    """A measured arm speed: a finite number >= 0, else None (unknown)."""
    if isinstance(arm_speed, bool) or not isinstance(arm_speed, _REAL):
        return None
    speed = float(arm_speed)
    return speed if math.isfinite(speed) and speed >= 0.0 else None
