"""safety.md fault-injection cases 1, 2, 3, 4, 17 and 24 through a minimal control tick:
space-mouse messages -> watchdog (receiver clock) -> Cartesian mode -> control unit ->
commanded task velocity, with a first-order arm that reports its speed back."""

from __future__ import annotations

import itertools
import math
from typing import NamedTuple

import numpy as np
import pytest

from sprayarm.control import (
    CartesianConfig,
    CartesianMode,
    CommandWatchdog,
    ControlUnit,
    EventName,
    ManualConfig,
    ManualMode,
    Mode,
    UnitConfig,
    UnitOutput,
    WatchdogState,
)

DT = 0.01  # [s] control period
TIMEOUT_S = 0.1  # [s] command watchdog
ARM_TAU_S = 0.15  # [s] time constant of the arm's speed
CARTESIAN = CartesianConfig(max_linear_speed=0.3, max_angular_speed=0.3, max_tcp_speed=0.4, deadband=0.05)
UNIT = UnitConfig(stop_speed_threshold=0.02, stop_ramp_s=0.5, stop_timeout_s=3.0)
POSE = np.array([4.0, 1.0, 3.0, 0.3, 0.2])  # [m, rad] the nozzle in front of the wall
ZERO = (0.0,) * 6


class Message(NamedTuple):
    """A space-mouse message: deflections and the sender's own timestamp (never trusted)."""

    deflection: tuple[float, ...]
    sent_at: float


class Tick(NamedTuple):
    xdot: np.ndarray  # (5,) commanded task velocity after the unit's scale
    unit: UnitOutput
    stream: WatchdogState[Message]


class Loop:
    """One operator station and arm, stepped at DT on the receiver's clock."""

    def __init__(self, *, scan: bool = False) -> None:
        self.unit = ControlUnit(scan_valid=lambda: scan, config=UNIT)
        self.watchdog: CommandWatchdog[Message] = CommandWatchdog(
            TIMEOUT_S, is_neutral=lambda m: not any(m.deflection)
        )
        self.mode = CartesianMode(CARTESIAN)
        self.now = 0.0
        self.arm_speed = 0.0  # normalised: |v| / max_tcp_speed

    def receive(self, deflection: tuple[float, ...], *, sender_offset_s: float = 0.0) -> None:
        message = Message(deflection, self.now + sender_offset_s)
        result = self.mode.step(message.deflection, POSE)
        if not result.rejected:  # only accepted commands keep the stream alive
            self.watchdog.feed(message, received_at=self.now)

    def tick(self) -> Tick:
        stream = self.watchdog.check(self.now)
        deflection = stream.command.deflection if stream.command is not None else ZERO
        out = self.unit.tick(self.now, self.arm_speed)
        xdot = self.mode.step(deflection, POSE).xdot * out.velocity_scale
        target = float(np.linalg.norm(xdot[:3])) / CARTESIAN.max_tcp_speed
        self.arm_speed += (target - self.arm_speed) * DT / ARM_TAU_S
        self.now = round(self.now + DT, 9)
        return Tick(xdot, out, stream)

    def run(self, seconds: float, deflection: tuple[float, ...] | None, **kwargs: float) -> list[Tick]:
        ticks = []
        for _ in range(round(seconds / DT)):
            if deflection is not None:
                self.receive(deflection, **kwargs)
            ticks.append(self.tick())
        return ticks

    def start_cartesian(self) -> None:
        self.unit.tick(self.now, self.arm_speed)
        assert self.unit.select_mode(Mode.CARTESIAN, self.now).accepted
        assert self.unit.set_enable(True, self.now).accepted
        self.run(0.05, ZERO)  # the mouse at rest arms the stream


DEFLECTED = (0.8, 0.0, 0.3, 0.0, 0.5, 0.0)


def test_case_1_space_mouse_unplugged_while_deflected() -> None:
    loop = Loop()
    loop.start_cartesian()
    moving = loop.run(1.0, DEFLECTED)
    assert np.linalg.norm(moving[-1].xdot) > 0.1 and loop.arm_speed > 0.5
    unplugged = loop.run(2.0, None)
    for tick in unplugged:
        age = tick.stream.age_s
        if age > TIMEOUT_S:
            assert not tick.stream.fresh and np.array_equal(tick.xdot, np.zeros(5))
    fresh_ticks = sum(bool(np.any(t.xdot)) for t in unplugged)  # ticks up to the timeout
    assert abs(fresh_ticks - round(TIMEOUT_S / DT)) <= 1  # one tick: float time
    assert loop.arm_speed < UNIT.stop_speed_threshold
    # plugged in again still deflected: nothing moves until the mouse was at rest once
    again = loop.run(0.5, DEFLECTED)
    assert all(not np.any(t.xdot) for t in again)
    loop.run(0.02, ZERO)
    assert np.any(loop.run(0.1, DEFLECTED)[-1].xdot)


@pytest.mark.parametrize("offset_s", [-10.0, 10.0])
def test_case_2_sender_clock_offset(offset_s: float) -> None:
    loop = Loop()
    loop.start_cartesian()
    streaming = loop.run(1.0, DEFLECTED, sender_offset_s=offset_s)
    assert all(t.stream.fresh for t in streaming)
    silent = loop.run(0.5, None)
    stale = [t for t in silent if not t.stream.fresh]
    assert abs(len(stale) - (len(silent) - round(TIMEOUT_S / DT))) <= 1  # one tick: float time
    assert all(not np.any(t.xdot) for t in stale)


def test_case_3_last_command_non_zero_then_silence() -> None:
    loop = Loop()
    loop.start_cartesian()
    loop.run(0.5, DEFLECTED)
    last = loop.run(0.01, DEFLECTED)[-1]
    assert np.any(last.xdot)
    for tick in loop.run(30.0, None)[round(TIMEOUT_S / DT) :]:
        assert tick.stream.command is None and not np.any(tick.xdot)


@pytest.mark.parametrize("field", range(6))
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_case_4_nan_or_inf_in_any_field(field: int, bad: float) -> None:
    loop = Loop()
    loop.start_cartesian()
    loop.run(0.5, DEFLECTED)
    poisoned = list(DEFLECTED)
    poisoned[field] = bad
    assert CartesianMode(CARTESIAN).step(poisoned, POSE).rejected
    ticks = loop.run(1.0, tuple(poisoned))  # a stream of bad commands is silence
    assert all(np.isfinite(t.xdot).all() for t in ticks)
    assert all(not np.any(t.xdot) for t in ticks[round(TIMEOUT_S / DT) :])
    # the rejected fields never reached the mode's output; the next good command counts
    loop.run(0.02, ZERO)
    assert np.any(loop.run(0.05, DEFLECTED)[-1].xdot)


def test_case_17_mode_switch_while_moving() -> None:
    loop = Loop()
    loop.start_cartesian()
    loop.run(1.0, DEFLECTED)
    speed_before = np.linalg.norm(loop.tick().xdot)
    assert loop.unit.select_mode(Mode.MANUAL, loop.now).accepted
    stopping = loop.run(3.0, DEFLECTED)  # the operator keeps the mouse deflected
    during = [t for t in stopping if t.unit.stopping]
    assert during and all(t.unit.mode is Mode.CARTESIAN for t in during)
    norms = [float(np.linalg.norm(t.xdot)) for t in during]
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(norms))  # ramps down
    assert norms[0] <= speed_before + 1e-12
    after = [t for t in stopping if not t.unit.stopping]
    assert after and all(t.unit.mode is Mode.MANUAL and not t.unit.motion_allowed for t in after)
    assert any(EventName.MODE_CHANGED in [e.name for e in t.unit.events] for t in stopping)
    # no setpoint inherited: the manual mode starts from its own levers, and needs a new press
    manual = ManualMode(ManualConfig(n_joints=8))
    assert not np.any(manual.step(np.zeros(8)).valve_commands)
    assert not loop.tick().unit.motion_allowed
    loop.unit.set_enable(False, loop.now)
    loop.unit.set_enable(True, loop.now)
    assert loop.tick().unit.motion_allowed


def test_case_24_estop_during_automatic_spraying_then_reset() -> None:
    loop = Loop(scan=True)
    loop.unit.tick(loop.now, 0.0)
    loop.unit.select_mode(Mode.AUTOMATIC, loop.now)
    loop.unit.set_enable(True, loop.now)
    loop.unit.pump_on(loop.now)
    loop.run(0.05, ZERO)
    spraying = loop.run(1.0, DEFLECTED)[-1]
    assert spraying.unit.pump_on and spraying.unit.motion_allowed and np.any(spraying.xdot)
    loop.unit.emergency_stop(loop.now)
    held = loop.run(2.0, DEFLECTED)
    assert all(t.unit.estop_latched and not t.unit.pump_on and not np.any(t.xdot) for t in held)
    assert loop.unit.reset(loop.now).accepted
    # the operator still holds the enable and the deflected mouse: nothing restarts
    after = loop.run(5.0, DEFLECTED)
    assert all(not t.unit.pump_on and not t.unit.motion_allowed and not np.any(t.xdot) for t in after)
    assert all(t.unit.mode is Mode.OFF for t in after)
    assert loop.arm_speed < UNIT.stop_speed_threshold
