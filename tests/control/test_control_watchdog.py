"""The command watchdog: judged by the receiver's clock only, never repeating a stale
command, and re-armed only by a neutral command after a loss."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pytest

from sprayarm import InputError
from sprayarm.control import CommandWatchdog

TIMEOUT_S = 0.1
PERIOD_S = 0.01  # the sender's period


class Message(NamedTuple):
    """A command as it arrives: what the sender wants, and the sender's own timestamp."""

    deflection: tuple[float, ...]
    sent_at: float  # [s] sender clock: never used by the watchdog


def test_fresh_until_the_timeout_then_stale() -> None:
    watchdog: CommandWatchdog[str] = CommandWatchdog(TIMEOUT_S)
    watchdog.feed("go", received_at=5.0)
    state = watchdog.check(5.0 + TIMEOUT_S)
    assert state.fresh and state.command == "go" and state.age_s == pytest.approx(TIMEOUT_S)
    state = watchdog.check(5.0 + TIMEOUT_S + 1e-9)
    assert not state.fresh and state.command is None and "stale" in state.reason


def test_no_command_yet_is_not_fresh() -> None:
    state = CommandWatchdog[str](TIMEOUT_S).check(0.0)
    assert not state.fresh and state.command is None and state.age_s == math.inf
    assert state.reason == "no command received"


@pytest.mark.parametrize("offset_s", [-10.0, 10.0, 1e6])
def test_the_sender_clock_is_never_used(offset_s: float) -> None:
    """safety.md case 2: a sender clock offset by +-10 s changes nothing."""
    watchdog: CommandWatchdog[Message] = CommandWatchdog(TIMEOUT_S)
    for k in range(100):
        t = 100.0 + k * PERIOD_S
        watchdog.feed(Message((0.5, 0, 0, 0, 0, 0), sent_at=t + offset_s), received_at=t)
        assert watchdog.check(t + PERIOD_S / 2).fresh
    last = 100.0 + 99 * PERIOD_S
    assert watchdog.received_at == pytest.approx(last)
    assert watchdog.check(last + TIMEOUT_S).fresh
    state = watchdog.check(last + TIMEOUT_S + PERIOD_S)
    assert not state.fresh and state.command is None


def test_a_stale_command_is_never_repeated() -> None:
    """safety.md case 3: the last command non-zero, then silence."""
    watchdog: CommandWatchdog[Message] = CommandWatchdog(TIMEOUT_S)
    watchdog.feed(Message((1.0, 0, 0, 0, 0, 0), sent_at=0.0), received_at=0.0)
    for now in (0.2, 1.0, 10.0, 1e6):
        state = watchdog.check(now)
        assert not state.fresh and state.command is None


def test_neutral_needed_at_start_and_after_a_loss() -> None:
    """A space mouse plugged in (again) while deflected does not move the arm."""
    watchdog: CommandWatchdog[Message] = CommandWatchdog(
        TIMEOUT_S, is_neutral=lambda m: not any(m.deflection)
    )
    deflected, rest = Message((0.8, 0, 0, 0, 0, 0), 0.0), Message((0.0,) * 6, 0.0)
    watchdog.feed(deflected, 0.0)
    state = watchdog.check(0.0)
    assert not state.fresh and "neutral" in state.reason and "start" in state.reason
    watchdog.feed(rest, 0.01)
    watchdog.feed(deflected, 0.02)
    assert watchdog.check(0.02).command == deflected
    # unplugged while deflected: silence longer than the timeout, noticed by a check ...
    assert not watchdog.check(0.5).fresh
    watchdog.feed(deflected, 0.6)  # ... plugged in again, still deflected
    state = watchdog.check(0.6)
    assert not state.fresh and state.command is None and "loss" in state.reason
    watchdog.feed(rest, 0.61)
    watchdog.feed(deflected, 0.62)
    assert watchdog.check(0.62).fresh


def test_a_gap_is_a_loss_even_if_nobody_checked() -> None:
    watchdog: CommandWatchdog[float] = CommandWatchdog(TIMEOUT_S, is_neutral=lambda c: c == 0.0)
    watchdog.feed(0.0, 0.0)
    watchdog.feed(1.0, 0.01)
    assert watchdog.check(0.01).fresh
    watchdog.feed(1.0, 0.01 + TIMEOUT_S + 0.05)  # no check during the gap
    assert not watchdog.check(0.01 + TIMEOUT_S + 0.05).fresh


@pytest.mark.parametrize("received_at", [math.nan, math.inf, -math.inf])
def test_feed_needs_a_finite_receiver_time(received_at: float) -> None:
    with pytest.raises(InputError, match="received_at"):
        CommandWatchdog[int](TIMEOUT_S).feed(1, received_at)


def test_feed_needs_a_monotonic_receiver_clock() -> None:
    watchdog: CommandWatchdog[int] = CommandWatchdog(TIMEOUT_S)
    watchdog.feed(1, 10.0)
    with pytest.raises(InputError, match="monotonic"):
        watchdog.feed(2, 9.0)
    assert watchdog.check(10.0).command == 1


def test_check_before_the_last_command_is_not_fresh() -> None:
    watchdog: CommandWatchdog[int] = CommandWatchdog(TIMEOUT_S)
    watchdog.feed(1, 10.0)
    state = watchdog.check(9.0)
    assert not state.fresh and state.command is None and "before" in state.reason
    assert not watchdog.check(math.nan).fresh


@pytest.mark.parametrize("timeout_s", [0.0, -1.0, math.nan, math.inf, "0.1", None])
def test_timeout_is_validated(timeout_s: object) -> None:
    with pytest.raises(InputError, match="timeout_s"):
        CommandWatchdog(timeout_s)  # type: ignore[arg-type]


def test_watchdog_state_is_frozen() -> None:
    state = CommandWatchdog[np.ndarray](TIMEOUT_S).check(0.0)
    with pytest.raises(AttributeError):
        state.fresh = True  # type: ignore[misc]
