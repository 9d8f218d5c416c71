"""Checks shared by the modes: operator commands are normalised deflections in [-1, 1].

A command from an input device is judged whole: a wrong shape, a value that is not a real
number, NaN or +-inf in any field, or any field outside [-1, 1] rejects all of it (the mode
then holds: zero output). Rejection is a result with a status, never an exception, because
commands arrive inside the control loop. Configuration errors raise InputError.
"""

from __future__ import annotations

import math
from enum import Enum
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError

FloatArray = NDArray[np.float64]


class CommandStatus(Enum):
    """What a mode made of one command."""

    ACCEPTED = "accepted"
    BAD_SHAPE = "bad shape"  # not a vector of the expected length
    NOT_NUMERIC = "not numeric"  # not real numbers
    NOT_FINITE = "not finite"  # NaN or +-inf in some field
    OUT_OF_RANGE = "out of range"  # some field outside [-1, 1]
    BAD_POSE = "bad pose"  # the measured pose the command refers to is missing or not finite


class CheckedCommand(NamedTuple):
    """A command after the checks: values (n,) when accepted, else None."""

    values: FloatArray | None
    status: CommandStatus
    reason: str


def check_command(name: str, value: Any, length: int) -> CheckedCommand:
    """Judge one command: a real vector of `length` finite fields, each in [-1, 1]."""
    try:
        raw = np.asarray(value)
        if raw.dtype.kind not in "iuf":
            return CheckedCommand(
                None, CommandStatus.NOT_NUMERIC, f"{name}: type {raw.dtype} rejected; expected real numbers"
            )
        array = np.array(raw, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as err:
        return CheckedCommand(None, CommandStatus.NOT_NUMERIC, f"{name}: not numeric ({err})")
    if array.shape != (length,):
        return CheckedCommand(
            None, CommandStatus.BAD_SHAPE, f"{name}: shape {array.shape} rejected; expected ({length},)"
        )
    not_finite = ~np.isfinite(array)
    if not_finite.any():
        return CheckedCommand(
            None,
            CommandStatus.NOT_FINITE,
            f"{name}: fields {np.flatnonzero(not_finite).tolist()} are not finite; command rejected whole",
        )
    outside = np.abs(array) > 1.0
    if outside.any():
        return CheckedCommand(
            None,
            CommandStatus.OUT_OF_RANGE,
            f"{name}: fields {np.flatnonzero(outside).tolist()} outside [-1, 1]; command rejected whole",
        )
    return CheckedCommand(array, CommandStatus.ACCEPTED, "ok")


def apply_deadband(values: FloatArray, deadband: FloatArray | float) -> FloatArray:
    """Zero inside |u| <= deadband, then rescaled so that |u| = 1 still gives 1:
    u' = sign(u) (|u| - db) / (1 - db), continuous at the deadband edge."""
    magnitude = np.maximum(np.abs(values) - deadband, 0.0) / (1.0 - np.asarray(deadband))
    return np.asarray(np.sign(values) * magnitude, dtype=np.float64)


def check_deadband(name: str, value: float) -> float:
    """A deadband in [0, 1)."""
    number = check_real(name, value)
    if not 0.0 <= number < 1.0:
        raise InputError(f"{name}: {value!r} is not valid; a deadband must lie in [0, 1)")
    return number


def check_positive(name: str, value: float, unit: str) -> float:
    """A positive finite number."""
    number = check_real(name, value)
    if not (math.isfinite(number) and number > 0.0):
        raise InputError(f"{name}: {value!r} is not valid; expected a positive finite value in [{unit}]")
    return number


def check_real(name: str, value: Any) -> float:
    """A real number (not a bool)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(f"{name}: {value!r} is not valid; expected a real number")
    try:
        return float(value)
    except OverflowError:
        raise InputError(f"{name}: {value!r} is too large for a float") from None
