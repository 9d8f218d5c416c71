"""Shared fixtures and helpers: the reference robot, an independent Pinocchio model of the
same URDF, and random configurations within the joint limits."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import settings
from hypothesis import strategies as st

import sprayarm
from sprayarm.hydraulics import HydraulicParams, load_hydraulics

if TYPE_CHECKING:
    from sprayarm.station import Frame, Station

# Property tests draw the same examples in every run (a suite that lands or not must not
# depend on the draw); SPRAYARM_HYPOTHESIS=explore draws new ones, as a search for more
# failures: each one found is then kept as an @example of its test.
settings.register_profile("reproducible", derandomize=True, database=None)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("SPRAYARM_HYPOTHESIS", "reproducible"))


class PinModel(NamedTuple):
    """A Pinocchio model with the frame id of the tool centre point."""

    model: pin.Model
    tip_frame: int


def pin_model_of(urdf: Path | str, tip_link: str, locked: tuple[str, ...] = ()) -> PinModel:
    """Pinocchio model of a URDF, the joints in `locked` held at 0 (neutral configuration)."""
    full = pin.buildModelFromUrdf(str(urdf))
    if locked:
        ids = [full.getJointId(name) for name in locked]
        assert all(i < full.njoints for i in ids), f"locked joints {locked} not all in {list(full.names)}"
        model = pin.buildReducedModel(full, ids, pin.neutral(full))
    else:
        model = full
    assert model.existFrame(tip_link), f"no frame {tip_link!r} in the Pinocchio model"
    return PinModel(model, model.getFrameId(tip_link))


def pin_configuration(model: pin.Model, joint_names: tuple[str, ...], q: np.ndarray) -> np.ndarray:
    """Pinocchio's q for our joint values: one entry a revolute or prismatic joint, and
    (cos, sin) for a continuous joint (nq = 2)."""
    q_pin = pin.neutral(model)
    for name, value in zip(joint_names, q, strict=True):
        joint = model.joints[model.getJointId(name)]
        if joint.nq == 2:
            q_pin[joint.idx_q : joint.idx_q + 2] = np.cos(value), np.sin(value)
        else:
            q_pin[joint.idx_q] = value
    return q_pin


def pin_columns(model: pin.Model, joint_names: tuple[str, ...]) -> list[int]:
    """Column of each of our joints in a Pinocchio Jacobian (6, nv)."""
    return [model.joints[model.getJointId(name)].idx_v for name in joint_names]


def pin_pose_and_jacobian(
    pm: PinModel, joint_names: tuple[str, ...], q: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pinocchio's tip pose (4, 4) and LOCAL_WORLD_ALIGNED frame Jacobian (6, n), columns in
    the order of `joint_names`."""
    data = pm.model.createData()
    q_pin = pin_configuration(pm.model, joint_names, q)
    pin.forwardKinematics(pm.model, data, q_pin)
    pin.updateFramePlacements(pm.model, data)
    pin.computeJointJacobians(pm.model, data, q_pin)
    jac = pin.computeFrameJacobian(pm.model, data, q_pin, pm.tip_frame, pin.LOCAL_WORLD_ALIGNED)
    return data.oMf[pm.tip_frame].homogeneous.copy(), jac[:, pin_columns(pm.model, joint_names)]


def random_q(robot: sprayarm.Robot, rng: np.random.Generator, count: int) -> np.ndarray:
    """(count, n) configurations uniform within [lower, upper]; [-pi, pi] for a joint
    without limits (continuous)."""
    lower = np.where(np.isfinite(robot.lower), robot.lower, -np.pi)
    upper = np.where(np.isfinite(robot.upper), robot.upper, np.pi)
    return rng.uniform(lower, upper, size=(count, robot.n_joints))


def q_within_limits(robot: sprayarm.Robot) -> st.SearchStrategy[np.ndarray]:
    """Hypothesis strategy: a configuration with every joint within its limits."""
    return st.tuples(
        *(st.floats(float(lo), float(hi)) for lo, hi in zip(robot.lower, robot.upper, strict=True))
    ).map(np.array)


def fresh_frame(station: Station) -> Frame:
    """A frame of the station's from a tick after this call (a reply comes before its
    tick's frame)."""
    first = station.frame
    assert first is not None
    while (frame := station.frame) is not None and frame.k < first.k + 2:
        time.sleep(0.001)
    assert frame is not None
    return frame


@pytest.fixture(scope="session")
def robot() -> sprayarm.Robot:
    """The reference robot sc30."""
    return sprayarm.load_robot()


@pytest.fixture(scope="session")
def hydraulics(robot: sprayarm.Robot) -> HydraulicParams:
    """The hydraulics of the reference robot's description."""
    return load_hydraulics(robot)


@pytest.fixture(scope="session")
def pin_model(robot: sprayarm.Robot) -> PinModel:
    """Pinocchio model of the sc30 URDF with the nozzle circling joint locked at 0."""
    assert robot.circling is not None
    return pin_model_of(robot.urdf_path, robot.chain.tip_link, locked=(robot.circling.joint,))
