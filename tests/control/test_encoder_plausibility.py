"""Encoder plausibility (control.plausibility.EncoderCheck): each finding at its bound and
not before it, quiet on healthy readings of the simulated machine, and the live
controller over a machine backend turning a finding into the supervisor's fault (valves
closed, recorded, nothing moving before the operator's reset)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import sprayarm
from sprayarm.control.plausibility import EncoderCheck
from sprayarm.errors import InputError
from sprayarm.hydraulics import HydraulicParams
from sprayarm.machine.simulated import SimulatedMachine
from sprayarm.runtime.controller import LiveController
from sprayarm.sim.faults.machine_side import CorruptReads

DT = 0.002  # [s]


@pytest.fixture(scope="module")
def q0(hydraulics: HydraulicParams) -> np.ndarray:
    return 0.5 * (np.asarray(hydraulics.lower) + np.asarray(hydraulics.upper))


def _check(robot: sprayarm.Robot, hydraulics: HydraulicParams, **options: Any) -> EncoderCheck:
    return EncoderCheck(hydraulics, robot.velocity_limits, dt=DT, names=robot.joint_names, **options)


def test_a_jump_is_seen_beyond_its_bound_and_not_within(
    robot: sprayarm.Robot, hydraulics: HydraulicParams, q0: np.ndarray
) -> None:
    check = _check(robot, hydraulics)
    closed = np.zeros(hydraulics.n_joints)
    assert check.check(q0, closed) is None  # the first reading
    bound = 2.0 * robot.velocity_limits * DT + 8.0 * np.asarray(hydraulics.encoder_step)
    np.testing.assert_allclose(check.max_step, bound, rtol=1e-12)
    within = q0 + 0.999 * bound
    assert check.check(within, closed) is None
    beyond = within.copy()
    beyond[5] += 1.002 * bound[5]
    found = check.check(beyond, closed)
    assert found is not None and found.kind == "jump" and found.joints == (5,)
    assert "telescope_2" in found.detail


def test_ticks_without_a_reading_widen_the_jump_bound(
    robot: sprayarm.Robot, hydraulics: HydraulicParams, q0: np.ndarray
) -> None:
    check = _check(robot, hydraulics)
    closed = np.zeros(hydraulics.n_joints)
    check.check(q0, closed)
    missing = q0.copy()
    missing[2] = np.nan
    for _ in range(3):
        found = check.check(missing, closed)
        assert found is not None and found.kind == "unread" and found.joints == (2,)
    moved = q0.copy()
    moved[2] += 4 * 2.0 * robot.velocity_limits[2] * DT  # four ticks at twice its speed: plausible
    assert check.check(moved, closed) is None


def test_a_frozen_reading_is_seen_only_while_its_valve_is_open(
    robot: sprayarm.Robot, hydraulics: HydraulicParams, q0: np.ndarray
) -> None:
    check = _check(robot, hydraulics)
    n = hydraulics.n_joints
    ajar = np.full(n, float(hydraulics.deadband[0]) + 0.04)  # inside the open margin
    for _ in range(100):
        assert check.check(q0, ajar) is None
    open_ = np.zeros(n)
    open_[3] = 0.5
    readings = ((tick, check.check(q0, open_)) for tick in range(1, 100))
    tick, found = next((tick, found) for tick, found in readings if found is not None)
    assert found is not None and found.kind == "frozen" and found.joints == (3,)
    assert tick == check.frozen_ticks == 25  # 0.05 s at 2 ms


def test_a_reading_against_the_commanded_motion_is_seen(
    robot: sprayarm.Robot, hydraulics: HydraulicParams, q0: np.ndarray
) -> None:
    """telescope_1's encoder counts the wrong way (a swapped sign): its valve opens, the
    joint extends, the reading goes down."""
    machine = SimulatedMachine(hydraulics, q0, dt=DT, seed=2)
    check = _check(robot, hydraulics)
    command = np.zeros(hydraulics.n_joints)
    command[2] = 0.6
    found, readings = None, 0
    while found is None and readings < 200:
        q = machine.read()
        q[2] = 2.0 * q0[2] - q[2]
        found = check.check(q, command)
        readings += 1
        machine.write(command)
    assert found is not None and found.kind == "reversed" and found.joints == (2,), found
    assert readings == check.settle_ticks  # at the reading that completes the settling time


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**16), hold=st.integers(1, 120), size=st.floats(0.0, 1.0))
def test_healthy_readings_of_the_simulated_machine_are_plausible(
    robot: sprayarm.Robot, hydraulics: HydraulicParams, q0: np.ndarray, seed: int, hold: int, size: float
) -> None:
    """Random valve commands, each held `hold` ticks, every joint within its range: no
    finding on the noisy, quantised readings."""
    rng = np.random.default_rng(seed)
    machine = SimulatedMachine(hydraulics, q0, dt=DT, seed=seed)
    check = _check(robot, hydraulics)
    command = np.zeros(hydraulics.n_joints)
    for tick in range(600):
        if tick % hold == 0:
            command = rng.uniform(-size, size, hydraulics.n_joints)
        assert check.check(machine.read(), command) is None, tick
        machine.write(command)


def test_bad_settings_are_refused(robot: sprayarm.Robot, hydraulics: HydraulicParams) -> None:
    with pytest.raises(InputError, match="speed_limits"):
        EncoderCheck(hydraulics, np.zeros(hydraulics.n_joints), dt=DT)
    with pytest.raises(InputError, match="frozen_s"):
        EncoderCheck(hydraulics, robot.velocity_limits, dt=DT, frozen_s=0.0)


@pytest.mark.parametrize("jump", [None, 0.1], ids=["frozen", "jump"])
def test_the_live_controller_stops_on_an_implausible_encoder(
    robot: sprayarm.Robot, hydraulics: HydraulicParams, jump: float | None
) -> None:
    probe = LiveController(robot=robot)
    machine = CorruptReads(SimulatedMachine(hydraulics, probe.q_start, dt=DT, seed=1), 2, jump)
    controller = LiveController(robot=robot, machine=machine, period_s=DT, seed=1)
    controller.request("mode_cartesian")
    controller.request("press_enable")
    across = (0.0, 0.8, 0.0, 0.0, 0.0, 0.0)
    for tick in range(400):
        if tick % 10 == 0:
            controller.submit(across if tick >= 50 else (0.0,) * 6)
        controller.tick()
    assert controller.fault is None  # healthy: no finding while it moves
    machine.on = True
    start = controller.k
    for tick in range(100):
        if tick % 10 == 0:
            controller.submit(across)
        controller.tick()
    faults = [e for e in controller.events if e.kind == "fault" and e.tick >= start]
    assert faults and faults[0].who == "supervisor" and "encoder plausibility" in faults[0].detail
    assert faults[0].data["finding"] == ("jump" if jump else "frozen")
    assert faults[0].data["joints"] == ["telescope_1"]
    assert faults[0].tick - start <= 30
    assert controller.unit_final()["fault"] is not None
    closed_from = faults[0].tick + 1
    assert not np.array([controller.logs.arrays.valve_command[controller.logs.row(k)]
                         for k in range(closed_from, controller.k)]).any()  # fmt: skip
    for tick in range(300):  # still deflected, no reset: the spools close (time constant 0.05 s)
        if tick % 10 == 0:
            controller.submit(across)
        controller.tick()
    truth = machine.machine.state.q.copy()
    for tick in range(200):  # and nothing moves
        if tick % 10 == 0:
            controller.submit(across)
        controller.tick()
    np.testing.assert_allclose(machine.machine.state.q, truth, rtol=0.0, atol=1e-6)
    controller.shutdown()
