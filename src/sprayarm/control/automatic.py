"""Automatic mode (paper 1 and 5): the operator guides the nozzle along the wall with two
space-mouse axes; the controller keeps the jet's distance to the wall (a host parameter,
default 1.5 m) and the jet normal to the wall, from the scanned wall model.

Each control tick the two deflections (along the tunnel, along the profile; deadband and
scaling as in the Cartesian mode) move a point on the wall, (station, angle); the
commanded nozzle pose is that wall point's stand-off along the measured inward normal,
the jet against the normal. The mode refuses to start without a valid scan at the start
point, and it stops at the edge of the scanned area: a step that would leave the known
wall is not taken (the nozzle holds there). The resulting pose sequence is a path for
the closed loop, which resolves it with the null-space method.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError
from sprayarm.tunnel.wall_model import WallModel

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class AutomaticConfig:
    """stand_off_m: jet-to-wall distance [m] (host parameter); max_speed_m_s: nozzle speed
    along the wall at full deflection [m/s]; deadband: fraction of the deflection."""

    stand_off_m: float = 1.5
    max_speed_m_s: float = 0.3
    deadband: float = 0.05
    max_acceleration_m_s2: float = 0.6  # the operator's steps are rate limited

    def __post_init__(self) -> None:
        if not (math.isfinite(self.stand_off_m) and 0.3 <= self.stand_off_m <= 5.0):
            raise InputError(f"stand_off_m: {self.stand_off_m!r}; valid: 0.3 to 5 m")
        if not (math.isfinite(self.max_speed_m_s) and 0.0 < self.max_speed_m_s <= 2.0):
            raise InputError(f"max_speed_m_s: {self.max_speed_m_s!r}; valid: (0, 2] m/s")
        if not (math.isfinite(self.deadband) and 0.0 <= self.deadband < 1.0):
            raise InputError(f"deadband: {self.deadband!r}; valid: [0, 1)")
        if not (math.isfinite(self.max_acceleration_m_s2) and self.max_acceleration_m_s2 > 0.0):
            raise InputError(f"max_acceleration_m_s2: {self.max_acceleration_m_s2!r} must be positive")


class AutomaticRun(NamedTuple):
    """Commanded poses (T, 5) at dt, the wall point (station, angle) per tick, and how
    many ticks held at the edge of the scanned area or rejected a command."""

    poses: FloatArray
    wall_coordinates: FloatArray  # (T, 2): station [m], angle [rad]
    held_at_edge: int
    rejected: int


def _pose(model: WallModel, station: float, angle: float, stand_off: float) -> FloatArray | None:
    surface = model.surface(station, angle)
    if surface is None:
        return None
    point, normal = surface
    nozzle, jet = point + stand_off * normal, -normal
    beta = math.asin(min(1.0, max(-1.0, float(jet[0]))))
    return np.array([nozzle[0], nozzle[1], nozzle[2], math.atan2(-float(jet[1]), float(jet[2])), beta])


def automatic_poses(
    model: WallModel | None,
    deflections: Any,
    start_station_m: float,
    start_angle_rad: float,
    *,
    dt: float = 1e-3,
    config: AutomaticConfig | None = None,
) -> AutomaticRun:
    """The nozzle poses of the automatic mode for operator deflections (T, 2) in [-1, 1]
    (along the tunnel, along the profile towards +angle), one per control tick of dt [s].
    Raises InputError when there is no valid scan at the start (the mode refuses to
    start); a deflection row with NaN, inf or a value outside [-1, 1] is rejected whole
    (the nozzle ramps to a stop). The wall-point velocity is rate limited to
    max_acceleration_m_s2."""
    cfg = config or AutomaticConfig()
    if model is None:
        raise InputError("automatic mode: no wall scan; measure the area first")
    commands = np.asarray(deflections, dtype=np.float64)
    if commands.ndim != 2 or commands.shape[1] != 2:
        raise InputError(f"deflections: shape {commands.shape}; expected (T, 2)")
    station, angle = float(start_station_m), float(start_angle_rad)
    pose = _pose(model, station, angle, cfg.stand_off_m)
    if pose is None:
        raise InputError(
            f"automatic mode: no valid scan at station {station:.3f} m, angle {angle:.3f} rad;"
            " it does not start outside the scanned area"
        )
    poses = np.empty((len(commands), 5))
    where = np.empty((len(commands), 2))
    held = rejected = 0
    velocity = np.zeros(2)  # of the wall point: along the tunnel, along the profile [m/s]
    limit = cfg.max_acceleration_m_s2 * dt
    for k, command in enumerate(commands):
        poses[k], where[k] = pose, (station, angle)
        wanted = np.zeros(2)
        if not (np.isfinite(command).all() and (np.abs(command) <= 1.0).all()):
            rejected += 1  # rejected whole: ramp to a stop
        else:
            live = np.sign(command) * np.maximum(np.abs(command) - cfg.deadband, 0.0) / (1.0 - cfg.deadband)
            wanted = live * cfg.max_speed_m_s
        velocity = velocity + np.clip(wanted - velocity, -limit, limit)
        if not velocity.any():
            continue
        wall_radius = math.hypot(pose[1] - model.grid.centre_y_m, pose[2] - model.grid.centre_z_m)
        wall_radius += cfg.stand_off_m
        nxt = (station + velocity[0] * dt, angle + velocity[1] * dt / max(wall_radius, 1e-6))
        candidate = _pose(model, nxt[0], nxt[1], cfg.stand_off_m)
        if candidate is None:  # the edge of the scanned area: stop there
            held += 1
            velocity[:] = 0.0
            continue
        station, angle, pose = nxt[0], nxt[1], candidate
    return AutomaticRun(poses, where, held, rejected)


def wall_deviations(model: WallModel, poses: Any, stand_off_m: float) -> dict[str, float]:
    """Distance and angle deviations of nozzle poses (T, 5) from the wall model: the jet's
    distance to the wall against the stand-off, and the incidence (0 = normal), max and
    rms, over the poses whose jet meets the known wall."""
    x = np.asarray(poses, dtype=np.float64)
    alpha, beta = x[:, 3], x[:, 4]
    jets = np.column_stack([np.sin(beta), -np.sin(alpha) * np.cos(beta), np.cos(alpha) * np.cos(beta)])
    distance_errors, angles = [], []
    for pose, jet in zip(x, jets, strict=True):
        hit = model.jet(pose[:3], jet)
        if math.isfinite(hit.distance_m):
            distance_errors.append(hit.distance_m - stand_off_m)
            angles.append(hit.incidence_rad)
    if not distance_errors:
        return {"samples": 0}
    d, a = np.abs(np.array(distance_errors)), np.array(angles)
    return {
        "samples": len(d),
        "distance_error_max_m": float(d.max()),
        "distance_error_rms_m": float(np.sqrt(np.mean(d**2))),
        "angle_error_max_rad": float(a.max()),
        "angle_error_rms_rad": float(np.sqrt(np.mean(a**2))),
    }
