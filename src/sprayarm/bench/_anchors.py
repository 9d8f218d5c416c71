"""The benchmark anchors: the same robot in Pinocchio and in roboticstoolbox.

Both libraries are optional (the `bench` extra); the builders return None when a library
is missing, and the suite skips the rows that need it.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm.resolve import reference
from sprayarm.robot.model import Robot

FloatArray = NDArray[np.float64]

#: the sc30 chain as written in its URDF (T_O_tcp of the brief) [m]
SC30_LENGTHS = {"a1": 0.5, "h1": 2.2, "L1": 3.0, "L2": 2.5, "a7": 0.4, "Ln": 0.6}


class PinocchioArm:
    """The robot's URDF in Pinocchio, the nozzle circling joint locked at 0.

    `task_jacobian` turns Pinocchio's geometric Jacobian of the tip frame (rows [v; omega]
    in LOCAL_WORLD_ALIGNED) into the 5 x n task Jacobian with NumPy; `nullspace_step` hands
    it to the NumPy reference of the null-space step (the "Pinocchio + NumPy" anchor).
    """

    def __init__(self, pin: Any, robot: Robot) -> None:
        full = pin.buildModelFromUrdf(str(robot.urdf_path))
        locked = [full.getJointId(robot.circling.joint)] if robot.circling else []
        model = pin.buildReducedModel(full, locked, pin.neutral(full)) if locked else full
        if model.nq != robot.n_joints:
            raise ValueError(f"Pinocchio model has nq = {model.nq}, the robot {robot.n_joints} joints")
        self.pin = pin
        self.model = model
        self.data = model.createData()
        self.frame_id = model.getFrameId(robot.chain.tip_link)
        self.robot = robot
        self.weights = robot.redundancy.weights
        self.gains = np.array([c.gain for c in robot.redundancy.nullspace_constraints])
        self._frame = pin.LOCAL_WORLD_ALIGNED

    def geometric_jacobian(self, q: FloatArray) -> FloatArray:
        """forwardKinematics + computeFrameJacobian of the tip, shape (6, n)."""
        self.pin.forwardKinematics(self.model, self.data, q)
        return np.asarray(self.pin.computeFrameJacobian(self.model, self.data, q, self.frame_id, self._frame))

    def task_jacobian(self, q: FloatArray) -> FloatArray:
        """The 5 x n task Jacobian from Pinocchio's kinematics and NumPy algebra."""
        jac6 = self.geometric_jacobian(q)  # (6, n); also updates data.oMf of the tip frame
        jet = self.data.oMf[self.frame_id].rotation[:, 2]  # d, third column of R_O_tcp
        wx, wy, wz = jac6[3], jac6[4], jac6[5]  # omega rows, (n,) each
        # dd = omega x d per column, (3, n); written out, as np.cross costs about 15 us here
        jet_rate = np.array([wy * jet[2] - wz * jet[1], wz * jet[0] - wx * jet[2], wx * jet[1] - wy * jet[0]])
        cos2 = jet[1] ** 2 + jet[2] ** 2
        jac5 = np.empty((5, jac6.shape[1]))
        jac5[:3] = jac6[:3]
        jac5[3] = (jet[1] * jet_rate[2] - jet[2] * jet_rate[1]) / cos2
        jac5[4] = jet_rate[0] / np.sqrt(cos2)
        return jac5

    def nullspace_step(self, q: FloatArray, xdot: FloatArray) -> FloatArray:
        """Paper eq. (10) with (16): Pinocchio kinematics, NumPy algebra, shape (n,)."""
        return reference.nullspace_step(
            self.robot, q, xdot, weights=self.weights, gains=self.gains, jacobian=self.task_jacobian(q)
        )


def pinocchio_arm(robot: Robot) -> PinocchioArm | None:
    """The Pinocchio anchor, or None when Pinocchio is not installed."""
    try:
        import pinocchio as pin
    except ImportError:
        return None
    return PinocchioArm(pin, robot)


class ToolboxArm:
    """The robot as a roboticstoolbox ETS, for its C++ Levenberg-Marquardt `ik_LM`."""

    def __init__(self, ets: Any, source: str) -> None:
        self.ets = ets
        self.source = source  # how the ETS was built

    def fkine_error(self, robot: Robot, configurations: FloatArray) -> float:
        """Largest |T_rtb - T_sprayarm| entry over configurations (k, n)."""
        return max(float(np.abs(self.ets.fkine(q).A - robot.forward(q)).max()) for q in configurations)


def toolbox_arm(robot: Robot) -> ToolboxArm | None:
    """The roboticstoolbox anchor: the ETS of the robot's URDF with the nozzle circling
    joint dropped, or else one written from the sc30 chain. None when roboticstoolbox is
    not installed."""
    try:
        import roboticstoolbox as rtb
    except ImportError:
        return None
    try:
        return ToolboxArm(
            _ets_from_urdf(rtb, robot), "rtb.Robot.URDF of the same URDF, circling joint dropped"
        )
    except Exception as err:  # rtb's URDF reader raises many kinds; fall back to the ETS
        note = f"rtb could not read the URDF ({type(err).__name__}: {err}); ETS of the sc30 chain"
        return ToolboxArm(_ets_of_sc30(rtb, robot), note)


def _ets_from_urdf(rtb: Any, robot: Robot) -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # Robot.URDF is deprecated in 1.1+
        urdf_robot = rtb.Robot.URDF(str(robot.urdf_path))
    ets = urdf_robot.ets(start=robot.chain.base_link, end=robot.chain.tip_link)
    # rtb keeps the URDF joint name of a link only as the private `_joint_name`
    jindex = {getattr(link, "_joint_name", None): link.jindex for link in urdf_robot.links if link.isjoint}
    dropped = {jindex[name] for name in robot.chain.excluded_joints}
    kept = [element for element in ets if not (element.isjoint and element.jindex in dropped)]
    reduced = rtb.ETS(kept).compile()
    if reduced.n != robot.n_joints:
        raise ValueError(f"ETS has {reduced.n} joints, the robot {robot.n_joints}")
    return reduced


def _ets_of_sc30(rtb: Any, robot: Robot) -> Any:
    """T_O_tcp = Rz(q1) Tr(a1,0,h1) Ry(-q2) Tr(L1+q3,0,0) Ry(-q4) Rz(q5) Tr(L2+q6,0,0)
    Rx(q7) Tr(a7,0,0) Ry(q8) Tr(0,0,Ln)."""
    et = rtb.ET
    lengths = SC30_LENGTHS
    ets = (
        et.Rz()
        * et.tx(lengths["a1"])
        * et.tz(lengths["h1"])
        * et.Ry(flip=True)
        * et.tx(lengths["L1"])
        * et.tx()
        * et.Ry(flip=True)
        * et.Rz()
        * et.tx(lengths["L2"])
        * et.tx()
        * et.Rx()
        * et.tx(lengths["a7"])
        * et.Ry()
        * et.tz(lengths["Ln"])
    )
    ets.qlim = np.vstack([robot.lower, robot.upper])
    return ets
