"""The deposition model and the rebound curve: the Gaussian footprint's integral, sigma
growing with distance, the incidence factor, the cut-off, rebound in range, monotonic and
at the published figures, and parameter checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import sprayarm
from sprayarm.spray import Deposition, ReboundCurve, SprayModel, WallCells, flat_wall, reference

PROPERTY = settings(max_examples=300, deadline=None, derandomize=True, database=None)
CUT = 4.0
TAIL = math.exp(-0.5 * CUT**2)  # share of a 2D Gaussian beyond CUT sigma


def truncated_axis_variance(sigma: float, cut: float) -> float:
    """Per-axis second moment of a 2D Gaussian (sigma) cut off at radius cut sigma,
    normalised by its mass: E[r^2; r < c s] = 2 s^2 (1 - (1 + c^2/2) e^{-c^2/2})."""
    tail = math.exp(-0.5 * cut**2)
    return sigma**2 * (1.0 - (1.0 + 0.5 * cut**2) * tail) / (1.0 - tail)


def square_wall(cell_m: float = 0.02, size_m: float = 5.0) -> WallCells:
    """A wall in the plane x = 0 facing +x (the nozzle at x > 0)."""
    return flat_wall(width_m=size_m, height_m=size_m, cell_m=cell_m, normal=(1.0, 0.0, 0.0))


def no_rebound(**options: object) -> SprayModel:
    return SprayModel(rebound=ReboundCurve.zero(), **options)  # type: ignore[arg-type]


# -- footprint ----------------------------------------------------------------------------


@pytest.mark.parametrize("circling", ["effective", "none"])
def test_footprint_integral_is_the_flow_less_the_tail(circling: str) -> None:
    model = no_rebound(circling=circling)
    deposition = Deposition(square_wall(), model)
    rate = deposition.rate([1.5, 0.0, 0.0], [-1.0, 0.0, 0.0], flow_m3s=0.007)
    on_wall = float(rate.thickness_m @ deposition.cells.areas)
    assert on_wall == pytest.approx(0.007 * (1.0 - TAIL), rel=1e-5)
    assert rate.on_wall_m3 == pytest.approx(on_wall, rel=1e-12)
    assert rate.overspray_m3 == pytest.approx(0.007 * TAIL, rel=2e-2)
    assert rate.rebound_m3 == 0.0


@pytest.mark.parametrize("distance_m", [0.8, 1.5, 2.5])
def test_sigma_grows_linearly_with_distance(distance_m: float) -> None:
    model = no_rebound()
    deposition = Deposition(square_wall(cell_m=0.015, size_m=3.2), model)
    rate = deposition.rate([distance_m, 0.0, 0.0], [-1.0, 0.0, 0.0], flow_m3s=1.0)
    weights = rate.thickness_m * deposition.cells.areas
    y, z = deposition.cells.centres[:, 1], deposition.cells.centres[:, 2]
    sigma = float(model.sigma_effective_m(distance_m))
    expected = truncated_axis_variance(sigma, CUT)
    assert weights @ y**2 / weights.sum() == pytest.approx(expected, rel=1e-4)
    assert weights @ z**2 / weights.sum() == pytest.approx(expected, rel=1e-4)
    assert sigma == pytest.approx(
        distance_m / 1.5 * math.hypot(0.15, 1.5 * math.tan(math.radians(6.5)) / 2**0.5)
    )


def test_circling_widens_sigma_by_half_the_radius_squared() -> None:
    model = SprayModel()
    rho = float(model.circling_radius_m(1.5))
    assert rho == pytest.approx(1.5 * math.tan(math.radians(6.5)))
    assert float(model.sigma_effective_m(1.5)) ** 2 == pytest.approx(0.15**2 + rho**2 / 2, rel=1e-14)
    assert float(SprayModel(circling="explicit").sigma_effective_m(1.5)) == pytest.approx(0.15)


def test_cut_off_radius() -> None:
    model = no_rebound()
    deposition = Deposition(square_wall(), model)
    rate = deposition.rate([1.5, 0.3, -0.2], [-1.0, 0.0, 0.0], flow_m3s=1.0)
    radius = np.hypot(deposition.cells.centres[:, 1] - 0.3, deposition.cells.centres[:, 2] + 0.2)
    limit = CUT * float(model.sigma_effective_m(1.5))
    assert radius[rate.thickness_m > 0].max() < limit
    assert radius[rate.thickness_m == 0].min() >= limit - 1e-12


def single_cell(normal: np.ndarray) -> WallCells:
    return WallCells(centres=np.zeros((1, 3)), normals=normal[None, :], areas=np.array([1e-6]))


@pytest.mark.parametrize("incidence", ["ray", "axis"])
@pytest.mark.parametrize("theta_deg", [0.0, 25.0, 50.0, 75.0])
def test_incidence_factor_on_the_axis_is_cos_theta(incidence: str, theta_deg: float) -> None:
    """A cell on the jet axis at distance l, its normal theta off the jet: the layer rate
    is Q cos(theta) / (2 pi sigma_eff(l)^2) in both incidence modes."""
    theta = math.radians(theta_deg)
    model = no_rebound(incidence=incidence)
    jet = np.array([-1.0, 0.0, 0.0])
    normal = np.array([math.cos(theta), math.sin(theta), 0.0])
    deposition = Deposition(single_cell(normal), model)
    rate = deposition.rate(-1.7 * jet, jet, flow_m3s=0.006)
    sigma = float(model.sigma_effective_m(1.7))
    assert rate.thickness_m[0] == pytest.approx(0.006 * math.cos(theta) / (2 * math.pi * sigma**2), rel=1e-13)


@pytest.mark.parametrize("theta_deg", [20.0, 35.0, 45.0])
def test_tilted_wall_receives_the_jet_once_with_ray_incidence(theta_deg: float) -> None:
    """Ray incidence: a wall tilted by theta receives the whole jet (less the cut-off
    tail); the axis incidence of process.md receives about 1 + (sigma/l)^2 tan^2 theta."""
    theta = math.radians(theta_deg)
    cells = flat_wall(width_m=9.0, height_m=3.0, cell_m=0.02, normal=(1.0, 0.0, 0.0))
    jet = np.array([-math.cos(theta), math.sin(theta), 0.0])
    position = np.array([1.5, -1.5 * math.tan(theta), 0.0])  # the axis meets the wall at 0
    received = {}
    for incidence in ("ray", "axis"):
        model = no_rebound(incidence=incidence)
        received[incidence] = Deposition(cells, model).rate(position, jet, flow_m3s=1.0).on_wall_m3
    assert received["ray"] == pytest.approx(1.0 - TAIL, abs=2e-5)
    excess = SprayModel().effective_spread ** 2 * math.tan(theta) ** 2
    assert received["axis"] / (1.0 - TAIL) - 1.0 == pytest.approx(excess, rel=0.2)


def test_nothing_behind_the_nozzle_or_facing_away() -> None:
    model = no_rebound()
    cells = WallCells(
        centres=np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]),
        normals=np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]),
        areas=np.full(3, 1e-4),
    )
    rate = Deposition(cells, model).rate([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], flow_m3s=1.0)
    # cell 0 is behind the nozzle, cell 2 faces away; cell 1 faces the nozzle
    assert rate.thickness_m[0] == 0.0 and rate.thickness_m[2] == 0.0 and rate.thickness_m[1] > 0.0


def test_max_distance() -> None:
    cells = square_wall()
    near = Deposition(cells, no_rebound(max_distance_m=2.0)).rate([1.9, 0, 0], [-1.0, 0, 0], flow_m3s=1.0)
    far = Deposition(cells, no_rebound(max_distance_m=2.0)).rate([2.1, 0, 0], [-1.0, 0, 0], flow_m3s=1.0)
    assert near.on_wall_m3 > 0.99 and far.on_wall_m3 == 0.0 and far.overspray_m3 == 1.0


# -- rebound -------------------------------------------------------------------------------

CURVE = ReboundCurve()


def test_rebound_at_the_published_figures() -> None:
    square, ideal = 1.0, 1.5
    assert float(CURVE.fraction(square, ideal, 0.0)) == pytest.approx(0.225)  # walls 15-30 %
    assert float(CURVE.fraction(square, ideal, -1.0)) == pytest.approx(0.375)  # overhead 25-50 %
    assert float(CURVE.fraction(square, ideal, 1.0)) == pytest.approx(0.10)  # floors 5-15 %
    # vendor: below about 70 deg incidence (20 deg from the normal) rebound climbs to 30-50 %
    assert float(CURVE.fraction(math.cos(math.radians(20.0)), ideal, 0.0)) == pytest.approx(0.225)
    at_45 = float(CURVE.fraction(math.cos(math.radians(45.0)), ideal, 0.0))
    assert at_45 == pytest.approx(0.40) and 0.30 <= at_45 <= 0.50
    # the recommended distance 1-2 m has no distance term; outside it rebound rises
    assert float(CURVE.fraction(square, 1.0, 0.0)) == float(CURVE.fraction(square, 2.0, 0.0)) == 0.225
    assert float(CURVE.fraction(square, 0.5, 0.0)) == pytest.approx(0.225 + 0.075)
    assert float(CURVE.fraction(square, 3.0, 0.0)) == pytest.approx(0.225 + 0.15)
    # the shoulder (45 deg up the wall) blends wall and overhead
    n_up = -math.sqrt(0.5)
    assert float(CURVE.fraction(square, ideal, n_up)) == pytest.approx((1 + n_up) * 0.225 - n_up * 0.375)


@PROPERTY
@given(
    cos_theta=st.floats(-1.0, 1.0),
    distance=st.floats(0.0, 20.0),
    normal_up=st.floats(-1.0, 1.0),
    step=st.floats(0.0, 1.0),
)
def test_rebound_in_range_and_monotonic(
    cos_theta: float, distance: float, normal_up: float, step: float
) -> None:
    value = float(CURVE.fraction(cos_theta, distance, normal_up))
    assert 0.0 <= value <= CURVE.maximum < 1.0
    # more oblique: not less rebound
    assert float(CURVE.fraction(max(cos_theta - step, -1.0), distance, normal_up)) >= value
    # further from the recommended band: not less rebound
    if distance >= CURVE.far_m:
        assert float(CURVE.fraction(cos_theta, distance + step, normal_up)) >= value
    if distance <= CURVE.near_m:
        assert float(CURVE.fraction(cos_theta, max(distance - step, 0.0), normal_up)) >= value
    # from the floor up the wall to the crown (normal_up from +1 to -1): not less rebound
    assert float(CURVE.fraction(cos_theta, distance, max(normal_up - step, -1.0))) >= value


def test_rebound_is_clipped_below_one() -> None:
    steep = ReboundCurve(overhead=0.9, reference_extra=0.9, far_slope_per_m=10.0, maximum=0.97)
    assert float(steep.fraction(0.0, 10.0, -1.0)) == 0.97
    assert float(ReboundCurve.zero().fraction(0.1, 0.2, -1.0)) == 0.0


def test_rebound_in_the_deposit_matches_the_curve() -> None:
    """One cell, known geometry: thickness / arriving layer = 1 - R of the curve."""
    theta = math.radians(50.0)
    normal = np.array([0.0, math.sin(theta), -math.cos(theta)])  # a ceiling tilted by 50 deg
    cells = single_cell(normal)
    jet = np.array([0.0, 0.0, 1.0])
    deposit = Deposition(cells, SprayModel()).rate([0.0, 0.0, -2.6], jet, flow_m3s=1.0)
    free = Deposition(cells, no_rebound()).rate([0.0, 0.0, -2.6], jet, flow_m3s=1.0)
    expected = float(CURVE.fraction(math.cos(theta), 2.6, normal[2]))
    assert 1.0 - deposit.thickness_m[0] / free.thickness_m[0] == pytest.approx(expected, rel=1e-12)
    assert deposit.rebound_share == pytest.approx(expected, rel=1e-12)


# -- parameters ----------------------------------------------------------------------------


def test_model_from_robot(robot: sprayarm.Robot) -> None:
    model = SprayModel.from_robot(robot, sigma0_m=0.12)
    assert robot.circling is not None
    assert model.circling_frequency_hz == robot.circling.frequency_hz == 1.0
    assert model.cone_half_angle_rad == pytest.approx(math.radians(6.5))
    assert model.sigma0_m == 0.12


@pytest.mark.parametrize(
    ("options", "named"),
    [
        ({"sigma0_m": -0.1}, "sigma0_m"),
        ({"l0_m": math.nan}, "l0_m"),
        ({"cutoff_sigmas": 0.0}, "cutoff_sigmas"),
        ({"circling": "wobble"}, "circling"),
        ({"incidence": "normal"}, "incidence"),
        ({"cone_half_angle_rad": 1.0}, "cone_half_angle_rad"),
        ({"max_distance_m": 0.0}, "max_distance_m"),
        ({"up": (0.0, 0.0, 2.0)}, "up"),
    ],
)
def test_bad_model_parameters(options: dict[str, object], named: str) -> None:
    with pytest.raises(sprayarm.InputError, match=named):
        SprayModel(**options)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("options", "named"),
    [
        ({"wall": 1.2}, "wall"),
        ({"maximum": 1.0}, "maximum"),
        ({"knee_rad": 1.0, "reference_rad": 0.5}, "knee_rad"),
        ({"near_m": 2.5}, "near_m"),
        ({"far_slope_per_m": -1.0}, "far_slope_per_m"),
    ],
)
def test_bad_rebound_parameters(options: dict[str, float], named: str) -> None:
    with pytest.raises(sprayarm.InputError, match=named):
        ReboundCurve(**options)


def test_reference_rates_match_the_kernel_for_one_pose() -> None:
    cells = square_wall(cell_m=0.04)
    model = SprayModel()
    jet = np.array([-0.9, 0.3, 0.2]) / np.linalg.norm([-0.9, 0.3, 0.2])
    kernel = Deposition(cells, model).rate([1.2, 0.1, -0.3], jet, flow_m3s=0.005)
    plain = reference.rates(cells, model, [1.2, 0.1, -0.3], jet, 0.005)
    assert np.abs(kernel.thickness_m - plain.thickness_m_s).max() <= 1e-12 * plain.thickness_m_s.max()
