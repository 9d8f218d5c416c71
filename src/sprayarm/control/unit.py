"""The operator's control unit (paper 5) as a state machine.

Inputs are requests stamped with the receiver's time `now` [s] (one monotonic clock) and
`tick(now, arm_speed)` once per control tick; `tick` returns the `UnitOutput` the rest of
the tick obeys. Requests never raise: an invalid one is refused with an event saying why.

Rules (safety.md, ISO 13850, IEC 62745):
- Motion only while the enabling device is held, after a press (rising edge) accepted in a
  selected mode; releasing it is a passive stop. A press that is refused (mode OFF, e-stop,
  fault, mode change in progress) does not count later: release and press again.
- A mode change while the arm moves is a controlled stop first (STOPPING: velocity_scale
  ramps from 1 to 0 over stop_ramp_s); the new mode takes effect once the measured arm
  speed is under stop_speed_threshold. A stop not finished within stop_timeout_s is a
  FAULT. Every mode change disarms the enable, so no setpoint or motion is carried over:
  the operator presses the enable again in the new mode. An unknown arm speed (before the
  first tick, or NaN) counts as moving, never as 0.
- The e-stop is always accepted and latches until `reset`; it stops pump, measuring and
  motion. A fault (stop timeout, a bad clock, `set_fault`) does the same.
- `reset` (only with an e-stop latched or a fault) puts the unit in mode OFF with the pump
  off and the enable disarmed: motion needs a mode selected and the enable pressed again;
  the pump needs `pump_on` again. Reset never restarts anything.
- The pump runs only after `pump_on` in a selected mode; mode OFF switches it off. The
  scan program (`start_measuring`) starts only with the arm stopped; while it runs the
  mode cannot change. AUTOMATIC is selectable only while `scan_valid()` says so, and
  PROGRAMMED only while `path_loaded()` says a path is loaded.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from sprayarm.control._unit_state import UnitData
from sprayarm.control._unit_types import (
    EventName,
    Mode,
    Reply,
    UnitConfig,
    UnitOutput,
    speed_or_none,
    time_problem,
)


def _no_scan() -> bool:
    return False


class ControlUnit:
    """scan_valid: tells whether a valid wall scan exists (AUTOMATIC needs one); without
    it AUTOMATIC is always refused. path_loaded: whether a programmed path is loaded
    (PROGRAMMED needs one); without it PROGRAMMED is refused. config: stop thresholds
    and times."""

    def __init__(
        self,
        *,
        scan_valid: Callable[[], bool] | None = None,
        path_loaded: Callable[[], bool] | None = None,
        config: UnitConfig | None = None,
    ) -> None:
        self.config = config if config is not None else UnitConfig()
        self._scan_valid = scan_valid if scan_valid is not None else _no_scan
        self._path_loaded = path_loaded if path_loaded is not None else _no_scan
        self._data = UnitData()

    # -- requests ------------------------------------------------------------------------

    def select_mode(self, mode: Mode, now: float) -> Reply:
        """Request a mode (a mode button). While the arm moves: controlled stop first."""
        problem = self._advance(now) or self._blocked() or self._mode_problem(mode)
        if problem:
            return self._refuse(EventName.MODE_REFUSED, problem)
        if self._data.pending is not None:
            self._data.pending = mode
            return self._accept(EventName.STOP_STARTED, f"controlled stop continues, then {mode.value}")
        if mode is self._data.mode:
            return Reply(True, f"already in {mode.value}")
        if self._arm_stopped():
            self._switch(mode)
            return Reply(True, f"mode {mode.value}")
        self._data.pending, self._data.stop_started = mode, self._data.time()
        speed = "unknown" if self._data.arm_speed is None else f"{self._data.arm_speed:.3g}"
        return self._accept(EventName.STOP_STARTED, f"arm speed {speed}: controlled stop, then {mode.value}")

    def set_enable(self, held: bool, now: float) -> Reply:
        """The enabling device: motion only while held after an accepted press."""
        if not isinstance(held, (bool, np.bool_)):
            self._release("invalid enable signal taken as released")
            return self._refuse(EventName.REQUEST_INVALID, f"held: {held!r} is not a bool: taken as released")
        problem = self._advance(now)
        if not held:
            self._release("passive stop" if self._data.motion_ok() else "released")
            return Reply(True, "released")
        if self._data.enable_held:
            return Reply(True, "already held")
        self._data.enable_held = True
        problem = problem or self._not_ready()
        if problem:
            return self._refuse(EventName.ENABLE_REFUSED, f"{problem}; release and press again")
        self._data.armed = True
        return self._accept(EventName.ENABLED, f"motion enabled in {self._data.mode.value}")

    def pump_on(self, now: float) -> Reply:
        """Switch the concrete pump on (only in a selected mode, no e-stop, no fault)."""
        problem = self._advance(now) or self._not_ready()
        if problem:
            return self._refuse(EventName.PUMP_REFUSED, problem)
        if self._data.pump:
            return Reply(True, "already on")
        self._data.pump = True
        return self._accept(EventName.PUMP_ON, "by the operator")

    def pump_off(self, now: float) -> Reply:
        """Switch the concrete pump off (always accepted)."""
        self._advance(now)
        if self._data.pump:
            self._data.pump = False
            self._data.log(EventName.PUMP_OFF, "by the operator")
        return Reply(True, "pump off")

    def start_measuring(self, now: float) -> Reply:
        """Start the scan program (only with the arm stopped, no e-stop, no fault)."""
        problem = self._advance(now) or self._blocked()
        if not problem and self._data.pending is not None:
            problem = "mode change in progress"
        if not problem and self._data.measuring:
            return Reply(True, "already measuring")
        if not problem and not self._arm_stopped():
            speed = "unknown" if self._data.arm_speed is None else f"{self._data.arm_speed:.3g}"
            problem = f"arm not stopped (speed {speed}, threshold {self.config.stop_speed_threshold:g})"
        if problem:
            return self._refuse(EventName.MEASURING_REFUSED, problem)
        self._data.measuring = True
        return self._accept(EventName.MEASURING_STARTED, "scan program started")

    def stop_measuring(self, now: float, detail: str = "by the operator") -> Reply:
        """Stop the scan program (always accepted); detail: why (the operator, or the
        controller when the program has finished or cannot run)."""
        self._advance(now)
        if self._data.measuring:
            self._data.measuring = False
            self._data.log(EventName.MEASURING_STOPPED, str(detail))
        return Reply(True, "not measuring")

    def emergency_stop(self, now: float) -> Reply:
        """The e-stop: always accepted, latched until `reset`."""
        problem = self._advance(now)
        stopped = self._stop_everything()
        already = "already latched; " if self._data.estop else ""
        self._data.estop = True
        note = f" (request time invalid: {problem})" if problem else ""
        return self._accept(EventName.ESTOP, f"{already}stopped: {stopped}{note}")

    def reset(self, now: float) -> Reply:
        """Intentional reset of a latched e-stop or a fault: mode OFF, pump off, enable
        disarmed. Nothing restarts."""
        problem = self._advance(now)
        if not problem and not self._data.estop and self._data.fault is None:
            problem = "nothing to reset (no e-stop latched, no fault)"
        if problem:
            return self._refuse(EventName.RESET_REFUSED, problem)
        latched = (
            ("e-stop", self._data.estop),
            (f"fault ({self._data.fault})", self._data.fault is not None),
        )
        cleared = ", ".join(what for what, on in latched if on)
        self._stop_everything()
        self._data.estop, self._data.fault, self._data.mode = False, None, Mode.OFF
        return self._accept(EventName.RESET, f"cleared {cleared}; mode off: select a mode, press the enable")

    def set_fault(self, now: float, reason: str) -> Reply:
        """A fault found elsewhere (supervisor, backend): stop and hold until `reset`."""
        problem = self._advance(now)
        note = f" (request time invalid: {problem})" if problem else ""
        self._enter_fault((str(reason) or "unspecified fault") + note)
        return Reply(True, "fault latched")

    # -- the tick ------------------------------------------------------------------------

    def tick(self, now: float, arm_speed: float) -> UnitOutput:
        """One control tick. arm_speed: measured normalised arm speed (e.g. max |qdot_i| /
        v_max_i), >= 0; NaN, inf or negative count as unknown (moving). Returns the output
        with the events since the previous tick."""
        problem = self._advance(now)
        if problem:
            self._enter_fault(f"receiver clock: {problem}")
        self._measure_speed(arm_speed)
        if self._data.pending is not None:
            if self._arm_stopped():
                self._finish_stop(self._data.pending)
            elif self._data.time() - self._data.stop_started >= self.config.stop_timeout_s:
                speed = "unknown" if self._data.arm_speed is None else f"{self._data.arm_speed:.3g}"
                self._enter_fault(
                    f"controlled stop not finished within {self.config.stop_timeout_s:g} s"
                    f" (arm speed {speed})"
                )
        return self._data.output(self.config.stop_ramp_s, drain=True)

    def snapshot(self) -> UnitOutput:
        """The output at the latest time, without taking the pending events."""
        return self._data.output(self.config.stop_ramp_s, drain=False)

    # -- internals -----------------------------------------------------------------------

    def _advance(self, now: Any) -> str | None:
        """Take a valid, non-decreasing receiver time; else say what is wrong with it."""
        problem = time_problem(now, self._data.now)
        if problem is None:
            self._data.now = float(now)
        return problem

    def _accept(self, name: EventName, detail: str) -> Reply:
        self._data.log(name, detail)
        return Reply(True, detail)

    def _refuse(self, name: EventName, reason: str) -> Reply:
        self._data.log(name, reason)
        return Reply(False, reason)

    def _blocked(self) -> str | None:
        if self._data.estop:
            return "emergency stop latched: reset first"
        if self._data.fault is not None:
            return f"fault ({self._data.fault}): reset first"
        return None

    def _not_ready(self) -> str | None:
        """Why nothing may be started now (e-stop, fault, mode OFF, mode change)."""
        if blocked := self._blocked():
            return blocked
        if self._data.mode is Mode.OFF:
            return "mode OFF: select a mode first"
        return "mode change in progress" if self._data.pending is not None else None

    def _mode_problem(self, mode: Any) -> str | None:
        if not isinstance(mode, Mode):
            return f"mode {mode!r} is not one of {[m.name for m in Mode]}"
        if self._data.measuring:
            return "measuring: stop the scan program first"
        if mode is Mode.PROGRAMMED:
            return self._path_problem()
        return self._scan_problem() if mode is Mode.AUTOMATIC else None

    def _path_problem(self) -> str | None:
        try:
            loaded = bool(self._path_loaded())
        except Exception as err:  # a failing check counts as no path
            return f"programmed refused: path check failed ({err!r})"
        return None if loaded else "programmed refused: no path loaded"

    def _scan_problem(self) -> str | None:
        try:
            valid = bool(self._scan_valid())
        except Exception as err:  # a failing check counts as no scan
            return f"automatic refused: scan check failed ({err!r})"
        return None if valid else "automatic refused: no valid scan (measure the wall first)"

    def _finish_stop(self, mode: Mode) -> None:
        """The arm has stopped: the pending mode takes effect (AUTOMATIC only if the scan
        is still valid; else the old mode stays, disarmed)."""
        problem = self._scan_problem() if mode is Mode.AUTOMATIC else None
        problem = self._path_problem() if mode is Mode.PROGRAMMED else problem
        if problem is None:
            self._switch(mode)
            return
        self._data.pending, self._data.armed = None, False
        self._data.log(EventName.MODE_REFUSED, f"{problem}; arm stopped, {self._data.mode.value} kept")

    def _arm_stopped(self) -> bool:
        return self._data.arm_speed is not None and self._data.arm_speed < self.config.stop_speed_threshold

    def _measure_speed(self, arm_speed: Any) -> None:
        speed = speed_or_none(arm_speed)
        if speed is None and not self._data.speed_invalid:  # logged once per invalid spell
            self._data.log(EventName.ARM_SPEED_INVALID, f"arm speed {arm_speed!r}: taken as moving")
        self._data.arm_speed, self._data.speed_invalid = speed, speed is None

    def _switch(self, mode: Mode) -> None:
        old, self._data.mode, self._data.pending, self._data.armed = self._data.mode, mode, None, False
        self._data.log(EventName.MODE_CHANGED, f"{old.value} -> {mode.value}; press the enable to move")
        if mode is Mode.OFF and self._data.pump:
            self._data.pump = False
            self._data.log(EventName.PUMP_OFF, "mode off")

    def _release(self, detail: str) -> None:
        if self._data.enable_held:
            self._data.log(EventName.ENABLE_RELEASED, detail)
        self._data.enable_held, self._data.armed = False, False

    def _stop_everything(self) -> str:
        stopped = [
            what
            for what, on in (
                ("pump", self._data.pump),
                ("measuring", self._data.measuring),
                ("motion", self._data.motion_ok()),
            )
            if on
        ]
        self._data.pump = self._data.measuring = self._data.armed = False
        self._data.pending = None
        return ", ".join(stopped) or "nothing running"

    def _enter_fault(self, reason: str) -> None:
        stopped = self._stop_everything()
        if self._data.fault is None:
            self._data.fault = reason
        self._data.log(EventName.FAULT, f"{reason}; stopped: {stopped}")
