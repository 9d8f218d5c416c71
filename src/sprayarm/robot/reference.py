"""Plain NumPy kinematics: the readable reference that the compiled kernels are tested
against. Same mathematics as `kernels.py`, written for clarity, not speed.

Task coordinates (paper eq. 2): x = [x, y, z, alpha, beta] with R = Rx(alpha) Ry(beta)
and the jet along the tool z axis, d = (sin b, -sin a cos b, cos a cos b), so
beta = asin(d_x) and alpha = atan2(-d_y, d_z).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sprayarm.robot.urdf import PRISMATIC

FloatArray = NDArray[np.float64]


def axis_angle(axis: FloatArray, angle: float) -> FloatArray:
    """Rotation matrix about a unit axis (Rodrigues). Shape (3, 3)."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.asarray(np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k), dtype=np.float64)


def joint_motion(joint_type: int, axis: FloatArray, value: float) -> FloatArray:
    """Homogeneous transform of one joint's motion. Shape (4, 4)."""
    motion = np.eye(4)
    if joint_type == PRISMATIC:
        motion[:3, 3] = axis * value
    else:
        motion[:3, :3] = axis_angle(axis, value)
    return motion


def joint_frames(
    q: FloatArray, origins: FloatArray, axes: FloatArray, types: NDArray[np.int64], tip: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Forward kinematics by homogeneous transforms.

    Returns (T_O_tip (4, 4), joint axes in O (n, 3), joint frame origins in O (n, 3)).
    """
    pose = np.eye(4)
    axes_o = np.empty((len(q), 3))
    points_o = np.empty((len(q), 3))
    for i, value in enumerate(q):
        pose = pose @ origins[i]
        axes_o[i] = pose[:3, :3] @ axes[i]
        points_o[i] = pose[:3, 3]
        pose = pose @ joint_motion(int(types[i]), axes[i], float(value))
    return pose @ tip, axes_o, points_o


def geometric_jacobian(
    q: FloatArray, origins: FloatArray, axes: FloatArray, types: NDArray[np.int64], tip: FloatArray
) -> FloatArray:
    """Geometric Jacobian of the tip, rows [v; omega], both expressed in O, v the velocity
    of the tip origin (Pinocchio's LOCAL_WORLD_ALIGNED). Shape (6, n)."""
    pose, axes_o, points_o = joint_frames(q, origins, axes, types, tip)
    jac = np.zeros((6, len(q)))
    for i in range(len(q)):
        if types[i] == PRISMATIC:
            jac[:3, i] = axes_o[i]
        else:
            jac[:3, i] = np.cross(axes_o[i], pose[:3, 3] - points_o[i])
            jac[3:, i] = axes_o[i]
    return jac


def task_from_pose(pose: FloatArray) -> FloatArray:
    """x = [x, y, z, alpha, beta] of a tool pose (jet = tool z axis). Shape (5,)."""
    d = pose[:3, 2]
    beta = np.arctan2(d[0], np.hypot(d[1], d[2]))
    alpha = np.arctan2(-d[1], d[2])
    return np.array([pose[0, 3], pose[1, 3], pose[2, 3], alpha, beta])


def task_jacobian_from_geometric(pose: FloatArray, jac6: FloatArray) -> FloatArray:
    """Analytic 5 x n Jacobian d[x, y, z, alpha, beta]/dq from the geometric one.

    The jet direction moves as d_dot = omega x d; differentiating alpha = atan2(-d_y, d_z)
    and beta = atan2(d_x, cos b) with cos b = hypot(d_y, d_z) gives the angle rows.
    Undefined at beta = +-pi/2 (cos b = 0).
    """
    d = pose[:3, 2]
    d_dot = np.cross(jac6[3:].T, d).T  # (3, n)
    cos2 = d[1] ** 2 + d[2] ** 2
    jac = np.empty((5, jac6.shape[1]))
    jac[:3] = jac6[:3]
    jac[3] = (d[1] * d_dot[2] - d[2] * d_dot[1]) / cos2
    jac[4] = d_dot[0] / np.sqrt(cos2)
    return jac


def wrap_angle(angle: FloatArray | float) -> FloatArray:
    """Wrap to [-pi, pi)."""
    return np.asarray((np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi, dtype=np.float64)


def task_error(x_target: FloatArray, x: FloatArray) -> FloatArray:
    """x_target - x with the alpha difference wrapped to [-pi, pi). Shape (5,)."""
    err: FloatArray = np.asarray(x_target, dtype=np.float64) - x
    err[3] = wrap_angle(err[3])
    return err
