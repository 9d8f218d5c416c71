"""The live controller: one tick at a time from live input, on the same compiled tick as
the batch runs (runtime.loop.run_loop, called for one tick).

    newest input sample (latest value wins, receiver's clock)
      -> control unit (mode, pump, enable, e-stop latch, reset)
      -> the active mode (Cartesian: six axes integrated every tick)
      -> controller step (resolver, saturation, setpoint, servo) -> supervisor
      -> machine (the simulated plant) -> encoders -> next tick

Input samples are stamped with the controller's clock when they arrive (`submit`), so
that the watchdog judges them on the receiver's clock; the samples wait in a buffer that
the compiled watchdog reads. The buffer's free slots hold +inf, so the live stream never
"ends". Every tick's state is available as a `Telemetry` record.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm import _validate
from sprayarm.control import ControlUnit, Mode, UnitOutput
from sprayarm.control.kernels import FAULT_NAMES, ControllerState, controller_work
from sprayarm.control.mode_kernels import (
    CARTESIAN,
    COUNT_NEXT_SAMPLE,
    InputStream,
    LiveInput,
    cartesian_params,
    mode_state,
    no_wall,
)
from sprayarm.control.params import controller_params
from sprayarm.errors import InputError
from sprayarm.hydraulics import load_hydraulics
from sprayarm.machine.kernels import PlantParams, plant_state
from sprayarm.resolve import NullSpaceResolver, constrained_seed, solve_constrained
from sprayarm.robot import Robot, load_robot
from sprayarm.runtime import loop

FloatArray = NDArray[np.float64]
#: Input samples the buffer holds between two compactions.
BUFFER_SAMPLES = 4096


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


class LiveController:
    """The controller of one arm with the simulated machine, stepped tick by tick.

    robot: the arm (default sc30); start: the nozzle's start pose (5,) [m, rad]; q3: the
    held telescope of the start pose (eq. 5) [m]; method: "nullspace" or "constrained";
    period_s: the control period [s]; seed: the encoders' noise."""

    def __init__(
        self,
        *,
        robot: Robot | None = None,
        start: Any = (8.0, 0.0, 5.5, 0.0, 0.0),
        q3: float = 0.6,
        method: str = "nullspace",
        period_s: float = 1e-3,
        seed: int = 0,
        plant_substeps: int = 4,
        servo_gain: float = 8.0,
    ) -> None:
        if method not in ("nullspace", "constrained"):
            raise InputError(f"method: {method!r} is not valid; expected 'nullspace' or 'constrained'")
        if not (math.isfinite(period_s) and 1e-4 <= period_s <= 0.1):
            raise InputError(f"period_s: {period_s!r} is not valid; expected 0.0001 to 0.1 s")
        self.robot = robot if robot is not None else load_robot()
        hydraulics = load_hydraulics(self.robot)
        x0 = _validate.vector("start", start, 5)
        found = solve_constrained(self.robot, x0, constrained_seed(self.robot, q3), q3=q3)
        if not found.converged or found.violated_limits:
            raise InputError(f"start: {np.round(x0, 3).tolist()} is not reachable: {found.reason}")
        n = self.robot.n_joints
        self.dt = float(period_s)
        resolver = NullSpaceResolver(self.robot)
        self.controller = controller_params(
            self.robot, hydraulics, method=method, resolver=resolver, hold_value=q3, servo_gain=servo_gain,
            dt=self.dt,
        )  # fmt: skip
        q0 = np.asarray(found.q)
        self.state = ControllerState(q0.copy(), np.zeros(n))
        self.work = controller_work(n)
        self.plant_params = PlantParams(self.controller.hydraulics, self.dt, int(plant_substeps))
        self.plant = plant_state(q0)
        x_start = self.robot.task(q0)
        table = np.vstack([x_start, x_start, x_start])
        self.reference = loop.PathReference(table, np.zeros((3, 5)), 1.0, np.zeros(3))
        times = np.full(BUFFER_SAMPLES, np.inf)
        samples = np.zeros((BUFFER_SAMPLES, 6))
        self._stream = InputStream(times, samples, 0.1, 0.0)
        self._count = 0  # samples in the buffer
        self.live = LiveInput(CARTESIAN, self._stream, cartesian_params(), no_wall(), mode_state(x_start))
        self.unit = ControlUnit()
        self.unit.tick(0.0, 0.0)
        self.carry = loop.initial_carry()
        self.logs = loop.empty_logs(2, n)
        self._rng = np.random.default_rng(seed)
        self.k = 0
        self.output: UnitOutput = self.unit.snapshot()
        self.last: Telemetry | None = None
        self.fault: str | None = None

    # -- input ------------------------------------------------------------------------

    @property
    def now_s(self) -> float:
        """The controller's clock: the time of the next tick [s]."""
        return self.k * self.dt

    def submit(self, axes: Any) -> None:
        """A new input sample (6,) [vx, vy, vz, wx, wy, wz], received now: stamped with the
        controller's clock (the receiver's), judged by the watchdog at the next tick. A
        sample with NaN, inf or values outside [-1, 1] is kept and rejected whole there."""
        values = np.asarray(axes, dtype=np.float64)
        if values.shape != (6,):
            raise InputError(f"axes: shape {values.shape} is not valid; expected (6,)")
        if self._count == BUFFER_SAMPLES:
            self._compact()
        self._stream.samples[self._count] = values
        self._stream.time_s[self._count] = self.now_s
        self._count += 1

    def _compact(self) -> None:
        """Keep the samples the watchdog has not read, and the newest one read."""
        counts = self.live.state.counts
        first = max(int(counts[COUNT_NEXT_SAMPLE]) - 1, 0)
        kept = self._count - first
        self._stream.time_s[:kept] = self._stream.time_s[first : self._count]
        self._stream.samples[:kept] = self._stream.samples[first : self._count]
        self._stream.time_s[kept:] = np.inf
        counts[COUNT_NEXT_SAMPLE] -= first
        self._count = kept

    # -- the tick ---------------------------------------------------------------------

    def tick(self) -> Telemetry:
        """Advance one control period from the newest input."""
        now = self.now_s
        logs = self.logs
        arm_speed = (
            0.0
            if self.last is None
            else float(np.max(np.abs(logs.q[1] - logs.q[0]) / self.dt / self.robot.velocity_limits))
        )
        self.output = output = self.unit.tick(now, arm_speed)
        cartesian = output.mode is Mode.CARTESIAN
        unit = loop.UnitCommand(
            float(output.velocity_scale) if output.motion_allowed and cartesian else 0.0,
            0 if output.estop_latched or output.fault is not None else 1,
            1 if output.pump_on else 0,
        )
        live = self.live._replace(stream=self._stream._replace(start_s=now))  # the mode's clock: now
        noise = self._rng.standard_normal((1, self.robot.n_joints))
        # one tick: log row 0 is the state at its start (with its reference and valve
        # commands), row 1 the state after it
        _, self.carry = loop.run_loop(
            self.controller, self.state, self.work, self.plant_params, self.plant, self.reference, live,
            unit, self.carry, 0, 1, 2, 0, noise, logs,
        )  # fmt: skip
        code = int(logs.fault[0])
        if code and self.fault is None:
            self.fault = FAULT_NAMES.get(code, f"fault {code}")
            self.unit.set_fault(now, self.fault)
        self.k += 1
        self.last = Telemetry(
            t_s=now,
            mode=output.mode.value,
            q=logs.q[1].copy(),
            q_set=logs.q_set[1].copy(),
            valve_command=logs.valve_command[0].copy(),
            flows_m3s=logs.flows_m3s[1].copy(),
            pump_demand_m3s=float(logs.pump_demand_m3s[1]),
            tracking_error_m=float(logs.position_error_m[0]),
            angle_error_rad=float(logs.angle_error_rad[0]),
            limited_by=int(logs.limited_by[1]),
            fault=self.fault,
            x=logs.x[0].copy(),
            x_ref=logs.x_ref[0].copy(),
        )
        return self.last
