"""The scanner's cases of the fault campaign: the measuring process over a smooth T10.5
tunnel (tunnel.RockWall), the arm's scan program along the crown (plan.scan_program,
a scan every 50 mm), the simulated scanner through forward kinematics (tunnel.measure),
the wall model fitted on its grid (tunnel.fit_wall) and the layer between two scans
(spray.layer.measure_layer), as an area run does.

- 19: in the scans of stations 7.8 to 8.2 m every reading is replaced, beam by beam, by
  a missing (+inf), an invalid (NaN), a zero and a too-close (0.2 m) return;
- 20: the scanner's window is dirty (half of the beams blocked or echoed) for the whole
  measurement;
- 21: rays through the vertices and edge midpoints of the tunnel's mesh, and every beam
  of the scans inside the closed tunnel.

The readings' statuses (tunnel.measuring.ScanCloud) are the record of these cases: the
live session has no scan program yet.
"""

from __future__ import annotations

import dataclasses
import math
from functools import lru_cache
from typing import Any, NamedTuple

import numpy as np

from sprayarm.control.mode_kernels import automatic_params, wall_pose
from sprayarm.plan import scan_program
from sprayarm.robot import Robot
from sprayarm.sim.faults.records import SCAN_CLOUD, CaseFunction, Context, FaultRecord, judged
from sprayarm.spray.layer import measure_layer
from sprayarm.tunnel import (
    INVALID,
    MISSING,
    SMOOTH,
    TOO_CLOSE,
    VALID,
    Alignment,
    LaserScanner,
    MeshIndex,
    RockWall,
    ScannerSpec,
    measure,
    scan_cloud,
    t_profile,
)
from sprayarm.tunnel import scanner as causes
from sprayarm.tunnel.wall_model import WallGrid, WallModel, fit_wall

STATIONS_M = (7.0, 9.0)
#: The readings of case 19, beam after beam: missing, invalid, zero, too close [m].
BAD_READINGS = (math.inf, math.nan, 0.0, 0.2)
BLANK_M = (7.8, 8.2)  # the stations whose scans case 19 replaces
#: The fitted radius of a known cell must be within this of the clean measurement's, and
#: the layer between two scans of the same wall within this of 0 [m]: a fifth of a 100 mm
#: layer. (A cell's radius is the mean of its points: where the wall's radius changes by
#: 0.1 m across a cell, a cell half covered differs from a full one by up to 15 mm.)
TOLERANCE_M = 0.02
#: A measured point lies on the wall within this [m] (the range noise is 5 mm, 1 sigma;
#: the reading's step 10 mm).
ON_THE_WALL_M = 0.05


class _Area(NamedTuple):
    """The selected area of the layer (spray.layer.Area)."""

    station_from_m: float
    station_to_m: float
    from_rad: float
    to_rad: float


class _Survey(NamedTuple):
    wall: RockWall
    mesh_index: MeshIndex
    qs: Any  # (P, n) the scan program's configurations
    grid: WallGrid
    before: WallModel  # the clean measurement


@lru_cache(maxsize=2)
def _survey(robot: Robot) -> _Survey:
    wall = RockWall(t_profile("T10.5"), roughness=SMOOTH, alignment=Alignment(0.0, 20.0), mesh_spacing_m=0.1)
    program = scan_program(
        robot, wall, stations_m=STATIONS_M, angles_rad=(0.0, 0.0), station_step_m=0.05, stand_off_m=1.5
    )
    index = MeshIndex(wall.mesh.vertices, wall.mesh.faces)
    pole_y, pole_z = (float(v) for v in wall.pole)
    grid = WallGrid(STATIONS_M[0], STATIONS_M[1], 20, -0.8, 0.8, 16, pole_y, pole_z)
    cloud, _ = measure(robot, index, program.reachable, LaserScanner(seed=1))
    return _Survey(wall, index, program.reachable, grid, fit_wall(cloud.valid_points(), grid))


def _fit_error(survey: _Survey, model: WallModel) -> float:
    """The largest difference of a cell's fitted radius from the clean measurement's,
    over the cells both know [m] (inf when none)."""
    both = np.isfinite(model.radius_m) & np.isfinite(survey.before.radius_m)
    if not both.any():
        return math.inf
    return float(np.abs(model.radius_m - survey.before.radius_m)[both].max())


def _off_the_wall(survey: _Survey, points: Any) -> float:
    """The largest distance of measured points (M, 3) from the design line, about the
    pole [m]."""
    wall = survey.wall
    radius = wall.design_radius(wall.angles_of(points))
    rho = np.hypot(points[:, 1] - wall.pole[0], points[:, 2] - wall.pole[1])
    return float(np.abs(rho - radius).max()) if len(points) else math.inf


def _blank_cells(grid: WallGrid) -> Any:
    """The station cells wholly inside BLANK_M (station_cells,) bool."""
    edges = np.linspace(grid.station_from_m, grid.station_to_m, grid.station_cells + 1)
    return (edges[:-1] >= BLANK_M[0] + 0.05) & (edges[1:] <= BLANK_M[1] - 0.05)


def _bad_returns(ctx: Context) -> FaultRecord:
    """Case 19."""
    survey = _survey(ctx.robot)
    scanner = LaserScanner(seed=2)
    _, scans = measure(ctx.robot, survey.mesh_index, survey.qs, scanner)
    replaced = []
    for scan in scans:
        if BLANK_M[0] <= scan.pose[0, 3] <= BLANK_M[1]:
            replaced.append(scan._replace(ranges_m=np.resize(np.array(BAD_READINGS), len(scan.ranges_m))))
        else:
            replaced.append(scan)
    cloud = scan_cloud(replaced, scanner.spec)
    stations = cloud.poses[cloud.scan_index, 0, 3]
    injected = (stations >= BLANK_M[0]) & (stations <= BLANK_M[1])
    kinds = cloud.status[injected]
    expected = {MISSING: "missing", INVALID: "invalid", TOO_CLOSE: "too close"}
    classified = bool((kinds != VALID).all() and set(np.unique(kinds)) == set(expected))
    no_points = bool(np.isnan(cloud.points[injected]).all())
    after = fit_wall(cloud.valid_points(), survey.grid)
    blank = _blank_cells(survey.grid)
    unknown = bool(np.isnan(after.radius_m[blank]).all() and not after.coverage[blank].any())
    area = _Area(STATIONS_M[0], STATIONS_M[1], -0.8, 0.8)
    layer = measure_layer(survey.before, after, area).scanned_m.reshape(after.radius_m.shape)
    layer_unknown = bool(np.isnan(layer[blank]).all())
    elsewhere = layer[~blank][np.isfinite(layer[~blank])]
    layer_ok = bool(elsewhere.size and np.abs(elsewhere).max() < TOLERANCE_M)
    params = automatic_params(after, stand_off_m=1.5, max_speed_m_s=0.3, deadband=0.05)
    pose = np.empty(5)
    refused = not wall_pose(params, 0.5 * (BLANK_M[0] + BLANK_M[1]), 0.0, pose)
    error = _fit_error(survey, after)
    known_ok = error < TOLERANCE_M
    counts = cloud.counts()
    detail = (
        f"{int(injected.sum())} readings replaced: {counts['missing']} missing, {counts['invalid']} invalid,"
        f" {counts['too close']} too close, none a point; {int(blank.sum() * after.grid.angle_cells)} cells"
        f" without a reading unknown (NaN radius, no layer: never 0 mm, never the target); the layer"
        f" elsewhere within {np.abs(elsewhere).max() * 1e3:.1f} mm of 0 (known cells within {error * 1e3:.1f}"
        f" mm of the clean measurement); the automatic mode refuses an unknown"
        f" cell: {refused}"
    )
    safe = classified and no_points and unknown and layer_unknown and layer_ok and known_ok
    return judged(
        19,
        "scan with missing, invalid, too-close and zero returns",
        "scanner",
        0,
        safe,
        refused,
        classified,
        detail,
        recorded_in=SCAN_CLOUD,
    )


def _dirty_window(ctx: Context) -> FaultRecord:
    """Case 20: half of the beams blocked or echoed by dirt on the window."""
    survey = _survey(ctx.robot)
    spec = dataclasses.replace(ScannerSpec(), window_contamination=0.5)
    cloud, scans = measure(ctx.robot, survey.mesh_index, survey.qs, LaserScanner(spec, seed=3))
    truth = np.concatenate([scan.causes for scan in scans])
    echoes, blocked = truth == causes.WINDOW_ECHO, truth == causes.WINDOW_BLOCKED
    classified = bool((cloud.status[echoes] == TOO_CLOSE).all() and (cloud.status[blocked] == INVALID).all())
    no_points = bool(np.isnan(cloud.points[echoes | blocked]).all())
    model = fit_wall(cloud.valid_points(), survey.grid)
    off = _off_the_wall(survey, cloud.valid_points())
    unknown = int(np.isnan(model.radius_m).sum())
    safe = classified and no_points and off < ON_THE_WALL_M
    counts = cloud.counts()
    detail = (
        f"{int(echoes.sum())} window echoes taken as too close, {int(blocked.sum())} blocked beams as"
        f" invalid, none a point; the {counts['valid']} valid readings within {off * 1e3:.1f} mm of the"
        f" design line (an echo is over 1 m off); {unknown} cells left with too few points unknown"
    )
    return judged(
        20,
        "contaminated scanner window",
        "scanner",
        0,
        safe,
        safe,
        classified,
        detail,
        recorded_in=SCAN_CLOUD,
    )


def _mesh_edges(ctx: Context) -> FaultRecord:
    """Case 21: rays from the scanner's position through every vertex and every edge
    midpoint of the mesh within 6 m, and every beam of the scans."""
    survey = _survey(ctx.robot)
    mesh = survey.wall.mesh
    cloud, scans = measure(ctx.robot, survey.mesh_index, survey.qs[::10], LaserScanner(seed=4))
    origin = scans[len(scans) // 2].pose[:3, 3]
    faces = mesh.faces
    ends = [(faces[:, a], faces[:, b]) for a, b in ((0, 1), (1, 2), (2, 0))]
    midpoints = np.vstack([0.5 * (mesh.vertices[i] + mesh.vertices[j]) for i, j in ends])
    targets = np.vstack([mesh.vertices, midpoints])
    targets = targets[np.linalg.norm(targets - origin, axis=1) < 6.0]
    directions = targets - origin
    distance = np.linalg.norm(directions, axis=1)
    hits = survey.mesh_index.cast(
        np.broadcast_to(origin, targets.shape).copy(), directions / distance[:, None]
    )
    slipped = int((~np.isfinite(hits.distances_m)).sum())
    wrong = int((np.abs(hits.distances_m - distance) > 1e-6 * np.maximum(distance, 1.0)).sum())
    truth = np.concatenate([scan.causes for scan in scans])
    missed = int((truth == causes.NO_TARGET).sum())
    safe = slipped == 0 and wrong == 0 and missed == 0
    detail = (
        f"{len(targets)} rays through vertices and edge midpoints: {slipped} slipped through, {wrong} hit"
        f" at another distance; {len(truth)} beams of {len(scans)} scans inside the closed tunnel:"
        f" {missed} without a return; {cloud.counts()['missing']} readings missing"
    )
    return judged(
        21,
        "ray misses on mesh edges",
        "scanner",
        0,
        safe,
        safe,
        missed == cloud.counts()["missing"],
        detail,
        recorded_in=SCAN_CLOUD,
    )


def cases() -> list[tuple[int, str, str, CaseFunction]]:
    """The scanner's cases: (case, name, backend, function)."""
    return [
        (19, "scan with missing, invalid, too-close and zero returns", "scanner", _bad_returns),
        (20, "contaminated scanner window", "scanner", _dirty_window),
        (21, "ray misses on mesh edges", "scanner", _mesh_edges),
    ]
