"""The station's one link to the live controller: the control unit's buttons, the input
sample, the host parameters and the events of a tick, each in one method.

`ControllerLink` uses the controller's `request(action, who=...)` and
`set_parameter(name, value, who=..., role=...)` where the controller has them, and the
control unit's own requests (`select_mode`, `set_enable`, `pump_on`, ...) with the host
parameters held here otherwise: a renamed detail of the controller is a fix in this file.

Every method is called from the controller's thread, between two ticks (the station's
command queue, station.server); nothing here is safe from another thread.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from sprayarm.control import Mode
from sprayarm.errors import InputError
from sprayarm.hydraulics import load_hydraulics
from sprayarm.runtime.controller import ACTIONS, LiveController, Telemetry
from sprayarm.runtime.parameters import HostParameters, ParameterChange, ParameterRow

#: The modes with a button, in the control unit's order.
MODE_BUTTONS = ("manual", "cartesian", "automatic", "programmed")


class Reply(NamedTuple):
    """The controller's answer to a button or a parameter change: accepted, and why not
    (or what was done)."""

    accepted: bool
    reason: str


class UnitView(NamedTuple):
    """What the page shows of the control unit after a tick."""

    mode: str  # the mode in effect: "off", "manual", "cartesian", ...
    state: str  # "off", "ready", "active", "stopping", "fault", "estop"
    lamps: frozenset[str]  # the lit lamps: "mode_cartesian", "pump", "enable", "estop", "fault", ...
    motion_allowed: bool
    pump_on: bool
    measuring: bool
    estop_latched: bool
    fault: str | None


class UnitEventView(NamedTuple):
    """One event of the control unit: time [s], name, detail."""

    t_s: float
    name: str
    detail: str


class ControllerLink:
    """The station's adapter around one LiveController (module docstring)."""

    def __init__(self, controller: LiveController) -> None:
        self.controller = controller
        own = getattr(controller, "parameters", None)
        self._parameters: HostParameters = (
            own
            if isinstance(own, HostParameters)
            else HostParameters.from_description(controller.robot, load_hydraulics(controller.robot))
        )

    # -- buttons ----------------------------------------------------------------------

    def request(self, action: str, *, who: str) -> Reply:
        """Press one of ACTIONS on the control unit; InputError for an unknown action."""
        if action not in ACTIONS:
            raise InputError(f"action {action!r} is not valid; expected one of {', '.join(ACTIONS)}")
        own: Callable[..., Any] | None = getattr(self.controller, "request", None)
        if own is not None:
            reply = own(action, who=who)
            return Reply(bool(reply.accepted), str(reply.reason))
        return self._on_unit(action)

    def _on_unit(self, action: str) -> Reply:
        unit, now = self.controller.unit, self.controller.now_s
        if action.startswith("mode_"):
            name = action.removeprefix("mode_")
            modes = {mode.value: mode for mode in Mode}
            if name not in modes:
                return Reply(False, f"mode {name}: this controller has no such mode")
            reply = unit.select_mode(modes[name], now)
        elif action in ("press_enable", "release_enable"):
            reply = unit.set_enable(action == "press_enable", now)
        elif action == "pump_on":
            reply = unit.pump_on(now)
        elif action == "pump_off":
            reply = unit.pump_off(now)
        elif action == "start_measuring":
            reply = unit.start_measuring(now)
        elif action == "stop_measuring":
            reply = unit.stop_measuring(now)
        elif action == "emergency_stop":
            reply = unit.emergency_stop(now)
        else:
            reply = unit.reset(now)
        return Reply(bool(reply.accepted), str(reply.reason))

    # -- input ------------------------------------------------------------------------

    def submit(self, axes: Any) -> None:
        """One input sample (6,) of deflections in [-1, 1] (controller.submit)."""
        self.controller.submit(np.asarray(axes, dtype=np.float64))

    # -- the tick ---------------------------------------------------------------------

    def tick(self) -> Telemetry:
        """One control period."""
        return self.controller.tick()

    @property
    def now_s(self) -> float:
        """The controller's clock [s]."""
        return self.controller.now_s

    def unit_view(self) -> UnitView:
        """The control unit as the last tick left it."""
        output = self.controller.output
        return UnitView(
            mode=output.mode.value,
            state=output.state.value,
            lamps=frozenset(lamp.value for lamp in output.lamps),
            motion_allowed=bool(output.motion_allowed),
            pump_on=bool(output.pump_on),
            measuring=bool(output.measuring),
            estop_latched=bool(output.estop_latched),
            fault=output.fault,
        )

    def unit_events(self) -> tuple[UnitEventView, ...]:
        """The control unit's events of the last tick."""
        return tuple(
            UnitEventView(float(e.time), str(e.name), str(e.detail)) for e in self.controller.output.events
        )

    # -- host parameters --------------------------------------------------------------

    @property
    def parameters(self) -> HostParameters:
        """The host parameters in force."""
        own = getattr(self.controller, "parameters", None)
        return own if isinstance(own, HostParameters) else self._parameters

    def parameter_rows(self) -> tuple[ParameterRow, ...]:
        """The rows of the host panel (value and range in the edge unit)."""
        return self.parameters.as_rows()

    def set_parameter(self, name: str, value: object, *, who: str, role: str) -> Reply:
        """Change one host parameter through the controller's checks: value "1.2 m" style
        text or an SI number. A refused value: accepted False and the reason."""
        own: Callable[..., Any] | None = getattr(self.controller, "set_parameter", None)
        if own is not None:
            result = own(name, value, who=who, role=role)
            return Reply(bool(result.accepted), str(result.reason))
        moving = bool(self.controller.output.motion_allowed)
        try:
            change = ParameterChange(name=name, value=value, who=who, t_s=self.controller.now_s)
        except InputError as err:
            return Reply(False, str(err))
        result = self._parameters.apply(change, moving=moving, role=role)
        if result.accepted:
            self._parameters = result.parameters
        return Reply(result.accepted, result.reason)
