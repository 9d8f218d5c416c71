"""The control layer: the operator's control unit, the operator modes and the command
watchdog (ARCHITECTURE.md: ControlUnit -> Mode.step -> Resolver -> Supervisor)."""

from sprayarm.control._commands import CommandStatus
from sprayarm.control._unit_types import (
    EventName,
    Lamp,
    Mode,
    Reply,
    UnitConfig,
    UnitEvent,
    UnitOutput,
    UnitState,
)
from sprayarm.control.modes import (
    CartesianConfig,
    CartesianMode,
    CartesianResult,
    Frame,
    ManualConfig,
    ManualMode,
    ManualResult,
    rotation_task,
)
from sprayarm.control.unit import ControlUnit
from sprayarm.control.watchdog import CommandWatchdog, WatchdogState

__all__ = [
    "CartesianConfig",
    "CartesianMode",
    "CartesianResult",
    "CommandStatus",
    "CommandWatchdog",
    "ControlUnit",
    "EventName",
    "Frame",
    "Lamp",
    "ManualConfig",
    "ManualMode",
    "ManualResult",
    "Mode",
    "Reply",
    "UnitConfig",
    "UnitEvent",
    "UnitOutput",
    "UnitState",
    "WatchdogState",
    "rotation_task",
]
