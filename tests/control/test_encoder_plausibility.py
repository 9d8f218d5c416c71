"""Encoder plausibility (control.plausibility.EncoderCheck): each finding at its bound and
not before it, quiet on healthy readings of the simulated machine, and the live
controller over a machine backend turning a finding into the supervisor's fault (valves
closed, recorded, nothing moving before the operator's reset)."""

from __future__ import annotations

import dataclasses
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


class _Jammed:
    """A SimulatedMachine whose joint `joint` jams once `on` is set (the encoder reads the
    truth, the valve's oil goes nowhere)."""

    def __init__(self, machine: SimulatedMachine, joint: int) -> None:
        self.machine, self.joint, self.on = machine, joint, False
        self.held: float | None = None

    def write(self, command: Any) -> Any:
        outcome = self.machine.write(command)
        if self.on:
            state = self.machine.state
            self.held = float(state.q[self.joint]) if self.held is None else self.held
            state.q[self.joint], state.qdot[self.joint] = self.held, 0.0
        return outcome


class _Driver:
    """Read, check (against the commands and the pump's figures of the period read), write:
    one tick at a time, as the controller does."""

    def __init__(self, check: EncoderCheck, machine: SimulatedMachine, *, report: bool = True,
                 jammed: _Jammed | None = None) -> None:  # fmt: skip
        self.check, self.machine, self.report, self.jammed = check, machine, report, jammed
        self.supply, self.written = 1.0, np.zeros(check.n)

    def run(self, command: np.ndarray, ticks: int) -> tuple[int, Any]:
        """(tick, finding) of the first finding within `ticks` ticks, or (ticks, None)."""
        for tick in range(ticks):
            found = self.check.check(
                self.machine.read(), self.written, self.supply if self.report else np.nan
            )
            if found is not None:
                return tick, found
            jammed = self.jammed
            outcome = jammed.write(command) if jammed is not None else self.machine.write(command)
            self.supply, self.written = outcome.supply, command
        return ticks, None


def _weak_pump(machine: SimulatedMachine, share: float) -> None:
    packed = machine.params.hydraulics.copy()
    packed[1] *= share  # hydraulics.pack_hydraulics: the pump's flow limit
    machine.params = machine.params._replace(hydraulics=packed)


@pytest.mark.parametrize("report", [True, False], ids=["pump reported", "no pump figures"])
def test_a_stuck_joint_is_seen_within_the_window(
    robot: sprayarm.Robot, hydraulics: HydraulicParams, q0: np.ndarray, report: bool
) -> None:
    """boom_slew jams while every valve is open (0.4): seen as stuck within the stuck
    window (50 ticks at 2 ms), the others moving as asked; the following error needed
    about 500 ticks."""
    machine = SimulatedMachine(hydraulics, q0, dt=DT, seed=3)
    jammed = _Jammed(machine, 0)
    check = _check(robot, hydraulics)
    command = np.full(hydraulics.n_joints, 0.4)
    driver = _Driver(check, machine, report=report, jammed=jammed)
    assert driver.run(command, 150) == (150, None)
    jammed.on = True
    tick, found = driver.run(command, 200)
    assert found is not None and found.kind == "stuck" and found.joints == (0,), found
    assert "boom_slew moves less than its valve asks" in found.detail
    assert tick <= check.stuck_ticks == 50


@pytest.mark.parametrize("share", [0.5, 0.2, 0.05])
@pytest.mark.parametrize("report", [True, False], ids=["pump reported", "no pump figures"])
def test_a_starved_pump_is_not_a_stuck_joint(
    robot: sprayarm.Robot, hydraulics: HydraulicParams, q0: np.ndarray, share: float, report: bool
) -> None:
    """Every valve open, the pump giving a share of its flow: every joint slowed alike is
    no finding, with the pump's supply factor reported and without it."""
    machine = SimulatedMachine(hydraulics, q0, dt=DT, seed=4)
    _weak_pump(machine, share)
    check = _check(robot, hydraulics)
    command = np.full(hydraulics.n_joints, 0.7)
    command[::3] *= -1.0
    assert _Driver(check, machine, report=report).run(command, 600) == (600, None)


def test_a_stuck_joint_beside_a_starved_pump_is_seen(
    robot: sprayarm.Robot, hydraulics: HydraulicParams, q0: np.ndarray
) -> None:
    machine = SimulatedMachine(hydraulics, q0, dt=DT, seed=5)
    _weak_pump(machine, 0.4)
    jammed = _Jammed(machine, 2)
    check = _check(robot, hydraulics)
    command = np.full(hydraulics.n_joints, 0.6)
    driver = _Driver(check, machine, jammed=jammed)
    assert driver.run(command, 120) == (120, None)
    jammed.on = True
    tick, found = driver.run(command, 200)
    assert found is not None and found.kind == "stuck" and found.joints == (2,) and tick <= 50


def test_a_joint_on_its_end_stop_is_not_stuck(
    robot: sprayarm.Robot, hydraulics: HydraulicParams, q0: np.ndarray
) -> None:
    """telescope_1 driven into its upper stop and held there with its valve open, the
    other joints moving: the model asks nothing of a joint on its stop."""
    start = q0.copy()
    start[2] = float(hydraulics.upper[2]) - 0.02  # 20 mm from the stop: there within 0.2 s
    machine = SimulatedMachine(hydraulics, start, dt=DT, seed=6)
    check = _check(robot, hydraulics)
    command = np.full(hydraulics.n_joints, 0.3)
    command[2] = 1.0
    assert _Driver(check, machine).run(command, 500) == (500, None)
    assert machine.state.q[2] == hydraulics.upper[2]  # it stood on the stop


def test_small_openings_are_not_judged(
    robot: sprayarm.Robot, hydraulics: HydraulicParams, q0: np.ndarray
) -> None:
    """A jammed joint whose valve is open within its deadband plus the open margin: no
    finding (the valve's overlap is not known better than that)."""
    machine = SimulatedMachine(hydraulics, q0, dt=DT, seed=7)
    jammed = _Jammed(machine, 0)
    jammed.on = True
    check = _check(robot, hydraulics)
    command = np.full(hydraulics.n_joints, 0.4)
    command[0] = float(hydraulics.deadband[0]) + 0.045
    assert _Driver(check, machine, jammed=jammed).run(command, 500) == (500, None)


def _quiet(hydraulics: HydraulicParams) -> HydraulicParams:
    return dataclasses.replace(hydraulics, encoder_noise_sigma=np.zeros(hydraulics.n_joints))


def test_a_slow_joint_on_a_noise_free_encoder_is_not_frozen(
    robot: sprayarm.Robot, hydraulics: HydraulicParams, q0: np.ndarray
) -> None:
    """boom_slew on a smaller valve (40 % of the sc30's), opened just beyond the open
    margin: about one encoder count per 90 ms on a noise-free encoder, its reading
    unchanged longer than the frozen window again and again. The valve asks for less than
    FROZEN_COUNTS between two counts: no finding (the check before this one took the
    unchanged reading for a frozen encoder)."""
    rated = np.array(hydraulics.rated_flow_m3s)
    rated[0] *= 0.4
    quiet = dataclasses.replace(_quiet(hydraulics), rated_flow_m3s=rated)
    machine = SimulatedMachine(quiet, q0, dt=DT, seed=8)
    check = _check(robot, quiet)
    command = np.zeros(quiet.n_joints)
    command[0] = float(quiet.deadband[0]) + 0.06
    readings = []
    supply, found = 1.0, None
    for _ in range(1500):
        q = machine.read()
        readings.append(q[0])
        found = found or check.check(q, command if readings[1:] else np.zeros(quiet.n_joints), supply)
        supply = machine.write(command).supply
    assert found is None, found
    changes = np.flatnonzero(np.diff(readings))
    assert len(changes) >= 20 and np.diff(changes).max() > check.frozen_ticks  # slow: counts far apart


def test_a_frozen_noise_free_encoder_is_still_seen(
    robot: sprayarm.Robot, hydraulics: HydraulicParams, q0: np.ndarray
) -> None:
    quiet = _quiet(hydraulics)
    machine = CorruptReads(SimulatedMachine(quiet, q0, dt=DT, seed=9), 2, None)
    check = _check(robot, quiet)
    command = np.full(quiet.n_joints, 0.3)
    supply, written = 1.0, np.zeros(quiet.n_joints)
    for _ in range(100):
        assert check.check(machine.read(), written, supply) is None
        supply, written = machine.write(command).supply, command
    machine.on = True
    readings, found = 0, None
    while found is None and readings < 200:
        found = check.check(machine.read(), written, supply)
        readings += 1
        supply = machine.write(command).supply
    assert found is not None and found.kind == "frozen" and found.joints == (2,)
    # the held reading, then frozen_ticks unchanged ones (telescope_1 at 0.3 asks for more
    # than FROZEN_COUNTS well within them)
    assert readings == check.frozen_ticks + 1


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
    command = written = np.zeros(hydraulics.n_joints)
    supply = 1.0
    for tick in range(600):
        if tick % hold == 0:
            command = rng.uniform(-size, size, hydraulics.n_joints)
        assert check.check(machine.read(), written, supply) is None, tick  # the commands of the period read
        supply = machine.write(command).supply
        written = command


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


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    hold=st.integers(1, 150),
    size=st.floats(0.0, 1.0),
    fault=st.sampled_from(["none", "frozen", "jump", "unread", "stuck"]),
    report=st.booleans(),
    pump=st.sampled_from([1.0, 0.3]),
)
def test_the_kernel_agrees_with_its_numpy_reference(
    robot: sprayarm.Robot, hydraulics: HydraulicParams, q0: np.ndarray,
    seed: int, hold: int, size: float, fault: str, report: bool, pump: float,
) -> None:  # fmt: skip
    """The compiled check (control._plausibility_kernel) and the NumPy reference
    (control.reference.EncoderCheckReference) give the same finding and joints at every
    reading: random valve commands, a pump at full or reduced flow, reported or not, and
    a fault of one joint's reading or of the joint itself from tick 200 on."""
    from sprayarm.control.reference import EncoderCheckReference

    rng = np.random.default_rng(seed)
    machine = SimulatedMachine(hydraulics, q0, dt=DT, seed=seed)
    if pump < 1.0:
        _weak_pump(machine, pump)
    jammed = _Jammed(machine, 1)
    check = _check(robot, hydraulics)
    reference = EncoderCheckReference(hydraulics, robot.velocity_limits, dt=DT)
    command = written = np.zeros(hydraulics.n_joints)
    supply = 1.0
    held: float | None = None
    for tick in range(400):
        if tick % hold == 0:
            command = rng.uniform(-size, size, hydraulics.n_joints)
        q = machine.read()
        if tick >= 200:
            if fault == "frozen":
                held = q[4] if held is None else held
                q[4] = held
            elif fault == "jump":
                q[4] += 0.05
            elif fault == "unread" and tick % 3:
                q[4] = np.nan
            jammed.on = fault == "stuck"
        given_supply = supply if report else np.nan
        found = check.check(q, written, given_supply)
        kind, joints = reference.check(q, written, given_supply)
        assert (found.kind if found else None) == kind, tick
        if found is not None:
            assert found.joints == tuple(int(i) for i in np.flatnonzero(joints)), tick
        supply, written = jammed.write(command).supply, command
