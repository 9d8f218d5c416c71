"""What every input device shares: the sample it hands to the controller, the device
protocol, the calibration from raw counts to [-1, 1], the device errors, and the hot-plug
loop of the devices that are plugged in (space mouse, gamepad)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import DeviceError, DeviceNotFoundError, InputError

FloatArray = NDArray[np.float64]
Clock = Callable[[], float]

#: The six axes of every sample, in the operator's frame: x forward (away from the
#: operator), y left, z up; w* the rotation rates about them (right hand).
AXES = ("vx", "vy", "vz", "wx", "wy", "wz")
#: A device that is gone is looked for again at most this often [s].
RETRY_INTERVAL_S = 0.5


def check_real(name: str, value: Any) -> float:
    """A finite real number (not a bool)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(f"{name}: {value!r} is not valid; expected a real number")
    number = float(value)
    if not math.isfinite(number):
        raise InputError(f"{name}: {value!r} is not valid; expected a finite number")
    return number


def check_positive(name: str, value: Any, unit: str, *, infinite: bool = False) -> float:
    """A number > 0 [unit]; +inf too when `infinite`."""
    if infinite and isinstance(value, float) and value == math.inf:
        return value
    number = check_real(name, value)
    if number <= 0.0:
        raise InputError(f"{name}: {value!r} is not valid; expected a positive number [{unit}]")
    return number


def check_hold(value: Any) -> float:
    """hold_s: >= 0 [s], or inf."""
    if isinstance(value, float) and value == math.inf:
        return value
    number = check_real("hold_s", value)
    if number < 0.0:
        raise InputError(f"hold_s: {value!r} is not valid; expected a time >= 0 [s] or inf")
    return number


@dataclass(frozen=True, eq=False)
class InputSample:
    """One sample as the receiver got it.

    t_s: the receiver's clock [s] (time.monotonic() unless a device was given another
    clock) at the poll that read it; never a time the sender put into its message.
    axes: (6,) [vx, vy, vz, wx, wy, wz], read-only. The devices give values in [-1, 1];
    a replayed stream passes its recorded values on unchanged (NaN or a value outside
    [-1, 1] is then for the controller's watchdog to reject).
    buttons: the device's buttons, pressed = True, in the device's order.
    source: the name of the device.
    """

    t_s: float
    axes: FloatArray
    buttons: tuple[bool, ...] = ()
    source: str = ""

    def __post_init__(self) -> None:
        check_real("t_s", self.t_s)
        try:
            axes = np.array(self.axes, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise InputError(
                f"axes: {self.axes!r} is not valid ({err}); expected 6 numbers {list(AXES)}"
            ) from None
        if axes.shape != (6,):
            raise InputError(f"axes: shape {axes.shape} is not valid; expected (6,) {list(AXES)}")
        axes.setflags(write=False)
        object.__setattr__(self, "axes", axes)
        object.__setattr__(self, "buttons", tuple(bool(b) for b in self.buttons))


@runtime_checkable
class InputDevice(Protocol):
    """An input device for the live controller.

    poll() never blocks: it gives the newest sample since the last poll, or None when
    there is none (nothing new, the device gone, or closed). Old samples are dropped:
    the newest value wins. close() is idempotent; a closed device polls None.
    """

    @property
    def name(self) -> str: ...

    @property
    def connected(self) -> bool: ...

    def poll(self) -> InputSample | None: ...

    def close(self) -> None: ...


def _per_axis(name: str, value: float | Sequence[float]) -> FloatArray:
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
        return np.full(6, check_real(name, value))
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != 6:
        raise InputError(f"{name}: {value!r} is not valid; expected a number or 6 numbers {list(AXES)}")
    return np.array([check_real(f"{name}[{AXES[i]}]", v) for i, v in enumerate(value)])


@dataclass(frozen=True, eq=False)
class Calibration:
    """Raw device counts (6,) -> normalised axes (6,) in [-1, 1], each axis on its own:

        u = (raw - center) / (maximum - center)   for raw >= center
        u = (raw - center) / (center - minimum)   for raw <  center
        u = clip(u, -1, 1)                        (a device beyond its nominal range)
        u = sign(u) max(|u| - deadband, 0) / (1 - deadband)
        u = clip(scale u, -1, 1)

    minimum, center, maximum [counts]: the raw value at full negative deflection, at rest,
    at full positive deflection (minimum < center < maximum). deadband in [0, 1): a worn
    device's rest offset is cut off here (full deflection still gives 1). scale: a gain
    per axis (negative inverts, 0 switches the axis off). Each field is a number or six,
    one per axis [vx, vy, vz, wx, wy, wz]. The controller's modes apply their own
    deadband and scaling after this.
    """

    minimum: float | Sequence[float]
    center: float | Sequence[float]
    maximum: float | Sequence[float]
    deadband: float | Sequence[float] = 0.0
    scale: float | Sequence[float] = 1.0

    def __post_init__(self) -> None:
        arrays = {
            field: _per_axis(f"calibration.{field}", getattr(self, field))
            for field in ("minimum", "center", "maximum", "deadband", "scale")
        }
        low, mid, high = arrays["minimum"], arrays["center"], arrays["maximum"]
        for i, axis in enumerate(AXES):
            if not low[i] < mid[i] < high[i]:
                raise InputError(
                    f"calibration: axis {axis}: minimum {low[i]:g}, center {mid[i]:g}, maximum {high[i]:g}"
                    " are not valid; expected minimum < center < maximum [counts]"
                )
            deadband = float(arrays["deadband"][i])
            if not 0.0 <= deadband < 1.0:
                raise InputError(f"calibration.deadband[{axis}]: {deadband!r} is not valid; expected [0, 1)")
        for field, array in arrays.items():
            array.setflags(write=False)
            object.__setattr__(self, field, array)

    @classmethod
    def symmetric(
        cls,
        full_scale: float | Sequence[float],
        *,
        center: float | Sequence[float] = 0.0,
        deadband: float | Sequence[float] = 0.0,
        scale: float | Sequence[float] = 1.0,
    ) -> Calibration:
        """center +- full_scale [counts] to -1 and +1."""
        span = _per_axis("calibration.full_scale", full_scale)
        if (span <= 0.0).any():
            raise InputError(f"calibration.full_scale: {full_scale!r} is not valid; expected > 0 [counts]")
        mid = _per_axis("calibration.center", center)
        return cls(tuple(mid - span), tuple(mid), tuple(mid + span), deadband, scale)

    def apply(self, raw: FloatArray) -> FloatArray:
        """Normalised axes (6,) in [-1, 1] of raw counts (6,)."""
        low, mid, high = (np.asarray(v) for v in (self.minimum, self.center, self.maximum))
        deadband, scale = np.asarray(self.deadband), np.asarray(self.scale)
        offset = np.asarray(raw, dtype=np.float64) - mid
        span = np.where(offset >= 0.0, high - mid, mid - low)
        unit = np.clip(offset / span, -1.0, 1.0)
        shaped = np.sign(unit) * np.maximum(np.abs(unit) - deadband, 0.0) / (1.0 - deadband)
        result: FloatArray = np.clip(scale * shaped, -1.0, 1.0) + 0.0  # + 0.0: no -0.0
        return result


class HotPlugDevice:
    """The poll loop of a device that can be unplugged: read what is pending, calibrate,
    and when the device is gone, poll None and look for it again every
    retry_interval_s [s].

    A subclass opens the device (`_connect`, raising DeviceNotFoundError when it is not
    there, DeviceError when it cannot be used), reads all pending input (`_drain`, True
    when it reported a new state, OSError when the device is gone), and gives the raw
    state (`_raw`, `_buttons`) and whether it is known yet (`_known`).

    Which polls give a sample: every poll that read a report, and, without a new report,
    every poll while the device is at rest (all axes 0: a device at rest goes quiet) or
    within hold_s [s] of its last report (a device that reports only changes holds its
    deflection). After (re)connection nothing is given until the device has reported its
    whole state: a device plugged in deflected is never taken to be at rest.
    """

    def __init__(
        self,
        name: str,
        *,
        calibration: Calibration | None,
        hold_s: float,
        clock: Clock,
        retry_interval_s: float,
    ) -> None:
        if not isinstance(name, str) or not name:
            raise InputError(f"name: {name!r} is not valid; expected a non-empty string")
        if calibration is not None and not isinstance(calibration, Calibration):
            raise InputError(f"calibration: {calibration!r} is not valid; expected a Calibration or None")
        if not callable(clock):
            raise InputError(f"clock: {clock!r} is not valid; expected a function giving seconds")
        self._name = name
        self._calibration = calibration
        self._hold_s = check_hold(hold_s)
        self._clock = clock
        self._retry_interval_s = check_positive("retry_interval_s", retry_interval_s, "s")
        self._connected = False
        self._closed = False
        self._next_attempt_s = -math.inf
        self._reported_at: float | None = None
        self._active = calibration if calibration is not None else Calibration.symmetric(1.0)
        self._last_error: str | None = None
        self._losses = 0

    # -- the subclass's part -------------------------------------------------------------

    def _connect(self) -> Calibration:  # pragma: no cover - abstract
        """Open the device; give its nominal calibration. Raises DeviceError."""
        raise NotImplementedError

    def _drain(self) -> bool:  # pragma: no cover - abstract
        raise NotImplementedError

    def _disconnect(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _raw(self) -> FloatArray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _buttons(self) -> tuple[bool, ...]:  # pragma: no cover - abstract
        raise NotImplementedError

    def _known(self) -> bool:  # pragma: no cover - abstract
        raise NotImplementedError

    # -- the loop ------------------------------------------------------------------------

    def _start(self, must_be_present: bool) -> None:
        """The first connection, at construction: a missing library or an unusable device
        raises; a device not plugged in raises only when must_be_present."""
        now = self._clock()
        try:
            self._open(now)
        except DeviceNotFoundError as err:
            if must_be_present:
                raise
            self._last_error = str(err)

    def _open(self, now: float) -> None:
        self._next_attempt_s = now + self._retry_interval_s
        nominal = self._connect()
        self._active = self._calibration if self._calibration is not None else nominal
        self._connected = True
        self._reported_at = None
        self._last_error = None

    def _lose(self, now: float, reason: str) -> None:
        self._disconnect()
        self._connected = False
        self._reported_at = None
        self._next_attempt_s = now + self._retry_interval_s
        self._last_error = reason
        self._losses += 1

    @property
    def name(self) -> str:
        return self._name

    @property
    def connected(self) -> bool:
        """True while the device is open and reading."""
        return self._connected and not self._closed

    @property
    def last_error(self) -> str | None:
        """Why the device is not connected (one line), None while it is."""
        return self._last_error

    @property
    def losses(self) -> int:
        """How often the device was lost (unplugged or failing) while connected."""
        return self._losses

    def poll(self) -> InputSample | None:
        """The newest sample since the last poll, or None (see the class docstring)."""
        if self._closed:
            return None
        now = self._clock()
        if not self._connected:
            if now < self._next_attempt_s:
                return None
            try:
                self._open(now)
            except DeviceError as err:
                self._last_error = str(err)
                return None
        try:
            fresh = self._drain()
        except OSError as err:
            self._lose(now, f"{self._name}: lost ({err}); looking for it every {self._retry_interval_s:g} s")
            return None
        if fresh and self._known():
            self._reported_at = now
        if self._reported_at is None:
            return None
        axes = self._active.apply(self._raw())
        if fresh or not axes.any() or now - self._reported_at <= self._hold_s:
            return InputSample(now, axes, self._buttons(), self._name)
        return None

    def close(self) -> None:
        """Close the device (idempotent); it then polls None and is not looked for again."""
        if not self._closed:
            self._closed = True
            if self._connected:
                self._disconnect()
            self._connected = False

    def __enter__(self) -> HotPlugDevice:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
