"""Devices without hardware: a recorded stream replayed on a clock (scripted runs), and a
device that a test or a script feeds by hand."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from sprayarm.errors import InputError
from sprayarm.io.devices._base import Clock, InputSample, check_real
from sprayarm.io.streams import Stream, read_stream


class RecordedStream:
    """A stream of io.streams (a CSV file or a Stream) replayed on a clock.

    Row k arrives at start_s + (time_s[k] - time_s[0]) of the clock [s]; start_s None
    starts the replay at the first poll. poll(now) gives the newest row that has arrived
    by now and was not given yet (rows passed over between two polls are dropped, as a
    receiver keeps only the newest), stamped with its arrival time, so the stream's gaps
    are kept; now None reads the clock. The values are passed on unchanged: a row with
    NaN or outside [-1, 1] is for the watchdog to reject, as on the machine.
    """

    def __init__(
        self,
        source: str | Path | Stream,
        *,
        clock: Clock = time.monotonic,
        start_s: float | None = None,
        name: str | None = None,
    ) -> None:
        stream = source if isinstance(source, Stream) else read_stream(source)
        if not callable(clock):
            raise InputError(f"clock: {clock!r} is not valid; expected a function giving seconds")
        times = np.asarray(stream.time_s, dtype=np.float64)
        values = np.asarray(stream.deflections, dtype=np.float64)
        if times.ndim != 1 or len(times) < 1 or values.shape != (len(times), 6):
            raise InputError(
                f"{stream.source}: times {times.shape} and deflections {values.shape} are not valid;"
                " expected (N,) and (N, 6) with N >= 1"
            )
        if not np.isfinite(times).all() or (np.diff(times) <= 0.0).any():
            raise InputError(f"{stream.source}: the times must be finite and increasing")
        self._offsets = times - times[0]
        self._values = values
        self._clock = clock
        self._start_s = None if start_s is None else check_real("start_s", start_s)
        self._name = name if name is not None else f"recorded:{Path(stream.source).name}"
        self._next = 0
        self._closed = False

    @property
    def name(self) -> str:
        return self._name

    @property
    def connected(self) -> bool:
        return not self._closed

    @property
    def finished(self) -> bool:
        """True once the last row was given (or passed over)."""
        return self._next >= len(self._offsets)

    @property
    def duration_s(self) -> float:
        """From the first row to the last [s]."""
        return float(self._offsets[-1])

    def poll(self, now: float | None = None) -> InputSample | None:
        """The newest row arrived by now [s] and not given yet, or None."""
        if self._closed:
            return None
        time_now = self._clock() if now is None else check_real("now", now)
        if self._start_s is None:
            self._start_s = time_now
        arrivals = self._start_s + self._offsets  # the stamps given, compared as given
        newest = int(np.searchsorted(arrivals, time_now, side="right")) - 1
        if newest < self._next:
            return None
        self._next = newest + 1
        return InputSample(float(arrivals[newest]), self._values[newest], (), self._name)

    def close(self) -> None:
        self._closed = True

    def __enter__(self) -> RecordedStream:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


class ScriptedDevice:
    """A device fed by hand: push() a sample (stamped with the clock unless t_s is
    given), unplug() and plug() it. poll() gives the newest sample pushed since the last
    poll, None when there is none or the device is unplugged (what is pushed while
    unplugged is lost). The values are passed on unchanged (NaN too), so a test can give
    the controller what a faulty device would."""

    def __init__(self, name: str = "scripted", *, clock: Clock = time.monotonic) -> None:
        if not isinstance(name, str) or not name:
            raise InputError(f"name: {name!r} is not valid; expected a non-empty string")
        if not callable(clock):
            raise InputError(f"clock: {clock!r} is not valid; expected a function giving seconds")
        self._name = name
        self._clock = clock
        self._newest: InputSample | None = None
        self._plugged = True
        self._closed = False
        self._last_t_s = -math.inf

    @property
    def name(self) -> str:
        return self._name

    @property
    def connected(self) -> bool:
        return self._plugged and not self._closed

    def push(self, axes: Sequence[float], *, buttons: Sequence[bool] = (), t_s: float | None = None) -> None:
        """One sample (6,) [vx, vy, vz, wx, wy, wz] arriving at t_s [s] (default: the clock
        now); a time before the previous sample's raises InputError (not a receiver clock)."""
        time_s = self._clock() if t_s is None else check_real("t_s", t_s)
        if time_s < self._last_t_s:
            raise InputError(
                f"t_s: {time_s!r} is before the previous sample's {self._last_t_s!r}; expected the receiver's"
                " monotonic clock"
            )
        sample = InputSample(time_s, np.array(axes, dtype=np.float64), tuple(buttons), self._name)
        self._last_t_s = time_s
        if self.connected:
            self._newest = sample

    def unplug(self) -> None:
        self._plugged = False
        self._newest = None

    def plug(self) -> None:
        self._plugged = True

    def poll(self) -> InputSample | None:
        if not self.connected:
            return None
        sample, self._newest = self._newest, None
        return sample

    def close(self) -> None:
        self._closed = True
        self._newest = None

    def __enter__(self) -> ScriptedDevice:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
