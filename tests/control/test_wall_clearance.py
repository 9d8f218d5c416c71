"""Wall clearance (control.clearance.WallClearance) and the live controller's use of it:
the distance to a cylindrical wall model against the analytic one, the approach slowed
in its band and stopped at the minimum (motion along or away from the wall not), the
stop recorded; closer than the minimum is the supervisor's fault; the parameter is less
than the stand-off."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sprayarm.control.clearance import SLOWDOWN_M, TOLERANCE_M, WallClearance
from sprayarm.control.mode_kernels import automatic_params
from sprayarm.errors import InputError
from sprayarm.runtime.controller import LiveController
from sprayarm.runtime.parameters import ParameterChange
from sprayarm.tunnel.wall_model import WallGrid, fit_wall

RADIUS = 5.25  # [m] about the axis at (y, z) = (0, 2.2)
AXIS_Z = 2.2
MINIMUM = 0.4  # [m] the host parameter's default


@pytest.fixture(scope="module")
def wall() -> object:
    """A scanned crown: the cylinder, stations 6 to 10 m, angles -1 to 1 rad."""
    rng = np.random.default_rng(4)
    station = rng.uniform(6.0, 10.0, 60_000)
    angle = rng.uniform(-1.0, 1.0, 60_000)
    points = np.column_stack([station, RADIUS * np.sin(angle), AXIS_Z + RADIUS * np.cos(angle)])
    return fit_wall(points, WallGrid(6.0, 10.0, 40, -1.0, 1.0, 40))


@settings(max_examples=60, deadline=None)
@given(
    station=st.floats(6.5, 9.5), angle=st.floats(-0.8, 0.8), gap=st.floats(0.2, 3.0)
)  # fmt: skip
def test_the_distance_to_a_cylinder_is_its_radial_gap(
    wall: object, station: float, angle: float, gap: float
) -> None:
    clearance = WallClearance(wall.radius_m, wall.packed_grid, minimum_m=0.6)  # type: ignore[attr-defined]
    rho = RADIUS - gap
    position = np.array([station, rho * math.sin(angle), AXIS_Z + rho * math.cos(angle)])
    distance, normal = clearance.closest(position)
    assert distance == pytest.approx(gap, abs=2e-3)  # the fitted model within the fit's error
    inward = -np.array([0.0, math.sin(angle), math.cos(angle)])
    np.testing.assert_allclose(normal, inward, atol=5e-3)


def test_the_approach_slows_in_the_band_and_stops_at_the_minimum(wall: object) -> None:
    clearance = WallClearance(wall.radius_m, wall.packed_grid, minimum_m=0.6)  # type: ignore[attr-defined]
    up = np.array([0.0, 0.0, 0.3])  # towards the crown at the top speed
    along = np.array([0.3, 0.0, 0.0])

    def at(gap: float) -> np.ndarray:
        return np.array([8.0, 0.0, AXIS_Z + RADIUS - gap])

    assert clearance.judge(at(0.6 + SLOWDOWN_M + 0.01), up, 0.3).scale == 1.0
    assert clearance.judge(at(0.6 + SLOWDOWN_M + 0.01), 10 * up, 0.3).scale == 1.0  # no limit outside
    half = clearance.judge(at(0.6 + SLOWDOWN_M / 2), up, 0.3)
    assert half.scale == pytest.approx(0.5, abs=0.01) and not half.stopped
    stop = clearance.judge(at(0.6), up, 0.3)
    assert stop.scale == 0.0 and stop.stopped and not stop.breached
    assert clearance.judge(at(0.6), along, 0.3).scale == 1.0  # along the wall: not slowed
    assert clearance.judge(at(0.6), -up, 0.3).scale == 1.0  # away from it
    breach = clearance.judge(at(0.6 - TOLERANCE_M - 0.01), -up, 0.3)
    assert breach.breached and breach.scale == 1.0  # moving away is allowed even inside
    outside = clearance.judge(np.array([20.0, 0.0, 5.0]), up, 0.3)  # off the scan: unknown
    assert math.isnan(outside.distance_m) and outside.scale == 1.0 and not outside.breached


def test_bad_settings_are_refused(wall: object) -> None:
    with pytest.raises(InputError, match="minimum_m"):
        WallClearance(wall.radius_m, wall.packed_grid, minimum_m=0.0)  # type: ignore[attr-defined]


def _controller(wall: object) -> LiveController:
    controller = LiveController(start=(8.0, 0.0, 5.5, 0.0, 0.0), seed=1)
    controller.set_wall(automatic_params(wall, stand_off_m=1.5, max_speed_m_s=0.3, deadband=0.05))
    controller.request("mode_cartesian")
    controller.request("press_enable")
    return controller


def _push(controller: LiveController, ticks: int, axes: tuple[float, ...]) -> None:
    for tick in range(ticks):
        if tick % 20 == 0:
            controller.submit(axes)
        controller.tick()


def _gap(controller: LiveController) -> float:
    x = controller.last.x if controller.last is not None else controller.robot.task(controller.q_start)
    return RADIUS - math.hypot(x[1], x[2] - AXIS_Z)


def test_the_cartesian_mode_stops_its_approach_at_the_wall_clearance(wall: object) -> None:
    controller = _controller(wall)
    _push(controller, 100, (0.0,) * 6)
    start_gap = _gap(controller)
    assert start_gap > 1.5
    speeds = []
    for _ in range(60):  # up towards the crown, 0.3 m/s at full deflection
        before = controller.last.x.copy()  # type: ignore[union-attr]
        _push(controller, 200, (0.0, 0.0, 1.0, 0.0, 0.0, 0.0))
        moved = float(np.linalg.norm(controller.last.x[:3] - before[:3]))  # type: ignore[union-attr]
        speeds.append((_gap(controller), moved / 0.2))
    gap = _gap(controller)
    assert MINIMUM - TOLERANCE_M < gap < MINIMUM + 0.02, gap  # held at the minimum
    assert controller.fault is None
    stops = [e for e in controller.events if e.kind == "wall_clearance"]
    assert stops and stops[0].who == "supervisor" and "0.40 m" in stops[0].detail
    in_band = [speed for g, speed in speeds if MINIMUM + 0.05 < g < MINIMUM + SLOWDOWN_M * 0.5]
    far = [speed for g, speed in speeds[3:] if g > MINIMUM + SLOWDOWN_M + 0.1]  # at its full speed
    assert in_band and far and max(in_band) < 0.6 * min(far)  # slowed before the stop
    _push(controller, 1000, (1.0, 0.0, 0.0, 0.0, 0.0, 0.0))  # along the tunnel: it moves
    assert controller.last is not None and controller.last.x[0] > 8.1
    _push(controller, 1000, (0.0, 0.0, -1.0, 0.0, 0.0, 0.0))  # away from the wall: it moves
    assert _gap(controller) > MINIMUM + 0.15


def test_a_nozzle_inside_the_clearance_is_a_fault_and_may_only_move_away(wall: object) -> None:
    """A new scan puts the wall 0.25 m from the nozzle (inside the minimum of 0.4 m): the
    supervisor's fault; after the reset the nozzle moves away from the wall, not towards it."""
    controller = _controller(wall)
    _push(controller, 100, (0.0,) * 6)
    assert controller.fault is None
    x = controller.last.x  # type: ignore[union-attr]
    closer = 0.25 + math.hypot(x[1], x[2] - AXIS_Z)
    rng = np.random.default_rng(5)
    station, angle = rng.uniform(6.0, 10.0, 60_000), rng.uniform(-1.0, 1.0, 60_000)
    points = np.column_stack([station, closer * np.sin(angle), AXIS_Z + closer * np.cos(angle)])
    near = fit_wall(points, WallGrid(6.0, 10.0, 40, -1.0, 1.0, 40))
    controller.set_wall(automatic_params(near, stand_off_m=1.5, max_speed_m_s=0.3, deadband=0.05))
    _push(controller, 10, (0.0,) * 6)
    faults = [e for e in controller.events if e.kind == "fault"]
    assert faults and "wall clearance" in faults[0].detail and faults[0].data["check"] == "wall_clearance"
    assert faults[0].data["distance_m"] == pytest.approx(0.25, abs=0.01)
    assert controller.unit_final()["fault"] is not None
    _push(controller, 300, (0.0,) * 6)  # the valves closed: the arm comes to rest
    for action in ("reset", "mode_cartesian", "release_enable", "press_enable"):
        assert controller.request(action).accepted, action
    gap = closer - math.hypot(controller.last.x[1], controller.last.x[2] - AXIS_Z)  # type: ignore[union-attr]
    _push(controller, 100, (0.0,) * 6)
    _push(controller, 1000, (0.0, 0.0, 1.0, 0.0, 0.0, 0.0))  # towards the wall: held
    towards = closer - math.hypot(controller.last.x[1], controller.last.x[2] - AXIS_Z)  # type: ignore[union-attr]
    assert towards > gap - 0.003
    faulted = [e.who for e in controller.events if e.kind == "fault"]
    assert faulted == ["supervisor", "unit"]  # the one fault (and the unit's state): no new one
    _push(controller, 1000, (0.0, 0.0, -1.0, 0.0, 0.0, 0.0))  # away from it
    away = closer - math.hypot(controller.last.x[1], controller.last.x[2] - AXIS_Z)  # type: ignore[union-attr]
    assert away > gap + 0.1


def test_the_clearance_must_be_less_than_the_stand_off() -> None:
    controller = LiveController(seed=1)
    assert controller.parameters.number("wall_clearance_m") == 0.4  # the default
    assert controller.set_parameter("wall_clearance_m", "1.5 m").accepted  # the stand-off is 1.5 m
    refused = controller.set_parameter("stand_off_m", "1.4 m", role="engineer")
    assert not refused.accepted and "wall_clearance 1.5 m must not exceed stand_off 1.4 m" in refused.reason
    params = controller.parameters
    change = ParameterChange("wall_clearance_m", "0.3 m", "engineer", 0.0)
    assert params.apply(change, moving=False, role="engineer").accepted
