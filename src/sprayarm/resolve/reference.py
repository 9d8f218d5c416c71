"""Plain NumPy redundancy resolution: the readable reference of the compiled kernels,
used by the tests and as a benchmark anchor. Same equations, written for clarity."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm.robot import reference as kin
from sprayarm.robot.model import Robot

FloatArray = NDArray[np.float64]


def task_and_jacobian(robot: Robot, q: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Task coordinates (5,) and analytic Jacobian (5, n) by the NumPy kinematics."""
    chain = robot.chain
    pose = kin.joint_frames(q, chain.origins, chain.axes, chain.joint_types, robot.tip)[0]
    jac6 = kin.geometric_jacobian(q, chain.origins, chain.axes, chain.joint_types, robot.tip)
    return kin.task_from_pose(pose), kin.task_jacobian_from_geometric(pose, jac6)


def nullspace_step(
    robot: Robot,
    q: Any,
    xdot: Any,
    *,
    weights: Any,
    gains: Any,
    constraint_motion: str = "paper",
    x_ref: Any = None,
    task_feedback_gain: float = 0.0,
    jacobian: FloatArray | None = None,
) -> FloatArray:
    """qdot = Jw# xc + (I - J# J) phi_dot (paper eq. 10) with NumPy's linear algebra.

    jacobian: use this (5, n) task Jacobian instead of computing it (benchmarks pass
    Pinocchio's here).
    """
    q = np.asarray(q, dtype=float)
    constraints = robot.redundancy.nullspace_constraints
    matrix = np.array([c.coefficients for c in constraints]).reshape(len(constraints), robot.n_joints)
    constants = np.array([c.constant for c in constraints])
    x, jac = task_and_jacobian(robot, q) if jacobian is None else (None, jacobian)
    xc = np.asarray(xdot, dtype=float).copy()
    if x_ref is not None:
        if x is None:
            x = task_and_jacobian(robot, q)[0]
        xc += task_feedback_gain * kin.task_error(np.asarray(x_ref, dtype=float), x)
    w_inv = np.diag(1.0 / np.asarray(weights, dtype=float))
    jw_pinv = w_inv @ jac.T @ np.linalg.inv(jac @ w_inv @ jac.T)  # eq. (9)
    j_pinv = jac.T @ np.linalg.inv(jac @ jac.T)  # eq. (8)
    null = np.eye(robot.n_joints) - j_pinv @ jac
    qdot_p = jw_pinv @ xc
    if not constraints:
        return np.asarray(qdot_p)
    residuals = matrix @ q + constants
    gains = np.asarray(gains, dtype=float)
    if constraint_motion == "exact":
        cn = matrix @ null
        return np.asarray(qdot_p + np.linalg.pinv(cn) @ (-gains * residuals - matrix @ qdot_p))
    phidot = np.zeros(robot.n_joints)
    for k, c in enumerate(constraints):
        phidot[c.drive_joint] += gains[k] * residuals[k]  # eq. (16)
    return np.asarray(qdot_p + null @ phidot)


def newton_solve(
    robot: Robot,
    x_target: Any,
    q_seed: Any,
    hold_value: float,
    *,
    iterations: int = 50,
    tolerance: float = 1e-12,
) -> tuple[FloatArray, int, float]:
    """Plain Newton-Raphson on [task(q) - x_target; C q + c0] = 0 with full steps and
    NumPy's solver. Returns (q, iterations, residual norm)."""
    constraints = robot.redundancy.static_constraints
    matrix = np.array([c.coefficients for c in constraints]).reshape(len(constraints), robot.n_joints)
    constants = np.array([-hold_value if c.hold_joint >= 0 else c.constant for c in constraints])
    q = np.asarray(q_seed, dtype=float).copy()
    x_target = np.asarray(x_target, dtype=float)
    norm = np.inf
    for done in range(iterations + 1):
        x, jac = task_and_jacobian(robot, q)
        f = np.concatenate([-kin.task_error(x_target, x), matrix @ q + constants])
        norm = float(np.linalg.norm(f))
        if norm <= tolerance or done == iterations:
            return q, done, norm
        q = q + np.linalg.lstsq(np.vstack([jac, matrix]), -f, rcond=None)[0]
    return q, iterations, norm  # pragma: no cover
