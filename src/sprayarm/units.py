"""Quantities with units at the edge of the program (scenario files), SI inside.

A dimensional value is written as a number and a unit, "0.3 m/s" or "60 deg"; a bare
number is refused for a dimensional field, so that "60" can never be taken as 60 rad.
"""

from __future__ import annotations

import math
import re

from sprayarm._validate import shown
from sprayarm.errors import UnitError

#: unit -> factor to SI, per dimension
UNITS: dict[str, dict[str, float]] = {
    "length": {"m": 1.0, "mm": 1e-3, "cm": 1e-2},
    "speed": {"m/s": 1.0, "mm/s": 1e-3, "m/min": 1.0 / 60.0},
    "angle": {"rad": 1.0, "deg": math.pi / 180.0},
    "angular_speed": {"rad/s": 1.0, "deg/s": math.pi / 180.0},
    "time": {"s": 1.0, "ms": 1e-3, "min": 60.0},
    "frequency": {"Hz": 1.0, "kHz": 1e3},
    "flow": {"m3/s": 1.0, "L/min": 1e-3 / 60.0, "m3/h": 1.0 / 3600.0},
    "thickness": {"m": 1.0, "mm": 1e-3},
}

_QUANTITY = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([A-Za-z/0-9]+)\s*$")


def parse_quantity(value: object, dimension: str) -> float:
    """The SI value of "number unit" for a dimension of UNITS. Raises UnitError."""
    units = UNITS[dimension]
    valid = ", ".join(units)
    if isinstance(value, bool) or not isinstance(value, (str, int, float)):
        raise UnitError(f"{shown(value)} is not a quantity; write a number and a unit ({valid})")
    if not isinstance(value, str):
        raise UnitError(
            f"{shown(value)} has no unit; write it with one of: {valid}"
            f" (e.g. '{shown(value, 20)} {next(iter(units))}')"
        )
    match = _QUANTITY.match(value)
    if not match:
        raise UnitError(f"{shown(value)} is not 'number unit'; units for a {dimension}: {valid}")
    number, unit = float(match.group(1)), match.group(2)
    if unit not in units:
        other = [d for d, table in UNITS.items() if unit in table]
        hint = f" ('{unit}' is a unit of {other[0]})" if other else ""
        raise UnitError(f"unit '{shown(unit)[1:-1]}' is not valid for a {dimension}{hint}; valid: {valid}")
    result = number * units[unit]
    if not math.isfinite(result):
        raise UnitError(f"{shown(value)} is not finite")
    return result
