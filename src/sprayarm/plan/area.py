"""Automatic area spraying: a raster over a selected area of the measured wall.

The area is stations [station_from, station_to] [m] by angles [angle_from, angle_to]
[rad] (from the crown towards +y, the WallModel convention). The plan (process.md):

    sigma_eff = spray.sigma_effective_m(stand_off)       circling included
    s <= 2 sigma_eff (default 1.5 sigma_eff), shrunk so that passes sit on both edges
    layers n = ceil(h / max_layer_m), each h / n, each sprayed bottom-up
    v_k = (1 - R_k) Q / ((h / n) s)                      per pass k
    R_k = rebound at the pass's wall orientation, normal incidence, the stand-off

Passes run along the tunnel (station direction), alternating, stepped by s along the
wall from the angle farther from the crown (lower) towards the crown. The spacing s is
arc length along the measured profile (the median radius over the stations), so that a
profile that is not a circle about the axis (the road-tunnel profiles) gets equal
spacing on the wall, not equal angles. Every nozzle pose is at the stand-off along the
measured normal from the measured wall point, the jet d = -n, as the task pose
[x, y, z, alpha, beta] with R = Rx(alpha) Ry(beta), jet the third column:
beta = asin(d_x), alpha = atan2(-d_y, d_z). A pass is timed by its aim point on the wall
(v_k is the footprint's speed over the wall): on a rough wall the nozzle, 1.5 m inside a
hollow, moves slower than the aim point, and timing the nozzle instead would thicken the
hollows and thin the bulges by about the ratio of the wall's radius of curvature to
itself less the stand-off.

Edges: the footprint is a Gaussian, so a raster that stops at the area's edge leaves
about half the layer there. The raster reaches `overlap_m` (default 1.5 sigma_eff)
beyond the selected area on every side where the wall is measured, which brings the edge
to about 93 % (Phi(1.5)) and a corner to 87 % of the layer.

Gaps: concrete is never planned over unknown wall. The pump is off wherever a cell
without data (a gap inside the scanned area) lies within `clearance_m` (default
2 sigma_eff, where the footprint is down to exp(-2) of its peak) of the aim point; the
pass is split there: the nozzle backs off by `retract_m` along the jet, crosses with the
pump off and comes back. The scanned area's outer edge is not a gap: passes may aim up
to it. The selected, planned and gap areas are integrated over the selected area
(planned: the pump may be on there; gap: unknown wall or within the clearance of it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError
from sprayarm.plan.paths import (
    PathTable,
    path_table_from,
    ramped_distances,
    resample_with_ramps,
    sample_count,
)
from sprayarm.resolve import constrained_seed, solve_constrained
from sprayarm.robot.jet import jets_of, task_pose, task_poses
from sprayarm.spray.model import SprayModel, raster_ripple
from sprayarm.tunnel.wall_model import WallModel

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: q3 (telescope 1) [m] tried for the reachability check, as sim.compare does.
REACH_Q3_M = (0.0, 0.6, 1.2, 1.85)
#: Poses checked for reachability (spread over the sprayed segments' ends and middles).
REACH_SAMPLES = 24
#: The longest plan accepted [s]: a longer one is refused before its path is built (the
#: path holds a pose a millisecond, and the closed loop logs every tick).
MAX_PLAN_DURATION_S = 1800.0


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
    selected_area_m2, planned_area_m2, gap_area_m2: of the selected area, per layer
        [m^2] (gap: where the pump stays off for unknown wall).
    overlap_m: reach of the raster beyond the selected area [m]; clearance_m: pump off
        within this distance of unknown wall [m].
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
    overlap_m: float
    clearance_m: float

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


@dataclass(frozen=True)
class _Segment:
    """A sprayed piece of a pass: stations (K,), aim points on the wall (K, 3) and
    nozzle poses (K, 5) over known wall."""

    pass_index: int
    angle_rad: float
    stations: FloatArray
    points: FloatArray
    poses: FloatArray


def _number(name: str, value: Any, *, positive: bool = True) -> float:
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    number = float(value) if ok else math.nan
    if not math.isfinite(number) or (positive and number <= 0.0):
        raise InputError(f"{name}: {value!r}; valid: a finite number{' > 0' if positive else ''}")
    return number


def _nonnegative(name: str, value: Any) -> float:
    number = _number(name, value, positive=False)
    if number < 0.0:
        raise InputError(f"{name}: {value!r}; valid: a finite number >= 0")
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


def nozzle_poses(points: FloatArray, normals: FloatArray, stand_off: float) -> FloatArray:
    """Task poses of nozzles `stand_off` along each inward normal (N, 3) from the wall
    points (N, 3), the jet against the normal."""
    return task_poses(points + stand_off * normals, -normals)


def _timed_segment(model: WallModel, segment: _Segment, speed: float, stand_off: float) -> FloatArray:
    """The segment with its aim point moving over the wall at `speed` (ramps at both
    ends), the pose re-evaluated on the wall at every 1 ms sample."""
    aim = np.column_stack([segment.points, np.zeros((len(segment.points), 2))])
    arc, distance, _ = ramped_distances(aim, speed)
    stations = np.interp(distance, arc, segment.stations)
    # interpolated poses: the fallback where the wall is unknown between two known samples
    poses = np.column_stack([np.interp(distance, arc, segment.poses[:, r]) for r in range(5)])
    points, normals, known = model.surfaces(stations, np.full(len(stations), segment.angle_rad))
    poses[known] = nozzle_poses(points[known], normals[known], stand_off)
    return poses


class _Profile:
    """Arc length along the measured profile (median radius over the stations) as a
    function of the angle, and its inverse."""

    def __init__(self, model: WallModel) -> None:
        grid = model.grid
        step = (grid.angle_to_rad - grid.angle_from_rad) / grid.angle_cells
        centres = grid.angle_from_rad + step * (np.arange(grid.angle_cells) + 0.5)
        known = np.isfinite(model.radius_m).any(axis=0)
        if not known.any():
            radius = np.ones(grid.angle_cells)
        else:
            median = np.full(grid.angle_cells, np.nan)
            median[known] = np.nanmedian(model.radius_m[:, known], axis=0)
            radius = np.interp(centres, centres[known], median[known])
        angles = np.concatenate([[grid.angle_from_rad], centres, [grid.angle_to_rad]])
        radii = np.concatenate([[radius[0]], radius, [radius[-1]]])
        slope = np.gradient(radii, angles) if len(angles) > 2 else np.zeros_like(radii)
        density = np.hypot(radii, slope)  # ds/dtheta [m/rad]
        self.angles = angles
        self.radius_m = float(np.median(radius))
        self.arc = np.concatenate([[0.0], np.cumsum(0.5 * (density[1:] + density[:-1]) * np.diff(angles))])

    def length(self, angle: Any) -> Any:
        return np.interp(angle, self.angles, self.arc)

    def angle(self, length: Any) -> Any:
        return np.interp(length, self.arc, self.angles)


def _near_gap(model: WallModel, clearance: float, radius: float) -> BoolArray:
    """Cells (station_cells, angle_cells) within `clearance` [m] of a cell without data
    (centre to centre, plus half a cell diagonal); outside the grid is not a gap."""
    grid = model.grid
    unknown = ~model.coverage
    hx = (grid.station_to_m - grid.station_from_m) / grid.station_cells
    ht = radius * (grid.angle_to_rad - grid.angle_from_rad) / grid.angle_cells
    reach = clearance + 0.5 * math.hypot(hx, ht) if clearance > 0.0 else 0.0
    rows, cols = unknown.shape
    ni, nj = min(math.floor(reach / hx), rows - 1), min(math.floor(reach / ht), cols - 1)
    near = unknown.copy()
    if not unknown.any():
        return near
    for di in range(-ni, ni + 1):
        for dj in range(-nj, nj + 1):
            if (di * hx) ** 2 + (dj * ht) ** 2 > reach**2:
                continue
            src = unknown[max(0, -di) : rows - max(0, di), max(0, -dj) : cols - max(0, dj)]
            near[max(0, di) : rows - max(0, -di), max(0, dj) : cols - max(0, -dj)] |= src
    return near


def _sprayable(model: WallModel, near: BoolArray, station: float, angle: float) -> bool:
    """The aim point is on measured wall and clear of gaps."""
    grid = model.grid
    u = (station - grid.station_from_m) / (grid.station_to_m - grid.station_from_m)
    v = (angle - grid.angle_from_rad) / (grid.angle_to_rad - grid.angle_from_rad)
    i, j = math.floor(u * grid.station_cells), math.floor(v * grid.angle_cells)
    i = min(max(i, 0), grid.station_cells - 1)
    j = min(max(j, 0), grid.angle_cells - 1)
    return not near[i, j] and model.surface(station, angle) is not None


def _segments(
    model: WallModel, near: BoolArray, stations: FloatArray, angle: float, stand_off: float, pass_index: int
) -> list[_Segment]:
    """Runs of sprayable wall along one pass (station order as given)."""
    poses = np.full((len(stations), 5), np.nan)
    points = np.full((len(stations), 3), np.nan)
    known = np.zeros(len(stations), dtype=bool)
    for k, station in enumerate(stations):
        if _sprayable(model, near, float(station), angle):
            surface = model.surface(float(station), angle)
            if surface is not None:
                point, normal = surface
                points[k], poses[k], known[k] = point, task_pose(point + stand_off * normal, -normal), True
    edges = np.flatnonzero(np.diff(np.concatenate([[0], known.astype(np.int8), [0]])))
    return [
        _Segment(pass_index, angle, stations[a:b], points[a:b], poses[a:b])
        for a, b in zip(edges[::2], edges[1::2], strict=True)
        if b - a >= 2
    ]


def _areas(
    model: WallModel,
    near: BoolArray,
    profile: _Profile,
    stations: tuple[float, float],
    angles: tuple[float, float],
    sample_m: float,
) -> tuple[float, float]:
    """(selected, planned) area [m^2] of the selected area, by the trapezoid rule on
    samples about `sample_m` apart along the tunnel and the profile."""
    arc = profile.length(np.array(angles))
    xs = np.linspace(*stations, max(2, math.ceil((stations[1] - stations[0]) / sample_m) + 1))
    ss = np.linspace(arc[0], arc[1], max(2, math.ceil((arc[1] - arc[0]) / sample_m) + 1))
    ts = profile.angle(ss)
    wx = np.full(len(xs), xs[1] - xs[0])
    wx[[0, -1]] *= 0.5
    ws = np.full(len(ss), ss[1] - ss[0])
    ws[[0, -1]] *= 0.5
    ok = np.array([[_sprayable(model, near, float(x), float(t)) for t in ts] for x in xs])
    weights = np.outer(wx, ws)
    return float(weights.sum()), float(weights[ok].sum())


def _unreachable(robot: Any, poses: list[FloatArray]) -> list[FloatArray]:
    """The poses no q3 of REACH_Q3_M reaches within limits (continuation seeds)."""
    missing = []
    seeds: dict[float, FloatArray] = {}
    for pose in poses:
        reached = False
        for q3 in REACH_Q3_M:
            seed = seeds.get(q3)
            if seed is None:
                seed = constrained_seed(robot, q3)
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
    overlap_m: float | None = None,
    clearance_m: float | None = None,
) -> AreaPlan:
    """Plan the automatic spraying of a selected area of the measured wall (module doc).

    target_thickness_m: layer h [m] > 0. flow_m3s: concrete flow Q [m^3/s] > 0.
    stand_off_m: nozzle to wall along the measured normal [m].
    spray: the deposition model (default SprayModel.from_robot(robot), or SprayModel()).
    robot: when given, a sample of the poses must be reachable (solve_constrained).
    spacing_m: line spacing [m] in (0, 2 sigma_eff]; None: 1.5 sigma_eff.
    max_speed_m_s: fastest allowed pass [m/s]. max_layer_m: thickest layer of one pass [m]
        (process.md: 75-150 mm). retract_m: back-off along the jet to cross a gap [m].
    overlap_m: the raster reaches this far beyond the selected area [m] >= 0 (None:
        1.5 sigma_eff). clearance_m: the pump is off within this distance of a gap [m]
        >= 0 (None: 2 sigma_eff).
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
    if not 0.1 * sigma <= wanted <= 2.0 * sigma * (1 + 1e-12):
        raise InputError(
            f"spacing_m: {spacing_m!r}; valid: 0.1 sigma_eff to 2 sigma_eff = {0.1 * sigma:.4g}"
            f" to {2 * sigma:.4g} m"
        )
    overlap = 1.5 * sigma if overlap_m is None else _nonnegative("overlap_m", overlap_m)
    clearance = 2.0 * sigma if clearance_m is None else _nonnegative("clearance_m", clearance_m)
    grid = model.grid

    # passes: equal arc length along the measured profile, from the lower edge (farther
    # from the crown) to the upper one, reaching the overlap beyond the selected area
    profile = _Profile(model)
    near = _near_gap(model, clearance, profile.radius_m)
    edge_arc = profile.length(np.array([grid.angle_from_rad, grid.angle_to_rad]))
    arc_lo = max(float(profile.length(angles[0])) - overlap, float(edge_arc[0]))
    arc_hi = min(float(profile.length(angles[1])) + overlap, float(edge_arc[1]))
    count = max(2, math.ceil((arc_hi - arc_lo) / wanted - 1e-9) + 1)
    spacing = (arc_hi - arc_lo) / (count - 1)
    lower_first = abs(angles[1]) > abs(angles[0])
    arcs = np.linspace(arc_hi, arc_lo, count) if lower_first else np.linspace(arc_lo, arc_hi, count)
    ordered = np.asarray(profile.angle(arcs), dtype=np.float64)
    if ordered.min() < 0.0 < ordered.max():  # across the crown: both sides bottom-up, in turn
        ordered = ordered[np.argsort(-np.abs(ordered), kind="stable")]
    reach = (
        max(stations_range[0] - overlap, grid.station_from_m),
        min(stations_range[1] + overlap, grid.station_to_m),
    )
    sample_m = min(0.02, 0.5 * (grid.station_to_m - grid.station_from_m) / grid.station_cells)
    stations = np.linspace(*reach, max(2, math.ceil((reach[1] - reach[0]) / sample_m) + 1))
    layers = max(1, math.ceil(target / max_layer - 1e-9))
    layer = target / layers

    segments: list[list[_Segment]] = []
    rebound = np.full(count, math.nan)
    for k, angle in enumerate(ordered):
        along = stations if k % 2 == 0 else stations[::-1]
        pieces = _segments(model, near, along, float(angle), stand_off, k)
        segments.append(pieces)
        if pieces:
            jets = jets_of(np.vstack([p.poses for p in pieces]))
            normal_up = float(np.median(-jets @ np.asarray(spray.up)))
            rebound[k] = float(spray.rebound.fraction(1.0, stand_off, normal_up))
    selected, planned = _areas(model, near, profile, stations_range, angles, sample_m)
    if not model.coverage.any():  # no profile to measure the area along
        selected = planned = math.nan
    gap = selected - planned if math.isfinite(selected) else math.nan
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
    estimate = layers * float(np.sum((reach[1] - reach[0]) / speeds)) if (speeds > 0).all() else math.inf
    if estimate > MAX_PLAN_DURATION_S and not reasons:
        reasons.append(
            f"the passes alone would take {estimate:.0f} s, more than {MAX_PLAN_DURATION_S:.0f} s for one"
            f" plan (speeds down to {speeds.min():.3g} m/s); select a smaller area, a higher flow or"
            " a thinner layer"
        )
    if robot is not None and sprayed and not reasons:
        ends = [pose for p in sprayed for pose in (p.poses[0], p.poses[len(p.poses) // 2], p.poses[-1])]
        pick = np.unique(np.linspace(0, len(ends) - 1, min(REACH_SAMPLES, len(ends))).round().astype(int))
        for pose in _unreachable(robot, [ends[i] for i in pick]):
            reasons.append(f"out of reach: nozzle pose {np.round(pose, 3).tolist()} (x, y, z, alpha, beta)")
    notes = []
    if math.isfinite(gap) and gap > 1e-9 and not reasons:
        notes.append(
            f"gaps in the scan skipped: {gap:.3g} m^2 of {selected:.3g} m^2 per layer"
            f" (unknown wall and {clearance:.3g} m around it)"
        )
    short = [
        name
        for name, wanted_edge, got in (
            ("station_from", stations_range[0] - overlap, reach[0]),
            ("station_to", stations_range[1] + overlap, reach[1]),
        )
        if abs(wanted_edge - got) > 1e-9
    ]
    if arc_lo > float(profile.length(angles[0])) - overlap + 1e-9:
        short.append("angle_from")
    if arc_hi < float(profile.length(angles[1])) + overlap - 1e-9:
        short.append("angle_to")
    if short and not reasons:
        notes.append(
            f"the scan ends within the {overlap:.3g} m overlap beyond {', '.join(short)}:"
            " the layer thins towards that edge"
        )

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
            overlap_m=overlap,
            clearance_m=clearance,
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
        f" {layers} x {layer * 1e3:.0f} mm, {count} passes, spacing {spacing:.3g} m,"
        f" overlap {overlap:.3g} m"
    )
    return result(path_table_from(points, (len(points) - 1) * 1e-3, description), pump_on)
