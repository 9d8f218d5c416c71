"""The automatic mode from end to end (paper 1 and 5): measure the area, then let a
recorded operator stream guide the nozzle along the measured wall, in the closed loop.

`run_automatic(scenario)` for a scenario whose trajectory is an AutomaticPath:

1. the tunnel and the measuring run over the area (sim.area_run.survey);
2. the recorded stream through the command watchdog, tick by tick (a sample older than
   the timeout is no command: the nozzle ramps to a stop); its vx and vy deflections
   drive control.automatic.automatic_poses (stand-off and jet normal from the wall model,
   refusal to start off the scan, a hold at the edge of the scanned area);
3. those poses in the closed loop (sim.run.run_scenario: resolver, hydraulics, unit);
4. the deviations the paper asks for: the distance along the jet to the wall against the
   stand-off and the jet's angle to the wall normal, for the commanded poses against the
   wall model, and for the nozzle the loop really moved against both the wall model and
   the true rock wall (all of it, and where the jet meets the measured wall: at the
   scan's edge the model ends and the rock goes on);
5. with a concrete flow: the pump runs while the path runs, the concrete is deposited,
   the wall is scanned again and the layer measured (sim.area_run.spray_and_rescan).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm.control import CommandWatchdog
from sprayarm.control.automatic import AutomaticConfig, automatic_poses, wall_deviations
from sprayarm.errors import InputError, ScenarioError
from sprayarm.io.streams import Stream, read_stream
from sprayarm.plan.paths import path_table_from
from sprayarm.robot import Robot, load_robot
from sprayarm.robot.jet import jets_of
from sprayarm.sim.area_run import CELL_MARGIN_SIGMAS, AreaRun, finish, run_status, spray_and_rescan, survey
from sprayarm.sim.run import RunResult, run_scenario
from sprayarm.sim.scenario import AutomaticPath, Scenario
from sprayarm.spray import SprayModel
from sprayarm.tunnel import RockWall

FloatArray = NDArray[np.float64]
#: Deviations are evaluated every this many control ticks.
DEVIATION_EVERY = 10


def stream_deflections(stream: Stream, dt: float, timeout_s: float) -> tuple[FloatArray, int]:
    """(vx, vy) per control tick (T, 2) from a recorded stream through the command
    watchdog, and the number of ticks without a fresh command (zeros then)."""
    watchdog: CommandWatchdog[FloatArray] = CommandWatchdog(timeout_s)
    start, end = float(stream.time_s[0]), float(stream.time_s[-1])
    ticks = max(2, math.floor((end - start) / dt) + 1)
    out = np.zeros((ticks, 2))
    stale, sample = 0, 0
    for k in range(ticks):
        now = start + k * dt
        while sample < len(stream.time_s) and stream.time_s[sample] <= now + 1e-12:
            watchdog.feed(stream.deflections[sample], float(stream.time_s[sample]))
            sample += 1
        state = watchdog.check(now)
        if state.fresh and state.command is not None:
            out[k] = state.command[:2]
        else:
            stale += 1
    return out, stale


def rock_deviations(wall: RockWall, poses: FloatArray, stand_off_m: float) -> dict[str, Any]:
    """Distance along the jet to the true rock wall against the stand-off, and the jet's
    angle to the rock's normal there, max and rms over the poses (T, 5) that hit it."""
    jets = jets_of(poses)
    hits = wall.cast(poses[:, :3], jets, max_distance_m=10.0)
    ok = np.isfinite(hits.distances_m)
    if not ok.any():
        return {"samples": 0}
    distance = np.abs(hits.distances_m[ok] - stand_off_m)
    cosine = np.clip(-np.einsum("ij,ij->i", jets[ok], hits.normals[ok]), -1.0, 1.0)
    angle = np.arccos(cosine)
    return {
        "samples": int(ok.sum()),
        "distance_error_max_m": float(distance.max()),
        "distance_error_rms_m": float(np.sqrt(np.mean(distance**2))),
        "angle_error_max_rad": float(angle.max()),
        "angle_error_rms_rad": float(np.sqrt(np.mean(angle**2))),
    }


def run_automatic(scenario: Scenario, *, robot: Robot | None = None, progress: bool | None = None) -> AreaRun:
    """Measure, guide, (spray, rescan), report (module docstring). Bad input (a start off
    the scan, a broken stream file) raises ScenarioError naming it."""
    spec = scenario.trajectory
    if not isinstance(spec, AutomaticPath):
        raise ScenarioError(f"scenario {scenario.name!r}: trajectory kind {spec.kind!r} is not 'automatic'")
    started = time.perf_counter()
    robot = robot if robot is not None else load_robot(scenario.robot)
    stream = read_stream(spec.file)
    found = survey(scenario, spec, 0.0, robot)
    dt = 1.0 / scenario.control_rate_hz
    deflections, stale = stream_deflections(stream, dt, spec.timeout_s)
    config = AutomaticConfig(
        stand_off_m=spec.stand_off_m, max_speed_m_s=spec.max_speed_m_s, deadband=spec.deadband
    )
    try:
        guided = automatic_poses(
            found.model, deflections, spec.start_station_m, spec.start_angle_rad, dt=dt, config=config
        )
    except InputError as err:
        raise ScenarioError(f"trajectory.start: {err}") from None
    table = path_table_from(
        guided.poses, (len(guided.poses) - 1) * dt, f"automatic mode from {stream.source}"
    )
    run = run_scenario(scenario, robot=robot, path=table, progress=progress)
    every = slice(None, None, DEVIATION_EVERY)
    moving = run.path_s > 0.0
    sampled = run.x[moving][every]
    inside = sampled[
        [
            math.isfinite(found.model.jet(p[:3], j).distance_m)
            for p, j in zip(sampled, jets_of(sampled), strict=True)
        ]
    ]
    figures: dict[str, Any] = {
        "ticks": len(guided.poses),
        "stale_ticks": stale,
        "rejected_ticks": guided.rejected,
        "held_at_edge_ticks": guided.held_at_edge,
        # the aim point's path over the wall (1.5 m along the jet), along and across the tunnel
        "wall_travel_m": float(
            np.linalg.norm(np.diff(aim_points(guided.poses, spec.stand_off_m), axis=0), axis=1).sum()
        ),
        "commanded_vs_wall_model": wall_deviations(found.model, guided.poses[every], spec.stand_off_m),
        "nozzle_vs_wall_model": wall_deviations(found.model, run.x[moving][every], spec.stand_off_m),
        "nozzle_vs_rock": rock_deviations(found.wall, run.x[moving][every], spec.stand_off_m),
        "nozzle_vs_rock_on_measured_wall": rock_deviations(found.wall, inside, spec.stand_off_m),
    }
    status = "guided" if run.summary.get("completed") else "stopped"
    base = AreaRun(
        scenario, status, found.wall, found.grid, found.scanner.spec, found.cloud, found.model, None,
        run=run, automatic=figures,
    )  # fmt: skip
    if spec.flow_m3s is None:
        return finish(base, run, started)
    spray = SprayModel.from_robot(robot)
    sigma = float(spray.sigma_effective_m(spec.stand_off_m))
    pump = concrete_during_path(run, table.duration_s)
    done = spray_and_rescan(found, spec, run, pump, spec.flow_m3s, spray, CELL_MARGIN_SIGMAS * sigma)
    return finish(replace(base, status=run_status(run), **done._asdict()), run, started)


def aim_points(poses: FloatArray, stand_off_m: float) -> FloatArray:
    """The points stand_off_m along the jet of task poses (T, 5): where the jet aims."""
    return np.asarray(poses[:, :3] + stand_off_m * jets_of(poses), dtype=np.float64)


def concrete_during_path(run: RunResult, duration_s: float) -> NDArray[np.bool_]:
    """The operator's pump: on from the path's start to its end (also while the nozzle
    holds still), off while the unit has stopped the path."""
    running = (run.path_s > 0.0) & (run.path_s < duration_s)
    advancing = np.concatenate([[False], np.diff(run.path_s) > 0.0])
    return np.asarray(running & advancing, dtype=np.bool_)
