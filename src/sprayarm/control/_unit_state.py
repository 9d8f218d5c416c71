"""The state of the control unit as plain data, and what it shows (output, lamps).

`UnitData` is what `ControlUnit` changes; everything derived from it (motion allowed,
velocity scale, lamps, state) is computed here and nowhere else.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from sprayarm.control._unit_types import (
    MODE_LAMPS,
    EventName,
    Lamp,
    Mode,
    UnitEvent,
    UnitOutput,
    UnitState,
)


@dataclass
class UnitData:
    """The mutable state of one control unit."""

    mode: Mode = Mode.OFF
    pending: Mode | None = None  # not None: STOPPING towards this mode
    stop_started: float = 0.0  # [s] start of the controlled stop
    enable_held: bool = False
    armed: bool = False  # an accepted enable press in the current mode
    pump: bool = False
    measuring: bool = False
    estop: bool = False
    fault: str | None = None
    arm_speed: float | None = None  # None: unknown, counts as moving
    speed_invalid: bool = False  # the latest tick's arm speed was invalid
    now: float | None = None  # [s] the latest valid receiver time
    events: list[UnitEvent] = field(default_factory=list)

    def time(self) -> float:
        """The latest valid receiver time [s] (0 before any)."""
        return self.now if self.now is not None else 0.0

    def log(self, name: EventName, detail: str) -> None:
        """Record an event at the latest time."""
        self.events.append(UnitEvent(self.time(), name, detail))

    def motion_ok(self) -> bool:
        """Every condition of motion holds (the ramp aside)."""
        return (
            self.mode is not Mode.OFF
            and self.armed
            and self.enable_held
            and not self.estop
            and self.fault is None
        )

    def velocity_scale(self, ramp_s: float) -> float:
        """1 normal, ramping to 0 over ramp_s [s] in a controlled stop, 0 without motion."""
        if not self.motion_ok():
            return 0.0
        if self.pending is None:
            return 1.0
        return max(0.0, 1.0 - (self.time() - self.stop_started) / ramp_s)

    def output(self, ramp_s: float, *, drain: bool) -> UnitOutput:
        """The output now; drain: hand over the events (they are then cleared)."""
        scale = self.velocity_scale(ramp_s)
        allowed = scale > 0.0
        events = tuple(self.events)
        if drain:
            self.events.clear()
        return UnitOutput(
            time=self.time(),
            mode=self.mode,
            state=state_for(
                self.mode,
                estop=self.estop,
                fault=self.fault is not None,
                stopping=self.pending is not None,
                motion=allowed,
            ),
            motion_allowed=allowed,
            velocity_scale=scale,
            pump_on=self.pump,
            measuring=self.measuring,
            estop_latched=self.estop,
            stopping=self.pending is not None,
            pending_mode=self.pending,
            enable_held=self.enable_held,
            fault=self.fault,
            lamps=lamps_for(
                self.mode,
                pump=self.pump,
                measuring=self.measuring,
                estop=self.estop,
                motion=allowed,
                fault=self.fault is not None,
            ),
            events=events,
        )


def lamps_for(
    mode: Mode, *, pump: bool, measuring: bool, estop: bool, motion: bool, fault: bool
) -> frozenset[Lamp]:
    """The lit lamps: the button of the mode in effect and each function that is on."""
    lit = {MODE_LAMPS[mode]}
    for lamp, on in (
        (Lamp.PUMP, pump),
        (Lamp.MEASURING, measuring),
        (Lamp.ESTOP, estop),
        (Lamp.ENABLE, motion),
        (Lamp.FAULT, fault),
    ):
        if on:
            lit.add(lamp)
    return frozenset(lit)


def state_for(mode: Mode, *, estop: bool, fault: bool, stopping: bool, motion: bool) -> UnitState:
    """The UnitState, the first that applies of ESTOP, FAULT, STOPPING, ACTIVE, OFF, READY."""
    if estop:
        return UnitState.ESTOP
    if fault:
        return UnitState.FAULT
    if stopping:
        return UnitState.STOPPING
    if motion:
        return UnitState.ACTIVE
    return UnitState.OFF if mode is Mode.OFF else UnitState.READY
