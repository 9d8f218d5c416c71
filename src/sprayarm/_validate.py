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


def vector(name: str, value: Any, length: int, *, what: str = "") -> NDArray[np.float64]:
    """A C-contiguous float64 vector of the given length with finite entries."""
    try:
        array = np.ascontiguousarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise InputError(f"{name}: {value!r} is not a numeric vector ({err})") from None
    if array.shape != (length,):
        raise InputError(
            f"{name}: shape {array.shape} is not valid; expected ({length},){' ' + what if what else ''}"
        )
    bad = ~np.isfinite(array)
    if bad.any():
        raise InputError(
            f"{name}: entries {np.flatnonzero(bad).tolist()} are not finite in {_describe(array)};"
            " every entry must be a finite number"
        )
    return array


def matrix_rows(name: str, value: Any, width: int) -> NDArray[np.float64]:
    """A C-contiguous float64 array of shape (count, width) with finite entries."""
    try:
        array = np.ascontiguousarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise InputError(f"{name}: not a numeric array ({err})") from None
    if array.ndim != 2 or array.shape[1] != width:
        raise InputError(f"{name}: shape {array.shape} is not valid; expected (count, {width})")
    if not np.isfinite(array).all():
        rows = np.flatnonzero(~np.isfinite(array).all(axis=1))
        raise InputError(f"{name}: rows {rows[:10].tolist()} hold non-finite values")
    return array
