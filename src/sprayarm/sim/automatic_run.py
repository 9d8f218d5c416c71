"""The automatic mode from end to end (paper 1 and 5): measure the area, then let a
recorded operator stream guide the nozzle along the measured wall, in the closed loop.

`run_automatic(scenario)` for a scenario whose trajectory is an AutomaticPath:

1. the tunnel and the measuring run over the area (sim.area_run.survey);
2. the closed loop (sim.run.run_scenario: resolver, hydraulics, control unit) in the
   automatic mode: every tick the newest sample of the recorded stream, through the
   command watchdog (a sample older than the timeout is no command: the nozzle ramps to
   a stop; after a loss, motion resumes only after a neutral sample), moves the wall
   point by its vx and vy deflections, the nozzle at the stand-off along the measured
   normal (control.mode_kernels; refusal to start off the scan, a hold at the edge of
   the scanned area); the wall point advances only as far as the arm follows;
4. the deviations the paper asks for: the distance along the jet to the wall against the
   stand-off and the jet's angle to the wall normal, for the commanded poses against the
   wall model, and for the nozzle the loop really moved against both the wall model and
   the true rock wall (all of it, and where the jet meets the measured wall: at the
   scan's edge the model ends and the rock goes on);
5. with a concrete flow: concrete flows while the operator's pump is on and the nozzle
   moves (the tick's pump state), it is deposited from the nozzle's poses, the wall is
   scanned again and the layer measured (sim.area_run.spray_and_rescan).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm.control.automatic import wall_deviations
from sprayarm.control.mode_kernels import (
    AUTOMATIC,
    InputStream,
    LiveInput,
    automatic_params,
    cartesian_params,
    mode_state,
    no_levers,
    wall_pose,
)
from sprayarm.errors import ScenarioError
from sprayarm.io.streams import read_stream
from sprayarm.robot import Robot, load_robot
from sprayarm.robot.jet import jets_of
from sprayarm.sim.area_run import CELL_MARGIN_SIGMAS, AreaRun, finish, run_status, spray_and_rescan, survey
from sprayarm.sim.budget import check_budget
from sprayarm.sim.run import run_scenario
from sprayarm.sim.scenario import AutomaticPath, Scenario
from sprayarm.spray import SprayModel
from sprayarm.tunnel import RockWall

FloatArray = NDArray[np.float64]
#: Deviations are evaluated every this many control ticks.
DEVIATION_EVERY = 10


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
    check_budget(scenario, robot=robot)
    stream = read_stream(spec.file)
    found = survey(scenario, spec, 0.0, robot)
    params = automatic_params(
        found.model, stand_off_m=spec.stand_off_m, max_speed_m_s=spec.max_speed_m_s, deadband=spec.deadband
    )
    start = np.empty(5)
    if not wall_pose(params, float(spec.start_station_m), float(spec.start_angle_rad), start):
        raise ScenarioError(
            f"trajectory.start: no valid scan at station {spec.start_station_m:.3f} m, angle"
            f" {spec.start_angle_rad:.3f} rad; the automatic mode does not start outside the scanned area"
        )
    live = LiveInput(
        AUTOMATIC,
        InputStream(stream.time_s, stream.deflections, float(spec.timeout_s), float(stream.time_s[0])),
        cartesian_params(deadbands=np.full(6, spec.deadband)),
        params,
        mode_state(start, (spec.start_station_m, spec.start_angle_rad), n_joints=robot.n_joints),
        no_levers(robot.n_joints),
    )
    run = run_scenario(scenario, robot=robot, live=live, progress=progress)
    counts = run.live_input or {}
    every = slice(None, None, DEVIATION_EVERY)
    moving = run.path_s > 0.0
    sampled = run.x[moving][every]
    inside = sampled[
        [
            math.isfinite(found.model.jet(p[:3], j).distance_m)
            for p, j in zip(sampled, jets_of(sampled), strict=True)
        ]
    ]
    commanded = run.x_ref[moving]
    figures: dict[str, Any] = {
        "ticks": len(run.time_s),
        "stale_ticks": counts.get("stale_ticks", 0),
        "rejected_ticks": counts.get("rejected_ticks", 0),
        "held_at_edge_ticks": counts.get("held_at_edge_ticks", 0),
        # the aim point's path over the wall (1.5 m along the jet), along and across the tunnel
        "wall_travel_m": float(
            np.linalg.norm(np.diff(aim_points(run.x_ref, spec.stand_off_m), axis=0), axis=1).sum()
        ),
        "commanded_vs_wall_model": wall_deviations(found.model, commanded[every], spec.stand_off_m),
        "nozzle_vs_wall_model": wall_deviations(found.model, run.x[moving][every], spec.stand_off_m),
        "nozzle_vs_rock": rock_deviations(found.wall, run.x[moving][every], spec.stand_off_m),
        "nozzle_vs_rock_on_measured_wall": rock_deviations(found.wall, inside, spec.stand_off_m),
    }
    status = "guided" if run.figures is not None and run.figures.completed else "stopped"
    base = AreaRun(
        scenario, status, found.wall, found.grid, found.scanner.spec, found.cloud, found.model, None,
        run=run, automatic=figures,
    )  # fmt: skip
    if spec.flow_m3s is None:
        return finish(base, run, started)
    spray = SprayModel.from_robot(robot)
    sigma = float(spray.sigma_effective_m(spec.stand_off_m))
    pump = np.asarray(run.pump_on, dtype=np.bool_)  # the tick's pump state
    done = spray_and_rescan(found, spec, run, pump, spec.flow_m3s, spray, CELL_MARGIN_SIGMAS * sigma)
    return finish(replace(base, status=run_status(run), **done._asdict()), run, started)


def aim_points(poses: FloatArray, stand_off_m: float) -> FloatArray:
    """The points stand_off_m along the jet of task poses (T, 5): where the jet aims."""
    return np.asarray(poses[:, :3] + stand_off_m * jets_of(poses), dtype=np.float64)
