"""sprayarm: control and simulation of redundant hydraulic shotcrete spraying arms."""

# first: on a first run (no kernels cached) a second process compiles the later modules'
# kernels while the imports below compile the first ones (_parallel_compile), and from
# here on the kernels compiled are counted and shown on a terminal (_warmup)
from sprayarm import _parallel_compile as _parallel_compile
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
