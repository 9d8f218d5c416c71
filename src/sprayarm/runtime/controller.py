"""The controller of one arm: the same compiled tick (runtime.loop.run_loop) for the live
session, the station, replays and every batch run.

    newest input sample (latest value wins, read on the receiver's clock)
      -> control unit (mode, pump, enable, e-stop latch, reset)
      -> the active mode: manual levers | Cartesian | automatic | programmed path
      -> controller step (resolver, saturation, setpoint, servo) -> supervisor
      -> machine (the simulated plant) -> encoders -> next tick

Input: `submit(axes)` (space mouse, jog: the Cartesian and automatic modes) and
`submit_levers(levers)` (manual mode) stamp a sample with the controller's clock when it
arrives; `submit_script` hands over a script's samples with their receiver times (a
scenario's stream, a replay). The compiled watchdog reads them on that one clock, so a
sample submitted at tick k and a scripted sample stamped k dt are the same input.
Buttons: `request(action)`, under the control unit's rules. Host parameters:
`set_parameter`, checked (runtime.parameters) and effective from the next tick. With a
site (the tunnel as the scanner sees it), `start_measuring` runs the measuring run of
runtime.measuring: the scan program as a path, the scans, the wall model that the
automatic mode then follows.

`run(ticks)` advances up to `ticks` ticks in one compiled call; it stops early at a fault
and at the end of a batch run, and steps one tick per call while the control unit ramps
a controlled stop, so the unit sees every tick of the ramp. `tick()` is `run(1)` and
returns that tick's `Telemetry`. A live session calls `tick()` on the wall clock; a batch
run calls `run()` up to its next scripted event. Everything that happens is a
`ControllerEvent` of the protocol's kinds (`events`, and the listeners of `add_listener`).
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from numpy.typing import NDArray

from sprayarm import _jit, _validate
from sprayarm._memo import Memo
from sprayarm.control import ControlUnit, Mode, Reply, UnitConfig, UnitOutput
from sprayarm.control._unit_types import EventName
from sprayarm.control.clearance import WallClearance
from sprayarm.control.kernels import FAULT_NAMES, ControllerParams, ControllerState, controller_work
from sprayarm.control.mode_kernels import (
    AUTOMATIC,
    CARTESIAN,
    COUNT_HELD,
    COUNT_LOST,
    COUNT_NEXT_SAMPLE,
    COUNT_REJECTED,
    COUNT_STALE,
    COUNTS,
    MANUAL,
    PROGRAMMED,
    AutomaticParams,
    CartesianParams,
    InputStream,
    LiveInput,
    ManualParams,
    automatic_params,
    cartesian_params,
    cartesian_xdot,
    manual_params,
    mode_state,
    no_wall,
    wall_pose,
)
from sprayarm.control.params import BRAKING_TIME_S, controller_params
from sprayarm.control.plausibility import EncoderCheck
from sprayarm.control.pump import PumpMonitor
from sprayarm.errors import InputError
from sprayarm.hydraulics import load_hydraulics
from sprayarm.hydraulics.oil import paper_coefficients
from sprayarm.machine.kernels import PlantParams, plant_state
from sprayarm.plan.paths import PathTable
from sprayarm.resolve import NullSpaceResolver, constrained_seed, solve_constrained
from sprayarm.resolve.nullspace import ConstraintMotion
from sprayarm.robot import Robot, load_robot
from sprayarm.runtime import loop
from sprayarm.runtime.figures import M3S_TO_LPM, RunningFigures
from sprayarm.runtime.parameters import ChangeResult, HostParameters, ParameterChange

if TYPE_CHECKING:
    from concurrent.futures import Future

    from sprayarm.runtime.measuring import MeasuringPlan, ScannerThread, Site
    from sprayarm.runtime.spraying import LiveSpray
    from sprayarm.tunnel.measuring import ScanCloud
    from sprayarm.tunnel.scanner import Scan
    from sprayarm.tunnel.wall_model import WallModel

FloatArray = NDArray[np.float64]
#: Input samples a live buffer holds between two compactions.
BUFFER_SAMPLES = 4096
#: Ticks of encoder noise drawn at once (the same draws however a run is cut into calls;
#: 250 ticks of 8 joints take about 25 us, 5,000 took 0.4 to 1 ms inside one live tick).
NOISE_BLOCK = 250
#: Blocks of each seed's noise drawn once in a process and shared by its runs (1.3 MB a
#: seed for 8 joints: the first 20 s at 1 kHz).
NOISE_KEPT_BLOCKS = 80
_NOISE: Memo[_SeedNoise] = Memo(8)  # the kept blocks of the latest seeds (sprayarm._memo)
#: Rows of the logs of a live controller (a window; a batch run keeps all rows).
WINDOW_ROWS = 4_096
#: How long a live controller's supervisor lets a failed solve or a blocked path pass [s].
PATIENCE_S = 0.5
#: A programmed path entered away from its start is approached first, at most this fast
#: [m/s, rad/s], starting and ending at rest; closer than APPROACH_WITHIN [m, rad] it is not.
APPROACH_SPEED_M_S = 0.1
APPROACH_TURN_RAD_S = 0.2
APPROACH_WITHIN = 1e-3
#: The spacing of an approach's path to a pose [s of nominal time].
APPROACH_DS_S = 0.01
#: The automatic mode entered this close outside the scanned area starts at its edge [m].
ENTRY_TOLERANCE_M = 0.05
#: Fixed-point steps that find the wall point of the nozzle at most (_enter_wall).
ENTRY_STEPS = 20
#: No tick limit (a live controller runs until it is stopped).
FOREVER = 2**62
#: Nearer than the wall clearance's slow-down band plus this, the controller runs one
#: tick per call (the clearance is judged between the compiled ticks) [m].
CLEARANCE_NEAR_M = 0.3
#: The buttons of the control unit, by the name `request` takes.
ACTIONS = (
    "mode_off",
    "mode_manual",
    "mode_cartesian",
    "mode_automatic",
    "mode_programmed",
    "press_enable",
    "release_enable",
    "pump_on",
    "pump_off",
    "start_measuring",
    "stop_measuring",
    "emergency_stop",
    "reset",
)
_COMPILED_MODE = {
    Mode.OFF: PROGRAMMED,  # holds: no motion is allowed in mode OFF
    Mode.MANUAL: MANUAL,
    Mode.CARTESIAN: CARTESIAN,
    Mode.AUTOMATIC: AUTOMATIC,
    Mode.PROGRAMMED: PROGRAMMED,
}
#: The control unit's events as protocol kinds (the others keep their own name).
_UNIT_KINDS = {
    EventName.ESTOP: "estop",
    EventName.FAULT: "fault",
    EventName.RESET: "fault_reset",
}


@dataclass(frozen=True)
class Telemetry:
    """The state of one tick (SI units)."""

    t_s: float
    mode: str
    q: FloatArray  # (n,) the plant's joints (the simulated truth) [rad, m]
    q_set: FloatArray  # (n,) setpoints
    valve_command: FloatArray  # (n,) in [-1, 1]
    flows_m3s: FloatArray  # (n,)
    pump_demand_m3s: float
    tracking_error_m: float
    angle_error_rad: float
    limited_by: int  # -1 none, joint index, n = pump
    fault: str | None
    x: FloatArray  # (5,) nozzle pose
    x_ref: FloatArray  # (5,) commanded pose


@dataclass(frozen=True)
class ControllerEvent:
    """One protocol event: t_s [s] on the controller's clock, tick (the tick before which
    it took effect), kind (runtime.protocol.EVENT_KINDS, or the control unit's event
    name), who, detail, old and new value (text), further data (JSON-able)."""

    t_s: float
    tick: int
    kind: str
    who: str
    detail: str
    old_value: str | None = None
    new_value: str | None = None
    data: dict[str, Any] = field(default_factory=dict)


class _Noise:
    """Encoder noise in blocks of NOISE_BLOCK rows drawn in order from the seed, so that
    tick k gets the same draw however the run is cut into calls. The first
    NOISE_KEPT_BLOCKS blocks of a seed are drawn once in a process, as a run first needs
    them, and shared by its runs (read-only, handed out as copies; _SeedNoise); the later
    ones each run draws on from there."""

    def __init__(self, seed: int, n: int) -> None:
        self.n = n
        self.kept = _seed_noise(seed, n)
        self.rng: np.random.Generator | None = None  # after the kept blocks, once needed
        self.blocks: dict[int, FloatArray] = {}  # block index -> its rows; the old ones dropped
        self.drawn = NOISE_KEPT_BLOCKS  # blocks drawn so far (the kept ones by the seed's)

    def _block(self, index: int) -> FloatArray:
        if index < NOISE_KEPT_BLOCKS:
            return self.kept.block(index)
        while self.drawn <= index:
            if self.rng is None:
                self.rng = self.kept.after()
            self.blocks[self.drawn] = self.rng.standard_normal((NOISE_BLOCK, self.n))
            self.drawn += 1
        return self.blocks[index]

    def rows(self, k: int, k_stop: int) -> FloatArray:
        """The rows of ticks k .. k_stop - 1 (at least one); k never decreases."""
        count = max(k_stop - k, 1)
        first, last = k // NOISE_BLOCK, (k + count - 1) // NOISE_BLOCK
        for old in [b for b in self.blocks if b < first]:
            del self.blocks[old]
        offset = k - first * NOISE_BLOCK
        if first == last:
            rows = self._block(first)[offset : offset + count]
            return rows.copy() if first < NOISE_KEPT_BLOCKS else rows  # the kept: shared
        parts = [self._block(b) for b in range(first, last + 1)]
        parts[0] = parts[0][offset:]
        parts[-1] = parts[-1][: k + count - last * NOISE_BLOCK]
        return np.concatenate(parts)


class _SeedNoise:
    """The first NOISE_KEPT_BLOCKS blocks of a seed's encoder noise (read-only), drawn in
    order as they are first needed, and the generator that draws on after them."""

    def __init__(self, seed: Any, n: int) -> None:
        self._rng = np.random.default_rng(seed)
        self._n = n
        self._blocks: list[FloatArray] = []
        self._lock = threading.Lock()  # runs in threads share the generator

    def block(self, index: int) -> FloatArray:
        """Block `index` < NOISE_KEPT_BLOCKS."""
        with self._lock:
            while len(self._blocks) <= index:
                block = self._rng.standard_normal((NOISE_BLOCK, self._n))
                block.setflags(write=False)
                self._blocks.append(block)
            return self._blocks[index]

    def after(self) -> np.random.Generator:
        """A generator that draws on from the end of the kept blocks."""
        self.block(NOISE_KEPT_BLOCKS - 1)
        with self._lock:
            bit_generator = type(self._rng.bit_generator)()
            bit_generator.state = self._rng.bit_generator.state
        return np.random.Generator(bit_generator)


def _seed_noise(seed: int, n: int) -> _SeedNoise:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
        return _SeedNoise(seed, n)  # a seed of another kind (a SeedSequence): not kept
    return _NOISE.get((int(seed), n), lambda: _SeedNoise(seed, n))


class _Buffer:
    """Input samples as the receiver got them, in the compiled watchdog's InputStream; the
    free slots hold +inf, so a live stream never "ends". Grows for a script; compacts
    (keeping the samples not yet read and the newest one read) for a live stream."""

    def __init__(self, width: int, timeout_s: float, start_s: float, size: int = BUFFER_SAMPLES) -> None:
        self.stream = InputStream(np.full(size, np.inf), np.zeros((size, width)), float(timeout_s), start_s)
        self.count = 0

    def add(self, times: FloatArray, samples: FloatArray, counts: Any) -> None:
        m = len(times)
        if self.count and m and times[0] < self.stream.time_s[self.count - 1]:
            newest = self.stream.time_s[self.count - 1]
            raise InputError(f"input at {times[0]!r} s is before the newest sample ({newest!r} s)")
        if self.count + m > len(self.stream.time_s):
            self._compact(counts)
        if self.count + m > len(self.stream.time_s):
            size = max(2 * len(self.stream.time_s), self.count + m)
            times_new = np.full(size, np.inf)
            samples_new = np.zeros((size, self.stream.samples.shape[1]))
            times_new[: self.count] = self.stream.time_s[: self.count]
            samples_new[: self.count] = self.stream.samples[: self.count]
            self.stream = self.stream._replace(time_s=times_new, samples=samples_new)
        self.stream.time_s[self.count : self.count + m] = times
        self.stream.samples[self.count : self.count + m] = samples
        self.count += m

    def _compact(self, counts: Any) -> None:
        first = max(int(counts[COUNT_NEXT_SAMPLE]) - 1, 0)
        kept = self.count - first
        self.stream.time_s[:kept] = self.stream.time_s[first : self.count]
        self.stream.samples[:kept] = self.stream.samples[first : self.count]
        self.stream.time_s[kept:] = np.inf
        counts[COUNT_NEXT_SAMPLE] -= first
        self.count = kept

    def first_after(self, now: float) -> int:
        """The index of the first sample after now (the watchdog's next one)."""
        return int(np.searchsorted(self.stream.time_s[: self.count], now + 1e-12, side="right"))


class _Logs:
    """The loop's logs (runtime.loop.Logs). keep: every row of the run, grown by half when
    a call would run past their end; else a window that keeps the last two rows when it
    is full (row0: the tick of its first row)."""

    def __init__(self, rows: int, n: int, keep: bool) -> None:
        self.arrays = loop.empty_logs(rows, n)
        self.keep = keep
        self.row0 = 0

    def make_room(self, k: int, k_stop: int) -> None:
        """Room for the rows of ticks k .. k_stop."""
        needed = k_stop - self.row0 + 1
        size = len(self.arrays.time_s)
        if needed <= size:
            return
        if self.keep:
            grown = []
            for old in self.arrays:
                new = np.zeros((max(needed, size * 3 // 2), *old.shape[1:]))
                new[: len(old)] = old
                grown.append(new)
            self.arrays = loop.Logs(*grown)
            return
        first = max(k - 1, self.row0)  # the last two rows stay (the arm's speed)
        kept = k - first + 1
        if k_stop - first + 1 > size:
            raise InputError(f"a call of {k_stop - k} ticks does not fit the window of {size} rows")
        for array in self.arrays:
            array[:kept] = array[first - self.row0 : first - self.row0 + kept]
        self.row0 = first

    def row(self, k: int) -> int:
        return k - self.row0


class LiveController:
    """The controller of one arm with the simulated machine (module docstring).

    robot: the arm (default sc30); q0: the joints at the start (n,), else solved (paper
    3.1) for the nozzle pose `start` (5,) [m, rad] with the telescope q3 [m] held (eq. 5);
    method: "nullspace" or "constrained"; period_s: the control period [s]; seed: the
    encoders' noise; parameters: the host parameters (default: the robot's); servo_gain
    [1/s]: overrides the parameters' when given. A batch run also gives: settle_s (no
    motion before, and the path held that long after its end before the run ends),
    steps (the most ticks), end_at_path (the run ends at the path's end), keep_logs
    (every row kept, for the run's time series), the modes' settings (cartesian,
    automatic with wall_start, input_timeout_s), x_start (5,): the pose the modes start
    from (default: the nozzle's at q0), a path (PathTable with its concrete pump per row)
    and constraint_motion of the null-space resolver. patience_s: how long the supervisor
    lets a failed solve or a blocked path pass [s] (default: settle_s in a batch run,
    PATIENCE_S live). machine: a machine backend on a bus (machine.Machine: read(),
    write(), shutdown(); e.g. machine.canopen) instead of the simulated plant in the
    compiled tick: one tick per call, its encoders read before the tick and the valve
    commands written after it, a joint it cannot read (NaN) holds the arm, and its faults
    are the supervisor's. site: the tunnel as the machine's scanner sees it
    (runtime.measuring.Site), for the measuring run; without one `start_measuring` is
    refused."""

    def __init__(
        self,
        *,
        robot: Robot | None = None,
        start: Any = (8.0, 0.0, 5.5, 0.0, 0.0),
        q0: Any = None,
        q3: float = 0.6,
        method: str | None = None,
        period_s: float = 1e-3,
        seed: int = 0,
        plant_substeps: int = 4,
        servo_gain: float | None = None,
        parameters: HostParameters | None = None,
        settle_s: float = 0.0,
        steps: int | None = None,
        end_at_path: bool = False,
        keep_logs: bool = False,
        cartesian: CartesianParams | None = None,
        automatic: AutomaticParams | None = None,
        wall_start: tuple[float, float] = (0.0, 0.0),
        x_start: Any = None,
        input_timeout_s: float | None = None,
        path: PathTable | None = None,
        pump: Any = None,
        constraint_motion: ConstraintMotion | None = None,
        unit_config: UnitConfig | None = None,
        patience_s: float | None = None,
        machine: Any = None,
        site: Site | None = None,
    ) -> None:
        if not (isinstance(period_s, int | float) and math.isfinite(period_s) and 1e-4 <= period_s <= 0.1):
            raise InputError(f"period_s: {period_s!r} is not valid; expected 0.0001 to 0.1 s")
        self.robot = robot if robot is not None else load_robot()
        self.hydraulics = load_hydraulics(self.robot)
        base = (
            parameters
            if parameters is not None
            else HostParameters.from_description(self.robot, self.hydraulics)
        )
        if method is not None and method != base.choice("method"):
            if method not in base.spec("method").choices:
                raise InputError(
                    f"method: {method!r} is not valid; expected one of {list(base.spec('method').choices)}"
                )
            base = HostParameters({**base, "method": method}, specs=base.specs)
        self.parameters = base
        self._servo_gain = servo_gain
        self._constraint_motion = constraint_motion
        n = self.robot.n_joints
        self.n = n
        self.dt = float(period_s)
        if q0 is None:
            x0 = _validate.vector("start", start, 5)
            found = solve_constrained(self.robot, x0, constrained_seed(self.robot, q3), q3=q3)
            if not found.converged or found.violated_limits:
                reason = (
                    found.reason if not found.converged else f"joints beyond limits {found.violated_limits}"
                )
                raise InputError(f"start: {np.round(x0, 3).tolist()} is not reachable: {reason}")
            q0 = np.asarray(found.q)
        self.machine = machine
        self._encoder_check: EncoderCheck | None = None  # the supervisor's, on a machine's readings
        if machine is not None:
            q0 = machine.read()
            if not np.isfinite(q0).all():
                raise InputError(
                    f"machine {machine.name!r}: the encoders give no start position: {q0.tolist()}"
                )
            self._encoder_check = EncoderCheck(
                self.hydraulics, self.robot.velocity_limits, dt=self.dt, names=self.robot.joint_names
            )
            self._encoder_check.check(q0, np.zeros(n))  # the first reading
        self._written = np.zeros(n)  # the valve commands written to the machine last [-1, 1]
        self._supply = math.nan  # the pump's supply factor the machine reported with them (NaN: none)
        q_start = _validate.vector("q0", q0, n)
        self.q3 = float(q3)
        self.q_start = q_start.copy()  # the joints at the start [rad, m]
        self.pump = PumpMonitor(
            self.parameters.number("pump_limit_m3s"), dt=self.dt,
            minimum_m3s=float(self.parameters.spec("pump_limit_m3s").low),
        )  # fmt: skip
        self._pump_planned: float | None = None  # the flow planned with when the pump gives less [m^3/s]
        self.controller = self._compiled_params(self.parameters)
        self._controller_key = self._compiled_key(self.parameters)
        self.state = ControllerState(q_start.copy(), np.zeros(n))
        self.work = controller_work(n)
        self.plant_params = PlantParams(self.controller.hydraulics, self.dt, int(plant_substeps))
        self.plant = plant_state(q_start)
        x_start = self.robot.task(q_start) if x_start is None else _validate.vector("x_start", x_start, 5)
        self.settle_ticks = round(float(settle_s) / self.dt)
        self.steps = FOREVER if steps is None else int(steps)
        self.end_at_path = bool(end_at_path)
        if patience_s is None:
            self.patience_ticks = self.settle_ticks if self.end_at_path else round(PATIENCE_S / self.dt)
        else:
            self.patience_ticks = round(float(patience_s) / self.dt)
        timeout = (
            float(input_timeout_s)
            if input_timeout_s is not None
            else self.parameters.number("input_timeout_s")
        )
        start_s = self.settle_ticks * self.dt
        self._axes = _Buffer(6, timeout, start_s)
        self._levers = _Buffer(n, timeout, start_s)
        self._cartesian = cartesian if cartesian is not None else self._cartesian_params()
        self._automatic = automatic if automatic is not None else no_wall()
        self._clearance: WallClearance | None = None  # of the wall model (control.clearance)
        self._clearance_stopped = False  # the approach held at the minimum (its event given)
        self._clearance_breached = False  # closer than the minimum (its fault given)
        self._clearance_near = False  # one tick per call
        self._manual = self._manual_params()
        self._wall_start = (float(wall_start[0]), float(wall_start[1]))
        self._hold_path = self._stand_in(x_start)
        self.reference = self._hold_path
        self._path: loop.PathReference | None = None
        self._mode = Mode.OFF
        if path is not None:
            self.load_path(path, pump)
        state = mode_state(x_start, self._wall_start, n_joints=n)
        self.live = LiveInput(
            PROGRAMMED, self._axes.stream, self._cartesian, self._automatic, state, self._manual
        )
        self._input_counts = np.zeros(COUNTS, dtype=np.int64)  # summed over the modes' states
        self.unit = ControlUnit(
            scan_valid=lambda: self._automatic.radii.size > 1, path_loaded=lambda: self._path is not None,
            config=unit_config,
        )  # fmt: skip
        self.carry = loop.initial_carry()
        self.logs = _Logs(WINDOW_ROWS if not keep_logs else max(self.settle_ticks * 2 + 2, 2), n, keep_logs)
        self._noise = _Noise(seed, n)
        self.sums = RunningFigures(
            self.dt, self.robot.joint_names, paper_coefficients(self.robot), self.hydraulics.pump.max_flow_m3s
        )
        self._fed = 0  # the ticks whose log rows are in `sums`
        self.seed = seed
        self.k = 0
        self.ended = 0  # the number of ticks logged when a batch run ended, else 0
        self.output: UnitOutput = self.unit.tick(0.0, 0.0)
        self._unit_at: float | None = None  # the time of the unit's last tick (None: tick it again)
        self._mode = self.output.mode
        self.last: Telemetry | None = None
        self.fault: str | None = None
        self.events: list[ControllerEvent] = []
        self._listeners: list[Callable[[ControllerEvent], None]] = []
        self._concrete = False
        self._lost = 0
        self._machine_faults = 0  # the machine's fault records taken
        self._unread = 0  # ticks in a row without every encoder
        self._encoders = self.plant.q.copy()  # the machine's encoders of this tick
        self._call_key: tuple[int, ...] = ()
        self._entry: Any = None
        self.site = site
        self._missed = 0  # deadlines missed since the last overrun event
        self._overrun_at = -(2**62)  # the tick of that event
        self._scanner: ScannerThread | None = None
        self._measuring: _Measuring | None = None
        self._override = ""  # "measuring", "approach": a path stands in for the mode (_follow_mode)
        self._approach: loop.PathReference | None = None
        self.wall_model: WallModel | None = None  # of the last measuring run
        self.scan_cloud: ScanCloud | None = None  # its readings
        outside = (q_start < self.robot.lower) | (q_start > self.robot.upper)
        self._outside = [self.robot.joint_names[i] for i in np.flatnonzero(outside)]  # recorded at tick 0
        self.spray: LiveSpray | None = None  # the layer sprayed on the site's rock (runtime.spraying)
        if site is not None:
            from sprayarm.runtime.spraying import LiveSpray

            mesh = site.wall.mesh
            self.spray = LiveSpray(self.robot, mesh.vertices, mesh.faces)
        self._concrete_m3s = self.parameters.number("concrete_flow_m3s")
        self._spray_x = np.zeros(5)  # the nozzle's pose of the last tick with concrete flowing
        self._take_unit_events(self.output)

    # -- settings ---------------------------------------------------------------------

    def _compiled_params(self, parameters: HostParameters) -> ControllerParams:
        robot = self.robot
        resolver = NullSpaceResolver(
            robot, parameters.vector("oil_weights"), parameters.vector("nullspace_gains_per_s"),
            constraint_motion=self._constraint_motion or "paper",
            task_feedback_gain=parameters.number("task_feedback_gain_per_s"),
        )  # fmt: skip
        servo = self._servo_gain if self._servo_gain is not None else parameters.number("servo_gain_per_s")
        params = controller_params(
            robot, self.hydraulics, method=parameters.choice("method"), resolver=resolver, hold_value=self.q3,
            servo_gain=float(servo), dt=self.dt,
        )  # fmt: skip
        margin = parameters.number("cap_margin")
        pump = parameters.number("pump_limit_m3s")
        if self._pump_planned is not None:  # the pump gives less than the set limit (control.pump)
            pump = min(pump, self._pump_planned)
        return params._replace(
            joint_caps=np.ascontiguousarray(robot.velocity_limits * margin), pump_limit=float(pump * margin)
        )

    def _compiled_key(self, parameters: HostParameters) -> tuple[Any, ...]:
        """What _compiled_params depends on: a change of anything else (a speed cap, the
        scan's width) keeps the compiled parameters, and a live tick does not rebuild the
        resolver (about 1 ms) for it."""
        p = parameters
        return (
            tuple(p.vector("oil_weights")), tuple(p.vector("nullspace_gains_per_s")),
            p.number("task_feedback_gain_per_s"), p.choice("method"), p.number("servo_gain_per_s"),
            p.number("cap_margin"), p.number("pump_limit_m3s"), self._pump_planned,
        )  # fmt: skip

    def _cartesian_params(self) -> CartesianParams:
        p = self.parameters
        return cartesian_params(
            max_linear_speed=p.number("max_linear_speed_m_s"),
            max_angular_speed=p.number("max_angular_speed_rad_s"),
            max_tcp_speed=p.number("max_tcp_speed_m_s"),
            deadbands=np.full(6, p.number("deadband")),
        )

    def _manual_params(self) -> ManualParams:
        p = self.parameters
        speeds = self.robot.velocity_limits * p.number("cap_margin") * p.number("manual_speed_scale")
        accelerations = self.robot.velocity_limits * p.number("cap_margin") / BRAKING_TIME_S
        return manual_params(speeds, accelerations, deadband=p.number("deadband"))

    def _stand_in(self, x: FloatArray) -> loop.PathReference:
        table = np.vstack([x, x, x])
        return loop.PathReference(table, np.zeros((3, 5)), 1.0, np.zeros(3))

    def load_path(self, path: PathTable, pump: Any = None) -> None:
        """The path of the programmed mode: a table (poses at spacing ds) and its concrete
        pump per row (N,) (1 on, 0 off; default off). Taken when the programmed mode starts."""
        rows = len(path.x)
        concrete = np.zeros(rows) if pump is None else np.asarray(pump, dtype=np.float64)
        if concrete.shape != (rows,):
            raise InputError(f"pump: shape {concrete.shape}; expected one value per path row ({rows},)")
        self._path = loop.PathReference(
            np.array(path.x, dtype=np.float64), np.array(path.dxds, dtype=np.float64),
            float(path.s[1] - path.s[0]), concrete,
        )  # fmt: skip
        if self._mode is Mode.PROGRAMMED:
            self.reference = self._path

    # -- input ------------------------------------------------------------------------

    @property
    def now_s(self) -> float:
        """The controller's clock: the time of the next tick [s]."""
        return self.k * self.dt

    def submit(self, axes: Any) -> None:
        """A new sample (6,) [vx, vy, vz, wx, wy, wz] of the space mouse or the jog, received
        now: stamped with the controller's clock, judged by the watchdog at the next tick.
        A sample with NaN, inf or values outside [-1, 1] is kept and rejected whole there."""
        values = np.asarray(axes, dtype=np.float64)
        if values.shape != (6,):
            raise InputError(f"axes: shape {values.shape} is not valid; expected (6,)")
        self._axes.add(np.array([self.now_s]), values[None, :], self._counts_of(self._axes))
        self._record_input("axes", values)

    def submit_levers(self, levers: Any) -> None:
        """A new sample of the manual mode's levers (n,) in [-1, 1], one per joint."""
        values = np.asarray(levers, dtype=np.float64)
        if values.shape != (self.n,):
            raise InputError(f"levers: shape {values.shape} is not valid; expected ({self.n},)")
        self._levers.add(np.array([self.now_s]), values[None, :], self._counts_of(self._levers))
        self._record_input("levers", values)

    def submit_script(self, times: Any, samples: Any, *, levers: bool = False, final: bool = False) -> None:
        """A script's samples (M, 6), or (M, n) levers, with their receiver times (M,) [s] on
        the controller's clock (non-decreasing, not before the newest sample). final: the
        script ends with them (the stream is done after its last sample; a batch run ends
        then), else more may come."""
        times = np.asarray(times, dtype=np.float64)
        samples = np.asarray(samples, dtype=np.float64)
        width = self.n if levers else 6
        if times.ndim != 1 or samples.shape != (len(times), width):
            raise InputError(
                f"script: times {times.shape} and samples {samples.shape}; expected (M,), (M, {width})"
            )
        if not np.isfinite(times).all() or (np.diff(times) < 0).any():
            raise InputError("script: times must be finite and non-decreasing")
        buffer = self._levers if levers else self._axes
        buffer.add(times, samples, self._counts_of(buffer))
        if final:
            stream, count = buffer.stream, buffer.count
            buffer.stream = stream._replace(
                time_s=stream.time_s[:count].copy(), samples=stream.samples[:count].copy()
            )
            if (self.live.mode == MANUAL) == levers:
                self.live = self.live._replace(stream=buffer.stream)

    def _counts_of(self, buffer: _Buffer) -> Any:
        mode = self.live.mode
        active = (mode == MANUAL) == (buffer is self._levers) and mode != PROGRAMMED
        return self.live.state.counts if active else np.zeros(COUNTS, dtype=np.int64)

    def _record_input(self, device: str, values: FloatArray) -> None:
        if self._listeners:
            self._emit("input", "operator", device, data={"values": values.tolist()}, store=False)

    # -- buttons and parameters ----------------------------------------------------------

    def request(self, action: str, *, who: str = "operator") -> Reply:
        """A button of the control unit (ACTIONS), effective from the next tick."""
        if action not in ACTIONS:
            self._emit("button", who, f"{action!r} refused: unknown; valid: {', '.join(ACTIONS)}",
                       data={"action": str(action), "accepted": False})  # fmt: skip
            return Reply(False, f"unknown action {action!r}; valid: {', '.join(ACTIONS)}")
        now = self.now_s
        if self._unit_at != now:  # the unit learns the arm's speed at this tick first
            self._take_unit_events(self._tick_unit())
        if action == "start_measuring" and self.site is None:
            reason = "no scanner: this controller has no site to measure"
            self._emit("button", who, f"{action} refused: {reason}",
                       data={"action": action, "accepted": False})  # fmt: skip
            return Reply(False, reason)
        unit = self.unit
        calls: dict[str, Callable[[], Any]] = {
            "mode_off": lambda: unit.select_mode(Mode.OFF, now),
            "mode_manual": lambda: unit.select_mode(Mode.MANUAL, now),
            "mode_cartesian": lambda: unit.select_mode(Mode.CARTESIAN, now),
            "mode_automatic": lambda: unit.select_mode(Mode.AUTOMATIC, now),
            "mode_programmed": lambda: unit.select_mode(Mode.PROGRAMMED, now),
            "press_enable": lambda: unit.set_enable(True, now),
            "release_enable": lambda: unit.set_enable(False, now),
            "pump_on": lambda: unit.pump_on(now),
            "pump_off": lambda: unit.pump_off(now),
            "start_measuring": lambda: unit.start_measuring(now),
            "stop_measuring": lambda: unit.stop_measuring(now),
            "emergency_stop": lambda: unit.emergency_stop(now),
            "reset": lambda: unit.reset(now),
        }
        reply = calls[action]()
        if action == "start_measuring" and reply.accepted and self._measuring is None:
            self._start_measuring()
        if action == "reset" and reply.accepted and self.machine is not None:
            reset = getattr(self.machine, "reset_faults", None)
            if reset is not None and not reset():
                self._emit("machine_fault", "machine", "reset refused by the machine: a cause remains")
        self._emit(
            "button", who, f"{action}: {reply.reason}", data={"action": action, "accepted": reply.accepted}
        )
        self._take_unit_events(self._tick_unit())  # what the button did, in its order
        return Reply(bool(reply.accepted), str(reply.reason))

    def set_parameter(
        self, name: str, value: object, *, who: str = "engineer", role: str = "engineer"
    ) -> ChangeResult:
        """Change a host parameter (runtime.parameters: checked, refused while it would make
        the commanded motion jump); effective from the next tick; recorded either way."""
        change = ParameterChange(str(name), value, who, self.now_s)
        moving = bool(self.output.motion_allowed)
        result = self.parameters.apply(change, moving=moving, role=role)
        if result.accepted and result.parameters is not self.parameters:
            try:
                self._take_parameters(result.parameters)
            except InputError as err:  # the set is valid, but the arm cannot take it
                result = dataclasses.replace(
                    result, accepted=False, parameters=self.parameters, reason=f"{name}: {err}"
                )
        kind = "parameter_change" if result.accepted else "parameter_refused"
        self._emit(kind, who, result.reason, old_value=result.old_text, new_value=result.new_text,
                   data={"name": result.name, "role": role, "value": _plain(value)})  # fmt: skip
        return result

    def set_parameters(
        self, changes: Any, *, who: str = "engineer", role: str = "engineer", count: int | None = None
    ) -> Reply:
        """A set of host parameter changes ((name, value), ...), all or none: each checked
        as set_parameter checks it, on the set the ones before it make, and the whole set
        taken at one tick boundary when every one passes. Refused whole when one does not,
        or when count (how many the sender says the set holds) differs from the changes
        that came (a set cut off on its way: a lost host link never leaves half a set).
        Recorded: a parameter_change for each change, or one parameter_refused naming why."""
        items = [(str(name), value) for name, value in changes]
        if count is not None and count != len(items):
            reason = f"a parameter set of {len(items)} of its {count} changes: incomplete, nothing taken"
            self._emit("parameter_refused", who, reason, data={"names": [n for n, _ in items], "role": role})
            return Reply(False, reason)
        moving = bool(self.output.motion_allowed)
        working, results = self.parameters, []
        for name, value in items:
            result = working.apply(ParameterChange(name, value, who, self.now_s), moving=moving, role=role)
            if not result.accepted:
                reason = f"the set of {len(items)} changes refused, nothing taken: {result.reason}"
                data = {"name": result.name, "role": role, "value": _plain(value)}
                self._emit("parameter_refused", who, reason, old_value=result.old_text,
                           new_value=result.new_text, data=data)  # fmt: skip
                return Reply(False, reason)
            working = result.parameters
            results.append((result, value))
        try:
            self._take_parameters(working)
        except InputError as err:
            reason = f"the set of {len(items)} changes refused, nothing taken: {err}"
            self._emit("parameter_refused", who, reason, data={"names": [n for n, _ in items], "role": role})
            return Reply(False, reason)
        for result, value in results:
            data = {"name": result.name, "role": role, "value": _plain(value)}
            self._emit("parameter_change", who, result.reason, old_value=result.old_text,
                       new_value=result.new_text, data=data)  # fmt: skip
        return Reply(True, f"a set of {len(items)} changes taken, effective from the next tick")

    def _take_parameters(self, parameters: HostParameters) -> None:
        old = self.parameters
        self.parameters = parameters
        key = self._compiled_key(parameters)
        if key != self._controller_key:
            try:
                self.controller = self._compiled_params(parameters)
            except Exception:
                self.parameters = old
                raise
            self._controller_key = key
        self.pump.set_limit(parameters.number("pump_limit_m3s"))
        self._cartesian = self._cartesian_params()._replace(frame=self._cartesian.frame)
        self._manual = self._manual_params()
        self._concrete_m3s = parameters.number("concrete_flow_m3s")
        timeout = parameters.number("input_timeout_s")
        for buffer in (self._axes, self._levers):
            buffer.stream = buffer.stream._replace(timeout_s=timeout)
        if self._automatic.radii.size > 1:
            self._automatic = self._automatic._replace(
                stand_off_m=parameters.number("stand_off_m"),
                max_speed_m_s=parameters.number("automatic_max_speed_m_s"),
                deadband=parameters.number("deadband"),
            )
            minimum = parameters.number("wall_clearance_m")
            if self._clearance is not None and self._clearance.minimum_m != minimum:
                self._clearance = self._wall_clearance(self._automatic)
        self.live = self.live._replace(
            cartesian=self._cartesian, manual=self._manual, automatic=self._automatic,
            stream=self._levers.stream if self.live.mode == MANUAL else self._axes.stream,
        )  # fmt: skip

    def set_wall(self, automatic: AutomaticParams) -> None:
        """The wall model of the automatic mode (after a scan), and of the wall clearance
        of the automatic and Cartesian modes."""
        self._automatic = automatic
        self.live = self.live._replace(automatic=automatic)
        self._clearance = self._wall_clearance(automatic)

    def _wall_clearance(self, automatic: AutomaticParams) -> WallClearance | None:
        if automatic.radii.size <= 1:  # no wall model
            return None
        minimum = self.parameters.number("wall_clearance_m")
        return WallClearance(automatic.radii, automatic.grid, minimum_m=minimum)

    # -- events -----------------------------------------------------------------------

    def add_listener(self, listener: Callable[[ControllerEvent], None]) -> None:
        """listener(event) for every event from now on (and every input sample, kind
        "input", which `events` does not keep); it runs between ticks and must be quick."""
        self._listeners.append(listener)

    def _emit(self, kind: str, who: str, detail: str, *, old_value: str | None = None,
              new_value: str | None = None, data: dict[str, Any] | None = None, store: bool = True,
              t_s: float | None = None) -> None:  # fmt: skip
        event = ControllerEvent(self.now_s if t_s is None else t_s, self.k, kind, who, detail, old_value,
                                new_value, data or {})  # fmt: skip
        if store:
            self.events.append(event)
        for listener in self._listeners:
            listener(event)

    def _take_unit_events(self, output: UnitOutput) -> None:
        for event in output.events:
            if event.name is EventName.RESET:
                self.fault = None  # the supervisor's fault is cleared with the unit's
            kind = _UNIT_KINDS.get(event.name, str(event.name))
            if event.name is EventName.MODE_CHANGED:
                old, _, new = event.detail.partition(";")[0].partition(" -> ")
                self._emit("mode_change", "unit", event.detail, old_value=old.strip(), new_value=new.strip(),
                           t_s=event.time, data={"unit_event": str(event.name)})  # fmt: skip
                continue
            self._emit(kind, "unit", event.detail, t_s=event.time, data={"unit_event": str(event.name)})

    # -- the tick ---------------------------------------------------------------------

    def _arm_speed(self) -> float:
        k = self.k
        if k - self.logs.row0 < 1:
            return 0.0
        q = self.logs.arrays.q
        row = self.logs.row(k)
        return float(np.max(np.abs(q[row] - q[row - 1]) / self.dt / self.robot.velocity_limits))

    def _tick_unit(self) -> UnitOutput:
        now = self.now_s
        self.output = output = self.unit.tick(now, self._arm_speed())
        self._unit_at = now
        return output

    def unit_output(self) -> UnitOutput:
        """The control unit's output for the next tick (the unit ticked now, if it was not)."""
        if self._unit_at != self.now_s:
            self._take_unit_events(self._tick_unit())
        return self.output

    def _follow_mode(self, output: UnitOutput) -> None:
        """The compiled mode of the unit's mode; entering a mode starts it at the arm's
        pose. A path stands in for the mode while a measuring run runs, and while the
        automatic mode's approach does: entered with the nozzle off the stand-off pose of
        its wall point (the rock is rough, the pose measured), the nozzle is taken there
        first, rest to rest (APPROACH_SPEED_M_S, APPROACH_TURN_RAD_S), then the mode starts."""
        if self._approach is not None and (output.mode is not Mode.AUTOMATIC or self.carry.done_ticks > 0):
            self._approach = None  # arrived, or another mode
        override = "measuring" if self._measuring is not None else "approach" if self._approach else ""
        if output.mode is self._mode and override == self._override:
            return
        self._mode = output.mode
        self._override = override
        mode = PROGRAMMED if override else _COMPILED_MODE[output.mode]
        self._input_counts += self.live.state.counts
        row = self.logs.row(self.k)
        x_now = self.logs.arrays.x[row].copy() if self.k > 0 else self.robot.task(self.plant.q)
        first = self.k == 0
        state = self.live.state if first else mode_state(x_now, self._wall_start, n_joints=self.n)
        if not first:
            state.pose_meas[:] = x_now
            buffer = self._levers if mode == MANUAL else self._axes
            state.counts[COUNT_NEXT_SAMPLE] = max(buffer.first_after(self.now_s) - 1, 0)
            if mode == AUTOMATIC:
                self._enter_wall(state, x_now)
                pose = np.empty(5)
                if wall_pose(self._automatic, state.wall[0], state.wall[1], pose):
                    at_pose = loop.PathReference(
                        np.vstack([pose] * 3), np.zeros((3, 5)), APPROACH_DS_S, np.zeros(3)
                    )
                    approach = _with_approach(at_pose, x_now)
                    if len(approach.x) > 3:  # farther than APPROACH_WITHIN
                        self._approach, self._override, mode = approach, "approach", PROGRAMMED
        stream = self._levers.stream if mode == MANUAL else self._axes.stream
        self.live = self.live._replace(mode=mode, state=state, stream=stream)
        self._lost = int(state.counts[COUNT_LOST])
        if self._override:  # measuring: held until the run's path is planned
            self.reference = self._approach if self._approach is not None else self._stand_in(x_now)
            self.carry = loop.initial_carry()._replace(demand=self.carry.demand, supply=self.carry.supply)
        elif output.mode is Mode.PROGRAMMED and self._path is not None:
            self.reference = self._path if first else _with_approach(self._path, x_now)
            if not first:
                self.carry = loop.initial_carry()._replace(demand=self.carry.demand, supply=self.carry.supply)
        elif mode == PROGRAMMED:  # mode OFF: hold where the arm is
            self.reference = self._stand_in(x_now)
            self.carry = loop.initial_carry()._replace(demand=self.carry.demand, supply=self.carry.supply)

    def _enter_wall(self, state: Any, x_now: FloatArray) -> None:
        """The automatic mode entered live: the wall point (station along the tunnel, angle
        over the profile: 0 at the crown, positive towards +y, as RockWall.angles_of) whose
        stand-off pose on the wall model is where the nozzle is, found by fixed-point
        steps from the nozzle's own station and angle about the axis. Within
        ENTRY_TOLERANCE_M outside the scanned area (a nozzle at the end of a measuring run)
        it is the nearest point inside; farther out the mode holds there (it does not
        start off the scan)."""
        params = self._automatic
        grid = params.grid  # packed: station from, step, cells, angle from, step, cells, centre y, z

        def angle_of(x: FloatArray) -> float:
            return math.atan2(x[1] - grid[6], x[2] - grid[7])

        radius = max(math.hypot(x_now[1] - grid[6], x_now[2] - grid[7]), 1.0)
        station, angle = float(x_now[0]), angle_of(x_now)
        pose = np.empty(5)
        for _ in range(ENTRY_STEPS):
            station = _into(station, grid[0:3], ENTRY_TOLERANCE_M)
            angle = _into(angle, grid[3:6], ENTRY_TOLERANCE_M / radius)
            if not wall_pose(params, station, angle, pose):
                break  # off the scan
            d_station, d_angle = float(x_now[0] - pose[0]), angle_of(x_now) - angle_of(pose)
            if abs(d_station) < 1e-7 and abs(d_angle) < 1e-7 / radius:
                break
            station, angle = station + d_station, angle + d_angle
        state.wall[0] = state.wall_next[0] = _into(station, grid[0:3], ENTRY_TOLERANCE_M)
        state.wall[1] = state.wall_next[1] = _into(angle, grid[3:6], ENTRY_TOLERANCE_M / radius)

    # -- the pace ---------------------------------------------------------------------

    def warm(self) -> None:
        """Load every kernel a live tick or the scanner's thread may call beyond the loop
        itself (compile it on a first run), so that none loads or compiles inside a paced
        loop (holding the interpreter lock for milliseconds): the kernels compiled at
        their first call that are marked live (sprayarm._jit.load_live; on a first run
        some come from a second process), the automatic mode's entry, the Cartesian
        mode's intent (the wall clearance asks it from Python), the deposition, the
        measuring run. Called before a paced loop starts."""
        _jit.load_live()
        wall_pose(no_wall(), 0.0, 0.0, np.empty(5))
        cartesian_xdot(self._cartesian, np.zeros(6), 0.0, 0.0, np.zeros(5))  # the clearance's intent
        if self.spray is not None:
            self.spray.warm()
        if self.site is not None:
            from sprayarm.runtime import measuring

            measuring.warm(self.robot, self.site, self.parameters)

    def report_overrun(self, missed: int) -> None:
        """The loop that paces this controller missed `missed` deadlines before this tick
        (runtime.pacing.Tick.missed). A stall as long as the input timeout or longer is a
        fault (the arm went uncontrolled that long: the valves close, a reset is needed);
        shorter overruns are recorded as `overrun` events, at most one a second, each with
        the deadlines missed since the last."""
        missed = int(missed)
        if missed <= 0:
            return
        stalled_s = missed * self.dt
        self._missed += missed
        stall = stalled_s >= self.parameters.number("input_timeout_s")
        if not stall and self.k - self._overrun_at < round(1.0 / self.dt):
            return
        self._emit("overrun", "pacer", f"{self._missed} deadlines missed ({stalled_s * 1e3:.0f} ms late)",
                   data={"missed": self._missed, "stall": stall, "late": missed})  # fmt: skip
        self._overrun_at, self._missed = self.k, 0
        if stall and self.fault is None and not self.output.estop_latched:
            self._fault_from(
                "pacer", f"control loop stalled {stalled_s * 1e3:.0f} ms: longer than the input timeout"
            )

    # -- the measuring run ----------------------------------------------------------------

    def _start_measuring(self) -> None:
        """The unit accepted start_measuring: plan the run on the scanner's thread (the
        arm held meanwhile); the plan is taken PLAN_DELAY_S later (runtime.measuring)."""
        from sprayarm.runtime import measuring

        if self._scanner is None:
            self._scanner = measuring.ScannerThread()
        if self.site is None:  # request refuses start_measuring without one
            return
        row = self.logs.row(self.k)
        x_now = self.logs.arrays.x[row].copy() if self.k > 0 else self.robot.task(self.plant.q)
        self._measuring = _Measuring(
            self._scanner.plan(self.robot, self.site, x_now, self.parameters, self.q3),
            self.k + max(1, round(measuring.PLAN_DELAY_S / self.dt)),
            self.parameters.count("measurements_per_scan"),
        )

    def _measuring_before(self, run: _Measuring, output: UnitOutput) -> None:
        """Before a tick of a measuring run: its end when the unit stopped measuring (the
        operator, an e-stop, a fault); the plan or the wall model when due."""
        from sprayarm.runtime import measuring

        if not output.measuring:
            done = len(run.scans)
            total = len(run.plan.scan_s) if run.plan is not None else 0
            self._end_measuring(f"measuring stopped after {done} of {total} scans: no new wall model",
                                {"completed": False, "scans": done})  # fmt: skip
            return
        if self.k < run.due:
            return
        if run.plan is None:
            try:
                plan = run.planning.result()
            except InputError as err:
                self._end_measuring(str(err), {"completed": False, "scans": 0})
                return
            run.plan = plan
            concrete = np.zeros(len(plan.x))
            self.reference = loop.PathReference(plan.x, plan.dxds, measuring.PATH_DS_S, concrete)
            self.carry = loop.initial_carry()._replace(demand=self.carry.demand, supply=self.carry.supply)
            grid = plan.grid
            self._emit("scan_started", "scanner", f"scan program of {plan.poses} poses over stations"
                       f" {grid.station_from_m:.2f}..{grid.station_to_m:.2f} m, angles"
                       f" {math.degrees(grid.angle_from_rad):.0f}..{math.degrees(grid.angle_to_rad):.0f}"
                       f" deg; {plan.unreachable} poses out of reach",
                       data={"poses": plan.poses, "unreachable_poses": plan.unreachable,
                             "path_s": float(len(plan.x) - 1) * measuring.PATH_DS_S})  # fmt: skip
        elif run.fit is not None:
            result = run.fit.result()
            model = result.model
            self.wall_model, self.scan_cloud = model, result.cloud
            number = self.parameters.number
            self.set_wall(
                automatic_params(model, stand_off_m=number("stand_off_m"),
                                 max_speed_m_s=number("automatic_max_speed_m_s"), deadband=number("deadband"))
            )  # fmt: skip
            figures = result.figures
            detail = (
                f"{figures['scans']} scans, {figures['valid_measurements']} of {figures['measurements']}"
                f" measurements valid; the wall model covers {figures['coverage']:.0%} of the area"
            )
            self._end_measuring(detail, {"completed": True, **figures})

    def _measuring_after(
        self, run: _Measuring, plan: MeasuringPlan, last: int, row: int, logs: loop.Logs
    ) -> None:
        """After a tick on the run's path: a scan for each pose the path passed, from where
        the arm is; after the last, the fit (taken FIT_DELAY_S later)."""
        from sprayarm.runtime import measuring

        if run.fit is not None or self._scanner is None or self.site is None:
            return
        scan_s = plan.scan_s
        while run.next_scan < len(scan_s) and self.carry.s >= scan_s[run.next_scan] - 1e-9:
            q_true = logs.q[row]
            q_measured = self._encoders if self.machine is not None else q_true
            scan = self._scanner.scan(self.robot, self.site, q_true, q_measured, last * self.dt, run.beams)
            run.scans.append(scan)
            run.next_scan += 1
        if run.next_scan == len(scan_s):
            run.fit = self._scanner.fit(run.scans, self.site, plan, run.beams)
            run.due = last + max(1, round(measuring.FIT_DELAY_S / self.dt))

    def _end_measuring(self, detail: str, data: dict[str, Any]) -> None:
        """The run ends: a `scan` event, the unit's measuring off, the unit's mode again
        from the arm's pose."""
        self._measuring = None
        self._emit("scan", "scanner", detail, data=data)
        if self.output.measuring:
            self.unit.stop_measuring(self.now_s, "scan program finished" if data["completed"] else detail)
            self._take_unit_events(self._tick_unit())

    def run(self, ticks: int) -> int:
        """Advance up to `ticks` ticks in one compiled call (module docstring); returns the
        ticks advanced (0 once a batch run has ended)."""
        if self.ended:
            return 0
        if isinstance(ticks, bool) or not isinstance(ticks, int) or ticks < 1:
            raise InputError(f"ticks: {ticks!r} is not valid; expected a whole number of at least 1")
        if self._outside:  # the machine started with a joint beyond its range: say so once
            names, self._outside = ", ".join(self._outside), []
            self._emit("joint_outside_range", "supervisor",
                       f"{names} outside the joint range at the start: it may only move back in")  # fmt: skip
        output = self.unit_output()
        if self._measuring is not None:
            self._measuring_before(self._measuring, output)
            output = self.output
        self._follow_mode(output)
        k = self.k
        external = self.machine is not None
        scale = self._judge_clearance(output) if self._clearance is not None else 1.0
        one = output.stopping or external or bool(self._override) or self._clearance_near
        k_stop = min(k + (1 if one else ticks), self.steps)
        hold = self._read_machine() if external else False
        output = self.output
        motion = output.motion_allowed and self._mode is not Mode.OFF and not hold
        unit = loop.UnitCommand(
            float(output.velocity_scale) * scale if motion else 0.0,
            0 if output.estop_latched or output.fault is not None else 1,
            1 if output.pump_on else 0,
        )
        buffer = self._levers if self.live.mode == MANUAL else self._axes
        if self.live.stream is not buffer.stream:  # grown, compacted or ended since
            self.live = self.live._replace(stream=buffer.stream)
        if not self.logs.keep and k_stop - self.logs.row0 + 1 > len(self.logs.arrays.time_s):
            self._feed(k)  # the rows that the window drops
        self.logs.make_room(k, k_stop)
        logs = self.logs.arrays
        end, carried = self._call(
            self.controller, self.state, self.work, self.plant_params, self.plant, self.reference, self.live,
            unit, self.carry, k, k_stop, self.steps, self.settle_ticks, self._noise.rows(k, k_stop), logs,
            self.logs.row0, self.end_at_path, self.patience_ticks, external, self._encoders,
        )  # fmt: skip
        self.carry = loop.Carry._make(carried)
        last = end - 1 if end else k_stop
        row = self.logs.row(last)
        if external and last > k:
            self._written[:] = logs.valve_command[self.logs.row(k)]
            pumped = self.machine.write(self._written)
            demand, supply = getattr(pumped, "demand", math.nan), getattr(pumped, "supply", math.nan)
            self._supply = float(supply)  # for the encoder check of the next reading
            if math.isfinite(demand) and math.isfinite(supply):  # the machine reports its pump
                self.carry = self.carry._replace(demand=float(demand), supply=float(supply))
            self._pump_report(demand, supply)
        elif last > k:  # the simulated plant's pump in the rows of ticks k + 1 .. last
            first = self.logs.row(k) + 1
            self._pump_report(logs.pump_demand_m3s[first : row + 1], logs.supply_factor[first : row + 1])
        if self.spray is not None:
            self._spray_ticks(self.spray, k, last, logs)
        self._after(k, last, row, logs)
        if self._measuring is not None and self._measuring.plan is not None:
            self._measuring_after(self._measuring, self._measuring.plan, last, row, logs)
        if end and (self.end_at_path or last >= self.steps):
            self.ended = end  # a batch run ends at its path's end, at a fault, or at its last tick
        advanced = last - k
        self.k = last
        self._unit_at = None
        return advanced

    def _spray_ticks(self, spray: LiveSpray, k: int, last: int, logs: loop.Logs) -> None:
        """The concrete of ticks k .. last - 1 onto the site's rock (runtime.spraying)."""
        from sprayarm.runtime.spraying import SPRAY_EVERY

        volume = self._concrete_m3s * self.dt
        for tick in range(k, last):
            row = self.logs.row(tick)
            if logs.pump_on[row] > 0.5:
                spray.flow(volume)
                self._spray_x[:] = logs.x[row]
                if (tick + 1) % SPRAY_EVERY == 0:
                    spray.place(self._spray_x, tick * self.dt)
            else:
                spray.place(self._spray_x, tick * self.dt)  # the rest of a block (nothing when none)

    def _read_machine(self) -> bool:
        """The machine's encoders into the tick, its faults to the unit; True when a joint
        could not be read (it keeps its last value and this tick holds: no motion on a
        guess)."""
        q = self.machine.read()
        if self._encoder_check is not None:
            self._check_encoders(self._encoder_check, q)
        unread = ~np.isfinite(q)
        if unread.any():
            self._unread += 1
            q = np.where(unread, self._encoders, q)
            if self._unread == self.patience_ticks + 1 and self.output.fault is None:
                names = [self.robot.joint_names[i] for i in np.flatnonzero(unread)]
                self._fault_from("machine", f"no encoder data: {', '.join(names)}")
        else:
            self._unread = 0
        self._encoders[:] = q
        simulated = getattr(getattr(self.machine, "nodes_sim", None), "plant", None)
        self.plant.q[:] = simulated.q if simulated is not None else q  # logged and judged
        faults = list(getattr(self.machine, "faults", ()))
        for record in faults[self._machine_faults :]:
            if dataclasses.is_dataclass(record) and not isinstance(record, type):
                fields = dataclasses.asdict(record)
            else:
                fields = record._asdict() if hasattr(record, "_asdict") else {"detail": str(record)}
            detail = f"{fields.get('node', '')} {fields.get('kind', '')}: {fields.get('detail', '')}".strip()
            data = {f"fault_{k}" if k in ("t_s", "kind", "detail", "who", "tick") else k: _plain(v)
                    for k, v in fields.items()}  # fmt: skip
            self._emit("machine_fault", "machine", detail, data=data)
        self._machine_faults = len(faults)
        fault = getattr(self.machine, "fault", None)
        if fault is not None and self.output.fault is None and not self.output.estop_latched:
            self._fault_from("machine", str(fault))
        return bool(unread.any())  # hold this tick

    def _judge_clearance(self, output: UnitOutput) -> float:
        """The wall clearance before this tick (control.clearance) in the Cartesian and
        automatic modes: the scale of the motion (its approach to the wall slowed near the
        minimum distance, stopped at it: a `wall_clearance` event), a supervisor fault when
        the nozzle is closer than the minimum; one tick per call near the wall."""
        clearance = self._clearance
        mode = self.live.mode
        if clearance is None or self._override or mode not in (CARTESIAN, AUTOMATIC):
            self._clearance_near = False
            return 1.0
        x = self.logs.arrays.x[self.logs.row(self.k)] if self.k > 0 else self.robot.task(self.plant.q)
        if mode == CARTESIAN:  # the mode's commanded velocity, and what the operator asks for
            velocity, top = self.live.state.xdot[:3], self._cartesian.max_linear_speed
            intent = self._cartesian_intent(x)
        else:  # the nozzle's measured velocity (the mode's table also carries its catch-up)
            velocity, top = self._nozzle_velocity(), self._automatic.max_speed_m_s
            intent = velocity
        state = clearance.judge(x[:3], velocity, top, intent)
        self._clearance_near = clearance.near(state.distance_m, CLEARANCE_NEAR_M)
        minimum = clearance.minimum_m
        data = {"distance_m": state.distance_m, "minimum_m": minimum, "approach_m_s": state.approach_m_s}
        if state.stopped and not self._clearance_stopped and output.motion_allowed:
            self._emit("wall_clearance", "supervisor", f"the nozzle {state.distance_m:.2f} m from the wall"
                       f" model: its approach stopped at the minimum {minimum:.2f} m", data=data)  # fmt: skip
        self._clearance_stopped = state.stopped
        fresh = state.breached and not self._clearance_breached
        if fresh and output.fault is None and not output.estop_latched:
            self._fault_from("supervisor", f"wall clearance: the nozzle {state.distance_m:.2f} m from"
                             f" the wall model, less than the minimum {minimum:.2f} m",
                             data={"check": "wall_clearance", **data})  # fmt: skip
        self._clearance_breached = state.breached
        return state.scale

    def _nozzle_velocity(self, ticks: int = 10) -> FloatArray:
        """The nozzle's velocity (3,) [m/s] over the last `ticks` logged ticks (fewer at the start)."""
        row = self.logs.row(self.k)
        back = min(ticks, row)
        if back < 1:
            return np.zeros(3)
        x = self.logs.arrays.x
        return np.asarray((x[row, :3] - x[row - back, :3]) / (back * self.dt))

    def _cartesian_intent(self, x: FloatArray) -> FloatArray:
        """The nozzle's velocity (3,) [m/s] that the operator's newest sample asks of the
        Cartesian mode (its deflection as the mode maps it; zero for none or a bad one)."""
        buffer = self._axes
        index = buffer.first_after(self.now_s) - 1
        xdot = np.zeros(5)
        if index >= 0:
            sample = buffer.stream.samples[index]
            if np.isfinite(sample).all() and (np.abs(sample) <= 1.0).all():
                cartesian_xdot(self._cartesian, np.ascontiguousarray(sample), float(x[3]), float(x[4]), xdot)
        return xdot[:3]

    def _pump_report(self, demand: Any, supply: Any) -> None:
        """The machine's pump figures of the ticks just run (control.pump.PumpMonitor):
        the resolution plans with the flow the pump gives when it is less than the set
        limit (a `pump_limited` event when that starts and ends); below the minimum flow
        a fault holds the arm."""
        monitor = self.pump
        state = monitor.report(demand, supply)
        limit = monitor.limit_m3s
        applied = self._pump_planned if self._pump_planned is not None else limit
        planned = monitor.planning_limit(applied)
        reduced = planned if planned < limit else None
        if reduced != self._pump_planned:
            if (reduced is None) != (self._pump_planned is None):
                lpm = M3S_TO_LPM
                detail = (
                    f"the pump gives {state.available_m3s * lpm:.0f} L/min of the set {limit * lpm:.0f}:"
                    " the motion is planned with it" if reduced is not None
                    else f"the pump keeps up again: planned with the set {limit * lpm:.0f} L/min"
                )  # fmt: skip
                self._emit("pump_limited", "supervisor", detail,
                           data={"available_m3s": state.available_m3s, "limit_m3s": limit})  # fmt: skip
            self._pump_planned = reduced
            margin = self.parameters.number("cap_margin")
            flow = reduced if reduced is not None else limit
            self.controller = self.controller._replace(pump_limit=float(flow * margin))
            self._controller_key = self._compiled_key(self.parameters)
        if state.low and self.output.fault is None and not self.output.estop_latched:
            lpm = M3S_TO_LPM
            self._fault_from(
                "supervisor", f"pump flow {state.available_m3s * lpm:.0f} L/min below the minimum"
                f" {monitor.minimum_m3s * lpm:.0f} L/min: held",
                data={"check": "pump", "available_m3s": state.available_m3s},
            )  # fmt: skip

    def _check_encoders(self, check: EncoderCheck, q: FloatArray) -> None:
        """The supervisor's encoder plausibility (control.plausibility) on the machine's
        reading q (n,) against the valve commands written since the last one and the pump's
        supply factor reported with them: a jump, a frozen reading, one against the
        commanded motion or a joint that moves less than its valve asks is a fault (the valves closed,
        the operator's reset needed); a missing reading is left to _read_machine's patience."""
        found = check.check(q, self._written, self._supply)
        if found is None or found.kind == "unread":
            return
        if self.output.fault is None and not self.output.estop_latched:
            data = {"check": "encoder_plausibility", "finding": found.kind,
                    "joints": [self.robot.joint_names[i] for i in found.joints]}  # fmt: skip
            self._fault_from("supervisor", f"encoder plausibility: {found.detail}", data=data)

    def _fault_from(self, who: str, reason: str, *, data: dict[str, Any] | None = None) -> None:
        now = self.now_s
        self.fault = reason
        self.unit.set_fault(now, reason)
        self._emit("fault", who, reason, data=data)
        self._take_unit_events(self._tick_unit())

    def _call(self, *args: Any) -> tuple[int, tuple[Any, ...]]:
        """run_loop(*args). Numba's dispatcher types every argument at each call (for these
        nested tuples of arrays, most of a live tick's cost); while the same objects come
        again (their types cannot have changed), the compiled overload found for them the
        first time is called directly; new objects find it by their types' fingerprint
        (runtime.loop.call)."""
        key = (*(id(a) for a in args[:7]), id(args[14]))
        if key == self._call_key and self._entry is not None:
            return cast("tuple[int, tuple[Any, ...]]", self._entry(*args))
        result, self._entry = loop.call(args)
        self._call_key = key
        return result

    def _after(self, k: int, last: int, row: int, logs: loop.Logs) -> None:
        """Events of the ticks k .. last: a fault, concrete starting or stopping, a lost input."""
        code = int(logs.fault[row])
        if code and self.fault is None and self.output.fault is None:
            self.fault = FAULT_NAMES.get(code, f"fault {code}")
            t = last * self.dt
            self.unit.set_fault(t, self.fault)
            self._emit("fault", "supervisor", self.fault, t_s=t, data={"code": code})
        first = self.logs.row(k)
        if row - first <= 1:  # a live tick: two rows, without NumPy's per-call cost
            for index in range(row - first + 1):
                on = bool(logs.pump_on[first + index] > 0.5)
                if on != self._concrete:
                    self._emit(
                        "spray_pass", "controller", "start" if on else "end", t_s=(k + index) * self.dt
                    )
                    self._concrete = on
            flowing = logs.pump_on[0:0] > 0.5  # done
        else:
            flowing = logs.pump_on[first : row + 1] > 0.5
        if flowing.size and (flowing[-1] != self._concrete or (flowing != flowing[-1]).any()):
            changes = np.flatnonzero(np.diff(np.concatenate([[self._concrete], flowing]).astype(np.int8)))
            for change in changes.tolist():
                on = bool(flowing[change])
                self._emit("spray_pass", "controller", "start" if on else "end", t_s=(k + change) * self.dt)
            self._concrete = bool(flowing[-1])
        lost = int(self.live.state.counts[COUNT_LOST])
        if lost > self._lost and self.live.mode != PROGRAMMED:
            self._emit(
                "input_lost", "watchdog", f"no fresh input within {self.live.stream.timeout_s:g} s: stopping"
            )
        self._lost = lost

    def tick(self) -> Telemetry:
        """Advance one control period from the newest input; the tick's telemetry."""
        k = self.k
        self.run(1)
        logs, row = self.logs.arrays, self.logs.row(k)
        after = min(row + 1, self.logs.row(self.k))
        self.last = Telemetry(
            t_s=k * self.dt,
            mode=self._mode.value,
            q=logs.q[after].copy(),
            q_set=logs.q_set[after].copy(),
            valve_command=logs.valve_command[row].copy(),
            flows_m3s=logs.flows_m3s[after].copy(),
            pump_demand_m3s=float(logs.pump_demand_m3s[after]),
            tracking_error_m=float(logs.position_error_m[row]),
            angle_error_rad=float(logs.angle_error_rad[row]),
            limited_by=int(logs.limited_by[after]),
            fault=self.fault,
            x=logs.x[row].copy(),
            x_ref=logs.x_ref[row].copy(),
        )
        return self.last

    def _feed(self, stop: int) -> None:
        if stop > self._fed:
            self.sums.add(self.logs.arrays, self.logs.row(self._fed), self.logs.row(stop))
            self._fed = stop

    def figures(self) -> dict[str, Any]:
        """The run's figures over every tick so far (runtime.figures.RunningFigures)."""
        self._feed(self.ended if self.ended else self.k + 1)
        return self.sums.figures()

    def unit_final(self) -> dict[str, Any]:
        """The control unit's state now, as a run's summary reports it."""
        out = self.unit.snapshot()
        return {
            "mode": out.mode.value,
            "pump_on": out.pump_on,
            "estop_latched": out.estop_latched,
            "motion_allowed": out.motion_allowed,
            "fault": out.fault,
        }

    def input_counts(self) -> dict[str, int]:
        """The operator input's counts over the session: ticks with a rejected sample, with
        no fresh command, held at the edge of the scan; losses of the input."""
        counts = self._input_counts + self.live.state.counts
        return {
            "samples": self._axes.count + self._levers.count,
            "rejected_ticks": int(counts[COUNT_REJECTED]),
            "stale_ticks": int(counts[COUNT_STALE]),
            "held_at_edge_ticks": int(counts[COUNT_HELD]),
            "losses": int(counts[COUNT_LOST]),
        }

    def shutdown(self) -> None:
        """Close every valve of the machine (idempotent; the simulated plant needs nothing)
        and stop the scanner's thread."""
        if self._scanner is not None:
            self._scanner.shutdown()
        if self.machine is not None:
            self.machine.shutdown()

    def time_series(self) -> loop.Logs:
        """The rows of a batch run (keep_logs): views of ticks 0 .. the last logged."""
        rows = self.ended if self.ended else self.k + 1
        return loop.Logs(*(array[:rows] for array in self.logs.arrays))


def _with_approach(path: loop.PathReference, x_now: FloatArray) -> loop.PathReference:
    """The path with an approach from the nozzle's pose x_now to its first pose prepended
    (module constants; a smooth start and stop; the pump off), at the path's spacing."""
    start = path.x[0]
    delta = start - x_now
    delta[3] = (delta[3] + math.pi) % (2 * math.pi) - math.pi
    distance = float(np.linalg.norm(delta[:3]))
    turn = float(np.abs(delta[3:]).max())
    if distance <= APPROACH_WITHIN and turn <= APPROACH_WITHIN:
        return path
    # smoothstep u(t) = 3 t^2 - 2 t^3 peaks at 1.5 times the mean speed
    duration = max(1.5 * distance / APPROACH_SPEED_M_S, 1.5 * turn / APPROACH_TURN_RAD_S, 0.5)
    rows = max(3, math.ceil(duration / path.ds) + 1)
    t = np.linspace(0.0, 1.0, rows)
    u = (3.0 * t**2 - 2.0 * t**3)[:, None]
    du = (6.0 * t - 6.0 * t**2)[:, None] / ((rows - 1) * path.ds)
    x = x_now + u * delta
    x[-1] = start
    dxds = du * delta
    return loop.PathReference(
        np.vstack([x[:-1], path.x]), np.vstack([dxds[:-1], path.dxds]), path.ds,
        np.concatenate([np.zeros(rows - 1), path.pump]),
    )  # fmt: skip


@dataclass
class _Measuring:
    """A measuring run under way (runtime.measuring): planning until `plan` is taken at
    tick `due`, then scanning along its path, then fitting until `fit` is taken at `due`."""

    planning: Future[MeasuringPlan]
    due: int
    beams: int
    plan: MeasuringPlan | None = None
    next_scan: int = 0
    scans: list[Future[Scan]] = field(default_factory=list)
    fit: Future[Any] | None = None


def _into(value: float, axis: FloatArray, tolerance: float) -> float:
    """value moved inside the cells of one grid axis (first edge, step, cells) when it
    lies within tolerance outside them, else as it is."""
    first, step, cells = float(axis[0]), float(axis[1]), float(axis[2])
    low, high = first + 1e-9 * step, first + step * cells - 1e-9 * step
    return min(max(value, low), high) if low - tolerance <= value <= high + tolerance else value


def _plain(value: object) -> object:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    return value if isinstance(value, str | int | float | list | type(None)) else repr(value)
