"""Run a scenario in the closed loop and measure it.

`run_scenario(scenario)` finds the start pose (paper 3.1 from the home pose), builds the
compiled loop's inputs (path table, resolver, hydraulics, encoder noise from the seed),
runs `runtime.loop.run_loop` in chunks (a progress bar for long runs) and returns a RunResult
with the time series and the summary. The same scenario and seed give the same run.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm._memo import Memo
from sprayarm.control.mode_kernels import (
    CARTESIAN,
    NOZZLE_FRAME,
    VEHICLE_FRAME,
    InputStream,
    LiveInput,
    cartesian_params,
    mode_state,
    no_levers,
    no_wall,
)
from sprayarm.errors import ScenarioError
from sprayarm.hydraulics import load_hydraulics
from sprayarm.hydraulics.oil import paper_coefficients
from sprayarm.io.streams import Stream, read_stream
from sprayarm.machine import MachineSettings
from sprayarm.machine import settings as machine_settings
from sprayarm.plan.paths import MAX_ACCELERATION_M_S2, PathTable, path_table_from
from sprayarm.resolve import NullSpaceResolver, constrained_seed, settle_on_constraints, solve_constrained
from sprayarm.robot import Robot, load_robot
from sprayarm.runtime.controller import LiveController
from sprayarm.runtime.figures import RunningFigures
from sprayarm.runtime.parameters import HostParameters
from sprayarm.sim.budget import check_budget
from sprayarm.sim.scenario import Scenario, StreamPath, scenario_to_mapping

FloatArray = NDArray[np.float64]
CHUNK_TICKS = 5_000
#: How long a batch run over a bus waits for a tick's encoders [s].
BUS_WAIT_S = 0.03  # below the valves' RPDO deadline (50 ms at least)
PROGRESS_AFTER_TICKS = 120_000  # runs longer than this show a progress bar
# what is the same for every run of a robot, a trajectory, a stream file (sprayarm._memo)
_START_POSES: Memo[FloatArray] = Memo(64)
_PATHS: Memo[PathTable] = Memo()
_STREAMS: Memo[Stream] = Memo()


@dataclass(frozen=True)
class RunResult:
    """Time series (one row per control tick) and the summary of a run."""

    scenario: Scenario
    joint_names: tuple[str, ...]
    time_s: FloatArray  # (T,)
    path_s: FloatArray  # (T,) path parameter [s of nominal time]
    sigma: FloatArray  # (T,) path speed factor
    mu: FloatArray  # (T,) overall speed factor
    limited_by: FloatArray  # (T,) -1 none, joint index, n = pump
    pump_demand_m3s: FloatArray  # (T,)
    supply_factor: FloatArray  # (T,)
    position_error_m: FloatArray  # (T,)
    angle_error_rad: FloatArray  # (T,)
    solver_failed: FloatArray  # (T,)
    fault: str | None  # why the supervisor stopped the run early, if it did
    path_description: str
    unit_events: tuple[tuple[float, str, str], ...]  # (time [s], event, detail) of the control unit
    unit_final: dict[str, Any]  # the control unit's state at the end
    q: FloatArray  # (T, n) true joint positions
    q_set: FloatArray  # (T, n) joint setpoints
    flows_m3s: FloatArray  # (T, n) signed oil flow per joint
    x: FloatArray  # (T, 5) nozzle task pose
    x_ref: FloatArray  # (T, 5) reference pose
    pump_limit_m3s: float
    summary: dict[str, Any]
    pump_on: FloatArray | None = None  # (T,) 1 while concrete flows (the tick's pump state)
    valve_command: FloatArray | None = None  # (T, n) the valve commands of each tick in [-1, 1]
    live_input: dict[str, int] | None = None  # counts of the operator input of a live mode
    figures: RunFigures | None = None  # the typed figures (summary is their serialised form)


#: A run whose nozzle left its reference by more than this is not completed [m].
TRACKING_TOLERANCE_M = 0.05


def _settled(resolver: NullSpaceResolver, q: FloatArray, x_ref: FloatArray) -> FloatArray:
    """The start pose moved, nozzle fixed, onto the null-space constraints (eqs. 3, 4, 15)
    before the run, so that the run does not begin with the internal motion that pulls
    the constraints to zero (kinematic, exact constraint motion at 2 1/s, 30 s; one
    compiled call: resolve.settle_on_constraints)."""
    q = settle_on_constraints(resolver, q, x_ref, steps=3000, dt=0.01, gain=2.0)
    if resolver.robot.violated_limits(q):
        raise ScenarioError(
            "the start pose on the null-space constraints needs joints beyond their limits:"
            f" {', '.join(resolver.robot.violated_limits(q))}"
        )
    return q


def _run_start(robot: Robot, x_start: FloatArray, scenario: Scenario) -> FloatArray:
    """The joints at the start of a run (n,): the start pose solved from the home pose
    (paper 3.1), settled onto the null-space constraints for that method. The same for
    every run of the robot from that pose: solved once in a process (sprayarm._memo)."""
    q3, method, motion = float(scenario.q3_start_m), scenario.method, scenario.constraint_motion
    x_start = np.array(x_start, dtype=np.float64)

    def solve() -> FloatArray:
        q0 = _start_pose(robot, x_start, q3)
        if method == "nullspace" and len(robot.redundancy.nullspace_constraints):
            q0 = _settled(NullSpaceResolver(robot, constraint_motion=motion), q0, x_start)
        q0 = np.array(q0, dtype=np.float64)
        q0.setflags(write=False)
        return q0

    key = (robot, x_start.tobytes(), q3, method, motion)
    return np.array(_START_POSES.get(key, solve))


def _path_table(scenario: Scenario) -> PathTable:
    """The scenario's path table (read-only arrays): the same for every run of its
    trajectory, built once in a process (sprayarm._memo); a recorded stream's is not kept."""
    spec = scenario.trajectory
    if isinstance(spec, StreamPath):
        return scenario.path_table()
    try:
        hash(spec)
    except TypeError:
        return scenario.path_table()
    return _PATHS.get(spec, scenario.path_table)


def _stream(file: Path) -> Stream:
    """The recorded stream of a file (read-only arrays), read once while the file is unchanged."""

    def read() -> Stream:
        stream = read_stream(file)
        for array in (stream.time_s, stream.deflections):
            array.setflags(write=False)
        return stream

    return _STREAMS.get((str(file), os.getcwd()), read, files=[file])


def _start_pose(robot: Robot, x_start: FloatArray, q3: float) -> FloatArray:
    result = solve_constrained(robot, x_start, constrained_seed(robot, q3), q3=q3)
    if not result.converged:
        raise ScenarioError(
            f"the start pose {np.round(x_start, 3).tolist()} is not reachable: {result.reason}"
        )
    if result.violated_limits:
        raise ScenarioError(
            f"the start pose {np.round(x_start, 3).tolist()} needs joints beyond their limits:"
            f" {', '.join(result.violated_limits)}"
        )
    return np.asarray(result.q)


def run_scenario(
    scenario: Scenario,
    *,
    robot: Robot | None = None,
    progress: bool | None = None,
    path: PathTable | None = None,
    pump: NDArray[np.bool_] | None = None,
    live: LiveInput | None = None,
    chunk_ticks: int = CHUNK_TICKS,
    machine: str | MachineSettings = "sim",
    can_log: Any = None,
    parameters: HostParameters | None = None,
) -> RunResult:
    """Run the scenario; see the module docstring. path: follow this path table instead
    of the scenario's trajectory; pump (N,): the path's concrete pump per row (e.g. of an
    area plan); live: a Cartesian or automatic mode driven by the operator's stream
    instead of a path (a space-mouse scenario builds its own). The run ends with a fault
    of the supervisor, or when the path (the stream) is done and the arm has held still.
    chunk_ticks: the most ticks per compiled call (1: tick by tick, as a live session;
    the run is the same). machine: the backend's name ("sim": the plant in the compiled
    tick; "canopen": the valves and encoders over the virtual CAN bus, one tick per call,
    as fast as the bus answers) or whole settings (a site file's bus), can_log: a file of
    the bus traffic (canopen). parameters: the controller's host parameters (default: the
    robot's, runtime.parameters; a site file's with sim.params_file); the scenario's method
    and servo_gain still apply."""
    robot = robot if robot is not None else load_robot(scenario.robot)
    if path is None and live is None:
        check_budget(scenario, robot=robot)
    hydraulics = load_hydraulics(robot)
    dt = 1.0 / scenario.control_rate_hz
    if live is None and path is None and isinstance(scenario.trajectory, StreamPath):
        live = cartesian_input(scenario.trajectory, dt)
    if live is not None:
        table = _live_table(live)  # the start pose over the stream's duration
    elif path is not None:
        table = path
    else:
        table = _path_table(scenario)
    q0 = _run_start(robot, table.x[0], scenario)
    settle = round(scenario.settle_s / dt)
    # at most: the path at a fifth of its nominal speed (a live stream runs on the
    # clock), plus settling at both ends
    slowest = 1 if live is not None else 5
    steps = round(table.duration_s / dt * slowest) + 2 * settle + 10
    options: dict[str, Any] = {}
    if live is not None:
        options = {
            "cartesian": live.cartesian,
            "automatic": live.automatic,
            "wall_start": (float(live.state.wall[0]), float(live.state.wall[1])),
            "x_start": live.state.x_cmd,
            "input_timeout_s": live.stream.timeout_s,
        }
    else:
        options = {"path": table, "pump": pump}
    backend = None
    chosen = machine_settings(machine)
    if chosen.on_a_bus:
        from sprayarm.machine import backend as machine_backend

        # a batch run is not paced: each tick waits for its encoders (up to BUS_WAIT_S), so
        # that a busy machine slows the run instead of holding ticks that came late
        bus: dict[str, Any] = {"pdo_timeout_s": BUS_WAIT_S, **chosen.options()}
        if can_log is not None:
            bus["can_log"] = can_log
        backend = machine_backend(chosen.backend)(
            hydraulics, q0, dt=dt, substeps=int(scenario.plant_substeps), seed=scenario.seed, **bus
        )
    try:
        controller = LiveController(
            robot=robot, q0=q0, q3=scenario.q3_start_m, method=scenario.method, period_s=dt,
            seed=scenario.seed, plant_substeps=int(scenario.plant_substeps), servo_gain=scenario.servo_gain,
            settle_s=scenario.settle_s, steps=steps, end_at_path=True, keep_logs=True,
            constraint_motion=scenario.constraint_motion, machine=backend, parameters=parameters,
            **options,
        )  # fmt: skip
        result = _run(
            controller, scenario, table, live, robot, hydraulics, steps, settle, dt, progress, chunk_ticks
        )
        if backend is not None and result.figures is not None:  # the bus counts, as a session's
            figures = dataclasses.replace(
                result.figures, machine=chosen.backend, bus=dataclasses.asdict(backend.figures())
            )
            result = dataclasses.replace(result, figures=figures, summary=figures.as_dict())
        return result
    finally:
        if backend is not None:
            backend.shutdown()


def _run(
    controller: LiveController,
    scenario: Scenario,
    table: PathTable,
    live: LiveInput | None,
    robot: Robot,
    hydraulics: Any,
    steps: int,
    settle: int,
    dt: float,
    progress: bool | None,
    chunk_ticks: int,
) -> RunResult:
    """The run of run_scenario on its controller."""
    live_run = live is not None
    controller.logs.make_room(0, min(steps, round(table.duration_s / dt * 1.1) + 2 * settle + CHUNK_TICKS))
    if live is not None:  # the operator's stream on the controller's clock, from the end of settling
        stream = live.stream
        times = stream.time_s - stream.start_s + settle * dt
        controller.submit_script(times, stream.samples, final=True)
        mode = "mode_cartesian" if live.mode == CARTESIAN else "mode_automatic"
    else:
        mode = "mode_programmed"
    for action in (mode, "press_enable", "pump_on"):  # the operator before the path
        controller.request(action, who="scenario")
    show = progress if progress is not None else steps > PROGRESS_AFTER_TICKS and sys.stderr.isatty()
    started = time.perf_counter()
    rows = _drive(controller, scenario, dt, settle, show, chunk_ticks)
    wall = time.perf_counter() - started
    if show:
        print(file=sys.stderr)
    logged = controller.time_series()
    cut = slice(0, rows)
    fault = controller.fault
    unit_events = tuple(
        (e.t_s, str(e.data["unit_event"]), e.detail) for e in controller.events if "unit_event" in e.data
    )
    result = RunResult(
        scenario=scenario,
        joint_names=robot.joint_names,
        time_s=logged.time_s[cut].copy(),
        path_s=logged.path_s[cut].copy(),
        sigma=logged.sigma[cut].copy(),
        mu=logged.mu[cut].copy(),
        limited_by=logged.limited_by[cut].copy(),
        pump_demand_m3s=logged.pump_demand_m3s[cut].copy(),
        supply_factor=logged.supply_factor[cut].copy(),
        position_error_m=logged.position_error_m[cut].copy(),
        angle_error_rad=logged.angle_error_rad[cut].copy(),
        solver_failed=logged.solver_failed[cut].copy(),
        fault=fault,
        path_description=table.description,
        unit_events=unit_events,
        unit_final=controller.unit_final(),
        # views of the logs (their rows are contiguous; the logs are at most 1.5 times the
        # run): copying them doubled a long run's peak memory
        q=logged.q[cut],
        q_set=logged.q_set[cut],
        flows_m3s=logged.flows_m3s[cut],
        x=logged.x[cut],
        x_ref=logged.x_ref[cut],
        pump_limit_m3s=hydraulics.pump.max_flow_m3s,
        summary={},
        pump_on=logged.pump_on[cut].copy(),
        valve_command=logged.valve_command[cut],
        live_input=controller.input_counts() if live_run else None,
    )
    weights = paper_coefficients(robot)
    length = (
        float(np.linalg.norm(np.diff(result.x_ref[:, :3], axis=0), axis=1).sum())
        if live_run
        else table.length_m
    )
    figures = summarise(result, table.duration_s, length, wall, dt, weights)
    return dataclasses.replace(result, figures=figures, summary=figures.as_dict())


def _drive(
    controller: LiveController, scenario: Scenario, dt: float, settle: int, show: bool, chunk_ticks: int
) -> int:
    """The scenario's script through the controller: its events at their times, the ticks
    between them in calls of up to CHUNK_TICKS. Returns the number of ticks logged: the
    run ends at the path's end (and settling), at a fault, or once no motion is allowed
    and nothing more is planned for the settling time."""
    events = sorted(scenario.events, key=lambda e: e.at_s)
    following = 0
    idle_since: int | None = None
    while True:
        k = controller.k
        now = controller.now_s
        while following < len(events) and events[following].at_s <= now + 1e-12:
            controller.request(events[following].action, who="scenario")  # a button of ACTIONS
            following += 1
        stop = k + chunk_ticks
        if following < len(events):
            stop = min(stop, max(k + 1, round(events[following].at_s / dt)))
        output = controller.unit_output()
        idle = not output.motion_allowed and following == len(events) and not output.stopping
        idle_since = (idle_since if idle_since is not None else k) if idle else None
        if idle_since is not None:
            stop = min(stop, max(k + 1, idle_since + settle + 1))
        controller.run(stop - k)
        if controller.ended:
            return controller.ended
        if idle_since is not None and controller.k - idle_since > settle:
            return controller.k + 1  # stopped for good (no motion allowed, nothing more planned)
        if show and controller.k % CHUNK_TICKS < chunk_ticks:
            simulated = controller.k * dt
            print(f"\r{scenario.name}: {simulated:7.1f} s simulated", end="", file=sys.stderr, flush=True)


def cartesian_input(spec: StreamPath, dt: float) -> LiveInput:
    """The Cartesian mode driven by the space-mouse stream of a scenario, from its start
    pose; the operator starts after the settling time of the run."""
    stream = _stream(spec.file)
    params = cartesian_params(
        max_linear_speed=spec.max_linear_speed_m_s,
        max_angular_speed=spec.max_angular_speed_rad_s,
        max_tcp_speed=spec.max_tcp_speed_m_s,
        deadbands=np.full(6, spec.deadband),
        frame=NOZZLE_FRAME if spec.frame == "nozzle" else VEHICLE_FRAME,
        max_acceleration=MAX_ACCELERATION_M_S2,
    )
    timed = InputStream(stream.time_s, stream.deflections, float(spec.timeout_s), float(stream.time_s[0]))
    start = mode_state(np.array(spec.start, dtype=np.float64))
    return LiveInput(CARTESIAN, timed, params, no_wall(), start, no_levers())


def _live_table(live: LiveInput) -> PathTable:
    """A stand-in path for a live run: its start pose, lasting as long as the stream."""
    start = live.state.x_cmd
    duration = float(live.stream.time_s[-1] - live.stream.time_s[0])
    kind = "space-mouse" if live.mode == CARTESIAN else "automatic mode"
    return path_table_from(np.vstack([start, start, start]), max(duration, 1e-3), f"{kind} stream")


@dataclass(frozen=True)
class RunFigures:
    """The figures of a closed-loop run (SI, the unit in each name), serialised into
    summary.json by as_dict in one place."""

    scenario: dict[str, Any]  # the scenario as its file would hold it
    method: str
    duration_s: float
    nominal_path_duration_s: float
    path_duration_s: float  # from the start of the path to its end
    path_length_m: float
    path: str
    unit_final: dict[str, Any]
    unit_events: tuple[dict[str, Any], ...]
    completed: bool
    fault: str | None
    tracking_error_max_m: float
    tracking_error_rms_m: float
    angle_error_max_rad: float
    oil_l: float  # through the valves
    oil_per_metre_l: float | None
    oil_paper_units: float  # paper eq. (11) summed over the run
    peak_pump_demand_lpm: float
    pump_limit_lpm: float
    pump_starved_time_s: float
    saturation_time_s: float
    solver_failures: int
    realtime_factor: float | None
    input: dict[str, int] | None  # the operator stream's counts (a live mode)
    wall_time_s: float
    concrete_time_s: float
    joint_oil_l: dict[str, float]
    machine: str = "sim"  # the backend the run drove
    bus: dict[str, Any] | None = None  # its bus counts (machine.canopen BusFigures) over a bus

    def as_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["unit_events"] = list(self.unit_events)
        return out


def summarise(
    result: RunResult, nominal_s: float, length_m: float, wall_s: float, dt: float, paper_weights: FloatArray
) -> RunFigures:
    """The figures of a run."""
    duration = float(result.time_s[-1]) if len(result.time_s) else 0.0
    on_path = result.path_s < nominal_s - 1e-9
    within = bool(len(result.position_error_m) and result.position_error_m.max() <= TRACKING_TOLERANCE_M)
    if result.live_input is not None:  # an operator's stream: done when it ended without a fault
        completed = bool(len(result.path_s) and result.fault is None and within)
    else:
        completed = bool(len(result.path_s) and not on_path[-1] and result.fault is None and within)
    started = result.path_s > 0
    slowed = (result.sigma * result.mu < 0.999) & on_path & started
    path_time = float((started & on_path).sum() * dt) + (dt if completed else 0.0)
    sums = RunningFigures(dt, result.joint_names, paper_weights, result.pump_limit_m3s)  # as a live session's
    sums.add(result, 0, len(result.time_s))
    measured = sums.figures(length_m)
    return RunFigures(
        scenario=dict(scenario_to_mapping(result.scenario)),
        method=result.scenario.method,
        duration_s=duration,
        nominal_path_duration_s=nominal_s,
        path_duration_s=path_time,
        path_length_m=length_m,
        path=result.path_description,
        unit_final=result.unit_final,
        unit_events=tuple(
            {"time_s": t, "event": name, "detail": detail} for t, name, detail in result.unit_events
        ),
        completed=completed,
        fault=result.fault,
        tracking_error_max_m=measured["tracking_error_max_m"],
        tracking_error_rms_m=measured["tracking_error_rms_m"],
        angle_error_max_rad=measured["angle_error_max_rad"],
        oil_l=measured["oil_l"],
        oil_per_metre_l=measured["oil_per_metre_l"],
        # paper eq. (11) summed over time: sum_t sum_i w_i |qdot_i| dt, w_i = sqrt(W_ii)
        oil_paper_units=measured["oil_paper_units"],
        peak_pump_demand_lpm=measured["peak_pump_demand_lpm"],
        pump_limit_lpm=measured["pump_limit_lpm"],
        pump_starved_time_s=measured["pump_starved_time_s"],
        saturation_time_s=float(slowed.sum() * dt),
        solver_failures=measured["solver_failures"],
        realtime_factor=duration / wall_s if wall_s > 0 else None,
        input=result.live_input,
        wall_time_s=wall_s,
        concrete_time_s=measured["concrete_time_s"],
        joint_oil_l=measured["joint_oil_l"],
    )
