"""Redundancy resolution: task command -> joints (paper 3.1 and 3.2)."""

from sprayarm.resolve.constrained import ConstrainedSolver, IkResult, constrained_seed, solve_constrained
from sprayarm.resolve.nullspace import NullSpaceResolver, StepResult
from sprayarm.resolve.settle import settle_on_constraints

__all__ = [
    "ConstrainedSolver",
    "IkResult",
    "NullSpaceResolver",
    "StepResult",
    "constrained_seed",
    "settle_on_constraints",
    "solve_constrained",
]
