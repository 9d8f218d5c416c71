"""A gamepad through the Linux joystick interface (/dev/input/js*), read with the standard
library: each event is the 8-byte struct js_event of linux/joystick.h,

    time u32 [ms]   value s16   type u8   number u8        (native byte order)

type 0x01 a button (value 1 pressed, 0 released), 0x02 an axis (value -32767 .. 32767),
with 0x80 set on the events the driver sends right after opening: the state of every axis
and button then. The driver sends an event only when a value changes, so a held stick is
silent: its state is held while the device reads without error (hold_s inf by default).

Mapping (xpad and hid-playstation number the axes 0 left stick X, 1 left stick Y, 2 left
trigger, 3 right stick X, 4 right stick Y, 5 right trigger; stick right and down are
positive), to the operator's frame x forward, y left, z up:

    left stick up / left        -> +vx / +vy
    right stick up              -> +vz
    right stick left            -> +wz (turn left)
    triggers (optional)         -> wy = right trigger - left trigger (+wy tilts forward)

wx is not driven. Other pads: pass `axes` (and `triggers`) with their axis numbers.
"""

from __future__ import annotations

import contextlib
import errno
import os
import struct
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from sprayarm.errors import DeviceError, DeviceNotFoundError, InputError
from sprayarm.io.devices._base import (
    AXES,
    Calibration,
    Clock,
    FloatArray,
    HotPlugDevice,
)

JS_EVENT = struct.Struct("=IhBB")  # time [ms], value, type, number
JS_EVENT_BUTTON = 0x01
JS_EVENT_AXIS = 0x02
JS_EVENT_INIT = 0x80
JS_FULL_SCALE = 32767  # [counts]
READ_SIZE = 64 * JS_EVENT.size
MAX_READS_PER_POLL = 16

#: output axis -> (joystick axis number, sign)
DEFAULT_AXES: Mapping[str, tuple[int, float]] = {
    "vx": (1, -1.0),
    "vy": (0, -1.0),
    "vz": (4, -1.0),
    "wz": (3, -1.0),
}
#: (left trigger, right trigger) axis numbers of xpad and hid-playstation
XPAD_TRIGGERS = (2, 5)


@dataclass(frozen=True)
class JsEvent:
    """One struct js_event: time_ms [ms] of the driver's clock (not used for timing),
    value, type (JS_EVENT_*), number of the axis or button."""

    time_ms: int
    value: int
    type: int
    number: int

    @property
    def is_axis(self) -> bool:
        return bool(self.type & JS_EVENT_AXIS)

    @property
    def is_button(self) -> bool:
        return bool(self.type & JS_EVENT_BUTTON)

    @property
    def is_init(self) -> bool:
        return bool(self.type & JS_EVENT_INIT)


def decode_js_events(data: bytes) -> tuple[list[JsEvent], bytes]:
    """The whole events in data, and the bytes left over (an incomplete event)."""
    whole = len(data) - len(data) % JS_EVENT.size
    events = [JsEvent(*fields) for fields in JS_EVENT.iter_unpack(data[:whole])]
    return events, data[whole:]


class ByteReader(Protocol):
    """A non-blocking byte source: read(size) gives bytes, None or b"" when nothing is
    pending, and raises OSError when the device is gone."""

    def read(self, size: int, /) -> bytes | None: ...

    def close(self) -> None: ...


def open_joystick(path: str) -> ByteReader:
    """The joystick device at path, opened read-only and non-blocking."""
    descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    return os.fdopen(descriptor, "rb", buffering=0)


def _mapping(axes: Mapping[str, tuple[int, float]]) -> tuple[tuple[int, int, float], ...]:
    if not isinstance(axes, Mapping) or not axes:
        raise InputError(f"axes: {axes!r} is not valid; expected {{axis: (joystick axis number, sign)}}")
    result = []
    for key, value in axes.items():
        if key not in AXES:
            raise InputError(f"axes: {key!r} is not valid; expected one of {list(AXES)}")
        try:
            number, sign = value
        except (TypeError, ValueError):
            raise InputError(
                f"axes[{key}]: {value!r} is not valid; expected (joystick axis number, sign)"
            ) from None
        if isinstance(number, bool) or not isinstance(number, int) or not 0 <= number <= 255:
            raise InputError(f"axes[{key}]: axis number {number!r} is not valid; expected 0 .. 255")
        if sign not in (1, -1):
            raise InputError(f"axes[{key}]: sign {sign!r} is not valid; expected 1 or -1")
        result.append((AXES.index(key), number, float(sign)))
    return tuple(result)


class Gamepad(HotPlugDevice):
    """A gamepad at path (a Linux joystick device; see the module docstring).

    opener: path -> the byte source (default: open_joystick; the tests give a fake).
    axes: {output axis: (joystick axis number, sign)}; triggers: (left, right) axis
    numbers for wy, or None. calibration: raw counts -> [-1, 1] (default +-32767 for the
    sticks, +-65534 for the trigger difference). hold_s [s]: how long a deflected state is
    repeated without an event (default inf: the driver reports changes only).
    must_be_present, clock, retry_interval_s, name: as for SpaceMouse.
    """

    def __init__(
        self,
        path: str = "/dev/input/js0",
        *,
        opener: Callable[[str], ByteReader] = open_joystick,
        axes: Mapping[str, tuple[int, float]] = DEFAULT_AXES,
        triggers: tuple[int, int] | None = None,
        calibration: Calibration | None = None,
        hold_s: float = float("inf"),
        must_be_present: bool = True,
        clock: Clock = time.monotonic,
        retry_interval_s: float = 0.5,
        name: str = "gamepad",
    ) -> None:
        super().__init__(
            name, calibration=calibration, hold_s=hold_s, clock=clock, retry_interval_s=retry_interval_s
        )
        if not isinstance(path, str) or not path:
            raise InputError(
                f"path: {path!r} is not valid; expected a joystick device such as /dev/input/js0"
            )
        if not callable(opener):
            raise InputError(f"opener: {opener!r} is not valid; expected a function of the path")
        self._path = path
        self._opener = opener
        self._axes = _mapping(axes)
        if triggers is not None:
            if (
                not isinstance(triggers, tuple)
                or len(triggers) != 2
                or any(isinstance(n, bool) or not isinstance(n, int) or not 0 <= n <= 255 for n in triggers)
            ):
                raise InputError(
                    f"triggers: {triggers!r} is not valid; expected (left, right) axis numbers or None"
                )
            if any(output == AXES.index("wy") for output, _, _ in self._axes):
                raise InputError("triggers: they drive wy, which axes maps already; drop one")
        self._triggers = triggers
        self._file: ByteReader | None = None
        self._pending = b""
        self._values: dict[int, int] = {}
        self._pressed: dict[int, bool] = {}
        self._start(bool(must_be_present))

    @property
    def required_axes(self) -> frozenset[int]:
        """The joystick axes that must have reported before a sample is given."""
        used = {number for _, number, _ in self._axes}
        return frozenset(used | set(self._triggers or ()))

    def _connect(self) -> Calibration:
        try:
            self._file = self._opener(self._path)
        except FileNotFoundError as err:
            raise DeviceNotFoundError(
                f"{self.name}: no joystick device {self._path}; plug the gamepad in"
            ) from err
        except PermissionError as err:
            raise DeviceError(
                f"{self.name}: {self._path} is not readable by this user; add the user to the group 'input'"
                " (docs/devices.md)"
            ) from err
        except OSError as err:
            if err.errno in (errno.ENODEV, errno.ENXIO):
                raise DeviceNotFoundError(f"{self.name}: {self._path} has no device ({err})") from err
            raise DeviceError(f"{self.name}: {self._path} cannot be opened ({err})") from err
        self._pending = b""
        self._values = {}
        self._pressed = {}
        full = np.full(6, float(JS_FULL_SCALE))
        full[AXES.index("wy")] = 2.0 * JS_FULL_SCALE if self._triggers is not None else JS_FULL_SCALE
        return Calibration.symmetric(tuple(full))

    def _drain(self) -> bool:
        if self._file is None:
            raise OSError("the device is not open")
        fresh = False
        for _ in range(MAX_READS_PER_POLL):
            data = self._file.read(READ_SIZE)
            if not data:
                break
            events, self._pending = decode_js_events(self._pending + data)
            for event in events:
                if event.is_axis:
                    self._values[event.number] = event.value
                    fresh = True
                elif event.is_button:
                    self._pressed[event.number] = event.value != 0
                    fresh = True
        missing = sorted(self.required_axes - self._values.keys())
        if fresh and missing:
            self._last_error = (
                f"{self.name}: no events yet from the axes {missing} of {self._path}; check `axes`"
            )
        elif fresh:
            self._last_error = None
        return fresh

    def _disconnect(self) -> None:
        file, self._file = self._file, None
        if file is not None:
            with contextlib.suppress(OSError):
                file.close()

    def _raw(self) -> FloatArray:
        raw = np.zeros(6)
        for output, number, sign in self._axes:
            raw[output] = sign * self._values.get(number, 0)
        if self._triggers is not None:
            left, right = (self._values.get(n, -JS_FULL_SCALE) for n in self._triggers)
            raw[AXES.index("wy")] = float(right - left)
        return raw

    def _buttons(self) -> tuple[bool, ...]:
        if not self._pressed:
            return ()
        return tuple(self._pressed.get(n, False) for n in range(max(self._pressed) + 1))

    def _known(self) -> bool:
        return self.required_axes <= self._values.keys()
