"""Operator modes: what a deflection of the operator's input device asks the arm to do.

- `ManualMode`: one lever per actuator, as on the original control unit (paper 1 and 5):
  joint inputs (n,) in [-1, 1] -> valve commands (n,) in [-1, 1].
- `CartesianMode`: the space mouse (paper 5): a twist [vx, vy, vz, wx, wy, wz] in [-1, 1]
  -> the task velocity xdot = [xdot, ydot, zdot, alpha_dot, beta_dot] of paper eq. (2) in
  [m/s] and [rad/s], in the vehicle frame O.

Both are stateless maps: the output depends on this tick's command only, so no setpoint
is ever carried over from one tick, one mode or one input device to the next. A rejected
command (see `CommandStatus`) gives zero output: hold.

Task angles: R = Rx(alpha) Ry(beta), the jet d = R e_z = (sin b, -sin a cos b, cos a cos b).
An angular velocity omega (in O) is omega = alpha_dot e_x + beta_dot Rx(alpha) e_y +
gamma_dot d with gamma the roll about the jet, which the 5-DOF task leaves free. Solving:

    beta_dot  = omega_y cos a + omega_z sin a
    gamma_dot = (omega_z cos a - omega_y sin a) / cos b            (dropped)
    alpha_dot = omega_x - sin b * gamma_dot

The determinant of the basis [e_x, Rx(a) e_y, d] is cos b: at beta = +-90 deg (jet along
the tunnel axis) alpha and the roll coincide. Within |cos b| < singular_cos_beta the result
says near_singular, cos b is held at the band edge (the rates stay bounded) and the whole
command is slowed, down to singular_speed_floor at cos b = 0 (slow down, never jump).
The TCP speed cap scales the whole twist too, so the direction of the motion is kept.
Near the singularity the nozzle frame's x and y axes follow alpha, which is then
ill-defined: prefer the vehicle frame there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Any

import numpy as np

from sprayarm.control._commands import (
    CommandStatus,
    FloatArray,
    apply_deadband,
    check_command,
    check_deadband,
    check_positive,
    check_real,
)
from sprayarm.errors import InputError

TWIST_AXES = ("vx", "vy", "vz", "wx", "wy", "wz")


def _readonly(values: Any) -> FloatArray:
    array = np.array(values, dtype=np.float64)
    array.setflags(write=False)
    return array


# -- manual: each actuator on its own ----------------------------------------------------


@dataclass(frozen=True)
class ManualConfig:
    """n_joints: number of actuators (8 for the sc30). deadband: in [0, 1), for every
    lever. joint_scale: per-joint gain in (0, 1] from lever to valve opening, shape (n,);
    None for all 1."""

    n_joints: int
    deadband: float = 0.05
    joint_scale: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if isinstance(self.n_joints, bool) or not isinstance(self.n_joints, int) or self.n_joints < 1:
            raise InputError(f"n_joints: {self.n_joints!r} is not valid; expected a positive integer")
        check_deadband("deadband", self.deadband)
        if self.joint_scale is not None:
            scales = tuple(check_real(f"joint_scale[{i}]", s) for i, s in enumerate(self.joint_scale))
            if len(scales) != self.n_joints:
                raise InputError(
                    f"joint_scale: {len(scales)} values are not valid;"
                    f" expected {self.n_joints} (one per joint)"
                )
            for i, scale in enumerate(scales):
                if not 0.0 < scale <= 1.0:
                    raise InputError(f"joint_scale[{i}]: {scale!r} is not valid; expected a value in (0, 1]")
            object.__setattr__(self, "joint_scale", scales)

    @property
    def scales(self) -> FloatArray:
        """Per-joint gains, shape (n,)."""
        return _readonly(self.joint_scale if self.joint_scale is not None else np.ones(self.n_joints))


@dataclass(frozen=True)
class ManualResult:
    """One manual step."""

    valve_commands: FloatArray  # (n,) normalised valve openings in [-1, 1]; zero when rejected
    status: CommandStatus
    reason: str

    @property
    def rejected(self) -> bool:
        """True when the command was rejected and the valves hold (zero)."""
        return self.status is not CommandStatus.ACCEPTED


class ManualMode:
    """Lever inputs -> valve commands, one actuator per lever (the original control unit)."""

    def __init__(self, config: ManualConfig) -> None:
        self.config = config
        self._scales = config.scales  # (n,)

    def step(self, levers: Any) -> ManualResult:
        """levers: operator inputs in [-1, 1], shape (n,). Returns valve commands (n,)."""
        checked = check_command("levers", levers, self.config.n_joints)
        if checked.values is None:
            return ManualResult(_readonly(np.zeros(self.config.n_joints)), checked.status, checked.reason)
        valves = apply_deadband(checked.values, self.config.deadband) * self._scales
        return ManualResult(_readonly(valves), CommandStatus.ACCEPTED, "ok")


# -- Cartesian: the space mouse ----------------------------------------------------------


class Frame(Enum):
    """The frame a space-mouse twist is given in."""

    VEHICLE = "vehicle"  # frame O of the vehicle (paper 2)
    NOZZLE = "nozzle"  # axes R(alpha, beta) at the TCP: z along the jet (no roll)


@dataclass(frozen=True)
class CartesianConfig:
    """max_linear_speed [m/s] and max_angular_speed [rad/s] at full deflection of one
    axis; max_tcp_speed [m/s] caps |v| of the TCP; deadband in [0, 1) for all six axes or
    a tuple of six (vx, vy, vz, wx, wy, wz); within |cos beta| < singular_cos_beta
    (in (0, 1)) the command is slowed to at least singular_speed_floor (in (0, 1])."""

    max_linear_speed: float = 0.3
    max_angular_speed: float = 0.3
    max_tcp_speed: float = 0.4
    deadband: float | tuple[float, ...] = 0.05
    singular_cos_beta: float = 0.1  # about 84.3 deg
    singular_speed_floor: float = 0.2

    def __post_init__(self) -> None:
        check_positive("max_linear_speed", self.max_linear_speed, "m/s")
        check_positive("max_angular_speed", self.max_angular_speed, "rad/s")
        check_positive("max_tcp_speed", self.max_tcp_speed, "m/s")
        if isinstance(self.deadband, (tuple, list)):
            if len(self.deadband) != len(TWIST_AXES):
                raise InputError(
                    f"deadband: {self.deadband!r} is not valid; expected one value or six {TWIST_AXES}"
                )
            pairs = zip(TWIST_AXES, self.deadband, strict=True)
            bands = tuple(check_deadband(f"deadband[{axis}]", d) for axis, d in pairs)
            object.__setattr__(self, "deadband", bands)
        else:
            check_deadband("deadband", self.deadband)
        cos_min = check_real("singular_cos_beta", self.singular_cos_beta)
        if not 0.0 < cos_min < 1.0:
            raise InputError(f"singular_cos_beta: {cos_min!r} is not valid; expected a value in (0, 1)")
        floor = check_real("singular_speed_floor", self.singular_speed_floor)
        if not 0.0 < floor <= 1.0:
            raise InputError(f"singular_speed_floor: {floor!r} is not valid; expected a value in (0, 1]")

    @property
    def deadbands(self) -> FloatArray:
        """Deadband of each axis (vx, vy, vz, wx, wy, wz), shape (6,)."""
        return _readonly(np.broadcast_to(np.asarray(self.deadband, dtype=np.float64), (6,)))


@dataclass(frozen=True)
class CartesianResult:
    """One Cartesian step."""

    xdot: FloatArray  # (5,) [xdot, ydot, zdot, alpha_dot, beta_dot] [m/s, rad/s] in O; zero when rejected
    status: CommandStatus
    reason: str
    twist: FloatArray  # (6,) [v; omega] in O [m/s, rad/s] after deadband, scaling and cap
    roll_rate: float  # [rad/s] gamma_dot about the jet, dropped from the task
    speed_scale: float  # in (0, 1]: applied by the TCP cap and the singularity slow-down
    near_singular: bool  # |cos beta| < singular_cos_beta: rates limited, command slowed

    @property
    def rejected(self) -> bool:
        """True when the command was rejected and the arm holds (xdot = 0)."""
        return self.status is not CommandStatus.ACCEPTED


def rotation_task(alpha: float, beta: float) -> FloatArray:
    """R = Rx(alpha) Ry(beta) (paper eq. 2), shape (3, 3); its third column is the jet."""
    ca, sa, cb, sb = math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
    ry = np.array([[cb, 0.0, sb], [0.0, 1.0, 0.0], [-sb, 0.0, cb]])
    return np.asarray(rx @ ry, dtype=np.float64)


class CartesianMode:
    """Space-mouse twist -> task velocity xdot (5,) in frame O."""

    def __init__(self, config: CartesianConfig | None = None) -> None:
        self.config = config if config is not None else CartesianConfig()
        self._deadbands = self.config.deadbands  # (6,)

    def _hold(self, status: CommandStatus, reason: str) -> CartesianResult:
        return CartesianResult(
            _readonly(np.zeros(5)), status, reason, _readonly(np.zeros(6)), 0.0, 0.0, False
        )

    def step(self, deflection: Any, pose: Any, *, frame: Frame = Frame.VEHICLE) -> CartesianResult:
        """deflection: [vx, vy, vz, wx, wy, wz] in [-1, 1], shape (6,), in `frame`.
        pose: the measured task pose x = [x, y, z, alpha, beta] [m, rad], shape (5,).
        Returns xdot (5,) in O. Raises InputError only for a `frame` that is not a Frame."""
        if not isinstance(frame, Frame):
            raise InputError(f"frame: {frame!r} is not valid; expected one of {[f.name for f in Frame]}")
        checked = check_command("deflection", deflection, 6)
        if checked.values is None:
            return self._hold(checked.status, checked.reason)
        pose_checked = np.asarray(pose, dtype=np.float64) if _is_real(pose) else None
        if pose_checked is None or pose_checked.shape != (5,) or not np.isfinite(pose_checked).all():
            return self._hold(CommandStatus.BAD_POSE, f"pose: {pose!r} rejected; expected 5 finite values")
        cfg = self.config
        scaled = apply_deadband(checked.values, self._deadbands)
        linear = scaled[:3] * cfg.max_linear_speed  # (3,)
        angular = scaled[3:] * cfg.max_angular_speed  # (3,)
        alpha, beta = float(pose_checked[3]), float(pose_checked[4])
        if frame is Frame.NOZZLE:
            rotation = rotation_task(alpha, beta)  # R_O_nozzle
            linear, angular = rotation @ linear, rotation @ angular
        speed_scale = 1.0
        tcp_speed = float(np.linalg.norm(linear))
        if tcp_speed > cfg.max_tcp_speed:
            speed_scale = cfg.max_tcp_speed / tcp_speed
        cos_b = math.cos(beta)
        near_singular = abs(cos_b) < cfg.singular_cos_beta
        if near_singular:
            speed_scale *= max(cfg.singular_speed_floor, abs(cos_b) / cfg.singular_cos_beta)
            cos_b = math.copysign(cfg.singular_cos_beta, cos_b)
        linear, angular = linear * speed_scale, angular * speed_scale
        ca, sa = math.cos(alpha), math.sin(alpha)
        beta_dot = angular[1] * ca + angular[2] * sa
        roll_rate = (angular[2] * ca - angular[1] * sa) / cos_b
        alpha_dot = angular[0] - math.sin(beta) * roll_rate
        xdot = np.array([*linear, alpha_dot, beta_dot])
        reason = "near singular (beta near +-90 deg): rates limited, slowed" if near_singular else "ok"
        return CartesianResult(
            _readonly(xdot),
            CommandStatus.ACCEPTED,
            reason,
            _readonly(np.concatenate([linear, angular])),
            float(roll_rate),
            speed_scale,
            near_singular,
        )


def _is_real(value: Any) -> bool:
    try:
        return np.asarray(value).dtype.kind in "iuf"
    except (TypeError, ValueError, OverflowError):
        return False
