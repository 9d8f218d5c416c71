"""The wall model from scans: fit, unknown cells, queries against an exact cylinder."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sprayarm.errors import InputError
from sprayarm.tunnel.wall_model import WallGrid, fit_wall

GRID = WallGrid(7.0, 9.0, 20, -1.2, 1.2, 48, centre_y_m=0.0, centre_z_m=2.2)
RADIUS = 5.25


def cylinder_points(count: int, seed: int = 0, noise: float = 0.0, radius=RADIUS) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = rng.uniform(7.0, 9.0, count)
    a = rng.uniform(-1.2, 1.2, count)
    r = (radius(x, a) if callable(radius) else radius) + rng.normal(0.0, noise, count)
    return np.column_stack([x, r * np.sin(a), 2.2 + r * np.cos(a)])


def test_fit_recovers_a_noisy_cylinder() -> None:
    """36,100 points (100 scans of 361, about 38 per cell) with 10 mm noise: every cell
    known, each cell's radius within 10 mm (about 6 sigma of a mean of 38), 2 mm on
    average, the rms residual near the noise."""
    model = fit_wall(cylinder_points(36_100, noise=0.01), GRID)
    assert model.covered_fraction == 1.0
    assert np.nanmax(np.abs(model.radius_m - RADIUS)) < 10e-3
    assert np.nanmean(np.abs(model.radius_m - RADIUS)) < 2e-3
    assert np.nanmedian(model.rms_m) == pytest.approx(0.01, rel=0.3)


def test_outliers_are_dropped() -> None:
    """A tenth of the points 0.5 m short (dust, the boom): the fit ignores them."""
    points = cylinder_points(20_000, noise=0.005)
    dust = cylinder_points(2_000, seed=1, radius=RADIUS - 0.5)
    model = fit_wall(np.vstack([points, dust]), GRID)
    assert np.nanmax(np.abs(model.radius_m - RADIUS)) < 5e-3


def test_cells_without_data_stay_unknown() -> None:
    """A hole in the scan and invalid returns (NaN, inf): those cells are NaN and every
    query there answers unknown, never 0 and never a guess."""
    points = cylinder_points(30_000)
    hole = (
        (points[:, 0] > 7.8)
        & (points[:, 0] < 8.3)
        & (np.abs(np.arctan2(points[:, 1], points[:, 2] - 2.2)) < 0.2)
    )
    invalid = np.array([[np.nan, 0, 0], [8.0, np.inf, 3.0], [8.0, 0.0, np.nan]])
    model = fit_wall(np.vstack([points[~hole], invalid]), GRID)
    assert 0.9 < model.covered_fraction < 1.0
    assert np.isnan(model.radius_m[~model.coverage]).all()
    assert model.surface(8.05, 0.0) is None
    hit = model.jet(np.array([8.05, 0.0, 6.0]), np.array([0.0, 0.0, 1.0]))
    assert math.isnan(hit.distance_m)
    assert model.surface(7.3, 0.8) is not None


def test_queries_match_the_exact_cylinder() -> None:
    """Surface point, inward normal and the distance along a jet agree with the exact
    cylinder to within the fit error (a few mm; the normal, from the slopes of a noisy
    fit, within 15 mrad)."""
    model = fit_wall(cylinder_points(40_000, noise=0.002), GRID)
    rng = np.random.default_rng(3)
    for _ in range(200):
        x, a = rng.uniform(7.2, 8.8), rng.uniform(-1.0, 1.0)
        surface = model.surface(x, a)
        assert surface is not None
        point, normal = surface
        exact = np.array([x, RADIUS * math.sin(a), 2.2 + RADIUS * math.cos(a)])
        assert np.linalg.norm(point - exact) < 3e-3
        assert np.linalg.norm(normal + np.array([0.0, math.sin(a), math.cos(a)])) < 15e-3
        nozzle = np.array([x, 3.75 * math.sin(a), 2.2 + 3.75 * math.cos(a)])
        hit = model.jet(nozzle, np.array([0.0, math.sin(a), math.cos(a)]))
        assert hit.distance_m == pytest.approx(1.5, abs=3e-3)
        assert hit.incidence_rad < 15e-3
    closest = model.closest_point([8.0, 1.0, 4.0])
    assert closest is not None


def test_oblique_jet_and_rough_wall() -> None:
    """A wall with 0.2 m bumps: the jet distance solves |p + t d - axis| = r(x, theta)."""

    def bumpy(x: np.ndarray, a: np.ndarray) -> np.ndarray:
        return RADIUS + 0.2 * np.sin(2.0 * x) * np.cos(3.0 * a)

    model = fit_wall(cylinder_points(200_000, radius=bumpy), WallGrid(7.0, 9.0, 80, -1.2, 1.2, 160))
    nozzle = np.array([8.0, 0.5, 5.5])
    direction = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])
    hit = model.jet(nozzle, direction)
    p = nozzle + hit.distance_m * direction
    a = math.atan2(p[1], p[2] - 2.2)
    assert math.hypot(p[1], p[2] - 2.2) == pytest.approx(float(bumpy(np.array(p[0]), np.array(a))), abs=5e-3)


def test_bad_input() -> None:
    """Wrong shapes, bad grids and options raise InputError naming the value."""
    with pytest.raises(InputError, match="points"):
        fit_wall(np.zeros((4, 2)), GRID)
    with pytest.raises(InputError, match="station_from_m"):
        WallGrid(9.0, 7.0, 10, -1.0, 1.0, 10)
    with pytest.raises(InputError, match="angle_cells"):
        WallGrid(7.0, 9.0, 10, -1.0, 1.0, 0)
    with pytest.raises(InputError, match="outlier_m"):
        fit_wall(cylinder_points(100), GRID, outlier_m=-1.0)
    model = fit_wall(cylinder_points(1000), GRID)
    with pytest.raises(InputError, match="direction"):
        model.jet([8.0, 0.0, 4.0], [0.0, 0.0, 0.0])


def test_a_model_with_the_wrong_shape_or_a_bad_range_is_refused() -> None:
    """WallModel checks its arrays against its grid (the kernels do not check bounds);
    jet's max_range_m must be a finite distance > 0; too many cells are refused."""
    from sprayarm.tunnel.wall_model import WallModel

    small = np.full((4, 4), 5.0)
    with pytest.raises(InputError, match="radius_m: shape"):
        WallModel(GRID, small, np.zeros((4, 4), dtype=np.int64), small)
    model = fit_wall(cylinder_points(20_000), GRID)
    for bad in (math.nan, -1.0, None):
        with pytest.raises(InputError, match="max_range_m"):
            model.jet([8.0, 0.0, 2.2], [0.0, 0.0, 1.0], max_range_m=bad)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="at most"):
        WallGrid(0.0, 100.0, 100_000, -1.0, 1.0, 100)
