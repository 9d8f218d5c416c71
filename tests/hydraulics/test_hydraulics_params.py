"""The `hydraulics:` section of the sc30 description: SI conversion, the design checks the
README states (valve flow vs URDF velocity limits, joint 3 starving the pump), and a
DescriptionError naming the file, the element and the value for every malformed input."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

import sprayarm
from sprayarm.hydraulics import LEVER, ROTARY, TELESCOPE, Plant, load_hydraulics
from sprayarm.hydraulics.geometry import cylinder_length, length_rate

TELESCOPE_1, TELESCOPE_2 = 2, 5


@pytest.fixture(scope="module")
def params(robot):
    return load_hydraulics(robot)


@pytest.fixture
def sc30(tmp_path, robot) -> tuple[Path, Path]:
    """Copies of sc30.urdf and sc30.yaml in tmp_path: (urdf, yaml)."""
    urdf = Path(shutil.copy(robot.urdf_path, tmp_path / "sc30.urdf"))
    assert robot.parameter_path is not None
    yaml = Path(shutil.copy(robot.parameter_path, tmp_path / "sc30.yaml"))
    return urdf, yaml


def corrupt(path: Path, old: str, new: str, *, after: str = "hydraulics:") -> None:
    """Replace the first occurrence of `old` after the marker `after` by `new`."""
    text = path.read_text(encoding="utf-8")
    start = text.index(after)
    at = text.index(old, start)
    path.write_text(text[:at] + new + text[at + len(old) :], encoding="utf-8")


def hydraulics_error(path: Path) -> sprayarm.DescriptionError:
    robot = sprayarm.load_robot(path)
    with pytest.raises(sprayarm.DescriptionError) as info:
        load_hydraulics(robot)
    return info.value


def mid_pose(robot) -> np.ndarray:
    """The design pose of the README: the middle of each joint's range."""
    return np.where(np.isfinite(robot.lower), 0.5 * (robot.lower + robot.upper), 0.0)


# -- values ----------------------------------------------------------------------------------


def test_actuator_kinds(params, robot):
    assert params.joint_names == robot.joint_names
    assert params.geometry.tolist() == [ROTARY, LEVER, TELESCOPE, LEVER, LEVER, TELESCOPE, ROTARY, ROTARY]
    assert params.cylinder.tolist() == [False, True, True, True, True, True, False, False]


def test_units_converted_to_si(params):
    """Datasheet units at the file edge, SI inside (bore 100 mm, 120 L/min, 200 bar ...)."""
    assert params.pump.max_flow_m3s == pytest.approx(160e-3 / 60, rel=1e-15)
    assert params.pump.pressure_pa == pytest.approx(200e5, rel=1e-15)
    assert params.piston_area_m2[TELESCOPE_1] == pytest.approx(math.pi / 4 * 0.100**2, rel=1e-15)
    assert params.annulus_area_m2[TELESCOPE_1] == pytest.approx(
        math.pi / 4 * (0.100**2 - 0.070**2), rel=1e-14
    )
    assert params.stroke_m[TELESCOPE_1] == pytest.approx(1.85, rel=1e-15)
    assert params.rated_flow_m3s[TELESCOPE_1] == pytest.approx(2e-3, rel=1e-15)
    assert params.rotary_displacement_m3_per_rad[0] == pytest.approx(4.4e-3, rel=1e-15)
    assert params.angle_offset_rad[1] == pytest.approx(math.radians(52), rel=1e-15)
    assert params.encoder_step[0] == pytest.approx(2 * math.pi / 16384, rel=1e-15)
    assert params.encoder_step[TELESCOPE_1] == pytest.approx(1e-4, rel=1e-15)
    assert params.encoder_noise_sigma[TELESCOPE_1] == pytest.approx(0.5e-4, rel=1e-15)
    assert np.isnan(params.piston_area_m2[0]) and np.isnan(params.rotary_displacement_m3_per_rad[1])


def test_arrays_are_read_only(params):
    with pytest.raises(ValueError, match="read-only"):
        params.rated_flow_m3s[0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        params.geometry[0] = 1


def test_velocity_limits_match_valve_flow(params, robot):
    """(a) at the design pose each valve's rated flow gives the URDF velocity limit +-3 %."""
    capacity = Plant(params).velocity_capacity(mid_pose(robot))
    np.testing.assert_allclose(capacity / robot.velocity_limits, 1.0, atol=0.03)


def test_full_valve_is_at_least_the_velocity_limit_over_the_range(params, robot):
    """Over the whole joint range full opening gives at least 98 % of the URDF limit."""
    plant = Plant(params)
    rng = np.random.default_rng(3)
    for q in rng.uniform(robot.lower, robot.upper, size=(200, robot.n_joints)):
        assert (plant.velocity_capacity(q) >= 0.98 * robot.velocity_limits).all()


def test_telescope_1_is_oil_hungry(params):
    """(b) telescope 1 at full valve takes most of the pump (> 60 %); with telescope 2 the
    pair exceeds it (paper 3.2.1: "the pump can not always deliver the needed amount")."""
    pump = params.pump.max_flow_m3s
    assert params.rated_flow_m3s[TELESCOPE_1] > 0.6 * pump
    assert params.rated_flow_m3s[TELESCOPE_1] == params.rated_flow_m3s.max()
    assert params.rated_flow_m3s[TELESCOPE_1] + params.rated_flow_m3s[TELESCOPE_2] > pump


def test_cylinders_cover_their_joint_range(params, robot):
    """The stroke covers L(upper) - L(lower); the closed length is at least the stroke;
    dL/dq keeps its sign (no dead point) over the range."""
    q = np.linspace(robot.lower, robot.upper, 201)  # (201, n)
    lengths = np.array([cylinder_length(params, row) for row in q])
    rates = np.array([length_rate(params, row) for row in q])
    cyl = params.cylinder
    travel = lengths[:, cyl].max(axis=0) - lengths[:, cyl].min(axis=0)
    assert (params.stroke_m[cyl] >= travel - 1e-12).all()
    assert (lengths[:, cyl].min(axis=0) >= params.stroke_m[cyl]).all()
    assert (rates[:, cyl] > 0.0).all()


def test_bare_urdf_and_missing_section(sc30):
    urdf, yaml = sc30
    with pytest.raises(sprayarm.DescriptionError) as info:
        load_hydraulics(sprayarm.load_robot(urdf))
    assert info.value.element == "hydraulics" and "bare URDF" in str(info.value)
    text = yaml.read_text(encoding="utf-8")
    yaml.write_text(text[: text.index("hydraulics:")], encoding="utf-8")
    err = hydraulics_error(yaml)
    assert err.element == "hydraulics" and err.file.endswith("sc30.yaml") and "missing" in str(err)


# -- malformed sections ------------------------------------------------------------------------

HYDRAULICS_CORRUPTIONS = [
    pytest.param("  pump:\n", "  colour: yellow\n  pump:\n", "hydraulics", ["'colour'"], id="unknown-key"),
    pytest.param(
        "    pressure_bar: 200\n", "", "hydraulics.pump", ["missing", "pressure_bar"], id="missing-pressure"
    ),
    pytest.param(
        "max_flow_lpm: 160",
        "max_flow_lpm: .nan",
        "hydraulics.pump.max_flow_lpm",
        ["nan", "not finite"],
        id="nan-pump-flow",
    ),
    pytest.param(
        "max_flow_lpm: 160",
        "max_flow_lpm: 0",
        "hydraulics.pump.max_flow_lpm",
        ["0", "greater than 0"],
        id="zero-pump-flow",
    ),
    pytest.param(
        "    nozzle_tilt:\n",
        "    elbow:\n      kind: rotary\n    nozzle_tilt:\n",
        "hydraulics.actuators",
        ["'elbow'"],
        id="unknown-joint",
    ),
    pytest.param(
        "    nozzle_tilt:\n",
        "    nozzle_circling:\n      kind: rotary\n    nozzle_tilt:\n",
        "hydraulics.actuators",
        ["'nozzle_circling'", "joint 9"],
        id="joint-9",
    ),
    pytest.param(
        "    head_rotation:\n      kind: rotary\n      displacement_cm3_per_rad: 415\n"
        "      valve: {rated_flow_lpm: 15, deadband: 0.10, saturation: 1.0, time_constant_s: 0.05}\n"
        "      encoder: {counts_per_rev: 16384, noise_sigma_counts: 0.5}\n",
        "",
        "hydraulics.actuators",
        ["no actuator", "head_rotation"],
        id="missing-actuator",
    ),
    pytest.param(
        "kind: rotary",
        "kind: piston",
        "hydraulics.actuators.boom_slew.kind",
        ["'piston'", "'cylinder', 'rotary'"],
        id="unknown-kind",
    ),
    pytest.param(
        "bore_mm: 140",
        "bore_mm: -140",
        "hydraulics.actuators.main_boom_lift.bore_mm",
        ["-140", "outside"],
        id="negative-bore",
    ),
    pytest.param(
        "rod_mm: 70",
        "rod_mm: 100",
        "hydraulics.actuators.telescope_1.rod_mm",
        ["100", "less than bore_mm 100"],
        id="rod-equal-bore",
    ),
    pytest.param(
        "bore_mm: 63",
        "bore_mm: 63\n      bore_in: 2.5",
        "hydraulics.actuators.telescope_2",
        ["'bore_in'"],
        id="wrong-unit-key",
    ),
    pytest.param(
        "stroke_mm: 710",
        "stroke_mm: 600",
        "hydraulics.actuators.main_boom_lift.stroke_mm",
        ["600", "707.1 mm"],
        id="stroke-too-short",
    ),
    pytest.param(
        "stroke_mm: 1850",
        "stroke_mm: 1850e3",
        "hydraulics.actuators.telescope_1.stroke_mm",
        ["1850e3"],
        id="stroke-in-micrometres",
    ),
    pytest.param(
        "telescope: {length_at_zero_m: 2.25}",
        "telescope: {length_at_zero_m: 1.5}",
        "hydraulics.actuators.telescope_1.telescope",
        ["closed pin-to-pin length 1500.0 mm", "1850"],
        id="closed-length-below-stroke",
    ),
    pytest.param(
        "angle_offset_deg: 52",
        "angle_offset_deg: 5",
        "hydraulics.actuators.main_boom_lift.lever.angle_offset_deg",
        ["5", "[-15.0, 75.0] deg", "dead"],
        id="lever-through-dead-point",
    ),
    pytest.param(
        "angle_offset_deg: 80",
        "angle_offset_deg: 130",
        "hydraulics.actuators.outer_boom_swing.lever.angle_offset_deg",
        ["130", "[85.0, 175.0] deg"],
        id="lever-near-180",
    ),
    pytest.param(
        "rod_pivot_m: 0.30",
        "rod_pivot_m: 0",
        "hydraulics.actuators.knuckle_lift.lever.rod_pivot_m",
        ["0", "greater than 0"],
        id="zero-pivot",
    ),
    pytest.param(
        "lever: {base_pivot_m: 1.00, rod_pivot_m: 0.25, angle_offset_deg: 80}",
        "lever: {base_pivot_m: 1.00, rod_pivot_m: 0.25}",
        "hydraulics.actuators.outer_boom_swing.lever",
        ["missing", "angle_offset_deg"],
        id="lever-missing-offset",
    ),
    pytest.param(
        "telescope: {length_at_zero_m: 2.25}",
        "lever: {base_pivot_m: 1.0, rod_pivot_m: 0.3, angle_offset_deg: 60}",
        "hydraulics.actuators.telescope_1.lever",
        ["prismatic", "'telescope:'"],
        id="lever-on-prismatic",
    ),
    pytest.param(
        "    telescope_1:\n      kind: cylinder",
        "    telescope_1:\n      kind: rotary\n      displacement_cm3_per_rad: 100\n      x_kind: cylinder",
        "hydraulics.actuators.telescope_1",
        ["unknown", "'x_kind'"],
        id="rotary-with-cylinder-keys",
    ),
    pytest.param(
        "rated_flow_lpm: 120",
        "rated_flow_lpm: nan",
        "hydraulics.actuators.telescope_1.valve.rated_flow_lpm",
        ["'nan'", "not finite"],
        id="nan-rated-flow",
    ),
    pytest.param(
        "rated_flow_lpm: 40, deadband: 0.10",
        "rated_flow_lpm: 40, deadband: 10",
        "hydraulics.actuators.boom_slew.valve.deadband",
        ["10", "outside [0.0, 0.5]"],
        id="deadband-in-percent",
    ),
    pytest.param(
        "rated_flow_lpm: 40, deadband: 0.10, saturation: 1.0",
        "rated_flow_lpm: 40, deadband: 0.10, saturation: 0.05",
        "hydraulics.actuators.boom_slew.valve.saturation",
        ["0.05", "greater than the deadband 0.1"],
        id="saturation-below-deadband",
    ),
    pytest.param(
        "rated_flow_lpm: 40, deadband: 0.10, saturation: 1.0, time_constant_s: 0.05",
        "rated_flow_lpm: 40, deadband: 0.10, saturation: 1.0, time_constant_s: 50",
        "hydraulics.actuators.boom_slew.valve.time_constant_s",
        ["50", "outside"],
        id="time-constant-in-ms",
    ),
    pytest.param(
        "rated_flow_lpm: 40, deadband: 0.10, saturation: 1.0, time_constant_s: 0.05}",
        "rated_flow_lpm: 40, deadband: 0.10, saturation: 1.0}",
        "hydraulics.actuators.boom_slew.valve",
        ["missing", "time_constant_s"],
        id="valve-missing-field",
    ),
    pytest.param(
        "encoder: {counts_per_m: 10000",
        "encoder: {counts_per_rev: 10000",
        "hydraulics.actuators.telescope_1.encoder.counts_per_rev",
        ["prismatic", "counts_per_m"],
        id="encoder-counts-per-rev-on-prismatic",
    ),
    pytest.param(
        "encoder: {counts_per_rev: 16384, noise_sigma_counts: 0.5}",
        "encoder: {counts_per_rev: 16384, noise_sigma_counts: -1}",
        "hydraulics.actuators.boom_slew.encoder.noise_sigma_counts",
        ["-1", "outside"],
        id="negative-noise",
    ),
]


@pytest.mark.parametrize(("old", "new", "element", "expected"), HYDRAULICS_CORRUPTIONS)
def test_malformed_hydraulics(sc30, old, new, element, expected):
    """A corrupted `hydraulics:` section raises DescriptionError naming the file, the
    element and the value."""
    _, yaml = sc30
    corrupt(yaml, old, new)
    err = hydraulics_error(yaml)
    assert err.file.endswith("sc30.yaml")
    assert err.element == element
    message = str(err)
    for part in expected:
        assert part in message, message


def test_actuators_not_a_mapping(sc30):
    _, yaml = sc30
    text = yaml.read_text(encoding="utf-8")
    yaml.write_text(text[: text.index("  actuators:")] + "  actuators: [boom_slew]\n", encoding="utf-8")
    err = hydraulics_error(yaml)
    assert err.element == "hydraulics.actuators"
    assert "expected joint: actuator pairs, got ['boom_slew']" in str(err)


def test_robot_without_hydraulics_still_loads(sc30):
    """The kinematics do not need the section: a broken one fails only load_hydraulics."""
    _, yaml = sc30
    corrupt(yaml, "bore_mm: 140", "bore_mm: -140")
    robot = sprayarm.load_robot(yaml)
    assert robot.n_joints == 8


def test_every_key_is_documented(robot):
    """Every key of the `hydraulics:` section is named in the README's Hydraulics section."""
    import yaml

    assert robot.parameter_path is not None
    section = yaml.safe_load(robot.parameter_path.read_text(encoding="utf-8"))["hydraulics"]
    keys: set[str] = set()

    def collect(node):
        for key, value in node.items():
            if key not in robot.joint_names:
                keys.add(key)
            if isinstance(value, dict):
                collect(value)

    collect(section)
    readme = (robot.parameter_path.parent / "README.md").read_text(encoding="utf-8")
    documented = readme[readme.index("## Hydraulics") :]
    missing = sorted(key for key in keys if f"`{key}" not in documented and f".{key}`" not in documented)
    assert not missing, f"keys not in README.md ## Hydraulics: {missing}"
