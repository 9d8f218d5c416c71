"""Keys as axes, for a terminal or the browser station, in the operator's frame (x
forward, y left, z up):

    w / s   +vx / -vx         q / e              +wz / -wz (turn left / right)
    a / d   +vy / -vy         ArrowRight / Left  +wx / -wx (tilt right / left)
    r / f   +vz / -vz         ArrowUp / Down     +wy / -wy (tilt forward / back)
    space   neutral: every key released at once

Letters count in either case; the arrows are also accepted as "up", "down", "left",
"right" and as the terminal's escape sequences (ESC [ A .. D). Each press of a key, the
auto-repeated ones included, deflects its axis one `level` further, up to full deflection:
with level 0.5 a tap gives half, holding the key full. Two keys of one axis add.

Key presses carry no release in a terminal, and a browser tab that loses focus sends no
release either, so keys are released by a hold timeout: with key_up_events (a browser,
which sends keyup and, while a key is held, repeated keydown events) every key is released
when no key event at all came for hold_timeout_s; without (a terminal) each key is
released hold_timeout_s after its own last press. Take hold_timeout_s longer than the
auto-repeat delay (0.25 to 0.66 s on common systems).
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from sprayarm.errors import InputError
from sprayarm.io.devices._base import Clock, InputSample, check_positive, check_real

#: key -> (axis index in [vx, vy, vz, wx, wy, wz], sign)
KEY_AXES: dict[str, tuple[int, float]] = {
    "w": (0, 1.0), "s": (0, -1.0), "a": (1, 1.0), "d": (1, -1.0), "r": (2, 1.0), "f": (2, -1.0),
    "ArrowRight": (3, 1.0), "ArrowLeft": (3, -1.0), "ArrowUp": (4, 1.0), "ArrowDown": (4, -1.0),
    "q": (5, 1.0), "e": (5, -1.0),
}  # fmt: skip
NEUTRAL = "space"
_ALIASES = {
    "up": "ArrowUp", "down": "ArrowDown", "left": "ArrowLeft", "right": "ArrowRight",
    "arrowup": "ArrowUp", "arrowdown": "ArrowDown", "arrowleft": "ArrowLeft", "arrowright": "ArrowRight",
    "\x1b[A": "ArrowUp", "\x1b[B": "ArrowDown", "\x1b[C": "ArrowRight", "\x1b[D": "ArrowLeft",
    " ": NEUTRAL, "space": NEUTRAL, "spacebar": NEUTRAL,
}  # fmt: skip


def canonical_key(key: str) -> str | None:
    """The key's name in KEY_AXES (or NEUTRAL), None for a key without a meaning here."""
    if not isinstance(key, str):
        return None
    if len(key) == 1 and key.lower() in KEY_AXES:
        return key.lower()
    if key in KEY_AXES:
        return key
    return _ALIASES.get(key if key.startswith("\x1b") or key == " " else key.lower())


class Keyboard:
    """Keys as axes (see the module docstring). level in (0, 1]: the deflection one press
    adds; hold_timeout_s [s]; key_up_events: True for a source that sends releases (the
    browser), False for one that does not (a terminal). clock: the receiver's clock [s],
    also the time of a press or release given without t_s. poll() gives the state at
    every poll. press and release may come from another thread than poll."""

    def __init__(
        self,
        *,
        level: float = 0.5,
        hold_timeout_s: float = 0.75,
        key_up_events: bool = True,
        clock: Clock = time.monotonic,
        name: str = "keyboard",
    ) -> None:
        self._level = check_real("level", level)
        if not 0.0 < self._level <= 1.0:
            raise InputError(f"level: {level!r} is not valid; expected a deflection in (0, 1]")
        self._hold_timeout_s = check_positive("hold_timeout_s", hold_timeout_s, "s")
        if not callable(clock):
            raise InputError(f"clock: {clock!r} is not valid; expected a function giving seconds")
        if not isinstance(name, str) or not name:
            raise InputError(f"name: {name!r} is not valid; expected a non-empty string")
        self._max_steps = math.ceil(1.0 / self._level - 1e-9)
        self._key_up_events = bool(key_up_events)
        self._clock = clock
        self._name = name
        self._steps: dict[str, int] = {}
        self._last_event: dict[str, float] = {}
        self._last_any = -math.inf
        self._closed = False
        self._lock = threading.Lock()

    @property
    def name(self) -> str:
        return self._name

    @property
    def connected(self) -> bool:
        return not self._closed

    @property
    def pressed(self) -> dict[str, float]:
        """The keys held now and the deflection of each (before the hold timeout of the
        next poll)."""
        with self._lock:
            return self._deflections()

    def _deflections(self) -> dict[str, float]:
        return {key: min(1.0, steps * self._level) for key, steps in self._steps.items()}

    def _time(self, t_s: float | None) -> float:
        return self._clock() if t_s is None else check_real("t_s", t_s)

    def press(self, key: str, t_s: float | None = None) -> bool:
        """A key went down (or repeated) at receiver time t_s [s]; False for a key without
        a meaning here (ignored)."""
        name = canonical_key(key)
        if name is None or self._closed:
            return False
        now = self._time(t_s)
        with self._lock:
            self._last_any = max(self._last_any, now)
            if name == NEUTRAL:
                self._steps.clear()
                self._last_event.clear()
            else:
                self._steps[name] = min(self._steps.get(name, 0) + 1, self._max_steps)
                self._last_event[name] = now
        return True

    def release(self, key: str, t_s: float | None = None) -> bool:
        """A key went up at receiver time t_s [s]; False for a key without a meaning here."""
        name = canonical_key(key)
        if name is None or self._closed:
            return False
        now = self._time(t_s)
        with self._lock:
            self._last_any = max(self._last_any, now)
            self._steps.pop(name, None)
            self._last_event.pop(name, None)
        return True

    def _expire(self, now: float) -> None:
        if self._key_up_events:
            if now - self._last_any > self._hold_timeout_s:
                self._steps.clear()
                self._last_event.clear()
            return
        for key in [k for k, t in self._last_event.items() if now - t > self._hold_timeout_s]:
            del self._steps[key], self._last_event[key]

    def poll(self) -> InputSample | None:
        """The keys' axes now (after the hold timeout); None once closed."""
        if self._closed:
            return None
        now = self._clock()
        with self._lock:
            self._expire(now)
            deflections = self._deflections()
        axes = np.zeros(6)
        for key, deflection in deflections.items():
            axis, sign = KEY_AXES[key]
            axes[axis] += sign * deflection
        return InputSample(now, np.clip(axes, -1.0, 1.0) + 0.0, (), self._name)

    def close(self) -> None:
        """Release every key and stop (idempotent)."""
        with self._lock:
            self._closed = True
            self._steps.clear()
            self._last_event.clear()

    def __enter__(self) -> Keyboard:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
