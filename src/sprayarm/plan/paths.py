"""Programmed nozzle paths: lines, arcs and wall rasters, sampled for the closed loop.

A path is a table of task poses x(s) and tangents dx/ds over its parameter s, the time
[s] the path takes at its nominal speed. Every path starts and ends at rest: the speed
ramps up and down smoothly (a raised-cosine acceleration over RAMP_S), as a controller
does so as not to ask a step of velocity of the hydraulics (peak acceleration at most
MAX_ACCELERATION_M_S2); a raster stops at each corner. The loop advances s by sigma * dt each tick,
sigma in [0, 1] the saturation factor, so a slowed nozzle keeps to the path instead of
cutting corners. Poses are [x, y, z, alpha, beta] in frame O (paper eq. 2).

Wall paths use a circular tunnel section: radius R, centre on the tunnel axis at height
h above the road (frame O on the road, x along the axis). A wall point at angle theta
from the crown towards +y is c + R (0, sin theta, cos theta); the jet normal to the wall
points outwards, d = (0, sin theta, cos theta), so alpha = -theta and beta = 0.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError

FloatArray = NDArray[np.float64]

#: Sampling step of the path tables [s of nominal time]: 1 ms, the default control period.
SAMPLE_S = 1e-3
#: Shortest time to reach the nominal speed from rest, and to stop [s] ...
RAMP_S = 0.5
#: ... longer for fast paths, so that the peak acceleration stays within this [m/s^2].
MAX_ACCELERATION_M_S2 = 0.6


def ramp_time(speed: float) -> float:
    """Duration of the raised-cosine ramp to `speed` [m/s]: at least RAMP_S, and long
    enough for a peak acceleration (pi/2 speed/ramp) of at most MAX_ACCELERATION_M_S2."""
    return max(RAMP_S, math.pi * speed / (2.0 * MAX_ACCELERATION_M_S2))


@dataclass(frozen=True)
class PathTable:
    """x(s) (N, 5) and dx/ds (N, 5) at s = 0, ds, 2 ds, ... (N,) [s]."""

    s: FloatArray
    x: FloatArray
    dxds: FloatArray
    description: str

    @property
    def duration_s(self) -> float:
        """Duration at the nominal speed [s]."""
        return float(self.s[-1])

    @functools.cached_property
    def length_m(self) -> float:
        """Length of the nozzle path [m] (computed once: the table is read-only)."""
        return float(np.linalg.norm(np.diff(self.x[:, :3], axis=0), axis=1).sum())


def path_table_from(points: FloatArray, duration_s: float, description: str) -> PathTable:
    """A table from poses sampled uniformly in s over [0, duration_s]."""
    count = len(points)
    s = np.linspace(0.0, duration_s, count)
    unwrapped = points.copy()
    unwrapped[:, 3] = np.unwrap(points[:, 3])
    dxds = np.gradient(unwrapped, s, axis=0, edge_order=2)
    unwrapped.setflags(write=False)
    dxds.setflags(write=False)
    s.setflags(write=False)
    return PathTable(s=s, x=unwrapped, dxds=dxds, description=description)


def sample_count(duration_s: float) -> int:
    return max(3, round(duration_s / SAMPLE_S) + 1)


def ramp_distance(t: FloatArray, ramp_s: float, speed: float, length: float) -> FloatArray:
    """Distance along a path of `length` at time t with raised-cosine ramps of ramp_s at
    both ends and `speed` in between. Total time length / speed + ramp_s."""
    total = length / speed + ramp_s

    def up(time: FloatArray) -> FloatArray:  # distance while accelerating from rest
        time = np.clip(time, 0.0, ramp_s)
        return np.asarray(speed * (time / 2 - ramp_s / (2 * math.pi) * np.sin(math.pi * time / ramp_s)))

    cruise = speed * ramp_s / 2 + speed * (t - ramp_s)
    distance = np.where(t <= ramp_s, up(t), np.where(t >= total - ramp_s, length - up(total - t), cruise))
    return np.asarray(np.clip(distance, 0.0, length))


def ramped_distances(points: FloatArray, speed: float) -> tuple[FloatArray, FloatArray, float]:
    """For poses (N, 5) dense along a path: their arc length (N,), the distance along the
    path at each 1 ms sample of the timed motion with ramps (T,), and its duration [s]."""
    steps = np.linalg.norm(np.diff(points[:, :3], axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    length = float(arc[-1])
    ramp = min(ramp_time(speed), length / speed)
    total = length / speed + ramp
    t = np.linspace(0.0, total, sample_count(total))
    return arc, ramp_distance(t, ramp, speed, length), total


def resample_with_ramps(points: FloatArray, speed: float) -> tuple[FloatArray, float]:
    """Resample poses (N, 5), dense along the path, uniformly in time with ramps."""
    arc, distance, total = ramped_distances(points, speed)
    resampled = np.column_stack([np.interp(distance, arc, points[:, r]) for r in range(5)])
    return resampled, total


def _positive(name: str, value: float) -> float:
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"{name}: {value!r} must be a positive finite number")
    return value


def line(start: FloatArray, end: FloatArray, speed_m_s: float) -> PathTable:
    """Straight nozzle motion from pose start to pose end (5,) at speed [m/s]; the jet
    angles move linearly (alpha the short way round)."""
    speed = _positive("speed_m_s", speed_m_s)
    start = np.asarray(start, dtype=float)
    end = np.asarray(end, dtype=float)
    delta = end - start
    delta[3] = (delta[3] + math.pi) % (2 * math.pi) - math.pi
    length = float(np.linalg.norm(delta[:3]))
    if length == 0.0:
        raise InputError("line: start and end positions are the same; a line needs a length")
    u = np.linspace(0.0, 1.0, sample_count(length / speed))[:, None]
    points, duration = resample_with_ramps(start + u * delta, speed)
    return path_table_from(points, duration, f"line {length:.2f} m at {speed:.3g} m/s")


@dataclass(frozen=True)
class Wall:
    """A circular tunnel wall: radius [m], centre height above the road [m]."""

    radius_m: float = 5.25
    centre_height_m: float = 2.2

    def pose(self, station_m: float, theta_rad: float, stand_off_m: float) -> FloatArray:
        """Nozzle pose at a tunnel station, an angle from the crown and a stand-off,
        jet normal to the wall."""
        pose: FloatArray = self.poses(station_m, np.array([theta_rad]), stand_off_m)[0]
        return pose

    def poses(self, station_m: float, theta_rad: FloatArray, stand_off_m: float) -> FloatArray:
        """pose() for an array of angles, shape (N, 5)."""
        radius = self.radius_m - stand_off_m
        theta = np.asarray(theta_rad, dtype=np.float64)
        return np.column_stack(
            [
                np.full(theta.shape, station_m),
                radius * np.sin(theta),
                self.centre_height_m + radius * np.cos(theta),
                -theta,
                np.zeros(theta.shape),
            ]
        )


def arc(
    wall: Wall, station_m: float, from_rad: float, to_rad: float, stand_off_m: float, speed_m_s: float
) -> PathTable:
    """Nozzle along a cross-section of the wall from one angle to another at a stand-off,
    jet normal to the wall, at speed [m/s] along the nozzle path."""
    speed = _positive("speed_m_s", speed_m_s)
    radius = _positive("wall radius - stand_off", wall.radius_m - stand_off_m)
    length = radius * abs(to_rad - from_rad)
    if length == 0.0:
        raise InputError("arc: from and to angles are the same; an arc needs a length")
    thetas = np.linspace(from_rad, to_rad, sample_count(length / speed))
    points, duration = resample_with_ramps(wall.poses(station_m, thetas, stand_off_m), speed)
    return path_table_from(
        points,
        duration,
        f"arc {math.degrees(from_rad):.0f}..{math.degrees(to_rad):.0f} deg at {station_m:g} m,"
        f" {stand_off_m:g} m stand-off, {speed:.3g} m/s",
    )


def raster(
    wall: Wall,
    station_from_m: float,
    station_to_m: float,
    theta_from_rad: float,
    theta_to_rad: float,
    spacing_m: float,
    stand_off_m: float,
    speed_m_s: float,
) -> PathTable:
    """A raster over a wall patch: passes along the tunnel from station_from to
    station_to, alternating direction, stepped by `spacing_m` (on the wall) from
    theta_from up to theta_to (spray from the bottom of the wall up), jet normal to the
    wall, at speed [m/s] along the nozzle path."""
    speed = _positive("speed_m_s", speed_m_s)
    spacing = _positive("spacing_m", spacing_m)
    if station_to_m == station_from_m:
        raise InputError("raster: the stations are the same; a pass needs a length")
    step_rad = spacing / wall.radius_m
    passes = max(1, math.floor(abs(theta_to_rad - theta_from_rad) / step_rad + 1e-9) + 1)
    direction = 1.0 if theta_to_rad >= theta_from_rad else -1.0
    corners = []
    for k in range(passes):
        theta = theta_from_rad + direction * k * step_rad
        stations = (station_from_m, station_to_m) if k % 2 == 0 else (station_to_m, station_from_m)
        corners.append(wall.pose(stations[0], theta, stand_off_m))
        corners.append(wall.pose(stations[1], theta, stand_off_m))
    pieces = [corners[0][None, :]]
    total = 0.0
    for a, b in itertools.pairwise(corners):  # each leg from rest to rest
        length = float(np.linalg.norm(b[:3] - a[:3]))
        dense = a + np.linspace(0.0, 1.0, max(3, round(length / speed / SAMPLE_S) + 1))[:, None] * (b - a)
        timed, duration = resample_with_ramps(dense, speed)
        pieces.append(timed[1:])
        total += duration
    return path_table_from(
        np.vstack(pieces),
        total,
        f"raster {passes} passes x {abs(station_to_m - station_from_m):g} m, spacing {spacing:g} m,"
        f" {stand_off_m:g} m stand-off, {speed:.3g} m/s",
    )
