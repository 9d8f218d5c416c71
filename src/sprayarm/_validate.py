"""Input checks shared by the public API: shape and finiteness, with messages that name
the argument, the value and what is valid."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError


def _describe(array: NDArray[Any]) -> str:
    text = np.array2string(np.asarray(array), precision=6, threshold=12)
    return text if len(text) < 200 else text[:200] + "..."


#: Largest magnitude accepted for a joint value or task coordinate: far beyond any arm,
#: small enough that the kinematics cannot overflow.
MAX_MAGNITUDE = 1e9


def _real_array(name: str, value: Any) -> NDArray[np.float64]:
    """A writable, C-contiguous float64 copy or view of real numeric input."""
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError, OverflowError) as err:
        raise InputError(f"{name}: {value!r} is not numeric ({err})") from None
    if raw.dtype.kind not in "biuf":
        raise InputError(f"{name}: values of type {raw.dtype} are not valid; expected real numbers")
    try:
        array = np.asarray(raw, dtype=np.float64, order="C")
    except (TypeError, ValueError, OverflowError) as err:  # pragma: no cover - caught above
        raise InputError(f"{name}: {value!r} is not numeric ({err})") from None
    if not array.flags.writeable:  # the kernels take writable arrays
        array = array.copy()
    return array


def vector(name: str, value: Any, length: int, *, what: str = "") -> NDArray[np.float64]:
    """A C-contiguous float64 vector of the given length with finite entries of magnitude
    at most MAX_MAGNITUDE."""
    if isinstance(value, (list, tuple)):
        try:
            value = [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
        except OverflowError:
            raise InputError(f"{name}: an integer entry is too large for a float") from None
    array = _real_array(name, value)
    if array.shape != (length,):
        raise InputError(
            f"{name}: shape {array.shape} is not valid; expected ({length},){' ' + what if what else ''}"
        )
    bad = ~(np.abs(array) <= MAX_MAGNITUDE)
    if bad.any():
        raise InputError(
            f"{name}: entries {np.flatnonzero(bad).tolist()} are not finite or beyond +-{MAX_MAGNITUDE:g}"
            f" in {_describe(array)}; every entry must be a finite number"
        )
    return array


def matrix_rows(name: str, value: Any, width: int) -> NDArray[np.float64]:
    """A C-contiguous float64 array of shape (count, width) with finite entries of
    magnitude at most MAX_MAGNITUDE."""
    array = _real_array(name, value)
    if array.ndim != 2 or array.shape[1] != width:
        raise InputError(f"{name}: shape {array.shape} is not valid; expected (count, {width})")
    good = np.abs(array) <= MAX_MAGNITUDE
    if not good.all():
        rows = np.flatnonzero(~good.all(axis=1))
        raise InputError(
            f"{name}: rows {rows[:10].tolist()} hold values that are not finite or beyond +-{MAX_MAGNITUDE:g}"
        )
    return array
