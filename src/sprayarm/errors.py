"""The exception hierarchy of sprayarm: every exception it raises is a SprayarmError.

Expected outcomes inside the control loop (a target that cannot be reached, a singular
configuration, a fault) are results with a status, never exceptions. Exceptions are for
misconfiguration and bad input; each carries the offending value and says what is valid.

    SprayarmError
    ├── DescriptionError      a robot description (URDF, parameter file) is not valid
    └── InputError            a value or a file handed to sprayarm is not valid
        ├── UnitError         a quantity with a missing, unknown or wrong unit
        ├── ScenarioError     a scenario file or value (names the file, line and field)
        ├── StreamError       a recorded input stream (names the file and line)
        ├── ProfileFileError  a tunnel profile file (names the file and line)
        ├── PointCloudError   a point-cloud file (names the file and the problem)
        └── DeviceError       an input device or its library cannot be used
            └── DeviceNotFoundError   the device is not plugged in

InputError and DescriptionError are also ValueErrors, so that callers that catch
ValueError for bad values keep working.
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


class UnitError(InputError):
    """A value whose unit is missing, unknown or of the wrong dimension."""


class ScenarioError(InputError):
    """A scenario file or value that is not valid; names the file, line and field."""


class StreamError(InputError):
    """A recorded input stream that cannot be used; names the file, the line and the value."""


class ProfileFileError(InputError):
    """A profile file that is not valid; names the file, the line and the value."""

    def __init__(self, file: object, line_number: int, value: str, problem: str) -> None:
        self.file = str(file)
        self.line = line_number
        self.value = value
        self.problem = problem
        super().__init__(f"{self.file}: line {line_number}: {problem} (value {value!r})")


class PointCloudError(InputError):
    """A point-cloud file is missing, truncated, corrupt, in the wrong units or out of
    bounds. The message names the file, the problem and the offending value or row."""

    def __init__(self, file: object, problem: str) -> None:
        self.file = str(file)
        self.problem = problem
        super().__init__(f"{self.file}: {problem}")


class DeviceError(InputError):
    """An input device cannot be used: its Python package or the system's HID library is
    missing, or the device cannot be opened. The message is one line: the device, the
    cause, and what to do."""


class DeviceNotFoundError(DeviceError):
    """The device is not plugged in (it may be later: the devices reconnect by themselves)."""
