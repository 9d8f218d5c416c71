"""The station's one link to the live controller: the control unit's buttons, the input
sample, the host parameters and the tick, each in one method (a renamed detail of the
controller is a fix in this file).

Every method is called from the controller's thread, between two ticks (the station's
command queue, station.server); nothing here is safe from another thread.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from sprayarm.errors import InputError
from sprayarm.runtime.controller import ACTIONS, LiveController, Telemetry
from sprayarm.runtime.parameters import HostParameters, ParameterRow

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


class ControllerLink:
    """The station's adapter around one LiveController (module docstring)."""

    def __init__(self, controller: LiveController) -> None:
        self.controller = controller

    # -- buttons ----------------------------------------------------------------------

    def request(self, action: str, *, who: str) -> Reply:
        """Press one of ACTIONS on the control unit; InputError for an unknown action."""
        if action not in ACTIONS:
            raise InputError(f"action {action!r} is not valid; expected one of {', '.join(ACTIONS)}")
        reply = self.controller.request(action, who=who)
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

    # -- host parameters --------------------------------------------------------------

    @property
    def parameters(self) -> HostParameters:
        """The host parameters in force."""
        return self.controller.parameters

    def parameter_rows(self) -> tuple[ParameterRow, ...]:
        """The rows of the host panel (value and range in the edge unit)."""
        return self.parameters.as_rows()

    def set_parameter(self, name: str, value: object, *, who: str, role: str) -> Reply:
        """Change one host parameter through the controller's checks: value "1.2 m" style
        text or an SI number. A refused value: accepted False and the reason."""
        result = self.controller.set_parameter(name, value, who=who, role=role)
        return Reply(bool(result.accepted), str(result.reason))
