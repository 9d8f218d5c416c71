"""Scenario files: every shipped file loads; bad files name the line and the field."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sprayarm.errors import ScenarioError, UnitError
from sprayarm.plan import paths as trajectory
from sprayarm.sim.scenario import ArcPath, LinePath, RasterPath, Scenario, load_scenario
from sprayarm.units import parse_quantity

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"

GOOD = """format: sprayarm-scenario/1
name: test
method: constrained
control_rate: 500 Hz
trajectory:
  kind: arc
  station: 8 m
  from: -30 deg
  to: 30 deg
  stand_off: 1500 mm
  speed: 18 m/min
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "scenario.yaml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.yaml")), ids=lambda p: p.stem)
def test_shipped_scenarios_load(path: Path) -> None:
    """Each file in scenarios/ loads and makes a path table with a length; an area or
    automatic scenario is planned from a scan instead (tests/test_area_run.py) and says so."""
    scenario = load_scenario(path)
    if scenario.trajectory.kind in ("area", "automatic"):
        with pytest.raises(ScenarioError, match="planned from a scan"):
            scenario.path_table()
        return
    table = scenario.path_table()
    assert table.x.shape == table.dxds.shape == (len(table.s), 5)
    if scenario.trajectory.kind == "stream":  # the Cartesian mode's stand-in: the start, held
        assert table.duration_s > 5.0 and table.length_m == 0.0
        return
    assert table.length_m > 0.5


def test_units_are_converted_to_si(tmp_path: Path) -> None:
    """mm, deg, m/min and Hz arrive in SI."""
    scenario = load_scenario(write(tmp_path, GOOD))
    assert scenario.method == "constrained"
    assert scenario.control_rate_hz == 500.0
    assert isinstance(scenario.trajectory, ArcPath)
    assert scenario.trajectory.stand_off_m == pytest.approx(1.5)
    assert scenario.trajectory.speed_m_s == pytest.approx(0.3)
    assert scenario.trajectory.from_rad == pytest.approx(math.radians(-30))


@pytest.mark.parametrize(
    ("old", "new", "line", "field", "problem"),
    [
        ("method: constrained", "methd: constrained", 3, "methd", "unknown key"),
        ("  speed: 18 m/min", "  speed: 18 deg", 11, "trajectory.speed", "not valid for a speed"),
        ("  speed: 18 m/min", "  speed: 18", 11, "trajectory.speed", "has no unit"),
        ("  stand_off: 1500 mm\n", "", 6, "trajectory", "missing field(s): stand_off"),
        ("control_rate: 500 Hz", "control_rate: 500 m", 4, "control_rate", "not valid for a frequency"),
        ("  kind: arc", "  kind: spiral", 6, "trajectory.kind", "valid: line, arc, raster"),
        ("  from: -30 deg", "  from: .nan deg", 8, "trajectory.from", "not 'number unit'"),
        ("method: constrained", "method: fast", 3, "method", "valid: nullspace, constrained"),
        ("control_rate: 500 Hz", "control_rate: 5 Hz", 4, "control_rate: 5 Hz", "is not valid; expected"),
    ],
)
def test_bad_files_name_line_and_field(
    tmp_path: Path, old: str, new: str, line: int, field: str, problem: str
) -> None:
    """An unknown key, a wrong or missing unit, a missing field: file, line, field, problem."""
    assert old in GOOD
    path = write(tmp_path, GOOD.replace(old, new))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert str(path) in message
    if line:
        assert f"line {line}:" in message
    assert field in message
    assert problem in message


def test_missing_and_broken_files(tmp_path: Path) -> None:
    """A missing file and invalid YAML raise ScenarioError naming the file."""
    with pytest.raises(ScenarioError, match="does not exist"):
        load_scenario(tmp_path / "none.yaml")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenario(write(tmp_path, "format: [unclosed\n"))


def test_quantities() -> None:
    """parse_quantity converts and refuses bare numbers, wrong units, non-finite values."""
    assert parse_quantity("60 deg", "angle") == pytest.approx(math.pi / 3)
    assert parse_quantity("1.5e3 mm", "length") == pytest.approx(1.5)
    for bad in ("60", 60, "60 m", "inf deg", "deg", True, None):
        with pytest.raises(UnitError):
            parse_quantity(bad, "angle")


def test_python_scenarios_equal_files(tmp_path: Path) -> None:
    """A Scenario built in Python is the same as the file that says the same."""
    built = Scenario(
        name="test",
        method="constrained",
        control_rate_hz=500.0,
        trajectory=ArcPath(
            station_m=8.0, from_rad=math.radians(-30), to_rad=math.radians(30), stand_off_m=1.5, speed_m_s=0.3
        ),
    )
    loaded = load_scenario(write(tmp_path, GOOD))
    for key, value in vars(built.trajectory).items():
        assert getattr(loaded.trajectory, key) == (
            pytest.approx(value) if isinstance(value, float) else value
        )
    assert (loaded.method, loaded.control_rate_hz) == (built.method, built.control_rate_hz)
    np.testing.assert_allclose(loaded.path_table().x, built.path_table().x, atol=1e-12)


def test_paths_have_the_nominal_speed_and_start_and_end_at_rest() -> None:
    """Line, arc and raster tables: |dp/ds| is the speed between the ramps, zero at the
    ends; each leg takes length / speed plus one ramp time (a raster stops at corners)."""
    wall = trajectory.Wall()
    tables = [
        (trajectory.line(np.array([7, 0, 5, 0, 0.0]), np.array([9, 1, 5, 0.2, 0.0]), 0.4), 1),
        (trajectory.arc(wall, 8.0, -0.5, 0.5, 1.5, 0.4), 1),
        (trajectory.raster(wall, 7.0, 9.0, 1.4, 1.0, 0.25, 1.5, 0.4), 0),
    ]
    for table, legs in tables:
        speed = np.linalg.norm(table.dxds[:, :3], axis=1)
        assert np.median(speed) == pytest.approx(0.4, rel=1e-3)
        assert speed.max() <= 0.4 * (1 + 1e-3)
        assert speed[0] < 1e-3 and speed[-1] < 1e-3
        if legs:
            assert table.duration_s == pytest.approx(
                table.length_m / 0.4 + trajectory.ramp_time(0.4), rel=2e-3
            )


def test_bad_path_parameters() -> None:
    """Zero length, non-positive speed or spacing raise InputError naming the value."""
    wall = trajectory.Wall()
    with pytest.raises(ValueError, match="speed"):
        trajectory.arc(wall, 8.0, 0.0, 1.0, 1.5, 0.0)
    with pytest.raises(ValueError, match="length"):
        trajectory.line(np.zeros(5), np.zeros(5), 0.3)
    with pytest.raises(ValueError, match="spacing"):
        trajectory.raster(wall, 7.0, 9.0, 1.4, 1.0, -0.1, 1.5, 0.3)
    assert LinePath and RasterPath  # the public path types


# -- bad files: always a ScenarioError "FILE: line N: FIELD: VALUE is not valid; ..." ----

AREA = (SCENARIOS / "auto-spray-t10.5.yaml").read_text(encoding="utf-8")


def line_of(path: Path, text: str) -> int:
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if text in line:
            return number
    raise AssertionError(f"{text!r} not in {path}")


def scenario_error(path: Path) -> str:
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    return str(info.value)


@pytest.mark.parametrize(
    ("base", "old", "new", "message"),
    [
        # 400-digit integers were an OverflowError
        (
            GOOD,
            "",
            "seed: " + "9" * 400,
            "seed: 999999999999999999999999999999...999999999999999 (400 characters)"
            " is not valid; expected a whole number from 0 to 9223372036854775807",
        ),
        (GOOD, "", "plant_substeps: " + "9" * 400, "plant_substeps: 999999999999999999999999999999..."),
        (AREA, "seed: 3}", "seed: " + "9" * 400 + "}", "tunnel.roughness.seed: 9999999999999"),
        # seed: -1 was a ValueError of NumPy when the run started
        (
            GOOD,
            "",
            "seed: -1",
            "seed: -1 is not valid; expected a whole number from 0 to 9223372036854775807",
        ),
        (GOOD, "", "seed: 1.5", "seed: 1.5 is not valid; expected a whole number"),
        (GOOD, "", "seed: true", "seed: true is not valid; expected a whole number"),
        (
            GOOD,
            "",
            "plant_substeps: 0",
            "plant_substeps: 0 is not valid; expected a whole number from 1 to 1000",
        ),
        # range errors named the internal name, without the line
        (GOOD, "", "settle: -1 s", "settle: -1 s is not valid; expected a time from 0 to 3600 s"),
        (GOOD, "", "servo_gain: 1e4", "servo_gain: 1e4 is not valid; expected a number from 0 to 1000"),
        (GOOD, "", "servo_gain: yes", "servo_gain: yes is not valid; expected a number from 0 to 1000"),
        (
            GOOD,
            "",
            "start: {q3: 500 m}",
            "start.q3: 500 m is not valid; expected a length from -100 to 100 m",
        ),
        (
            GOOD,
            "",
            "wall: {radius: 0 m}",
            "wall.radius: 0 m is not valid; expected a length from 0.5 to 100 m",
        ),
        (
            GOOD,
            "",
            "events:\n  - {at: -2 s, do: reset}",
            "events[0].at: -2 s is not valid; expected a time >= 0 s",
        ),
        (
            GOOD,
            "",
            "events:\n  - {at: 2 s, do: [reset]}",
            "events[0].do: a list is not valid; expected a single",
        ),
        (
            GOOD,
            "",
            "events: {at: 2 s}",
            "events: a mapping is not valid; expected a list of {at: time, do: action}",
        ),
        # the path's own checks (speed: -0.3 m/s named no file and no line)
        (
            GOOD,
            "  speed: 18 m/min",
            "  speed: -0.3 m/s",
            "trajectory.speed: -0.3 m/s is not valid; expected a speed > 0 and <= 5 m/s",
        ),
        (
            GOOD,
            "  speed: 18 m/min",
            "  speed: 1e-6 m/s",
            "trajectory: the arc would take about 3.93e+06 s; expected at most 3600 s",
        ),
        (
            GOOD,
            "  to: 30 deg",
            "  to: -30 deg",
            "trajectory.to: -30 deg is not valid; expected an angle other",
        ),
        (
            GOOD,
            "  stand_off: 1500 mm",
            "  stand_off: 5.25 m",
            "trajectory.stand_off: 5.25 m is not valid; expected less than the wall radius (5.25 m)",
        ),
        (
            GOOD,
            "  station: 8 m",
            "  station: 1e300 m",
            "trajectory.station: 1e300 m is not valid; expected a length",
        ),
        (
            AREA,
            "thickness: 100 mm",
            "thickness: 5 m",
            "trajectory.thickness: 5 m is not valid; expected a thickness from 1 to 1000 mm",
        ),
        (
            AREA,
            "station_to: 9 m",
            "station_to: 6 m",
            "trajectory.station_to: 6 m is not valid; expected more than trajectory.station_from (7 m)",
        ),
        (
            AREA,
            "flow: 20 m3/h",
            "flow: 2000 m3/h",
            "trajectory.flow: 2000 m3/h is not valid; expected a flow from 0.036 to 360 m3/h",
        ),
        (
            AREA,
            "dust_dropout: 0.02",
            "dust_dropout: 1.5",
            "trajectory.scan.dust_dropout: 1.5 is not valid; expected a number from 0 to 0.9",
        ),
        (
            AREA,
            "rms: 100 mm",
            "rms: 3 m",
            "tunnel.roughness.rms: 3 m is not valid; expected a length from 0 to 2 m",
        ),
        (
            AREA,
            "stations: {from: 0 m, to: 16 m}",
            "stations: {from: 0 m, to: 0 m}",
            "tunnel.stations.to: 0 m is not valid; expected at least 0.1 m beyond tunnel.stations.from (0 m)",
        ),
        (AREA, "mesh_spacing: 0.1 m", "mesh_spacing: 1 mm", "tunnel.mesh_spacing: 1 mm is not valid"),
        # internal names and Python lists in messages
        (
            AREA,
            "profile: T10.5",
            "profile: T99",
            "tunnel.profile: T99 is not valid; valid: T8.5, T9.5, T10.5, T12.5, T14.0",
        ),
        (
            AREA,
            "profile: T10.5",
            "profile: {kind: circular, diameter: 10 m, centre_height: 6 m}",
            "tunnel.profile.centre_height: 6 m is not valid; expected less than half the diameter",
        ),
        # files named by the scenario
        (GOOD, "", "robot: nowhere.yaml", "robot: nowhere.yaml is not valid: "),
        (
            GOOD,
            "",
            "robot: " + "r" * 5000,
            "robot: rrrrrrrrrrrrrrrrrrrrrrrrrrrrrr...rrrrrrrrrrrrrrr (5000 characters)"
            " is not valid; expected sc30 or a robot description",
        ),
    ],
)
def test_bad_values_name_the_file_line_field_and_value(
    tmp_path: Path, base: str, old: str, new: str, message: str
) -> None:
    text = base + new + "\n" if not old else base.replace(old, new)
    assert text != base
    path = write(tmp_path, text)
    error = scenario_error(path)
    # the line of the value: the last line written, or the trajectory for its duration
    line = line_of(
        path, "kind:" if message.startswith("trajectory: the") else new.splitlines()[-1].strip()[:60]
    )
    assert error.startswith(f"{path}: line {line}: {message}"), error
    assert len(error) < 500


def test_a_400_digit_number_with_a_unit(tmp_path: Path) -> None:
    error = scenario_error(write(tmp_path, GOOD.replace("  station: 8 m", "  station: " + "9" * 400 + " m")))
    assert error.startswith(f"{tmp_path / 'scenario.yaml'}: line 7: trajectory.station: ")
    assert len(error) < 500


def test_deep_nesting_is_refused(tmp_path: Path) -> None:
    """3,000 nested lists were a RecursionError."""
    path = write(tmp_path, GOOD + "description: " + "[" * 3000 + "]" * 3000 + "\n")
    error = scenario_error(path)
    assert (
        error
        == f"{path}: line 12: not valid YAML: lists and mappings nested deeper than 64 levels are not valid"
    )


def test_an_alias_bomb_is_refused(tmp_path: Path) -> None:
    bomb = "[&a0 lololololol, " + ", ".join(
        f"&a{k} [" + ", ".join([f"*a{k - 1}"] * 9) + "]" for k in range(1, 10)
    )
    path = write(tmp_path, GOOD.replace("name: test", f"name: test\ndescription: {bomb}]"))
    error = scenario_error(path)
    assert error.startswith(f"{path}: line 3: not valid YAML: the aliases (*name) repeat more than 100000")


def test_a_few_aliases_are_still_read(tmp_path: Path) -> None:
    text = GOOD.replace("  from: -30 deg\n  to: 30 deg", "  from: &angle -30 deg\n  to: 30 deg")
    text += "events:\n  - {at: &t 2 s, do: pump_on}\n  - {at: *t, do: pump_off}\n"
    scenario = load_scenario(write(tmp_path, text))
    assert [event.at_s for event in scenario.events] == [2.0, 2.0]


@pytest.mark.skipif(not Path("/dev/zero").exists(), reason="no /dev/zero")
def test_a_scenario_linked_to_dev_zero_is_refused(tmp_path: Path) -> None:
    link = tmp_path / "zero.yaml"
    link.symlink_to("/dev/zero")
    assert scenario_error(link) == (
        f"{link}: is larger than 16 MiB, the largest input file read; expected a text file of a few kB"
    )


def test_a_binary_file_names_the_line(tmp_path: Path) -> None:
    path = tmp_path / "binary.yaml"
    path.write_bytes(GOOD.encode() + b"description: \x89PNG\r\n")
    assert scenario_error(path) == (
        f"{path}: line 12: byte 0x89 at column 14 is not valid; expected UTF-8 text (is it a binary file?)"
    )


def test_a_control_character_names_the_line(tmp_path: Path) -> None:
    path = write(tmp_path, GOOD + "description: a\x1fb\n")
    assert scenario_error(path).startswith(f"{path}: line 12: not valid YAML: the character #x001f")


@pytest.mark.parametrize("argument", [123, None, b"x.yaml", ["x.yaml"], ""])
def test_load_scenario_of_something_that_is_not_a_path(argument: object) -> None:
    with pytest.raises(ScenarioError, match=r"^scenario file: path: .* is not valid; expected a"):
        load_scenario(argument)  # type: ignore[arg-type]


def test_a_directory_is_not_a_scenario(tmp_path: Path) -> None:
    assert scenario_error(tmp_path) == f"{tmp_path}: is a directory; expected a file"


def test_unknown_yaml_tags_are_refused(tmp_path: Path) -> None:
    path = write(tmp_path, GOOD.replace("name: test", "name: !!python/object:os.system ls"))
    assert scenario_error(path).startswith(f"{path}: line 2: name: ")


def test_an_error_building_the_path_names_the_scenario(tmp_path: Path) -> None:
    """A stream file that cannot be used is found while the path is built: the error
    names the scenario's trajectory and the stream file."""
    (tmp_path / "stream.csv").write_text(
        "time_s,vx,vy,vz,wx,wy,wz\n0.0,0,0,0,0,0,0\nbroken\n", encoding="utf-8"
    )
    path = write(
        tmp_path,
        "format: sprayarm-scenario/1\nname: s\ntrajectory:\n  kind: stream\n  file: stream.csv\n"
        "  start: {x: 7.5 m, y: 0 m, z: 5.8 m, alpha: 0 deg, beta: 0 deg}\n",
    )
    scenario = load_scenario(path)
    with pytest.raises(ScenarioError) as info:
        scenario.path_table()
    assert str(info.value).startswith(f"{path}: line 4: trajectory: ")
    assert "stream.csv" in str(info.value)


def test_a_missing_stream_file_names_the_line(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        "format: sprayarm-scenario/1\nname: s\ntrajectory:\n  kind: stream\n  file: none.csv\n"
        "  start: {x: 7.5 m, y: 0 m, z: 5.8 m, alpha: 0 deg, beta: 0 deg}\n",
    )
    assert scenario_error(path).startswith(f"{path}: line 5: trajectory.file: none.csv is not valid: ")


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"seed": -1}, "seed: -1 is not valid; expected a whole number from 0"),
        ({"seed": 2.0}, "seed: 2.0 is not valid"),
        ({"plant_substeps": 4.5}, "plant_substeps: 4.5 is not valid"),
        ({"plant_substeps": True}, "plant_substeps: True is not valid"),
        ({"settle_s": -1.0}, "settle (settle_s): -1.0 is not valid; expected a time from 0 to 3600 s"),
        ({"control_rate_hz": 5.0}, "control_rate (control_rate_hz): 5.0 is not valid"),
        ({"wall": trajectory.Wall(radius_m=-1.0)}, "wall.radius (radius_m): -1.0 is not valid"),
    ],
)
def test_python_scenarios_are_checked_too(values: dict[str, object], message: str) -> None:
    arc = ArcPath(station_m=8.0, from_rad=-0.5, to_rad=0.5, stand_off_m=1.5, speed_m_s=0.3)
    with pytest.raises(ScenarioError) as info:
        Scenario(name="x", trajectory=arc, **values)  # type: ignore[arg-type]
    assert str(info.value).startswith(message)


def test_python_tunnels_are_checked() -> None:
    """TunnelSpec(profile="T99") failed only when the run built the wall, with the
    message of t_profile and a Python list of the valid names."""
    from sprayarm.sim.scenario import TunnelSpec

    with pytest.raises(ScenarioError) as info:
        TunnelSpec(profile="T99")
    assert str(info.value) == (
        "tunnel.profile: 'T99' is not valid; valid: T8.5, T9.5, T10.5, T12.5, T14.0, circular, horseshoe"
        " or a .csv profile file"
    )
    for values in ({"roughness_rms_m": -0.1}, {"roughness_seed": -1}, {"face_station_m": -5.0}):
        with pytest.raises(ScenarioError, match=r"^tunnel\."):
            TunnelSpec(**values)  # type: ignore[arg-type]
    with pytest.raises(ScenarioError, match=r"^event at_s: -2.0 is not valid; expected a time >= 0 s"):
        from sprayarm.sim.scenario import Event

        Event(at_s=-2.0, action="reset")


def test_every_yaml_reader_of_the_package_is_bounded() -> None:
    """No module of sprayarm calls yaml.safe_load, yaml.load or yaml.compose directly:
    every YAML file (descriptions, scenarios) goes through the bounded loader of
    sprayarm._validate (size, nesting, aliases)."""
    import re

    import sprayarm

    source = Path(sprayarm.__file__).parent
    direct = re.compile(r"yaml\.(safe_load|load|full_load|unsafe_load|compose|load_all|safe_load_all)\(")
    offenders = [
        f"{path.relative_to(source)}:{number}"
        for path in sorted(source.rglob("*.py"))
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if direct.search(line)
    ]
    assert offenders == []
