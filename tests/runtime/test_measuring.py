"""The live measuring run (runtime.measuring through runtime.controller): the plan's path
and scans, the run on the controller's ticks, its end with and without a wall model, and
its independence of the scanner thread's speed."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pytest

from sprayarm.control.mode_kernels import wall_pose
from sprayarm.errors import InputError
from sprayarm.hydraulics import load_hydraulics
from sprayarm.plan.scan import scan_program
from sprayarm.robot import load_robot
from sprayarm.robot.jet import task_pose
from sprayarm.runtime import measuring
from sprayarm.runtime.controller import LiveController
from sprayarm.runtime.measuring import PATH_DS_S, SCAN_SPEED_M_S, SCAN_TURN_RAD_S, Site, plan_measuring
from sprayarm.runtime.parameters import HostParameters

ROBOT = load_robot()
CROWN = np.array([8.0, 0.0, 5.5, 0.0, 0.0])  # the nozzle below the crown, the jet up


def _parameters() -> HostParameters:
    return HostParameters.from_description(ROBOT, load_hydraulics(ROBOT))


@pytest.fixture(scope="module")
def site() -> Site:
    return Site.check_tunnel(ROBOT, seed=0)


@pytest.fixture(scope="module")
def plan(site: Site) -> measuring.MeasuringPlan:
    return plan_measuring(ROBOT, site, CROWN, _parameters(), q3=0.6)


def test_the_area_is_centred_where_the_jet_meets_the_rock(site: Site, plan: measuring.MeasuringPlan) -> None:
    """Stations aim +- scan_length/2, angles aim +- scan_width/2 (1 m and 40 deg by default),
    the aim on the rock straight above the nozzle; rows at most scan_angle_step apart."""
    station, angle = plan.aim
    hit = site.wall.cast(CROWN[None, :3], np.array([[0.0, 0.0, 1.0]])).points[0]
    assert station == pytest.approx(hit[0], abs=1e-12) and angle == pytest.approx(0.0, abs=1e-9)
    grid = plan.grid
    assert (grid.station_from_m, grid.station_to_m) == pytest.approx((7.5, 8.5), abs=1e-9)
    assert (grid.angle_from_rad, grid.angle_to_rad) == pytest.approx(np.radians([-20.0, 20.0]), abs=1e-9)
    rows = math.ceil(40.0 / 35.0)  # scan_width / scan_angle_step
    stations = round(1.0 / 0.05) + 1  # every scan_station_step, both ends
    assert plan.poses == rows * stations and plan.unreachable == 0


def test_the_path_passes_every_scan_pose_at_its_time_within_the_speed_limits(
    site: Site, plan: measuring.MeasuringPlan
) -> None:
    s = np.arange(len(plan.x)) * PATH_DS_S
    at_scans = np.column_stack([np.interp(plan.scan_s, s, plan.x[:, c]) for c in range(5)])
    program = scan_program(
        ROBOT, site.wall, stations_m=(7.5, 8.5), angles_rad=(math.radians(-10.0), math.radians(10.0)),
        station_step_m=0.05, angle_step_rad=math.radians(20.0), stand_off_m=1.5, q3=0.6,
    )  # fmt: skip
    # every pose of the program, each once, in the path's order (rows along the tunnel)
    targets = program.targets[program.converged]
    distance = np.linalg.norm(at_scans[:, None, :3] - targets[None, :, :3], axis=2)
    assert np.allclose(distance.min(axis=1), 0.0, atol=2e-3)  # a pose between two rows of the table
    assert sorted(distance.argmin(axis=1).tolist()) == list(range(len(targets)))
    assert (np.diff(plan.scan_s) > 0).all()
    # dx/ds is the derivative of the poses (central differences), at rest at both ends
    central = (plan.x[2:] - plan.x[:-2]) / (2 * PATH_DS_S)
    assert np.abs(central - plan.dxds[1:-1]).max() < 2e-3
    assert np.abs(plan.dxds[[0, -1]]).max() == 0.0 and np.allclose(plan.x[0], CROWN)
    speed = np.linalg.norm(plan.dxds[:, :3], axis=1)
    turn = np.abs(plan.dxds[:, 3:]).max(axis=1)
    assert speed.max() <= SCAN_SPEED_M_S * (1 + 1e-9) and turn.max() <= SCAN_TURN_RAD_S * (1 + 1e-9)


def test_a_jet_that_meets_no_wall_is_refused_with_the_reason(site: Site) -> None:
    along = np.array([8.0, 0.0, 3.0, 0.0, math.pi / 2])  # the jet along the tunnel, 16 m to the face
    with pytest.raises(InputError, match="meets no wall within 10 m"):
        plan_measuring(ROBOT, site, along, _parameters(), q3=0.6)


def _controller(site: Site | None, **options: Any) -> LiveController:
    controller = LiveController(robot=ROBOT, site=site, **options)
    controller.request("mode_cartesian")
    controller.submit(np.zeros(6))
    controller.run(1)
    for _ in range(20):
        controller.tick()
    return controller


def _measure(controller: LiveController, ticks: int = 40_000) -> int:
    assert controller.request("start_measuring").accepted
    assert controller.request("press_enable").accepted
    for k in range(ticks):
        controller.tick()
        if controller._measuring is None:
            return k + 1
    raise AssertionError("the measuring run did not end")


def test_a_measuring_run_gives_the_automatic_mode_the_measured_wall(site: Site) -> None:
    controller = _controller(Site.check_tunnel(ROBOT, seed=0))
    assert not controller.request("mode_automatic").accepted  # no scan yet
    ticks = _measure(controller)
    scans = [e for e in controller.events if e.kind == "scan"]
    assert len(scans) == 1 and scans[0].data["completed"] and scans[0].data["scans"] == 42
    assert scans[0].data["measurements"] == 42 * 361 and scans[0].data["coverage"] == 1.0
    assert controller.fault is None and controller.wall_model is not None
    assert ticks * controller.dt > 20.0  # the arm really went through the program
    kinds = [e.kind for e in controller.events]
    assert kinds.index("measuring_started") < kinds.index("scan_started") < kinds.index("scan")
    assert kinds[kinds.index("scan") + 1] == "measuring_stopped"
    # the model is the rock: each cell against the mesh, cast from the axis through the
    # cell's centre (the rock is 80 mm rms rough, the cells 0.1 m, the ranges 5 mm noisy)
    model = controller.wall_model
    grid = model.grid
    stations, angles = grid.cell_centres()
    x, a = np.meshgrid(stations, angles, indexing="ij")
    origins = np.column_stack([x.ravel(), np.full(x.size, grid.centre_y_m), np.full(x.size, grid.centre_z_m)])
    directions = np.column_stack([np.zeros(x.size), np.sin(a.ravel()), np.cos(a.ravel())])
    rock = site.target.cast(origins, directions).distances_m.reshape(x.shape)
    assert np.abs(model.radius_m - rock).max() < 0.03
    assert np.sqrt(np.mean((model.radius_m - rock) ** 2)) < 0.01
    # the automatic mode now starts, and follows the wall it was given
    controller.request("release_enable")
    for _ in range(300):
        controller.tick()
    assert controller.request("mode_automatic").accepted
    controller.shutdown()


def test_releasing_the_enable_pauses_the_run(site: Site) -> None:
    controller = _controller(Site.check_tunnel(ROBOT, seed=0))
    controller.request("start_measuring")
    controller.request("press_enable")
    for _ in range(3000):  # planned, and on its way
        controller.tick()
    run = controller._measuring
    assert run is not None and run.plan is not None
    controller.request("release_enable")
    for _ in range(300):  # the passive stop
        controller.tick()
    s, scans = controller.carry.s, len(run.scans)
    x = controller.last.x.copy()
    for _ in range(1000):
        controller.tick()
    assert controller.carry.s == s and len(run.scans) == scans and controller._measuring is run
    assert np.abs(controller.last.x[:3] - x[:3]).max() < 1e-4
    controller.request("press_enable")
    for _ in range(40_000):
        controller.tick()
        if controller._measuring is None:
            break
    assert [e.data["completed"] for e in controller.events if e.kind == "scan"] == [True]
    controller.shutdown()


@pytest.mark.parametrize("how", ["stop_measuring", "emergency_stop"])
def test_stopping_the_measuring_ends_the_run_without_a_model(site: Site, how: str) -> None:
    controller = _controller(Site.check_tunnel(ROBOT, seed=0))
    controller.request("start_measuring")
    controller.request("press_enable")
    for _ in range(6000):
        controller.tick()
    assert controller._measuring is not None and len(controller._measuring.scans) > 0
    assert controller.request(how).accepted
    controller.tick()
    scans = [e for e in controller.events if e.kind == "scan"]
    assert len(scans) == 1 and scans[0].data["completed"] is False
    assert "measuring stopped after" in scans[0].detail and controller.wall_model is None
    assert not controller.unit_output().measuring
    x = controller.last.x.copy()
    for _ in range(1500):  # held where it stopped: the mode's reference starts at the arm
        controller.tick()
    assert np.abs(controller.last.x[:3] - x[:3]).max() < 0.02
    if how == "emergency_stop":
        controller.request("reset")
    controller.request("mode_automatic")
    for _ in range(10):
        controller.tick()
    assert controller.unit_output().mode.value != "automatic"  # still no scan
    controller.shutdown()


def test_without_a_site_measuring_is_refused() -> None:
    controller = _controller(None)
    reply = controller.request("start_measuring")
    assert not reply.accepted and "no site" in reply.reason
    assert controller.events[-1].kind == "button" and controller.events[-1].data["accepted"] is False
    assert not controller.unit_output().measuring


def _scan_slowly(*args: Any) -> Any:
    time.sleep(0.004)
    return _SCAN(*args)


_SCAN = measuring._scan


def test_the_run_does_not_depend_on_how_fast_the_scanner_thread_is(monkeypatch: pytest.MonkeyPatch) -> None:
    """The plan and the model take effect at fixed ticks: a thread four times slower than
    the ticks gives the same events, the same joints and the same wall model, bit for bit."""
    fast = _controller(Site.check_tunnel(ROBOT, seed=3), seed=3)
    _measure(fast)
    monkeypatch.setattr(measuring, "_scan", _scan_slowly)
    slow = _controller(Site.check_tunnel(ROBOT, seed=3), seed=3)
    _measure(slow)
    assert [(e.tick, e.kind, e.detail) for e in fast.events] == [
        (e.tick, e.kind, e.detail) for e in slow.events
    ]
    assert fast.k == slow.k and np.array_equal(fast.last.q, slow.last.q)
    assert fast.wall_model is not None and slow.wall_model is not None
    assert np.array_equal(fast.wall_model.radius_m, slow.wall_model.radius_m, equal_nan=True)
    fast.shutdown()
    slow.shutdown()


def test_the_automatic_mode_starts_at_the_nozzles_wall_point() -> None:
    """Measured and entered beside a side wall (60 deg from the crown): the wall point is
    the one whose stand-off pose on the model is nearest the nozzle (the profile's pole
    is not the circle's centre: the nozzle's own angle about the pole is 5 deg off); the
    nozzle is taken to that pose, slowly, and the mode starts there."""
    site = Site.check_tunnel(ROBOT, seed=0)
    point, normal = site.wall.design_points(8.0, math.radians(60.0))
    start = task_pose(point + 1.5 * normal, -normal)
    controller = _controller(site, start=start)
    _measure(controller)
    controller.request("release_enable")
    controller.submit(np.zeros(6))
    for _ in range(300):
        controller.tick()
    assert controller.request("mode_automatic").accepted
    for _ in range(300):
        controller.tick()
    assert controller.request("press_enable").accepted
    x_entry = controller.last.x.copy()
    speeds = []
    for _ in range(3000):  # the approach from the rest of the run to the stand-off
        before = controller.last.x.copy()
        controller.tick()
        speeds.append(np.linalg.norm(controller.last.x[:3] - before[:3]) / controller.dt)
    assert controller.unit_output().mode.value == "automatic" and controller.unit_output().motion_allowed
    assert controller._override == "" and max(speeds) < 0.12  # APPROACH_SPEED_M_S and a little
    x = controller.last.x
    assert np.linalg.norm(x[:3] - x_entry[:3]) > 0.05  # the rock is not the design wall
    pose = np.empty(5)
    assert wall_pose(controller.live.automatic, *controller.live.state.wall, pose)
    assert np.abs(pose[:3] - x[:3]).max() < 5e-3
    # the run (two rows, at 50 and 70 deg) ended at the end of its second row
    assert controller.live.state.wall[1] == pytest.approx(math.radians(70.0), abs=math.radians(1.5))
    assert controller.input_counts()["held_at_edge_ticks"] == 0 and controller.fault is None
    controller.shutdown()
