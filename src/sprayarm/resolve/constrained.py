"""Paper 3.1: static constraints on the redundant joints, solved with the task by
Newton-Raphson.

For the sc30 the 8 x 8 system is the 5 task equations x(q) = x_target and

    q5 + q1/3 = 0            (eq. 3)
    q4 - (1 + q2)/6 = 0      (eq. 4)
    q3 = const               (eq. 5: the value is given before the task)

The constraints come from the description file. The solver never raises inside a control
loop for an expected outcome (unreachable target, singular system, no convergence): it
returns an IkResult with the reason. Bad input (non-finite values, wrong shapes, beta
outside [-90, 90] deg) raises InputError.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numba.core.errors import NumbaError
from numpy.typing import NDArray

from sprayarm import _validate
from sprayarm.errors import InputError
from sprayarm.resolve import kernels
from sprayarm.resolve._status import raise_input_error
from sprayarm.robot import kernels as status_codes
from sprayarm.robot.model import NEAR_SINGULAR_COS_BETA, Robot

FloatArray = NDArray[np.float64]


class IkResult(NamedTuple):
    """Outcome of an inverse-kinematics solve."""

    q: FloatArray  # (n,) the last iterate (the solution when converged)
    converged: bool
    iterations: int
    residual: float  # 2-norm of [task error (alpha wrapped); constraint residuals]
    reason: str
    violated_limits: tuple[str, ...] = ()  # joints of q outside their position limits
    near_singular: bool = False  # target jet within about 2.6 deg of beta = +-90 deg


class ConstrainedSolver:
    """Newton-Raphson on the task equations plus the description's static constraints.

    max_iterations: iteration cap. tolerance: residual norm for convergence.
    max_step_rad, max_step_m: step control, the largest joint change per iteration.
    """

    def __init__(
        self,
        robot: Robot,
        *,
        max_iterations: int = 50,
        tolerance: float = 1e-12,
        max_step_rad: float = 0.5,
        max_step_m: float = 0.5,
    ) -> None:
        max_iterations = _validate.whole_number("max_iterations", max_iterations, low=1, high=10_000)
        tolerance = _validate.real_number("tolerance", tolerance, low=0.0, low_open=True)
        max_step_rad = _validate.real_number("max_step_rad", max_step_rad, low=0.0, low_open=True, unit="rad")
        max_step_m = _validate.real_number("max_step_m", max_step_m, low=0.0, low_open=True, unit="m")
        constraints = robot.redundancy.static_constraints
        holds = [c.hold_joint for c in constraints if c.hold_joint >= 0]
        self.robot = robot
        self.hold_joint: int | None = holds[0] if holds else None
        self.max_iterations = max_iterations
        self.tolerance = tolerance
        n = robot.n_joints
        coefficients = np.array([c.coefficients for c in constraints]).reshape(len(constraints), n)
        hold_row = next((k for k, c in enumerate(constraints) if c.hold_joint >= 0), -1)
        params = kernels.pack_newton(
            coefficients,
            np.array([c.constant for c in constraints]),
            hold_row,
            self.max_iterations,
            self.tolerance,
            max_step_rad,
            max_step_m,
            robot.lower,
            robot.upper,
        )
        packed = np.concatenate([robot.packed, params])
        packed.setflags(write=False)
        self.packed = packed  # read-only: the model, then the solver settings, for the kernels
        self._n = n
        self._names = robot.joint_names
        # the kernel's mask of violated joints is exact (and zero only without violations)
        # for chains of up to 53 joints: int64 bits, returned as a float64
        self._mask_exact = n <= _MASK_BITS

    def solve(self, x_target: Any, q_seed: Any, q3: float | None = None) -> IkResult:
        """Solve for x_target [x, y, z, alpha, beta] from q_seed (n,).

        q3: the value of the held joint (paper eq. 5; telescope 1 on the sc30) [m];
        None keeps its value in q_seed.
        """
        if q3 is None or self.hold_joint is None:
            hold_value = self._default_hold(q_seed, q3)
        elif q3.__class__ is not float and q3.__class__ in _BOOLS:  # the kernel takes True as 1.0
            raise InputError(f"q3: {q3!r} is not valid; expected a length [m] or None")
        else:
            hold_value = q3
        q = np.empty(self._n)
        try:
            if x_target.__class__ is not _NDARRAY or q_seed.__class__ is not _NDARRAY:
                raise TypeError  # lists, masked arrays, ...: checked and converted first
            status, iterations, residual, cos_beta, mask = _newton_kernel(
                x_target, q_seed, hold_value, self.packed, q
            )
        except (TypeError, NumbaError):
            status, iterations, residual, cos_beta, mask = self._checked_call(x_target, q_seed, hold_value, q)
        if status != 0.0:
            if status not in _OUTCOMES:
                self._checked_call(x_target, q_seed, hold_value, q)  # raises the precise error
            reason = _reason(int(status), int(iterations), residual)
        else:
            reason = "converged"
        near_singular = abs(cos_beta) < NEAR_SINGULAR_COS_BETA
        if near_singular:
            reason += "; target near the beta = +-90 deg singularity (alpha ill-defined)"
        if mask == 0.0 and self._mask_exact:
            violated: tuple[str, ...] = ()
        else:
            violated = self._from_mask(int(mask)) if self._mask_exact else self._violated(q)
        return _new_result(
            IkResult, (q, status == 0.0, int(iterations), residual, reason, violated, near_singular)
        )

    def _from_mask(self, mask: int) -> tuple[str, ...]:
        return tuple(name for i, name in enumerate(self._names) if mask >> i & 1)

    def _violated(self, q: FloatArray) -> tuple[str, ...]:
        """The joints of q outside their limits, compared as the kernel does: for chains
        of more than 53 joints, whose bits the kernel's mask (int64 bits returned as a
        float64) does not hold."""
        lower, upper = self.robot.lower, self.robot.upper
        return tuple(name for i, name in enumerate(self._names) if not lower[i] <= q[i] <= upper[i])

    def _default_hold(self, q_seed: Any, q3: float | None) -> float:
        if self.hold_joint is None:
            if q3 is not None:
                raise InputError("q3: this robot's description has no held joint (eq. 5); pass None")
            return 0.0
        if q_seed.__class__ is not _NDARRAY or q_seed.dtype != np.float64 or q_seed.ndim != 1:
            q_seed = _validate.vector("q_seed", q_seed, self._n)  # lists, masks, ...: checked here
        try:
            return float(q_seed[self.hold_joint])
        except IndexError:
            return 0.0  # a seed of the wrong length: the kernel's check reports it

    def _checked_call(
        self, x_target: Any, q_seed: Any, hold_value: Any, q_out: FloatArray
    ) -> tuple[float, float, float, float, float]:
        """The kernel call with every argument validated first; raises InputError."""
        n = self._n
        x_target = _validate.vector("x_target", x_target, 5, what="[x, y, z, alpha, beta] [m, rad]")
        q_seed = _validate.vector("q_seed", q_seed, n)
        hold_value = _validate.real_number(
            "q3", hold_value, low=-_validate.MAX_MAGNITUDE, high=_validate.MAX_MAGNITUDE, unit="m"
        )
        if abs(x_target[4]) > np.pi / 2:
            raise InputError(f"x_target: beta = {x_target[4]!r} rad is outside [-pi/2, pi/2]")
        result: tuple[float, float, float, float, float] = _newton_kernel(
            x_target, q_seed, hold_value, self.packed, q_out
        )
        if result[0] not in _OUTCOMES:  # pragma: no cover - the checks above cover the kernel's
            raise_input_error(int(result[0]), ())
        return result


_newton_kernel = kernels.newton_kernel
_NDARRAY = np.ndarray  # the kernel's fast path takes plain arrays only
_BOOLS: frozenset[type] = frozenset((bool, np.bool_))
_MASK_BITS = 53  # joints whose limit bits a float64 holds exactly
_OUTCOMES = frozenset(
    float(code) for code in (status_codes.OK, kernels.SINGULAR, kernels.MAX_ITERATIONS, kernels.STALLED)
)
_new_result = tuple.__new__  # IkResult without the keyword handling of its generated __new__


def _reason(status: int, iterations: int, residual: float) -> str:
    if status == status_codes.OK:
        return "converged"
    if status == kernels.MAX_ITERATIONS:
        return f"not converged after {iterations} iterations (residual {residual:.3g})"
    if status == kernels.SINGULAR:
        return f"singular system at iteration {iterations} (residual {residual:.3g})"
    if status == kernels.STALLED:
        return (
            f"stalled at iteration {iterations}: no step reduces the residual {residual:.3g}"
            " (target probably unreachable)"
        )
    return f"status {status}"


def constrained_seed(robot: Robot, q3: float = 0.0) -> FloatArray:
    """A seed (n,) for solve_constrained from the home pose: the held joint of the
    description (eq. 5) at q3, and each other static constraint met by its joint of the
    largest coefficient (the later one on a tie), the rest at 0. For the sc30: q3 on
    telescope 1 and q4 = 1/6 (eq. 4 at q2 = 0)."""
    seed = np.zeros(robot.n_joints)
    constraints = robot.redundancy.static_constraints
    for constraint in constraints:
        if constraint.hold_joint >= 0:
            seed[constraint.hold_joint] = q3
    for constraint in constraints:
        if constraint.hold_joint >= 0:
            continue
        weights = np.abs(constraint.coefficients)
        if not weights.any():
            continue
        joint = int(len(weights) - 1 - np.argmax(weights[::-1]))
        rest = float(constraint.coefficients @ seed) - constraint.coefficients[joint] * seed[joint]
        seed[joint] = 0.0 - (constraint.constant + rest) / constraint.coefficients[joint]  # never -0.0
    return seed


def solve_constrained(robot: Robot, x_target: Any, q_seed: Any, q3: float | None = None) -> IkResult:
    """Paper 3.1: joints q (n,) with task(q) = x_target and the static constraints.

    q3: value of the held joint (eq. 5) [m]; None keeps its value in q_seed.
    Uses a ConstrainedSolver with default settings, kept per robot.
    """
    solver = robot.derived.get("constrained_solver")
    if solver is None:
        solver = robot.derived["constrained_solver"] = ConstrainedSolver(robot)
    result: IkResult = solver.solve(x_target, q_seed, q3)
    return result
