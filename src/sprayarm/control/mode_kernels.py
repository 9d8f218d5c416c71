"""The live operator modes inside the tick: every tick the newest input sample, through
the command watchdog, becomes this tick's reference (compiled; control.modes and
control.automatic are their plain-Python references).

- Cartesian (paper 5): six space-mouse axes -> the task velocity (deadband, scaling, TCP
  cap, vehicle or nozzle frame, roll dropped, slowed near beta = +-90 deg), rate limited.
- Automatic (paper 1 and 5): two axes move a point over the scanned wall (along the
  tunnel, along the profile); the nozzle stays at the stand-off along the measured normal
  with the jet against it; at the edge of the scanned area the point holds.
- Manual (paper 5, "move every joint separately"): one lever per joint -> that joint's
  velocity (deadband, full lever = the joint's manual speed), rate limited; the
  controller step keeps it within the caps, the braking distance to the limits and the
  pump (control.kernels).

Each tick the mode hands the controller step a two-row reference table at spacing dt:
the commanded pose now and where the command would take it in one period. The
controller step says how far along it the arm could follow (`advance`), and only that
much is taken (`advance_*`), and the commanded velocity falls to what the arm achieved:
a saturated arm never falls behind its command, and a released stick stops it within
the mode's deceleration ramp from its real speed, whatever the saturation did.

The watchdog judges the input on the receiver's clock: a sample older than timeout_s is
no command (the mode ramps to a stop); after a loss, or at the start, motion resumes only
after a neutral sample (every axis within its deadband), so a device unplugged deflected
and plugged in again still deflected does not move the arm. A sample with NaN, inf or a
value outside [-1, 1] is rejected whole: no command (hold).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np
from numpy.typing import NDArray

from sprayarm._jit import UNCOUNTED
from sprayarm.tunnel.wall_model import surface_inline

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

PROGRAMMED = 0
CARTESIAN = 1
AUTOMATIC = 2
MANUAL = 3

VEHICLE_FRAME = 0
NOZZLE_FRAME = 1

# counters of ModeState.counts
COUNT_NEXT_SAMPLE = 0  # index of the next sample not yet received
COUNT_ARMED = 1  # 1 once a neutral sample followed the start or a loss
COUNT_REJECTED = 2  # ticks whose newest sample was rejected (NaN, inf, outside [-1, 1])
COUNT_STALE = 3  # ticks of the stream without a fresh command (none yet, too old, waiting for neutral)
COUNT_HELD = 4  # ticks the automatic mode held at the edge of the scanned area
COUNT_LOST = 5  # losses of the stream (a gap longer than the timeout)
COUNTS = 6


class InputStream(NamedTuple):
    """Operator input as the receiver got it: receiver times (M,) [s], increasing, and
    the samples (M, 6) [vx, vy, vz, wx, wy, wz] in [-1, 1] (the manual mode: (M, n), one
    lever per joint)."""

    time_s: FloatArray
    samples: FloatArray
    timeout_s: float  # a sample older than this is no command [s]
    start_s: float  # receiver time of the tick where the operator starts [s]


class CartesianParams(NamedTuple):
    """control.modes.CartesianConfig as numbers, and the rate limits."""

    max_linear_speed: float  # [m/s] at full deflection of one axis
    max_angular_speed: float  # [rad/s]
    max_tcp_speed: float  # [m/s] cap of |v|
    deadbands: FloatArray  # (6,)
    singular_cos_beta: float
    singular_speed_floor: float
    frame: int  # VEHICLE_FRAME or NOZZLE_FRAME
    max_acceleration: float  # [m/s^2] of the position rates
    max_angular_acceleration: float  # [rad/s^2] of the angle rates


class AutomaticParams(NamedTuple):
    """control.automatic.AutomaticConfig as numbers, and the wall model."""

    radii: FloatArray  # (stations, angles) fitted radii of the wall model [m]
    grid: FloatArray  # WallModel.packed_grid
    stand_off_m: float
    max_speed_m_s: float  # of the wall point at full deflection
    deadband: float
    max_acceleration_m_s2: float


class ManualParams(NamedTuple):
    """The manual mode: per joint (n,) the lever's deadband, the speed at full lever
    [rad/s, m/s] and the rate limit of the commanded speed [rad/s^2, m/s^2]."""

    deadbands: FloatArray
    speeds: FloatArray
    accelerations: FloatArray


class ModeState(NamedTuple):
    """The live mode's memory (updated in place)."""

    x_cmd: FloatArray  # (5,) commanded pose [m, rad]
    xdot: FloatArray  # (5,) rate-limited commanded task velocity (Cartesian)
    wall: FloatArray  # (2,) station [m], angle [rad] of the wall point (automatic)
    wall_velocity: FloatArray  # (2,) [m/s] along the tunnel and along the profile
    wall_next: FloatArray  # (2,) where the command takes the wall point in one period
    table_x: FloatArray  # (2, 5) this tick's reference table
    table_dxds: FloatArray  # (2, 5)
    pose_meas: FloatArray  # (5,) the last measured nozzle pose
    counts: IntArray  # (COUNTS,) COUNT_*
    command: FloatArray  # (max(6, n),) the command in force this tick (zeros when none)
    scratch: FloatArray  # (16,) working space (no allocation per tick)
    accepted_at: FloatArray  # (1,) receiver time of the last accepted sample [s]; NaN before
    joint_rate: FloatArray  # (n,) rate-limited commanded joint velocity (manual) [rad/s, m/s]


def mode_state(x0: FloatArray, wall0: tuple[float, float] = (0.0, 0.0), *, n_joints: int = 8) -> ModeState:
    """A mode at rest at the pose x0 (5,) (and, automatic, the wall point wall0), for an
    arm of n_joints joints."""
    x = np.array(x0, dtype=np.float64)
    table = np.vstack([x, x])
    return ModeState(
        x_cmd=x.copy(), xdot=np.zeros(5), wall=np.array(wall0, dtype=np.float64), wall_velocity=np.zeros(2),
        wall_next=np.array(wall0, dtype=np.float64), table_x=table, table_dxds=np.zeros((2, 5)),
        pose_meas=x.copy(), counts=np.zeros(COUNTS, dtype=np.int64), command=np.zeros(max(6, n_joints)),
        scratch=np.zeros(16), accepted_at=np.full(1, np.nan), joint_rate=np.zeros(n_joints),
    )  # fmt: skip


@nb.njit(inline="always", cache=True)
def _neutral(sample, deadbands):  # type: ignore[no-untyped-def]
    for i in range(sample.shape[0]):  # noqa: SIM110 - compiled: no generator
        if abs(sample[i]) > deadbands[i]:
            return False
    return True


@nb.njit(inline="always", cache=True)
def _acceptable(sample):  # type: ignore[no-untyped-def]
    for i in range(sample.shape[0]):  # noqa: SIM110 - compiled: no generator
        if not abs(sample[i]) <= 1.0:  # NaN fails too
            return False
    return True


@nb.njit(inline="always", cache=True)
def _lose(counts):  # type: ignore[no-untyped-def]
    if counts[COUNT_ARMED] == 1:
        counts[COUNT_LOST] += 1
    counts[COUNT_ARMED] = 0


# called, not inlined into the modes' Numba IR: the three modes have it, and it compiles
# once; the fast loop's error model (numpy: a division by zero gives inf, not an exception).
# Without reference counting (sprayarm._jit.UNCOUNTED: it allocates nothing): a call
# counted each array of the stream and the mode state in and out, most of its time
@nb.njit(cache=True, error_model="numpy", **UNCOUNTED)
def watchdog_inline(stream, now, deadbands, state):  # type: ignore[no-untyped-def]
    """The command in force at receiver time now into state.command: 1 fresh and
    accepted, 0 none (zeros: stale, waiting for neutral, or none yet), -1 rejected.
    Freshness counts from the last accepted sample (a stream of rejected samples times
    out like silence), as control.watchdog.CommandWatchdog fed with accepted commands."""
    counts = state.counts
    nxt = counts[COUNT_NEXT_SAMPLE]
    times = stream.time_s
    timeout = stream.timeout_s
    while nxt < times.shape[0] and times[nxt] <= now + 1e-12:
        sample = stream.samples[nxt]
        if _acceptable(sample):
            if state.accepted_at[0] == state.accepted_at[0] and times[nxt] - state.accepted_at[0] > timeout:
                _lose(counts)  # a gap longer than the timeout is a loss
            state.accepted_at[0] = times[nxt]
            if counts[COUNT_ARMED] == 0 and _neutral(sample, deadbands):
                counts[COUNT_ARMED] = 1
        nxt += 1
    counts[COUNT_NEXT_SAMPLE] = nxt
    width = stream.samples.shape[1]
    for i in range(width):
        state.command[i] = 0.0
    accepted_at = state.accepted_at[0]
    old = not (now - accepted_at <= timeout)  # also when nothing was accepted yet (NaN)
    if nxt == 0 or now - times[nxt - 1] > timeout:
        if now <= times[times.shape[0] - 1]:  # while the stream runs (its end is no loss)
            if old:
                _lose(counts)
            counts[COUNT_STALE] += 1
        return 0
    if not _acceptable(stream.samples[nxt - 1]):
        if old:
            _lose(counts)
        counts[COUNT_REJECTED] += 1
        return -1
    if counts[COUNT_ARMED] == 0:
        counts[COUNT_STALE] += 1
        return 0
    for i in range(width):
        state.command[i] = stream.samples[nxt - 1, i]
    return 1


@nb.njit(inline="always", cache=True)
def _deadband(value, band):  # type: ignore[no-untyped-def]
    magnitude = max(abs(value) - band, 0.0) / (1.0 - band)
    return math.copysign(magnitude, value) if magnitude > 0.0 else 0.0


@nb.njit(inline="always", cache=True)
def cartesian_xdot_inline(params, deflection, alpha, beta, xdot, scratch):  # type: ignore[no-untyped-def]
    """control.modes.CartesianMode.step for an accepted deflection (6,) at the task
    angles alpha, beta [rad]: the task velocity (5,) in O into xdot. scratch: (>= 6,)."""
    lin = scratch[0:3]
    ang = scratch[3:6]
    for i in range(3):
        lin[i] = _deadband(deflection[i], params.deadbands[i]) * params.max_linear_speed
        ang[i] = _deadband(deflection[3 + i], params.deadbands[3 + i]) * params.max_angular_speed
    if params.frame == NOZZLE_FRAME:  # R_O_nozzle = Rx(alpha) Ry(beta)
        ca, sa, cb, sb = math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta)
        for v in (lin, ang):
            x, y, z = v[0], v[1], v[2]
            v[0] = cb * x + sb * z
            v[1] = sa * sb * x + ca * y - sa * cb * z
            v[2] = -ca * sb * x + sa * y + ca * cb * z
    scale = 1.0
    tcp = math.sqrt(lin[0] ** 2 + lin[1] ** 2 + lin[2] ** 2)
    if tcp > params.max_tcp_speed:
        scale = params.max_tcp_speed / tcp
    cos_b = math.cos(beta)
    if abs(cos_b) < params.singular_cos_beta:
        scale *= max(params.singular_speed_floor, abs(cos_b) / params.singular_cos_beta)
        cos_b = math.copysign(params.singular_cos_beta, cos_b)
    for i in range(3):
        lin[i] *= scale
        ang[i] *= scale
    ca, sa = math.cos(alpha), math.sin(alpha)
    roll = (ang[2] * ca - ang[1] * sa) / cos_b
    xdot[0], xdot[1], xdot[2] = lin[0], lin[1], lin[2]
    xdot[3] = ang[0] - math.sin(beta) * roll
    xdot[4] = ang[1] * ca + ang[2] * sa


@nb.njit(inline="always", cache=True)
def cartesian_reference_inline(params, stream, now, dt, state):  # type: ignore[no-untyped-def]
    """This tick's reference of the Cartesian mode into state.table_x / table_dxds."""
    wanted = state.scratch[6:11]
    for r in range(5):
        wanted[r] = 0.0
    if watchdog_inline(stream, now, params.deadbands, state) == 1:
        cartesian_xdot_inline(
            params, state.command, state.pose_meas[3], state.pose_meas[4], wanted, state.scratch
        )
    for r in range(5):
        limit = (params.max_acceleration if r < 3 else params.max_angular_acceleration) * dt
        state.xdot[r] += min(max(wanted[r] - state.xdot[r], -limit), limit)
        state.table_x[0, r] = state.x_cmd[r]
        state.table_x[1, r] = state.x_cmd[r] + dt * state.xdot[r]
        state.table_dxds[0, r] = state.xdot[r]
        state.table_dxds[1, r] = state.xdot[r]


@nb.njit(inline="always", cache=True)
def advance_cartesian_inline(state, advance, dt):  # type: ignore[no-untyped-def]
    """Take `advance` [s] of the commanded motion of this period dt [s]: the arm followed
    that much. The commanded velocity falls to what the arm achieved, so that the rate
    limit ramps from the arm's real speed (a released stick stops it within its ramp)."""
    fraction = min(max(advance / dt, 0.0), 1.0)
    for r in range(5):
        state.x_cmd[r] += advance * state.xdot[r]
        state.xdot[r] *= fraction


@nb.njit(inline="always", cache=True)
def wall_pose_inline(params, station, angle, pose, scratch):  # type: ignore[no-untyped-def]
    """The nozzle pose (5,) at the stand-off from the measured wall at (station, angle),
    the jet against the inward normal; False where the wall is not known. scratch: (>= 6,)."""
    point = scratch[0:3]
    normal = scratch[3:6]
    if not surface_inline(params.radii, params.grid, station, angle, point, normal):
        return False
    for i in range(3):
        pose[i] = point[i] + params.stand_off_m * normal[i]
    jet_x, jet_y, jet_z = -normal[0], -normal[1], -normal[2]
    pose[4] = math.asin(min(1.0, max(-1.0, jet_x)))
    pose[3] = math.atan2(-jet_y, jet_z)
    return True


@nb.njit(inline="always", cache=True)
def automatic_reference_inline(params, stream, now, dt, deadbands, state):  # type: ignore[no-untyped-def]
    """This tick's reference of the automatic mode into state.table_x / table_dxds."""
    wanted0 = 0.0
    wanted1 = 0.0
    if watchdog_inline(stream, now, deadbands, state) == 1:
        for axis in range(2):
            value = state.command[axis]
            live = max(abs(value) - params.deadband, 0.0) / (1.0 - params.deadband)
            speed = math.copysign(live, value) * params.max_speed_m_s if live > 0.0 else 0.0
            if axis == 0:
                wanted0 = speed
            else:
                wanted1 = speed
    limit = params.max_acceleration_m_s2 * dt
    velocity = state.wall_velocity
    velocity[0] += min(max(wanted0 - velocity[0], -limit), limit)
    velocity[1] += min(max(wanted1 - velocity[1], -limit), limit)
    current = state.table_x[0]
    for r in range(5):
        current[r] = state.x_cmd[r]
    nxt = state.table_x[1]
    state.wall_next[0] = state.wall[0]
    state.wall_next[1] = state.wall[1]
    moved = False
    if velocity[0] != 0.0 or velocity[1] != 0.0:
        radius = math.hypot(current[1] - params.grid[6], current[2] - params.grid[7])
        radius += params.stand_off_m
        station = state.wall[0] + velocity[0] * dt
        angle = state.wall[1] + velocity[1] * dt / max(radius, 1e-6)
        if wall_pose_inline(params, station, angle, nxt, state.scratch):
            state.wall_next[0] = station
            state.wall_next[1] = angle
            moved = True
        else:  # the edge of the scanned area: hold there
            state.counts[COUNT_HELD] += 1
            velocity[0] = 0.0
            velocity[1] = 0.0
    for r in range(5):
        if not moved:
            nxt[r] = current[r]
        slope = (nxt[r] - current[r]) / dt
        state.table_dxds[0, r] = slope
        state.table_dxds[1, r] = slope


@nb.njit(inline="always", cache=True)
def advance_automatic_inline(params, state, advance, dt):  # type: ignore[no-untyped-def]
    """Take the fraction advance / dt of this tick's step over the wall."""
    fraction = advance / dt
    if fraction < 1.0:  # the wall point's velocity falls to what the arm achieved
        state.wall_velocity[0] *= max(fraction, 0.0)
        state.wall_velocity[1] *= max(fraction, 0.0)
    if fraction <= 0.0 or (state.wall_next[0] == state.wall[0] and state.wall_next[1] == state.wall[1]):
        return
    if fraction >= 1.0:
        state.wall[0], state.wall[1] = state.wall_next[0], state.wall_next[1]
        for r in range(5):
            state.x_cmd[r] = state.table_x[1, r]
        return
    # part of the step: the pose moves that fraction of the way to the next one, as a
    # path between them would (where the measured normal turns fast, e.g. at the scan's
    # edge, the arm then crosses the turn at the speed it can follow)
    state.wall[0] += fraction * (state.wall_next[0] - state.wall[0])
    state.wall[1] += fraction * (state.wall_next[1] - state.wall[1])
    for r in range(5):
        state.x_cmd[r] += fraction * (state.table_x[1, r] - state.table_x[0, r])


@nb.njit(inline="always", cache=True)
def manual_reference_inline(params, stream, now, dt, state):  # type: ignore[no-untyped-def]
    """This tick's joint velocities of the manual mode into state.joint_rate: each lever
    past its deadband, scaled to the joint's manual speed, rate limited (a released or a
    lost lever ramps the joint to rest)."""
    fresh = watchdog_inline(stream, now, params.deadbands, state) == 1
    for i in range(state.joint_rate.shape[0]):
        wanted = _deadband(state.command[i], params.deadbands[i]) * params.speeds[i] if fresh else 0.0
        limit = params.accelerations[i] * dt
        state.joint_rate[i] += min(max(wanted - state.joint_rate[i], -limit), limit)


@nb.njit(inline="always", cache=True)
def advance_manual_inline(state, achieved, speed_scale):  # type: ignore[no-untyped-def]
    """The commanded joint velocity falls to what the controller step allowed (achieved
    (n,), with the control unit's scale), so that the ramp starts from the real speed."""
    for i in range(state.joint_rate.shape[0]):
        if speed_scale > 0.0:
            allowed = achieved[i] / speed_scale
            if abs(allowed) < abs(state.joint_rate[i]):
                state.joint_rate[i] = allowed
        else:
            state.joint_rate[i] = 0.0


class LiveInput(NamedTuple):
    """The live mode of a run and everything it reads: mode PROGRAMMED (a path table, the
    rest unused), CARTESIAN, AUTOMATIC or MANUAL (the stream holds one lever per joint)."""

    mode: int
    stream: InputStream
    cartesian: CartesianParams
    automatic: AutomaticParams
    state: ModeState
    manual: ManualParams


def cartesian_params(
    *,
    max_linear_speed: float = 0.3,
    max_angular_speed: float = 0.3,
    max_tcp_speed: float = 0.4,
    deadbands: FloatArray | None = None,
    singular_cos_beta: float = 0.1,
    singular_speed_floor: float = 0.2,
    frame: int = VEHICLE_FRAME,
    max_acceleration: float = 0.6,
    max_angular_acceleration: float = 1.0,
) -> CartesianParams:
    """CartesianParams with the defaults of control.modes.CartesianConfig."""
    bands = np.full(6, 0.05) if deadbands is None else np.array(deadbands, dtype=np.float64)
    return CartesianParams(
        float(max_linear_speed), float(max_angular_speed), float(max_tcp_speed), bands,
        float(singular_cos_beta), float(singular_speed_floor), int(frame), float(max_acceleration),
        float(max_angular_acceleration),
    )  # fmt: skip


def no_wall() -> AutomaticParams:
    """Automatic parameters without a wall model (a run in another mode)."""
    return AutomaticParams(np.full((1, 1), np.nan), np.array([0.0, 1.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0]),
                           1.5, 0.3, 0.05, 0.6)  # fmt: skip


def manual_params(speeds: FloatArray, accelerations: FloatArray, *, deadband: float = 0.05) -> ManualParams:
    """ManualParams for the joints' full-lever speeds (n,) and rate limits (n,)."""
    speeds = np.array(speeds, dtype=np.float64)
    return ManualParams(
        np.full(speeds.shape[0], float(deadband)), speeds, np.array(accelerations, dtype=np.float64)
    )


def no_levers(n_joints: int = 8) -> ManualParams:
    """Manual parameters of a run in another mode (every lever at rest)."""
    return ManualParams(np.full(n_joints, 0.05), np.zeros(n_joints), np.ones(n_joints))


def programmed_input(x0: FloatArray, n_joints: int = 8) -> LiveInput:
    """The LiveInput of a programmed path (no operator stream)."""
    stream = InputStream(np.zeros(1), np.zeros((1, 6)), 0.1, 0.0)
    state = mode_state(x0, n_joints=n_joints)
    return LiveInput(PROGRAMMED, stream, cartesian_params(), no_wall(), state, no_levers(n_joints))


def automatic_params(model: object, *, stand_off_m: float, max_speed_m_s: float, deadband: float,
                     max_acceleration_m_s2: float = 0.6) -> AutomaticParams:  # fmt: skip
    """AutomaticParams on a tunnel.wall_model.WallModel."""
    radii = np.array(model.radius_m, dtype=np.float64)  # type: ignore[attr-defined]  # writable: one type
    grid = np.array(model.packed_grid, dtype=np.float64)  # type: ignore[attr-defined]
    return AutomaticParams(radii, grid, float(stand_off_m), float(max_speed_m_s), float(deadband),
                           float(max_acceleration_m_s2))  # fmt: skip


@nb.njit(cache=True)
def cartesian_xdot(params, deflection, alpha, beta, xdot):  # type: ignore[no-untyped-def]
    """Entry point of cartesian_xdot_inline from Python (tests against control.modes)."""
    cartesian_xdot_inline(params, deflection, alpha, beta, xdot, np.empty(6))


@nb.njit(cache=True)
def watchdog(stream, now, deadbands, state):  # type: ignore[no-untyped-def]
    """Entry point of watchdog_inline from Python (tests against control.watchdog)."""
    return watchdog_inline(stream, now, deadbands, state)


@nb.njit(cache=True)
def wall_pose(params, station, angle, pose):  # type: ignore[no-untyped-def]
    """Entry point of wall_pose_inline from Python."""
    return wall_pose_inline(params, station, angle, pose, np.empty(6))


@nb.njit(cache=True)
def cartesian_tick(params, stream, now, dt, state, advance):  # type: ignore[no-untyped-def]
    """One tick of the Cartesian mode from Python, the arm following `advance` [s] of it
    (dt: all of it): the reference of the tick is left in state.table_x."""
    cartesian_reference_inline(params, stream, now, dt, state)
    advance_cartesian_inline(state, advance, dt)


@nb.njit(cache=True)
def automatic_tick(params, stream, now, dt, deadbands, state, advance):  # type: ignore[no-untyped-def]
    """One tick of the automatic mode from Python (see cartesian_tick)."""
    automatic_reference_inline(params, stream, now, dt, deadbands, state)
    advance_automatic_inline(params, state, advance, dt)
