"""The input devices (sprayarm.io.devices) without hardware: recorded HID reports and
js_events (tests/io/data) replayed through fake backends on a fake receiver clock;
pyspacemouse and easyhid replaced by stand-ins built from pyspacemouse's published device
table; the calibration, hot plug, the unplug-while-deflected case, the keyboard's
auto-release, the replay of a recorded stream, and the registry."""

from __future__ import annotations

import math
import os
import struct
import subprocess
import sys
import threading
import tomllib
from collections import deque, namedtuple
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType, SimpleNamespace
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import sprayarm
from sprayarm.control.watchdog import CommandWatchdog
from sprayarm.errors import InputError, SprayarmError
from sprayarm.io.devices import (
    AXES,
    Calibration,
    DeviceError,
    DeviceNotFoundError,
    InputDevice,
    InputSample,
    open_device,
)
from sprayarm.io.devices.gamepad import (
    JS_EVENT,
    JS_EVENT_AXIS,
    JS_EVENT_BUTTON,
    JS_EVENT_INIT,
    Gamepad,
    decode_js_events,
    open_joystick,
)
from sprayarm.io.devices.keyboard import KEY_AXES, Keyboard
from sprayarm.io.devices.recorded import RecordedStream, ScriptedDevice
from sprayarm.io.devices.spacemouse import (
    SPACEMOUSE_COMPACT,
    SPACEMOUSE_WIRELESS,
    ReportLayout,
    SpaceMouse,
    decode_report,
)
from sprayarm.io.streams import read_stream

DATA = Path(__file__).parent / "data"
TOL = 1e-12
FULL = 350.0  # counts at full deflection of a SpaceMouse


class Clock:
    """The receiver's clock, set by the test [s]."""

    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t

    def advance(self, dt: float) -> None:
        self.t += dt


# -- recorded reports ---------------------------------------------------------------------


@dataclass
class Poll:
    """What is pending at one poll: the reports (or event bytes), whether the device is
    unplugged after them, and what the recording says the poll gives."""

    reports: list[bytes] = field(default_factory=list)
    unplug: bool = False
    expect: str = ""


def read_recording(name: str) -> list[list[Poll]]:
    """The connections of a recording in tests/io/data, each a list of polls."""
    sessions: list[list[Poll]] = [[]]
    current = Poll()
    for line in (DATA / name).read_text().splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        if line.startswith("--"):
            current.expect = line[2:].strip()
            sessions[-1].append(current)
            current = Poll()
        elif line == "unplug":
            current.unplug = True
        elif line == "plug":
            sessions.append([])
        else:
            current.reports.append(bytes.fromhex(line))
    return sessions


class ReplayHid:
    """A HidBackend replaying a recording: each connection a session, each poll's reports
    read one by one, then b"", and OSError after an 'unplug'. While `present` is False
    (after an unplug, until the test plugs it in), open() finds nothing."""

    def __init__(self, sessions: list[list[Poll]], layout: ReportLayout = SPACEMOUSE_COMPACT) -> None:
        self.sessions = deque(sessions)
        self.layout = layout
        self.present = True
        self.opens = 0
        self.closes = 0
        self.is_open = False
        self._polls: deque[Poll] = deque()
        self._queue: deque[bytes] | None = None
        self._unplug_after = False

    def open(self) -> ReportLayout:
        self.opens += 1
        if not self.present or not self.sessions:
            raise DeviceNotFoundError("spacemouse: no device plugged in (replay)")
        self._polls = deque(self.sessions.popleft())
        self._queue = None
        self.is_open = True
        return self.layout

    def read(self, size: int) -> bytes:
        assert self.is_open, "read from a closed backend"
        if self._queue is None:
            poll = self._polls.popleft() if self._polls else Poll()
            self._queue, self._unplug_after = deque(poll.reports), poll.unplug
        if self._queue:
            return self._queue.popleft()[:size]
        if self._unplug_after:
            self.present = False
            raise OSError(19, "No such device")
        self._queue = None
        return b""

    def close(self) -> None:
        self.closes += 1
        self.is_open = False


def int16_report(report_id: int, *values: int) -> bytes:
    return bytes([report_id]) + b"".join(struct.pack("<h", v) for v in values)


def axes_of(sample: InputSample | None) -> list[float] | None:
    return None if sample is None else [float(v) for v in sample.axes]


def expect_axes(**values: float) -> list[float]:
    return [values.get(axis, 0.0) for axis in AXES]


# -- the sample and the calibration -------------------------------------------------------


def test_sample_is_frozen_and_its_axes_read_only() -> None:
    axes = np.array([0.1, 0.0, 0.0, 0.0, 0.0, -0.2])
    sample = InputSample(1.5, axes, (True, False), "x")
    axes[0] = 0.9  # a copy was taken
    assert sample.axes[0] == 0.1
    with pytest.raises(ValueError, match="read-only"):
        sample.axes[1] = 1.0
    with pytest.raises(AttributeError):
        sample.t_s = 2.0  # type: ignore[misc]
    assert sample.buttons == (True, False)


@pytest.mark.parametrize(
    ("t_s", "axes", "match"),
    [
        (math.nan, np.zeros(6), "t_s: nan"),
        (1.0, np.zeros(5), r"axes: shape \(5,\)"),
        ("1", np.zeros(6), "t_s"),
        (1.0, ["a"] * 6, r"axes: \['a'.* expected 6 numbers"),
    ],
)
def test_sample_refuses_a_bad_time_or_shape(t_s: Any, axes: Any, match: str) -> None:
    with pytest.raises(InputError, match=match):
        InputSample(t_s, axes)


def test_calibration_maps_the_nominal_range_to_unit_and_clips() -> None:
    calibration = Calibration.symmetric(FULL)
    raw = np.array([175.0, -350.0, 420.0, -1000.0, 0.0, 35.0])
    np.testing.assert_allclose(calibration.apply(raw), [0.5, -1.0, 1.0, -1.0, 0.0, 0.1], atol=TOL)


def test_calibration_of_a_worn_device_off_center_and_asymmetric() -> None:
    calibration = Calibration(minimum=-300.0, center=10.0, maximum=330.0)
    raw = np.array([10.0, 330.0, -300.0, 170.0, -145.0, 400.0])
    np.testing.assert_allclose(calibration.apply(raw), [0.0, 1.0, -1.0, 0.5, -0.5, 1.0], atol=TOL)


def test_calibration_deadband_and_scale_per_axis() -> None:
    calibration = Calibration.symmetric(
        FULL, deadband=(0.1, 0.1, 0.0, 0.0, 0.0, 0.0), scale=(1, 1, -0.5, 2, 0, 1)
    )
    raw = np.array([0.05 * FULL, 0.55 * FULL, FULL, 0.75 * FULL, FULL, -FULL])
    # inside the deadband 0; (0.55 - 0.1) / 0.9 = 0.5; scale -0.5; 2 * 0.75 clipped; scale 0 switches off
    np.testing.assert_allclose(calibration.apply(raw), [0.0, 0.5, -0.5, 1.0, 0.0, -1.0], atol=TOL)


@settings(max_examples=200, deadline=None)
@given(
    center=st.floats(-1000, 1000),
    below=st.floats(1, 30000),
    above=st.floats(1, 30000),
    deadband=st.floats(0, 0.9),
    raws=st.lists(st.floats(-40000, 40000), min_size=6, max_size=6),
)
def test_calibration_properties(
    center: float, below: float, above: float, deadband: float, raws: list[float]
) -> None:
    """In [-1, 1]; 0 at the center, -1 and +1 at the ends; monotonic in the raw value."""
    calibration = Calibration(center - below, center, center + above, deadband)
    raw = np.array(raws)
    out = calibration.apply(raw)
    assert np.all(np.abs(out) <= 1.0)
    np.testing.assert_allclose(calibration.apply(np.full(6, center)), 0.0, atol=TOL)
    np.testing.assert_allclose(calibration.apply(np.full(6, center + above)), 1.0, atol=1e-9)
    np.testing.assert_allclose(calibration.apply(np.full(6, center - below)), -1.0, atol=1e-9)
    order = np.argsort(raw)
    assert np.all(np.diff(calibration.apply(raw[order])) >= -1e-12)


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: Calibration(0.0, 0.0, 1.0), r"axis vx: minimum 0, center 0, maximum 1"),
        (lambda: Calibration(-1.0, 0.0, 1.0, deadband=1.0), r"deadband\[vx\]: 1.0 .* \[0, 1\)"),
        (lambda: Calibration(-1.0, 0.0, (1.0, 2.0)), r"calibration.maximum: \(1.0, 2.0\) .* 6 numbers"),
        (lambda: Calibration(-1.0, 0.0, 1.0, scale=math.inf), r"scale\[vx\]|scale: inf"),
        (lambda: Calibration.symmetric(0.0), r"full_scale: 0.0 .* > 0"),
    ],
)
def test_bad_calibration_names_the_field(make: Callable[[], Calibration], match: str) -> None:
    with pytest.raises(InputError, match=match):
        make()


# -- SpaceMouse: decoding -----------------------------------------------------------------


def test_decode_report_of_the_compact_per_its_layout() -> None:
    counts, buttons = np.zeros(6), [False, False]
    assert decode_report(SPACEMOUSE_COMPACT, int16_report(1, 70, -175, -105), counts, buttons)
    # vx = -Y, vy = -X, vz = -Z
    np.testing.assert_array_equal(counts, [175, -70, 105, 0, 0, 0])
    assert decode_report(SPACEMOUSE_COMPACT, int16_report(2, 35, -140, 245), counts, buttons)
    # wx = -Ry, wy = -Rx, wz = -Rz; the translation kept
    np.testing.assert_array_equal(counts, [175, -70, 105, 140, -35, -245])
    assert decode_report(SPACEMOUSE_COMPACT, bytes([3, 0b10]), counts, buttons)
    assert buttons == [False, True]
    assert not decode_report(SPACEMOUSE_COMPACT, bytes([0x17, 1, 2, 3]), counts, buttons)  # another report id
    assert not decode_report(SPACEMOUSE_COMPACT, bytes([1, 5]), counts, buttons)  # too short
    assert not decode_report(SPACEMOUSE_COMPACT, b"", counts, buttons)
    np.testing.assert_array_equal(counts, [175, -70, 105, 140, -35, -245])


@settings(max_examples=200, deadline=None)
@given(values=st.lists(st.integers(-32768, 32767), min_size=6, max_size=6), padding=st.integers(0, 50))
def test_decode_report_reads_every_int16_of_the_wireless(values: list[int], padding: int) -> None:
    """One report 1 with X, Y, Z, Rx, Ry, Rz (easyhid pads a report with zeros)."""
    counts = np.zeros(6)
    assert decode_report(
        SPACEMOUSE_WIRELESS, int16_report(1, *values) + bytes(padding), counts, [False, False]
    )
    x, y, z, rx, ry, rz = values
    np.testing.assert_array_equal(counts, [-y, -x, -z, -ry, -rx, -rz])


def test_reports_of_a_real_compact_decode_to_its_axes() -> None:
    """Six reports logged from a SpaceMouse Compact: pushed down (Z > 0), a little to the
    right and tilted; nothing is given before both reports arrived."""
    backend = ReplayHid(read_recording("spacemouse-compact-cloudcompare.txt"))
    clock = Clock()
    mouse = SpaceMouse(backend=backend, clock=clock)
    results = []
    for _ in range(6):
        clock.advance(0.008)
        results.append(axes_of(mouse.poll()))
    assert results[0] is None

    def axes(x: int, z: int, rx: int, rz: int) -> list[float]:
        return expect_axes(vy=-x / FULL, vz=-z / FULL, wy=-rx / FULL, wz=-rz / FULL)

    expected = [axes(18, 248, 32, 23), axes(18, 248, 32, 25), axes(18, 274, 32, 25), axes(18, 274, 29, 27)]
    expected.append(axes(13, 293, 29, 27))
    for got, want in zip(results[1:], expected, strict=True):
        np.testing.assert_allclose(np.array(got), np.array(want), atol=TOL)


# -- SpaceMouse: polling, hold, hot plug ----------------------------------------------------


def test_compact_pushed_forward_released_and_twisted() -> None:
    backend = ReplayHid(read_recording("spacemouse-compact-push.txt"))
    clock = Clock()
    mouse = SpaceMouse(backend=backend, clock=clock)
    assert mouse.connected and mouse.layout == SPACEMOUSE_COMPACT
    samples = []
    for _ in range(12):
        clock.advance(0.01)
        sample = mouse.poll()
        if sample is not None:
            assert sample.t_s == clock.t and sample.source == "spacemouse"
        samples.append(sample)
    expected: list[list[float] | None] = [
        None,  # silent at rest: the state is not known yet
        expect_axes(vx=0.1),
        expect_axes(vx=0.5),
        expect_axes(vx=1.0),
        expect_axes(vx=1.0),  # 420 counts, clipped
        None,  # deflected and no report: not repeated (hold_s 0)
        expect_axes(),
        expect_axes(),
        expect_axes(),  # at rest and silent: the rest is repeated
        expect_axes(),
        expect_axes(vy=-0.2, vz=0.3, wx=0.4, wy=-0.1, wz=-0.7),
        expect_axes(vy=-0.2, vz=0.3, wx=0.4, wy=-0.1, wz=-0.7),
    ]
    for number, (sample, want) in enumerate(zip(samples, expected, strict=True)):
        got = axes_of(sample)
        assert (got is None) == (want is None), f"poll {number}: {got} expected {want}"
        if want is not None:
            np.testing.assert_allclose(np.array(got), np.array(want), atol=TOL, err_msg=f"poll {number}")
    assert [s.buttons for s in samples[8:] if s] == [
        (False, False),
        (True, False),
        (True, False),
        (False, True),
    ]
    np.testing.assert_array_equal(mouse.raw_counts, [0, -70, 105, 140, -35, -245])


def test_hold_s_repeats_a_deflection_for_that_long() -> None:
    sessions = [[Poll([int16_report(1, 0, -175, 0), int16_report(2, 0, 0, 0)])]]
    clock = Clock()
    mouse = SpaceMouse(backend=ReplayHid(sessions), clock=clock, hold_s=0.05)
    assert mouse.poll() is not None
    clock.advance(0.05)
    repeated = mouse.poll()
    assert repeated is not None and repeated.t_s == clock.t and repeated.axes[0] == pytest.approx(0.5)
    clock.advance(0.001)
    assert mouse.poll() is None


def test_unplug_while_deflected_gives_none_at_once_and_no_rest_after_replug() -> None:
    backend = ReplayHid(read_recording("spacemouse-compact-unplug.txt"))
    clock = Clock()
    mouse = SpaceMouse(backend=backend, clock=clock)
    first = mouse.poll()
    assert first is not None and first.axes[0] == 1.0
    clock.advance(0.008)
    assert mouse.poll() is None  # the reports of that poll came, then the device went
    assert not mouse.connected and backend.closes == 1 and mouse.losses == 1
    assert mouse.last_error is not None and "lost" in mouse.last_error and "\n" not in mouse.last_error
    # absent: looked for at most every 0.5 s, polled at 1 kHz for 1.2 s
    for _ in range(1200):
        clock.advance(0.001)
        assert mouse.poll() is None
    assert backend.opens == 1 + 2  # the first open, then 0.5 s and 1.0 s after the loss
    backend.present = True
    given = []
    for _ in range(400):
        clock.advance(0.001)
        sample = mouse.poll()
        if sample is not None:
            given.append(axes_of(sample))
    assert mouse.connected and backend.opens == 4
    assert given[0] == expect_axes(vx=1.0)  # still deflected: never a rest before it
    assert given[1] == expect_axes()
    assert all(g == expect_axes() for g in given[1:])  # at rest: repeated at every poll


def test_a_rotation_not_reported_yet_is_not_taken_for_rest() -> None:
    """Unplugged while twisted, plugged in still twisted: the first report after the
    replug is the translation (all zero); the rotation is unknown until its report."""
    twisted = [int16_report(1, 0, 0, 0), int16_report(2, 0, 0, 280)]
    sessions = [
        [Poll(twisted), Poll(unplug=True)],
        [Poll([int16_report(1, 0, 0, 0)]), Poll([int16_report(2, 0, 0, 280)])],
    ]
    backend = ReplayHid(sessions)
    clock = Clock()
    mouse = SpaceMouse(backend=backend, clock=clock)
    assert axes_of(mouse.poll()) == expect_axes(wz=-0.8)
    clock.advance(0.01)
    assert mouse.poll() is None and not mouse.connected
    backend.present = True
    clock.advance(0.5)
    assert mouse.poll() is None and mouse.connected  # translation zero, rotation unknown: no sample
    clock.advance(0.01)
    assert axes_of(mouse.poll()) == expect_axes(wz=-0.8)


def test_the_watchdog_stops_and_waits_for_neutral_across_an_unplug() -> None:
    """The device's samples through the controller's watchdog: stale within its timeout
    after the unplug, and after the replug still deflected no command until a neutral one."""
    backend = ReplayHid(read_recording("spacemouse-compact-unplug.txt"))
    clock = Clock()
    mouse = SpaceMouse(backend=backend, clock=clock)
    watchdog: CommandWatchdog[np.ndarray] = CommandWatchdog(
        0.1, is_neutral=lambda u: bool(np.all(np.abs(u) <= 0.05))
    )
    watchdog.feed(np.zeros(6), clock.t - 0.001)  # armed by a neutral sample before
    states = []
    for _ in range(2000):
        clock.advance(0.001)
        if clock.t > 101.0:
            backend.present = True
        sample = mouse.poll()
        if sample is not None:
            watchdog.feed(np.array(sample.axes), sample.t_s)
        state = watchdog.check(clock.t)
        states.append((clock.t, state.fresh, None if state.command is None else float(state.command[0])))
    unplugged_at = 100.002
    assert all(not fresh for t, fresh, _ in states if t > unplugged_at + 0.1 + 1e-9 and t < 101.0)
    commands = [c for _, fresh, c in states if fresh and c is not None]
    assert 1.0 in commands[:1]  # before the unplug
    after = [(t, c) for t, fresh, c in states if fresh and t > 101.0]
    assert after and all(c == 0.0 for _, c in after)  # the deflected sample after replug never commanded


def test_no_device_at_start_with_must_be_present_false_connects_later() -> None:
    backend = ReplayHid([[Poll([int16_report(1, 0, -35, 0), int16_report(2, 0, 0, 0)])]])
    backend.present = False
    with pytest.raises(DeviceNotFoundError, match="no device plugged in"):
        SpaceMouse(backend=backend)
    clock = Clock()
    mouse = SpaceMouse(backend=backend, clock=clock, must_be_present=False)
    assert not mouse.connected and mouse.last_error == "spacemouse: no device plugged in (replay)"
    backend.present = True
    clock.advance(0.499)
    assert mouse.poll() is None and not mouse.connected
    clock.advance(0.001)
    sample = mouse.poll()
    assert mouse.connected and sample is not None and sample.axes[0] == pytest.approx(0.1)


def test_close_is_idempotent_and_a_closed_device_polls_none() -> None:
    backend = ReplayHid([[Poll([int16_report(1, 0, 0, 0), int16_report(2, 0, 0, 0)])]])
    with SpaceMouse(backend=backend) as mouse:
        assert mouse.poll() is not None
    mouse.close()
    assert backend.closes == 1 and not mouse.connected and mouse.poll() is None and backend.opens == 1


def test_a_backend_failing_to_open_is_a_device_error_and_retried() -> None:
    class Failing(ReplayHid):
        def open(self) -> ReportLayout:
            self.opens += 1
            raise PermissionError(13, "Permission denied", "/dev/hidraw0")

    with pytest.raises(DeviceError, match=r"spacemouse: the device cannot be opened \(PermissionError"):
        SpaceMouse(backend=Failing([]), must_be_present=False)
    clock = Clock()
    backend = ReplayHid([])
    backend.present = False
    mouse = SpaceMouse(backend=backend, clock=clock, must_be_present=False)
    backend.__class__ = Failing  # the device appears, but cannot be opened
    clock.advance(0.5)
    assert mouse.poll() is None and not mouse.connected
    assert mouse.last_error is not None and "Permission denied" in mouse.last_error


def test_device_and_index_are_for_the_default_backend_only() -> None:
    with pytest.raises(InputError, match="device, index"):
        SpaceMouse(backend=ReplayHid([]), device="SpaceMouse Compact")


# -- SpaceMouse: pyspacemouse and the HID library ------------------------------------------


class FakeHidDevice:
    """An easyhid HIDDevice: reads a pending report padded to the size asked (as easyhid
    does), an empty bytearray when none is pending, HIDException once unplugged."""

    def __init__(self, easyhid: ModuleType, vendor_id: int, product_id: int, reports: list[bytes]) -> None:
        self.easyhid = easyhid
        self.vendor_id, self.product_id = vendor_id, product_id
        self.path = "/dev/hidraw3"
        self.reports = deque(reports)
        self.unplugged = False
        self.opened = self.nonblocking = False
        self.refuse_open = False

    def open(self) -> None:
        if self.refuse_open:
            raise self.easyhid.HIDException("Failed to open device")
        self.opened = True

    def set_nonblocking(self, flag: bool) -> None:
        self.nonblocking = flag

    def read(self, size: int = 64) -> bytearray:
        if self.unplugged:
            raise self.easyhid.HIDException("Failed to read from HID device: -1")
        if not self.reports:
            return bytearray()
        report = self.reports.popleft()
        return bytearray(report + bytes(size - len(report)))

    def close(self) -> None:
        self.opened = False


def stand_in_easyhid(plugged: list[Any], *, enumeration_error: Exception | None = None) -> ModuleType:
    module = ModuleType("easyhid")

    class HIDException(Exception):  # noqa: N818 - easyhid's name
        pass

    class Enumeration:
        def __init__(self) -> None:
            if enumeration_error is not None:
                raise enumeration_error

        def find(self) -> list[Any]:
            return list(plugged)

    module.HIDException = HIDException  # type: ignore[attr-defined]
    module.Enumeration = Enumeration  # type: ignore[attr-defined]
    return module


def published_table() -> dict[str, dict[str, Any]]:
    return tomllib.loads((DATA / "pyspacemouse-2.1.0-devices.toml").read_text())


def stand_in_pyspacemouse_2() -> ModuleType:
    """pyspacemouse 2.x: get_device_specs() -> {name: DeviceInfo} (from its devices.toml)."""

    def device_info(name: str, entry: dict[str, Any]) -> SimpleNamespace:
        mappings = {
            axis: SimpleNamespace(channel=v[0], byte1=v[1], byte2=v[2], scale=v[3])
            for axis, v in entry["mappings"].items()
        }
        buttons = tuple(SimpleNamespace(channel=v[0], byte=v[1], bit=v[2]) for v in entry["buttons"].values())
        vendor, product = entry["hid_id"]
        return SimpleNamespace(
            name=name, vendor_id=vendor, product_id=product, axis_scale=entry["axis_scale"],
            mappings=mappings, button_specs=buttons, convention=SimpleNamespace(value="legacy"),
        )  # fmt: skip

    specs = {name: device_info(name, entry) for name, entry in published_table().items()}
    module = ModuleType("pyspacemouse")
    module.get_device_specs = lambda: specs  # type: ignore[attr-defined]
    return module


def stand_in_pyspacemouse_1() -> tuple[ModuleType, ModuleType]:
    """pyspacemouse 1.x: pyspacemouse.pyspacemouse.device_specs -> {name: DeviceSpec}."""
    axis_spec = namedtuple("axis_spec", ["channel", "byte1", "byte2", "scale"])
    button_spec = namedtuple("button_spec", ["channel", "byte", "bit"])
    names = {"SpaceMouseCompact": "SpaceMouse Compact", "SpaceMouseWireless": "SpaceMouse Wireless"}
    specs = {
        names[name]: SimpleNamespace(
            name=names[name], hid_id=list(entry["hid_id"]), axis_scale=entry["axis_scale"],
            mappings={axis: axis_spec(*v) for axis, v in entry["mappings"].items()},
            button_mapping=[button_spec(*v) for v in entry["buttons"].values()],
        )
        for name, entry in published_table().items()
    }  # fmt: skip
    package, inner = ModuleType("pyspacemouse"), ModuleType("pyspacemouse.pyspacemouse")
    inner.device_specs = specs  # type: ignore[attr-defined]
    package.pyspacemouse = inner  # type: ignore[attr-defined]
    return package, inner


@pytest.fixture
def no_hid_modules(monkeypatch: pytest.MonkeyPatch) -> Iterator[pytest.MonkeyPatch]:
    for name in ("pyspacemouse", "pyspacemouse.pyspacemouse", "easyhid"):
        monkeypatch.delitem(sys.modules, name, raising=False)
    yield monkeypatch


def one_line(err: pytest.ExceptionInfo[SprayarmError]) -> str:
    text = str(err.value)
    assert "\n" not in text and "Traceback" not in text
    return text


def test_missing_pyspacemouse_is_one_line_saying_what_to_install(no_hid_modules: pytest.MonkeyPatch) -> None:
    no_hid_modules.setitem(sys.modules, "pyspacemouse", None)  # import pyspacemouse -> ModuleNotFoundError
    with pytest.raises(DeviceError) as err:
        SpaceMouse()
    assert one_line(err) == "spacemouse: pyspacemouse is not installed; pip install 'sprayarm[devices]'"
    with pytest.raises(DeviceError, match="pyspacemouse is not installed"):
        open_device("spacemouse", must_be_present=False)  # a missing library is never 'not plugged in'


def test_hid_library_failing_at_import_is_one_line(
    no_hid_modules: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """easyhid opens the hidapi library when it is imported (through pyspacemouse)."""
    package = tmp_path / "pyspacemouse"
    package.mkdir()
    (package / "__init__.py").write_text(
        "raise OSError(\"cannot load library 'hidapi-hidraw': hidapi-hidraw:\"\n"
        '              " cannot open shared object file")\n'
    )
    no_hid_modules.syspath_prepend(str(tmp_path))
    with pytest.raises(DeviceError) as err:
        SpaceMouse()
    text = one_line(err)
    assert "the HID library cannot be loaded (OSError: cannot load library 'hidapi-hidraw'" in text
    assert "apt install libhidapi-hidraw0" in text


def test_missing_easyhid_names_it(no_hid_modules: pytest.MonkeyPatch) -> None:
    no_hid_modules.setitem(sys.modules, "pyspacemouse", stand_in_pyspacemouse_2())
    no_hid_modules.setitem(sys.modules, "easyhid", None)
    with pytest.raises(DeviceError) as err:
        SpaceMouse()
    assert (
        one_line(err)
        == "spacemouse: easyhid cannot be imported, easyhid is missing; pip install 'sprayarm[devices]'"
    )


def test_hidapi_not_loaded_at_enumeration_is_one_line(no_hid_modules: pytest.MonkeyPatch) -> None:
    """easyhid without the hidapi library fails on its first call (AttributeError)."""
    no_hid_modules.setitem(sys.modules, "pyspacemouse", stand_in_pyspacemouse_2())
    failing = AttributeError("function/symbol 'hid_enumerate' not found in library '<None>'")
    no_hid_modules.setitem(sys.modules, "easyhid", stand_in_easyhid([], enumeration_error=failing))
    with pytest.raises(DeviceError) as err:
        SpaceMouse(must_be_present=False)
    assert "the HID library does not answer (AttributeError: function/symbol 'hid_enumerate'" in one_line(err)


@pytest.mark.parametrize("version", ["2.x", "1.x"])
def test_default_backend_finds_the_device_in_pyspacemouses_table(
    no_hid_modules: pytest.MonkeyPatch, version: str
) -> None:
    if version == "2.x":
        no_hid_modules.setitem(sys.modules, "pyspacemouse", stand_in_pyspacemouse_2())
    else:
        package, inner = stand_in_pyspacemouse_1()
        no_hid_modules.setitem(sys.modules, "pyspacemouse", package)
        no_hid_modules.setitem(sys.modules, "pyspacemouse.pyspacemouse", inner)
    plugged: list[Any] = []
    easyhid = stand_in_easyhid(plugged)
    no_hid_modules.setitem(sys.modules, "easyhid", easyhid)
    keyboard_like = FakeHidDevice(easyhid, 0x046D, 0xC31C, [])
    plugged.append(keyboard_like)
    with pytest.raises(DeviceNotFoundError) as err:
        SpaceMouse()
    assert "no 3Dconnexion device plugged in at index 0 (none found among 1 HID devices)" in one_line(err)

    clock = Clock()
    mouse = SpaceMouse(clock=clock, must_be_present=False)
    wireless = FakeHidDevice(
        easyhid, 0x256F, 0xC62E, [int16_report(1, -350, 0, 350, 70, 0, -35), bytes([3, 3])]
    )
    plugged.append(wireless)
    clock.advance(0.5)
    sample = mouse.poll()
    assert mouse.connected and wireless.opened and wireless.nonblocking
    assert (
        mouse.layout.axes == SPACEMOUSE_WIRELESS.axes and mouse.layout.buttons == SPACEMOUSE_WIRELESS.buttons
    )
    assert sample is not None and sample.buttons == (True, True)
    np.testing.assert_allclose(sample.axes, expect_axes(vy=1.0, vz=-1.0, wy=-0.2, wz=0.1), atol=TOL)
    wireless.unplugged = True  # easyhid raises HIDException: the backend makes it an OSError
    clock.advance(0.008)
    assert mouse.poll() is None and not mouse.connected and not wireless.opened
    assert (
        mouse.last_error is not None
        and "HIDException: Failed to read from HID device: -1" in mouse.last_error
    )


def test_default_backend_errors_name_the_device(no_hid_modules: pytest.MonkeyPatch) -> None:
    no_hid_modules.setitem(sys.modules, "pyspacemouse", stand_in_pyspacemouse_2())
    plugged: list[Any] = []
    easyhid = stand_in_easyhid(plugged)
    no_hid_modules.setitem(sys.modules, "easyhid", easyhid)
    with pytest.raises(DeviceError) as err:
        SpaceMouse(device="SpaceBall 5000")
    assert (
        "'SpaceBall 5000' is not in pyspacemouse's table; valid: ['SpaceMouseCompact', 'SpaceMouseWireless']"
        in (one_line(err))
    )
    compact = FakeHidDevice(easyhid, 0x256F, 0xC635, [])
    compact.refuse_open = True
    plugged.append(compact)
    with pytest.raises(DeviceError) as err:
        SpaceMouse(device="SpaceMouseCompact")
    assert "SpaceMouseCompact at /dev/hidraw3 cannot be opened" in one_line(err) and "read access" in str(
        err.value
    )
    with pytest.raises(DeviceNotFoundError, match=r"no 'SpaceMouseCompact' plugged in at index 1 \(1 found"):
        SpaceMouse(device="SpaceMouseCompact", index=1)


# -- Gamepad ------------------------------------------------------------------------------


def test_js_event_decoding() -> None:
    data = struct.pack("<IhBB", 123456, -16384, JS_EVENT_AXIS, 1) + struct.pack("<IhBB", 7, 1, 0x81, 4)
    events, rest = decode_js_events(data + b"\x01\x02\x03")
    assert JS_EVENT.size == 8 and rest == b"\x01\x02\x03"
    first, second = events
    assert (first.time_ms, first.value, first.type, first.number) == (123456, -16384, JS_EVENT_AXIS, 1)
    assert first.is_axis and not first.is_button and not first.is_init
    assert second.is_button and second.is_init and second.value == 1 and second.number == 4
    assert second.type == JS_EVENT_BUTTON | JS_EVENT_INIT
    assert decode_js_events(b"") == ([], b"")


class ReplayReader:
    """A joystick device replaying a recording: a poll's events in chunks of 13 bytes (not
    whole events), then None (nothing pending), OSError ENODEV after an 'unplug'."""

    CHUNK = 13

    def __init__(self, polls: list[Poll]) -> None:
        self.polls = deque(polls)
        self.chunks: deque[bytes] | None = None
        self.unplug_after = False
        self.closed = False

    def read(self, size: int, /) -> bytes | None:
        if self.chunks is None:
            poll = self.polls.popleft() if self.polls else Poll()
            data = b"".join(poll.reports)
            self.chunks = deque(data[i : i + self.CHUNK] for i in range(0, len(data), self.CHUNK))
            self.unplug_after = poll.unplug
        if self.chunks:
            return self.chunks.popleft()
        if self.unplug_after:
            raise OSError(19, "No such device")
        self.chunks = None
        return None

    def close(self) -> None:
        self.closed = True


class JoystickOpener:
    def __init__(self, sessions: list[list[Poll]]) -> None:
        self.sessions = deque(sessions)
        self.present = True
        self.error: OSError | None = None
        self.paths: list[str] = []
        self.readers: list[ReplayReader] = []

    def __call__(self, path: str) -> ReplayReader:
        self.paths.append(path)
        if self.error is not None:
            raise self.error
        if not self.present or not self.sessions:
            raise FileNotFoundError(2, "No such file or directory", path)
        self.readers.append(ReplayReader(self.sessions.popleft()))
        return self.readers[-1]


def test_gamepad_sticks_held_unplugged_and_plugged_in_deflected() -> None:
    opener = JoystickOpener(read_recording("gamepad-js0.txt"))
    clock = Clock()
    pad = Gamepad("/dev/input/js1", opener=opener, clock=clock)
    got = []
    for _ in range(6):
        clock.advance(0.01)
        got.append(pad.poll())
    half = 16384 / 32767
    expected = [
        expect_axes(),
        expect_axes(vx=half),
        expect_axes(vx=half),  # held: the driver sends nothing while the stick is still
        expect_axes(vx=half, vy=1.0),
        expect_axes(vx=half, vy=1.0, vz=-1.0, wz=-1.0),
    ]
    for sample, want in zip(got, expected, strict=False):
        assert sample is not None and sample.t_s <= clock.t
        np.testing.assert_allclose(sample.axes, want, atol=TOL)
    assert got[3] is not None and got[3].buttons == (True, False, False, False)
    assert got[5] is None and not pad.connected and opener.readers[0].closed  # unplugged: None in that poll
    for _ in range(499):
        clock.advance(0.001)
        assert pad.poll() is None
    assert opener.paths == ["/dev/input/js1"]  # not looked for before 0.5 s
    clock.advance(0.001)
    replugged = pad.poll()
    assert replugged is not None and pad.connected
    np.testing.assert_allclose(replugged.axes, expect_axes(vx=1.0), atol=TOL)  # its initial state: deflected
    clock.advance(0.01)
    rest = pad.poll()
    assert rest is not None
    np.testing.assert_allclose(rest.axes, expect_axes(), atol=TOL)


def test_gamepad_triggers_drive_wy() -> None:
    def events(*triples: tuple[int, int, int]) -> bytes:
        return b"".join(struct.pack("=IhBB", 0, value, kind, number) for value, kind, number in triples)

    init = events(*((v, 0x82, n) for n, v in enumerate([0, 0, -32767, 0, 0, -32767])))
    polls = [Poll([init]), Poll([events((32767, 2, 5))]), Poll([events((0, 2, 2))])]
    pad = Gamepad(opener=JoystickOpener([polls]), triggers=(2, 5), clock=Clock())
    wy = [pad.poll() for _ in range(3)]
    assert [s.axes[AXES.index("wy")] if s else None for s in wy] == pytest.approx([0.0, 1.0, 0.5])


def test_gamepad_waits_for_every_mapped_axis_and_says_which_is_silent() -> None:
    init = struct.pack("=IhBB", 0, 0, 0x82, 0) + struct.pack("=IhBB", 0, 0, 0x82, 1)
    pad = Gamepad(opener=JoystickOpener([[Poll([init])]]), clock=Clock())
    assert pad.poll() is None
    assert pad.last_error == "gamepad: no events yet from the axes [3, 4] of /dev/input/js0; check `axes`"


def test_gamepad_not_there_or_not_readable_is_one_line() -> None:
    opener = JoystickOpener([])
    opener.present = False
    with pytest.raises(DeviceNotFoundError) as err:
        Gamepad(opener=opener)
    assert one_line(err) == "gamepad: no joystick device /dev/input/js0; plug the gamepad in"
    opener.error = PermissionError(13, "Permission denied", "/dev/input/js0")
    with pytest.raises(DeviceError) as refused:
        Gamepad(opener=opener, must_be_present=False)
    assert "not readable by this user; add the user to the group 'input'" in one_line(refused)


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"axes": {"vq": (0, 1)}}, r"axes: 'vq' is not valid"),
        ({"axes": {"vx": (0, 2)}}, r"axes\[vx\]: sign 2"),
        ({"axes": {"vx": (300, 1)}}, r"axis number 300"),
        ({"triggers": (2,)}, r"triggers: \(2,\)"),
        ({"axes": {"wy": (1, 1)}, "triggers": (2, 5)}, r"triggers: they drive wy"),
        ({"hold_s": -1.0}, r"hold_s: -1.0"),
    ],
)
def test_gamepad_bad_options(options: dict[str, Any], match: str) -> None:
    with pytest.raises(InputError, match=match):
        Gamepad(opener=JoystickOpener([]), **options)


def test_open_joystick_reads_without_blocking(tmp_path: Path) -> None:
    """The stdlib path, on a FIFO standing in for /dev/input/js0."""
    fifo = tmp_path / "js0"
    os.mkfifo(fifo)
    reader = open_joystick(str(fifo))
    writer = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
    try:
        assert reader.read(64) is None  # nothing pending: not blocking
        os.write(writer, struct.pack("=IhBB", 5, -32767, 0x02, 1))
        events, rest = decode_js_events(reader.read(64) or b"")
        assert rest == b"" and [(e.value, e.number) for e in events] == [(-32767, 1)]
    finally:
        os.close(writer)
        reader.close()


# -- Keyboard -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("key", "axis", "sign"),
    [("w", "vx", 1), ("S", "vx", -1), ("a", "vy", 1), ("d", "vy", -1), ("r", "vz", 1), ("f", "vz", -1),
     ("ArrowRight", "wx", 1), ("left", "wx", -1), ("ArrowUp", "wy", 1), ("\x1b[B", "wy", -1),
     ("q", "wz", 1), ("e", "wz", -1)],
)  # fmt: skip
def test_each_key_moves_its_axis(key: str, axis: str, sign: int) -> None:
    clock = Clock()
    keyboard = Keyboard(clock=clock)
    assert keyboard.press(key)
    sample = keyboard.poll()
    assert sample is not None and sample.t_s == clock.t
    np.testing.assert_array_equal(sample.axes, expect_axes(**{axis: 0.5 * sign}))


def test_every_key_of_the_table_is_documented_and_distinct() -> None:
    assert sorted((axis, sign) for axis, sign in KEY_AXES.values()) == sorted(
        (i, s) for i in range(6) for s in (1.0, -1.0)
    )


def test_key_presses_step_to_full_deflection_and_space_is_neutral() -> None:
    clock = Clock()
    keyboard = Keyboard(level=0.3, clock=clock)
    levels = []
    for _ in range(5):  # the press and its auto-repeats
        keyboard.press("w", clock.t)
        levels.append(keyboard.poll().axes[0])  # type: ignore[union-attr]
    assert levels == pytest.approx([0.3, 0.6, 0.9, 1.0, 1.0])
    keyboard.press("s", clock.t)
    assert keyboard.poll().axes[0] == pytest.approx(0.7)  # type: ignore[union-attr]
    keyboard.press("q", clock.t)
    keyboard.press(" ", clock.t)
    assert not keyboard.poll().axes.any()  # type: ignore[union-attr]
    assert keyboard.pressed == {}
    assert not keyboard.press("x") and not keyboard.release("F5")  # no meaning here: ignored


def test_browser_keys_auto_release_when_key_events_stop() -> None:
    clock = Clock(0.0)
    keyboard = Keyboard(hold_timeout_s=0.75, clock=clock)
    keyboard.press("w", 0.0)
    keyboard.press("a", 0.5)
    clock.t = 1.2  # 0.7 s after the last key event: held (the w waits for its release)
    assert keyboard.poll().axes[:2].tolist() == [0.5, 0.5]  # type: ignore[union-attr]
    keyboard.release("a", 1.2)
    clock.t = 1.9
    assert keyboard.poll().axes[:2].tolist() == [0.5, 0.0]  # type: ignore[union-attr]
    clock.t = 1.96  # the tab lost focus: no release will come
    assert not keyboard.poll().axes.any()  # type: ignore[union-attr]


def test_terminal_keys_release_each_after_its_own_last_press() -> None:
    clock = Clock(0.0)
    keyboard = Keyboard(hold_timeout_s=0.5, key_up_events=False, clock=clock)
    keyboard.press("w", 0.0)
    for t in (0.3, 0.6, 0.9):
        keyboard.press("a", t)  # the terminal repeats the key held last
    clock.t = 1.0
    assert keyboard.poll().axes[:2].tolist() == [0.0, 1.0]  # type: ignore[union-attr]
    clock.t = 1.41
    assert not keyboard.poll().axes.any()  # type: ignore[union-attr]


def test_keys_from_another_thread_while_polling() -> None:
    keyboard = Keyboard(level=0.1)
    keys = list(KEY_AXES)

    def type_keys() -> None:
        for i in range(20000):
            key = keys[i % len(keys)]
            keyboard.press(key)
            if i % 3 == 0:
                keyboard.release(key)

    worker = threading.Thread(target=type_keys)
    worker.start()
    polled = 0
    while worker.is_alive():
        sample = keyboard.poll()
        assert sample is not None and np.all(np.abs(sample.axes) <= 1.0)
        polled += 1
    worker.join()
    assert polled > 0


def test_keyboard_options_and_close() -> None:
    with pytest.raises(InputError, match=r"level: 0 .* \(0, 1\]"):
        Keyboard(level=0)
    with pytest.raises(InputError, match="hold_timeout_s"):
        Keyboard(hold_timeout_s=0.0)
    keyboard = Keyboard()
    keyboard.press("w")
    keyboard.close()
    keyboard.close()
    assert not keyboard.connected and keyboard.poll() is None and not keyboard.press("w")


# -- recorded and scripted ----------------------------------------------------------------


def write_stream(path: Path, rows: list[str]) -> Path:
    path.write_text("time_s,vx,vy,vz,wx,wy,wz\n" + "\n".join(rows) + "\n")
    return path


def test_recorded_stream_replays_on_the_clock_newest_wins(tmp_path: Path) -> None:
    file = write_stream(
        tmp_path / "op.csv",
        [
            "10.00,0,0,0,0,0,0",
            "10.02,0.5,0,0,0,0,0",
            "10.04,0.6,0,0,0,0,0",
            "10.30,nan,0,0,0,0,0",
            "10.32,2,0,0,0,0,0",
        ],
    )
    clock = Clock(50.0)
    stream = RecordedStream(file, clock=clock)
    assert stream.name == "recorded:op.csv" and stream.duration_s == pytest.approx(0.32)
    first = stream.poll()
    assert first is not None and first.t_s == 50.0 and not first.axes.any()
    assert stream.poll() is None  # nothing new
    clock.t = 50.05  # rows at 50.02 and 50.04 arrived: the newest wins
    sample = stream.poll()
    assert sample is not None and sample.t_s == pytest.approx(50.04) and sample.axes[0] == 0.6
    assert stream.poll(50.2) is None  # the gap of the recording is kept
    late = stream.poll(50.31)
    assert late is not None and math.isnan(late.axes[0]) and late.t_s == pytest.approx(50.30)  # passed on
    last = stream.poll(60.0)
    assert last is not None and last.axes[0] == 2.0 and stream.finished
    assert stream.poll(70.0) is None


def test_recorded_stream_with_a_start_time_and_a_stream_object(tmp_path: Path) -> None:
    stream = read_stream(write_stream(tmp_path / "s.csv", ["0,0,0,0,0,0,0", "0.1,0,0.3,0,0,0,0"]))
    replay = open_device("recorded", source=stream, start_s=5.0, clock=Clock(0.0))
    assert replay.poll() is None  # before the start
    with pytest.raises(InputError, match=r"start_s"):
        RecordedStream(stream, start_s=math.nan)
    late = RecordedStream(stream, start_s=5.0)
    sample = late.poll(5.1)
    assert sample is not None and sample.t_s == pytest.approx(5.1) and sample.axes[1] == 0.3


def test_scripted_device() -> None:
    clock = Clock(1.0)
    device = ScriptedDevice(clock=clock)
    assert device.poll() is None
    device.push([0.1, 0, 0, 0, 0, 0])
    device.push([0.2, 0, 0, 0, 0, 0], t_s=1.5, buttons=[True])
    sample = device.poll()
    assert sample is not None and sample.axes[0] == 0.2 and sample.t_s == 1.5 and sample.buttons == (True,)
    assert device.poll() is None
    device.unplug()
    device.push([math.nan] * 6, t_s=2.0)
    assert not device.connected and device.poll() is None
    device.plug()
    assert device.poll() is None  # what came while unplugged is lost
    with pytest.raises(InputError, match=r"before the previous sample's 2\.0"):
        device.push([0] * 6, t_s=1.9)
    with pytest.raises(InputError, match=r"axes: shape \(3,\)"):
        device.push([0, 0, 0], t_s=3.0)


# -- the registry -------------------------------------------------------------------------


def test_open_device_makes_every_registered_device(tmp_path: Path) -> None:
    file = write_stream(tmp_path / "s.csv", ["0,0,0,0,0,0,0", "0.1,0,0,0,0,0,0"])
    backend = ReplayHid([[Poll([int16_report(1, 0, 0, 0), int16_report(2, 0, 0, 0)])]])
    devices = [
        open_device("spacemouse", backend=backend),
        open_device("Gamepad", opener=JoystickOpener([[]])),
        open_device("keyboard", level=0.25),
        open_device("recorded", source=file),
        open_device("scripted"),
    ]
    assert [d.name for d in devices] == ["spacemouse", "gamepad", "keyboard", "recorded:s.csv", "scripted"]
    for device in devices:
        assert isinstance(device, InputDevice) and device.connected
        device.close()
        device.close()
        assert not device.connected and device.poll() is None


@pytest.mark.parametrize(
    ("name", "options", "match"),
    [
        (
            "joystick",
            {},
            r"input device 'joystick' is not known; valid: gamepad, keyboard, recorded, scripted, spacemouse",
        ),
        (
            "keyboard",
            {"levle": 0.5},
            r"keyboard: options \['levle'\] are not valid; valid: level, hold_timeout_s",
        ),
        (["keyboard"], {}, r"input device \['keyboard'\] is not known"),
        ("recorded", {}, r"recorded: options \['source'\] are required"),
        ("recorded", {"source": "/nonexistent/op.csv"}, r"the stream file does not exist"),
    ],
)
def test_open_device_refuses_an_unknown_name_or_option(
    name: str, options: dict[str, Any], match: str
) -> None:
    with pytest.raises(InputError, match=match):
        open_device(name, **options)


def test_the_hardware_modules_are_imported_only_when_a_device_is_opened() -> None:
    code = (
        "import sys, sprayarm.io.devices as d\n"
        "loaded = lambda: sorted(m for m in sys.modules if m.startswith(('pyspacemouse', 'easyhid'))"
        " or m in ('sprayarm.io.devices.spacemouse', 'sprayarm.io.devices.gamepad'))\n"
        "print(loaded())\n"
        "d.open_device('keyboard')\n"
        "print(loaded())\n"
        "d.Gamepad\n"
        "print(loaded())\n"
    )
    source = str(Path(sprayarm.__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([source, os.environ.get("PYTHONPATH", "")])}
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120, env=env
    )
    assert result.stdout.splitlines() == ["[]", "[]", "['sprayarm.io.devices.gamepad']"]
