"""The live controller's modes and host parameters: manual levers move one joint each and
stop short of its limit, the programmed mode needs a path and runs it, a parameter
change is checked, effective from the next tick and recorded, and every request is an
event of the protocol's kinds."""

from __future__ import annotations

import numpy as np
import pytest

from sprayarm.errors import InputError
from sprayarm.plan.paths import line
from sprayarm.runtime.controller import ACTIONS, LiveController

DT = 1e-3


def levers(controller: LiveController, values: list[float], ticks: int, every: int = 20) -> None:
    for k in range(ticks):
        if k % every == 0:
            controller.submit_levers(values)
        controller.tick()


def manual(seed: int) -> LiveController:
    c = LiveController(seed=seed)
    assert c.request("mode_manual").accepted
    assert c.request("press_enable").accepted
    levers(c, [0.0] * 8, 50)  # neutral first: the watchdog arms on a neutral sample
    return c


def test_a_lever_moves_its_joint_and_no_other() -> None:
    c = manual(1)
    q0 = c.plant.q.copy()
    lever = [0.0] * 8
    lever[1] = 1.0
    levers(c, lever, 1000)
    moved = np.abs(c.plant.q - q0)
    assert moved[1] > 0.05  # the lever's joint
    others = np.delete(moved, 1)
    assert others.max() < 2e-3  # the others hold on their servos
    levers(c, [0.0] * 8, 800)  # released: the joint ramps to rest
    before = c.plant.q.copy()
    levers(c, [0.0] * 8, 200)
    assert np.abs(c.plant.q - before).max() < 1e-4


def test_a_lever_held_against_a_limit_stops_the_joint_short_of_it() -> None:
    c = manual(2)
    joint = 6  # a fast joint, close enough to its limit to reach it in a few seconds
    lever = [0.0] * 8
    lever[joint] = 1.0
    lower, upper = c.robot.lower[joint], c.robot.upper[joint]
    peak = -np.inf
    for _ in range(12):
        levers(c, lever, 1000)
        peak = max(peak, float(c.plant.q[joint]), float(c.state.q_set[joint]))
    assert peak < upper  # never past the limit, setpoint nor joint
    assert upper - peak < 0.05 * (upper - lower)  # and it went to the limit's margin
    assert c.fault is None


def test_the_programmed_mode_needs_a_path_and_runs_it() -> None:
    c = LiveController(seed=3)
    reply = c.request("mode_programmed")
    assert not reply.accepted and "no path" in reply.reason
    start = c.robot.task(c.plant.q)
    path = line(start, start + np.array([0.4, 0.0, 0.0, 0.0, 0.0]), 0.2)
    c.load_path(path)
    assert c.request("mode_programmed").accepted
    assert c.request("press_enable").accepted
    for _ in range(3000):
        c.tick()
    assert c.last is not None
    assert abs(c.last.x[0] - (start[0] + 0.4)) < 5e-3  # at the path's end
    assert c.last.tracking_error_m < 5e-3 and c.fault is None


def test_a_parameter_change_is_checked_recorded_and_effective_at_the_next_tick() -> None:
    c = LiveController(seed=4)
    seen = []
    c.add_listener(seen.append)
    refused = c.set_parameter("max_linear_speed_m_s", "5 m/s")
    assert not refused.accepted and "max_linear_speed" in refused.reason
    wrong_unit = c.set_parameter("stand_off_m", "2 s")
    assert not wrong_unit.accepted
    viewer = c.set_parameter("servo_gain_per_s", 6.0, role="operator")
    assert not viewer.accepted and "engineer" in viewer.reason
    accepted = c.set_parameter("max_linear_speed_m_s", "0.2 m/s")
    assert accepted.accepted and c.parameters.number("max_linear_speed_m_s") == pytest.approx(0.2)
    assert c.live.cartesian.max_linear_speed == pytest.approx(0.2)
    gain = c.set_parameter("servo_gain_per_s", 6.0)
    assert gain.accepted and c.controller.servo_gain == 6.0
    kinds = [e.kind for e in seen]
    assert kinds.count("parameter_refused") == 3 and kinds.count("parameter_change") == 2
    change = next(e for e in seen if e.kind == "parameter_change")
    assert change.old_value == "0.3 m/s" and change.new_value == "0.2 m/s" and change.tick == 0
    # Cartesian at full deflection now moves at the new cap
    c.request("mode_cartesian")
    c.request("press_enable")
    xs = []
    for k in range(2500):
        if k % 20 == 0:
            c.submit([0.0] * 6 if k < 100 else [1.0, 0, 0, 0, 0, 0])
        xs.append(c.tick().x[0])
    speed = (xs[-1] - xs[-501]) / (500 * DT)
    assert speed == pytest.approx(0.2, rel=0.05)


def test_a_change_that_would_make_the_motion_jump_is_refused_while_moving() -> None:
    c = LiveController(seed=5)
    c.request("mode_cartesian")
    c.request("press_enable")
    c.tick()
    refused = c.set_parameter("method", "constrained")
    assert not refused.accepted and "moves" in refused.reason
    assert c.controller.method == 0  # still the null space


def test_every_request_is_an_event_and_bad_input_is_refused() -> None:
    c = LiveController(seed=6)
    seen = []
    c.add_listener(seen.append)
    for action in ACTIONS:
        c.request(action)
    assert not c.request("fly").accepted
    buttons = [e for e in seen if e.kind == "button"]
    assert len(buttons) == len(ACTIONS) + 1
    kinds = {e.kind for e in seen}
    assert {"mode_change", "estop", "fault_reset"} <= kinds
    with pytest.raises(InputError, match="levers"):
        c.submit_levers([0.0] * 3)
    with pytest.raises(InputError, match="ticks"):
        c.run(0)


def test_every_scenario_event_is_a_button_of_the_controller() -> None:
    """sim.run hands a scenario's events to `request` by their names."""
    from sprayarm.sim.scenario import ACTIONS as SCENARIO_ACTIONS

    assert set(SCENARIO_ACTIONS) <= set(ACTIONS)


def test_a_path_entered_away_from_its_start_is_approached_first() -> None:
    """The programmed mode selected with the nozzle 0.3 m from the path's start: the
    controller approaches the start at rest-to-rest, then runs the path, never a jump."""
    c = LiveController(seed=7)
    start = c.robot.task(c.plant.q) + np.array([0.0, 0.3, 0.0, 0.0, 0.0])
    c.load_path(line(start, start + np.array([0.3, 0.0, 0.0, 0.0, 0.0]), 0.2))
    c.request("mode_cartesian")
    c.tick()  # in another mode first: the path is then entered live
    c.request("mode_programmed")
    c.request("press_enable")
    errors, xs = [], []
    for _ in range(9000):
        telemetry = c.tick()
        errors.append(telemetry.tracking_error_m)
        xs.append(telemetry.x.copy())
    assert max(errors) < 0.02 and c.fault is None
    end = start + np.array([0.3, 0.0, 0.0, 0.0, 0.0])
    assert np.abs(xs[-1][:3] - end[:3]).max() < 5e-3
