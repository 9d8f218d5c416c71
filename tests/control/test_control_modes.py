"""Operator modes: manual levers -> valves, space mouse -> task velocity (paper eq. 2),
checked against an independent solution of omega = alpha_dot e_x + beta_dot Rx(a) e_y +
gamma_dot d, against finite differences of the jet direction, and for bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sprayarm import InputError
from sprayarm.control import (
    CartesianConfig,
    CartesianMode,
    CommandStatus,
    Frame,
    ManualConfig,
    ManualMode,
    rotation_task,
)

SEED = 20240917
MAP_TOL = 1e-12  # closed form against the linear solve
FD_STEP = 1e-6  # [rad]
FD_TOL = 1e-8  # jet direction rate [1/s]
PROPERTY = settings(max_examples=300, deadline=None, derandomize=True, database=None)
PURE = CartesianConfig(  # no deadband, no cap in the way: the bare mapping
    max_linear_speed=0.5, max_angular_speed=0.4, max_tcp_speed=100.0, deadband=0.0
)
BAD_VALUES = [math.nan, math.inf, -math.inf]


def jet(alpha: float, beta: float) -> np.ndarray:
    """d = Rx(alpha) Ry(beta) e_z, written out (paper eq. 2)."""
    return np.array([math.sin(beta), -math.sin(alpha) * math.cos(beta), math.cos(alpha) * math.cos(beta)])


def independent_rates(alpha: float, beta: float, omega: np.ndarray) -> np.ndarray:
    """(alpha_dot, beta_dot, gamma_dot) by solving the 3x3 system of the angle rates."""
    basis = np.column_stack([[1.0, 0.0, 0.0], [0.0, math.cos(alpha), math.sin(alpha)], jet(alpha, beta)])
    return np.linalg.solve(basis, omega)


def working_poses(count: int, rng: np.random.Generator) -> np.ndarray:
    """Poses (count, 5) with the jet at least 30 deg away from the tunnel axis."""
    poses = rng.uniform(-3.0, 3.0, size=(count, 5))
    poses[:, 3] = rng.uniform(-math.pi, math.pi, count)
    poses[:, 4] = rng.uniform(-math.radians(60), math.radians(60), count)
    return poses


# -- manual --------------------------------------------------------------------------------


def test_manual_deadband_and_joint_scale() -> None:
    mode = ManualMode(ManualConfig(n_joints=3, deadband=0.1, joint_scale=(1.0, 0.5, 0.25)))
    result = mode.step([0.1, -0.55, 1.0])
    assert not result.rejected and result.status is CommandStatus.ACCEPTED
    np.testing.assert_allclose(result.valve_commands, [0.0, -0.25, 0.25], atol=MAP_TOL)
    np.testing.assert_allclose(mode.step([-1.0, 1.0, -1.0]).valve_commands, [-1.0, 0.5, -0.25], atol=MAP_TOL)
    just_out = mode.step([0.1 + 1e-9, 0.0, 0.0]).valve_commands[0]
    assert 0.0 < just_out < 1e-8  # continuous at the deadband edge


def test_manual_one_lever_moves_one_valve() -> None:
    mode = ManualMode(ManualConfig(n_joints=8))
    for joint in range(8):
        levers = np.zeros(8)
        levers[joint] = 0.8
        valves = mode.step(levers).valve_commands
        assert np.flatnonzero(valves).tolist() == [joint]


@pytest.mark.parametrize("field", range(8))
@pytest.mark.parametrize("bad", BAD_VALUES)
def test_manual_rejects_non_finite_fields_whole(field: int, bad: float) -> None:
    levers = np.full(8, 0.7)
    levers[field] = bad
    result = ManualMode(ManualConfig(n_joints=8)).step(levers)
    assert result.rejected and result.status is CommandStatus.NOT_FINITE
    assert str(field) in result.reason
    np.testing.assert_array_equal(result.valve_commands, np.zeros(8))


@pytest.mark.parametrize(
    ("levers", "status"),
    [
        ([0.0] * 7 + [1.0001], CommandStatus.OUT_OF_RANGE),
        ([-2.0] + [0.0] * 7, CommandStatus.OUT_OF_RANGE),
        ([0.5] * 7, CommandStatus.BAD_SHAPE),
        ([[0.5] * 8], CommandStatus.BAD_SHAPE),
        (0.5, CommandStatus.BAD_SHAPE),
        (["a"] * 8, CommandStatus.NOT_NUMERIC),
        ([True] * 8, CommandStatus.NOT_NUMERIC),
        ([1j] * 8, CommandStatus.NOT_NUMERIC),
        (None, CommandStatus.NOT_NUMERIC),
        ([10**400] * 8, CommandStatus.NOT_NUMERIC),
    ],
)
def test_manual_rejects_bad_commands(levers: object, status: CommandStatus) -> None:
    result = ManualMode(ManualConfig(n_joints=8)).step(levers)
    assert result.status is status and result.rejected
    np.testing.assert_array_equal(result.valve_commands, np.zeros(8))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_joints": 0}, "n_joints"),
        ({"n_joints": True}, "n_joints"),
        ({"n_joints": 8, "deadband": 1.0}, "[0, 1)"),
        ({"n_joints": 8, "deadband": -0.01}, "[0, 1)"),
        ({"n_joints": 8, "deadband": math.nan}, "[0, 1)"),
        ({"n_joints": 2, "joint_scale": (1.0,)}, "expected 2"),
        ({"n_joints": 2, "joint_scale": (1.0, 0.0)}, "joint_scale[1]"),
        ({"n_joints": 2, "joint_scale": (1.5, 1.0)}, "(0, 1]"),
        ({"n_joints": 2, "joint_scale": (math.nan, 1.0)}, "(0, 1]"),
    ],
)
def test_manual_config_is_validated(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(InputError) as err:
        ManualConfig(**kwargs)  # type: ignore[arg-type]
    assert message in str(err.value)


# -- Cartesian: the mapping ----------------------------------------------------------------


def test_angle_rates_match_an_independent_solve() -> None:
    """alpha_dot, beta_dot reproduce omega up to a rotation about the jet."""
    rng = np.random.default_rng(SEED)
    mode = CartesianMode(PURE)
    for pose in working_poses(200, rng):
        deflection = rng.uniform(-1.0, 1.0, 6)
        result = mode.step(deflection, pose)
        omega = deflection[3:] * PURE.max_angular_speed
        expected = independent_rates(pose[3], pose[4], omega)
        np.testing.assert_allclose(result.xdot[3:], expected[:2], atol=MAP_TOL)
        assert result.roll_rate == pytest.approx(expected[2], abs=MAP_TOL)
        np.testing.assert_allclose(result.xdot[:3], deflection[:3] * PURE.max_linear_speed, atol=MAP_TOL)
        rebuilt = result.xdot[3] * np.array([1.0, 0.0, 0.0]) + result.xdot[4] * np.array(
            [0.0, math.cos(pose[3]), math.sin(pose[3])]
        )
        np.testing.assert_allclose(np.cross(omega - rebuilt, jet(pose[3], pose[4])), 0.0, atol=MAP_TOL)
        assert not result.near_singular and result.speed_scale == 1.0


def test_angle_rates_move_the_jet_as_omega_does() -> None:
    """d(alpha(t), beta(t))/dt by central differences equals omega x d."""
    rng = np.random.default_rng(SEED + 1)
    mode = CartesianMode(PURE)
    for pose in working_poses(100, rng):
        deflection = np.concatenate([np.zeros(3), rng.uniform(-1.0, 1.0, 3)])
        xdot = mode.step(deflection, pose).xdot
        alpha, beta, alpha_dot, beta_dot = pose[3], pose[4], xdot[3], xdot[4]
        d_dot = (
            jet(alpha + FD_STEP * alpha_dot, beta + FD_STEP * beta_dot)
            - jet(alpha - FD_STEP * alpha_dot, beta - FD_STEP * beta_dot)
        ) / (2 * FD_STEP)
        omega = deflection[3:] * PURE.max_angular_speed
        np.testing.assert_allclose(d_dot, np.cross(omega, jet(alpha, beta)), atol=FD_TOL)


def test_nozzle_frame_is_the_vehicle_frame_rotated_by_r() -> None:
    rng = np.random.default_rng(SEED + 2)
    mode = CartesianMode(PURE)
    for pose in working_poses(100, rng):
        deflection = rng.uniform(-1.0, 1.0, 6) / math.sqrt(3.0)  # R u stays within [-1, 1]
        rotation = rotation_task(pose[3], pose[4])
        in_vehicle = np.concatenate([rotation @ deflection[:3], rotation @ deflection[3:]])
        nozzle = mode.step(deflection, pose, frame=Frame.NOZZLE)
        vehicle = mode.step(in_vehicle, pose, frame=Frame.VEHICLE)
        np.testing.assert_allclose(nozzle.xdot, vehicle.xdot, atol=MAP_TOL)
        np.testing.assert_allclose(nozzle.twist, vehicle.twist, atol=MAP_TOL)


def test_nozzle_frame_axes() -> None:
    """vz of the nozzle frame runs along the jet; wz (roll about the jet) is ignored."""
    mode = CartesianMode(PURE)
    pose = np.array([1.0, 2.0, 3.0, 0.4, -0.7])
    along = mode.step([0, 0, 1, 0, 0, 0], pose, frame=Frame.NOZZLE)
    np.testing.assert_allclose(along.xdot[:3], PURE.max_linear_speed * jet(0.4, -0.7), atol=MAP_TOL)
    np.testing.assert_allclose(along.xdot[3:], 0.0, atol=MAP_TOL)
    roll = mode.step([0, 0, 0, 0, 0, 1], pose, frame=Frame.NOZZLE)
    np.testing.assert_allclose(roll.xdot, 0.0, atol=MAP_TOL)
    assert roll.roll_rate == pytest.approx(PURE.max_angular_speed, abs=MAP_TOL)
    # with the jet along z of O (alpha = beta = 0) both frames coincide
    home = np.zeros(5)
    deflection = np.array([0.1, -0.2, 0.3, 0.4, -0.5, 0.6])
    np.testing.assert_allclose(
        mode.step(deflection, home, frame=Frame.NOZZLE).xdot, mode.step(deflection, home).xdot, atol=MAP_TOL
    )


def test_roll_about_the_jet_in_the_vehicle_frame_is_ignored() -> None:
    rng = np.random.default_rng(SEED + 3)
    mode = CartesianMode(PURE)
    for pose in working_poses(50, rng):
        d = jet(pose[3], pose[4])
        result = mode.step(np.concatenate([np.zeros(3), d]), pose)  # |d| = 1: within [-1, 1]
        np.testing.assert_allclose(result.xdot, 0.0, atol=MAP_TOL)


def test_deadband_per_axis() -> None:
    config = CartesianConfig(
        max_linear_speed=0.2,
        max_angular_speed=0.1,
        max_tcp_speed=1.0,
        deadband=(0.1, 0.1, 0.1, 0.2, 0.2, 0.0),
    )
    mode = CartesianMode(config)
    zero_pose = np.zeros(5)
    inside = mode.step([0.1, -0.1, 0.05, 0.2, -0.2, 0.0], zero_pose)
    np.testing.assert_array_equal(inside.xdot, np.zeros(5))
    half = mode.step([0.55, 0.0, 0.0, 0.6, 0.0, 0.0], zero_pose)
    assert half.xdot[0] == pytest.approx(0.5 * 0.2, abs=MAP_TOL)
    assert half.xdot[3] == pytest.approx(0.5 * 0.1, abs=MAP_TOL)
    full = mode.step([-1.0, 0.0, 0.0, 0.0, 1.0, 0.0], zero_pose)
    assert full.xdot[0] == pytest.approx(-0.2, abs=MAP_TOL) and full.xdot[4] == pytest.approx(
        0.1, abs=MAP_TOL
    )
    np.testing.assert_array_equal(config.deadbands, [0.1, 0.1, 0.1, 0.2, 0.2, 0.0])


def test_tcp_speed_cap_keeps_the_direction() -> None:
    config = CartesianConfig(max_linear_speed=0.3, max_angular_speed=0.2, max_tcp_speed=0.4, deadband=0.0)
    result = CartesianMode(config).step([1.0, 1.0, 1.0, 0.0, 1.0, 0.0], np.zeros(5))
    expected_scale = 0.4 / (0.3 * math.sqrt(3.0))
    assert result.speed_scale == pytest.approx(expected_scale, abs=MAP_TOL)
    assert np.linalg.norm(result.xdot[:3]) == pytest.approx(0.4, abs=MAP_TOL)
    np.testing.assert_allclose(result.xdot[:3] / np.linalg.norm(result.xdot[:3]), np.ones(3) / math.sqrt(3.0))
    assert result.xdot[4] == pytest.approx(0.2 * expected_scale, abs=MAP_TOL)  # whole twist scaled
    below = CartesianMode(config).step([1.0, 0.0, 0.0, 0.0, 0.0, 0.0], np.zeros(5))
    assert below.speed_scale == 1.0 and below.xdot[0] == pytest.approx(0.3, abs=MAP_TOL)


# -- Cartesian: the singularity at beta = +-90 deg -----------------------------------------


@pytest.mark.parametrize("beta", [math.pi / 2, -math.pi / 2, math.pi / 2 - 1e-12, math.pi / 2 + 1e-3])
def test_at_the_singularity_rates_stay_bounded(beta: float) -> None:
    config = CartesianConfig(deadband=0.0, singular_cos_beta=0.1, singular_speed_floor=0.2)
    mode = CartesianMode(config)
    bound = 3 * config.max_angular_speed * (1 + 1 / config.singular_cos_beta)  # |alpha_dot|
    for deflection in [*np.eye(6).tolist(), [1.0] * 6, [-1.0] * 6]:
        result = mode.step(deflection, [0.0, 0.0, 0.0, 0.3, beta])
        assert result.near_singular and "singular" in result.reason and not result.rejected
        assert np.isfinite(result.xdot).all()
        assert abs(result.xdot[3]) <= bound and abs(result.xdot[4]) <= math.sqrt(3) * config.max_angular_speed
        assert result.speed_scale <= 0.2 + 0.01  # slowed to the floor near cos b = 0 (and the cap)


def test_leaving_the_singularity_stays_possible() -> None:
    """beta_dot keeps its sign and a non-zero size: the operator can tilt the jet out."""
    mode = CartesianMode(CartesianConfig(deadband=0.0))
    result = mode.step([0, 0, 0, 0, -1, 0], [0.0, 0.0, 0.0, 0.0, math.pi / 2 - 0.01])
    assert result.near_singular and result.xdot[4] < -0.1 * mode.config.max_angular_speed


def test_the_singular_band_has_no_jump_at_its_edge() -> None:
    config = CartesianConfig(deadband=0.0, singular_cos_beta=0.1)
    mode = CartesianMode(config)
    edge = math.acos(config.singular_cos_beta)
    deflection = [0.3, -0.2, 0.1, 0.5, -0.4, 0.7]
    outside = mode.step(deflection, [0, 0, 0, 0.2, edge - 1e-9])
    inside = mode.step(deflection, [0, 0, 0, 0.2, edge + 1e-9])
    assert not outside.near_singular and inside.near_singular
    np.testing.assert_allclose(inside.xdot, outside.xdot, atol=1e-6)


@PROPERTY
@given(
    deflection=st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6),
    alpha=st.floats(-10.0, 10.0),
    beta=st.floats(-10.0, 10.0),
    nozzle=st.booleans(),
)
def test_any_valid_command_gives_a_bounded_velocity(
    deflection: list[float], alpha: float, beta: float, nozzle: bool
) -> None:
    config = CartesianConfig()
    result = CartesianMode(config).step(
        deflection, [0.0, 0.0, 0.0, alpha, beta], frame=Frame.NOZZLE if nozzle else Frame.VEHICLE
    )
    assert not result.rejected and np.isfinite(result.xdot).all()
    assert np.linalg.norm(result.xdot[:3]) <= config.max_tcp_speed * (1 + 1e-12)
    omega_max = math.sqrt(3) * config.max_angular_speed
    assert abs(result.xdot[4]) <= omega_max * (1 + 1e-12)
    assert abs(result.xdot[3]) <= omega_max * (1 + 1 / config.singular_cos_beta) * (1 + 1e-12)
    assert 0.0 < result.speed_scale <= 1.0


# -- Cartesian: bad input ------------------------------------------------------------------


@pytest.mark.parametrize("field", range(6))
@pytest.mark.parametrize("bad", BAD_VALUES)
def test_cartesian_rejects_non_finite_fields_whole(field: int, bad: float) -> None:
    """safety.md case 4: NaN or inf in any command field rejects the whole command."""
    deflection = np.full(6, 0.9)
    deflection[field] = bad
    for frame in Frame:
        result = CartesianMode().step(deflection, np.zeros(5), frame=frame)
        assert result.rejected and result.status is CommandStatus.NOT_FINITE
        np.testing.assert_array_equal(result.xdot, np.zeros(5))
        np.testing.assert_array_equal(result.twist, np.zeros(6))


@pytest.mark.parametrize("field", range(5))
@pytest.mark.parametrize("bad", BAD_VALUES)
def test_cartesian_holds_on_a_non_finite_pose(field: int, bad: float) -> None:
    pose = np.zeros(5)
    pose[field] = bad
    result = CartesianMode().step(np.full(6, 0.5), pose)
    assert result.status is CommandStatus.BAD_POSE and result.rejected
    np.testing.assert_array_equal(result.xdot, np.zeros(5))


@pytest.mark.parametrize(
    ("deflection", "status"),
    [
        ([1.5, 0, 0, 0, 0, 0], CommandStatus.OUT_OF_RANGE),
        ([0, 0, 0, 0, 0, -1.0000001], CommandStatus.OUT_OF_RANGE),
        ([0.1] * 5, CommandStatus.BAD_SHAPE),
        ([0.1] * 7, CommandStatus.BAD_SHAPE),
        ("0.1 0.1 0.1 0 0 0", CommandStatus.NOT_NUMERIC),
        ([None] * 6, CommandStatus.NOT_NUMERIC),
    ],
)
def test_cartesian_rejects_bad_commands(deflection: object, status: CommandStatus) -> None:
    result = CartesianMode().step(deflection, np.zeros(5))
    assert result.status is status and result.rejected
    np.testing.assert_array_equal(result.xdot, np.zeros(5))


def test_cartesian_frame_must_be_a_frame() -> None:
    with pytest.raises(InputError, match="frame"):
        CartesianMode().step(np.zeros(6), np.zeros(5), frame="nozzle")  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("max_linear_speed", 0.0, "positive finite"),
        ("max_linear_speed", math.nan, "positive finite"),
        ("max_angular_speed", -0.1, "positive finite"),
        ("max_angular_speed", math.inf, "positive finite"),
        ("max_tcp_speed", "fast", "real number"),
        ("max_tcp_speed", True, "real number"),
        ("deadband", 1.0, "[0, 1)"),
        ("deadband", (0.1,) * 5, "six"),
        ("deadband", (0.1, 0.1, 0.1, 0.1, 0.1, -0.1), "deadband[wz]"),
        ("singular_cos_beta", 0.0, "(0, 1)"),
        ("singular_cos_beta", 1.0, "(0, 1)"),
        ("singular_speed_floor", 0.0, "(0, 1]"),
        ("singular_speed_floor", 1.2, "(0, 1]"),
    ],
)
def test_cartesian_config_is_validated(field: str, value: object, message: str) -> None:
    with pytest.raises(InputError, match=field.split("[", maxsplit=1)[0]) as err:
        CartesianConfig(**{field: value})  # type: ignore[arg-type]
    assert message in str(err.value) and "not valid" in str(err.value)
