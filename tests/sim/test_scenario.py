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
    assert table.length_m > 0.5
    assert table.x.shape == table.dxds.shape == (len(table.s), 5)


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
        ("control_rate: 500 Hz", "control_rate: 5 Hz", 0, "control_rate_hz", "outside"),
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
