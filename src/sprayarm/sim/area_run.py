"""Automatic area spraying from end to end: scan, plan, spray, scan again, measure.

`run_area_spray(scenario)` for a scenario whose trajectory is an AreaPath:

1. the tunnel: the scenario's profile with a rough rock wall (tunnel.RockWall), as a
   triangle mesh for the scanner;
2. measuring (paper 5): the arm runs a scan program over the selected area plus a
   margin, the scanner (the robot description's `scanner:`, with dust dropouts) scans at
   every pose, and the points are fitted to a wall model (tunnel.fit_wall). A scan
   pose aimed into the selected area that the arm cannot reach refuses the area (the
   vehicle must move);
3. planning: plan.plan_area over the wall model (a refused plan stops here and is
   reported, with the scan kept);
4. spraying: the plan in the closed loop (sim.run.run_scenario: resolver, hydraulics,
   control unit); concrete flows where the plan's pump is on and the path advances (a
   stalled path, e.g. after a stop, stops the concrete), and is deposited by the spray
   model onto the mesh's triangles (spray.Deposition, every 10 ms);
5. rescanning: the mesh with every vertex moved inward by the layer around it (the
   area-weighted thickness of its triangles, along its normal) is scanned by the same
   program, with new noise, and fitted on the same grid;
6. measuring the layer (sim.layer): per cell of the wall model, the fall of the fitted
   radius from before to after, projected on the wall's normal; cells without data in
   either scan stay unknown. Zone statistics, volume per tunnel metre and the comparison
   with the deposited layer (the simulation's truth, per cell) follow.

Everything is deterministic per scenario seed and tunnel roughness seed.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any, NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError, ScenarioError
from sprayarm.plan import AreaPlan, plan_area, scan_program
from sprayarm.robot import Robot, load_robot
from sprayarm.robot.description import read_parameter_file
from sprayarm.robot.jet import jets_of
from sprayarm.sim.budget import check_budget, mesh_stations
from sprayarm.sim.run import RunResult, run_scenario
from sprayarm.sim.scenario import AreaPath, AutomaticPath, Scenario, TunnelSpec
from sprayarm.spray import (
    Deposition,
    SprayModel,
    SprayResult,
    WallCells,
    triangle_cells,
    zone_statistics,
)
from sprayarm.spray.layer import Area, Layer, ZoneFigures, layer_figures, layer_grid, measure_layer
from sprayarm.tunnel import (
    Alignment,
    LaserScanner,
    MeshIndex,
    RockWall,
    Roughness,
    ScanCloud,
    ScannerSpec,
    circular_profile,
    horseshoe_profile,
    measure,
    scanner_from_mapping,
    t_profile,
)
from sprayarm.tunnel.profile_file import load_profile_csv
from sprayarm.tunnel.wall_model import WallGrid, WallModel, fit_wall

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Concrete is deposited every this many control ticks (10 ms at 1 kHz).
DEPOSIT_STRIDE = 10
#: The wall's triangles receive concrete this many sigma_eff beyond the raster (the
#: deposition's cut-off is 4 sigma_eff).
CELL_MARGIN_SIGMAS = 4.5


class SurveyArea(Area, Protocol):
    """What the measuring and the layer need of a trajectory (AreaPath, AutomaticPath):
    the area (sim.layer.Area) and how to scan it."""

    @property
    def stand_off_m(self) -> float: ...
    @property
    def scan_station_step_m(self) -> float: ...
    @property
    def scan_angle_step_rad(self) -> float: ...
    @property
    def dust_dropout(self) -> float: ...
    @property
    def cell_m(self) -> float: ...


@dataclass(frozen=True, eq=False)
class AreaRun:
    """Everything an area run produced. status: "sprayed" (the path completed), "stopped"
    (the loop ended early: summary["fault"]; the layer is what was sprayed), "refused"
    (plan.reasons), or for the automatic mode without concrete "guided"."""

    scenario: Scenario
    status: str
    wall: RockWall
    grid: WallGrid
    scanner: ScannerSpec
    scan_before: ScanCloud
    model_before: WallModel
    plan: AreaPlan | None  # None for the automatic mode (the operator guides the nozzle)
    run: RunResult | None = None
    cells: WallCells | None = None
    sprayed: SprayResult | None = None
    sprayed_vertices: FloatArray | None = None
    scan_after: ScanCloud | None = None
    model_after: WallModel | None = None
    layer: Layer | None = None
    summary: dict[str, Any] | None = None
    automatic: dict[str, Any] | None = None  # the automatic mode's figures (sim.automatic_run)
    reasons: tuple[str, ...] = ()  # why it was refused


def rock_wall(spec: TunnelSpec, *, stations_m: tuple[float, float] | None = None) -> RockWall:
    """The scenario's rock wall; bad values raise ScenarioError naming the tunnel field.
    stations_m: the stations the run scans and sprays [m] (sim.budget.mesh_stations):
    the mesh covers only these, so that a long tunnel costs what that part of it costs
    (RockWall mesh_stations); None: the whole tunnel is meshed."""
    start, face = spec.start_station_m, spec.face_station_m
    if stations_m is not None and not (stations_m[0] < face and stations_m[1] > start):
        raise ScenarioError(
            f"trajectory: stations {stations_m[0]:g}..{stations_m[1]:g} m lie outside the tunnel,"
            f" tunnel.stations {start:g}..{face:g} m"
        )
    try:
        if spec.profile_file is not None:
            profile = load_profile_csv(spec.profile_file)
        elif spec.profile == "circular" and spec.profile_size_m is not None:
            profile = circular_profile(*spec.profile_size_m)
        elif spec.profile == "horseshoe" and spec.profile_size_m is not None:
            profile = horseshoe_profile(*spec.profile_size_m)
        else:
            profile = t_profile(spec.profile)
        roughness = Roughness(
            rms_m=spec.roughness_rms_m,
            mean_m=spec.roughness_mean_m,
            correlation_length_m=spec.correlation_length_m,
            seed=spec.roughness_seed,
        )
        return RockWall(
            profile,
            alignment=Alignment(start, face),
            roughness=roughness,
            mesh_spacing_m=spec.mesh_spacing_m,
            mesh_stations=stations_m,
        )
    except InputError as err:
        raise ScenarioError(f"tunnel: {err}") from None


def _scanner(robot: Robot, area: SurveyArea, seed: int) -> LaserScanner:
    node = read_parameter_file(robot.parameter_path).raw_scanner if robot.parameter_path else None
    scanner = scanner_from_mapping(node, seed=seed) if node is not None else LaserScanner(seed=seed)
    spec: ScannerSpec = replace(scanner.spec, dropout_probability=area.dust_dropout)
    return LaserScanner(spec, scanner.mount, seed=seed)


def scan_grid(wall: RockWall, area: SurveyArea, margin_m: float) -> WallGrid:
    """The wall model's grid: the selected area and `margin_m` around it, cells of about
    area.cell_m, about the profile's pole (sim.layer.layer_grid)."""
    stations = (area.station_from_m - margin_m, area.station_to_m + margin_m)
    start, face = wall.alignment.start_station_m, wall.alignment.face_station_m
    if stations[0] < start or stations[1] > face:
        raise ScenarioError(
            f"trajectory: stations {stations[0]:g}..{stations[1]:g} m (the area and its {margin_m:.3g} m"
            f" scan margin) leave the tunnel, stations {start:g}..{face:g} m"
        )
    middle = 0.5 * (area.from_rad + area.to_rad)
    return layer_grid(
        area,
        cell_m=area.cell_m,
        margin_m=margin_m,
        centre_y_m=float(wall.pole[0]),
        centre_z_m=float(wall.pole[1]),
        radius_m=float(wall.design_radius(np.array([middle]))[0]),
    )


def wet_triangles(wall: RockWall, spec: TunnelSpec) -> BoolArray | None:
    """The mesh triangles inside the tunnel's wet patches (their centroid's station and
    wall angle about the pole), None without patches."""
    if not spec.wet_patches:
        return None
    mesh = wall.mesh
    centroids = mesh.vertices[mesh.faces].mean(axis=1)
    angles = np.arctan2(centroids[:, 1] - wall.pole[0], centroids[:, 2] - wall.pole[1])
    dark = np.zeros(len(mesh.faces), dtype=np.bool_)
    for s0, s1, a0, a1 in spec.wet_patches:
        dark |= (centroids[:, 0] >= s0) & (centroids[:, 0] <= s1) & (angles >= a0) & (angles <= a1)
    return dark


def _cell_faces(wall: RockWall, grid: WallGrid, margin_m: float) -> NDArray[np.int64]:
    """Indices of the mesh triangles that can receive concrete: the grid and margin_m
    around it."""
    mesh = wall.mesh
    centroids = mesh.vertices[mesh.faces].mean(axis=1)
    angles = np.arctan2(centroids[:, 1] - grid.centre_y_m, centroids[:, 2] - grid.centre_z_m)
    radius = float(np.median(wall.design_radius(np.array([grid.angle_from_rad, grid.angle_to_rad]))))
    keep = (
        (centroids[:, 0] > grid.station_from_m - margin_m)
        & (centroids[:, 0] < grid.station_to_m + margin_m)
        & (angles > grid.angle_from_rad - margin_m / radius)
        & (angles < grid.angle_to_rad + margin_m / radius)
        & (centroids[:, 0] < wall.alignment.face_station_m - 1e-6)  # not the face
    )
    return np.flatnonzero(keep)


def sprayed_vertices(
    vertices: FloatArray, faces: NDArray[np.int64], cell_faces: NDArray[np.int64], thickness_m: FloatArray
) -> FloatArray:
    """Mesh vertices moved inward by the layer: each vertex by the area-weighted mean
    thickness of the triangles around it (0 for triangles without concrete), along its
    area-weighted inward normal. The mesh is wound with its normals into the rock."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    cross = np.cross(b - a, c - a)  # 2 area, pointing into the rock
    area = 0.5 * np.linalg.norm(cross, axis=1)
    thickness = np.zeros(len(faces))
    thickness[cell_faces] = thickness_m
    weight = np.zeros(len(vertices))
    layer = np.zeros(len(vertices))
    normal = np.zeros((len(vertices), 3))
    for k in range(3):
        np.add.at(weight, faces[:, k], area)
        np.add.at(layer, faces[:, k], area * thickness)
        np.add.at(normal, faces[:, k], -cross)
    layer /= np.maximum(weight, 1e-300)
    length = np.linalg.norm(normal, axis=1)
    moved = layer > 0.0
    out = vertices.copy()
    out[moved] += (layer[moved] / length[moved])[:, None] * normal[moved]
    return out


def target_thickness(scenario: Scenario) -> float:
    """The layer the statistics compare with [m]: the area's target, or the automatic
    mode's reference layer."""
    spec = scenario.trajectory
    value = getattr(spec, "thickness_m", None)
    if value is None:
        raise ScenarioError(f"scenario {scenario.name!r}: a {spec.kind} trajectory has no layer thickness")
    return float(value)


def summarise_area(area_run: AreaRun, wall_s: float) -> dict[str, Any]:
    """The area figures of summary.json (thickness from the scans unless named deposited)."""
    area = area_run.scenario.trajectory
    if not isinstance(area, AreaPath | AutomaticPath):
        raise ScenarioError(
            f"trajectory kind {area.kind!r}: an area figure needs an 'area' or 'automatic' trajectory"
        )
    plan = area_run.plan
    before = area_run.scan_before.counts()
    summary: dict[str, Any] = {"status": area_run.status}
    if area_run.reasons:
        summary["reasons"] = list(area_run.reasons)
    if plan is not None:
        summary["plan"] = {
            "status": plan.status,
            "reasons": list(plan.reasons),
            "spacing_m": plan.spacing_m,
            "sigma_effective_m": plan.sigma_effective_m,
            "layers": plan.layers,
            "passes": plan.passes,
            "segments": plan.segments,
            "pass_speeds_m_s": plan.pass_speeds_m_s.tolist(),
            "overlap_m": plan.overlap_m,
            "clearance_m": plan.clearance_m,
            "selected_area_m2": plan.selected_area_m2,
            "planned_area_m2": plan.planned_area_m2,
            "gap_area_m2": plan.gap_area_m2,
            "duration_s": plan.path.duration_s if plan.path is not None else None,
        }
    if area_run.automatic is not None:
        summary["automatic"] = area_run.automatic
    summary.update(
        {
            "scan_before": {"readings": before, "coverage": area_run.model_before.covered_fraction},
            "target_thickness_mm": target_thickness(area_run.scenario) * 1e3,
            "area_wall_time_s": wall_s,
        }
    )
    layer, sprayed, run = area_run.layer, area_run.sprayed, area_run.run
    if layer is None or sprayed is None or run is None or area_run.model_after is None:
        return summary
    target = target_thickness(area_run.scenario)
    grid = area_run.grid
    measured = layer_figures(layer, area, grid, target).as_dict()
    deposited = zone_statistics(layer.deposited_m, layer.areas_m2, target_m=target, zone=layer.selected)
    both = layer.selected & np.isfinite(layer.scanned_m) & np.isfinite(layer.deposited_m)
    difference = (layer.scanned_m - layer.deposited_m)[both]
    weights = layer.areas_m2[both]
    unknown = ~area_run.model_before.coverage.ravel()
    on_unknown = layer.deposited_m[unknown & np.isfinite(layer.deposited_m)]
    spec = area_run.scan_after.counts() if area_run.scan_after is not None else {}
    noise = _scanner_noise(area_run)
    summary.update(measured)
    summary.update(
        {
            # the simulation's truth over the cells the scan before could not measure
            "deposited_on_unknown_wall_max_mm": float(on_unknown.max()) * 1e3 if on_unknown.size else None,
            "rebound_fraction": sprayed.rebound_share,
            "concrete_sprayed_m3": sprayed.sprayed_m3,
            "concrete_on_wall_m3": sprayed.on_wall_m3,
            "concrete_rebound_m3": sprayed.rebound_m3,
            "concrete_overspray_m3": sprayed.overspray_m3,
            "mass_balance_m3": sprayed.balance_m3,
            "deposited": ZoneFigures.of(deposited).as_dict(),
            "scan_vs_deposited": {
                "cells": int(both.sum()),
                "mean_difference_mm": float(difference @ weights / weights.sum()) * 1e3
                if both.any()
                else None,
                "rms_difference_mm": (
                    float(math.sqrt((difference**2) @ weights / weights.sum())) * 1e3 if both.any() else None
                ),
                "max_abs_difference_mm": float(np.abs(difference).max()) * 1e3 if both.any() else None,
                "scanner_range_noise_mm": noise * 1e3,
            },
            "scan_after": {"readings": spec, "coverage": area_run.model_after.covered_fraction},
        }
    )
    return summary


def _scanner_noise(area_run: AreaRun) -> float:
    """1 sigma of one range reading [m]: the noise and the resolution step (uniform)."""
    spec = area_run.scanner
    return math.sqrt(spec.range_noise_sigma_m**2 + spec.range_resolution_m**2 / 12.0)


@dataclass(frozen=True, eq=False)
class Survey:
    """The measuring run before spraying and what it needs again for the rescan."""

    robot: Robot
    wall: RockWall
    grid: WallGrid
    scanner: LaserScanner
    qs: FloatArray  # the scan program's reached configurations
    dark: BoolArray | None
    cloud: ScanCloud
    model: WallModel
    unreachable: FloatArray  # (U, 2) station [m] and wall angle [rad] of the scan aims not reached


def survey(scenario: Scenario, area: SurveyArea, margin_m: float, robot: Robot | None = None) -> Survey:
    """Build the tunnel, run the scan program over the area and `margin_m` around it, fit
    the wall model (module docstring, steps 1-2)."""
    robot = robot if robot is not None else load_robot(scenario.robot)
    wall = rock_wall(scenario.tunnel, stations_m=mesh_stations(scenario, margin_m, robot))
    grid = scan_grid(wall, area, margin_m)
    mesh = wall.mesh
    index = MeshIndex(mesh.vertices, mesh.faces)
    scanner = _scanner(robot, area, scenario.seed)
    program = scan_program(
        robot,
        wall,
        stations_m=(grid.station_from_m, grid.station_to_m),
        angles_rad=(grid.angle_from_rad, grid.angle_to_rad),
        station_step_m=area.scan_station_step_m,
        angle_step_rad=area.scan_angle_step_rad,
        stand_off_m=area.stand_off_m,
        q3=scenario.q3_start_m,
    )
    if not program.converged.any():
        raise ScenarioError(
            f"trajectory: the arm reaches none of the {len(program.targets)} scan poses over stations"
            f" {grid.station_from_m:g}..{grid.station_to_m:g} m; the selected area is out of reach"
        )
    dark = wet_triangles(wall, scenario.tunnel)
    cloud, _ = measure(robot, index, program.reachable, scanner, dark=dark)
    model = fit_wall(cloud.valid_points(), grid)
    missed = np.column_stack([program.stations_m, program.angles_rad])[~program.converged]
    return Survey(robot, wall, grid, scanner, program.reachable, dark, cloud, model, missed)


def out_of_reach(found: Survey, area: Area) -> list[str]:
    """Why the selected area cannot be sprayed from here: the scan aims inside it that
    the arm could not reach (within its joint limits)."""
    aims = found.unreachable
    if not len(aims):
        return []
    inside = (
        (aims[:, 0] >= area.station_from_m)
        & (aims[:, 0] <= area.station_to_m)
        & (aims[:, 1] >= area.from_rad)
        & (aims[:, 1] <= area.to_rad)
    )
    if not inside.any():
        return []
    bad = aims[inside]
    return [
        f"out of reach: {int(inside.sum())} scan poses aimed into the selected area cannot be reached"
        f" (stations {bad[:, 0].min():.2f}..{bad[:, 0].max():.2f} m, angles"
        f" {np.degrees(bad[:, 1].min()):.0f}..{np.degrees(bad[:, 1].max()):.0f} deg); move the vehicle"
        " or select an area within the arm's reach"
    ]


class Sprayed(NamedTuple):
    """What spraying and the rescan add to an AreaRun (its fields of the same names)."""

    cells: WallCells
    sprayed: SprayResult
    sprayed_vertices: FloatArray
    scan_after: ScanCloud
    model_after: WallModel
    layer: Layer


def spray_and_rescan(
    found: Survey,
    area: SurveyArea,
    run: RunResult,
    pump: BoolArray,
    flow_m3s: float,
    spray: SprayModel,
    reach_m: float,
) -> Sprayed:
    """Deposit the run's concrete on the mesh's triangles within reach_m of the grid,
    move the mesh by the layer, scan it again with the same program and measure the
    layer (module docstring, steps 4-6)."""
    mesh = found.wall.mesh
    dt = float(run.time_s[1] - run.time_s[0]) if len(run.time_s) > 1 else 1e-3
    faces = _cell_faces(found.wall, found.grid, reach_m)
    cells = triangle_cells(mesh.vertices, mesh.faces[faces], flip_normals=True)
    sprayed = Deposition(cells, spray).spray(
        run.x[:, :3], jets_of(run.x), pump, flow_m3s, dt, stride=DEPOSIT_STRIDE
    )
    moved = sprayed_vertices(mesh.vertices, mesh.faces, faces, np.asarray(sprayed.thickness_m))
    after, _ = measure(found.robot, MeshIndex(moved, mesh.faces), found.qs, found.scanner, dark=found.dark)
    model_after = fit_wall(after.valid_points(), found.grid)
    layer = measure_layer(found.model, model_after, area, cells, np.asarray(sprayed.thickness_m))
    return Sprayed(cells, sprayed, moved, after, model_after, layer)


def run_area_spray(
    scenario: Scenario, *, robot: Robot | None = None, progress: bool | None = None
) -> AreaRun:
    """Scan, plan, spray, rescan and measure (module docstring). A refused plan returns
    an AreaRun with status "refused" and the scan before; bad input raises
    ScenarioError or InputError naming it."""
    check_budget(scenario, robot=robot)
    area = scenario.trajectory
    if not isinstance(area, AreaPath):
        raise ScenarioError(f"scenario {scenario.name!r}: trajectory kind {area.kind!r} is not 'area'")
    started = time.perf_counter()
    robot = robot if robot is not None else load_robot(scenario.robot)
    spray = SprayModel.from_robot(robot)
    sigma = float(spray.sigma_effective_m(area.stand_off_m))
    overlap = 1.5 * sigma if area.overlap_m is None else area.overlap_m
    margin = overlap + 0.1 if area.scan_margin_m is None else area.scan_margin_m
    found = survey(scenario, area, margin, robot)
    reach_reasons = out_of_reach(found, area)
    if reach_reasons:
        base = AreaRun(
            scenario, "refused", found.wall, found.grid, found.scanner.spec, found.cloud, found.model, None,
            reasons=tuple(reach_reasons),
        )  # fmt: skip
        return replace(base, summary=summarise_area(base, time.perf_counter() - started))
    plan = plan_area(
        found.model,
        station_from_m=area.station_from_m,
        station_to_m=area.station_to_m,
        angle_from_rad=area.from_rad,
        angle_to_rad=area.to_rad,
        target_thickness_m=area.thickness_m,
        flow_m3s=area.flow_m3s,
        stand_off_m=area.stand_off_m,
        spray=spray,
        robot=robot,
        spacing_m=area.spacing_m,
        max_speed_m_s=area.max_speed_m_s,
        overlap_m=area.overlap_m,
        clearance_m=area.clearance_m,
    )
    base = AreaRun(
        scenario, "refused", found.wall, found.grid, found.scanner.spec, found.cloud, found.model, plan,
        reasons=() if plan.ok else plan.reasons,
    )  # fmt: skip
    if not plan.ok or plan.path is None:
        return replace(base, summary=summarise_area(base, time.perf_counter() - started))
    run = run_scenario(scenario, robot=robot, path=plan.path, pump=plan.pump_on, progress=progress)
    pump = np.asarray(run.pump_on, dtype=np.bool_)  # the tick's pump state
    reach = overlap + CELL_MARGIN_SIGMAS * sigma
    done = spray_and_rescan(found, area, run, pump, area.flow_m3s, spray, reach)
    return finish(replace(base, status=run_status(run), run=run, **done._asdict()), run, started)


def run_status(run: RunResult) -> str:
    """ "sprayed" when the loop completed the path, else "stopped" (the supervisor's
    fault, or the control unit, ended it early: the layer is what was sprayed until then)."""
    return "sprayed" if run.figures is not None and run.figures.completed else "stopped"


def finish(result: AreaRun, run: RunResult, started: float) -> AreaRun:
    """The summary: the run's, the area's and the end-to-end real-time factor."""
    wall_s = time.perf_counter() - started
    summary = dict(run.summary)
    summary.update(summarise_area(result, wall_s))
    duration = float(run.time_s[-1]) if len(run.time_s) else 0.0
    summary["realtime_factor_end_to_end"] = duration / wall_s if wall_s > 0 else None
    return replace(result, summary=summary)
