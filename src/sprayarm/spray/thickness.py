"""Thickness bookkeeping: statistics per zone against the nominal layer, and the
concrete volume per tunnel metre.

Cells without data (NaN thickness, or marked in `no_data`, e.g. where the scans saw
nothing) are left out of every statistic: they count neither as 0 nor as full thickness,
and their area is reported on its own. Statistics are area-weighted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm import _validate
from sprayarm.errors import InputError

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class ZoneStats:
    """Thickness of one zone against the target (areas [m^2], thicknesses [m]).

    NaN statistics when no cell of the zone has data.
    """

    target_m: float
    tolerance: float  # within: |h - target| <= tolerance * target
    cells: int  # cells of the zone with data
    area_m2: float  # their area
    no_data_cells: int
    no_data_area_m2: float
    mean_m: float  # area-weighted mean
    min_m: float
    p10_m: float  # 10 % of the area (with data) is thinner than this (inverted CDF)
    within_share: float  # share of the area within the tolerance band
    under_area_m2: float  # area with h < (1 - tolerance) target
    over_area_m2: float  # area with h > (1 + tolerance) target


def _mask(name: str, value: Any, count: int) -> BoolArray:
    """A zone or no-data selection as a boolean mask: a mask (M,) or cell indices."""
    raw = np.asarray(value)
    if raw.dtype == np.bool_:
        if raw.shape != (count,):
            raise InputError(f"{name}: mask of shape {raw.shape}; expected ({count},)")
        return np.asarray(raw, dtype=np.bool_)
    if raw.dtype.kind not in "iu" or raw.ndim != 1:
        raise InputError(
            f"{name}: expected a boolean mask ({count},) or integer cell indices, got {raw.dtype}"
        )
    if raw.size and (raw.min() < 0 or raw.max() >= count):
        raise InputError(f"{name}: indices outside [0, {count}) in {_validate._describe(raw)}")
    mask = np.zeros(count, dtype=np.bool_)
    mask[raw] = True
    return mask


def _thickness_and_areas(thickness_m: Any, areas_m2: Any) -> tuple[FloatArray, FloatArray]:
    thickness = np.asarray(thickness_m, dtype=float)
    if thickness.ndim != 1:
        raise InputError(f"thickness_m: shape {thickness.shape}; expected (M,)")
    if np.isinf(thickness).any():
        raise InputError(
            f"thickness_m: entries {np.flatnonzero(np.isinf(thickness))[:10].tolist()} are infinite"
        )
    areas = _validate.vector("areas_m2", areas_m2, len(thickness), what="one area per cell")
    if (areas <= 0.0).any():
        raise InputError(f"areas_m2: entries {np.flatnonzero(areas <= 0.0)[:10].tolist()} are not > 0")
    return thickness, areas


def weighted_percentile(values: FloatArray, weights: FloatArray, fraction: float) -> float:
    """The smallest value v with weight(values <= v) >= fraction * total weight (the
    inverted CDF; numpy's method="inverted_cdf" for equal weights)."""
    order = np.argsort(values, kind="stable")
    cumulative = np.cumsum(weights[order])
    # a relative 1e-12 below the threshold, so that rounding in the sum of equal weights
    # does not skip the value that reaches it exactly
    index = int(np.searchsorted(cumulative, fraction * cumulative[-1] * (1.0 - 1e-12), side="left"))
    return float(values[order][min(index, len(values) - 1)])


def zone_statistics(
    thickness_m: Any,
    areas_m2: Any,
    *,
    target_m: float,
    zone: Any = None,
    no_data: Any = None,
    tolerance: float = 0.15,
) -> ZoneStats:
    """Statistics of the cells in `zone` (mask (M,) or indices; None: all cells).

    thickness_m: Shape (M,), layer [m]; NaN where there is no data.
    areas_m2: Shape (M,), cell areas [m^2].
    target_m: nominal layer [m] > 0.
    no_data: mask or indices of further cells without data (besides NaN).
    tolerance: the band |h - target| <= tolerance * target counts as within.
    """
    thickness, areas = _thickness_and_areas(thickness_m, areas_m2)
    count = len(thickness)
    if not (0.0 < target_m < math.inf):
        raise InputError(f"target_m: {target_m!r} must be a finite layer > 0 [m]")
    if not (0.0 <= tolerance < 1.0):
        raise InputError(f"tolerance: {tolerance!r} must be a fraction in [0, 1)")
    selected = np.ones(count, dtype=np.bool_) if zone is None else _mask("zone", zone, count)
    missing = np.isnan(thickness)
    if no_data is not None:
        missing |= _mask("no_data", no_data, count)
    have = selected & ~missing
    gap = selected & missing
    values, weights = thickness[have], areas[have]
    area = float(weights.sum())
    low, high = (1.0 - tolerance) * target_m, (1.0 + tolerance) * target_m
    nan = math.nan
    return ZoneStats(
        target_m=float(target_m),
        tolerance=float(tolerance),
        cells=int(have.sum()),
        area_m2=area,
        no_data_cells=int(gap.sum()),
        no_data_area_m2=float(areas[gap].sum()),
        mean_m=float(values @ weights / area) if area > 0.0 else nan,
        min_m=float(values.min()) if area > 0.0 else nan,
        p10_m=weighted_percentile(values, weights, 0.10) if area > 0.0 else nan,
        within_share=float(weights[(values >= low) & (values <= high)].sum() / area) if area > 0.0 else nan,
        under_area_m2=float(weights[values < low].sum()),
        over_area_m2=float(weights[values > high].sum()),
    )


@dataclass(frozen=True, eq=False)
class VolumePerMetre:
    """Concrete per station bin (arrays (B,), edges (B + 1,)).

    The volume counts only cells with data; with no-data area in a bin it is a lower
    bound there (no_data_area_m2 says how much is missing).
    """

    edges_m: FloatArray  # bin edges along the tunnel [m]
    volume_m3: FloatArray  # sum of thickness * area of the cells with data [m^3]
    per_metre_m3: FloatArray  # volume / bin length [m^3/m]
    area_m2: FloatArray  # area with data [m^2]
    no_data_area_m2: FloatArray  # area without data [m^2]


def volume_per_metre(
    thickness_m: Any,
    areas_m2: Any,
    stations_m: Any,
    *,
    bin_m: float = 1.0,
    start_m: float | None = None,
    stop_m: float | None = None,
) -> VolumePerMetre:
    """Concrete volume per tunnel metre in bins of `bin_m` along the tunnel.

    thickness_m, areas_m2: Shape (M,); NaN thickness = no data.
    stations_m: Shape (M,), along-tunnel coordinate of each cell [m]
        (e.g. WallCells.stations(axis=...)).
    start_m, stop_m: the binned range (default: from the smallest station down to a
        multiple of bin_m, to the largest); cells outside it are left out.
    """
    thickness, areas = _thickness_and_areas(thickness_m, areas_m2)
    stations = _validate.vector("stations_m", stations_m, len(thickness), what="one station per cell")
    if not (0.0 < bin_m < math.inf):
        raise InputError(f"bin_m: {bin_m!r} must be a finite length > 0 [m]")
    first = math.floor(stations.min() / bin_m) * bin_m if start_m is None else float(start_m)
    last = float(stations.max()) if stop_m is None else float(stop_m)
    if not (math.isfinite(first) and math.isfinite(last) and last > first):
        raise InputError(f"start_m, stop_m: ({first!r}, {last!r}) must be finite with start < stop")
    bins = max(math.ceil((last - first) / bin_m - 1e-9), 1)
    edges = first + bin_m * np.arange(bins + 1)
    inside = (stations >= first) & (stations <= last)
    index = np.clip(np.floor((stations - first) / bin_m), 0, bins - 1).astype(np.int64)
    have = inside & ~np.isnan(thickness)
    gap = inside & np.isnan(thickness)

    def binned(mask: BoolArray, weights: FloatArray) -> FloatArray:
        return np.asarray(np.bincount(index[mask], weights=weights[mask], minlength=bins), dtype=np.float64)

    volume = binned(have, thickness * areas)
    return VolumePerMetre(
        edges_m=np.asarray(edges, dtype=np.float64),
        volume_m3=volume,
        per_metre_m3=volume / bin_m,
        area_m2=binned(have, areas),
        no_data_area_m2=binned(gap, areas),
    )
