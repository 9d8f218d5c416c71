"""Automatic area spraying: a raster over a selected area of the measured wall.

The area is stations [station_from, station_to] [m] by angles [angle_from, angle_to]
[rad] (from the crown towards +y, the WallModel convention). The plan (process.md):

    sigma_eff = spray.sigma_effective_m(stand_off)       circling included
    s <= 2 sigma_eff (default 1.5 sigma_eff), shrunk so that passes sit on both edges
    layers n = ceil(h / max_layer_m), each h / n, each sprayed bottom-up
    v_k = (1 - R_k) Q / ((h / n) s)                      per pass k
    R_k = rebound at the pass's wall orientation, normal incidence, the stand-off

Passes run along the tunnel (station direction), alternating, stepped by s along the
wall from the angle farther from the crown (lower) towards the crown. Every nozzle pose
is at the stand-off along the measured normal from the measured wall point, the jet
d = -n, as the task pose [x, y, z, alpha, beta] with R = Rx(alpha) Ry(beta), jet the
third column: beta = asin(d_x), alpha = atan2(-d_y, d_z).

Gaps: a pass sample whose wall, or the wall half a spacing to either side, is unknown is
not sprayed. The pass is split there: the nozzle backs off by `retract_m` along the jet,
crosses with the pump off and comes back. The selected area, planned area and gap area
are the pass samples' bands (s wide, s/2 on the edge passes) over known and unknown wall.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError
from sprayarm.resolve import solve_constrained
from sprayarm.sim.trajectory import (
    PathTable,
    path_table_from,
    ramped_distances,
    resample_with_ramps,
    sample_count,
)
from sprayarm.spray.model import SprayModel, raster_ripple
from sprayarm.tunnel.wall_model import WallModel

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: q3 (telescope 1) [m] tried for the reachability check, as sim.compare does.
REACH_Q3_M = (0.0, 0.6, 1.2, 1.85)
#: Poses checked for reachability (spread over the sprayed segments' ends and middles).
REACH_SAMPLES = 24


@dataclass(frozen=True)
class AreaPlan:
    """A planned (or refused) area spray; SI units.

    status: "planned" or "refused" (see reasons).
    reasons: why refused, or notes on a plan (gaps skipped).
    path: the task poses (N, 5) at 1 ms of nominal time; None when refused.
    pump_on: Shape (N,), concrete flows at this sample.
    spacing_m: line spacing s along the wall [m]; sigma_effective_m: at the stand-off [m].
    layers: number of layers n; layer_m: each layer h / n [m].
    pass_angles_rad: Shape (P,), the angle of each pass of one layer, in spraying order.
    pass_speeds_m_s, pass_rebound: Shape (P,), speed v_k [m/s] and rebound R_k per pass.
    predicted_mean_layer_m: n (1 - R_k) Q / (v_k s), the target by construction [m].
    ripple: relative ripple 2 exp(-2 pi^2 sigma_eff^2 / s^2).
    passes: passes in all layers (n P); segments: sprayed pieces (passes split by gaps).
    selected_area_m2, planned_area_m2, gap_area_m2: per layer [m^2].
    """

    status: Literal["planned", "refused"]
    reasons: tuple[str, ...]
    path: PathTable | None
    pump_on: BoolArray
    spacing_m: float
    sigma_effective_m: float
    layers: int
    layer_m: float
    pass_angles_rad: FloatArray
    pass_speeds_m_s: FloatArray
    pass_rebound: FloatArray
    predicted_mean_layer_m: float
    ripple: float
    passes: int
    segments: int
    selected_area_m2: float
    planned_area_m2: float
    gap_area_m2: float

    @property
    def ok(self) -> bool:
        return self.status == "planned"

    @property
    def planned_share(self) -> float:
        """planned / selected area."""
        return self.planned_area_m2 / self.selected_area_m2 if self.selected_area_m2 > 0 else 0.0

    @property
    def speed_m_s(self) -> float:
        """The fastest pass [m/s] (the one checked against max_speed_m_s)."""
        return float(self.pass_speeds_m_s.max()) if len(self.pass_speeds_m_s) else math.nan


def task_pose(position: FloatArray, jet: FloatArray) -> FloatArray:
    """[x, y, z, alpha, beta] of a nozzle at `position` (3,) with unit `jet` (3,)."""
    beta = math.asin(min(1.0, max(-1.0, float(jet[0]))))
    alpha = math.atan2(-float(jet[1]), float(jet[2]))
    return np.array([position[0], position[1], position[2], alpha, beta])


def jets_of(poses: Any) -> FloatArray:
    """Unit jets (N, 3) of task poses (N, 5): the third column of Rx(alpha) Ry(beta)."""
    x = np.asarray(poses, dtype=float)
    alpha, beta = x[:, 3], x[:, 4]
    return np.column_stack([np.sin(beta), -np.sin(alpha) * np.cos(beta), np.cos(alpha) * np.cos(beta)])


@dataclass(frozen=True)
class _Segment:
    """A sprayed piece of a pass: stations (K,) and poses (K, 5) over known wall."""

    pass_index: int
    angle_rad: float
    stations: FloatArray
    poses: FloatArray


def _number(name: str, value: Any, *, positive: bool = True) -> float:
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    number = float(value) if ok else math.nan
    if not math.isfinite(number) or (positive and number <= 0.0):
        raise InputError(f"{name}: {value!r}; valid: a finite number{' > 0' if positive else ''}")
    return number


def _check_area(model: WallModel, stations: tuple[float, float], angles: tuple[float, float]) -> None:
    grid = model.grid
    if not stations[0] < stations[1]:
        raise InputError(f"station_from_m {stations[0]!r} must be less than station_to_m {stations[1]!r}")
    if not angles[0] < angles[1]:
        raise InputError(f"angle_from_rad {angles[0]!r} must be less than angle_to_rad {angles[1]!r}")
    tol = 1e-9
    outside = [
        f"{name} {value!r} (scanned {low:g} to {high:g})"
        for name, value, low, high in (
            ("station_from_m", stations[0], grid.station_from_m, grid.station_to_m),
            ("station_to_m", stations[1], grid.station_from_m, grid.station_to_m),
            ("angle_from_rad", angles[0], grid.angle_from_rad, grid.angle_to_rad),
            ("angle_to_rad", angles[1], grid.angle_from_rad, grid.angle_to_rad),
        )
        if not low - tol <= value <= high + tol
    ]
    if outside:
        raise InputError(f"the selected area is outside the scanned area: {', '.join(outside)}")


def _pose_at(model: WallModel, station: float, angle: float, stand_off: float) -> FloatArray | None:
    surface = model.surface(station, angle)
    if surface is None:
        return None
    point, normal = surface
    return task_pose(point + stand_off * normal, -normal)


def _line(a: FloatArray, b: FloatArray, speed: float) -> FloatArray:
    """Timed straight move between poses (alpha the short way round), pump off."""
    delta = b - a
    delta[3] = (delta[3] + math.pi) % (2 * math.pi) - math.pi
    length = float(np.linalg.norm(delta[:3]))
    if length < 1e-9:
        return a[None, :]
    dense = a + np.linspace(0.0, 1.0, sample_count(length / speed))[:, None] * delta
    return resample_with_ramps(dense, speed)[0]


def _retract(pose: FloatArray, distance: float) -> FloatArray:
    out = pose.copy()
    out[:3] -= distance * jets_of(pose[None, :])[0]
    return out


def _timed_segment(model: WallModel, segment: _Segment, speed: float, stand_off: float) -> FloatArray:
    """The segment at `speed` with ramps, re-evaluated on the wall at every 1 ms sample."""
    arc, distance, _ = ramped_distances(segment.poses, speed)
    stations = np.interp(distance, arc, segment.stations)
    # interpolated poses: the fallback where the wall is unknown between two known samples
    poses = np.column_stack([np.interp(distance, arc, segment.poses[:, r]) for r in range(5)])
    for k, station in enumerate(stations):
        pose = _pose_at(model, float(station), segment.angle_rad, stand_off)
        if pose is not None:
            poses[k] = pose
    return poses


def _segments(
    model: WallModel,
    stations: FloatArray,
    angle: float,
    half_step: float,
    angles: tuple[float, float],
    stand_off: float,
    pass_index: int,
) -> tuple[list[_Segment], BoolArray]:
    """Runs of known wall along one pass (station order as given) and the known mask."""
    band = (angle, max(angles[0], angle - half_step), min(angles[1], angle + half_step))
    poses = np.full((len(stations), 5), np.nan)
    known = np.zeros(len(stations), dtype=bool)
    for k, station in enumerate(stations):
        if all(model.surface(float(station), a) is not None for a in band[1:]):
            pose = _pose_at(model, float(station), angle, stand_off)
            if pose is not None:
                poses[k], known[k] = pose, True
    edges = np.flatnonzero(np.diff(np.concatenate([[0], known.astype(np.int8), [0]])))
    pieces = [
        _Segment(pass_index, angle, stations[a:b], poses[a:b])
        for a, b in zip(edges[::2], edges[1::2], strict=True)
        if b - a >= 2
    ]
    return pieces, known


def _unreachable(robot: Any, poses: list[FloatArray]) -> list[FloatArray]:
    """The poses no q3 of REACH_Q3_M reaches within limits (continuation seeds)."""
    missing = []
    seeds: dict[float, FloatArray] = {}
    for pose in poses:
        reached = False
        for q3 in REACH_Q3_M:
            seed = seeds.get(q3)
            if seed is None:
                seed = np.zeros(robot.n_joints)
                seed[2], seed[3] = q3, 1.0 / 6.0
            result = solve_constrained(robot, pose, seed, q3=q3)
            if result.converged and not result.violated_limits:
                seeds[q3], reached = result.q, True
                break
        if not reached:
            missing.append(pose)
    return missing


def plan_area(
    model: WallModel,
    *,
    station_from_m: float,
    station_to_m: float,
    angle_from_rad: float,
    angle_to_rad: float,
    target_thickness_m: float,
    flow_m3s: float,
    stand_off_m: float = 1.5,
    spray: SprayModel | None = None,
    robot: Any = None,
    spacing_m: float | None = None,
    max_speed_m_s: float = 1.0,
    max_layer_m: float = 0.15,
    retract_m: float = 0.5,
) -> AreaPlan:
    """Plan the automatic spraying of a selected area of the measured wall (module doc).

    target_thickness_m: layer h [m] > 0. flow_m3s: concrete flow Q [m^3/s] > 0.
    stand_off_m: nozzle to wall along the measured normal [m].
    spray: the deposition model (default SprayModel.from_robot(robot), or SprayModel()).
    robot: when given, a sample of the poses must be reachable (solve_constrained).
    spacing_m: line spacing [m] in (0, 2 sigma_eff]; None: 1.5 sigma_eff.
    max_speed_m_s: fastest allowed pass [m/s]. max_layer_m: thickest layer of one pass [m]
        (process.md: 75-150 mm). retract_m: back-off along the jet to cross a gap [m].
    Bad input raises InputError; expected outcomes (too fast, no known wall, out of
    reach) return a refused AreaPlan whose reasons say which part.
    """
    if not isinstance(model, WallModel):
        raise InputError(f"model: {type(model).__name__} is not a WallModel")
    stations_range = (
        _number("station_from_m", station_from_m, positive=False),
        _number("station_to_m", station_to_m, positive=False),
    )
    angles = (
        _number("angle_from_rad", angle_from_rad, positive=False),
        _number("angle_to_rad", angle_to_rad, positive=False),
    )
    target = _number("target_thickness_m", target_thickness_m)
    flow = _number("flow_m3s", flow_m3s)
    stand_off = _number("stand_off_m", stand_off_m)
    max_speed = _number("max_speed_m_s", max_speed_m_s)
    max_layer = _number("max_layer_m", max_layer_m)
    retract = _number("retract_m", retract_m, positive=False)
    _check_area(model, stations_range, angles)
    if spray is None:
        spray = SprayModel.from_robot(robot) if robot is not None else SprayModel()
    if not isinstance(spray, SprayModel):
        raise InputError(f"spray: {type(spray).__name__} is not a SprayModel")
    sigma = float(spray.sigma_effective_m(stand_off))
    wanted = 1.5 * sigma if spacing_m is None else _number("spacing_m", spacing_m)
    if wanted > 2.0 * sigma * (1 + 1e-12):
        raise InputError(f"spacing_m: {spacing_m!r}; valid: (0, 2 sigma_eff = {2 * sigma:.4g}] m")

    # passes: angles from the lower edge (farther from the crown) to the upper one
    radius = float(np.nanmedian(model.radius_m)) if model.coverage.any() else math.nan
    reference_radius = radius if math.isfinite(radius) else 1.0
    arc_m = reference_radius * (angles[1] - angles[0])
    count = max(2, math.ceil(arc_m / wanted - 1e-9) + 1)
    spacing = arc_m / (count - 1)
    lower_first = abs(angles[1]) > abs(angles[0])
    ordered = np.linspace(angles[1], angles[0], count) if lower_first else np.linspace(*angles, count)
    half_step = 0.5 * spacing / reference_radius
    sample_m = min(
        0.02, 0.5 * (model.grid.station_to_m - model.grid.station_from_m) / model.grid.station_cells
    )
    stations = np.linspace(
        *stations_range, max(2, math.ceil((stations_range[1] - stations_range[0]) / sample_m) + 1)
    )
    ds = float(stations[1] - stations[0])
    layers = max(1, math.ceil(target / max_layer - 1e-9))
    layer = target / layers

    segments: list[list[_Segment]] = []
    rebound = np.full(count, math.nan)
    planned = gap = selected = 0.0
    for k, angle in enumerate(ordered):
        along = stations if k % 2 == 0 else stations[::-1]
        pieces, known = _segments(model, along, float(angle), half_step, angles, stand_off, k)
        weights = np.full(len(along), ds)
        weights[[0, -1]] = 0.5 * ds
        band = spacing * (0.5 if k in (0, count - 1) else 1.0)
        selected += band * float(weights.sum())
        planned += band * float(weights[known].sum())
        gap += band * float(weights[~known].sum())
        segments.append(pieces)
        if pieces:
            jets = jets_of(np.vstack([p.poses for p in pieces]))
            normal_up = float(np.median(-jets @ np.asarray(spray.up)))
            rebound[k] = float(spray.rebound.fraction(1.0, stand_off, normal_up))
    fill = np.where(np.isfinite(rebound), rebound, np.nanmean(rebound) if np.isfinite(rebound).any() else 0.0)
    speeds = (1.0 - fill) * flow / (layer * spacing)
    reasons: list[str] = []
    sprayed = [p for pieces in segments for p in pieces]
    if not sprayed:
        reasons.append(
            f"no measured wall in stations {stations_range[0]:g}..{stations_range[1]:g} m,"
            f" angles {angles[0]:g}..{angles[1]:g} rad: nothing can be planned"
        )
    if speeds.max() > max_speed:
        reasons.append(
            f"speed {speeds.max():.3g} m/s for a layer of {layer:.3g} m at spacing {spacing:.3g} m"
            f" exceeds max_speed_m_s {max_speed:g}; spray a thicker layer or a lower flow"
        )
    if robot is not None and sprayed and not reasons:
        ends = [pose for p in sprayed for pose in (p.poses[0], p.poses[len(p.poses) // 2], p.poses[-1])]
        pick = np.unique(np.linspace(0, len(ends) - 1, min(REACH_SAMPLES, len(ends))).round().astype(int))
        for pose in _unreachable(robot, [ends[i] for i in pick]):
            reasons.append(f"out of reach: nozzle pose {np.round(pose, 3).tolist()} (x, y, z, alpha, beta)")
    if gap > 0.0 and not reasons:
        notes = [f"gaps in the scan skipped: {gap:.3g} m^2 of {selected:.3g} m^2 per layer"]
    else:
        notes = []

    def result(path: PathTable | None, pump: BoolArray) -> AreaPlan:
        return AreaPlan(
            status="refused" if reasons else "planned",
            reasons=tuple(reasons or notes),
            path=path,
            pump_on=pump,
            spacing_m=spacing,
            sigma_effective_m=sigma,
            layers=layers,
            layer_m=layer,
            pass_angles_rad=ordered,
            pass_speeds_m_s=speeds,
            pass_rebound=fill,
            predicted_mean_layer_m=float(np.mean(layers * (1.0 - fill) * flow / (speeds * spacing))),
            ripple=raster_ripple(sigma_m=sigma, spacing_m=spacing),
            passes=layers * count,
            segments=layers * len(sprayed),
            selected_area_m2=selected,
            planned_area_m2=planned,
            gap_area_m2=gap,
        )

    if reasons:
        return result(None, np.zeros(0, dtype=bool))
    pieces_out: list[FloatArray] = []
    pumps: list[BoolArray] = []

    def add(poses: FloatArray, pump: bool) -> None:
        skip = 1 if pieces_out else 0
        pieces_out.append(poses[skip:])
        pumps.append(np.full(len(poses) - skip, pump))

    previous: _Segment | None = None
    for _ in range(layers):
        for segment in sprayed:
            speed = float(speeds[segment.pass_index])
            if previous is not None:
                a, b = previous.poses[-1], segment.poses[0]
                step = (
                    segment.pass_index == previous.pass_index + 1
                    and abs(segment.stations[0] - previous.stations[-1]) < 1e-9
                )
                if step:
                    add(_line(a, b, speed), False)
                else:  # across a gap or back to the bottom: back off, cross, come back
                    for u, w in ((a, _retract(a, retract)), (_retract(a, retract), _retract(b, retract))):
                        add(_line(u, w, speed), False)
                    add(_line(_retract(b, retract), b, speed), False)
            add(_timed_segment(model, segment, speed, stand_off), True)
            previous = segment
    points = np.vstack(pieces_out)
    pump_on = np.concatenate(pumps)
    pump_on.setflags(write=False)
    description = (
        f"area {stations_range[0]:g}..{stations_range[1]:g} m x {angles[0]:.3g}..{angles[1]:.3g} rad,"
        f" {layers} x {layer * 1e3:.0f} mm, {count} passes, spacing {spacing:.3g} m"
    )
    return result(path_table_from(points, (len(points) - 1) * 1e-3, description), pump_on)
