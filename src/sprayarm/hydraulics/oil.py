"""Oil use of joint motion: in the paper's sense and in physical units.

Paper eq. (11): Q_i = w_i |qdot_i|, with the cost sum (w_i qdot_i)^2 = qdot^T W qdot
(eqs. 12, 13) and W = diag(w_1^2, ..., w_8^2). The paper prints W = diag(37, 78, 100, 39,
25, 25, 12, 9) (eq. 14) and the robot description keeps those numbers as the diagonal of
W (`robot.redundancy.weights`). Read consistently with eq. (13), the consumption
coefficients are therefore w_i = sqrt(W_ii) (6.1, 8.8, 10, 6.2, 5, 5, 3.5, 3 for the
sc30), in the paper's unstated units; this module uses that reading.

Physically, Q_i = D_i(q_i, sign qdot_i) |qdot_i| [m^3/s] with the effective displacement
of geometry.py; volumes are in [m^3] with litres alongside for reports.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sprayarm import _validate
from sprayarm.errors import InputError
from sprayarm.hydraulics.geometry import displacement
from sprayarm.hydraulics.params import HydraulicParams
from sprayarm.robot.model import Robot

FloatArray = NDArray[np.float64]

LITRES_PER_M3 = 1000.0


class OilUse(NamedTuple):
    """Oil flow per joint and in total (units as the function that returns it says)."""

    per_joint: FloatArray  # (n,)
    total: float


class OilVolume(NamedTuple):
    """Oil volume a motion used, per joint and in total [m^3]."""

    per_joint_m3: FloatArray  # (n,)
    total_m3: float

    @property
    def per_joint_litres(self) -> FloatArray:
        """Per joint [L]."""
        return self.per_joint_m3 * LITRES_PER_M3

    @property
    def total_litres(self) -> float:
        """In total [L]."""
        return self.total_m3 * LITRES_PER_M3


def paper_coefficients(robot: Robot) -> FloatArray:
    """Consumption coefficients w_i = sqrt(W_ii) of eq. (11), W = diag(w_i^2) (eq. 13)."""
    return np.sqrt(robot.redundancy.weights)


def paper_oil_use(robot: Robot, qdot: Any) -> OilUse:
    """Eq. (11): Q_i = w_i |qdot_i| per joint and the sum, in the paper's units."""
    qdot = _validate.vector("qdot", qdot, robot.n_joints, what="joint velocities")
    per_joint = paper_coefficients(robot) * np.abs(qdot)
    return OilUse(per_joint, float(per_joint.sum()))


def oil_flow(params: HydraulicParams, q: Any, qdot: Any) -> OilUse:
    """Physical oil flow |Q_i| = D_i(q_i, sign qdot_i) |qdot_i| [m^3/s] and the sum."""
    q = _validate.vector("q", q, params.n_joints, what="joint positions")
    qdot = _validate.vector("qdot", qdot, params.n_joints, what="joint velocities")
    per_joint = np.abs(qdot) * displacement(params, q, qdot)
    return OilUse(per_joint, float(per_joint.sum()))


def path_oil_volume(params: HydraulicParams, path: Any) -> OilVolume:
    """Oil volume of a joint path (T, n) [m^3]: sum over the segments of D_i(q_mid,
    sign dq_i) |dq_i|, with q_mid the segment's midpoint (exact for telescopes and rotary
    actuators, second order in the segment length for levers)."""
    path = _validate.matrix_rows("path", path, params.n_joints)
    if len(path) < 2:
        raise InputError(f"path: {len(path)} configuration(s); a path needs at least 2")
    steps = np.diff(path, axis=0)  # (T-1, n)
    middle = 0.5 * (path[1:] + path[:-1])
    per_joint = np.zeros(params.n_joints)
    for dq, q in zip(steps, middle, strict=True):
        per_joint += np.abs(dq) * displacement(params, q, dq)
    return OilVolume(per_joint, float(per_joint.sum()))


def flow_history_volume(flows: Any, dt: float) -> OilVolume:
    """Oil volume from a history of per-step flows (T, n) [m^3/s] at a fixed dt [s]
    (e.g. PlantStep.flows_m3s of each tick): sum |flow| dt [m^3]."""
    flows = np.asarray(flows, dtype=float)
    if flows.ndim != 2 or not np.isfinite(flows).all():
        raise InputError(f"flows: shape {flows.shape}; expected finite values of shape (T, n)")
    if not (isinstance(dt, (int, float)) and dt > 0.0):
        raise InputError(f"dt: {dt!r} must be a positive time step [s]")
    per_joint = np.abs(flows).sum(axis=0) * dt
    return OilVolume(per_joint, float(per_joint.sum()))
