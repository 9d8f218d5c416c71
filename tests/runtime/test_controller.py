"""The live controller stepped tick by tick: a push moves the nozzle, a release or a lost
input stops it, the control unit's rules hold (no motion without the Cartesian mode and
the enable), and every tick's telemetry is consistent."""

from __future__ import annotations

import numpy as np
import pytest

from sprayarm.control import Mode
from sprayarm.errors import InputError
from sprayarm.runtime.controller import LiveController

DT = 1e-3


@pytest.fixture(scope="module")
def controller() -> LiveController:
    c = LiveController(seed=1)
    c.unit.select_mode(Mode.CARTESIAN, 0.0)
    c.unit.set_enable(True, 0.0)
    return c


def drive(c: LiveController, ticks: int, axes: list[float] | None, every: int = 20) -> list[np.ndarray]:
    """`ticks` ticks with a sample every `every` ticks (None: no samples at all)."""
    xs = []
    for k in range(ticks):
        if axes is not None and k % every == 0:
            c.submit(axes)
        xs.append(c.tick().x.copy())
    return xs


def test_a_push_moves_the_nozzle_and_a_release_stops_it(controller: LiveController) -> None:
    c = controller
    drive(c, 200, [0.0] * 6)  # neutral first: the watchdog arms on a neutral sample
    start = c.last.x.copy() if c.last is not None else None
    xs = drive(c, 1500, [1.0, 0, 0, 0, 0, 0])
    assert start is not None
    speed = np.linalg.norm(np.diff(np.array(xs)[-200:, :3], axis=0), axis=1).mean() / DT
    assert speed == pytest.approx(0.3, rel=0.05)  # max_linear_speed at full deflection
    assert xs[-1][0] - start[0] > 0.3
    after = drive(c, 1200, [0.0] * 6)
    moved = np.linalg.norm(np.array(after[-1])[:3] - np.array(after[-300])[:3])
    assert moved < 2e-3  # stopped within the ramp (0.3 m/s at 0.6 m/s^2: 0.5 s)
    assert c.last is not None and c.last.tracking_error_m < 5e-3 and c.fault is None


def test_a_lost_input_stops_the_arm(controller: LiveController) -> None:
    c = controller
    drive(c, 800, [0.8, 0, 0, 0, 0, 0])
    xs = drive(c, 1500, None)  # the device is gone: no samples
    late = np.array(xs[-300:])
    assert np.ptp(late[:, 0]) < 2e-3
    # back, still deflected: the watchdog waits for a neutral sample
    back = np.array(drive(c, 500, [0.8, 0, 0, 0, 0, 0]))
    assert np.ptp(back[:, 0]) < 2e-3


def test_no_motion_without_the_enable() -> None:
    c = LiveController(seed=2)
    c.unit.select_mode(Mode.CARTESIAN, 0.0)  # enable not pressed
    drive(c, 100, [0.0] * 6)
    xs = np.array(drive(c, 800, [1.0, 0, 0, 0, 0, 0]))
    assert np.ptp(xs[:, 0]) < 1e-3
    assert c.last is not None and not c.last.valve_command.any()


def test_the_input_buffer_compacts_without_losing_the_newest_sample() -> None:
    c = LiveController(seed=3)
    c.unit.select_mode(Mode.CARTESIAN, 0.0)
    c.unit.set_enable(True, 0.0)
    c.submit([0.0] * 6)
    c.tick()
    for _ in range(5000):  # more samples than the buffer holds, one a tick
        c.submit([0.5, 0, 0, 0, 0, 0])
        c.tick()
    assert c.last is not None and np.abs(c.last.x_ref[0] - c.last.x[0]) < 5e-3
    assert c.live.state.command[0] == 0.5


def test_bad_input_is_refused() -> None:
    c = LiveController(seed=4)
    with pytest.raises(InputError, match="shape"):
        c.submit([0.0] * 5)
    with pytest.raises(InputError, match="method"):
        LiveController(method="magic")
    with pytest.raises(InputError, match="period_s"):
        LiveController(period_s=0.0)
