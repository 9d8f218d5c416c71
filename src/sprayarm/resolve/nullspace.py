"""Paper 3.2: the null-space method with the oil-weighted pseudoinverse.

    qdot = Jw# xdot + (I - J# J) phi_dot                          (eq. 10)
    Jw#  = W^-1 J^T (J W^-1 J^T)^-1,  W = diag(37, 78, ..., 9)     (eqs. 9, 14)
    J#   = J^T (J J^T)^-1                                          (eq. 8)
    phi_dot from the constraints q5 + q1/3, q4 - (1 + q2)/6, q6/3 - q3/1.85   (eqs. 15, 16)

The particular solution minimises qdot^T W qdot among all qdot with J qdot = xdot (the oil
cost of eq. 13); the null-space term moves the joints without moving the nozzle.

Constraint motion, as the description file gives it (name, coefficients, drive joint,
gain k_i [1/s]):
- "paper" (default): eq. (16) as written. phi_dot has the entry k_i c_i at the
  constraint's drive joint (rows 1-3 of eq. 16: joints 1, 2, 3) and zeros elsewhere.
  Projected by N = I - J# J, the constraints move as c_dot = C N P K c, so their decay
  rates are the eigenvalues of C N P K (see `constraint_decay_rates`): negative for the
  sc30 near its home pose with the paper's positive k, but not everywhere in the joint
  box (the paper gives no values for k).
- "exact": the null-space motion for which every constraint decays exactly at its k_i,
  c_dot = -K c, while the task is tracked: qdot_n = (C N)# (-K c - C Jw# xdot).

With `x_ref`, the task velocity gets the feedback xdot + k_task (x_ref - x(q)) so that the
nozzle does not drift when joint velocities are integrated.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numba.core.errors import NumbaError
from numpy.typing import NDArray

from sprayarm import _validate
from sprayarm.errors import InputError
from sprayarm.resolve import kernels
from sprayarm.resolve._status import raise_input_error
from sprayarm.robot import kernels as status_codes
from sprayarm.robot.model import Robot

FloatArray = NDArray[np.float64]
ConstraintMotion = Literal["paper", "exact"]
_NO_REFERENCE = np.zeros(0)  # an empty x_ref tells the kernel: no task feedback
_step_kernel = kernels.nullspace_step_kernel
_NDARRAY = np.ndarray  # the kernel's fast path takes plain arrays only
_INPUT_ERRORS = (status_codes.BAD_LENGTH, status_codes.NOT_FINITE)


def _plain_arrays(q: Any, xdot: Any, x_ref: Any) -> bool:
    """True for plain ndarrays (not lists, not subclasses such as masked arrays) and an
    x_ref that is None or of shape (5,): what the kernel may take unchecked."""
    return (
        q.__class__ is _NDARRAY
        and xdot.__class__ is _NDARRAY
        and (x_ref is None or (x_ref.__class__ is _NDARRAY and x_ref.shape == (5,)))
    )


STATUS_TEXT = {
    status_codes.OK: "ok",
    kernels.SINGULAR: "singular task Jacobian: holding (qdot = 0)",
    kernels.CONSTRAINT_SINGULAR: "constraints not independent in the null space: paper motion used",
}


@dataclass(frozen=True)
class StepResult:
    """One resolution step."""

    qdot: FloatArray  # (n,) joint velocities [rad/s] or [m/s]
    ok: bool  # False: singular, qdot is zero (hold) or the fallback motion
    reason: str


class NullSpaceResolver:
    """Resolve a task velocity into joint velocities by eq. (10) with (16).

    weights: diagonal of W (n,), None for the description file's (paper eq. 14).
    gains: constraint gains k (m,) [1/s] of eq. (16) ("paper") or decay rates ("exact");
        None for the description file's.
    constraint_motion: "paper" (eq. 16) or "exact" (see the module docstring).
    task_feedback_gain: k_task [1/s] used with `x_ref`; None for the description file's.
    """

    def __init__(
        self,
        robot: Robot,
        weights: Any = None,
        gains: Any = None,
        *,
        constraint_motion: ConstraintMotion = "paper",
        task_feedback_gain: float | None = None,
    ) -> None:
        redundancy = robot.redundancy
        constraints = redundancy.nullspace_constraints
        n, m = robot.n_joints, len(constraints)
        if weights is None:
            weights = redundancy.weights
        weights = _validate.vector("weights", weights, n, what="diagonal of W, one per joint")
        if (weights <= 0).any():
            raise InputError(f"weights: {weights.tolist()} must all be positive")
        if gains is None:
            gains = [c.gain for c in constraints]
        gains = _validate.vector(
            "gains", gains, m, what=f"one per null-space constraint {[c.name for c in constraints]}"
        )
        if not isinstance(constraint_motion, str) or constraint_motion not in ("paper", "exact"):
            raise InputError(f"constraint_motion: {constraint_motion!r}; valid: 'paper', 'exact'")
        if constraint_motion == "exact" and (gains < 0).any():
            raise InputError(f"gains: {gains.tolist()} must be >= 0 with exact motion (decay rates [1/s])")
        if task_feedback_gain is None:
            task_feedback_gain = redundancy.task_feedback_gain
        feedback = _validate.real_number(
            "task_feedback_gain", task_feedback_gain, low=0.0, high=_validate.MAX_MAGNITUDE, unit="1/s"
        )
        self.robot = robot
        self.weights = weights
        self.gains = gains
        self.constraint_motion: ConstraintMotion = constraint_motion
        self.task_feedback_gain = float(feedback)
        self.constraint_matrix = np.array([c.coefficients for c in constraints]).reshape(m, n)  # C (m, n)
        self.constraint_constants = np.array([c.constant for c in constraints])  # (m,)
        self.drive_joints = np.array([c.drive_joint for c in constraints], dtype=np.int64)
        self._n = n
        params = kernels.pack_nullspace(
            weights,
            self.constraint_matrix,
            self.constraint_constants,
            self.drive_joints,
            gains,
            kernels.EXACT if constraint_motion == "exact" else kernels.PAPER,
            self.task_feedback_gain,
        )
        packed = np.concatenate([robot.packed, params])
        packed.setflags(write=False)
        self.packed = packed  # read-only: the model, then the resolver settings, for the kernels

    def _call(self, q: Any, xdot: Any, x_ref: Any) -> tuple[FloatArray, int]:
        qdot = np.empty(self._n)
        ref = _NO_REFERENCE if x_ref is None else x_ref
        try:
            if _plain_arrays(q, xdot, x_ref):
                status = _step_kernel(q, xdot, ref, self.packed, qdot)
            else:
                raise TypeError  # lists, masked arrays, a wrong x_ref, ...: checked first
        except (TypeError, NumbaError):
            q = _validate.vector("q", q, self._n)
            xdot = _validate.vector("xdot", xdot, 5, what="task velocity [m/s, rad/s]")
            if x_ref is not None:  # an empty x_ref would mean "no reference" to the kernel
                ref = _validate.vector("x_ref", ref, 5, what="[x, y, z, alpha, beta]")
            status = _step_kernel(q, xdot, ref, self.packed, qdot)
        if status % 10 in _INPUT_ERRORS:
            raise_input_error(
                status,
                (
                    ("q", q, self._n, "joint values"),
                    ("xdot", xdot, 5, "task velocity [m/s, rad/s]"),
                    ("x_ref", ref, 5, "[x, y, z, alpha, beta]"),
                ),
            )
        return qdot, status

    def step(self, q: Any, xdot: Any, *, x_ref: Any = None) -> FloatArray:
        """Joint velocities (n,) for the task velocity xdot (5,) at configuration q (n,).

        Without x_ref exactly eq. (10) with (16); with x_ref the task-error feedback is
        added. At a singular Jacobian the result is zero (hold); `resolve` says so.
        Raises InputError for wrong shapes (also an x_ref that is not (5,)), non-finite
        values, booleans and masked arrays.
        """
        if x_ref is None and q.__class__ is _NDARRAY and xdot.__class__ is _NDARRAY:
            qdot = np.empty(self._n)
            try:  # the fast path: plain arrays of the right type; the kernel checks the values
                status = _step_kernel(q, xdot, _NO_REFERENCE, self.packed, qdot)
            except TypeError:
                return self._call(q, xdot, None)[0]
            if status and status % 10 in _INPUT_ERRORS:
                return self._call(q, xdot, None)[0]  # raises with the precise message
            return qdot
        return self._call(q, xdot, x_ref)[0]  # lists, subclasses, x_ref: checked on the way

    def resolve(self, q: Any, xdot: Any, *, x_ref: Any = None) -> StepResult:
        """Like `step`, with the status of the step."""
        qdot, status = self._call(q, xdot, x_ref)
        return StepResult(
            qdot=qdot, ok=status == status_codes.OK, reason=STATUS_TEXT.get(status, f"status {status}")
        )

    def constraint_residuals(self, q: Any) -> FloatArray:
        """c(q) = C q + c0 of the null-space constraints (eqs. 3, 4, 15), shape (m,)."""
        q = _validate.vector("q", q, self._n)
        return np.asarray(self.constraint_matrix @ q + self.constraint_constants)

    def phi_dot(self, q: Any) -> FloatArray:
        """The constraint motion of eq. (16) before projection, shape (n,)."""
        residuals = self.constraint_residuals(q)
        phidot = np.zeros(self._n)
        for k, joint in enumerate(self.drive_joints):
            phidot[joint] += self.gains[k] * residuals[k]
        return phidot

    def constraint_decay_rates(self, q: Any) -> FloatArray:
        """Eigenvalues of d(c_dot)/dc for the paper's motion at q (xdot = 0), shape (m,).

        c_dot = C (I - J# J) phi_dot = C N P K c, P placing each constraint on its drive
        joint; all real parts negative means the constraints decay. With "exact" motion the
        rates are -k by construction.
        """
        q = _validate.vector("q", q, self._n)
        jac = self.robot.task_jacobian(q)
        null = np.eye(self._n) - np.linalg.pinv(jac) @ jac
        m = len(self.gains)
        drive = np.zeros((self._n, m))
        for k, joint in enumerate(self.drive_joints):
            drive[joint, k] = self.gains[k]
        return np.asarray(np.linalg.eigvals(self.constraint_matrix @ null @ drive))
