"""Plain NumPy references of the compiled tick parts in control.kernels: the controller
step (null-space method) and the supervisor; and of the encoder plausibility
(control._plausibility_kernel: EncoderCheckReference). Same equations, written for clarity; the
path-keeping scale is found by bisection on the feasibility of each sigma instead of the
kernel's closed form, so the two are independent where it matters."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sprayarm.control.kernels import (
    FAULT_BLOCKED,
    FAULT_FOLLOWING_ERROR,
    FAULT_NONE,
    FAULT_UNREACHABLE,
    FOLLOWING_ERROR_M,
)
from sprayarm.hydraulics import HydraulicParams
from sprayarm.hydraulics import reference as hyd
from sprayarm.resolve import NullSpaceResolver
from sprayarm.resolve import reference as res

FloatArray = NDArray[np.float64]


class ReferenceStep(NamedTuple):
    """What the reference step computed."""

    command: FloatArray  # (n,) valve commands
    q_set: FloatArray  # (n,) the new setpoint
    qdot_cmd: FloatArray  # (n,) commanded joint velocity
    sigma: float
    mu: float
    advance: float  # [s of nominal time]


Bounds = tuple[FloatArray, FloatArray]  # (low, high) velocity bounds (n,)


def _feasible(
    qdot: FloatArray, bounds: Bounds, d_extend: FloatArray, d_retract: FloatArray, pump: float
) -> bool:
    low, high = bounds
    flow = float(np.sum(np.where(qdot > 0.0, d_extend * qdot, -d_retract * qdot)))
    slack = 1e-12 * np.maximum(np.abs(low), np.abs(high))
    inside = np.all(qdot <= high + slack) and np.all(qdot >= low - slack)
    return bool(inside and flow <= pump * (1.0 + 1e-12))


def velocity_bounds(
    q_set: FloatArray, cap: FloatArray, lower: FloatArray, upper: FloatArray, braking: FloatArray, dt: float
) -> Bounds:
    """The velocity bounds of a tick: the caps, and towards a setpoint limit at most what
    stops before it within one period and at the braking deceleration."""
    to_upper = np.maximum(upper - q_set, 0.0)
    to_lower = np.maximum(q_set - lower, 0.0)
    high = np.minimum(cap, np.minimum(to_upper / dt, np.sqrt(2.0 * braking * to_upper)))
    low = -np.minimum(cap, np.minimum(to_lower / dt, np.sqrt(2.0 * braking * to_lower)))
    return low, high


def path_scale(
    a: FloatArray, b: FloatArray, bounds: Bounds, d_extend: FloatArray, d_retract: FloatArray, pump: float
) -> tuple[float, float]:
    """(sigma, mu): the largest sigma in [0, 1] with a + sigma b feasible (bounds, pump),
    by bisection; when sigma = 0 is not feasible, sigma = 0 and the largest mu with mu a
    feasible."""
    if not _feasible(a, bounds, d_extend, d_retract, pump):
        low, high = 0.0, 1.0
        for _ in range(80):
            mid = 0.5 * (low + high)
            low, high = (mid, high) if _feasible(mid * a, bounds, d_extend, d_retract, pump) else (low, mid)
        return 0.0, low
    if _feasible(a + b, bounds, d_extend, d_retract, pump):
        return 1.0, 1.0
    low, high = 0.0, 1.0
    for _ in range(80):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if _feasible(a + mid * b, bounds, d_extend, d_retract, pump) else (low, mid)
    return low, 1.0


def nullspace_controller_step(
    resolver: NullSpaceResolver,
    hydraulics: HydraulicParams,
    *,
    q_set: Any,
    qdot_prev: Any,
    q_meas: Any,
    x_ref: Any,
    dxds: Any,
    moving: bool,
    speed_scale: float,
    joint_caps: Any,
    pump_limit_m3s: float,
    servo_gain: float,
    dt: float,
    lower: Any,
    upper: Any,
    braking: Any,
) -> ReferenceStep:
    """control.kernels.controller_step_inline with the null-space method (valves enabled,
    speed_scale > 0): resolution at the setpoint, path-keeping scale, setpoint, servo with
    feed-forward, lead and position feedback, and the valves' inverse model."""
    robot = resolver.robot
    q_set = np.asarray(q_set, dtype=float)
    q_meas = np.asarray(q_meas, dtype=float)
    options = {
        "weights": resolver.weights,
        "gains": resolver.gains,
        "constraint_motion": resolver.constraint_motion,
        "x_ref": x_ref,
        "task_feedback_gain": resolver.task_feedback_gain,
    }
    a = res.nullspace_step(robot, q_set, np.zeros(5), **options)  # internal motion, task feedback
    b = res.nullspace_step(robot, q_set, dxds, **options) - a if moving else np.zeros(robot.n_joints)
    cap = np.minimum(hyd.velocity_capacity(hydraulics, q_meas), np.asarray(joint_caps, dtype=float))
    d_extend = hyd.flow_for_velocity(hydraulics, q_meas, np.ones(robot.n_joints))[0]
    d_retract = hyd.flow_for_velocity(hydraulics, q_meas, -np.ones(robot.n_joints))[0]
    limits = [np.asarray(v, dtype=float) for v in (lower, upper, braking)]
    bounds = velocity_bounds(q_set, cap, limits[0], limits[1], limits[2], dt)
    sigma, mu = path_scale(a, b, bounds, d_extend, d_retract, pump_limit_m3s)
    qdot_cmd = speed_scale * mu * (a + sigma * b)
    new_set = q_set + qdot_cmd * dt
    prev = np.asarray(qdot_prev, dtype=float)
    prev = np.where(np.isnan(prev), qdot_cmd, prev)  # after a hold: no lead on the first tick
    lead = hydraulics.spool_time_constant_s * (qdot_cmd - prev) / dt
    servo = qdot_cmd + lead + servo_gain * (new_set - q_meas)
    command = hyd.valve_command_for_velocity(hydraulics, q_meas, servo)
    advance = speed_scale * sigma * mu * dt if moving else 0.0
    return ReferenceStep(command, new_set, qdot_cmd, sigma, mu, advance)


def supervise(
    position_error_m: float,
    failed: int,
    failed_ticks: int,
    blocked: int,
    blocked_ticks: int,
    settle_ticks: int,
) -> tuple[int, int, int]:
    """control.kernels.supervise_inline for a tick judged for the first time: (fault, the
    new counts of consecutive failed solves and of ticks the path could not advance)."""
    failed_ticks = failed_ticks + 1 if failed == 1 else 0
    blocked_ticks = blocked_ticks + 1 if blocked == 1 else 0
    if position_error_m > FOLLOWING_ERROR_M:
        return FAULT_FOLLOWING_ERROR, failed_ticks, blocked_ticks
    if failed_ticks > settle_ticks:
        return FAULT_UNREACHABLE, failed_ticks, blocked_ticks
    if blocked_ticks > settle_ticks:
        return FAULT_BLOCKED, failed_ticks, blocked_ticks
    return FAULT_NONE, failed_ticks, blocked_ticks


class EncoderCheckReference:
    """The encoder plausibility of control.plausibility.EncoderCheck in plain NumPy, for
    the tests: the same findings from the same readings, the model advanced with
    hydraulics.reference.advance (one sub-step, the pump unlimited) instead of the
    kernel's, the history kept as whole arrays of every reading instead of a ring.
    `check(q, command, supply)` returns (kind or None, the joints (n,) of the finding)."""

    def __init__(self, hydraulics: HydraulicParams, speed_limits: Any, *, dt: float) -> None:
        import dataclasses

        from sprayarm.control import plausibility as plaus
        from sprayarm.hydraulics import Pump

        self.p = plaus
        self.hydraulics = hydraulics
        self.unlimited = dataclasses.replace(
            hydraulics, pump=Pump(plaus.UNLIMITED_PUMP_M3S, hydraulics.pump.pressure_pa)
        )
        steps = np.asarray(hydraulics.encoder_step, dtype=np.float64)
        self.dt = float(dt)
        self.steps = steps
        self.max_step = 2.0 * np.asarray(speed_limits, dtype=np.float64) * self.dt
        self.open = np.asarray(hydraulics.deadband) + plaus.OPEN_MARGIN
        self.frozen_ticks = max(round(plaus.FROZEN_S / self.dt), 1)
        self.settle_ticks = max(round(plaus.SETTLE_S / self.dt), self.frozen_ticks)
        self.stuck_ticks = max(round(plaus.STUCK_S / self.dt), 1)
        self.spool_ticks = round(
            plaus.SPOOL_SETTLE * float(np.max(hydraulics.spool_time_constant_s)) / self.dt
        )
        n = hydraulics.n_joints
        self.last = np.full(n, np.nan)
        self.missed = np.zeros(n)
        self.same = np.zeros(n)
        self.since = np.zeros(n)
        self.open_ticks = np.zeros(n)
        self.direction = np.zeros(n)
        self.spool = np.zeros(n)
        self.cumulative = np.zeros(n)
        self.readings: list[FloatArray] = []
        self.asked: list[FloatArray] = []

    def check(self, q: Any, command: Any, supply: float = float("nan")) -> tuple[str | None, FloatArray]:
        p, h = self.p, self.hydraulics
        q = np.asarray(q, dtype=np.float64)
        command = np.asarray(command, dtype=np.float64)
        known_last = np.isfinite(self.last)
        start = np.where(known_last, self.last, 0.0)
        step = hyd.advance(self.unlimited, start, np.zeros_like(q), self.spool, command, self.dt, 1)
        self.spool = step.spool
        share = supply
        if not np.isfinite(share):
            demand = step.pump_demand_m3s
            share = h.pump.max_flow_m3s / demand if demand > h.pump.max_flow_m3s else 1.0
        expected = np.where(known_last, (step.q - start) * share, 0.0)
        near_upper = np.asarray(h.upper) - p.STOP_COUNTS * self.steps
        near_lower = np.asarray(h.lower) + p.STOP_COUNTS * self.steps
        on_stop = ((expected > 0) & (self.last >= near_upper)) | ((expected < 0) & (self.last <= near_lower))
        expected = np.where(on_stop, 0.0, expected)
        self.cumulative = self.cumulative + expected
        read = np.isfinite(q)
        known = read & known_last
        direction = np.where(command > self.open, 1.0, np.where(command < -self.open, -1.0, 0.0))
        along = (direction != 0) & (direction == self.direction)
        self.open_ticks = np.where(along, self.open_ticks + 1, np.where(direction != 0, 1.0, 0.0))
        self.direction = direction
        bound = self.max_step * (self.missed + 1) + p.JUMP_COUNTS * self.steps
        jumped = known & (np.abs(np.where(known, q - self.last, 0.0)) > bound)
        unchanged = known & (q == np.where(known, self.last, np.nan)) & (direction != 0)
        self.same = np.where(unchanged, self.same + 1, np.where(read, 0.0, self.same))
        self.since = np.where(unchanged, self.since + np.abs(expected), np.where(read, 0.0, self.since))
        frozen = (self.same >= self.frozen_ticks) & (self.since >= p.FROZEN_COUNTS * self.steps)
        self.readings.append(q.copy())
        self.asked.append(self.cumulative.copy())
        k = len(self.readings) - 1
        reversed_ = np.zeros(len(q), dtype=bool)
        if k >= self.frozen_ticks:
            moved = q - self.readings[k - self.frozen_ticks]
            settled = self.open_ticks >= self.settle_ticks
            reversed_ = (
                read & np.isfinite(moved) & settled & (moved * direction < -p.REVERSE_COUNTS * self.steps)
            )
        stuck = np.zeros(len(q), dtype=bool)
        followers = 0
        if k >= self.stuck_ticks:
            moved = (q - self.readings[k - self.stuck_ticks]) * direction
            asked = self.cumulative - self.asked[k - self.stuck_ticks]
            judged = read & np.isfinite(moved) & (self.open_ticks > self.stuck_ticks + self.spool_ticks)
            judged &= asked * direction >= p.STUCK_COUNTS * self.steps
            stuck = judged & (moved < p.STUCK_SHARE * np.abs(asked))
            followers = int((judged & ~stuck & (moved >= p.FOLLOW_SHARE * np.abs(asked))).sum())
        if stuck.any() and not np.isfinite(supply) and followers == 0:
            stuck[:] = False
        self.last = np.where(read, q, self.last)
        self.missed = np.where(read, 0.0, self.missed + 1)
        for kind, mask in (("jump", jumped), ("frozen", frozen), ("reversed", reversed_), ("stuck", stuck),
                           ("unread", ~read)):  # fmt: skip
            if mask.any():
                return kind, mask
        return None, np.zeros(len(q), dtype=bool)
