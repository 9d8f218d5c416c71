"""sprayarm: control and simulation of redundant hydraulic shotcrete spraying arms."""

# first: from here on the kernels compiled by a first run are counted (and shown on a terminal)
from sprayarm import _warmup as _warmup
from sprayarm.errors import DescriptionError, InputError, SprayarmError
from sprayarm.resolve import ConstrainedSolver, IkResult, NullSpaceResolver, StepResult, solve_constrained
from sprayarm.robot import Robot, load_robot

__all__ = [
    "ConstrainedSolver",
    "DescriptionError",
    "IkResult",
    "InputError",
    "NullSpaceResolver",
    "Robot",
    "SprayarmError",
    "StepResult",
    "load_robot",
    "solve_constrained",
]
__version__ = "0.1.0"
