"""A watchdog on one command stream, judged by the receiver's clock.

Each accepted command is fed with the time at which the RECEIVER got it (its own monotonic
clock); a timestamp the sender put into the message is never looked at, so a sender whose
clock is off by any amount, or stands still, cannot keep a stream alive (a robot arm is
known to have kept moving because its watchdog trusted the sender's timestamps).

`check(now)` gives the latest command only while it is fresh. A stale or missing command
gives `command=None`: the caller commands a controlled stop (zero velocity through its
ramps), never a repeat of the last command. Feed only commands that passed their checks
(see `CommandStatus`): a stream of rejected commands then times out like silence.

With `is_neutral`, a stream that was lost (or never started) counts as fresh again only
after a neutral command (e.g. a space mouse at rest): a device unplugged while deflected
and plugged in again still deflected does not move the arm.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

from sprayarm.control._commands import check_positive, check_real
from sprayarm.errors import InputError

CommandT = TypeVar("CommandT")


@dataclass(frozen=True)
class WatchdogState(Generic[CommandT]):
    """The stream as seen at one time of the receiver."""

    fresh: bool  # a command younger than the timeout, usable now
    age_s: float  # [s] since the latest command was received; inf if none yet
    reason: str
    command: CommandT | None  # the latest command when fresh; None otherwise (never a stale one)


class CommandWatchdog(Generic[CommandT]):
    """timeout_s [s]: a command older than this is stale. is_neutral: optional test of a
    command at rest; with it, motion commands count only after a neutral one following a
    start or a loss of the stream."""

    def __init__(self, timeout_s: float, *, is_neutral: Callable[[CommandT], bool] | None = None) -> None:
        self.timeout_s = check_positive("timeout_s", timeout_s, "s")
        self._is_neutral = is_neutral
        self._command: CommandT | None = None
        self._received_at: float | None = None
        self._armed = is_neutral is None  # with is_neutral: wait for a neutral command first
        self._lost_once = False

    @property
    def received_at(self) -> float | None:
        """Receiver time [s] of the latest command, None before the first."""
        return self._received_at

    def feed(self, command: CommandT, received_at: float) -> None:
        """Record a command with the receiver's clock [s] at its arrival. Raises InputError
        for a time that is not finite or earlier than the previous one (not a monotonic
        receiver clock)."""
        time = check_real("received_at", received_at)
        if not math.isfinite(time):
            raise InputError(
                f"received_at: {received_at!r} is not valid; expected the receiver's finite time [s]"
            )
        if self._received_at is not None and time < self._received_at:
            raise InputError(
                f"received_at: {time!r} is earlier than the previous command's {self._received_at!r};"
                " expected the receiver's monotonic clock"
            )
        if self._received_at is not None and time - self._received_at > self.timeout_s:
            self._lost()  # a gap longer than the timeout is a loss even if nobody checked
        self._command, self._received_at = command, time
        if not self._armed and self._is_neutral is not None and self._is_neutral(command):
            self._armed = True

    def check(self, now: float) -> WatchdogState[CommandT]:
        """The stream at receiver time now [s]."""
        time = check_real("now", now)
        if not math.isfinite(time):
            return WatchdogState(False, math.inf, f"receiver time {now!r} is not finite", None)
        if self._received_at is None:
            return WatchdogState(False, math.inf, "no command received", None)
        age = time - self._received_at
        if age < 0.0:
            return WatchdogState(
                False, age, f"receiver time {time!r} is before the last command's {self._received_at!r}", None
            )
        if age > self.timeout_s:
            self._lost()
            return WatchdogState(False, age, f"stale: {age:.3f} s > timeout {self.timeout_s:g} s", None)
        if not self._armed:
            what = "loss of the stream" if self._lost_once else "start"
            return WatchdogState(False, age, f"waiting for a neutral command after {what}", None)
        return WatchdogState(True, age, "ok", self._command)

    def _lost(self) -> None:
        self._lost_once = True
        if self._is_neutral is not None:
            self._armed = False
