"""Loading robot descriptions: the sc30 parameter values (paper eqs. 3-5, 14, 15) and a
DescriptionError naming the file, the element and the value for every malformed input."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

import sprayarm

J = {  # joint index of each URDF joint name, q1..q8
    name: i
    for i, name in enumerate(
        [
            "boom_slew",
            "main_boom_lift",
            "telescope_1",
            "knuckle_lift",
            "outer_boom_swing",
            "telescope_2",
            "head_rotation",
            "nozzle_tilt",
        ]
    )
}


@pytest.fixture
def sc30(tmp_path, robot) -> tuple[Path, Path]:
    """Copies of sc30.urdf and sc30.yaml in tmp_path: (urdf, yaml)."""
    urdf = Path(shutil.copy(robot.urdf_path, tmp_path / "sc30.urdf"))
    assert robot.parameter_path is not None
    yaml = Path(shutil.copy(robot.parameter_path, tmp_path / "sc30.yaml"))
    return urdf, yaml


def corrupt(path: Path, old: str, new: str) -> None:
    """Replace the one occurrence of `old` in the file by `new`."""
    text = path.read_text(encoding="utf-8")
    assert text.count(old) == 1, f"{old!r} occurs {text.count(old)} times in {path.name}"
    path.write_text(text.replace(old, new), encoding="utf-8")


def load_error(path: Path) -> sprayarm.DescriptionError:
    """The DescriptionError of loading path (fails the test when none is raised)."""
    with pytest.raises(sprayarm.DescriptionError) as info:
        sprayarm.load_robot(path)
    return info.value


# -- the sc30 parameter values -------------------------------------------------------------


def test_joint_names_in_chain_order(robot):
    """The 8 kinematic joints q1..q8 are the URDF joints in chain order, joint 9 excluded."""
    assert robot.joint_names == tuple(J)
    assert robot.chain.excluded_joints == ("nozzle_circling",)
    assert robot.circling is not None
    assert robot.circling.joint == "nozzle_circling"


def test_limits(robot):
    """Position and velocity limits as in sc30.urdf (SI units)."""
    deg = np.pi / 180
    np.testing.assert_allclose(
        robot.lower, [-90 * deg, -20 * deg, 0, -30 * deg, -45 * deg, 0, -np.pi, -90 * deg]
    )
    np.testing.assert_allclose(
        robot.upper, [90 * deg, 70 * deg, 1.85, 60 * deg, 45 * deg, 3.0, np.pi, 90 * deg]
    )
    np.testing.assert_allclose(robot.velocity_limits, [0.15, 0.12, 0.25, 0.20, 0.20, 0.35, 0.6, 0.6])
    np.testing.assert_array_equal(robot.prismatic, [False, False, True, False, False, True, False, False])


def test_oil_weights(robot):
    """W = diag(37, 78, 100, 39, 25, 25, 12, 9) in joint order (paper eq. 14)."""
    np.testing.assert_array_equal(robot.redundancy.weights, [37, 78, 100, 39, 25, 25, 12, 9])


def test_static_constraints(robot):
    """Static constraints: eq. 3 q5 + q1/3 = 0, eq. 4 q4 - (1 + q2)/6 = 0, eq. 5 hold q3."""
    eq3, eq4, eq5 = robot.redundancy.static_constraints
    expected3 = np.zeros(8)
    expected3[[J["outer_boom_swing"], J["boom_slew"]]] = 1.0, 1.0 / 3.0
    np.testing.assert_allclose(eq3.coefficients, expected3, rtol=0, atol=1e-15)
    assert eq3.constant == 0.0
    expected4 = np.zeros(8)
    expected4[[J["knuckle_lift"], J["main_boom_lift"]]] = 1.0, -1.0 / 6.0
    np.testing.assert_allclose(eq4.coefficients, expected4, rtol=0, atol=1e-15)
    assert eq4.constant == pytest.approx(-1.0 / 6.0, abs=1e-15)
    assert eq5.hold_joint == J["telescope_1"]
    np.testing.assert_array_equal(eq5.coefficients, np.eye(8)[J["telescope_1"]])
    assert all(c.hold_joint == -1 for c in (eq3, eq4))


def test_nullspace_constraints(robot):
    """Null-space constraints: eqs. 3 and 4 driven by q1 and q2, eq. 15 q6/3 - q3/1.85 = 0
    driven by q3; gains 1/s; task feedback gain 5/s."""
    eq3, eq4, eq15 = robot.redundancy.nullspace_constraints
    static3, static4, _ = robot.redundancy.static_constraints
    np.testing.assert_array_equal(eq3.coefficients, static3.coefficients)
    np.testing.assert_array_equal(eq4.coefficients, static4.coefficients)
    assert eq4.constant == static4.constant
    expected15 = np.zeros(8)
    expected15[[J["telescope_2"], J["telescope_1"]]] = 1.0 / 3.0, -1.0 / 1.85
    np.testing.assert_allclose(eq15.coefficients, expected15, rtol=0, atol=1e-15)
    assert eq15.constant == 0.0
    assert [c.drive_joint for c in (eq3, eq4, eq15)] == [
        J["boom_slew"],
        J["main_boom_lift"],
        J["telescope_1"],
    ]
    assert [c.gain for c in (eq3, eq4, eq15)] == [1.0, 1.0, 1.0]
    assert robot.redundancy.task_feedback_gain == 5.0


def test_nozzle_circling_parameters(robot):
    """Joint 9 circles at 1 Hz with a 6.5 deg cone half angle."""
    assert robot.circling is not None
    assert robot.circling.frequency_hz == 1.0
    assert robot.circling.cone_half_angle_deg == 6.5


def test_load_from_directory_and_yaml(sc30, robot):
    """A directory with one .yaml loads the same robot as the .yaml itself."""
    _, yaml = sc30
    q = np.linspace(0.1, 0.8, 8)
    for arm in (sprayarm.load_robot(yaml), sprayarm.load_robot(yaml.parent)):
        assert arm.name == "sc30"
        assert arm.joint_names == robot.joint_names
        np.testing.assert_array_equal(arm.forward(q), robot.forward(q))
        np.testing.assert_array_equal(arm.redundancy.weights, robot.redundancy.weights)


# -- malformed descriptions ---------------------------------------------------------------


def test_description_error_is_a_value_error():
    """DescriptionError is a ValueError and keeps file, element and problem."""
    err = sprayarm.DescriptionError("a.urdf", "joint 'x'", "broken")
    assert isinstance(err, ValueError)
    assert (err.file, err.element, err.problem) == ("a.urdf", "joint 'x'", "broken")
    assert str(err) == "a.urdf: joint 'x': broken"


def test_missing_parameter_file(tmp_path):
    """A parameter file that does not exist: the error names it."""
    err = load_error(tmp_path / "nowhere.yaml")
    assert err.file.endswith("nowhere.yaml")
    assert "does not exist" in str(err)


def test_missing_urdf(sc30):
    """The URDF named by the parameter file does not exist: the error names the URDF."""
    urdf, yaml = sc30
    urdf.unlink()
    err = load_error(yaml)
    assert err.file.endswith("sc30.urdf")
    assert "does not exist" in str(err)


def test_directory_with_two_parameter_files(sc30):
    """A directory holding two .yaml files is ambiguous."""
    _, yaml = sc30
    shutil.copy(yaml, yaml.parent / "other.yaml")
    err = load_error(yaml.parent)
    assert err.element == "directory"
    assert "found 2" in str(err)


URDF_CORRUPTIONS = [
    pytest.param('<robot name="sc30">', '<robot name="sc30"', ["XML"], id="invalid-xml"),
    pytest.param(
        '<joint name="knuckle_lift" type="revolute">',
        '<joint name="knuckle_lift" type="planar">',
        ["joint 'knuckle_lift'", "'planar'"],
        id="planar-joint",
    ),
    pytest.param(
        '<limit lower="-0.5235987755982988" upper="1.0471975511965976" velocity="0.20" effort="1e6"/>',
        "",
        ["joint 'knuckle_lift'", "<limit"],
        id="revolute-without-limit",
    ),
    pytest.param(
        '<limit lower="0.0" upper="1.85"',
        '<limit lower="2.0" upper="1.85"',
        ["joint 'telescope_1' <limit>", "lower 2.0", "upper 1.85"],
        id="lower-above-upper",
    ),
    pytest.param(
        '<axis xyz="0 1 0"/>',
        '<axis xyz="0 0 0"/>',
        ["joint 'nozzle_tilt' <axis xyz>", "zero vector"],
        id="zero-axis",
    ),
    pytest.param(
        '<origin xyz="0.5 0 2.2"',
        '<origin xyz="a b c"',
        ["joint 'main_boom_lift' <origin xyz>", "'a b c'"],
        id="non-numeric-origin",
    ),
    pytest.param(
        '<origin xyz="2.5 0 0"',
        '<origin xyz="2.5 nan 0"',
        ["joint 'telescope_2' <origin xyz>", "'2.5 nan 0'", "finite"],
        id="nan-origin",
    ),
    pytest.param(
        '<origin xyz="0.4 0 0" rpy="0 0 0"/>',
        '<origin xyz="0.4 0 0" rpy="0 0"/>',
        ["joint 'nozzle_tilt' <origin rpy>", "expected 3 numbers", "'0 0'"],
        id="two-number-rpy",
    ),
]


@pytest.mark.parametrize(("old", "new", "expected"), URDF_CORRUPTIONS)
def test_malformed_urdf(sc30, old, new, expected):
    """A corrupted sc30.urdf raises DescriptionError naming the URDF, element and value."""
    urdf, yaml = sc30
    corrupt(urdf, old, new)
    err = load_error(yaml)
    assert err.file.endswith("sc30.urdf")
    message = str(err)
    assert "sc30.urdf" in message
    for part in expected:
        assert part in message


YAML_CORRUPTIONS = [
    pytest.param(
        "urdf: sc30.urdf\n", "urdf: sc30.urdf\ncolour: yellow\n", ["top level", "colour"], id="unknown-key"
    ),
    pytest.param(
        "    nozzle_tilt: 9\n",
        "    nozzle_tilt: 9\n    elbow: 5\n",
        ["redundancy.weights", "'elbow'"],
        id="unknown-joint-weight",
    ),
    pytest.param("    head_rotation: 12\n", "", ["redundancy.weights", "head_rotation"], id="missing-weight"),
    pytest.param(
        "    telescope_2: 25\n",
        "    telescope_2: nan\n",
        ["redundancy.weights.telescope_2", "'nan'", "not finite"],
        id="nan-weight",
    ),
    pytest.param(
        "    telescope_2: 25\n",
        "    telescope_2: .nan\n",
        ["redundancy.weights.telescope_2", "nan", "not finite"],
        id="yaml-nan-weight",
    ),
    pytest.param(
        "    boom_slew: 37\n",
        "    boom_slew: -37\n",
        ["redundancy.weights.boom_slew", "-37", "outside"],
        id="negative-weight",
    ),
    pytest.param(
        "format: sprayarm-description/1",
        "format: sprayarm-description/2",
        ["format", "'sprayarm-description/2'"],
        id="wrong-format",
    ),
    pytest.param(
        "hold: telescope_1",
        "hold: telescope_3",
        ["redundancy.static_constraints[2].hold", "'telescope_3'"],
        id="hold-unknown-joint",
    ),
    pytest.param(
        '{telescope_2: "1/3", telescope_1: "-1/1.85"}',
        '{nozzle_circling: "1/3", telescope_1: "-1/1.85"}',
        ["redundancy.nullspace_constraints[2].coefficients", "'nozzle_circling'"],
        id="constraint-on-circling-joint",
    ),
    pytest.param(  # eq. 15 replaced by twice eq. 3
        '{telescope_2: "1/3", telescope_1: "-1/1.85"}\n      constant: 0\n      drive: telescope_1',
        '{outer_boom_swing: 2, boom_slew: "2/3"}\n      constant: 0\n      drive: boom_slew',
        ["redundancy.nullspace_constraints", "linearly dependent"],
        id="dependent-constraints",
    ),
    pytest.param(
        "drive: telescope_1",
        "drive: head_rotation",
        ["redundancy.nullspace_constraints[2].drive", "'head_rotation'", "does not appear"],
        id="drive-not-in-constraint",
    ),
    pytest.param("name: sc30\n", "name: [sc30\n", ["YAML"], id="invalid-yaml"),
]


@pytest.mark.parametrize(("old", "new", "expected"), YAML_CORRUPTIONS)
def test_malformed_parameter_file(sc30, old, new, expected):
    """A corrupted sc30.yaml raises DescriptionError naming the file, element and value."""
    _, yaml = sc30
    corrupt(yaml, old, new)
    err = load_error(yaml)
    assert err.file.endswith("sc30.yaml")
    message = str(err)
    assert "sc30.yaml" in message
    for part in expected:
        assert part in message


def test_cyclic_urdf_is_rejected(tmp_path):
    """A URDF whose links form a loop below the tip is not a chain: an error, not a hang."""
    urdf = tmp_path / "loop.urdf"
    joint = (
        '<joint name="{0}" type="revolute"><parent link="{1}"/><child link="{2}"/>'
        '<axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="1" effort="1"/></joint>'
    )
    urdf.write_text(
        '<robot name="loop"><link name="base"/><link name="b"/><link name="c"/><link name="d"/>'
        + joint.format("j1", "base", "d")
        + joint.format("j2", "b", "c")
        + joint.format("j3", "c", "b")
        + "</robot>",
        encoding="utf-8",
    )
    params = tmp_path / "loop.yaml"
    params.write_text(
        "format: sprayarm-description/1\nurdf: loop.urdf\nbase_link: base\ntip_link: c\n"
        "redundancy:\n  weights: {j2: 1, j3: 1}\n",
        encoding="utf-8",
    )
    err = load_error(params)
    assert "loop.urdf" in str(err)
    assert "'c'" in str(err)


def test_a_description_folder_with_a_site_file_beside_loads() -> None:
    """descriptions/sc30 holds sc30.yaml and a site file (site.yaml): the folder loads the
    description, the file that declares its format."""
    from sprayarm.robot.model import descriptions_dir

    folder = descriptions_dir() / "sc30"
    assert len(list(folder.glob("*.yaml"))) >= 2
    assert sprayarm.load_robot(folder).joint_names == sprayarm.load_robot().joint_names


def test_a_parameter_file_is_parsed_once_while_its_text_is_unchanged(sc30, monkeypatch) -> None:
    """load_robot and load_hydraulics read the same file: parsed once, and again when its
    text changes (the change is seen)."""
    from sprayarm.hydraulics import load_hydraulics
    from sprayarm.robot import description

    _, yaml = sc30
    parses: list[Path] = []
    parse = description._parse_yaml

    def counted(path: Path, text: str) -> object:
        parses.append(path)
        return parse(path, text)

    monkeypatch.setattr(description, "_parse_yaml", counted)
    robot = sprayarm.load_robot(yaml)
    load_hydraulics(robot)
    sprayarm.load_robot(yaml)
    assert parses == [yaml]
    assert robot.redundancy.weights[0] == 37.0
    corrupt(yaml, "boom_slew: 37", "boom_slew: 38")
    assert sprayarm.load_robot(yaml).redundancy.weights[0] == 38.0
    assert parses == [yaml, yaml]
