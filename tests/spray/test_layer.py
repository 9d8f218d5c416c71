"""The layer from two wall-model fits (sim.layer): projection on the normal, unknown
cells, the volume per tunnel metre and the zones on the same edges."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sprayarm.spray.layer import Selection, layer_figures, layer_warnings, measure_layer, measured_slope
from sprayarm.tunnel.wall_model import WallGrid, WallModel

GRID = WallGrid(7.0, 8.5, 15, 0.6, 1.4, 40, centre_y_m=0.0, centre_z_m=2.2)
AREA = Selection(7.0, 8.5, 0.6, 1.4)


def model(radius: np.ndarray) -> WallModel:
    counts = np.where(np.isfinite(radius), 20, 0).astype(np.int64)
    return WallModel(GRID, np.ascontiguousarray(radius), counts, np.where(np.isfinite(radius), 0.001, np.nan))


def test_uniform_layer_on_a_cylinder_and_volume_per_metre() -> None:
    """100 mm on a 5 m cylinder, area 7-8.5 m: 100 mm everywhere; the metres 7-8 and
    8-8.5 hold 0.1 m x 5 m x 0.8 rad per metre each (0.4 m^3/m), on the zones' edges."""
    before = np.full((15, 40), 5.0)
    layer = measure_layer(model(before), model(before - 0.1), AREA)
    assert layer.scanned_m == pytest.approx(np.full(600, 0.1))
    figures = layer_figures(layer, AREA, GRID, 0.1)
    bins = figures.volume_per_metre
    assert [(b.from_m, b.to_m) for b in bins] == [(7.0, 8.0), (8.0, 8.5)]
    # cells of the selected area: centres inside 0.6..1.4 rad (all 40) and 7..8.5 m
    for b in bins:
        assert b.m3_per_m == pytest.approx(0.1 * 5.0 * 0.8, rel=0.03)
    assert list(figures.zones) == ["selected area", "stations 7-8 m", "stations 8-8.5 m"]
    # one naming scheme: the whole area is figured like each zone, and serialised in one place
    assert figures.layer == figures.zones["selected area"]
    serialised = figures.as_dict()
    assert set(serialised["layer"]) == set(serialised["zones"]["stations 7-8 m"])
    assert serialised["layer"]["mean_mm"] == pytest.approx(100.0)


def test_a_hole_leaves_its_neighbours_measured_right() -> None:
    """A rock with a slope along the tunnel and one cell without data in the scan before
    (its rock 0.15 m off the column): the hole has no layer (NaN, never 0), and its
    neighbours read the 100 mm times the slope's cosine, as everywhere else."""
    x = GRID.station_from_m + 0.1 * (np.arange(15) + 0.5)
    before = np.tile((5.0 + 0.2 * (x - 7.0))[:, None], (1, 40))
    after = before - 0.1
    holed = before.copy()
    holed[7, 20] = np.nan
    layer = measure_layer(model(holed), model(after), AREA)
    grid_layer = layer.scanned_m.reshape(15, 40)
    assert math.isnan(grid_layer[7, 20])
    cosine = before / np.sqrt(before**2 * (1 + 0.2**2))
    expected = 0.1 * cosine
    for i, j in ((6, 20), (8, 20), (7, 19), (7, 21)):
        assert grid_layer[i, j] == pytest.approx(expected[i, j], rel=1e-9)


def test_measured_slope_never_uses_a_missing_cell() -> None:
    r = np.array([1.0, 2.0, np.nan, 4.0, 5.0])
    slope = measured_slope(r[None, :], 1.0, 1)[0]
    assert slope.tolist() == [1.0, 1.0, 0.0, 1.0, 1.0]


def test_a_swapped_pair_of_scans_is_warned_about() -> None:
    """Before and after swapped: the layer reads -100 mm over the whole area, a result no
    spraying gives; the warning says so. The right order gives no warning."""
    before = np.full((15, 40), 5.0)
    right = measure_layer(model(before), model(before - 0.1), AREA)
    swapped = measure_layer(model(before - 0.1), model(before), AREA)
    assert layer_warnings(right) == []
    (warning,) = layer_warnings(swapped)
    assert warning.startswith("the layer is mostly negative: are the scans before and after swapped?")
    assert "100 % of the measured area" in warning


def test_a_layer_negative_on_less_than_half_of_the_area_is_not_warned_about() -> None:
    """A fall of the wall (rock falling off between the scans) over 40 % of the columns:
    negative there, but not mostly; no warning."""
    before = np.full((15, 40), 5.0)
    after = before - 0.1
    after[:, :16] = before[:, :16] + 0.02  # 16 of 40 columns: 40 % of the area 20 mm below zero
    assert layer_warnings(measure_layer(model(before), model(after), AREA)) == []
    after[:, :24] = before[:, :24] + 0.02  # 60 %
    assert len(layer_warnings(measure_layer(model(before), model(after), AREA))) == 1


def test_scans_that_overlap_on_less_than_half_of_the_area_are_warned_about() -> None:
    before = np.full((15, 40), 5.0)
    after = before - 0.1
    after[:, :22] = np.nan  # the scan after misses 55 % of the area
    (warning,) = layer_warnings(measure_layer(model(before), model(after), AREA))
    assert warning.startswith("the scans before and after overlap on 45 % of the selected area")
    after[:, :18] = before[:, :18] - 0.1  # misses 10 %: overlap 90 %
    after[:, 18:22] = np.nan
    assert layer_warnings(measure_layer(model(before), model(after), AREA)) == []


def test_the_warnings_count_the_selected_area_only() -> None:
    """Outside the selected area the scans may disagree (the margin): no warning from there."""
    before = np.full((15, 40), 5.0)
    after = before - 0.1
    area = Selection(7.0, 8.5, 0.6, 1.0)  # the first 20 columns
    after[:, 20:] = before[:, 20:] + 0.1
    assert layer_warnings(measure_layer(model(before), model(after), area)) == []
