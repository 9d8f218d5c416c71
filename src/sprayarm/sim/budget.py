"""The run budget: how big a run will be, from its scenario, before it starts.

`check_budget(scenario)` estimates what a scenario's run simulates and holds: its
simulated time, its control ticks and its memory (the loop's logs, the path table, and
for an `area` or `automatic` run the recorded stream, the scans and the rock mesh). The
estimate comes from the scenario alone: the trajectory's geometry and speed (the path
table is not built), the recorded stream's first and last times (read from the file's
ends), the area and the plan's speed, the control rate, the settle time and the plant
sub-steps. A run beyond one of the bounds below raises ScenarioError naming the field,
its value and the bound, before any work starts. docs/scenarios.md ("Budget") lists them.

Per control tick a run holds bytes_per_tick(n) = 8 (13 + 5 n + 20) bytes, n joints: the
loop's logs (13 scalar columns, q, q_set and the oil flows, x and x_ref), the result's
copies of 10 scalar columns and 2 n for the summary: 584 B for the sc30 (measured: 605 B
a tick over a run of 209,120 ticks, whose logs keep 5,000 rows spare).

`mesh_stations` is the part of the tunnel an area or automatic run meshes (sim.area_run
rock_wall): what it scans and sprays. The measured wall, the plan and the layer do not
depend on the tunnel beyond it; see its docstring.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from sprayarm.errors import ScenarioError
from sprayarm.plan.paths import RAMP_S, ramp_time, sample_count
from sprayarm.sim.scenario import (
    ArcPath,
    AreaPath,
    AutomaticPath,
    LinePath,
    RasterPath,
    Scenario,
    StreamPath,
)

if TYPE_CHECKING:
    from sprayarm.robot import Robot
    from sprayarm.tunnel import RockWall
    from sprayarm.tunnel.wall_model import WallGrid

#: The longest run [s] of simulated time: 2 hours (the path at its nominal speed and the
#: settle time before and after it).
MAX_SIMULATED_S = 7200.0
#: The most memory [B] the logs of a run may take, 4 GiB: a bound on its control ticks
#: (simulated time x control rate) of MAX_LOG_BYTES / bytes_per_tick(n), 7.35 million for
#: the sc30 (2 hours at 1 kHz, 73 s at 100 kHz).
MAX_LOG_BYTES = 4 * 2**30
#: The most memory [B] a run may take in all by the estimate, 8 GiB: the logs, the path
#: table, the recorded stream, the scans and the rock mesh.
MAX_MEMORY_BYTES = 8 * 2**30

#: Peak bytes per sample of building a path table (1 ms of nominal time; a stream's path
#: a control tick): measured 248 B for lines and arcs, 283 B for rasters.
PATH_BYTES_PER_SAMPLE = 300
#: Peak bytes per reading of the scans (the scans, the point cloud and the wall fit,
#: before and after spraying): measured 203 B a reading for one scan program.
SCAN_BYTES_PER_READING = 400
#: Peak bytes per vertex of the rock mesh (the mesh, its ray-casting index, the sprayed
#: mesh and its index, the wet patches and the deposition's cells): measured 1.5 kB a
#: vertex for the mesh and its index before the scan.
MESH_BYTES_PER_VERTEX = 2000
#: Peak bytes per byte of a recorded stream file while it is read (the CSV's rows as
#: Python strings): measured 19 to 30.
STREAM_BYTES_PER_FILE_BYTE = 30
#: The scans' beams meet the rock within this distance along the tunnel of the scanned
#: area [m] (the sc30's fan leaves the cross-section by at most 1.2 deg: 0.25 m at 12 m).
SCAN_REACH_M = 2.0


def bytes_per_tick(joints: int) -> int:
    """Bytes a run holds per control tick with `joints` joints (module docstring)."""
    return 8 * (13 + 5 * joints + 20)


@dataclass(frozen=True)
class Budget:
    """What a run will take, estimated from its scenario (check_budget). MB = 1e6 B."""

    path_s: float  # the path at its nominal speed [s] (area: the plan, estimated)
    simulated_s: float  # the path and the settle time before and after it [s]
    ticks: int  # control ticks: simulated_s x the control rate
    plant_steps: int  # ticks x plant sub-steps (computing time; not bounded)
    log_mb: float  # the logs: ticks x bytes_per_tick
    path_mb: float  # building the path table
    stream_mb: float  # reading the recorded stream
    scan_mb: float  # the scans (area, automatic)
    mesh_mb: float  # the rock mesh (area, automatic)
    path_samples: int = 0  # rows of the path table
    scan_readings: int = 0  # beams of the scan program, per scan
    mesh_vertices: int = 0

    @property
    def memory_mb(self) -> float:
        """Everything above [MB]."""
        return self.log_mb + self.path_mb + self.stream_mb + self.scan_mb + self.mesh_mb


class _Path(NamedTuple):
    """The trajectory's part of a budget."""

    duration_s: float  # nominal [s]
    samples: int  # of the path table
    field: str  # the scenario field that sets the duration
    what: str  # the duration's reason, for a message
    stream_bytes: int = 0
    scan_readings: int = 0
    mesh_vertices: int = 0


def check_budget(scenario: Scenario, *, robot: Robot | None = None) -> Budget:
    """The budget of the scenario's run; raises ScenarioError naming the field, its value
    and the bound when the run would exceed MAX_SIMULATED_S, MAX_LOG_BYTES or
    MAX_MEMORY_BYTES. robot: the scenario's robot when already loaded."""
    if robot is None:
        from sprayarm.robot import load_robot

        robot = load_robot(scenario.robot)
    path = _trajectory(scenario, robot)
    rate = scenario.control_rate_hz
    dt = 1.0 / rate
    settle = round(scenario.settle_s / dt)
    ticks = round(path.duration_s / dt) + 2 * settle + 1
    simulated = ticks * dt
    per_tick = bytes_per_tick(robot.n_joints)
    budget = Budget(
        path_s=path.duration_s,
        simulated_s=simulated,
        ticks=ticks,
        plant_steps=ticks * scenario.plant_substeps,
        log_mb=ticks * per_tick / 1e6,
        path_mb=path.samples * PATH_BYTES_PER_SAMPLE / 1e6,
        stream_mb=path.stream_bytes * STREAM_BYTES_PER_FILE_BYTE / 1e6,
        scan_mb=path.scan_readings * SCAN_BYTES_PER_READING / 1e6,
        mesh_mb=path.mesh_vertices * MESH_BYTES_PER_VERTEX / 1e6,
        path_samples=path.samples,
        scan_readings=path.scan_readings,
        mesh_vertices=path.mesh_vertices,
    )
    problems = _problems(scenario, path, budget, per_tick)
    if problems:
        raise ScenarioError(f"scenario {scenario.name!r}: beyond the run budget: {'; '.join(problems)}")
    return budget


def _problems(scenario: Scenario, path: _Path, budget: Budget, per_tick: int) -> list[str]:
    """The bounds the budget exceeds, each with the field that sets it, its value and the
    bound; a bound that only follows from one named before is left out."""
    problems = []
    simulated, rate = budget.simulated_s, scenario.control_rate_hz
    if not simulated <= MAX_SIMULATED_S:
        if 2 * scenario.settle_s > path.duration_s:
            cause = f"settle: {scenario.settle_s:g} s before and after the path"
        else:
            cause = f"{path.field}: {path.what}"
        problems.append(
            f"{cause}: the run would simulate {simulated:.4g} s; at most {MAX_SIMULATED_S:g} s"
            f" ({MAX_SIMULATED_S / 3600:g} h, sim.budget.MAX_SIMULATED_S)"
        )
    logs = budget.ticks * per_tick
    if logs > MAX_LOG_BYTES and (not problems or rate * MAX_SIMULATED_S * per_tick > MAX_LOG_BYTES):
        problems.append(
            f"control_rate: {rate:g} Hz over {simulated:.4g} s simulated is {budget.ticks:.3g} ticks, whose"
            f" logs take {_size(logs)}; at most {_size(MAX_LOG_BYTES)} of logs"
            f" ({MAX_LOG_BYTES // per_tick:,} ticks at {per_tick} B a tick, sim.budget.MAX_LOG_BYTES)"
        )
    parts = {
        "the logs (control_rate, settle and the path)": budget.log_mb,
        f"the path table ({path.field})": budget.path_mb,
        "reading the stream (trajectory.file)": budget.stream_mb,
        "the scans (trajectory.scan.station_step, scan.angle_step, the area)": budget.scan_mb,
        "the rock mesh (tunnel.mesh_spacing, the area)": budget.mesh_mb,
    }
    largest = max(parts, key=parts.__getitem__)
    if budget.memory_mb * 1e6 > MAX_MEMORY_BYTES and (not problems or parts[largest] != budget.log_mb):
        problems.append(
            f"the run would take about {_size(budget.memory_mb * 1e6)}, {_size(parts[largest] * 1e6)} of it"
            f" {largest}; at most {_size(MAX_MEMORY_BYTES)} (sim.budget.MAX_MEMORY_BYTES)"
        )
    return problems


def _size(value: float) -> str:
    return f"{value / 2**30:.3g} GiB" if value >= 2**30 else f"{value / 2**20:.3g} MiB"


# -- the trajectory's part -----------------------------------------------------------------


def _trajectory(scenario: Scenario, robot: Robot) -> _Path:
    spec = scenario.trajectory
    if isinstance(spec, LinePath):
        delta = np.subtract(spec.end, spec.start)
        length = float(np.linalg.norm(delta[:3]))
        duration = _leg_s(length, spec.speed_m_s)
        return _Path(
            duration, sample_count(duration), "trajectory.speed", _over(spec.speed_m_s, length, "line")
        )
    if isinstance(spec, ArcPath):
        radius = scenario.wall.radius_m - spec.stand_off_m
        sweep = abs(spec.to_rad - spec.from_rad)
        length = radius * sweep
        if radius > 0.0 and spec.speed_m_s > 0.0 and math.isfinite(length / spec.speed_m_s):
            # plan.paths.arc times the chords of its samples
            chords = sample_count(length / spec.speed_m_s) - 1
            length = chords * 2.0 * radius * math.sin(sweep / (2.0 * chords))
        duration = _leg_s(length, spec.speed_m_s)
        what = _over(spec.speed_m_s, length, "arc")
        return _Path(duration, sample_count(duration), "trajectory.speed", what)
    if isinstance(spec, RasterPath):
        return _raster(scenario, spec)
    if isinstance(spec, StreamPath):
        first, last, size = _stream_span(spec.file)
        duration = _stream_duration(first, last, 1.0 / scenario.control_rate_hz)
        what = f"{spec.file.name}'s samples from {first:g} s to {last:g} s"
        return _Path(duration, 3, "trajectory.file", what, size)  # the Cartesian mode's stand-in table
    if isinstance(spec, AreaPath):
        return _area(scenario, spec, robot)
    return _automatic(scenario, spec, robot)


def _leg_s(length: float, speed: float) -> float:
    """Duration [s] of one leg of length [m] from rest to rest at speed [m/s] (plan.paths
    resample_with_ramps); 0 for a leg the path builder refuses (it then says why)."""
    if not (math.isfinite(length) and length > 0.0 and math.isfinite(speed) and speed > 0.0):
        return 0.0
    return length / speed + min(ramp_time(speed), length / speed)


def _over(speed: float, length: float, what: str) -> str:
    return f"{speed:g} m/s over the {length:.4g} m {what}"


def _raster(scenario: Scenario, spec: RasterPath) -> _Path:
    """plan.paths.raster's duration: its passes along the tunnel and the steps between."""
    wall = scenario.wall
    if not (spec.spacing_m > 0.0 and wall.radius_m > 0.0):
        return _Path(0.0, 3, "trajectory.spacing", "")
    step = spec.spacing_m / wall.radius_m
    passes = max(1, math.floor(abs(spec.theta_to_rad - spec.theta_from_rad) / step + 1e-9) + 1)
    along = abs(spec.station_to_m - spec.station_from_m)
    across = 2.0 * abs(wall.radius_m - spec.stand_off_m) * math.sin(step / 2.0)
    legs = ((passes, _leg_s(along, spec.speed_m_s)), (passes - 1, _leg_s(across, spec.speed_m_s)))
    duration = sum(count * leg for count, leg in legs)
    samples = 1 + sum(count * (sample_count(leg) - 1) for count, leg in legs)  # legs share their ends
    what = (
        f"{spec.speed_m_s:g} m/s over {passes} passes of {along:.4g} m"
        f" (trajectory.spacing {spec.spacing_m:g} m)"
    )
    return _Path(duration, samples, "trajectory.speed", what)


def _stream_span(path: Path) -> tuple[float, float, int]:
    """(first time, last time [s], file size [B]) of a stream file from its first data
    line and its last line; the file is read in full (io.read_stream, which names what is
    wrong) only when those do not parse."""
    try:
        size = path.stat().st_size
        with path.open("rb") as handle:
            head = handle.read(4096).decode("utf-8", errors="replace").splitlines()
            handle.seek(max(0, size - 4096))
            tail = handle.read().decode("utf-8", errors="replace").splitlines()
        first = float(next(line for line in head[1:] if line.strip()).split(",")[0])
        last = float(next(line for line in reversed(tail) if line.strip()).split(",")[0])
        if math.isfinite(first) and math.isfinite(last) and last > first:
            return first, last, size
    except (OSError, StopIteration, ValueError):
        pass
    from sprayarm.io.streams import read_stream

    stream = read_stream(path)  # raises StreamError naming the file and the line
    return float(stream.time_s[0]), float(stream.time_s[-1]), path.stat().st_size


def _stream_duration(first: float, last: float, dt: float) -> float:
    """The duration [s] of a stream's run in the Cartesian mode: its samples' span (the
    stand-in path table of sim.scenario); dt [s] is the control period."""
    del dt  # the run lasts as long as the stream, whatever the rate
    return max(last - first, 1e-3)


def _area(scenario: Scenario, spec: AreaPath, robot: Robot) -> _Path:
    """The scans over the area and its margin, the mesh, and the plan's passes: the
    concrete's volume on the wall over the flow less the least rebound over the area's
    angles, plus a ramp per pass (at least the plan's time: its moves between passes,
    layers and gaps are left out)."""
    from sprayarm.spray import SprayModel

    spray = SprayModel.from_robot(robot)
    sigma = float(spray.sigma_effective_m(spec.stand_off_m))
    overlap = 1.5 * sigma if spec.overlap_m is None else spec.overlap_m
    margin = overlap + 0.1 if spec.scan_margin_m is None else spec.scan_margin_m
    wall, grid = _survey_grid(scenario, margin, robot)
    radius = float(wall.design_radius(np.array([0.5 * (spec.from_rad + spec.to_rad)]))[0])
    along = spec.station_to_m - spec.station_from_m + 2.0 * min(overlap, margin)
    across = radius * (spec.to_rad - spec.from_rad) + 2.0 * min(overlap, margin)
    spacing = 1.5 * sigma if spec.spacing_m is None else spec.spacing_m
    passes = math.ceil(across / spacing) + 1
    rebound = min(  # the wall's inward normal points down by cos(angle) at an angle from the crown
        float(spray.rebound.fraction(1.0, spec.stand_off_m, -math.cos(angle)))
        for angle in np.linspace(spec.from_rad, spec.to_rad, 9)
    )
    duration = along * across * spec.thickness_m / ((1.0 - rebound) * spec.flow_m3s) + passes * RAMP_S
    what = (
        f"{spec.thickness_m * 1e3:g} mm at {spec.flow_m3s * 3600:g} m3/h over"
        f" {along:.3g} m x {across:.3g} m (trajectory.thickness, flow and the area)"
    )
    readings, vertices = _survey_size(wall, grid, spec, robot)
    return _Path(duration, sample_count(duration), "trajectory.flow", what, 0, readings, vertices)


def _automatic(scenario: Scenario, spec: AutomaticPath, robot: Robot) -> _Path:
    """The stream's time, and the scans over the area (no margin) and the mesh."""
    first, last, size = _stream_span(spec.file)
    duration = _stream_duration(first, last, 1.0 / scenario.control_rate_hz)
    wall, grid = _survey_grid(scenario, 0.0, robot)
    readings, vertices = _survey_size(wall, grid, spec, robot)
    what = f"{spec.file.name}'s samples from {first:g} s to {last:g} s"
    samples = round(duration * scenario.control_rate_hz) + 1
    return _Path(duration, samples, "trajectory.file", what, size, readings, vertices)


def _sigma(robot: Robot, stand_off_m: float) -> float:
    from sprayarm.spray import SprayModel

    return float(SprayModel.from_robot(robot).sigma_effective_m(stand_off_m))


def _survey_grid(scenario: Scenario, margin_m: float, robot: Robot) -> tuple[RockWall, WallGrid]:
    """The meshed rock wall (not meshed yet) and the wall model's grid of the run's survey
    (sim.area_run: the stations leaving the tunnel raise ScenarioError here)."""
    from sprayarm.sim.area_run import rock_wall, scan_grid

    area = scenario.trajectory
    if not isinstance(area, AreaPath | AutomaticPath):  # pragma: no cover - callers check
        raise ScenarioError(f"trajectory kind {area.kind!r} has no survey")
    wall = rock_wall(scenario.tunnel, stations_m=mesh_stations(scenario, margin_m, robot))
    return wall, scan_grid(wall, area, margin_m)


def _survey_size(
    wall: RockWall, grid: WallGrid, spec: AreaPath | AutomaticPath, robot: Robot
) -> tuple[int, int]:
    """(readings of the scan program, vertices of the mesh)."""
    from sprayarm.tunnel.mesh import mesh_size

    stations = _steps(grid.station_from_m, grid.station_to_m, spec.scan_station_step_m)
    angles = _steps(grid.angle_from_rad, grid.angle_to_rad, spec.scan_angle_step_rad)
    return stations * angles * _beams(robot), mesh_size(wall).vertices


def _steps(low: float, high: float, step: float) -> int:
    """How many values plan.scan_program steps over [low, high] (both ends)."""
    count = max(1, math.floor((high - low) / step + 1e-9) + 1)
    return count + (1 if low + step * (count - 1) < high - 1e-9 else 0)


def _beams(robot: Robot) -> int:
    """Beams per scan of the robot's scanner (its description's `scanner:`)."""
    from sprayarm.robot.description import read_parameter_file
    from sprayarm.tunnel import ScannerSpec, scanner_from_mapping

    node = read_parameter_file(robot.parameter_path).raw_scanner if robot.parameter_path else None
    return scanner_from_mapping(node).spec.beams if node is not None else ScannerSpec().beams


def mesh_stations(scenario: Scenario, margin_m: float, robot: Robot) -> tuple[float, float]:
    """The stations [m] of the rock mesh an area or automatic run needs: the scanned area
    (the area and margin_m around it, the wall model's grid), beyond it the farther of
    the deposition's reach (its cells: the overlap and 4.5 sigma_eff for an area, 4.5
    sigma_eff for the automatic mode, as sim.area_run) and SCAN_REACH_M, and one mesh
    edge more (so that the sprayed mesh's vertices are the whole tunnel's too). The
    measured wall, the plan and the layer are the whole tunnel's: a beam meets the rock
    beyond these stations only outside the grid, whose readings the wall model ignores,
    and there reports no target instead (none does on the sc30, whose beams stay within
    0.25 m of their cross-section)."""
    from sprayarm.sim.area_run import CELL_MARGIN_SIGMAS

    area = scenario.trajectory
    if not isinstance(area, AreaPath | AutomaticPath):
        raise ScenarioError(f"trajectory kind {area.kind!r}: only an area or automatic run meshes the tunnel")
    sigma = _sigma(robot, area.stand_off_m)
    reach = CELL_MARGIN_SIGMAS * sigma
    if isinstance(area, AreaPath):
        reach += 1.5 * sigma if area.overlap_m is None else area.overlap_m
    extra = margin_m + max(reach, SCAN_REACH_M) + scenario.tunnel.mesh_spacing_m
    return area.station_from_m - extra, area.station_to_m + extra
