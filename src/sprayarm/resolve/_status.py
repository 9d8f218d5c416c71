"""Turn kernel status codes into errors (bad input) or reasons (expected outcomes)."""

from __future__ import annotations

from typing import Any

from sprayarm import _validate
from sprayarm.errors import InputError
from sprayarm.robot import kernels as status_codes


def raise_input_error(status: int, arguments: tuple[tuple[str, Any, int, str], ...]) -> None:
    """Raise the InputError for an input status (code + 10 * argument index)."""
    index, code = divmod(status, 10)
    if code in (status_codes.BAD_LENGTH, status_codes.NOT_FINITE) and index < len(arguments):
        name, value, length, what = arguments[index]
        _validate.vector(name, value, length, what=what)  # raises with the precise message
    raise InputError(f"rejected input (status {status})")  # pragma: no cover - defensive
