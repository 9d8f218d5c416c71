"""The jet direction and the task angles (paper eq. 2): R = Rx(alpha) Ry(beta), the jet is
its third column d = (sin b, -sin a cos b, cos a cos b); back, beta = asin(d_x) and
alpha = atan2(-d_y, d_z). The one place of these conversions."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def task_pose(position: Any, jet: Any) -> FloatArray:
    """[x, y, z, alpha, beta] [m, rad] of a nozzle at `position` (3,) [m] with the unit
    `jet` (3,) in frame O, shape (5,)."""
    beta = math.asin(min(1.0, max(-1.0, float(jet[0]))))
    alpha = math.atan2(-float(jet[1]), float(jet[2]))
    return np.array([position[0], position[1], position[2], alpha, beta], dtype=np.float64)


def task_poses(positions: Any, jets: Any) -> FloatArray:
    """task_pose for rows: positions (N, 3) [m] and unit jets (N, 3) -> (N, 5)."""
    points = np.asarray(positions, dtype=np.float64)
    directions = np.asarray(jets, dtype=np.float64)
    beta = np.arcsin(np.clip(directions[:, 0], -1.0, 1.0))
    alpha = np.arctan2(-directions[:, 1], directions[:, 2])
    return np.column_stack([points, alpha, beta])


def jets_of(poses: Any) -> FloatArray:
    """Unit jets (N, 3) of task poses (N, 5): the third column of Rx(alpha) Ry(beta)."""
    x = np.asarray(poses, dtype=float)
    alpha, beta = x[:, 3], x[:, 4]
    return np.column_stack([np.sin(beta), -np.sin(alpha) * np.cos(beta), np.cos(alpha) * np.cos(beta)])
