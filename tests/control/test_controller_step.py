"""The compiled controller step and supervisor (control.kernels) against their NumPy
references (control.reference), and the properties of one tick: the path-keeping scale
holds every cap and the pump, a closed valve enable holds the setpoint on the encoders."""

from __future__ import annotations

import numpy as np
import pytest

from sprayarm.control import reference
from sprayarm.control.kernels import (
    NULLSPACE,
    ControllerParams,
    ControllerState,
    controller_step,
    controller_work,
    supervise_inline,
)
from sprayarm.control.params import setpoint_limits
from sprayarm.hydraulics import load_hydraulics, pack_hydraulics
from sprayarm.hydraulics import reference as hyd
from sprayarm.resolve import ConstrainedSolver, NullSpaceResolver, constrained_seed, solve_constrained
from sprayarm.robot import load_robot

ROBOT = load_robot()
HYDRAULICS = load_hydraulics(ROBOT)
RESOLVER = NullSpaceResolver(ROBOT)
DT = 1e-3
START = np.array([8.0, 0.5, 5.5, 0.1, 0.2])
LIMITS = setpoint_limits(ROBOT, 0.9)


def params(pump_m3s: float) -> ControllerParams:
    return ControllerParams(
        method=NULLSPACE, resolver=RESOLVER.packed, newton=ConstrainedSolver(ROBOT).packed, hold_value=0.6,
        hydraulics=pack_hydraulics(HYDRAULICS), joint_caps=np.ascontiguousarray(ROBOT.velocity_limits * 0.9),
        pump_limit=pump_m3s, servo_gain=8.0,
        spool_lead=np.ascontiguousarray(HYDRAULICS.spool_time_constant_s, dtype=np.float64), dt=DT,
        **LIMITS,
    )  # fmt: skip


@pytest.mark.parametrize("case", range(40))
def test_the_compiled_step_matches_its_numpy_reference(case: int) -> None:
    """Random setpoints near a wall pose, random path slopes (some beyond what the arm or
    the pump gives), measured joints off the setpoint: the same valve commands, setpoint
    and scale."""
    rng = np.random.default_rng(case)
    q0 = solve_constrained(ROBOT, START, constrained_seed(ROBOT, 0.6), q3=0.6).q
    q_set = q0 + rng.normal(0.0, 0.01, ROBOT.n_joints)
    q_meas = q_set + rng.normal(0.0, 0.002, ROBOT.n_joints)
    x_ref = ROBOT.task(q_set) + rng.normal(0.0, 0.002, 5)
    path = np.zeros((2, 5))
    path[0] = x_ref
    slope = rng.normal(0.0, 1.0, 5) * rng.choice([0.05, 0.3, 1.5])
    path[1] = x_ref + DT * slope
    dxds = np.vstack([slope, slope])
    pump = float(rng.choice([HYDRAULICS.pump.max_flow_m3s * 0.9, 2e-4]))
    qdot_prev = rng.normal(0.0, 0.02, ROBOT.n_joints)
    state = ControllerState(q_set.copy(), qdot_prev.copy())
    command = np.empty(ROBOT.n_joints)
    outcome, at_end = controller_step(
        params(pump),
        state,
        controller_work(ROBOT.n_joints),
        path,
        dxds,
        DT,
        0.0,
        True,
        1.0,
        1,
        q_meas,
        command,
    )
    expected = reference.nullspace_controller_step(
        RESOLVER, HYDRAULICS, q_set=q_set, qdot_prev=qdot_prev, q_meas=q_meas, x_ref=x_ref, dxds=slope,
        moving=True, speed_scale=1.0, joint_caps=ROBOT.velocity_limits * 0.9, pump_limit_m3s=pump,
        servo_gain=8.0, dt=DT, **LIMITS,
    )  # fmt: skip
    assert not at_end
    assert outcome.sigma == pytest.approx(expected.sigma, abs=1e-9)
    assert outcome.mu == pytest.approx(expected.mu, abs=1e-9)
    assert outcome.advance == pytest.approx(expected.advance, abs=1e-12)
    np.testing.assert_allclose(state.q_set, expected.q_set, atol=1e-11)
    np.testing.assert_allclose(command, expected.command, atol=1e-8)
    # the scaled motion keeps every cap and the pump
    qdot = (state.q_set - q_set) / DT
    cap = np.minimum(hyd.velocity_capacity(HYDRAULICS, q_meas), ROBOT.velocity_limits * 0.9)
    assert np.all(np.abs(qdot) <= cap * (1 + 1e-9))
    assert hyd.flow_for_velocity(HYDRAULICS, q_meas, qdot)[1] <= pump * (1 + 1e-9)


def test_valves_disabled_hold_the_setpoint_on_the_encoders() -> None:
    q_meas = solve_constrained(ROBOT, START, constrained_seed(ROBOT, 0.6), q3=0.6).q
    state = ControllerState(q_meas + 0.01, np.full(ROBOT.n_joints, 0.1))
    command = np.full(ROBOT.n_joints, 0.5)
    path = np.vstack([START, START])
    for enabled, scale in ((0, 1.0), (1, 0.0)):
        work = controller_work(ROBOT.n_joints)
        slopes = np.zeros((2, 5))
        outcome, _ = controller_step(
            params(1e-3), state, work, path, slopes, DT, 0.0, True, scale, enabled, q_meas, command
        )
        assert not command.any() and outcome.advance == 0.0
        np.testing.assert_array_equal(state.q_set, q_meas)
        assert np.isnan(state.qdot_prev).all()  # no previous command after a hold


def test_the_first_step_after_a_hold_has_no_lead() -> None:
    """At rest after a hold (the valves closed, the setpoint on the encoders), the first
    step starts the null-space motion: with a lead from qdot_prev = 0 its valve commands
    would ask tau qdot / dt more (a kick at every re-activation, fault case 16); after
    the hold they are the feed-forward and the feedback alone, as the NumPy reference
    says, and the next step has its lead again."""
    q_meas = solve_constrained(ROBOT, START, constrained_seed(ROBOT, 0.6), q3=0.6).q
    path = np.vstack([START, START])
    slopes = np.zeros((2, 5))
    state = ControllerState(q_meas.copy(), np.zeros(ROBOT.n_joints))
    command = np.empty(ROBOT.n_joints)
    work = controller_work(ROBOT.n_joints)
    controller_step(params(1e-3), state, work, path, slopes, DT, 0.0, True, 0.0, 1, q_meas, command)  # hold
    after_hold = ControllerState(state.q_set.copy(), state.qdot_prev.copy())
    controller_step(params(1e-3), state, work, path, slopes, DT, 0.0, True, 1.0, 1, q_meas, command)
    qdot = work.qdot_cmd.copy()
    assert np.abs(qdot).max() > 1e-3  # the null-space motion starts
    expected = reference.nullspace_controller_step(
        RESOLVER, HYDRAULICS, q_set=after_hold.q_set, qdot_prev=after_hold.qdot_prev, q_meas=q_meas,
        x_ref=START, dxds=np.zeros(5), moving=True, speed_scale=1.0, joint_caps=ROBOT.velocity_limits * 0.9,
        pump_limit_m3s=1e-3, servo_gain=8.0, dt=DT, **LIMITS,
    )  # fmt: skip
    np.testing.assert_allclose(command, expected.command, atol=1e-8)
    no_lead = hyd.valve_command_for_velocity(HYDRAULICS, q_meas, qdot + 8.0 * (state.q_set - q_meas))
    np.testing.assert_allclose(command, no_lead, atol=1e-9)
    with_lead = qdot * (1.0 + HYDRAULICS.spool_time_constant_s / DT) + 8.0 * (state.q_set - q_meas)
    kicked = hyd.valve_command_for_velocity(HYDRAULICS, q_meas, with_lead)
    assert np.abs(kicked).max() > 2.0 * np.abs(command).max()  # what the lead from 0 would have asked
    np.testing.assert_array_equal(state.qdot_prev, qdot)  # the next step leads again


@pytest.mark.parametrize(
    ("error", "failed", "ticks", "blocked", "blocked_ticks"),
    [
        (0.1, 0, 0, 0, 0),
        (0.25, 0, 0, 0, 0),
        (0.0, 1, 5, 0, 0),
        (0.0, 1, 2, 1, 9),
        (0.0, 0, 0, 1, 5),
        (0.0, 0, 0, 0, 9),
    ],
)
def test_the_supervisor_matches_its_reference(
    error: float, failed: int, ticks: int, blocked: int, blocked_ticks: int
) -> None:
    verdict = supervise_inline.py_func(error, failed, ticks, blocked, blocked_ticks, 5, True)
    assert tuple(verdict) == reference.supervise(error, failed, ticks, blocked, blocked_ticks, 5)


@pytest.mark.parametrize("case", range(60))
def test_setpoints_never_pass_a_joint_limit(case: int) -> None:
    """Setpoints at and near the limits (inside the margin too), slopes that push every
    way: the new setpoint stays within the limits less the margin (or, inside the margin,
    does not move further out), and the motion towards a limit can stop before it."""
    rng = np.random.default_rng(100 + case)
    lower, upper = LIMITS["lower"], LIMITS["upper"]
    q_set = rng.uniform(ROBOT.lower, ROBOT.upper)
    at = rng.random(ROBOT.n_joints) < 0.5  # half the joints right at or near a limit
    near = np.where(rng.random(ROBOT.n_joints) < 0.5, lower, upper) + rng.normal(0.0, 0.004, ROBOT.n_joints)
    q_set = np.clip(np.where(at, near, q_set), ROBOT.lower, ROBOT.upper)
    x_ref = ROBOT.task(q_set)
    slope = rng.normal(0.0, 1.0, 5) * 2.0
    path = np.vstack([x_ref, x_ref + DT * slope])
    state = ControllerState(q_set.copy(), np.zeros(ROBOT.n_joints))
    command = np.empty(ROBOT.n_joints)
    for _ in range(50):  # keep pushing for 50 ticks
        before = state.q_set.copy()
        work = controller_work(ROBOT.n_joints)
        controller_step(
            params(1e-2), state, work, path, np.vstack([slope, slope]), DT, 0.0, True, 1.0, 1, before, command
        )
        outside_up = state.q_set > upper + 1e-12
        outside_down = state.q_set < lower - 1e-12
        assert np.all(state.q_set[outside_up] <= before[outside_up] + 1e-12)  # inside the margin: not further
        assert np.all(state.q_set[outside_down] >= before[outside_down] - 1e-12)
        assert np.all(state.q_set <= np.maximum(upper, before) + 1e-12)
        assert np.all(state.q_set >= np.minimum(lower, before) - 1e-12)
        # towards a limit: the speed can brake to rest before it
        speed = (state.q_set - before) / DT
        room = np.where(speed > 0, upper - state.q_set, state.q_set - lower)
        assert np.all(
            speed**2
            <= 2.0 * LIMITS["braking"] * np.maximum(room, 0.0)
            + (np.abs(speed) * DT) * 2 * LIMITS["braking"]
            + 1e-9
        )
