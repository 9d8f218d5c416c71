"""The controller step's parameters (control.kernels.ControllerParams) from a robot, its
hydraulics and the run's settings: one builder for the batch runs and the live
controller."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sprayarm.control.kernels import CONSTRAINED, LIMITS, NULLSPACE, ControllerParams
from sprayarm.errors import InputError
from sprayarm.hydraulics import HydraulicParams, pack_hydraulics
from sprayarm.resolve import ConstrainedSolver, NullSpaceResolver
from sprayarm.resolve.limits import LimitsSettings, limits_packed
from sprayarm.robot import Robot

FloatArray = NDArray[np.float64]
#: The methods of the controller step by name (scenarios, host parameters, compare).
METHOD_CODES = {"nullspace": NULLSPACE, "constrained": CONSTRAINED, "limits": LIMITS}

#: The resolved velocity may use this share of each joint's cap and of the pump (the
#: rest is for the servos' feedback).
CAP_MARGIN = 0.9
#: Setpoints stay this far inside the joint limits [rad] (revolute) and [m] (prismatic).
LIMIT_MARGIN_RAD = 0.01
LIMIT_MARGIN_M = 0.005
#: Near a limit the setpoint brakes as from its full speed to rest within this time [s].
BRAKING_TIME_S = 0.2


def setpoint_limits(robot: Robot, cap_margin: float = CAP_MARGIN) -> dict[str, FloatArray]:
    """The setpoints' limits (the joint limits less LIMIT_MARGIN_*) and their braking
    deceleration (the capped speed to rest in BRAKING_TIME_S), as ControllerParams keys."""
    margin = np.where(robot.prismatic, LIMIT_MARGIN_M, LIMIT_MARGIN_RAD)
    braking = robot.velocity_limits * cap_margin / BRAKING_TIME_S
    return {
        "lower": np.ascontiguousarray(robot.lower + margin, dtype=np.float64),
        "upper": np.ascontiguousarray(robot.upper - margin, dtype=np.float64),
        "braking": np.ascontiguousarray(braking, dtype=np.float64),
    }


def controller_params(
    robot: Robot,
    hydraulics: HydraulicParams,
    *,
    method: str,
    resolver: NullSpaceResolver,
    hold_value: float,
    servo_gain: float,
    dt: float,
    limits: LimitsSettings | None = None,
) -> ControllerParams:
    """The parameters of the controller step: method "nullspace" (paper 3.2),
    "constrained" (paper 3.1, the held joint at hold_value [m]) or "limits" (one QP per
    tick within the joint and pump limits, resolve.limits, with the settings `limits`,
    None for the defaults), the resolver's settings, servo gain K [1/s], the control
    period dt [s]."""
    if method not in METHOD_CODES:
        valid = ", ".join(repr(name) for name in METHOD_CODES)
        raise InputError(f"method: {method!r} is not valid; expected one of {valid}")
    return ControllerParams(
        method=METHOD_CODES[method],
        resolver=limits_packed(resolver.packed, limits) if method == "limits" else resolver.packed,
        newton=ConstrainedSolver(robot).packed,
        hold_value=float(hold_value),
        hydraulics=pack_hydraulics(hydraulics),
        joint_caps=np.ascontiguousarray(robot.velocity_limits * CAP_MARGIN),
        pump_limit=float(hydraulics.pump.max_flow_m3s * CAP_MARGIN),
        servo_gain=float(servo_gain),
        spool_lead=np.ascontiguousarray(hydraulics.spool_time_constant_s, dtype=np.float64),
        dt=float(dt),
        **setpoint_limits(robot, CAP_MARGIN),
    )
