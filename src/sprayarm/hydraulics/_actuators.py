"""Parsing and checking one actuator of the `hydraulics:` section (see params.py): the
units of the file edge converted to SI, every number range-checked, the cylinder
geometry checked against the joint range. Problems raise DescriptionError naming the
file, the element and the value."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import DescriptionError
from sprayarm.hydraulics.geometry import LEVER, ROTARY, TELESCOPE, lever_length, lever_length_rate
from sprayarm.robot.description import check_keys, number
from sprayarm.robot.model import Robot

FloatArray = NDArray[np.float64]

#: The angle between the two pivot rays of a lever cylinder must stay this far from 0 and
#: 180 deg over the joint range; at 0 or 180 deg the cylinder is at a dead point (dL/dq = 0)
#: and cannot move its joint.
MIN_PIVOT_ANGLE_DEG = 10.0

LPM = 1e-3 / 60.0  # 1 L/min in [m^3/s]
M3S_TO_LPM = 60_000.0  # 1 m^3/s in [L/min]: flows as reports and the bus give them
BAR = 1e5  # [Pa]
MM = 1e-3  # [m]
CM3 = 1e-6  # [m^3]

_VALVE_KEYS = {"rated_flow_lpm", "deadband", "saturation", "time_constant_s"}
_ENCODER_KEYS_REVOLUTE = {"counts_per_rev", "noise_sigma_counts"}
_ENCODER_KEYS_PRISMATIC = {"counts_per_m", "noise_sigma_counts"}


def positive(file: Path, element: str, value: Any, *, high: float) -> float:
    """A finite number in (0, high]."""
    result = number(file, element, value, low=0.0, high=high)
    if result <= 0.0:
        raise DescriptionError(file, element, f"{value!r} must be greater than 0")
    return result


class Columns:
    """Per-joint values collected while parsing; NaN where a value does not apply."""

    def __init__(self, n: int) -> None:
        self.values: dict[str, FloatArray] = {}
        self.n = n

    def set(self, name: str, index: int, value: float) -> None:
        self.values.setdefault(name, np.full(self.n, np.nan))[index] = value

    def get(self, name: str) -> FloatArray:
        return self.values.get(name, np.full(self.n, np.nan))


def parse_actuator(file: Path, element: str, node: Any, robot: Robot, index: int, columns: Columns) -> int:
    """Parse one joint's actuator into `columns`; returns its geometry code."""
    if not isinstance(node, Mapping) or "kind" not in node:
        raise DescriptionError(file, element, f"expected a mapping with a 'kind', got {node!r}")
    kind = node["kind"]
    prismatic = bool(robot.prismatic[index])
    joint_type = "prismatic" if prismatic else "revolute"
    if kind == "rotary":
        check_keys(file, element, node, {"kind", "displacement_cm3_per_rad", "valve", "encoder"}, set())
        if prismatic:
            raise DescriptionError(file, f"{element}.kind", "'rotary' cannot drive a prismatic joint")
        displacement = positive(
            file, f"{element}.displacement_cm3_per_rad", node["displacement_cm3_per_rad"], high=1e9
        )
        columns.set("rotary_displacement_m3_per_rad", index, displacement * CM3)
        code = ROTARY
    elif kind == "cylinder":
        shape = "telescope" if prismatic else "lever"
        other = "lever" if prismatic else "telescope"
        if other in node:
            raise DescriptionError(
                file,
                f"{element}.{other}",
                f"a {joint_type} joint's cylinder needs '{shape}:', not '{other}:'",
            )
        check_keys(
            file, element, node, {"kind", "bore_mm", "rod_mm", "stroke_mm", shape, "valve", "encoder"}, set()
        )
        code = _cylinder(file, element, node, robot, index, columns, shape)
    else:
        raise DescriptionError(file, f"{element}.kind", f"{kind!r}; valid: 'cylinder', 'rotary'")
    _valve(file, f"{element}.valve", node["valve"], index, columns)
    _encoder(file, f"{element}.encoder", node["encoder"], prismatic, index, columns)
    return code


def _cylinder(
    file: Path, element: str, node: Mapping[str, Any], robot: Robot, index: int, columns: Columns, shape: str
) -> int:
    bore = positive(file, f"{element}.bore_mm", node["bore_mm"], high=2000.0) * MM
    rod = positive(file, f"{element}.rod_mm", node["rod_mm"], high=2000.0) * MM
    if not rod < bore:
        raise DescriptionError(
            file, f"{element}.rod_mm", f"{node['rod_mm']!r} must be less than bore_mm {node['bore_mm']!r}"
        )
    stroke = positive(file, f"{element}.stroke_mm", node["stroke_mm"], high=1e5) * MM
    piston = math.pi / 4.0 * bore * bore
    columns.set("piston_area_m2", index, piston)
    columns.set("annulus_area_m2", index, piston - math.pi / 4.0 * rod * rod)
    columns.set("stroke_m", index, stroke)
    lower, upper = float(robot.lower[index]), float(robot.upper[index])
    if not (math.isfinite(lower) and math.isfinite(upper)):
        raise DescriptionError(
            file, element, f"a cylinder needs finite joint limits, the URDF gives [{lower}, {upper}]"
        )
    geo = f"{element}.{shape}"
    if shape == "telescope":
        check_keys(file, geo, node[shape], {"length_at_zero_m"}, set())
        length0 = positive(file, f"{geo}.length_at_zero_m", node[shape]["length_at_zero_m"], high=100.0)
        columns.set("length_at_zero_m", index, length0)
        shortest, longest = length0 + lower, length0 + upper
        code = TELESCOPE
    else:
        shortest, longest = _lever(file, geo, node[shape], lower, upper, index, columns)
        code = LEVER
    travel = longest - shortest
    if stroke < travel - 1e-9:
        raise DescriptionError(
            file,
            f"{element}.stroke_mm",
            f"{node['stroke_mm']!r} is shorter than the {travel / MM:.1f} mm the joint range "
            f"[{lower:.6g}, {upper:.6g}] needs",
        )
    if shortest < stroke:
        raise DescriptionError(
            file,
            geo,
            f"closed pin-to-pin length {shortest / MM:.1f} mm is shorter than the stroke "
            f"{node['stroke_mm']!r} mm: the rod cannot fit in the barrel",
        )
    return code


def _lever(
    file: Path, element: str, node: Any, lower: float, upper: float, index: int, columns: Columns
) -> tuple[float, float]:
    """Parse a lever geometry; returns the shortest and longest cylinder length [m]."""
    check_keys(file, element, node, {"base_pivot_m", "rod_pivot_m", "angle_offset_deg"}, set())
    base = positive(file, f"{element}.base_pivot_m", node["base_pivot_m"], high=100.0)
    rod = positive(file, f"{element}.rod_pivot_m", node["rod_pivot_m"], high=100.0)
    offset_deg = number(file, f"{element}.angle_offset_deg", node["angle_offset_deg"], low=-360.0, high=360.0)
    offset = math.radians(offset_deg)
    # the angle between the pivot rays, wrapped to (-180, 180] deg, over the joint range
    first = math.degrees(math.remainder(lower + offset, 2.0 * math.pi))
    last = first + math.degrees(upper - lower)
    low, high = MIN_PIVOT_ANGLE_DEG, 180.0 - MIN_PIVOT_ANGLE_DEG
    if not (low <= first and last <= high) and not (-high <= first and last <= -low):
        raise DescriptionError(
            file,
            f"{element}.angle_offset_deg",
            f"{offset_deg!r}: the angle between the pivot rays q + phi0 runs over "
            f"[{first:.1f}, {last:.1f}] deg in the joint range; it must stay within [{low:g}, {high:g}] "
            f"or [{-high:g}, {-low:g}] deg (near 0 or 180 deg the cylinder length L(q) is at a dead "
            "point, dL/dq = 0)",
        )
    columns.set("base_pivot_m", index, base)
    columns.set("rod_pivot_m", index, rod)
    columns.set("angle_offset_rad", index, offset)
    ends = lever_length(base, rod, offset, np.array([lower, upper]))
    rates = lever_length_rate(base, rod, offset, np.array([lower, upper]))
    if not rates[0] * rates[1] > 0.0:  # pragma: no cover - excluded by the angle check
        raise DescriptionError(file, element, "dL/dq changes sign inside the joint range")
    return float(ends.min()), float(ends.max())


def _valve(file: Path, element: str, node: Any, index: int, columns: Columns) -> None:
    check_keys(file, element, node, _VALVE_KEYS, set())
    rated = positive(file, f"{element}.rated_flow_lpm", node["rated_flow_lpm"], high=1e4)
    deadband = number(file, f"{element}.deadband", node["deadband"], low=0.0, high=0.5)
    saturation = positive(file, f"{element}.saturation", node["saturation"], high=1.0)
    if not saturation > deadband:
        raise DescriptionError(
            file,
            f"{element}.saturation",
            f"{node['saturation']!r} must be greater than the deadband {node['deadband']!r}",
        )
    tau = number(file, f"{element}.time_constant_s", node["time_constant_s"], low=1e-4, high=10.0)
    columns.set("rated_flow_m3s", index, rated * LPM)
    columns.set("deadband", index, deadband)
    columns.set("saturation", index, saturation)
    columns.set("spool_time_constant_s", index, tau)


def _encoder(file: Path, element: str, node: Any, prismatic: bool, index: int, columns: Columns) -> None:
    keys = _ENCODER_KEYS_PRISMATIC if prismatic else _ENCODER_KEYS_REVOLUTE
    if isinstance(node, Mapping):
        wrong = "counts_per_rev" if prismatic else "counts_per_m"
        if wrong in node:
            right = "counts_per_m" if prismatic else "counts_per_rev"
            kind = "prismatic" if prismatic else "revolute"
            raise DescriptionError(file, f"{element}.{wrong}", f"the joint is {kind}: give {right}")
    check_keys(file, element, node, keys, set())
    if prismatic:
        counts = positive(file, f"{element}.counts_per_m", node["counts_per_m"], high=1e12)
        step = 1.0 / counts
    else:
        counts = positive(file, f"{element}.counts_per_rev", node["counts_per_rev"], high=1e12)
        step = 2.0 * math.pi / counts
    sigma = number(file, f"{element}.noise_sigma_counts", node["noise_sigma_counts"], low=0.0, high=1e6)
    columns.set("encoder_step", index, step)
    columns.set("encoder_noise_sigma", index, sigma * step)
