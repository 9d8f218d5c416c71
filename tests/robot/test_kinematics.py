"""Kinematics of sprayarm.Robot against Pinocchio, finite differences, the NumPy
reference and the paper's task convention (x = [x, y, z, alpha, beta], R = Rx(alpha) Ry(beta))."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import sprayarm
from conftest import pin_model_of, pin_pose_and_jacobian, q_within_limits, random_q
from sprayarm.robot import kernels

N_PIN = 250  # random configurations compared with Pinocchio
PIN_TOL = 1e-10  # [m], [rad], [m/rad] against Pinocchio
KERNEL_TOL = 1e-12  # Numba kernels against the NumPy reference
FD_STEP = 1e-6
FD_TOL = 1e-6
COS_BETA_MIN = 0.1  # angle rows are checked away from beta = +-90 deg

PROPERTY = settings(max_examples=200, deadline=None, derandomize=True, database=None)


def wrap(angle):
    """Angle wrapped to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def paper_task(pose: np.ndarray) -> np.ndarray:
    """[x, y, z, alpha, beta] of a pose: jet d = third column, beta = asin(d_x),
    alpha = atan2(-d_y, d_z)."""
    d = pose[:3, 2]
    return np.array([*pose[:3, 3], math.atan2(-d[1], d[2]), math.asin(np.clip(d[0], -1.0, 1.0))])


def angle_rates(alpha: float, beta: float, omega: np.ndarray) -> np.ndarray:
    """(alpha_dot, beta_dot) rows from angular velocities omega (3, n).

    With R = Rx(alpha) Ry(beta) Rz(gamma): omega = alpha_dot e_x + beta_dot Rx(alpha) e_y
    + gamma_dot d; the jet d does not depend on gamma, so solve for the three rates."""
    basis = np.column_stack(
        [
            [1.0, 0.0, 0.0],
            [0.0, math.cos(alpha), math.sin(alpha)],
            [math.sin(beta), -math.sin(alpha) * math.cos(beta), math.cos(alpha) * math.cos(beta)],
        ]
    )
    return np.linalg.solve(basis, omega)[:2]


@pytest.fixture(scope="module")
def configs(robot):
    """N_PIN configurations within the limits (fixed seed)."""
    return random_q(robot, np.random.default_rng(20240601), N_PIN)


# -- against Pinocchio -------------------------------------------------------------------


def test_pinocchio_joint_order(robot, pin_model):
    """The reduced Pinocchio model has our 8 joints, in our order, one q entry each."""
    model = pin_model.model
    assert robot.n_joints == 8
    assert tuple(model.names[1:]) == robot.joint_names
    assert model.nq == model.nv == robot.n_joints
    assert [model.joints[i].nq for i in range(1, model.njoints)] == [1] * 8


def test_forward_matches_pinocchio(robot, pin_model, configs):
    """forward(q) equals Pinocchio's nozzle_tip placement to 1e-10."""
    for q in configs:
        pose, _ = pin_pose_and_jacobian(pin_model, robot.joint_names, q)
        np.testing.assert_allclose(robot.forward(q), pose, rtol=0, atol=PIN_TOL)


def test_geometric_jacobian_matches_pinocchio(robot, pin_model, configs):
    """geometric_jacobian(q) equals Pinocchio's LOCAL_WORLD_ALIGNED frame Jacobian to 1e-10."""
    for q in configs:
        _, jac = pin_pose_and_jacobian(pin_model, robot.joint_names, q)
        np.testing.assert_allclose(robot.geometric_jacobian(q), jac, rtol=0, atol=PIN_TOL)


def test_task_matches_pinocchio_pose(robot, pin_model, configs):
    """task(q) is the paper's [x, y, z, alpha, beta] of Pinocchio's pose, to 1e-10."""
    for q in configs:
        pose, _ = pin_pose_and_jacobian(pin_model, robot.joint_names, q)
        expected = paper_task(pose)
        x = robot.task(q)
        np.testing.assert_allclose(x[[0, 1, 2, 4]], expected[[0, 1, 2, 4]], rtol=0, atol=PIN_TOL)
        assert abs(wrap(x[3] - expected[3])) < PIN_TOL


def test_task_jacobian_matches_pinocchio(robot, pin_model, configs):
    """task_jacobian(q): position rows = Pinocchio's v rows, angle rows = the rates of
    Rx(alpha) Ry(beta) from Pinocchio's omega, to 1e-10 (|cos beta| >= 0.1)."""
    checked = 0
    for q in configs:
        pose, jac6 = pin_pose_and_jacobian(pin_model, robot.joint_names, q)
        _, _, _, alpha, beta = paper_task(pose)
        if abs(math.cos(beta)) < COS_BETA_MIN:
            continue
        expected = np.vstack([jac6[:3], angle_rates(alpha, beta, jac6[3:])])
        np.testing.assert_allclose(robot.task_jacobian(q), expected, rtol=0, atol=PIN_TOL)
        checked += 1
    assert checked > N_PIN // 2


def test_task_jacobian_matches_finite_differences(robot, configs):
    """task_jacobian(q) equals central differences of task(q), h = 1e-6, to 1e-6
    (alpha difference wrapped; |cos beta| >= 0.1)."""
    checked = 0
    for q in configs:
        if abs(math.cos(robot.task(q)[4])) < COS_BETA_MIN:
            continue
        numeric = np.empty((5, robot.n_joints))
        for j in range(robot.n_joints):
            step = np.zeros(robot.n_joints)
            step[j] = FD_STEP
            diff = robot.task(q + step) - robot.task(q - step)
            diff[3] = wrap(diff[3])
            numeric[:, j] = diff / (2 * FD_STEP)
        np.testing.assert_allclose(robot.task_jacobian(q), numeric, rtol=0, atol=FD_TOL)
        checked += 1
    assert checked > N_PIN // 2


# -- the paper's geometry ----------------------------------------------------------------


def test_home_pose(robot):
    """q = 0: tip at (6.4, 0, 2.8) m, jet straight up, alpha = beta = 0."""
    pose = robot.forward(np.zeros(8))
    np.testing.assert_allclose(pose[:3, 3], [6.4, 0.0, 2.8], rtol=0, atol=1e-12)
    np.testing.assert_allclose(pose[:3, 2], [0.0, 0.0, 1.0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(robot.task(np.zeros(8)), [6.4, 0.0, 2.8, 0.0, 0.0], rtol=0, atol=1e-12)


def test_head_joints_are_the_task_angles(robot):
    """With q1 = q2 = q4 = q5 = 0 the booms are level: alpha = q7 and beta = q8 (to 1e-12),
    whatever the telescopes q3, q6."""
    rng = np.random.default_rng(7)
    for q in random_q(robot, rng, 100):
        q[[0, 1, 3, 4]] = 0.0
        q[7] = np.clip(q[7], -1.5, 1.5)  # alpha is undefined at beta = +-90 deg
        x = robot.task(q)
        assert abs(wrap(x[3] - q[6])) < 1e-12
        assert abs(x[4] - q[7]) < 1e-12


# -- compiled kernels against the NumPy reference ----------------------------------------


def test_kernels_match_reference(robot, configs):
    """forward, geometric_jacobian and task_jacobian equal the NumPy reference to 1e-12."""
    for q in configs:
        np.testing.assert_allclose(robot.forward(q), robot.reference_forward(q), rtol=0, atol=KERNEL_TOL)
        np.testing.assert_allclose(
            robot.geometric_jacobian(q), robot.reference_geometric_jacobian(q), rtol=0, atol=KERNEL_TOL
        )
        if abs(math.cos(robot.task(q)[4])) >= COS_BETA_MIN:
            np.testing.assert_allclose(
                robot.task_jacobian(q), robot.reference_task_jacobian(q), rtol=0, atol=KERNEL_TOL
            )


def test_task_batch_equals_single_calls(robot, configs):
    """task_batch(qs) row k equals (task(qs[k]), task_jacobian(qs[k])) to 1e-14."""
    xs, jacs = robot.task_batch(configs)
    assert xs.shape == (N_PIN, 5)
    assert jacs.shape == (N_PIN, 5, 8)
    for q, x, jac in zip(configs, xs, jacs, strict=True):
        np.testing.assert_allclose(x, robot.task(q), rtol=0, atol=1e-14)
        np.testing.assert_allclose(jac, robot.task_jacobian(q), rtol=0, atol=1e-14)


def test_task_batch_of_no_configuration(robot):
    """task_batch of a (0, n) array returns empty (0, 5) and (0, 5, n) arrays."""
    xs, jacs = robot.task_batch(np.zeros((0, 8)))
    assert xs.shape == (0, 5)
    assert jacs.shape == (0, 5, 8)


# -- properties over random configurations -----------------------------------------------


@PROPERTY
@given(data=st.data())
def test_rotation_is_orthonormal(robot, data):
    """The rotation of forward(q) is orthonormal with determinant 1 (to 1e-12)."""
    rotation = robot.forward(data.draw(q_within_limits(robot)))[:3, :3]
    np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), rtol=0, atol=1e-12)
    assert abs(np.linalg.det(rotation) - 1.0) < 1e-12


@PROPERTY
@given(data=st.data())
def test_task_angles_in_range(robot, data):
    """task(q): alpha in [-pi, pi], beta in [-pi/2, pi/2]."""
    x = robot.task(data.draw(q_within_limits(robot)))
    assert -math.pi <= x[3] <= math.pi
    assert -math.pi / 2 <= x[4] <= math.pi / 2


@PROPERTY
@given(data=st.data(), direction=st.lists(st.floats(-1.0, 1.0), min_size=8, max_size=8))
def test_task_jacobian_predicts_small_motion(robot, data, direction):
    """task(q + dq) - task(q) = J dq + O(|dq|^2) for |dq_i| <= 1e-6 (alpha wrapped),
    away from beta = +-90 deg."""
    q = data.draw(q_within_limits(robot))
    x = robot.task(q)
    if abs(math.cos(x[4])) < COS_BETA_MIN:
        return
    dq = 1e-6 * np.array(direction)
    change = robot.task(q + dq) - x
    change[3] = wrap(change[3])
    predicted = robot.task_jacobian(q) @ dq
    assert np.abs(change - predicted).max() <= 1e3 * float(dq @ dq) + 1e-13


@PROPERTY
@given(q=st.lists(st.floats(-1e6, 1e6), min_size=8, max_size=8))
def test_forward_is_finite_for_finite_q(robot, q):
    """forward(q) has no NaN or inf for any finite q up to 1e6, in or out of the limits."""
    assert np.isfinite(robot.forward(np.array(q))).all()


# -- bad input -----------------------------------------------------------------------------

METHODS = ["forward", "task", "task_jacobian", "geometric_jacobian", "reference_forward"]


def _with(index: int, value: float) -> np.ndarray:
    q = np.zeros(8)
    q[index] = value
    return q


BAD_Q = [
    pytest.param(_with(0, np.nan), "not finite", id="nan"),
    pytest.param(_with(7, np.inf), "not finite", id="inf"),
    pytest.param(_with(3, -np.inf), "not finite", id="-inf"),
    pytest.param(np.zeros(7), "shape (7,)", id="shape-7"),
    pytest.param(np.zeros((8, 1)), "shape (8, 1)", id="shape-8x1"),
    pytest.param(np.zeros((2, 8)), "shape (2, 8)", id="shape-2x8"),
    pytest.param("abcdefgh", "expected real numbers", id="string"),
    pytest.param(["0"] * 7 + ["x"], "expected real numbers", id="list-of-strings"),
    pytest.param([10**400] + [0] * 7, "too large", id="huge-int"),
    pytest.param(_with(2, 1e300), "beyond", id="huge-float"),
    pytest.param(np.zeros(8, dtype=complex), "expected real numbers", id="complex"),
    pytest.param(None, "expected real numbers", id="none"),
    pytest.param(0.5, "shape ()", id="scalar"),
]


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize(("q", "problem"), BAD_Q)
def test_bad_q_raises_input_error(robot, method, q, problem):
    """NaN, inf, a wrong shape or strings raise InputError naming 'q' and the problem."""
    with pytest.raises(sprayarm.InputError) as info:
        getattr(robot, method)(q)
    message = str(info.value)
    assert message.startswith("q:")
    assert problem in message


def test_input_error_is_a_value_error():
    """InputError is a ValueError (callers may catch either)."""
    assert issubclass(sprayarm.InputError, ValueError)


def test_task_batch_nan_row_raises(robot):
    """task_batch with a NaN in row 2 raises InputError naming 'qs' and the row."""
    qs = np.zeros((4, 8))
    qs[2, 5] = np.nan
    with pytest.raises(sprayarm.InputError, match=r"^qs: rows \[2\] hold values that are not finite"):
        robot.task_batch(qs)


def test_task_batch_bad_shape_raises(robot):
    """task_batch of a single (n,) vector raises InputError naming 'qs' and the shape."""
    with pytest.raises(sprayarm.InputError, match=r"^qs: shape \(8,\) is not valid"):
        robot.task_batch(np.zeros(8))


def test_read_only_q_is_accepted(robot):
    """A read-only q (e.g. a frozen result array) gives the same pose as a writable one."""
    q = np.zeros(8)
    q.setflags(write=False)
    np.testing.assert_array_equal(robot.forward(q), robot.forward(np.zeros(8)))


# -- near the beta = +-90 deg singularity --------------------------------------------------


@pytest.mark.parametrize(("beta_deg", "expected"), [(89.5, True), (-89.5, True), (30.0, False), (0.0, False)])
def test_near_singular(robot, beta_deg, expected):
    """near_singular: True at |beta| = 89.5 deg, False at 30 and 0 deg."""
    x = np.array([6.4, 0.0, 2.8, 0.2, math.radians(beta_deg)])
    assert robot.near_singular(x) is expected


def test_near_singular_rejects_bad_x(robot):
    """near_singular of a wrong-shaped x raises InputError naming 'x'."""
    with pytest.raises(sprayarm.InputError, match=r"^x: shape \(4,\)"):
        robot.near_singular(np.zeros(4))


# -- any serial chain URDF ---------------------------------------------------------------

LIMITS = {
    "revolute": '<limit lower="-2.0" upper="2.0" velocity="1.0" effort="1.0"/>',
    "prismatic": '<limit lower="-0.5" upper="1.5" velocity="1.0" effort="1.0"/>',
    "continuous": '<limit velocity="2.0" effort="1.0"/>',
    "fixed": "",
}


def _urdf(name, joints):
    """A serial chain URDF from (name, type, xyz, rpy, axis) tuples; links l0 .. lk."""
    body = [f'<link name="l{i}"/>' for i in range(len(joints) + 1)]
    for i, (jname, jtype, xyz, rpy, axis) in enumerate(joints):
        body.append(
            f'<joint name="{jname}" type="{jtype}">'
            f'<parent link="l{i}"/><child link="l{i + 1}"/>'
            f'<origin xyz="{xyz}" rpy="{rpy}"/>'
            + ("" if axis is None else f'<axis xyz="{axis}"/>')
            + LIMITS[jtype]
            + "</joint>"
        )
    return f'<?xml version="1.0"?><robot name="{name}">{"".join(body)}</robot>'


# General path: non-axis-aligned axes, rpy origins, fixed joints between, a continuous joint.
GENERAL_CHAIN = [
    ("a", "revolute", "0.1 -0.2 0.3", "0.3 -0.2 0.5", "0.6 0 0.8"),
    ("f1", "fixed", "0.4 0.1 0", "0.1 0.2 0.3", None),
    ("b", "prismatic", "0 0.5 0", "-0.4 0 0.25", "0 0.6 -0.8"),
    ("c", "continuous", "0.2 0 0.1", "0 0.7 0", "0.48 0.6 0.64"),
    ("f2", "fixed", "0 0 0.05", "0 0 0", None),
    ("d", "revolute", "0.3 0 0", "0 0 0", "1 1 1"),
    ("tip", "fixed", "0 0 0.25", "0.5 0.4 0.3", None),
]
# Fast paths: axes along +-x, +-y, +-z, identity origin rotations, and a prismatic joint.
ALIGNED_CHAIN = [
    ("a", "revolute", "0 0 0.5", "0 0 0", "0 0 1"),
    ("b", "revolute", "0.2 0 0", "0 0 0", "0 -1 0"),
    ("c", "prismatic", "1.0 0 0", "0 0 0", "1 0 0"),
    ("d", "continuous", "0 0 0", "0 0 0", "-1 0 0"),
    ("e", "revolute", "0.3 0.1 0", "0.2 0 0", "0 1 0"),
    ("f", "revolute", "0 0 0.2", "0 0 0", "0 0 -1"),
    ("g", "revolute", "0.1 0 0", "0 0 0", "1 0 0"),
    ("tip", "fixed", "0 0 0.3", "0 0 0", None),
]
CHAINS = {"general": GENERAL_CHAIN, "aligned": ALIGNED_CHAIN}


def _motion_codes(robot):
    """Motion code and identity-origin flag of each joint as packed for the kernels."""
    base = 1 + kernels.JOINT_STRIDE * np.arange(robot.n_joints)
    return set(robot.packed[base + 15]), set(robot.packed[base + 16])


@pytest.mark.parametrize("chain", CHAINS)
def test_serial_chain_urdf_matches_pinocchio(tmp_path, chain):
    """A bare serial-chain URDF loads; forward and geometric_jacobian equal Pinocchio on the
    same file and the NumPy reference, to 1e-10, at 100 random configurations."""
    path = tmp_path / f"{chain}.urdf"
    path.write_text(_urdf(chain, CHAINS[chain]))
    arm = sprayarm.load_robot(path)
    moving = tuple(j[0] for j in CHAINS[chain] if j[1] != "fixed")
    assert arm.joint_names == moving
    pm = pin_model_of(path, arm.chain.tip_link)
    for q in random_q(arm, np.random.default_rng(3), 100):
        pose, jac = pin_pose_and_jacobian(pm, arm.joint_names, q)
        np.testing.assert_allclose(arm.forward(q), pose, rtol=0, atol=PIN_TOL)
        np.testing.assert_allclose(arm.geometric_jacobian(q), jac, rtol=0, atol=PIN_TOL)
        np.testing.assert_allclose(arm.reference_forward(q), pose, rtol=0, atol=PIN_TOL)
        np.testing.assert_allclose(arm.reference_geometric_jacobian(q), jac, rtol=0, atol=PIN_TOL)


def test_chains_cover_every_kernel_path(tmp_path):
    """The two test chains exercise the general and every axis-aligned joint code, and
    both identity and rotated joint origins."""
    codes, flags = set(), set()
    for chain, joints in CHAINS.items():
        path = tmp_path / f"{chain}.urdf"
        path.write_text(_urdf(chain, joints))
        c, f = _motion_codes(sprayarm.load_robot(path))
        codes |= c
        flags |= f
    assert codes == {
        kernels.REVOLUTE_GENERAL,
        kernels.PRISMATIC_CODE,
        kernels.REVOLUTE_X,
        kernels.REVOLUTE_Y,
        kernels.REVOLUTE_Z,
    }
    assert flags == {0.0, 1.0}


def test_bare_urdf_defaults(tmp_path):
    """A bare URDF: unit weights, no constraints, no circling joint, tip = the leaf link,
    continuous joints unlimited."""
    path = tmp_path / "general.urdf"
    path.write_text(_urdf("general", GENERAL_CHAIN))
    arm = sprayarm.load_robot(path)
    assert arm.name == "general"
    assert arm.chain.tip_link == f"l{len(GENERAL_CHAIN)}"
    assert arm.parameter_path is None
    assert arm.circling is None
    np.testing.assert_array_equal(arm.redundancy.weights, np.ones(4))
    assert arm.redundancy.static_constraints == ()
    assert arm.redundancy.nullspace_constraints == ()
    continuous = arm.joint_names.index("c")
    assert arm.lower[continuous] == -np.inf
    assert arm.upper[continuous] == np.inf
    assert arm.velocity_limits[continuous] == 2.0


def test_bare_sc30_urdf_keeps_the_circling_joint(robot):
    """The sc30 URDF loaded bare has 9 joints (the continuous circling joint last) and
    matches the full Pinocchio model (circling joint nq = 2) to 1e-10."""
    arm = sprayarm.load_robot(robot.urdf_path)
    assert arm.joint_names == (*robot.joint_names, "nozzle_circling")
    pm = pin_model_of(robot.urdf_path, "nozzle_tip")
    assert pm.model.nq == 10
    for q in random_q(arm, np.random.default_rng(11), 100):
        pose, jac = pin_pose_and_jacobian(pm, arm.joint_names, q)
        np.testing.assert_allclose(arm.forward(q), pose, rtol=0, atol=PIN_TOL)
        np.testing.assert_allclose(arm.geometric_jacobian(q), jac, rtol=0, atol=PIN_TOL)
        # the circling joint turns about the jet: the tip pose of the 8-joint robot keeps
        # its position and jet
        pose8 = robot.forward(q[:8])
        np.testing.assert_allclose(pose[:3, 2:], pose8[:3, 2:], rtol=0, atol=PIN_TOL)


def test_robot_arrays_are_read_only(robot):
    """The description cannot be changed in place: limits, chain and weights are frozen."""
    for array in (
        robot.lower,
        robot.upper,
        robot.velocity_limits,
        robot.chain.origins,
        robot.chain.axes,
        robot.redundancy.weights,
        robot.redundancy.static_constraints[0].coefficients,
    ):
        with pytest.raises(ValueError, match="read-only"):
            array[0] = 1.0
