"""The closed form of process.md: a raster with line spacing s at speed v over a flat wall
lays (1 - R) Q / (v s) with a ripple of 2 exp(-2 pi^2 sigma^2 / s^2) across the lines,
checked on the interior of the patch (more than 6 sigma from the ends of the path)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sprayarm.spray import (
    Deposition,
    ReboundCurve,
    SprayModel,
    WallCells,
    flat_wall,
    raster_mean_layer_m,
    raster_ripple,
)

FLOW = 25.0 / 3600.0  # [m^3/s]
SPEED = 0.5  # [m/s]
DT = 0.01  # [s]: 5 mm between deposits along a line
STAND_OFF = 1.5  # [m]
REACH = 1.6  # the path covers y, z in [-REACH, REACH]; the wall is 0.8 m square


def raster(spacing: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Horizontal lines (along y) at heights -REACH + k s, the pump off on the jump to the
    next line: positions, jets (T, 3), pump_on (T,); the lines' first height."""
    along = np.arange(-REACH, REACH + 1e-9, SPEED * DT)
    heights = np.arange(-REACH, REACH + 1e-9, spacing)
    positions = np.concatenate(
        [np.column_stack([np.full(len(along), STAND_OFF), along, np.full(len(along), z)]) for z in heights]
    )
    pump = np.ones(len(positions), dtype=bool)
    pump[:: len(along)] = False  # the first sample of each line: the nozzle has just jumped
    return positions, np.tile([-1.0, 0.0, 0.0], (len(positions), 1)), pump


def wall() -> WallCells:
    return flat_wall(width_m=0.8, height_m=0.8, cell_m=0.01, normal=(1.0, 0.0, 0.0))


def first_harmonic(cells: WallCells, thickness: np.ndarray, spacing: float) -> tuple[float, float]:
    """(mean, relative amplitude of the first cos term across the lines) by least squares
    over two harmonics (the window is not a whole number of periods)."""
    z = cells.centres[:, 2] + REACH  # a line at z = 0 of this coordinate
    wave = 2.0 * math.pi / spacing
    basis = np.column_stack(
        [np.ones_like(z), np.cos(wave * z), np.sin(wave * z), np.cos(2 * wave * z), np.sin(2 * wave * z)]
    )
    mean, cosine, sine, _, _ = np.linalg.lstsq(basis, thickness, rcond=None)[0]
    assert abs(sine) <= 1e-6 * mean  # the ripple is in phase with the lines
    return float(mean), float(cosine / mean)


CONSTANT_REBOUND = ReboundCurve(reference_extra=0.0)  # R = 22.5 % on a wall, in the 1-2 m band


@pytest.mark.parametrize("spacing_sigmas", [1.5, 2.0, 2.5])
def test_raster_mean_layer_and_ripple(spacing_sigmas: float) -> None:
    model = SprayModel(rebound=CONSTANT_REBOUND, cutoff_sigmas=6.0)  # tail exp(-18)
    sigma = float(model.sigma_effective_m(STAND_OFF))
    spacing = spacing_sigmas * sigma
    cells = wall()
    positions, jets, pump = raster(spacing)
    result = Deposition(cells, model).spray(positions, jets, pump, FLOW, DT)
    mean, ripple = first_harmonic(cells, result.thickness_m, spacing)
    expected = raster_mean_layer_m(flow_m3s=FLOW, speed_m_s=SPEED, spacing_m=spacing, rebound=0.225)
    assert mean == pytest.approx(expected, rel=1e-6)
    assert ripple == pytest.approx(raster_ripple(sigma_m=sigma, spacing_m=spacing), rel=1e-3)
    assert result.rebound_share == pytest.approx(0.225, rel=1e-12)
    # peak to peak: the higher harmonics, 2 exp(-8 pi^2 sigma^2 / s^2), are below 1e-5
    spread = (result.thickness_m.max() - result.thickness_m.min()) / (2.0 * mean)
    assert spread == pytest.approx(raster_ripple(sigma_m=sigma, spacing_m=spacing), rel=2e-2, abs=2e-5)


def test_raster_with_the_default_model() -> None:
    """Cut-off at 4 sigma (the jet's tail exp(-8) is overspray) and the default rebound
    curve (a little more rebound at the footprint's edge, whose rays meet the wall beyond
    20 deg): the layer is within 0.5 % of the closed form, the ripple within 5 %."""
    model = SprayModel()
    sigma = float(model.sigma_effective_m(STAND_OFF))
    spacing = 2.0 * sigma
    cells = wall()
    positions, jets, pump = raster(spacing)
    result = Deposition(cells, model).spray(positions, jets, pump, FLOW, DT, stride=2)
    mean, ripple = first_harmonic(cells, result.thickness_m, spacing)
    rebound = model.rebound.wall
    assert mean == pytest.approx(
        raster_mean_layer_m(flow_m3s=FLOW, speed_m_s=SPEED, spacing_m=spacing, rebound=rebound), rel=5e-3
    )
    assert mean < raster_mean_layer_m(flow_m3s=FLOW, speed_m_s=SPEED, spacing_m=spacing, rebound=rebound)
    assert ripple == pytest.approx(raster_ripple(sigma_m=sigma, spacing_m=spacing), rel=5e-2)


def test_closed_form_helpers() -> None:
    assert raster_mean_layer_m(flow_m3s=0.01, speed_m_s=0.5, spacing_m=0.2, rebound=0.2) == pytest.approx(
        0.08
    )
    assert raster_ripple(sigma_m=0.15, spacing_m=0.3) == pytest.approx(2 * math.exp(-0.5 * math.pi**2))
