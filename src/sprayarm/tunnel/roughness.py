"""Overbreak and underbreak of a blasted rock wall: a smooth random field over the wall.

The radial offset of the rock from the design line at station x [m] and design arc
length s [m] is a sum of random Fourier modes (random Fourier features of a Gaussian
covariance):

    delta(x, s) = mean + rms sqrt(2 / M) sum_k cos(kx_k x + ks_k s + phase_k)

kx_k ~ N(0, 1 / l_x^2), ks_k ~ N(0, 1 / l_s^2), phase_k ~ U(0, 2 pi), so that over many
seeds the covariance is rms^2 exp(-dx^2 / (2 l_x^2) - ds^2 / (2 l_s^2)): correlated over
about l (the offsets l apart correlate by exp(-1/2) = 0.61). ks_k is rounded to a
multiple of 2 pi / perimeter, so that the field is continuous all round the profile.
Positive offsets are overbreak (the rock lies beyond the design line), negative ones
underbreak. Peaks reach about +-3 rms about the mean: rms = 0.1 m and mean = 0.1 m give
overbreak up to about 0.4 m and underbreak to about 0.2 m, the 0.1-0.5 m of process.md.
Near the road the offset fades to 0 over `road_taper_m` of height (the road is flat).
Deterministic per seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError

#: Largest rms and |mean| offset accepted [m].
MAX_OFFSET_M = 2.0
MAX_MODES = 4096
#: field_bounds samples at most this many stations (about 100 m of tunnel at its 0.05 m):
#: a longer tunnel is bounded by the sums over the modes, which bound the field on any
#: length of tunnel (and which the field comes close to over a long one).
MAX_BOUND_STATIONS = 2048


@dataclass(frozen=True)
class Roughness:
    """Parameters of the rock-wall offset field (module docstring).

    rms_m: standard deviation of the offset [m]. mean_m: mean offset [m] (overbreak > 0).
    correlation_length_m: l_s along the wall [m]; correlation_length_along_m: l_x along
    the tunnel [m] (None: the same). modes: number of Fourier modes M. seed: the random
    seed. road_taper_m: height above the road over which the offset fades in [m] (None:
    the road is rough too).
    """

    rms_m: float = 0.1
    mean_m: float = 0.1
    correlation_length_m: float = 1.0
    correlation_length_along_m: float | None = None
    modes: int = 96
    seed: int = 0
    road_taper_m: float | None = 1.0

    def __post_init__(self) -> None:
        for name in ("rms_m", "mean_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and abs(value) <= MAX_OFFSET_M):
                raise InputError(
                    f"roughness {name}: {value!r}; must be finite and within +-{MAX_OFFSET_M:g} m"
                )
        if self.rms_m < 0.0:
            raise InputError(f"roughness rms_m: {self.rms_m!r}; must be >= 0")
        for name in ("correlation_length_m", "correlation_length_along_m", "road_taper_m"):
            value = getattr(self, name)
            if value is None and name != "correlation_length_m":
                continue
            if not (isinstance(value, (int, float)) and math.isfinite(value) and 0.01 <= value <= 100.0):
                raise InputError(f"roughness {name}: {value!r}; must be between 0.01 and 100 m")
        if not (isinstance(self.modes, int) and 1 <= self.modes <= MAX_MODES):
            raise InputError(f"roughness modes: {self.modes!r}; must be an integer from 1 to {MAX_MODES}")
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise InputError(f"roughness seed: {self.seed!r}; must be an integer >= 0")

    @property
    def along_m(self) -> float:
        """Correlation length along the tunnel l_x [m]."""
        return (
            self.correlation_length_m
            if self.correlation_length_along_m is None
            else self.correlation_length_along_m
        )

    def mode_table(self, perimeter_m: float) -> NDArray[np.float64]:
        """(M, 4) rows [amplitude [m], kx [rad/m], ks [rad/m], phase [rad]] for a profile
        of the given perimeter; no rows when rms_m is 0."""
        if self.rms_m == 0.0:
            return np.zeros((0, 4))
        rng = np.random.default_rng(self.seed)
        kx = rng.normal(0.0, 1.0 / self.along_m, self.modes)
        ks = rng.normal(0.0, 1.0 / self.correlation_length_m, self.modes)
        phase = rng.uniform(0.0, 2.0 * math.pi, self.modes)
        quantum = 2.0 * math.pi / perimeter_m
        ks = np.round(ks / quantum) * quantum
        amplitude = np.full(self.modes, self.rms_m * math.sqrt(2.0 / self.modes))
        return np.column_stack([amplitude, kx, ks, phase])


#: A wall on the design line.
SMOOTH = Roughness(rms_m=0.0, mean_m=0.0)


def field_bounds(
    modes: NDArray[np.float64], start_m: float, end_m: float, perimeter_m: float, *, spacing_m: float = 0.05
) -> tuple[float, float, float]:
    """Upper bounds of |delta - mean|, |d delta/dx| and |d delta/ds| over the stations
    [start_m, end_m] (all s): the largest value on a grid of `spacing_m` plus the most the
    function can grow between grid points (half the cell diagonal times the sum bound of
    its gradient). Beyond MAX_BOUND_STATIONS grid stations: the sums of |amplitude|,
    |amplitude kx| and |amplitude ks| over the modes, at no cost per metre."""
    if len(modes) == 0:
        return 0.0, 0.0, 0.0
    amplitude, kx, ks, phase = modes.T
    count_x = max(2, math.ceil((end_m - start_m) / spacing_m) + 1)
    if count_x > MAX_BOUND_STATIONS:
        return (
            float(np.abs(amplitude).sum()),
            float(np.abs(amplitude * kx).sum()),
            float(np.abs(amplitude * ks).sum()),
        )
    k = np.hypot(kx, ks)
    count_s = max(4, math.ceil(perimeter_m / spacing_m))
    s = perimeter_m * np.arange(count_s) / count_s
    x = np.linspace(start_m, end_m, count_x)
    half_diagonal = 0.5 * math.hypot(perimeter_m / count_s, (end_m - start_m) / (count_x - 1))
    along_s = np.exp(1j * (np.outer(ks, s) + phase[:, None]))  # (M, Ns)
    peaks = np.zeros(3)
    factors = (amplitude, amplitude * kx, amplitude * ks)  # |value - mean| and |derivatives|
    for first in range(0, count_x, 512):
        along_x = np.exp(1j * np.outer(x[first : first + 512], kx))  # (chunk, M)
        for row, factor in enumerate(factors):
            values = (along_x * factor) @ along_s  # sum f e^{i arg}: cos parts, or sin parts
            part = values.real if row == 0 else values.imag
            peaks[row] = max(peaks[row], float(np.abs(part).max()))
    value, d_x, d_s = (
        float(peak + half_diagonal * (np.abs(f) @ k)) for peak, f in zip(peaks, factors, strict=True)
    )
    return value, d_x, d_s
