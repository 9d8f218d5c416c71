"""The exception hierarchy of sprayarm.

Expected outcomes inside the control loop (a target that cannot be reached, a singular
configuration) are results with a status, never exceptions. Exceptions are for
misconfiguration and bad input; each carries the offending value and says what is valid.
"""

from __future__ import annotations


class SprayarmError(Exception):
    """Base class of every error raised by sprayarm."""


class DescriptionError(SprayarmError, ValueError):
    """A robot description file (URDF or parameter file) is missing, malformed or
    inconsistent. The message names the file, the element and the value."""

    def __init__(self, file: object, element: str, problem: str) -> None:
        self.file = str(file)
        self.element = element
        self.problem = problem
        super().__init__(f"{self.file}: {element}: {problem}")


class InputError(SprayarmError, ValueError):
    """A value handed to the API has the wrong shape or is not finite or out of range.
    The message names the argument, the value and what is valid."""
