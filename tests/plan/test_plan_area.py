"""Automatic area spraying on a measured circular wall: spacing, speed, pass order, poses
on the measured normal, gaps never sprayed, refusals, and the layer it deposits."""

from __future__ import annotations

import math

import numpy as np
import pytest

import sprayarm
from sprayarm.errors import InputError
from sprayarm.plan import AreaPlan, plan_area
from sprayarm.robot.jet import jets_of
from sprayarm.spray import Deposition, ReboundCurve, SprayModel, cylinder_patch, zone_statistics
from sprayarm.tunnel.wall_model import WallGrid, WallModel, fit_wall

RADIUS, CENTRE_Z = 5.25, 2.2
FLOW = 25.0 / 3600.0  # 25 m^3/h [m^3/s]
TARGET = 0.10  # [m]
AREA = {"station_from_m": 7.0, "station_to_m": 9.0, "angle_from_rad": 0.6, "angle_to_rad": 1.4}
HOLE = {"stations": (7.8, 8.2), "angles": (0.9, 1.1)}


def wall_model(*, hole: bool = False, station_from: float = 7.0, seed: int = 0) -> WallModel:
    """fit_wall on 60,000 points (about 75 per cell) of the cylinder with 2 mm noise."""
    rng = np.random.default_rng(seed)
    count = 60_000
    x = rng.uniform(station_from, station_from + 2.0, count)
    a = rng.uniform(0.6, 1.4, count)
    r = RADIUS + rng.normal(0.0, 0.002, count)
    points = np.column_stack([x, r * np.sin(a), CENTRE_Z + r * np.cos(a)])
    if hole:
        (s0, s1), (a0, a1) = HOLE["stations"], HOLE["angles"]
        points = points[~((x > s0) & (x < s1) & (a > a0) & (a < a1))]
    grid = WallGrid(station_from, station_from + 2.0, 20, 0.6, 1.4, 40, centre_y_m=0.0, centre_z_m=CENTRE_Z)
    return fit_wall(points, grid)


@pytest.fixture(scope="module")
def model() -> WallModel:
    return wall_model()


@pytest.fixture(scope="module")
def plan(model: WallModel) -> AreaPlan:
    result = plan_area(model, **AREA, target_thickness_m=TARGET, flow_m3s=FLOW)
    assert result.ok, result.reasons
    return result


def runs(pump_on: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of the pump-on runs."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], pump_on.astype(np.int8), [0]])))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


def angles_of(positions: np.ndarray) -> np.ndarray:
    """Angles from the crown [rad] of points (N, 3), clipped to the scanned 0.6..1.4 rad
    against rounding (a point at 1.4 + 1e-16 would be outside the wall model)."""
    return np.clip(np.arctan2(positions[:, 1], positions[:, 2] - CENTRE_Z), 0.6, 1.4)


def test_spacing_within_two_sigma(plan: AreaPlan) -> None:
    """s <= 1.5 sigma_eff by default (< 2 sigma_eff), sigma_eff at the 1.5 m stand-off
    with circling; the ripple follows from it."""
    sigma = float(SprayModel().sigma_effective_m(1.5))
    assert plan.sigma_effective_m == pytest.approx(sigma, rel=1e-12)
    assert plan.spacing_m <= 1.5 * sigma + 1e-12
    assert plan.spacing_m <= 2.0 * sigma
    assert plan.ripple == pytest.approx(2 * math.exp(-2 * math.pi**2 * sigma**2 / plan.spacing_m**2))
    assert plan.ripple < 1e-3


def test_speed_formula(plan: AreaPlan) -> None:
    """v_k = (1 - R_k) Q / (h s), R_k at the pass's wall orientation (n_up = -cos angle),
    normal incidence, 1.5 m; the predicted mean layer is the target."""
    curve = ReboundCurve()
    rebound = curve.fraction(1.0, 1.5, -np.cos(plan.pass_angles_rad))
    np.testing.assert_allclose(plan.pass_rebound, rebound, atol=2e-3)
    np.testing.assert_allclose(
        plan.pass_speeds_m_s, (1 - plan.pass_rebound) * FLOW / (TARGET * plan.spacing_m)
    )
    assert plan.predicted_mean_layer_m == pytest.approx(TARGET, rel=1e-12)
    assert plan.layers == 1
    assert plan.planned_share == pytest.approx(1.0)
    assert plan.gap_area_m2 == 0.0
    assert plan.selected_area_m2 == pytest.approx(2.0 * RADIUS * 0.8, rel=0.01)


def test_passes_go_bottom_up_and_alternate(plan: AreaPlan) -> None:
    """One pump-on run per pass, from the angle farther from the crown (1.4) to 0.6, each
    at one angle along the tunnel, directions alternating, covering the stations."""
    x = plan.path.x if plan.path is not None else pytest.fail("no path")
    pieces = runs(np.asarray(plan.pump_on))
    assert len(pieces) == plan.passes == len(plan.pass_angles_rad)
    angles = [float(np.median(angles_of(x[a:b]))) for a, b in pieces]
    assert angles[0] == pytest.approx(1.4, abs=1e-3)
    assert angles[-1] == pytest.approx(0.6, abs=1e-3)
    assert np.all(np.diff(angles) < 0.0)
    np.testing.assert_allclose(-np.diff(angles) * RADIUS, plan.spacing_m, atol=5e-3)  # normal noise
    directions = [np.sign(x[b - 1, 0] - x[a, 0]) for a, b in pieces]
    assert directions == [(-1.0) ** k for k in range(len(pieces))]
    ahead = wall_ahead(x)
    for a, b in pieces:  # the wall points ahead span the stations
        assert min(ahead[a, 0], ahead[b - 1, 0]) == pytest.approx(7.0, abs=1e-6)
        assert max(ahead[a, 0], ahead[b - 1, 0]) == pytest.approx(9.0, abs=1e-6)


def wall_ahead(x: np.ndarray) -> np.ndarray:
    """The point 1.5 m along the jet of every pose (N, 3)."""
    return np.asarray(x[:, :3] + 1.5 * jets_of(x))


def test_poses_at_stand_off_along_the_normal(model: WallModel, plan: AreaPlan) -> None:
    """Every pump-on pose is 1.5 m along the measured normal from a measured wall point
    (1 mm), jet = -normal (1 mrad); the jet meets the measured wall at 1.5 m (3 mm)
    square on (15 mrad, the fit's normal accuracy) where the ray stays inside the
    scanned grid (2 cm in from its edges); the exact cylinder agrees (3 mm, 20 mrad)."""
    x = plan.path.x if plan.path is not None else pytest.fail("no path")
    on = np.flatnonzero(plan.pump_on)
    jets = jets_of(x)
    ahead = wall_ahead(x)
    for k in on[:: max(1, len(on) // 2000)]:
        surface = model.surface(ahead[k, 0], float(angles_of(ahead[k : k + 1])[0]))
        assert surface is not None
        point, normal = surface
        assert np.linalg.norm(point - ahead[k]) < 1e-3
        assert float(normal @ -jets[k]) > math.cos(1e-3)
        station, angle = ahead[k, 0], float(angles_of(ahead[k : k + 1])[0])
        if 7.02 < station < 8.98 and 0.6 + 0.02 / RADIUS < angle < 1.4 - 0.02 / RADIUS:
            hit = model.jet(x[k, :3], jets[k])
            assert hit.distance_m == pytest.approx(1.5, abs=3e-3)
            assert hit.incidence_rad < 15e-3
    radial = np.hypot(x[on, 1], x[on, 2] - CENTRE_Z)
    assert np.abs(radial - (RADIUS - 1.5)).max() < 3e-3
    outward = np.column_stack([np.zeros(len(on)), x[on, 1], x[on, 2] - CENTRE_Z]) / radial[:, None]
    assert np.abs(np.einsum("ij,ij->i", jets[on], outward) - 1.0).max() < 2e-4  # cos of 20 mrad
    assert plan.path is not None
    assert np.abs(np.diff(plan.path.s) - 1e-3).max() < 1e-9


def test_a_hole_splits_passes_and_is_never_sprayed() -> None:
    """A hole in the scan: the passes crossing it split, the pump is off wherever the
    jet would meet unknown wall, and the gap area is reported."""
    holed = wall_model(hole=True)
    plan = plan_area(holed, **AREA, target_thickness_m=TARGET, flow_m3s=FLOW)
    assert plan.ok, plan.reasons
    assert plan.segments > plan.passes
    assert plan.gap_area_m2 > 0.16  # at least the 0.4 m x 0.2 rad hole (1.05 m wide)
    assert plan.planned_share == pytest.approx(1.0 - plan.gap_area_m2 / plan.selected_area_m2)
    assert plan.planned_share < 0.97
    assert any("gap" in reason for reason in plan.reasons)
    x = plan.path.x if plan.path is not None else pytest.fail("no path")
    on = np.asarray(plan.pump_on)
    wall = wall_ahead(x)  # the measured wall point ahead of every sample
    wall_angles = angles_of(wall)
    for k in np.flatnonzero(on)[::20]:  # never over unknown wall
        assert holed.surface(wall[k, 0], float(wall_angles[k])) is not None
    (s0, s1), (a0, a1) = HOLE["stations"], HOLE["angles"]
    inside = (wall[:, 0] > s0) & (wall[:, 0] < s1) & (angles_of(wall) > a0) & (angles_of(wall) < a1)
    assert inside.any()  # the nozzle crosses the hole ...
    assert not (inside & on).any()  # ... with the pump off


def test_thick_layer_in_several_passes(model: WallModel) -> None:
    """0.25 m needs two layers of 0.125 m (max 0.15 m a pass), each sprayed bottom-up."""
    plan = plan_area(model, **AREA, target_thickness_m=0.25, flow_m3s=FLOW)
    assert plan.ok
    assert (plan.layers, plan.layer_m) == (2, pytest.approx(0.125))
    assert plan.predicted_mean_layer_m == pytest.approx(0.25)
    x = plan.path.x if plan.path is not None else pytest.fail("no path")
    angles = [float(np.median(angles_of(x[a:b]))) for a, b in runs(np.asarray(plan.pump_on))]
    per_layer = len(plan.pass_angles_rad)
    assert len(angles) == 2 * per_layer
    np.testing.assert_allclose(angles[:per_layer], angles[per_layer:], atol=1e-3)
    assert np.all(np.diff(angles[:per_layer]) < 0)


@pytest.mark.parametrize(
    ("change", "named"),
    [
        ({"target_thickness_m": math.nan}, "target_thickness_m"),
        ({"target_thickness_m": -0.1}, "target_thickness_m"),
        ({"flow_m3s": -FLOW}, "flow_m3s"),
        ({"station_from_m": 9.0, "station_to_m": 7.0}, "station_from_m"),
        ({"angle_from_rad": 1.4, "angle_to_rad": 0.6}, "angle_from_rad"),
        ({"station_from_m": 10.0, "station_to_m": 12.0}, "station_to_m"),
        ({"angle_to_rad": 1.6}, "angle_to_rad"),
        ({"spacing_m": 0.5}, "spacing_m"),
        ({"stand_off_m": 0.0}, "stand_off_m"),
    ],
)
def test_bad_input_raises_naming_it(model: WallModel, change: dict[str, float], named: str) -> None:
    arguments = {**AREA, "target_thickness_m": TARGET, "flow_m3s": FLOW, **change}
    with pytest.raises(InputError, match=named):
        plan_area(model, **arguments)  # type: ignore[arg-type]


def test_refusals_say_why(model: WallModel) -> None:
    """Too thin a layer asks for more than max speed; an area without measured wall has
    nothing to plan; both are results, not exceptions."""
    thin = plan_area(model, **AREA, target_thickness_m=0.005, flow_m3s=FLOW)
    assert not thin.ok and thin.path is None and len(thin.pump_on) == 0
    assert "max_speed_m_s" in thin.reasons[0]
    points = np.array([[8.0, 5.25 * math.sin(1.0), CENTRE_Z + 5.25 * math.cos(1.0)]])
    empty = fit_wall(points, WallGrid(7.0, 9.0, 20, 0.6, 1.4, 40, centre_y_m=0.0, centre_z_m=CENTRE_Z))
    nothing = plan_area(empty, **AREA, target_thickness_m=TARGET, flow_m3s=FLOW)
    assert not nothing.ok
    assert "no measured wall" in nothing.reasons[0]


def test_reachability_with_the_robot() -> None:
    """sc30 reaches the wall at 7-9 m; a wall 40 m down the tunnel is refused as out of
    reach, naming the poses."""
    robot = sprayarm.load_robot()
    near = plan_area(wall_model(), **AREA, target_thickness_m=TARGET, flow_m3s=FLOW, robot=robot)
    assert near.ok, near.reasons
    far_area = {**AREA, "station_from_m": 40.0, "station_to_m": 42.0}
    far = plan_area(
        wall_model(station_from=40.0), **far_area, target_thickness_m=TARGET, flow_m3s=FLOW, robot=robot
    )
    assert not far.ok
    assert far.reasons[0].startswith("out of reach")


def test_deposited_layer_matches_the_target(plan: AreaPlan) -> None:
    """Spraying the planned path with the deposition model onto cylinder cells (phi =
    pi/2 - angle): over the interior (0.4 m, about 2 sigma_eff, in from the edges) the
    mean is within 15 % of the target and >= 90 % of the cells within 15 %."""
    x = plan.path.x if plan.path is not None else pytest.fail("no path")
    cells = cylinder_patch(
        radius_m=RADIUS,
        length_m=2.0,
        arc_from_rad=math.pi / 2 - 1.4,
        arc_to_rad=math.pi / 2 - 0.6,
        cell_m=0.03,
        axis_z_m=CENTRE_Z,
        start_x_m=7.0,
    )
    result = Deposition(cells, SprayModel()).spray(x[:, :3], jets_of(x), plan.pump_on, FLOW, 1e-3, stride=10)
    assert abs(result.balance_m3) < 1e-9
    centres = cells.centres
    angle = angles_of(centres)
    margin = 0.4
    interior = (
        (centres[:, 0] > 7.0 + margin)
        & (centres[:, 0] < 9.0 - margin)
        & (angle > 0.6 + margin / RADIUS)
        & (angle < 1.4 - margin / RADIUS)
    )
    stats = zone_statistics(result.thickness_m, cells.areas, target_m=TARGET, zone=interior)
    print(f"interior: mean {stats.mean_m * 1e3:.2f} mm, min {stats.min_m * 1e3:.2f} mm,", stats)
    assert stats.mean_m == pytest.approx(TARGET, rel=0.15)
    assert stats.within_share >= 0.90


def test_concrete_stays_out_of_a_gap() -> None:
    """The pump is off within 2 sigma_eff of the hole: what reaches into it is the
    footprint's tail, under 6 % of the layer at its edge and 1.5 % in its core. With no
    clearance (pump off only over the hole itself) the hole would get a third of it."""
    holed = wall_model(hole=True)
    (s0, s1), (a0, a1) = HOLE["stations"], HOLE["angles"]
    cells = cylinder_patch(
        radius_m=RADIUS,
        length_m=2.0,
        arc_from_rad=math.pi / 2 - 1.4,
        arc_to_rad=math.pi / 2 - 0.6,
        cell_m=0.02,
        axis_z_m=CENTRE_Z,
        start_x_m=7.0,
    )
    c = cells.centres
    a = angles_of(c)
    inside = (c[:, 0] > s0) & (c[:, 0] < s1) & (a > a0) & (a < a1)
    core = (c[:, 0] > s0 + 0.1) & (c[:, 0] < s1 - 0.1) & (a > a0 + 0.1 / RADIUS) & (a < a1 - 0.1 / RADIUS)
    layers = {}
    for clearance in (None, 0.0):
        plan = plan_area(holed, **AREA, target_thickness_m=TARGET, flow_m3s=FLOW, clearance_m=clearance)
        x = plan.path.x if plan.path is not None else pytest.fail("no path")
        result = Deposition(cells, SprayModel()).spray(
            x[:, :3], jets_of(x), plan.pump_on, FLOW, 1e-3, stride=10
        )
        layers[clearance] = result.thickness_m
    assert layers[None][inside].max() < 0.06 * TARGET
    assert layers[None][core].max() < 0.015 * TARGET
    assert layers[0.0][inside].mean() > 0.3 * TARGET


def test_passes_equally_spaced_on_a_profile_that_is_not_a_circle() -> None:
    """A wall whose radius about the axis grows from 4 m to 5.2 m across the area: the
    passes are equally spaced along the wall (arc length, within 2 %), not in angle, and
    the deposited layer is even across the passes."""
    rng = np.random.default_rng(5)
    count = 80_000
    x = rng.uniform(7.0, 9.0, count)
    a = rng.uniform(0.6, 1.4, count)
    r = 4.0 + 1.5 * (a - 0.6) + rng.normal(0.0, 0.002, count)
    points = np.column_stack([x, r * np.sin(a), CENTRE_Z + r * np.cos(a)])
    model = fit_wall(points, WallGrid(7.0, 9.0, 20, 0.6, 1.4, 60, centre_y_m=0.0, centre_z_m=CENTRE_Z))
    plan = plan_area(model, **AREA, target_thickness_m=TARGET, flow_m3s=FLOW)
    assert plan.ok, plan.reasons
    theta = np.sort(plan.pass_angles_rad)
    radius = 4.0 + 1.5 * (theta - 0.6)
    wall = np.column_stack([radius * np.sin(theta), radius * np.cos(theta)])
    gaps = np.linalg.norm(np.diff(wall, axis=0), axis=1)
    np.testing.assert_allclose(gaps, plan.spacing_m, rtol=0.02)
    assert np.ptp(np.diff(theta)) / np.mean(np.diff(theta)) > 0.15  # equal angles would be wrong


def test_pass_timed_by_its_aim_point_on_a_bumpy_wall() -> None:
    """On a wall with 0.1 m bumps 2 m long, the aim point (1.5 m along the jet) moves at
    the pass speed v_k while the nozzle, inside the hollows and over the bulges, does not."""
    rng = np.random.default_rng(6)
    count = 80_000
    x = rng.uniform(7.0, 9.0, count)
    a = rng.uniform(0.6, 1.4, count)
    r = RADIUS + 0.1 * np.sin(math.pi * x) + rng.normal(0.0, 0.001, count)
    points = np.column_stack([x, r * np.sin(a), CENTRE_Z + r * np.cos(a)])
    model = fit_wall(points, WallGrid(7.0, 9.0, 40, 0.6, 1.4, 40, centre_y_m=0.0, centre_z_m=CENTRE_Z))
    plan = plan_area(model, **AREA, target_thickness_m=TARGET, flow_m3s=FLOW)
    assert plan.ok, plan.reasons
    x_path = plan.path.x if plan.path is not None else pytest.fail("no path")
    a, b = runs(np.asarray(plan.pump_on))[1]
    middle = slice(a + 500, b - 500)  # away from the ramps
    aim = wall_ahead(x_path)[middle]
    aim_speed = np.linalg.norm(np.diff(aim, axis=0), axis=1) / 1e-3
    nozzle_speed = np.linalg.norm(np.diff(x_path[middle, :3], axis=0), axis=1) / 1e-3
    speed = plan.pass_speeds_m_s[1]
    assert np.abs(aim_speed - speed).max() < 0.03 * speed
    assert np.ptp(nozzle_speed) > 0.2 * speed


def test_clearance_wider_than_the_grid_and_a_hole() -> None:
    """A model of 3 x 40 cells with a hole and the default clearance (wider than the three
    station cells): planned or refused, never a crash."""
    rng = np.random.default_rng(8)
    x = rng.uniform(7.0, 7.3, 20_000)
    a = rng.uniform(0.6, 1.4, 20_000)
    keep = ~((x > 7.1) & (x < 7.2) & (a > 0.9) & (a < 1.0))
    r = np.full(keep.sum(), RADIUS)
    points = np.column_stack([x[keep], r * np.sin(a[keep]), CENTRE_Z + r * np.cos(a[keep])])
    model = fit_wall(points, WallGrid(7.0, 7.3, 3, 0.6, 1.4, 40, centre_y_m=0.0, centre_z_m=CENTRE_Z))
    assert not model.coverage.all()
    plan = plan_area(
        model, station_from_m=7.0, station_to_m=7.3, angle_from_rad=0.6, angle_to_rad=1.4,
        target_thickness_m=TARGET, flow_m3s=FLOW,
    )  # fmt: skip
    assert plan.status in ("planned", "refused")
    assert plan.gap_area_m2 > 0.0


def test_a_plan_too_long_is_refused_before_it_is_built(model: WallModel) -> None:
    """A 100 mm layer at 0.036 m3/h would take hours (and gigabytes of 1 ms samples):
    refused with the estimate, at once."""
    plan = plan_area(model, **AREA, target_thickness_m=TARGET, flow_m3s=1e-5)
    assert not plan.ok and plan.path is None
    assert "more than 1800 s" in plan.reasons[0]
    with pytest.raises(InputError, match="spacing_m"):
        plan_area(model, **AREA, target_thickness_m=TARGET, flow_m3s=FLOW, spacing_m=1e-9)


def test_across_the_crown_both_sides_go_bottom_up() -> None:
    """Angles -0.4..0.4 rad: the passes go from both lower edges towards the crown in
    turn (|angle| never grows), not from one side over the crown down the other."""
    rng = np.random.default_rng(9)
    x = rng.uniform(7.0, 9.0, 60_000)
    a = rng.uniform(-0.4, 0.4, 60_000)
    r = RADIUS + rng.normal(0.0, 0.002, 60_000)
    points = np.column_stack([x, r * np.sin(a), CENTRE_Z + r * np.cos(a)])
    crown = fit_wall(points, WallGrid(7.0, 9.0, 20, -0.4, 0.4, 40, centre_y_m=0.0, centre_z_m=CENTRE_Z))
    plan = plan_area(
        crown, station_from_m=7.0, station_to_m=9.0, angle_from_rad=-0.4, angle_to_rad=0.4,
        target_thickness_m=TARGET, flow_m3s=FLOW,
    )  # fmt: skip
    assert plan.ok, plan.reasons
    order = np.abs(plan.pass_angles_rad)
    assert np.all(np.diff(order) <= 1e-9)
    signs = np.sign(plan.pass_angles_rad[np.abs(plan.pass_angles_rad) > 1e-9])
    pairs = signs[: len(signs) // 2 * 2].reshape(-1, 2)
    assert len(pairs) >= 5
    assert (pairs[:, 0] != pairs[:, 1]).all()  # the two sides in turn
