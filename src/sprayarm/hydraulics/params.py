"""Hydraulic parameters of a robot, read from the `hydraulics:` section of its parameter file.

The file speaks the units of datasheets (L/min, bar, mm, cm^3/rad, deg, encoder counts),
with the unit in every key; `HydraulicParams` holds SI values ([m], [m^2], [m^3/s], [Pa],
[rad], [s]) as read-only arrays (n,) in the order of the kinematic joints. Every value is
checked when loaded; a problem raises DescriptionError naming the file, the element and
the value. See descriptions/sc30/README.md (section Hydraulics) for the meaning and the
source of every number of the reference robot.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm._memo import Memo
from sprayarm.errors import DescriptionError
from sprayarm.hydraulics._actuators import BAR, LPM, MIN_PIVOT_ANGLE_DEG, Columns, parse_actuator, positive
from sprayarm.hydraulics.geometry import LEVER, ROTARY, TELESCOPE
from sprayarm.robot.description import check_keys, read_parameter_file
from sprayarm.robot.model import Robot

FloatArray = NDArray[np.float64]

__all__ = [
    "LEVER",
    "MIN_PIVOT_ANGLE_DEG",
    "ROTARY",
    "TELESCOPE",
    "HydraulicParams",
    "Pump",
    "load_hydraulics",
    "parse_hydraulics",
]


@dataclass(frozen=True)
class Pump:
    """The one pump of the boom circuit (load sensing, pressure compensated)."""

    max_flow_m3s: float  # flow limit [m^3/s]
    pressure_pa: float  # maximum working pressure [Pa]; the plant's kinematics do not use it


@dataclass(frozen=True, eq=False)
class HydraulicParams:
    """One actuator per kinematic joint and one pump, SI units, arrays (n,) in joint order.

    Entries that do not apply to a joint's actuator are NaN (e.g. the bore of a rotary
    actuator). Extending a cylinder moves its joint in the direction of the sign of dL/dq
    (positive for every actuator of the sc30).
    """

    source: Path  # the parameter file
    joint_names: tuple[str, ...]
    pump: Pump
    geometry: NDArray[np.int64]  # ROTARY, LEVER or TELESCOPE
    prismatic: NDArray[np.bool_]  # the joint is prismatic (its values in [m], else [rad])
    lower: FloatArray  # joint position limits (hard stops) [rad] or [m]
    upper: FloatArray
    piston_area_m2: FloatArray  # cylinders: bore area, used when extending [m^2]
    annulus_area_m2: FloatArray  # cylinders: bore minus rod area, used when retracting [m^2]
    stroke_m: FloatArray  # cylinders [m]
    base_pivot_m: FloatArray  # lever: r_a, joint axis to the cylinder's base pivot [m]
    rod_pivot_m: FloatArray  # lever: r_b, joint axis to the cylinder's rod-eye pivot [m]
    angle_offset_rad: FloatArray  # lever: phi0, angle between the pivot rays is q + phi0
    length_at_zero_m: FloatArray  # telescope: L0, pin-to-pin length at q = 0 [m]
    rotary_displacement_m3_per_rad: FloatArray  # rotary: at the joint, gear included
    rated_flow_m3s: FloatArray  # valve flow at full spool opening [m^3/s]
    deadband: FloatArray  # valve command below which the spool stays closed, fraction
    saturation: FloatArray  # valve command at which the spool is fully open, fraction
    spool_time_constant_s: FloatArray  # first-order spool lag [s]
    encoder_step: FloatArray  # encoder resolution [rad] or [m]
    encoder_noise_sigma: FloatArray  # encoder noise, one sigma [rad] or [m]

    def __post_init__(self) -> None:
        for item in fields(self):
            value = getattr(self, item.name)
            if isinstance(value, np.ndarray):
                value.setflags(write=False)

    @property
    def n_joints(self) -> int:
        """Number of kinematic joints n (8 for the sc30)."""
        return len(self.joint_names)

    @property
    def cylinder(self) -> NDArray[np.bool_]:
        """True for joints driven by a cylinder (lever or telescope), shape (n,)."""
        return np.asarray(self.geometry != ROTARY)


#: The hydraulics of the robots of this process (kept while their files are unchanged).
_HYDRAULICS: Memo[HydraulicParams] = Memo()


def load_hydraulics(robot: Robot) -> HydraulicParams:
    """The hydraulic parameters of `robot`, from the `hydraulics:` section of its file.

    Raises DescriptionError naming the file, the element and the value of any problem
    (also when the robot has no parameter file or the file has no `hydraulics:` section).
    """
    if robot.parameter_path is None:
        raise DescriptionError(
            robot.urdf_path, "hydraulics", "a bare URDF has no hydraulic parameters; load a parameter file"
        )
    file = robot.parameter_path
    return _HYDRAULICS.get((robot, os.getcwd()), lambda: _read_hydraulics(file, robot))


def _read_hydraulics(file: Path, robot: Robot) -> HydraulicParams:
    node = read_parameter_file(file).raw_hydraulics
    if node is None:
        raise DescriptionError(file, "hydraulics", "the section is missing (needed by the hydraulic plant)")
    return parse_hydraulics(file, node, robot)


def parse_hydraulics(file: Path, node: Any, robot: Robot) -> HydraulicParams:
    """The `hydraulics:` section `node`, resolved against the robot's kinematic joints."""
    check_keys(file, "hydraulics", node, {"pump", "actuators"}, set())
    pump_node = node["pump"]
    check_keys(file, "hydraulics.pump", pump_node, {"max_flow_lpm", "pressure_bar"}, set())
    pump = Pump(
        max_flow_m3s=positive(file, "hydraulics.pump.max_flow_lpm", pump_node["max_flow_lpm"], high=1e4)
        * LPM,
        pressure_pa=positive(file, "hydraulics.pump.pressure_bar", pump_node["pressure_bar"], high=1e3) * BAR,
    )
    names = robot.joint_names
    actuators = node["actuators"]
    if not isinstance(actuators, Mapping):
        raise DescriptionError(
            file, "hydraulics.actuators", f"expected joint: actuator pairs, got {actuators!r}"
        )
    unknown = [str(j) for j in actuators if j not in names]
    if unknown:
        raise DescriptionError(
            file,
            "hydraulics.actuators",
            f"joint(s) {unknown} are not kinematic joints (joint 9 is not modelled); valid: {list(names)}",
        )
    missing = [j for j in names if j not in actuators]
    if missing:
        raise DescriptionError(file, "hydraulics.actuators", f"no actuator for joint(s) {missing}")
    columns = Columns(len(names))
    geometry = np.zeros(len(names), dtype=np.int64)
    for index, name in enumerate(names):
        geometry[index] = parse_actuator(
            file, f"hydraulics.actuators.{name}", actuators[name], robot, index, columns
        )
    return HydraulicParams(
        source=file,
        joint_names=names,
        pump=pump,
        geometry=geometry,
        prismatic=np.array(robot.prismatic),
        lower=np.array(robot.lower),
        upper=np.array(robot.upper),
        piston_area_m2=columns.get("piston_area_m2"),
        annulus_area_m2=columns.get("annulus_area_m2"),
        stroke_m=columns.get("stroke_m"),
        base_pivot_m=columns.get("base_pivot_m"),
        rod_pivot_m=columns.get("rod_pivot_m"),
        angle_offset_rad=columns.get("angle_offset_rad"),
        length_at_zero_m=columns.get("length_at_zero_m"),
        rotary_displacement_m3_per_rad=columns.get("rotary_displacement_m3_per_rad"),
        rated_flow_m3s=columns.get("rated_flow_m3s"),
        deadband=columns.get("deadband"),
        saturation=columns.get("saturation"),
        spool_time_constant_s=columns.get("spool_time_constant_s"),
        encoder_step=columns.get("encoder_step"),
        encoder_noise_sigma=columns.get("encoder_noise_sigma"),
    )
