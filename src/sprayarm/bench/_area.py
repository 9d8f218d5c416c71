"""Rows 6-8: the wall model from scans (a jet query, a fit of 100 scans of 361 points)
and the end-to-end area run (scenarios/auto-spray-t10.5.yaml) against real time."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from sprayarm.bench._common import Outcome, Row, anchor_row, check_line, skipped, verdict
from sprayarm.bench._timing import format_time, fresh_process_figures, summarise, time_calls
from sprayarm.robot.model import Robot

QUERY_TARGET_NS = 10_000.0
FIT_TARGET_NS = 100e6
AREA_REALTIME_TARGET = 50.0
SCANS = 100


def _scanned_wall(robot: Robot) -> tuple[Any, Any, Any, Any]:
    """The rough T10.5 wall of the area scenario, 100 noisy scans of 361 beams across it
    (stations 7.0-8.98 m, the jet at 60 deg from the crown), their grid and mesh index."""
    from sprayarm.plan import scan_program
    from sprayarm.tunnel import (
        Alignment,
        LaserScanner,
        MeshIndex,
        RockWall,
        Roughness,
        measure,
        t_profile,
    )
    from sprayarm.tunnel.wall_model import WallGrid

    wall = RockWall(t_profile("T10.5"), alignment=Alignment(0.0, 16.0), roughness=Roughness(seed=3))
    index = MeshIndex(wall.mesh.vertices, wall.mesh.faces)
    program = scan_program(
        robot,
        wall,
        stations_m=(7.0, 7.0 + 0.02 * (SCANS - 1)),
        angles_rad=(math.radians(60.0), math.radians(60.0)),
        station_step_m=0.02,
    )
    cloud, _ = measure(robot, index, program.reachable, LaserScanner(seed=1))
    grid = WallGrid(
        7.0, 9.0, 20, 0.5, 1.6, 50, centre_y_m=float(wall.pole[0]), centre_z_m=float(wall.pole[1])
    )
    return cloud, grid, index, program


def bench_wall_model(robot: Robot, *, blocks: int) -> Outcome:
    """fit_wall of 100 scans and WallModel.jet from Python, against a ray cast on the
    true wall mesh (MeshIndex, compiled) and SciPy's binned median."""
    from sprayarm.tunnel.wall_model import fit_wall

    cloud, grid, index, program = _scanned_wall(robot)
    scans = len(program.reachable)
    points = cloud.points  # invalid returns are NaN rows, as the fit receives them
    fit_times = [0.0] * max(5, blocks // 10)
    for k in range(len(fit_times)):
        started = time.perf_counter_ns()
        model = fit_wall(points, grid)
        fit_times[k] = float(time.perf_counter_ns() - started)
    fit = summarise(fit_times)
    checks: list[str] = []
    passed = True
    rows: list[Row] = []
    failures = (
        [f"{format_time(fit.median_ns)} > {format_time(FIT_TARGET_NS)}"]
        if fit.median_ns > FIT_TARGET_NS
        else []
    )
    if scans != SCANS:
        failures.append(f"{scans} scans reachable, not {SCANS}")
    versus = "-"
    try:
        from scipy.stats import binned_statistic_2d  # type: ignore[import-untyped]
    except ImportError:
        scipy_row = skipped(
            "6b", "anchor: scipy.stats.binned_statistic_2d median per cell", "SciPy not installed"
        )
    else:
        good = np.isfinite(points).all(axis=1)
        p = points[good]
        dy, dz = p[:, 1] - grid.centre_y_m, p[:, 2] - grid.centre_z_m
        theta, radius = np.arctan2(dy, dz), np.hypot(dy, dz)
        edges = (
            np.linspace(grid.station_from_m, grid.station_to_m, grid.station_cells + 1),
            np.linspace(grid.angle_from_rad, grid.angle_to_rad, grid.angle_cells + 1),
        )

        def binned() -> Any:
            return binned_statistic_2d(p[:, 0], theta, radius, statistic="median", bins=edges).statistic

        medians = binned()
        both = np.isfinite(medians) & model.coverage
        line, agree = check_line(
            f"fit: max |fit radius - binned median| over {int(both.sum())} cells [m]",
            float(np.abs(medians[both] - model.radius_m[both]).max()),
            tolerance=0.01,  # the fit averages the inliers; the median differs on a sloped cell
        )
        checks.append(line)
        passed = passed and agree
        scipy_times = []
        for _ in range(len(fit_times)):
            started = time.perf_counter_ns()
            binned()
            scipy_times.append(float(time.perf_counter_ns() - started))
        anchor = summarise(scipy_times)
        ratio = anchor.median_ns / fit.median_ns
        versus = (
            f"{ratio:.1f}x faster than SciPy's binned median"
            if ratio >= 1.0
            else f"{1.0 / ratio:.1f}x slower than SciPy's binned median"
        )
        scipy_row = anchor_row(
            "6b", "anchor: scipy.stats.binned_statistic_2d median per cell (no outlier rejection)",
            anchor.median_ns, anchor.p90_ns,
        )  # fmt: skip
    rows.append(
        Row(
            "6",
            f"wall model: fit_wall of {scans} scans x 361 beams ({len(points)} readings, {grid.station_cells}"
            f" x {grid.angle_cells} cells, median + outlier rejection + mean)",
            format_time(fit.median_ns),
            format_time(fit.p90_ns),
            versus,
            f"<= {format_time(FIT_TARGET_NS)}",
            verdict(failures),
            not failures,
            {"median_ns": fit.median_ns, "p90_ns": fit.p90_ns, "scans": scans, "readings": len(points)},
        )
    )
    rows.append(scipy_row)

    # jets from the nozzle at 1.5 m along the measured normal, spread over the area
    rng = np.random.default_rng(2)
    jets: list[tuple[Any, Any]] = []
    while len(jets) < 100:
        station, angle = rng.uniform(7.2, 8.8), rng.uniform(0.7, 1.4)
        surface = model.surface(station, angle)
        if surface is not None:
            point, normal = surface
            jets.append((np.ascontiguousarray(point + 1.5 * normal), np.ascontiguousarray(-normal)))
    query = time_calls(model.jet, jets, blocks=blocks)

    def mesh_ray(origin: Any, direction: Any) -> Any:
        return index.cast(origin[None, :], direction[None, :], max_distance_m=20.0)

    origins = np.array([o for o, _ in jets])
    directions = np.array([d for _, d in jets])
    truth = index.cast(origins, directions, max_distance_m=20.0).distances_m
    measured = np.array([model.jet(o, d).distance_m for o, d in jets])
    line, agree = check_line(
        "jet: max |distance on the wall model - distance on the true mesh| over 100 jets [m]",
        float(np.abs(measured - truth).max()),
        tolerance=0.02,
    )
    checks.append(line)
    passed = passed and agree
    ray = time_calls(mesh_ray, jets, blocks=blocks)
    failures = (
        [f"{format_time(query.median_ns)} > {format_time(QUERY_TARGET_NS)}"]
        if query.median_ns > QUERY_TARGET_NS
        else []
    )
    rows.append(
        Row(
            "7",
            "wall model: WallModel.jet from Python (distance, point, normal, incidence along a jet)",
            format_time(query.median_ns),
            format_time(query.p90_ns),
            f"{ray.median_ns / query.median_ns:.1f}x faster than one ray on the wall mesh",
            f"<= {format_time(QUERY_TARGET_NS)}",
            verdict(failures),
            not failures,
            {
                "median_ns": query.median_ns,
                "p90_ns": query.p90_ns,
                "ratio_mesh_ray": ray.median_ns / query.median_ns,
            },
        )
    )
    rows.append(
        anchor_row(
            "7b",
            f"anchor: MeshIndex.cast of one ray on the true wall mesh ({len(index.triangles)} triangles)",
            ray.median_ns,
            ray.p90_ns,
        )
    )
    return Outcome(rows, checks, passed)


AREA_CODE = """
import json, time
from sprayarm.bench._machine import peak_mb
from sprayarm.sim.area_run import run_area_spray
from sprayarm.sim.compare import scenarios_dir
from sprayarm.sim.scenario import load_scenario
scenario = load_scenario(scenarios_dir() / "auto-spray-t10.5.yaml")
started = time.perf_counter()
result = run_area_spray(scenario)
wall = time.perf_counter() - started
s = result.summary
print(json.dumps({"simulated_s": s["duration_s"], "wall_s": wall, "loop_wall_s": s["wall_time_s"],
                  "within": s["layer"]["within_15pct"], "status": s["status"], "max_rss_mb": peak_mb()}))
"""


def bench_area(*, runs: int) -> Outcome:
    """Median over fresh processes (cache warm after one untimed run) of run_area_spray on
    scenarios/auto-spray-t10.5.yaml: tunnel mesh, scan, fit, plan, closed loop,
    deposition, rescan and measurement; the closed loop alone, from the same runs, beside it."""
    figures = fresh_process_figures(AREA_CODE, runs=runs)
    factors = [f["simulated_s"] / f["wall_s"] for f in figures]
    loop_factors = [f["simulated_s"] / f["loop_wall_s"] for f in figures]
    factor = float(np.median(factors))
    failures = []
    if factor < AREA_REALTIME_TARGET:
        failures.append(f"{factor:.0f}x < {AREA_REALTIME_TARGET:.0f}x")
    if not all(f["status"] == "sprayed" for f in figures):
        failures.append("the area was not sprayed")
    memory = max(f["max_rss_mb"] for f in figures)
    row = Row(
        "8",
        f"end to end: run_area_spray of scenarios/auto-spray-t10.5.yaml ({figures[0]['simulated_s']:.0f} s"
        " sprayed at 1 kHz: mesh, 2 scans, fit, plan, closed loop, deposition every 10 ms), fresh"
        f" process (median of {runs})",
        f"{factor:.0f}x real time",
        f"{min(factors):.0f}x",
        f"closed loop alone {float(np.median(loop_factors)):.0f}x; {memory:.0f} MB peak",
        f">= {AREA_REALTIME_TARGET:.0f}x real time",
        verdict(failures),
        not failures,
        {"realtime_factor": factor, "factors": factors, "loop_factors": loop_factors, "runs": figures},
    )
    return Outcome([row], [], True)
