"""The measuring run of the live controller (paper 1 and 5: "scan the profile of the
tunnel in a selected area using a laser scanner and subsequently automatically control
the distance and orientation between the jet and the wall").

`start_measuring` on the control unit starts it; the arm must be at rest. Then:

1. the area: centred where the jet now meets the rock, `scan_length_m` along the tunnel
   and `scan_width_rad` over the profile (host parameters), inside the tunnel;
2. the scan program (plan.scan_program): nozzle poses at the stand-off from the design
   wall, along the tunnel every `scan_station_step_m`, in rows over the profile at most
   `scan_angle_step_rad` apart; the reachable poses in rows along the tunnel, every
   other row backwards, as one programmed path: from the arm's pose to the first pose,
   along each row and across to the next, each leg at rest at both ends (smoothstep,
   peak speeds SCAN_SPEED_M_S and SCAN_TURN_RAD_S);
3. while the enable is held, the path advances (releasing it pauses the run); each time
   the path passes a pose, the scanner scans from where the arm is (the encoders' pose:
   the points are placed by the joints the controller measured);
4. after the last scan the points are fitted to a wall model (tunnel.fit_wall) on the
   area's grid of cells of about CELL_M; the model becomes the automatic mode's, and the
   run ends with a `scan` event (poses, readings, valid readings, the area, coverage).

Stopping the measuring (the operator, an e-stop, a fault) ends the run without a model;
the model of an earlier run stays.

The planning, the scans and the fit run on a thread of their own (the scanner's), never
in the tick: the planning's result is taken PLAN_DELAY_S after the press, the model
FIT_DELAY_S after the last scan, waiting there only if the thread is late. So the ticks
at which they take effect do not depend on how fast the thread was, and a replay gives
the same session. The scans use the scanner's own random stream in their order.
"""

from __future__ import annotations

import dataclasses
import math
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from functools import cached_property
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError
from sprayarm.plan.scan import scan_program
from sprayarm.resolve import constrained_seed, solve_constrained
from sprayarm.robot import Robot
from sprayarm.robot.description import read_parameter_file
from sprayarm.robot.jet import jets_of
from sprayarm.tunnel import (
    Alignment,
    LaserScanner,
    MeshIndex,
    RockWall,
    Roughness,
    circular_profile,
    scanner_from_mapping,
)
from sprayarm.tunnel.measuring import ScanCloud, scan_cloud
from sprayarm.tunnel.scanner import Scan
from sprayarm.tunnel.wall_model import WallGrid, WallModel, fit_wall

FloatArray = NDArray[np.float64]

#: The check tunnel of the live session and the station: the reference robot's check
#: profile (a circle 10.5 m wide, its centre 2.2 m above the road), rough as the
#: scenarios' default rock.
TUNNEL_DIAMETER_M = 10.5
TUNNEL_CENTRE_HEIGHT_M = 2.2
TUNNEL_STATIONS_M = (-6.0, 24.0)
WALL_MESH_SPACING_M = 0.35
#: The name of the check tunnel as a session records its site (SessionInfo.site).
CHECK_SITE = "check tunnel (circle 10.5 m, stations -6..24 m)"
#: The measuring run's peak nozzle speed and jet turning rate (smoothstep legs).
SCAN_SPEED_M_S = 0.25
SCAN_TURN_RAD_S = 0.3
#: The shortest leg [s], and the spacing of the path's rows [s of nominal time].
MIN_LEG_S = 0.5
PATH_DS_S = 0.01
#: The jet's aim is looked for this far along it [m].
AIM_REACH_M = 10.0
#: Cells of the wall model [m] (about), and the area's distance from the tunnel's ends [m].
CELL_M = 0.1
END_CLEARANCE_M = 0.5
#: The thread's results are taken this long after the press and after the last scan [s].
PLAN_DELAY_S = 0.2
FIT_DELAY_S = 0.2


def check_wall(*, seed: int = 7) -> RockWall:
    """The check tunnel's rock wall (TUNNEL_* above)."""
    return RockWall(
        circular_profile(TUNNEL_DIAMETER_M, TUNNEL_CENTRE_HEIGHT_M, name="station check profile"),
        alignment=Alignment(*TUNNEL_STATIONS_M),
        roughness=Roughness(rms_m=0.08, mean_m=0.05, correlation_length_m=1.0, seed=seed),
        mesh_spacing_m=WALL_MESH_SPACING_M,
    )


def description_scanner(robot: Robot, *, seed: int = 0) -> LaserScanner:
    """The scanner of the robot's description (`scanner:`), else the default LMS200 class."""
    node = read_parameter_file(robot.parameter_path).raw_scanner if robot.parameter_path else None
    return scanner_from_mapping(node, seed=seed) if node is not None else LaserScanner(seed=seed)


@dataclass(eq=False)
class Site:
    """The tunnel around the machine as its laser scanner sees it: the rock wall (its
    design profile gives the scan program's aims, its mesh is what the beams hit, built
    on first use), the scanner on its mount, the triangles that return no light (None:
    all do), and the seed of the scanner's noise."""

    wall: RockWall
    scanner: LaserScanner
    dark: NDArray[np.bool_] | None = None
    seed: int = 0
    name: str = "site"

    def __post_init__(self) -> None:
        self._scanners: dict[int, LaserScanner] = {self.scanner.spec.beams: self.scanner}

    @classmethod
    def check_tunnel(cls, robot: Robot, *, seed: int = 0) -> Site:
        """The check tunnel (check_wall) with the description's scanner, its noise from seed."""
        return cls(check_wall(), description_scanner(robot, seed=seed), seed=seed, name=CHECK_SITE)

    @cached_property
    def target(self) -> MeshIndex:
        mesh = self.wall.mesh
        return MeshIndex(mesh.vertices, mesh.faces)

    def scanner_with(self, beams: int) -> LaserScanner:
        """The scanner with `beams` readings per scan (the host's measurements per scan),
        one random stream per beam count, from the site's seed."""
        if beams not in self._scanners:
            spec = dataclasses.replace(self.scanner.spec, beams=int(beams))
            self._scanners[beams] = LaserScanner(spec, self.scanner.mount, seed=self.seed + 1000 * int(beams))
        return self._scanners[beams]


class MeasuringPlan(NamedTuple):
    """A measuring run's area, path and scans."""

    grid: WallGrid  # the area and its cells
    aim: tuple[float, float]  # station [m] and wall angle [rad] where the jet met the rock
    x: FloatArray  # (N, 5) the path's poses at spacing PATH_DS_S
    dxds: FloatArray  # (N, 5)
    scan_s: FloatArray  # (P,) the path parameter [s] at each scan pose, increasing
    poses: int  # scan poses reached (P)
    unreachable: int  # scan poses of the program the arm cannot reach within its limits


def plan_measuring(robot: Robot, site: Site, x_now: Any, parameters: Any, *, q3: float) -> MeasuringPlan:
    """The measuring run from the nozzle pose x_now (5,) with the host parameters (module
    docstring, steps 1-2); InputError when the jet meets no wall or no pose is reachable."""
    x_now = np.asarray(x_now, dtype=np.float64)
    number = parameters.number
    length, width = number("scan_length_m"), number("scan_width_rad")
    wall = site.wall
    jet = jets_of(x_now[None, :])
    hits = wall.cast(x_now[None, :3], jet, max_distance_m=AIM_REACH_M)
    point = hits.points[0]
    if not np.isfinite(point).all():
        raise InputError(
            f"measuring: the jet meets no wall within {AIM_REACH_M:g} m of the nozzle;"
            " aim it at the area to scan"
        )
    station, angle = float(point[0]), float(wall.angles_of(point))
    first = wall.alignment.start_station_m + END_CLEARANCE_M
    last = wall.alignment.face_station_m - END_CLEARANCE_M
    stations = (max(station - length / 2.0, first), min(station + length / 2.0, last))
    if stations[1] - stations[0] < CELL_M:
        raise InputError(
            f"measuring: the jet meets the wall at station {station:.2f} m, outside the tunnel's"
            f" stations {first:g}..{last:g} m that can be scanned"
        )
    rows = max(1, math.ceil(width / number("scan_angle_step_rad") - 1e-9))
    spacing = width / rows
    angles = angle + spacing * (np.arange(rows) - (rows - 1) / 2.0)
    program = scan_program(
        robot, wall, stations_m=stations, angles_rad=(float(angles[0]), float(angles[-1])),
        station_step_m=number("scan_station_step_m"), angle_step_rad=spacing if rows > 1 else math.pi,
        stand_off_m=number("stand_off_m"), q3=q3,
    )  # fmt: skip
    reached = program.converged
    if not reached.any():
        raise InputError(
            f"measuring: the arm reaches none of the {len(reached)} scan poses over stations"
            f" {stations[0]:.2f}..{stations[1]:.2f} m, angles {math.degrees(angles[0]):.0f}.."
            f"{math.degrees(angles[-1]):.0f} deg; move the vehicle or aim elsewhere"
        )
    legs = _legs(program.stations_m[reached], program.angles_rad[reached], program.targets[reached], x_now)
    x, dxds, scan_s = _timed(legs)
    radius = float(wall.design_radius(np.array([angle]))[0])
    grid = WallGrid(
        stations[0], stations[1], max(1, round((stations[1] - stations[0]) / CELL_M)),
        angle - width / 2.0, angle + width / 2.0, max(1, round(radius * width / CELL_M)),
        centre_y_m=float(wall.pole[0]), centre_z_m=float(wall.pole[1]),
    )  # fmt: skip
    return MeasuringPlan(grid, (station, angle), x, dxds, scan_s, int(reached.sum()), int((~reached).sum()))


def _legs(
    stations: FloatArray, angles: FloatArray, targets: FloatArray, x_now: FloatArray
) -> list[tuple[FloatArray, bool]]:
    """The path's legs, each (waypoints (m, 5), scans at its waypoints): from x_now to the
    first pose, then each row (one wall angle) along the tunnel, every other one
    backwards, and across to the next row; the jet's roll angle unwrapped along them."""
    rows: list[FloatArray] = []
    for index, value in enumerate(np.unique(angles)):
        members = np.flatnonzero(angles == value)
        order = np.argsort(stations[members], kind="stable")
        rows.append(targets[members[order if index % 2 == 0 else order[::-1]]])
    legs: list[tuple[FloatArray, bool]] = []
    here = x_now
    for row in rows:
        legs.append((np.vstack([here, row[0]]), False))
        legs.append((row, True))
        here = row[-1]
    stacked = np.vstack([leg for leg, _ in legs])
    stacked[:, 3] = np.unwrap(stacked[:, 3])
    out, start = [], 0
    for leg, scans in legs:
        out.append((stacked[start : start + len(leg)], scans))
        start += len(leg)
    return out


def _timed(legs: list[tuple[FloatArray, bool]]) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The legs as one path at spacing PATH_DS_S (poses, dx/ds) and the path parameter at
    each scan waypoint: each leg rest to rest along its polyline, smoothstep in time
    (u = 3 t^2 - 2 t^3 peaks at 1.5 times the mean speed); a leg of no length (a row of
    one pose, an arm already there) takes no time."""
    xs, slopes, scans = [legs[0][0][:1]], [np.zeros((1, 5))], []
    s0 = 0.0
    for waypoints, scanning in legs:
        steps = np.diff(waypoints, axis=0)
        linear = np.linalg.norm(steps[:, :3], axis=1) / SCAN_SPEED_M_S
        cost = np.maximum(linear, np.abs(steps[:, 3:]).max(axis=1, initial=0.0) / SCAN_TURN_RAD_S)
        total = float(cost.sum())
        if total <= 1e-9:
            if scanning:
                scans.append(np.full(len(waypoints), s0))
            continue
        fraction = np.concatenate([[0.0], np.cumsum(cost) / total])
        rows = max(3, math.ceil(max(1.5 * total, MIN_LEG_S) / PATH_DS_S) + 1)
        t = np.linspace(0.0, 1.0, rows)
        u = 3.0 * t**2 - 2.0 * t**3
        du = (6.0 * t - 6.0 * t**2) / ((rows - 1) * PATH_DS_S)
        x = np.column_stack([np.interp(u, fraction, waypoints[:, c]) for c in range(5)])
        # dx/ds: the polyline's slope on the waypoint interval that u is in, times du/ds
        interval = np.clip(np.searchsorted(fraction, u, side="right") - 1, 0, len(cost) - 1)
        slope = steps[interval] / np.maximum(np.diff(fraction)[interval], 1e-12)[:, None]
        if scanning:  # the time of each waypoint: the smoothstep inverted on the rows
            scans.append(s0 + np.interp(fraction, u, t) * (rows - 1) * PATH_DS_S)
        xs.append(x[1:])  # each leg starts where the last one ended
        slopes.append((slope * du[:, None])[1:])
        s0 += (rows - 1) * PATH_DS_S
    x_all, dxds = np.vstack(xs), np.vstack(slopes)
    if len(x_all) < 3:  # the arm at the only pose: a path of three rows at rest
        x_all, dxds = np.repeat(x_all[:1], 3, axis=0), np.zeros((3, 5))
    return x_all, dxds, np.concatenate(scans)


def warm(robot: Robot, site: Site, parameters: Any) -> None:
    """Load what a measuring run calls on the scanner's thread (compile it on a first
    run): the aim's cast, the program's solve, one serial scan, a fit. Its loading would hold the
    interpreter lock that the paced loop needs, so a live session does it before."""
    x = np.array([8.0, 0.0, 5.5, 0.0, 0.0])  # the nozzle under the crown
    site.wall.cast(x[None, :3], np.array([[0.0, 0.0, 1.0]]), max_distance_m=AIM_REACH_M)  # the aim
    solve_constrained(robot, x, constrained_seed(robot, 0.6), q3=0.6)  # the program's poses
    scanner = site.scanner_with(parameters.count("measurements_per_scan"))
    pose = np.eye(4)
    pose[:3, 3] = x[:3]
    LaserScanner(scanner.spec, scanner.mount).scan(site.target, pose, parallel=False)
    grid = WallGrid(
        7.0, 8.0, 2, -0.1, 0.1, 2, centre_y_m=float(site.wall.pole[0]), centre_z_m=float(site.wall.pole[1])
    )
    fit_wall(np.array([[7.5, 0.0, 7.0], [7.5, 0.1, 7.0], [7.4, 0.0, 7.0]]), grid)


class MeasuringResult(NamedTuple):
    """What a finished measuring run gives: the wall model, the points, the figures."""

    model: WallModel
    cloud: ScanCloud
    figures: dict[str, Any]


class ScannerThread:
    """The scanner's thread: the planning, the scans and the fit of one measuring run, in
    the order they were asked for (module docstring)."""

    def __init__(self) -> None:
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="sprayarm-scanner")

    def plan(self, robot: Robot, site: Site, x_now: FloatArray, parameters: Any, q3: float) -> Future[Any]:
        return self._pool.submit(_plan, robot, site, x_now.copy(), parameters, q3)

    def scan(self, robot: Robot, site: Site, q_true: FloatArray, q_measured: FloatArray, t_s: float,
             beams: int) -> Future[Scan]:  # fmt: skip
        return self._pool.submit(_scan, robot, site, q_true.copy(), q_measured.copy(), t_s, beams)

    def fit(self, scans: list[Future[Scan]], site: Site, plan: MeasuringPlan, beams: int) -> Future[Any]:
        return self._pool.submit(_fit, scans, site, plan, beams)

    def shutdown(self) -> None:
        """Drop what has not started; a scan or fit under way finishes on its own."""
        self._pool.shutdown(wait=False, cancel_futures=True)


def _plan(robot: Robot, site: Site, x_now: FloatArray, parameters: Any, q3: float) -> MeasuringPlan:
    plan = plan_measuring(robot, site, x_now, parameters, q3=q3)
    _ = site.target  # the mesh that the beams hit, built here (once), not in the tick
    return plan


def _scan(
    robot: Robot, site: Site, q_true: FloatArray, q_measured: FloatArray, t_s: float, beams: int
) -> Scan:
    """One scan: the beams from where the scanner truly is, the points placed where the
    encoders say it is."""
    scanner = site.scanner_with(beams)
    true_pose = robot.forward(q_true) @ scanner.mount_matrix
    scan = scanner.scan(site.target, true_pose, time_s=t_s, dark=site.dark, parallel=False)
    return scan._replace(pose=robot.forward(q_measured) @ scanner.mount_matrix)


def _fit(scans: list[Future[Scan]], site: Site, plan: MeasuringPlan, beams: int) -> MeasuringResult:
    taken = [future.result() for future in scans]
    spec = site.scanner_with(beams).spec
    cloud = scan_cloud(taken, spec)
    model = fit_wall(cloud.valid_points(), plan.grid)
    readings = len(taken) * spec.beams
    figures = {
        "poses": plan.poses,
        "unreachable_poses": plan.unreachable,
        "scans": len(taken),
        "measurements": readings,
        "valid_measurements": int(cloud.valid.sum()),
        "coverage": float(model.coverage.mean()),
        "station_from_m": plan.grid.station_from_m,
        "station_to_m": plan.grid.station_to_m,
        "angle_from_rad": plan.grid.angle_from_rad,
        "angle_to_rad": plan.grid.angle_to_rad,
    }
    return MeasuringResult(model, cloud, figures)
