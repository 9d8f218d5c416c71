"""The deposition model of reference/process.md and its parameters.

For a nozzle at p with unit jet d and a wall cell at s with unit normal n (into the
tunnel), v = s - p:

    l = v . d                            along-jet distance [m]
    r = |v - l d|                        radial offset from the jet axis [m]
    sigma(l) = sigma0 l / l0             footprint width [m] (Ginouse and Jolin 2015)
    sigma_eff^2 = sigma^2 + rho^2 / 2    nozzle circling of radius rho = l tan(cone)
    dh/dt = (1 - R) Q c / (2 pi sigma_eff^2) exp(-r^2 / (2 sigma_eff^2))

with Q the concrete flow [m^3/s] and R the rebound (rebound.py). The incidence factor c:
- incidence="axis": c = cos theta = -d . n, as printed in process.md;
- incidence="ray" (default): c = -v . n / l, the same on the jet axis (v = l d), but
  taken along the ray from the nozzle to the cell. This is the Gaussian over the jet's
  directions (r / l) projected onto the wall, so whatever surface the jet meets receives
  exactly the part of the jet that meets it. With c = cos theta and sigma growing with l,
  a wall tilted by theta would receive 1 + (sigma/l)^2 tan^2 theta of the jet (about
  +1 % at 45 deg), i.e. concrete out of nothing. On a wall square to the jet the two are
  identical. The rebound is taken at the angle of the same direction (the ray's angle
  to the normal, or theta).

Only cells with l > 0 (in front of the nozzle), l <= max_distance_m, c > 0 (facing the
nozzle) and r < cutoff_sigmas * sigma_eff(l) receive concrete; the rest of the jet is
"overspray". There is no shadowing: a wall seen from inside a convex tunnel is hit once
by every ray.

Nozzle circling (joint 9): "effective" widens sigma as above; "explicit" tilts the jet by
the cone half angle about the nozzle axis, turning at the circling frequency (see
`circled_jet`); "none" ignores it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError
from sprayarm.spray.rebound import ReboundCurve

FloatArray = NDArray[np.float64]
Circling = Literal["effective", "explicit", "none"]
Incidence = Literal["ray", "axis"]

# packed parameters of the kernels (`pack_model`)
P_KAPPA2 = 0  # sigma_eff^2 / l^2 of the deposit
P_CUT2 = 1  # r^2 < CUT2 sigma_eff^2 receives concrete
P_CONE_COS = 2  # cos and sin of the cut-off cone's half angle, atan(cut sigma_eff / l)
P_CONE_SIN = 3
P_MAX_DISTANCE = 4  # [m]
P_INCIDENCE_AXIS = 5  # 1: c = -d . n (axis), 0: c = -v . n / l (ray)
P_KNEE_COS = 6  # rebound curve, see rebound.py
P_ANGLE_GAIN = 7
P_NEAR = 8
P_FAR = 9
P_NEAR_SLOPE = 10
P_FAR_SLOPE = 11
P_MAX_REBOUND = 12
P_EXPLICIT = 13  # 1: explicit circling of the jet
P_OMEGA = 14  # circling angular rate [rad/s]
P_TILT_COS = 15  # cone half angle, cos and sin
P_TILT_SIN = 16
P_PHASE = 17  # circling phase at t = 0 [rad]
PARAMS_LENGTH = 18


@dataclass(frozen=True, kw_only=True)
class SprayModel:
    """Parameters of the deposition model (module docstring); SI units.

    sigma0_m: footprint sigma [m] at l0_m (process.md: 0.10-0.20 m at 1.5 m, assumption).
    l0_m: reference distance [m].
    cutoff_sigmas: cells beyond this many sigma_eff from the axis get nothing (4: the
        jet's share beyond is exp(-8) = 3.4e-4).
    circling: "effective", "explicit" or "none".
    circling_frequency_hz, cone_half_angle_rad: joint 9 (sc30.yaml: 1 Hz, 6.5 deg).
    circling_phase_rad: circling angle at t = 0.
    incidence: "ray" (exact mass balance) or "axis" (process.md as printed).
    max_distance_m: no concrete beyond this along-jet distance (inf: no limit).
    rebound: the rebound curve.
    up: unit vector against gravity in O; n . up blends wall, overhead and floor rebound.
    """

    sigma0_m: float = 0.15
    l0_m: float = 1.5
    cutoff_sigmas: float = 4.0
    circling: Circling = "effective"
    circling_frequency_hz: float = 1.0
    cone_half_angle_rad: float = math.radians(6.5)
    circling_phase_rad: float = 0.0
    incidence: Incidence = "ray"
    max_distance_m: float = math.inf
    rebound: ReboundCurve = field(default_factory=ReboundCurve)
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        for name in ("sigma0_m", "l0_m", "cutoff_sigmas"):
            value = getattr(self, name)
            if not (0.0 < value < math.inf):
                raise InputError(f"{name}: {value!r} must be finite and > 0")
        if not self.max_distance_m > 0.0:
            raise InputError(f"max_distance_m: {self.max_distance_m!r} must be > 0 [m] (inf: no limit)")
        if self.circling not in ("effective", "explicit", "none"):
            raise InputError(
                f"circling: {self.circling!r} is not valid; expected 'effective', 'explicit' or 'none'"
            )
        if self.incidence not in ("ray", "axis"):
            raise InputError(f"incidence: {self.incidence!r} is not valid; expected 'ray' or 'axis'")
        if not (0.0 <= self.circling_frequency_hz < math.inf):
            raise InputError(f"circling_frequency_hz: {self.circling_frequency_hz!r} must be finite and >= 0")
        if not (0.0 <= self.cone_half_angle_rad < 0.25 * math.pi):
            raise InputError(f"cone_half_angle_rad: {self.cone_half_angle_rad!r} must be in [0, pi/4)")
        if not math.isfinite(self.circling_phase_rad):
            raise InputError(f"circling_phase_rad: {self.circling_phase_rad!r} must be finite")
        if not isinstance(self.rebound, ReboundCurve):
            raise InputError(f"rebound: {self.rebound!r} is not a ReboundCurve")
        up = np.asarray(self.up, dtype=float)
        if up.shape != (3,) or not np.all(np.isfinite(up)) or abs(float(np.linalg.norm(up)) - 1.0) > 1e-6:
            raise InputError(f"up: {self.up!r} must be a unit vector (3,)")

    @classmethod
    def from_robot(cls, robot: Any, **options: Any) -> SprayModel:
        """The model with the circling frequency and cone of the robot's joint 9
        (`robot.circling`, a NozzleCircling), other fields as keyword options."""
        circling = getattr(robot, "circling", None)
        if circling is not None:
            options.setdefault("circling_frequency_hz", float(circling.frequency_hz))
            options.setdefault("cone_half_angle_rad", math.radians(float(circling.cone_half_angle_deg)))
        else:
            options.setdefault("circling", "none")
        return cls(**options)

    @property
    def spread(self) -> float:
        """sigma / l of the jet itself, sigma0 / l0."""
        return self.sigma0_m / self.l0_m

    @property
    def effective_spread(self) -> float:
        """sigma_eff / l of the deposit: with circling "effective" sqrt(spread^2 +
        tan^2(cone) / 2), else the spread itself."""
        if self.circling == "effective":
            return math.sqrt(self.spread**2 + 0.5 * math.tan(self.cone_half_angle_rad) ** 2)
        return self.spread

    def sigma_m(self, distance_m: Any) -> FloatArray:
        """sigma(l) = sigma0 l / l0 of the jet [m]."""
        return np.asarray(self.spread * np.asarray(distance_m, dtype=float), dtype=np.float64)

    def sigma_effective_m(self, distance_m: Any) -> FloatArray:
        """sigma_eff(l) of the deposit [m] (circling included when "effective")."""
        return np.asarray(self.effective_spread * np.asarray(distance_m, dtype=float), dtype=np.float64)

    def circling_radius_m(self, distance_m: Any) -> FloatArray:
        """rho = l tan(cone half angle) [m]: the radius the circling jet draws at l."""
        return np.asarray(
            math.tan(self.cone_half_angle_rad) * np.asarray(distance_m, dtype=float), dtype=np.float64
        )


def pack_model(model: SprayModel) -> FloatArray:
    """The model's numbers for the kernels (layout: P_* above), read-only."""
    curve = model.rebound
    kappa = model.effective_spread
    cone = math.atan(model.cutoff_sigmas * kappa)
    explicit = model.circling == "explicit"
    packed = np.zeros(PARAMS_LENGTH)
    packed[P_KAPPA2] = kappa * kappa
    packed[P_CUT2] = model.cutoff_sigmas**2
    packed[P_CONE_COS], packed[P_CONE_SIN] = math.cos(cone), math.sin(cone)
    packed[P_MAX_DISTANCE] = model.max_distance_m
    packed[P_INCIDENCE_AXIS] = 1.0 if model.incidence == "axis" else 0.0
    packed[P_KNEE_COS] = math.cos(curve.knee_rad)
    packed[P_ANGLE_GAIN] = curve.angle_gain
    packed[P_NEAR], packed[P_FAR] = curve.near_m, curve.far_m
    packed[P_NEAR_SLOPE], packed[P_FAR_SLOPE] = curve.near_slope_per_m, curve.far_slope_per_m
    packed[P_MAX_REBOUND] = curve.maximum
    packed[P_EXPLICIT] = 1.0 if explicit else 0.0
    packed[P_OMEGA] = 2.0 * math.pi * model.circling_frequency_hz if explicit else 0.0
    tilt = model.cone_half_angle_rad if explicit else 0.0
    packed[P_TILT_COS], packed[P_TILT_SIN] = math.cos(tilt), math.sin(tilt)
    packed[P_PHASE] = model.circling_phase_rad
    packed.setflags(write=False)
    return packed


def raster_mean_layer_m(*, flow_m3s: float, speed_m_s: float, spacing_m: float, rebound: float) -> float:
    """Mean layer [m] of a raster over a flat wall, (1 - R) Q / (v s) (process.md)."""
    return (1.0 - rebound) * flow_m3s / (speed_m_s * spacing_m)


def raster_ripple(*, sigma_m: float, spacing_m: float) -> float:
    """Relative amplitude of the ripple across the raster lines, 2 exp(-2 pi^2 sigma^2 /
    s^2): the layer is mean (1 +- ripple), the first Fourier term of a row of Gaussians."""
    return 2.0 * math.exp(-2.0 * math.pi**2 * sigma_m**2 / spacing_m**2)
