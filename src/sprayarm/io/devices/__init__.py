"""Input devices for the live controller, behind one protocol (docs/devices.md).

Every device gives `InputSample`s: the receiver's clock at the poll that read it [s],
six axes [vx, vy, vz, wx, wy, wz] in [-1, 1] in the operator's frame (x forward, away
from the operator; y left; z up; rotations about them by the right hand), the buttons,
and the device's name. poll() never blocks and gives the newest sample since the last
poll or None; the newest value wins. The controller's watchdog judges freshness and the
neutral rule, the modes apply their deadband and scaling; a device calibrates its raw
counts to [-1, 1] itself (`Calibration`: range, and a deadband and scale per axis for a
worn device).

    spacemouse   SpaceMouse: a 3Dconnexion SpaceMouse (pyspacemouse's table, easyhid)
    gamepad      Gamepad: a Linux joystick device /dev/input/js*
    keyboard     Keyboard: keys as axes, for a terminal or the browser station
    recorded     RecordedStream: an io.streams CSV replayed on a clock
    scripted     ScriptedDevice: fed by hand, for tests and scripts

The devices that can be unplugged go disconnected and poll None when they are gone, and
reconnect by themselves (looked for at most every 0.5 s). A missing library gives one
DeviceError line saying what to install.
"""

from __future__ import annotations

import importlib
import inspect
from typing import TYPE_CHECKING, Any

from sprayarm.errors import DeviceError, DeviceNotFoundError, InputError
from sprayarm.io.devices._base import (
    AXES,
    RETRY_INTERVAL_S,
    Calibration,
    InputDevice,
    InputSample,
)

if TYPE_CHECKING:
    from sprayarm.io.devices.gamepad import Gamepad
    from sprayarm.io.devices.keyboard import Keyboard
    from sprayarm.io.devices.recorded import RecordedStream, ScriptedDevice
    from sprayarm.io.devices.spacemouse import SpaceMouse

#: device name -> (module, class); a module is imported when its device is first opened
DEVICES: dict[str, tuple[str, str]] = {
    "spacemouse": ("sprayarm.io.devices.spacemouse", "SpaceMouse"),
    "gamepad": ("sprayarm.io.devices.gamepad", "Gamepad"),
    "keyboard": ("sprayarm.io.devices.keyboard", "Keyboard"),
    "recorded": ("sprayarm.io.devices.recorded", "RecordedStream"),
    "scripted": ("sprayarm.io.devices.recorded", "ScriptedDevice"),
}
_CLASSES = {cls: module for module, cls in DEVICES.values()}


def __getattr__(name: str) -> Any:
    """The device classes, imported on first use."""
    if name in _CLASSES:
        return getattr(importlib.import_module(_CLASSES[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def open_device(name: str, **options: Any) -> InputDevice:
    """The device registered under name, made with options (the keyword arguments of its
    class). An unknown name or option raises InputError naming the valid ones; a device
    that cannot be used raises DeviceError (one line)."""
    key = name.strip().lower() if isinstance(name, str) else ""
    if key not in DEVICES:
        raise InputError(f"input device {name!r} is not known; valid: {', '.join(sorted(DEVICES))}")
    module, class_name = DEVICES[key]
    cls = getattr(importlib.import_module(module), class_name)
    parameters = inspect.signature(cls).parameters
    unknown = sorted(set(options) - set(parameters))
    if unknown:
        raise InputError(f"{key}: options {unknown} are not valid; valid: {', '.join(parameters)}")
    missing = [
        p for p, spec in parameters.items() if spec.default is inspect.Parameter.empty and p not in options
    ]
    if missing:
        raise InputError(f"{key}: options {missing} are required")
    device: InputDevice = cls(**options)
    return device


__all__ = [
    "AXES",
    "DEVICES",
    "RETRY_INTERVAL_S",
    "Calibration",
    "DeviceError",
    "DeviceNotFoundError",
    "Gamepad",
    "InputDevice",
    "InputSample",
    "Keyboard",
    "RecordedStream",
    "ScriptedDevice",
    "SpaceMouse",
    "open_device",
]
