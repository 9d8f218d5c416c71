"""Deposition over time series: the mass balance (hypothesis over random poses), a
footprint over the wall's edge, pump off, the kernel against the NumPy reference, blocks
of samples (stride), explicit against effective circling, the tree, and input checks."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import special

import sprayarm
from sprayarm.spray import (
    Deposition,
    ReboundCurve,
    SprayModel,
    SprayResult,
    WallCells,
    cylinder_patch,
    flat_wall,
    kernels,
    reference,
    triangle_cells,
)
from sprayarm.spray._tree import build_tree

PROPERTY = settings(max_examples=150, deadline=None, derandomize=True, database=None)
SEED = 20240704
FLOW = 25.0 / 3600.0  # 25 m^3/h [m^3/s]
RADIUS = 5.25  # tunnel radius [m]
AXIS_Z = 2.2  # tunnel axis height [m]
TAIL = math.exp(-8.0)


@functools.cache
def tunnel_patch() -> WallCells:
    """A 3 m long piece of a circular tunnel from the wall over the crown."""
    return cylinder_patch(
        radius_m=RADIUS, length_m=3.0, arc_from_rad=0.4, arc_to_rad=2.2, cell_m=0.04, axis_z_m=AXIS_Z
    )


@functools.cache
def tunnel_deposition(circling: str = "effective", incidence: str = "ray") -> Deposition:
    return Deposition(tunnel_patch(), SprayModel(circling=circling, incidence=incidence))  # type: ignore[arg-type]


def wall_point(x: float, phi: float) -> np.ndarray:
    return np.array([x, RADIUS * math.cos(phi), AXIS_Z + RADIUS * math.sin(phi)])


def inward(phi: float) -> np.ndarray:
    return -np.array([0.0, math.cos(phi), math.sin(phi)])


def unit(vector: np.ndarray) -> np.ndarray:
    return np.asarray(vector / np.linalg.norm(vector, axis=-1, keepdims=True))


def random_series(
    rng: np.random.Generator, count: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Poses 0.8-2.5 m from the patch (some beyond its ends and edges), jets up to 40 deg
    off the wall normal, the pump on and off, the flow varying."""
    x = rng.uniform(-0.5, 3.5, count)
    phi = rng.uniform(0.2, 2.4, count)
    stand_off = rng.uniform(0.8, 2.5, count)
    targets = np.array([wall_point(a, b) for a, b in zip(x, phi, strict=True)])
    outward = -np.array([inward(b) for b in phi])
    jets = unit(outward + rng.normal(0.0, 0.35, (count, 3)))
    positions = targets - stand_off[:, None] * outward
    pump = rng.random(count) < 0.8
    flow = rng.uniform(0.0, 2.0 * FLOW, count)
    return positions, jets, pump, flow


def assert_balanced(result: SprayResult, areas: np.ndarray) -> None:
    scale = result.sprayed_m3
    assert abs(result.balance_m3) <= 1e-14 * scale
    assert float(result.thickness_m @ areas) == pytest.approx(result.on_wall_m3, rel=1e-12, abs=1e-300)
    assert result.on_wall_m3 >= 0.0 and result.rebound_m3 >= 0.0
    # ray incidence: the jet is never over-counted (only the cut-off tail's rounding)
    assert result.overspray_m3 >= -1e-4 * scale


# -- mass balance -------------------------------------------------------------------------


@PROPERTY
@given(seed=st.integers(0, 2**32 - 1), count=st.integers(1, 40), stride=st.integers(1, 7))
def test_mass_balance_over_random_poses(seed: int, count: int, stride: int) -> None:
    rng = np.random.default_rng(seed)
    positions, jets, pump, flow = random_series(rng, count)
    deposition = tunnel_deposition()
    result = deposition.spray(positions, jets, pump, flow, 0.01, stride=stride)
    assert result.sprayed_m3 == pytest.approx(float(np.sum(pump * flow)) * 0.01, rel=1e-12, abs=1e-300)
    assert_balanced(result, deposition.cells.areas)
    reached = result.on_wall_m3 + result.rebound_m3
    assert result.rebound_m3 <= deposition.model.rebound.maximum * reached + 1e-300


def test_footprint_straddling_the_edge_of_the_wall() -> None:
    """Jet axis on the wall's edge, square to it: half of the footprint lands."""
    cells = flat_wall(width_m=3.0, height_m=3.0, cell_m=0.02, normal=(1.0, 0.0, 0.0))
    model = SprayModel(rebound=ReboundCurve.zero())
    deposition = Deposition(cells, model)
    edge = 1.5  # the wall spans y in [-1.5, 1.5]
    result = deposition.spray([[1.5, edge, 0.0]], [[-1.0, 0.0, 0.0]], True, FLOW, 1.0)
    assert result.on_wall_m3 == pytest.approx(0.5 * FLOW * (1.0 - TAIL), rel=1e-5)
    assert result.overspray_m3 == pytest.approx(0.5 * FLOW * (1.0 + TAIL), rel=1e-5)
    assert_balanced(result, cells.areas)
    # a sweep across the edge and off the wall, with rebound
    sweep = np.column_stack([np.full(200, 1.4), np.linspace(0.5, 2.8, 200), np.linspace(-0.3, 0.4, 200)])
    jets = np.tile(unit(np.array([-1.0, 0.2, 0.1])), (200, 1))
    result = Deposition(cells, SprayModel()).spray(sweep, jets, True, FLOW, 0.01)
    assert 0.0 < result.on_wall_m3 < result.sprayed_m3 and result.overspray_m3 > 0.3 * result.sprayed_m3
    assert_balanced(result, cells.areas)


def test_pump_off_deposits_nothing() -> None:
    rng = np.random.default_rng(SEED)
    positions, jets, _, flow = random_series(rng, 60)
    deposition = tunnel_deposition()
    off = deposition.spray(positions, jets, False, flow, 0.01)
    assert not off.thickness_m.any()
    assert off.sprayed_m3 == off.on_wall_m3 == off.rebound_m3 == off.overspray_m3 == 0.0
    pump = np.arange(60) < 25
    partly = deposition.spray(positions, jets, pump, flow, 0.01)
    first = deposition.spray(positions[:25], jets[:25], True, flow[:25], 0.01)
    np.testing.assert_array_equal(partly.thickness_m, first.thickness_m)
    assert partly.sprayed_m3 == first.sprayed_m3
    as_numbers = deposition.spray(positions, jets, pump.astype(float), flow, 0.01)  # 0.0 and 1.0
    np.testing.assert_array_equal(as_numbers.thickness_m, partly.thickness_m)
    # flow 0 with the pump on places nothing either
    assert not deposition.spray(positions, jets, True, 0.0, 0.01).thickness_m.any()


def test_results_accumulate_with_start() -> None:
    rng = np.random.default_rng(SEED + 1)
    positions, jets, pump, flow = random_series(rng, 30)
    deposition = tunnel_deposition()
    whole = deposition.spray(positions, jets, pump, flow, 0.01)
    first = deposition.spray(positions[:12], jets[:12], pump[:12], flow[:12], 0.01)
    both = deposition.spray(positions[12:], jets[12:], pump[12:], flow[12:], 0.01, t0_s=0.12, start=first)
    np.testing.assert_allclose(both.thickness_m, whole.thickness_m, rtol=1e-14, atol=0.0)
    assert both.sprayed_m3 == pytest.approx(whole.sprayed_m3, rel=1e-14)
    assert both.overspray_m3 == pytest.approx(whole.overspray_m3, rel=1e-12)


# -- kernel against the reference ---------------------------------------------------------


@pytest.mark.parametrize("circling", ["effective", "explicit", "none"])
@pytest.mark.parametrize("incidence", ["ray", "axis"])
@pytest.mark.parametrize("stride", [1, 4])
def test_kernel_matches_the_numpy_reference(circling: str, incidence: str, stride: int) -> None:
    rng = np.random.default_rng(SEED + stride)
    positions, jets, pump, flow = random_series(rng, 48)
    deposition = tunnel_deposition(circling, incidence)
    kernel = deposition.spray(positions, jets, pump, flow, 0.01, stride=stride, t0_s=0.37)
    plain = reference.spray(
        deposition.cells, deposition.model, positions, jets, pump, flow, 0.01, stride=stride, t0_s=0.37
    )
    assert kernel.thickness_m.max() > 0.0
    assert np.abs(kernel.thickness_m - plain.thickness_m).max() <= 1e-12 * plain.thickness_m.max()
    for name in ("sprayed_m3", "on_wall_m3", "rebound_m3", "overspray_m3"):
        assert getattr(kernel, name) == pytest.approx(
            getattr(plain, name), rel=1e-12, abs=1e-12 * plain.sprayed_m3
        )


def test_explicit_circling_jets_match_the_reference() -> None:
    model = SprayModel(circling="explicit")
    rng = np.random.default_rng(SEED)
    jets = unit(rng.normal(size=(50, 3)))
    jets[0] = [0.0, 0.0, 1.0]  # the other reference axis
    times = rng.uniform(0.0, 10.0, 50)
    circled = reference.circled_jets(jets, times, model)
    tilt = model.cone_half_angle_rad
    for jet, time, expected in zip(jets, times, circled, strict=True):
        angle = 2 * math.pi * model.circling_frequency_hz * time
        got = np.array(kernels.circled_jet(*jet, angle, math.cos(tilt), math.sin(tilt)))  # type: ignore[call-arg]
        np.testing.assert_allclose(got, expected, rtol=0.0, atol=1e-14)
        assert float(got @ jet) == pytest.approx(math.cos(tilt), abs=1e-14)
        assert np.linalg.norm(got) == pytest.approx(1.0, abs=1e-14)


# -- blocks and circling -------------------------------------------------------------------


def sweep(count: int, dt: float, speed: float) -> tuple[np.ndarray, np.ndarray]:
    """A straight pass along the tunnel 1.5 m from the wall at phi = 1.2."""
    x = -0.2 + speed * dt * np.arange(count)
    targets = np.array([wall_point(a, 1.2) for a in x])
    jets = np.tile(-inward(1.2), (count, 1))
    return targets - 1.5 * jets, jets


def test_stride_places_the_same_volume_nearly_in_the_same_place() -> None:
    positions, jets = sweep(3000, 0.001, 1.0)  # 3 s at 1 kHz, 1 m/s
    deposition = tunnel_deposition()
    fine = deposition.spray(positions, jets, True, FLOW, 0.001)
    coarse = deposition.spray(positions, jets, True, FLOW, 0.001, stride=10)
    assert coarse.sprayed_m3 == pytest.approx(fine.sprayed_m3, rel=1e-13)
    assert coarse.on_wall_m3 == pytest.approx(fine.on_wall_m3, rel=1e-3)  # half a sample off
    difference = np.abs(coarse.thickness_m - fine.thickness_m)
    assert difference.max() <= 2e-3 * fine.thickness_m.max()  # the ends of the pass
    middle = np.abs(deposition.cells.centres[:, 0] - 1.3) < 0.5
    assert difference[middle].max() <= 2e-5 * fine.thickness_m.max()


def ring_profile(z: np.ndarray, sigma: float, rho: float) -> np.ndarray:
    """Cross profile [1/m] of a Gaussian (sigma) whose centre runs around a circle of
    radius rho: the circle's marginal (arcsine) convolved with the Gaussian."""
    angles = np.linspace(0.0, 2.0 * math.pi, 2000, endpoint=False)
    offsets = z[:, None] - rho * np.cos(angles)
    return np.asarray(
        np.mean(np.exp(-0.5 * (offsets / sigma) ** 2), axis=1) / (math.sqrt(2 * math.pi) * sigma)
    )


def test_explicit_circling_against_the_effective_footprint() -> None:
    """One slow pass (100 mm per revolution, the manual technique): the circling jet lays
    the ring-convolved profile, the effective model the Gaussian of the same mass and
    variance (they differ by about 5 % of the peak); over a raster at s = 2 sigma_eff both
    lay the mean, with the ripple of their own footprints."""
    cells = flat_wall(width_m=2.4, height_m=2.4, cell_m=0.02, normal=(1.0, 0.0, 0.0))
    effective = SprayModel(rebound=ReboundCurve.zero(), cutoff_sigmas=6.0)
    explicit = SprayModel(rebound=ReboundCurve.zero(), cutoff_sigmas=6.0, circling="explicit")
    count, dt, speed = 2400, 0.01, 0.1  # 24 s at 0.1 m/s: y from -1.2 to 1.2
    passes = np.column_stack([np.full(count, 1.5), -1.2 + speed * dt * np.arange(count), np.zeros(count)])
    jets = np.tile([-1.0, 0.0, 0.0], (count, 1))
    smooth = Deposition(cells, effective).spray(passes, jets, True, FLOW, dt)
    circled = Deposition(cells, explicit).spray(passes, jets, True, FLOW, dt)
    middle = np.abs(cells.centres[:, 1]) < 0.3
    z = cells.centres[middle, 2]
    sigma, rho = 0.15, float(explicit.circling_radius_m(1.5))
    sigma_eff = float(effective.sigma_effective_m(1.5))
    gaussian = FLOW / speed * np.exp(-0.5 * (z / sigma_eff) ** 2) / (math.sqrt(2 * math.pi) * sigma_eff)
    ring = FLOW / speed * ring_profile(z, sigma, rho)
    peak = gaussian.max()
    assert np.abs(smooth.thickness_m[middle] - gaussian).max() <= 1e-5 * peak
    assert np.abs(circled.thickness_m[middle] - ring).max() <= 0.01 * peak
    assert 0.04 * peak <= np.abs(ring - gaussian).max() <= 0.06 * peak

    spacing = 2.0 * sigma_eff
    lines = np.arange(-1.2, 1.2 + 1e-9, spacing)
    raster = np.concatenate([passes + np.array([0.0, 0.0, height]) for height in lines])
    jets = np.tile([-1.0, 0.0, 0.0], (len(raster), 1))
    smooth = Deposition(cells, effective).spray(raster, jets, True, FLOW, dt, stride=2)
    circled = Deposition(cells, explicit).spray(raster, jets, True, FLOW, dt, stride=2)
    inner = (np.abs(cells.centres[:, 1]) < 0.3) & (np.abs(cells.centres[:, 2]) < 0.3)
    mean = FLOW / (speed * spacing)
    # the first Fourier term across the lines: Gaussian exp(-k^2 sigma_eff^2 / 2); for the
    # circling jet the same term of its footprint averaged over a revolution, which the
    # thin-ring estimate exp(-k^2 sigma^2 / 2) J0(k rho) puts at -0.009: k rho = 2.8 is just
    # past J0's first zero, so the circling turns the ripple over, and there the term is so
    # steep that the tilted jet's 1 % wider footprint makes it -0.0053
    wave = 2.0 * math.pi / spacing
    z = cells.centres[inner, 2] - lines[0]
    basis = np.column_stack([np.ones_like(z), np.cos(wave * z), np.sin(wave * z)])
    smooth_fit = np.linalg.lstsq(basis, smooth.thickness_m[inner], rcond=None)[0]
    circled_fit = np.linalg.lstsq(basis, circled.thickness_m[inner], rcond=None)[0]
    assert smooth_fit[0] == pytest.approx(mean, rel=1e-6)
    assert circled_fit[0] == pytest.approx(mean, rel=1e-6)
    assert smooth_fit[1] / mean == pytest.approx(2.0 * math.exp(-0.5 * (wave * sigma_eff) ** 2), rel=1e-3)
    weight = cosine = 0.0
    for jet in reference.circled_jets(np.tile([-1.0, 0.0, 0.0], (64, 1)), np.arange(64) / 64.0, explicit):
        share = reference.rates(cells, explicit, [1.5, 0.0, 0.0], jet, 1.0).thickness_m_s * cells.areas
        weight += float(share.sum())
        cosine += float(share @ np.cos(wave * cells.centres[:, 2]))
    assert circled_fit[1] / mean == pytest.approx(2.0 * cosine / weight, rel=1e-3)
    thin_ring = math.exp(-0.5 * (wave * sigma) ** 2) * float(special.j0(wave * rho))
    assert thin_ring < cosine / weight < 0.0


# -- the tree -------------------------------------------------------------------------------


@pytest.mark.parametrize("leaf_size", [1, 5, 16])
def test_tree_holds_every_cell_once_within_its_spheres(leaf_size: int) -> None:
    rng = np.random.default_rng(SEED)
    centres = rng.normal(size=(1000, 3)) * [3.0, 1.0, 0.1]
    centres[:100] = centres[0]  # duplicates
    tree = build_tree(centres, leaf_size=leaf_size)
    np.testing.assert_array_equal(np.sort(tree.order), np.arange(1000))
    first_leaf = (len(tree.spheres) - 1) // 2
    sizes = tree.ranges[first_leaf:, 1] - tree.ranges[first_leaf:, 0]
    assert sizes.max() <= leaf_size and sizes.sum() == 1000
    for node in range(len(tree.spheres)):
        start, end = tree.ranges[node]
        points = centres[tree.order[start:end]]
        if len(points):
            distance = np.linalg.norm(points - tree.spheres[node, :3], axis=1)
            assert distance.max() <= tree.spheres[node, 3]
        if node < first_leaf:  # children split the parent's range
            assert tree.ranges[2 * node + 1, 0] == start and tree.ranges[2 * node + 2, 1] == end


# -- input checks -----------------------------------------------------------------------------


def good_series() -> dict[str, object]:
    return {
        "positions": np.zeros((4, 3)),
        "jets": np.tile([0.0, 1.0, 0.0], (4, 1)),
        "pump_on": True,
        "flow_m3s": FLOW,
        "dt_s": 0.01,
    }


@pytest.mark.parametrize(
    ("name", "value", "named"),
    [
        ("positions", np.array([[0.0, 0.0, 0.0], [math.nan, 0.0, 0.0], [0.0] * 3, [0.0] * 3]), "positions"),
        ("positions", np.zeros((4, 2)), "positions"),
        ("jets", np.tile([0.0, 1.1, 0.0], (4, 1)), r"jets: rows \[0, 1, 2, 3\] have lengths \[1.1"),
        ("jets", np.tile([0.0, math.inf, 0.0], (4, 1)), "jets"),
        ("jets", np.tile([0.0, 1.0, 0.0], (3, 1)), "jets: 3 rows for 4"),
        ("flow_m3s", np.array([FLOW, -0.002, FLOW, FLOW]), r"flow_m3s: entries \[1\] are \[-0.002\]"),
        ("flow_m3s", math.nan, "flow_m3s"),
        ("pump_on", np.array([1.0, 0.5, 0.0, 1.0]), "pump_on"),
        ("pump_on", np.array([1.0, math.nan, 0.0, 1.0]), "pump_on"),
        ("dt_s", 0.0, "dt_s: 0.0"),
        ("dt_s", math.inf, "dt_s"),
    ],
)
def test_bad_series_raises_input_error(name: str, value: object, named: str) -> None:
    arguments = good_series()
    arguments[name] = value
    with pytest.raises(sprayarm.InputError, match=named):
        tunnel_deposition().spray(**arguments)  # type: ignore[arg-type]


def test_bad_options_raise_input_error() -> None:
    deposition = tunnel_deposition()
    with pytest.raises(sprayarm.InputError, match="stride: 0"):
        deposition.spray(**good_series(), stride=0)  # type: ignore[arg-type]
    with pytest.raises(sprayarm.InputError, match="t0_s"):
        deposition.spray(**good_series(), t0_s=math.nan)  # type: ignore[arg-type]
    other = SprayResult(np.zeros(3), 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(sprayarm.InputError, match="start: a result of 3 cells"):
        deposition.spray(**good_series(), start=other)  # type: ignore[arg-type]
    with pytest.raises(sprayarm.InputError, match="leaf_size"):
        Deposition(tunnel_patch(), leaf_size=0)
    with pytest.raises(sprayarm.InputError, match="flow_m3s"):
        deposition.rate([0.0, 0.0, 0.0], [0.0, 1.0, 0.0], flow_m3s=-1.0)


@pytest.mark.parametrize(
    ("field", "value", "named"),
    [
        (
            "normals",
            np.array([[1.0, 0.0, 0.0], [0.0, 0.9, 0.0]]),
            r"normals: rows \[1\] have lengths \[0.9\]",
        ),
        ("normals", np.array([[1.0, 0.0, 0.0], [math.nan, 0.0, 0.0]]), "normals"),
        ("centres", np.array([[0.0, 0.0, 0.0], [0.0, math.inf, 0.0]]), "centres"),
        ("areas", np.array([1e-4, 0.0]), r"areas: entries \[1\] are \[0.0\]"),
        ("areas", np.array([1e-4, -1.0]), "areas"),
        ("areas", np.array([1e-4]), "areas"),
        ("grid_index", np.array([[0, 0], [0, 0]]), "grid_index: two cells"),
        ("grid_index", np.array([[0, 0], [-1, 0]]), "grid_index"),
    ],
)
def test_bad_cells_raise_input_error(field: str, value: np.ndarray, named: str) -> None:
    good: dict[str, object] = {
        "centres": np.zeros((2, 3)),
        "normals": np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
        "areas": np.array([1e-4, 1e-4]),
        "grid_index": None,
    }
    good[field] = value
    with pytest.raises(sprayarm.InputError, match=named):
        WallCells(**good)  # type: ignore[arg-type]


def test_cells_grid_and_stations() -> None:
    cells = cylinder_patch(radius_m=5.0, length_m=2.0, arc_from_rad=0.0, arc_to_rad=1.0, cell_m=0.1)
    assert cells.grid_shape == (20, 50)
    assert cells.total_area_m2 == pytest.approx(5.0 * 1.0 * 2.0, rel=1e-12)
    grid = cells.to_grid(cells.centres[:, 0])
    np.testing.assert_allclose(grid[:, 0], 0.05 + 0.1 * np.arange(20), rtol=1e-12)
    np.testing.assert_allclose(
        cells.stations(axis=(1.0, 0.0, 0.0), origin=(1.0, 0.0, 0.0)), cells.centres[:, 0] - 1
    )
    np.testing.assert_allclose(np.linalg.norm(cells.normals, axis=1), 1.0, rtol=0, atol=1e-15)
    with pytest.raises(sprayarm.InputError, match="grid_index"):
        WallCells(cells.centres, cells.normals, cells.areas).to_grid(np.zeros(cells.count))


def test_kernel_statuses_for_bad_calls() -> None:
    arrays = tunnel_deposition().arrays
    count = len(arrays.order)
    series = (np.zeros((3, 3)), np.tile([0.0, 1.0, 0.0], (3, 1)), np.ones(3), np.ones(3))

    def call(
        thickness: np.ndarray,
        totals: np.ndarray,
        *,
        dt: float = 0.01,
        stride: int = 1,
        jets: np.ndarray | None = None,
    ) -> int:
        positions, good_jets, pump, flow = series
        return int(
            kernels.deposit_series(
                *arrays,
                positions,
                good_jets if jets is None else jets,
                pump,
                flow,
                dt,
                0.0,
                stride,
                thickness,
                totals,
            )
        )

    assert call(np.zeros(count), np.zeros(4)) == kernels.OK
    assert call(np.zeros(count - 1), np.zeros(4)) == kernels.BAD_CELLS
    assert call(np.zeros(count), np.zeros(3)) == kernels.BAD_TOTALS
    assert call(np.zeros(count), np.zeros(4), dt=0.0) == kernels.BAD_DT
    assert call(np.zeros(count), np.zeros(4), stride=0) == kernels.BAD_STRIDE
    assert call(np.zeros(count), np.zeros(4), jets=np.zeros((2, 3))) == kernels.BAD_SERIES
    negative = (series[0], series[1], series[2], -series[3])
    assert int(kernels.deposit_series(*arrays, *negative, 0.01, 0.0, 1, np.zeros(count), np.zeros(4))) == (
        kernels.BAD_FLOW
    )
    bad_jets = np.tile([0.0, 1.01, 0.0], (3, 1))
    assert call(np.zeros(count), np.zeros(4), jets=bad_jets) == kernels.BAD_JET
    nan_jets = np.tile([0.0, 1.0, 0.0], (3, 1))
    nan_jets[2, 0] = math.nan
    thickness, totals = np.zeros(count), np.zeros(4)
    assert call(thickness, totals, jets=nan_jets) == kernels.NOT_FINITE
    assert not thickness.any() and not totals.any()  # checked before anything is added

    def step(position: np.ndarray, jet: np.ndarray, volume: float) -> int:
        return int(kernels.deposit_step(*arrays, position, jet, volume, 0.0, thickness, totals))

    up = np.array([0.0, 1.0, 0.0])
    assert step(np.zeros(2), up, 1.0) == kernels.BAD_SERIES
    assert step(np.array([0.0, math.inf, 0.0]), up, 1.0) == kernels.NOT_FINITE
    assert step(np.zeros(3), 2.0 * up, 1.0) == kernels.BAD_JET
    assert step(np.zeros(3), up, -1.0) == kernels.BAD_FLOW
    assert step(np.zeros(3), up, math.nan) == kernels.NOT_FINITE
    assert not thickness.any() and not totals.any()
    assert step(np.zeros(3), up, 1.0) == kernels.OK and totals[kernels.TOTAL_SPRAYED] == 1.0


def test_cells_from_triangles() -> None:
    """A unit square in the plane x = 0 as two triangles wound with +x normals."""
    vertices = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    cells = triangle_cells(vertices, faces)
    np.testing.assert_allclose(cells.areas, 0.5, rtol=1e-15)
    np.testing.assert_allclose(cells.normals, [[1.0, 0.0, 0.0]] * 2, atol=1e-15)
    np.testing.assert_allclose(cells.centres[0], [0.0, 2 / 3, 1 / 3], rtol=1e-15)
    np.testing.assert_allclose(triangle_cells(vertices, faces, flip_normals=True).normals, -cells.normals)
    with pytest.raises(sprayarm.InputError, match=r"faces: triangles \[1\] have no area"):
        triangle_cells(vertices, np.array([[0, 1, 2], [0, 1, 1]]))
    with pytest.raises(sprayarm.InputError, match="faces"):
        triangle_cells(vertices, np.array([[0, 1, 4]]))
