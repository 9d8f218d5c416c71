"""Encoder plausibility: the supervisor's check of the encoder readings of a machine on a
bus (safety.md: "frozen value while the valve is open, jumps faster than the joint can
move"), tick by tick, before the readings enter the controller step.

Three findings, each on the joints' own readings against the valve commands that the
previous tick wrote:

- `jump`: a reading moved farther than the joint can in the ticks since its last reading:
  more than twice its speed limit [rad/s, m/s] over that time plus JUMP_COUNTS encoder
  steps (the quantisation and the noise);
- `frozen`: a reading exactly unchanged for `frozen_s` while its valve is commanded open
  beyond its deadband by OPEN_MARGIN (a live encoder's noise and motion change the
  count; a dead one repeats its last word);
- `reversed`: the valve commanded open the same way for `settle_s` (the spool has
  followed the command: several of its time constants), and the reading moved the other
  way by more than REVERSE_COUNTS steps over the last `frozen_s` (a reading that
  disagrees with the commanded motion: a swapped sign, an encoder on another joint).

A reading that is not finite is no reading (`unread`): its joint is skipped (the ticks
without one widen its next jump bound), and reported only when nothing else is wrong,
so that the caller can apply its own patience to missing data.

The check is plain Python and NumPy, a few microseconds a tick: the live controller runs
it on the external (bus) path only, where the compiled tick cannot see the readings
before they arrive.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError
from sprayarm.hydraulics import HydraulicParams

FloatArray = NDArray[np.float64]

#: Encoder steps a reading may move beyond its speed's bound (quantisation, noise).
JUMP_COUNTS = 8.0
#: A valve counts as open for the frozen and reversed checks beyond its deadband plus this.
OPEN_MARGIN = 0.05
#: Encoder steps a reading must move against its valve's command to disagree with it.
REVERSE_COUNTS = 8.0
#: How long a reading may stay unchanged while its valve is open [s] (25 ticks at 2 ms).
FROZEN_S = 0.05
#: How long a valve must have been commanded one way before its joint must follow [s]
#: (twice the sc30's spool time constant of 0.05 s plus the frozen window).
SETTLE_S = 0.15
#: The kinds of findings, in the order they are checked.
KINDS = ("jump", "frozen", "reversed", "unread")


class EncoderFinding(NamedTuple):
    """What the check found in one reading: kind (KINDS), the joints (indices), a text."""

    kind: str
    joints: tuple[int, ...]
    detail: str


class EncoderCheck:
    """Plausibility of the encoder readings (n,) of one machine (module docstring).

    hydraulics: the machine's valves (deadband) and encoders (step); speed_limits (n,)
    [rad/s, m/s]; dt: the period between two readings [s]; frozen_s, settle_s [s];
    names: the joints' names for the findings' texts (default: their indices).
    `check(q, command)` judges a reading q (n,) [rad, m] against the valve commands (n,)
    in [-1, 1] that were applied since the reading before; it returns an EncoderFinding,
    or None when the reading is plausible. `restart()` forgets the history (after the
    machine was held, or when the readings start again)."""

    def __init__(
        self,
        hydraulics: HydraulicParams,
        speed_limits: Any,
        *,
        dt: float,
        frozen_s: float = FROZEN_S,
        settle_s: float = SETTLE_S,
        names: tuple[str, ...] | None = None,
    ) -> None:
        n = hydraulics.n_joints
        speeds = np.asarray(speed_limits, dtype=np.float64)
        if speeds.shape != (n,) or not (np.isfinite(speeds).all() and (speeds > 0).all()):
            raise InputError(f"speed_limits: {speeds.tolist()} is not valid; expected {n} positive speeds")
        for label, value in (("dt", dt), ("frozen_s", frozen_s), ("settle_s", settle_s)):
            if not (np.isfinite(value) and value > 0):
                raise InputError(f"{label}: {value!r} is not valid; expected a positive time [s]")
        steps = np.asarray(hydraulics.encoder_step, dtype=np.float64)
        self.n = n
        self.names = names if names is not None else tuple(str(i) for i in range(n))
        self.speed_step = 2.0 * speeds * float(dt)  # (n,) per tick [rad, m]
        self.slack = JUMP_COUNTS * steps  # (n,)
        self.reverse_margin = REVERSE_COUNTS * steps  # (n,)
        self.open = np.asarray(hydraulics.deadband, dtype=np.float64) + OPEN_MARGIN
        self.frozen_ticks = max(round(float(frozen_s) / float(dt)), 1)
        self.settle_ticks = max(round(float(settle_s) / float(dt)), self.frozen_ticks)
        self.restart()

    @property
    def max_step(self) -> FloatArray:
        """The largest plausible move (n,) from one reading to the next [rad, m]."""
        return self.speed_step + self.slack

    def restart(self) -> None:
        """Forget every reading and command (the next reading is a first one)."""
        n = self.n
        self._last = np.full(n, np.nan)  # the last finite reading of each joint
        self._missed = np.zeros(n, dtype=np.int64)  # readings without a value since it
        self._same = np.zeros(n, dtype=np.int64)  # ticks unchanged with the valve open
        self._open_ticks = np.zeros(n, dtype=np.int64)  # ticks commanded open one way
        self._direction = np.zeros(n)  # that way: +1, -1, 0
        self._window = np.full((self.frozen_ticks + 1, n), np.nan)  # the last readings, a ring
        self._slot = 0

    def check(self, q: Any, command: Any) -> EncoderFinding | None:
        """The finding of the reading q (n,) after the commands (n,), or None."""
        q = np.asarray(q, dtype=np.float64)
        command = np.asarray(command, dtype=np.float64)
        read = np.isfinite(q)
        last = self._last
        known = read & np.isfinite(last)
        bound = self.speed_step * (self._missed + 1) + self.slack
        jumped = known & (np.abs(np.where(known, q - last, 0.0)) > bound)
        direction = np.where(command > self.open, 1.0, np.where(command < -self.open, -1.0, 0.0))
        same_way = (direction != 0.0) & (direction == self._direction)
        self._open_ticks = np.where(same_way, self._open_ticks + 1, np.where(direction != 0.0, 1, 0))
        self._direction = direction
        unchanged = known & (direction != 0.0) & (q == np.where(known, last, np.nan))
        self._same = np.where(unchanged, self._same + 1, np.where(read, 0, self._same))
        oldest = self._window[(self._slot + 1) % len(self._window)]  # frozen_ticks readings ago
        self._window[self._slot % len(self._window)] = q
        self._slot += 1
        moved = np.where(read & np.isfinite(oldest), q - oldest, 0.0)
        reversed_ = (self._open_ticks >= self.settle_ticks) & (moved * direction < -self.reverse_margin)
        self._last = np.where(read, q, last)
        self._missed = np.where(read, 0, self._missed + 1)
        if jumped.any():
            joints = self._joints(jumped)
            return EncoderFinding(
                "jump", joints, f"encoder jump on {self._text(joints)}: faster than it can move"
            )
        frozen = self._same >= self.frozen_ticks
        if frozen.any():
            joints = self._joints(frozen)
            return EncoderFinding(
                "frozen", joints, f"encoder frozen on {self._text(joints)} while the valve is open"
            )
        if reversed_.any():
            joints = self._joints(reversed_)
            return EncoderFinding(
                "reversed", joints, f"encoder of {self._text(joints)} moves against the valve's command"
            )
        if not read.all():
            joints = self._joints(~read)
            return EncoderFinding("unread", joints, f"no encoder data for {self._text(joints)}")
        return None

    @staticmethod
    def _joints(mask: NDArray[np.bool_]) -> tuple[int, ...]:
        return tuple(int(i) for i in np.flatnonzero(mask))

    def _text(self, joints: tuple[int, ...]) -> str:
        return "joints " + ", ".join(self.names[i] for i in joints)
