"""Thickness bookkeeping: zone statistics against the target with cells that have no data,
area weighting, the 10th percentile, and the concrete volume per tunnel metre."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import sprayarm
from sprayarm.spray import cylinder_patch, volume_per_metre, zone_statistics

PROPERTY = settings(max_examples=200, deadline=None, derandomize=True, database=None)
SEED = 20240705
TARGET = 0.10  # [m]


def test_zone_statistics_by_hand() -> None:
    thickness = np.array([0.05, 0.09, 0.10, 0.11, 0.12, 0.20])
    areas = np.full(6, 0.5)
    stats = zone_statistics(thickness, areas, target_m=TARGET)
    assert stats.cells == 6 and stats.no_data_cells == 0
    assert stats.area_m2 == 3.0 and stats.no_data_area_m2 == 0.0
    assert stats.mean_m == pytest.approx(np.mean(thickness), rel=1e-15)
    assert stats.min_m == 0.05
    assert stats.p10_m == 0.05  # 10 % of 6 cells: the first one
    # within 0.085 ... 0.115: 0.09, 0.10, 0.11
    assert stats.within_share == pytest.approx(0.5)
    assert stats.under_area_m2 == 0.5 and stats.over_area_m2 == 1.0


def test_cells_without_data_are_left_out() -> None:
    """NaN (or a no-data mask) neither counts as 0 nor as the full layer."""
    rng = np.random.default_rng(SEED)
    thickness = rng.uniform(0.06, 0.14, 400)
    areas = rng.uniform(0.5e-3, 2e-3, 400)
    missing = rng.random(400) < 0.3
    scanned = np.where(missing, math.nan, thickness)
    stats = zone_statistics(scanned, areas, target_m=TARGET)
    subset = zone_statistics(thickness[~missing], areas[~missing], target_m=TARGET)
    for name in ("mean_m", "min_m", "p10_m", "within_share", "under_area_m2", "over_area_m2", "area_m2"):
        assert getattr(stats, name) == pytest.approx(getattr(subset, name), rel=1e-14)
    assert stats.no_data_cells == int(missing.sum())
    assert stats.no_data_area_m2 == pytest.approx(float(areas[missing].sum()), rel=1e-14)
    assert stats.cells + stats.no_data_cells == 400
    as_zero = zone_statistics(np.where(missing, 0.0, thickness), areas, target_m=TARGET)
    as_full = zone_statistics(np.where(missing, TARGET, thickness), areas, target_m=TARGET)
    assert stats.mean_m != pytest.approx(as_zero.mean_m) and stats.min_m > as_zero.min_m
    assert stats.within_share != pytest.approx(as_full.within_share)
    # the same cells given as a mask
    masked = zone_statistics(thickness, areas, target_m=TARGET, no_data=missing)
    assert masked == stats


def test_zone_by_mask_or_indices() -> None:
    rng = np.random.default_rng(SEED + 1)
    thickness = rng.uniform(0.0, 0.2, 100)
    areas = np.full(100, 1e-3)
    indices = np.flatnonzero(rng.random(100) < 0.4)
    mask = np.zeros(100, dtype=bool)
    mask[indices] = True
    by_mask = zone_statistics(thickness, areas, target_m=TARGET, zone=mask)
    by_index = zone_statistics(thickness, areas, target_m=TARGET, zone=indices)
    assert by_mask == by_index
    assert by_mask == zone_statistics(thickness[mask], areas[mask], target_m=TARGET)


@PROPERTY
@given(seed=st.integers(0, 2**32 - 1), count=st.integers(1, 60), equal=st.booleans())
def test_statistics_properties(seed: int, count: int, equal: bool) -> None:
    rng = np.random.default_rng(seed)
    thickness = rng.uniform(0.0, 0.25, count)
    areas = np.full(count, 2e-3) if equal else rng.uniform(1e-4, 1e-2, count)
    stats = zone_statistics(thickness, areas, target_m=TARGET)
    assert stats.min_m <= stats.p10_m <= thickness.max()
    assert stats.min_m * (1 - 1e-14) <= stats.mean_m <= thickness.max() * (1 + 1e-14)
    assert stats.mean_m == pytest.approx(float(np.average(thickness, weights=areas)), rel=1e-12)
    within = stats.within_share * stats.area_m2
    assert within + stats.under_area_m2 + stats.over_area_m2 == pytest.approx(stats.area_m2, rel=1e-12)
    if equal:  # the weighted percentile is numpy's inverted CDF
        assert stats.p10_m == float(np.percentile(thickness, 10, method="inverted_cdf"))
    share_below = float(areas[thickness < stats.p10_m].sum() / areas.sum())
    share_at_or_below = float(areas[thickness <= stats.p10_m].sum() / areas.sum())
    assert share_below < 0.1 + 1e-12 and share_at_or_below >= 0.1 - 1e-12


def test_a_zone_without_any_data() -> None:
    stats = zone_statistics(np.full(5, math.nan), np.full(5, 1e-3), target_m=TARGET)
    assert stats.cells == 0 and stats.no_data_cells == 5 and stats.area_m2 == 0.0
    assert math.isnan(stats.mean_m) and math.isnan(stats.min_m) and math.isnan(stats.p10_m)
    assert math.isnan(stats.within_share) and stats.under_area_m2 == stats.over_area_m2 == 0.0


@pytest.mark.parametrize(
    ("arguments", "named"),
    [
        ({"target_m": 0.0}, "target_m"),
        ({"target_m": math.inf}, "target_m"),
        ({"tolerance": 1.0}, "tolerance"),
        ({"thickness_m": np.array([0.1, math.inf])}, "thickness_m"),
        ({"areas_m2": np.array([1e-3, 0.0])}, "areas_m2"),
        ({"areas_m2": np.array([1e-3])}, "areas_m2"),
        ({"zone": np.array([0, 2])}, "zone"),
        ({"zone": np.array([True])}, "zone"),
        ({"no_data": np.array([0.5])}, "no_data"),
    ],
)
def test_bad_statistics_input(arguments: dict[str, object], named: str) -> None:
    call: dict[str, object] = {
        "thickness_m": np.array([0.1, 0.1]),
        "areas_m2": np.full(2, 1e-3),
        "target_m": 0.1,
    }
    call.update(arguments)
    with pytest.raises(sprayarm.InputError, match=named):
        zone_statistics(**call)  # type: ignore[arg-type]


def test_volume_per_metre_of_a_uniform_layer() -> None:
    radius, arc = 5.0, 2.0  # [m], [rad]
    cells = cylinder_patch(radius_m=radius, length_m=6.0, arc_from_rad=0.5, arc_to_rad=0.5 + arc, cell_m=0.05)
    thickness = np.full(cells.count, 0.08)
    result = volume_per_metre(thickness, cells.areas, cells.stations(), bin_m=1.0)
    np.testing.assert_allclose(result.edges_m, np.arange(7.0), rtol=0, atol=1e-12)
    np.testing.assert_allclose(result.per_metre_m3, 0.08 * radius * arc, rtol=1e-12)
    np.testing.assert_allclose(result.area_m2, radius * arc, rtol=1e-12)
    assert not result.no_data_area_m2.any()
    assert result.volume_m3.sum() == pytest.approx(float(thickness @ cells.areas), rel=1e-12)
    halves = volume_per_metre(thickness, cells.areas, cells.stations(), bin_m=0.5)
    np.testing.assert_allclose(halves.per_metre_m3, 0.08 * radius * arc, rtol=1e-12)


def test_volume_per_metre_with_gaps_and_a_range() -> None:
    cells = cylinder_patch(radius_m=4.0, length_m=3.0, arc_from_rad=0.0, arc_to_rad=1.0, cell_m=0.05)
    stations = cells.stations()
    thickness = np.full(cells.count, 0.1)
    gap = (stations > 1.0) & (stations < 1.5)
    thickness[gap] = math.nan
    result = volume_per_metre(thickness, cells.areas, stations, bin_m=1.0)
    assert result.per_metre_m3[1] == pytest.approx(0.1 * 4.0 * 0.5, rel=1e-12)  # half the bin has data
    assert result.no_data_area_m2[1] == pytest.approx(4.0 * 0.5, rel=1e-12)
    assert result.area_m2[1] + result.no_data_area_m2[1] == pytest.approx(4.0, rel=1e-12)
    ranged = volume_per_metre(thickness, cells.areas, stations, bin_m=1.0, start_m=2.0, stop_m=3.0)
    assert len(ranged.volume_m3) == 1 and ranged.per_metre_m3[0] == pytest.approx(0.4, rel=1e-12)
    with pytest.raises(sprayarm.InputError, match="bin_m"):
        volume_per_metre(thickness, cells.areas, stations, bin_m=0.0)
    with pytest.raises(sprayarm.InputError, match="stations_m"):
        volume_per_metre(thickness, cells.areas, stations[:-1])
    with pytest.raises(sprayarm.InputError, match="start_m"):
        volume_per_metre(thickness, cells.areas, stations, start_m=3.0, stop_m=2.0)
