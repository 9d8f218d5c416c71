"""A 3Dconnexion SpaceMouse read as raw HID reports.

The reports are decoded here, by the layout pyspacemouse's device table gives for the
device found (pyspacemouse.get_device_specs() from 2.0, pyspacemouse.pyspacemouse
.device_specs before), so that the same decoding runs on the machine and in the tests,
which replay recorded reports through a fake `HidBackend`. The default backend finds the
device in that table and reads it through easyhid (pyspacemouse's HID library, over the
system's hidapi); both are imported only when a SpaceMouse is opened.

Report layout (pyspacemouse's table: report id, the two bytes of an int16 little endian,
a sign), full scale about 350 counts:
- SpaceMouse Compact (and SpaceNavigator, SpaceMouse Pro): report 1 = translation
  X, Y, Z in bytes 1-2, 3-4, 5-6; report 2 = rotation Rx, Ry, Rz in bytes 1-2, 3-4, 5-6.
- SpaceMouse Wireless (and Enterprise, Universal Receiver): report 1 = X, Y, Z, Rx, Ry,
  Rz in bytes 1-2 to 11-12.
- report 3: buttons, one bit each (Compact and Wireless: byte 1, bits 0 and 1).

Axes: the HID axes of the device are X right, Y towards the operator, Z down, and the
rotations Rx, Ry, Rz about them (right hand; pyspacemouse's AxisConvention.HID). The
sample is in the operator's frame, x forward (away from the operator), y left, z up:

    vx = -Y   vy = -X   vz = -Z   wx = -Ry   wy = -Rx   wz = -Rz

that is [y, -x, z, roll, pitch, -yaw] of pyspacemouse's default (legacy) state, or
[x, y, z, roll, pitch, yaw] in its AxisConvention.ROS. Pushing the cap away from the
operator gives +vx, lifting it +vz, turning it anticlockwise seen from above +wz. Which
frame of the arm these drive (vehicle or nozzle) is the mode's business.

A SpaceMouse reports every 8 ms (16 ms wireless) while the cap is deflected and goes
quiet at rest, after sending zeros: a deflected state is given only as reported (hold_s
0 by default), the rest state at every poll. After plugging it in, nothing is given until
every report of the axes has arrived once.
"""

from __future__ import annotations

import contextlib
import importlib
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import ModuleType
from typing import Any, Protocol

import numpy as np

from sprayarm.errors import DeviceError, DeviceNotFoundError, InputError
from sprayarm.io.devices._base import (
    Calibration,
    Clock,
    FloatArray,
    HotPlugDevice,
    check_real,
)

#: Bytes asked for per read: the longest full-speed HID report.
REPORT_SIZE = 64
#: At most this many reports are read in one poll (the rest waits for the next).
MAX_REPORTS_PER_POLL = 256
INSTALL = "pip install 'sprayarm[devices]'"
HIDAPI = "install the hidapi library (Debian: apt install libhidapi-hidraw0; macOS: brew install hidapi)"

#: pyspacemouse's axis names (legacy convention) -> (the sample's axis, sign):
#: vx = y, vy = -x, vz = z, wx = roll, wy = pitch, wz = -yaw.
_FROM_LEGACY = (("y", 1.0), ("x", -1.0), ("z", 1.0), ("roll", 1.0), ("pitch", 1.0), ("yaw", -1.0))


@dataclass(frozen=True)
class ReportField:
    """One axis in a report: the int16 little endian in bytes (low, high) of report
    report_id, times gain."""

    report_id: int
    low: int
    high: int
    gain: float


@dataclass(frozen=True)
class ButtonField:
    """One button: bit `bit` of byte `byte` of report report_id."""

    report_id: int
    byte: int
    bit: int


@dataclass(frozen=True)
class ReportLayout:
    """How a device's reports decode: axes (6,) fields for [vx, vy, vz, wx, wy, wz] in
    counts, the buttons, and full_scale [counts] at full deflection (nominal)."""

    name: str
    axes: tuple[ReportField, ...]
    buttons: tuple[ButtonField, ...]
    full_scale: float

    @property
    def axis_reports(self) -> frozenset[int]:
        """The report ids that carry axes (all must have arrived for the state to be known)."""
        return frozenset(field.report_id for field in self.axes)


def layout_from_table(
    name: str,
    mappings: Mapping[str, Sequence[float]],
    buttons: Sequence[Sequence[int | None]],
    full_scale: float,
) -> ReportLayout:
    """A layout from pyspacemouse's table entries: mappings {x, y, z, roll, pitch, yaw:
    (report id, byte1, byte2, scale)} in its legacy convention, buttons [(report id, byte,
    bit)] (a report id None is no button), full_scale its axis_scale [counts]."""
    missing = [axis for axis, _ in _FROM_LEGACY if axis not in mappings]
    if missing:
        raise DeviceError(f"spacemouse: the table entry of {name!r} lacks the axes {missing}")
    try:
        axes = tuple(
            ReportField(int(mappings[axis][0]), int(mappings[axis][1]), int(mappings[axis][2]),
                        sign * float(mappings[axis][3]))
            for axis, sign in _FROM_LEGACY
        )  # fmt: skip
        fields = tuple(
            ButtonField(int(b[0]), int(b[1] or 0), int(b[2] or 0)) for b in buttons if b[0] is not None
        )
        scale = float(full_scale)
    except (TypeError, ValueError, IndexError) as err:
        raise DeviceError(f"spacemouse: the table entry of {name!r} cannot be read ({err})") from err
    if not scale > 0.0:
        raise DeviceError(
            f"spacemouse: the table entry of {name!r} has axis_scale {full_scale!r}; expected > 0"
        )
    return ReportLayout(name, axes, fields, scale)


#: The layouts of pyspacemouse 2.1's devices.toml for two common devices (the tests and
#: docs use them; a real device takes its layout from pyspacemouse's table).
SPACEMOUSE_COMPACT = layout_from_table(
    "SpaceMouse Compact",
    {"x": (1, 1, 2, 1), "y": (1, 3, 4, -1), "z": (1, 5, 6, -1),
     "pitch": (2, 1, 2, -1), "roll": (2, 3, 4, -1), "yaw": (2, 5, 6, 1)},
    [(3, 1, 0), (3, 1, 1)],
    350.0,
)  # fmt: skip
SPACEMOUSE_WIRELESS = layout_from_table(
    "SpaceMouse Wireless",
    {"x": (1, 1, 2, 1), "y": (1, 3, 4, -1), "z": (1, 5, 6, -1),
     "pitch": (1, 7, 8, -1), "roll": (1, 9, 10, -1), "yaw": (1, 11, 12, 1)},
    [(3, 1, 0), (3, 1, 1)],
    350.0,
)  # fmt: skip


def decode_report(layout: ReportLayout, report: bytes, counts: FloatArray, buttons: list[bool]) -> bool:
    """Update counts (6,) and buttons in place from one report; True when the report
    carried any of them (a report of another id, or too short, changes nothing)."""
    if not report:
        return False
    report_id, hit = report[0], False
    for i, field in enumerate(layout.axes):
        if field.report_id == report_id and max(field.low, field.high) < len(report):
            value = report[field.low] | (report[field.high] << 8)
            counts[i] = field.gain * (value - 65536 if value >= 32768 else value)
            hit = True
    for i, button in enumerate(layout.buttons):
        if button.report_id == report_id and button.byte < len(report):
            buttons[i] = bool((report[button.byte] >> button.bit) & 1)
            hit = True
    return hit


class HidBackend(Protocol):
    """Raw HID access to one device. open() finds and opens it and gives its layout
    (DeviceNotFoundError when it is not plugged in, DeviceError when it cannot be used);
    read(size) gives one pending report, b"" when none is pending, and raises OSError
    when the device is gone; close() is idempotent."""

    def open(self) -> ReportLayout: ...

    def read(self, size: int) -> bytes: ...

    def close(self) -> None: ...


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split())
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def _import(module: str) -> ModuleType:
    """pyspacemouse or easyhid; whatever their import raises becomes one DeviceError."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as err:
        if err.name == "pyspacemouse":
            raise DeviceError(f"spacemouse: pyspacemouse is not installed; {INSTALL}") from err
        raise DeviceError(
            f"spacemouse: {module} cannot be imported, {err.name or 'a module'} is missing; {INSTALL}"
        ) from err
    except Exception as err:  # easyhid loads the hidapi library when imported
        raise DeviceError(
            f"spacemouse: the HID library cannot be loaded ({_one_line(err)}); {HIDAPI}"
        ) from err


def device_table(pyspacemouse: ModuleType) -> dict[str, Any]:
    """pyspacemouse's table of devices: name -> its entry (2.x DeviceInfo, 1.x DeviceSpec)."""
    if hasattr(pyspacemouse, "get_device_specs"):
        return dict(pyspacemouse.get_device_specs())
    legacy = _import("pyspacemouse.pyspacemouse")
    if not hasattr(legacy, "device_specs"):
        raise DeviceError(f"spacemouse: this pyspacemouse has no table of devices; {INSTALL}")
    return dict(legacy.device_specs)


def layout_from_pyspacemouse(name: str, spec: Any) -> ReportLayout:
    """The layout of one entry of pyspacemouse's table (2.x or 1.x)."""
    convention = getattr(spec, "convention", "legacy")
    if getattr(convention, "value", convention) not in ("legacy", None):
        raise DeviceError(
            f"spacemouse: the table entry of {name!r} is in convention {convention!r}; expected legacy"
        )
    buttons = getattr(spec, "button_specs", None) or getattr(spec, "button_mapping", None) or ()
    mappings = {
        axis: (field.channel, field.byte1, field.byte2, field.scale)
        for axis, field in dict(spec.mappings).items()
    }
    return layout_from_table(
        name, mappings, [(b.channel, b.byte, b.bit) for b in buttons], getattr(spec, "axis_scale", 350.0)
    )


def _ids(spec: Any) -> tuple[int, int]:
    if hasattr(spec, "vendor_id"):
        return int(spec.vendor_id), int(spec.product_id)
    return int(spec.hid_id[0]), int(spec.hid_id[1])


class PyspacemouseHid:
    """The default backend: the first device (or the index-th) of pyspacemouse's table
    that is plugged in, or the one named `device` (a name of that table, e.g. "SpaceMouse
    Compact"), read non-blocking through easyhid."""

    def __init__(self, *, device: str | None = None, index: int = 0) -> None:
        if device is not None and not isinstance(device, str):
            raise InputError(
                f"device: {device!r} is not valid; expected a name of pyspacemouse's table or None"
            )
        if isinstance(index, bool) or not isinstance(index, int) or index < 0:
            raise InputError(f"index: {index!r} is not valid; expected an integer >= 0")
        self._device_name = device
        self._index = index
        self._hid: Any = None
        self._hid_error: type[BaseException] = OSError

    def open(self) -> ReportLayout:
        self.close()
        pyspacemouse = _import("pyspacemouse")
        easyhid = _import("easyhid")
        table = device_table(pyspacemouse)
        if self._device_name is not None and self._device_name not in table:
            raise DeviceError(
                f"spacemouse: device {self._device_name!r} is not in pyspacemouse's table;"
                f" valid: {sorted(table)}"
            )
        try:
            plugged = list(easyhid.Enumeration().find())
        except Exception as err:  # AttributeError or OSError when hidapi is not loaded
            raise DeviceError(
                f"spacemouse: the HID library does not answer ({_one_line(err)}); {HIDAPI}"
            ) from err
        found = [
            (name, spec, hid)
            for hid in plugged
            for name, spec in table.items()
            if (self._device_name in (None, name)) and _ids(spec) == (hid.vendor_id, hid.product_id)
        ]
        what = repr(self._device_name) if self._device_name else "3Dconnexion device"
        if len(found) <= self._index:
            count = f"{len(found)} found" if found else "none found"
            raise DeviceNotFoundError(
                f"spacemouse: no {what} plugged in at index {self._index} ({count} among {len(plugged)} HID"
                " devices); plug it in, and see docs/devices.md for read access to /dev/hidraw*"
            )
        name, spec, hid = found[self._index]
        layout = layout_from_pyspacemouse(name, spec)
        self._hid_error = getattr(easyhid, "HIDException", OSError)
        try:
            hid.open()
            hid.set_nonblocking(True)
        except Exception as err:
            raise DeviceError(
                f"spacemouse: {name} at {getattr(hid, 'path', '?')} cannot be opened ({_one_line(err)}); this"
                " user may lack read access: see docs/devices.md"
            ) from err
        self._hid = hid
        return layout

    def read(self, size: int) -> bytes:
        if self._hid is None:
            raise OSError("the device is not open")
        try:
            return bytes(self._hid.read(size))
        except self._hid_error as err:
            raise OSError(_one_line(err)) from err

    def close(self) -> None:
        hid, self._hid = self._hid, None
        if hid is not None:
            with contextlib.suppress(Exception):  # the device may be gone already
                hid.close()


class SpaceMouse(HotPlugDevice):
    """A 3Dconnexion SpaceMouse (see the module docstring for the axes).

    backend: the HID access (default: PyspacemouseHid(device=device, index=index)).
    calibration: raw counts -> [-1, 1] (default: +- the table's full scale, 350 counts,
    no deadband); hold_s [s]: how long a deflected state is repeated without a new report
    (default 0: the device repeats it itself every 8-16 ms). must_be_present: False lets
    the device be plugged in later. clock: the receiver's clock [s]. retry_interval_s [s]:
    how often a missing device is looked for. A missing pyspacemouse or HID library, or
    (with must_be_present) no device, raises DeviceError at construction; later losses
    only make poll give None until the device is back.
    """

    def __init__(
        self,
        *,
        backend: HidBackend | None = None,
        device: str | None = None,
        index: int = 0,
        calibration: Calibration | None = None,
        hold_s: float = 0.0,
        must_be_present: bool = True,
        clock: Clock = time.monotonic,
        retry_interval_s: float = 0.5,
        name: str = "spacemouse",
    ) -> None:
        super().__init__(
            name, calibration=calibration, hold_s=hold_s, clock=clock, retry_interval_s=retry_interval_s
        )
        if backend is None:
            backend = PyspacemouseHid(device=device, index=index)
        elif device is not None or index != 0:
            raise InputError(
                "device, index: they choose a device of the default backend; a backend finds its own"
            )
        self._backend = backend
        self._layout = SPACEMOUSE_COMPACT
        self._counts = np.zeros(6)
        self._button_state: list[bool] = []
        self._seen: set[int] = set()
        self._start(bool(must_be_present))

    @property
    def layout(self) -> ReportLayout:
        """The report layout of the device last opened."""
        return self._layout

    @property
    def raw_counts(self) -> FloatArray:
        """The latest counts (6,) [vx, vy, vz, wx, wy, wz] before calibration, signed as
        the axes (for commissioning a calibration)."""
        return self._counts.copy()

    def _connect(self) -> Calibration:
        try:
            layout = self._backend.open()
        except OSError as err:
            raise DeviceError(f"{self.name}: the device cannot be opened ({_one_line(err)})") from err
        if not isinstance(layout, ReportLayout):
            self._backend.close()
            raise DeviceError(f"{self.name}: the backend's open() gave {layout!r}; expected a ReportLayout")
        self._layout = layout
        self._counts = np.zeros(6)
        self._button_state = [False] * len(layout.buttons)
        self._seen = set()
        return Calibration.symmetric(check_real("full_scale", layout.full_scale))

    def _drain(self) -> bool:
        fresh = False
        for _ in range(MAX_REPORTS_PER_POLL):
            report = self._backend.read(REPORT_SIZE)
            if not report:
                break
            if decode_report(self._layout, report, self._counts, self._button_state):
                self._seen.add(report[0])
                fresh = True
        return fresh

    def _disconnect(self) -> None:
        self._backend.close()

    def _raw(self) -> FloatArray:
        return self._counts

    def _buttons(self) -> tuple[bool, ...]:
        return tuple(self._button_state)

    def _known(self) -> bool:
        return self._layout.axis_reports <= self._seen
