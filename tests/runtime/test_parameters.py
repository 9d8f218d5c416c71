"""Host parameters: the table, defaults from the robot description, site files, the rules
for changes at run time (range, role, motion), immutability, and the documentation."""

from __future__ import annotations

import copy
import dataclasses
import math
import pickle
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import sprayarm
from sprayarm.errors import DescriptionError, InputError
from sprayarm.hydraulics import load_hydraulics
from sprayarm.runtime.parameters import (
    MAX_SITE_FILE_BYTES,
    MIN_CHANGE_INTERVAL_S,
    PARAMETERS,
    ChangeResult,
    HostParameters,
    ParameterChange,
    ParameterSpec,
    parameters_markdown,
)
from sprayarm.units import UNITS

ROOT = Path(__file__).resolve().parents[2]
SITE = ROOT / "descriptions" / "sc30" / "site.yaml"
DOC = ROOT / "docs" / "parameters.md"
PROPERTY = settings(max_examples=100, deadline=None, derandomize=True, database=None)
LPM = 1e-3 / 60.0
MOVING_REFUSAL = "refused while the arm moves: it would make the commanded motion jump; stop the arm first"

ROBOT = sprayarm.load_robot()
HYDRAULICS = load_hydraulics(ROBOT)
BASE = HostParameters.from_description(ROBOT, HYDRAULICS)
NUMBERS = [s for s in BASE.specs.values() if s.kind == "number"]
VECTORS = [s for s in BASE.specs.values() if s.kind == "vector"]


def change(name: str, value: object, *, t_s: float = 0.0, who: str = "J. Muster") -> ParameterChange:
    return ParameterChange(name=name, value=value, who=who, t_s=t_s)


def engineer(params: HostParameters, name: str, value: object) -> ChangeResult:
    return params.apply(change(name, value), moving=False, role="engineer")


# -- the table ---------------------------------------------------------------------------


def test_the_table_holds_the_parameters_of_the_host_pc() -> None:
    required = {
        "stand_off_m",
        "measurements_per_scan",
        "scan_station_step_m",
        "scan_angle_step_rad",
        "method",
        "max_linear_speed_m_s",
        "max_angular_speed_rad_s",
        "max_tcp_speed_m_s",
        "automatic_max_speed_m_s",
        "manual_speed_scale",
        "deadband",
        "input_timeout_s",
        "servo_gain_per_s",
        "task_feedback_gain_per_s",
        "nullspace_gains_per_s",
        "oil_weights",
        "pump_limit_m3s",
        "cap_margin",
    }
    assert required <= set(PARAMETERS)
    assert len({s.key for s in PARAMETERS.values()}) == len(PARAMETERS)  # site-file keys are unique
    assert PARAMETERS["method"].choices == ("nullspace", "constrained", "limits")


@pytest.mark.parametrize("spec", list(PARAMETERS.values()), ids=lambda s: s.name)
def test_each_spec_is_consistent(spec: ParameterSpec) -> None:
    """The edge factor is the one of sprayarm.units, the default is valid, a live
    parameter has a step bound, and the ranges are the brief's SI ranges."""
    dimensions = {"m": "length", "m/s": "speed", "rad": "angle", "rad/s": "angular_speed", "s": "time"}
    dimensions |= {"m^3/s": "flow"}
    if spec.unit in dimensions:
        assert spec.edge_factor == UNITS[dimensions[spec.unit]][spec.edge_unit]
    elif spec.unit == "1/s":
        assert (spec.edge_unit, spec.edge_factor) == ("1/s", 1.0)
    else:
        assert (spec.unit, spec.edge_unit, spec.edge_factor) == ("", "", 1.0)
    spec.check(spec.default)
    assert spec.live == (spec.max_step is not None)
    assert spec.role in ("operator", "engineer")


def test_ranges_in_si() -> None:
    expected = {
        "stand_off_m": (0.5, 3.0),
        "measurements_per_scan": (1, 1000),
        "max_linear_speed_m_s": (0.01, 1.0),
        "manual_speed_scale": (0.0, 1.0),
        "deadband": (0.0, 0.5),
        "input_timeout_s": (0.02, 1.0),
        "servo_gain_per_s": (0.0, 50.0),
        "nullspace_gains_per_s": (0.0, 20.0),
        "cap_margin": (0.5, 1.0),
    }
    for name, (low, high) in expected.items():
        spec = PARAMETERS[name]
        assert spec.low == pytest.approx(low, rel=1e-12) and spec.high == pytest.approx(high, rel=1e-12), name


def test_a_spec_with_a_default_outside_its_range_is_refused() -> None:
    spec = PARAMETERS["stand_off_m"]
    with pytest.raises(InputError, match=r"3\.5 m is outside the valid range 0\.5 to 3 m"):
        dataclasses.replace(spec, default=3.5)
    with pytest.raises(InputError, match="live parameter needs"):
        dataclasses.replace(PARAMETERS["method"], live=True)


# -- defaults from the description ---------------------------------------------------------


def test_defaults_from_the_sc30_description() -> None:
    redundancy = ROBOT.redundancy
    assert BASE.vector("oil_weights") == tuple(redundancy.weights) == (37, 78, 100, 39, 25, 25, 12, 9)
    assert BASE.vector("nullspace_gains_per_s") == tuple(c.gain for c in redundancy.nullspace_constraints)
    assert len(BASE.vector("nullspace_gains_per_s")) == 3
    assert BASE.number("task_feedback_gain_per_s") == redundancy.task_feedback_gain == 5.0
    assert BASE.number("pump_limit_m3s") == HYDRAULICS.pump.max_flow_m3s
    assert BASE.number("pump_limit_m3s") == pytest.approx(160 * LPM, rel=1e-12)
    pump = BASE.spec("pump_limit_m3s")
    assert (pump.low, pump.high) == (0.1 * HYDRAULICS.pump.max_flow_m3s, HYDRAULICS.pump.max_flow_m3s)
    assert BASE.count("measurements_per_scan") == 361  # descriptions/sc30/sc30.yaml, scanner.beams
    assert BASE.number("stand_off_m") == 1.5
    assert BASE.choice("method") == "nullspace"
    assert BASE.text("pump_limit_m3s") == "160 L/min"
    assert BASE.text("scan_angle_step_rad") == "35 deg"


def test_table_defaults_are_the_simulations_defaults() -> None:
    """The host parameters start where the simulated modes and runs start."""
    from sprayarm.control import CartesianConfig
    from sprayarm.control.automatic import AutomaticConfig
    from sprayarm.control.params import CAP_MARGIN
    from sprayarm.sim.scenario import AreaPath, Scenario, StreamPath

    cartesian, automatic = CartesianConfig(), AutomaticConfig()
    stream = StreamPath(file=Path("x.csv"), start=(0, 0, 0, 0, 0))
    assert BASE.number("max_linear_speed_m_s") == cartesian.max_linear_speed
    assert BASE.number("max_angular_speed_rad_s") == pytest.approx(cartesian.max_angular_speed, rel=1e-12)
    assert BASE.number("max_tcp_speed_m_s") == cartesian.max_tcp_speed
    assert BASE.number("deadband") == cartesian.deadband
    assert BASE.number("input_timeout_s") == pytest.approx(stream.timeout_s, rel=1e-12)
    assert BASE.number("stand_off_m") == automatic.stand_off_m
    assert BASE.number("automatic_max_speed_m_s") == automatic.max_speed_m_s
    assert BASE.number("servo_gain_per_s") == Scenario(name="x", trajectory=stream).servo_gain
    assert BASE.number("cap_margin") == CAP_MARGIN
    area = AreaPath(0.0, 1.0, -1.0, 1.0, 0.1, 1e-4)
    assert BASE.number("scan_station_step_m") == pytest.approx(area.scan_station_step_m, rel=1e-12)
    assert BASE.number("scan_angle_step_rad") == pytest.approx(area.scan_angle_step_rad, rel=1e-12)


def _description_copy(tmp_path: Path, *edits: tuple[str, str]) -> Path:
    shutil.copy(ROBOT.urdf_path, tmp_path / "sc30.urdf")
    assert ROBOT.parameter_path is not None
    text = ROBOT.parameter_path.read_text(encoding="utf-8")
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    path = tmp_path / "arm.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def test_defaults_follow_another_description(tmp_path: Path) -> None:
    path = _description_copy(
        tmp_path,
        ("boom_slew: 37", "boom_slew: 40"),
        ("gain: 1.0", "gain: 2.5"),
        ("task_feedback_gain: 5.0", "task_feedback_gain: 7.0"),
        ("max_flow_lpm: 160", "max_flow_lpm: 120"),
        ("beams: 361", "beams: 181"),
    )
    robot = sprayarm.load_robot(path)
    params = HostParameters.from_description(robot, load_hydraulics(robot))
    assert params.vector("oil_weights")[0] == 40.0
    assert params.vector("nullspace_gains_per_s") == (2.5, 1.0, 1.0)
    assert params.number("task_feedback_gain_per_s") == 7.0
    assert params.number("pump_limit_m3s") == pytest.approx(120 * LPM, rel=1e-12)
    assert params.count("measurements_per_scan") == 181
    assert params.spec("pump_limit_m3s").range_text() == "12 to 120 L/min"
    refused = engineer(params, "pump_limit_m3s", "150 L/min")
    assert not refused.accepted and "12 to 120 L/min" in refused.reason


def test_a_description_without_a_scanner_keeps_the_tables_beams(tmp_path: Path) -> None:
    path = _description_copy(tmp_path)
    text = path.read_text(encoding="utf-8")
    path.write_text(text[: text.index("\nscanner:")] + "\n", encoding="utf-8")
    robot = sprayarm.load_robot(path)
    params = HostParameters.from_description(robot, load_hydraulics(robot))
    assert params.count("measurements_per_scan") == PARAMETERS["measurements_per_scan"].default


@pytest.mark.parametrize(
    ("old", "new", "element", "shown"),
    [
        ("task_feedback_gain: 5.0", "task_feedback_gain: 80", "redundancy.task_feedback_gain", "0 to 50 1/s"),
        ("gain: 1.0", "gain: 25", "redundancy.nullspace_constraints[].gain", "each 0 to 20 1/s"),
        ("beams: 361", "beams: 2000", "scanner.beams", "1 to 1000"),
    ],
)
def test_a_description_value_outside_the_range_is_refused(
    tmp_path: Path, old: str, new: str, element: str, shown: str
) -> None:
    robot = sprayarm.load_robot(_description_copy(tmp_path, (old, new)))
    with pytest.raises(DescriptionError) as err:
        HostParameters.from_description(robot, load_hydraulics(robot))
    assert err.value.element == element and "arm.yaml" in err.value.file
    assert shown in str(err.value)


# -- bounds of every parameter (hypothesis) ----------------------------------------------


def _inside(spec: ParameterSpec) -> st.SearchStrategy[float]:
    return st.floats(spec.low, spec.high, allow_nan=False)


def _outside(spec: ParameterSpec) -> st.SearchStrategy[float]:
    above = st.floats(spec.high, 1e12, exclude_min=True, allow_nan=False)
    below = st.floats(-1e12, spec.low, exclude_max=True, allow_nan=False)
    return above | below | st.sampled_from([math.nan, math.inf, -math.inf])


@pytest.mark.parametrize("spec", NUMBERS, ids=lambda s: s.name)
@PROPERTY
@given(data=st.data())
def test_numbers_inside_their_range_are_accepted(spec: ParameterSpec, data: st.DataObject) -> None:
    value = data.draw(_inside(spec))
    result = engineer(BASE, spec.name, value)
    assert result.accepted, result.reason
    assert result.parameters[spec.name] == value
    edge = value / spec.edge_factor  # the same value written in its edge unit
    written = engineer(BASE, spec.name, f"{edge!r} {spec.edge_unit}" if spec.unit else repr(edge))
    if spec.low <= edge * spec.edge_factor <= spec.high:
        assert written.accepted, written.reason
        assert written.parameters.number(spec.name) == pytest.approx(value, rel=1e-12, abs=1e-300)


@pytest.mark.parametrize("spec", NUMBERS, ids=lambda s: s.name)
@PROPERTY
@given(data=st.data())
def test_numbers_outside_their_range_are_refused(spec: ParameterSpec, data: st.DataObject) -> None:
    value = data.draw(_outside(spec))
    result = engineer(BASE, spec.name, value)
    assert not result.accepted
    assert result.parameters is BASE and result.parameters[spec.name] == spec.default
    assert spec.name in result.reason and spec.range_text() in result.reason, result.reason
    with pytest.raises(InputError, match=re.escape(spec.range_text())) as err:
        HostParameters({spec.name: value}, specs=BASE.specs)
    assert spec.name in str(err.value)


@pytest.mark.parametrize("spec", VECTORS, ids=lambda s: s.name)
@PROPERTY
@given(data=st.data())
def test_vectors_inside_accepted_one_entry_outside_refused(spec: ParameterSpec, data: st.DataObject) -> None:
    values = data.draw(st.lists(_inside(spec), min_size=spec.length, max_size=spec.length))
    result = engineer(BASE, spec.name, values)
    assert result.accepted, result.reason
    assert result.parameters.vector(spec.name) == tuple(values)
    index = data.draw(st.integers(0, spec.length - 1))
    bad = [*values[:index], data.draw(_outside(spec)), *values[index + 1 :]]
    refused = engineer(BASE, spec.name, bad)
    assert not refused.accepted and refused.parameters is BASE
    assert spec.name in refused.reason and spec.range_text() in refused.reason
    assert f"entry {index}" in refused.reason
    wrong_length = engineer(BASE, spec.name, values[:-1])
    assert not wrong_length.accepted and f"{spec.length} values" in wrong_length.reason


@PROPERTY
@given(st.integers(-10_000, 10_000))
def test_counts(value: int) -> None:
    spec = BASE.spec("measurements_per_scan")
    result = engineer(BASE, spec.name, value)
    assert result.accepted == (1 <= value <= 1000), result.reason
    if result.accepted:
        assert result.parameters.count(spec.name) == value
    else:
        assert spec.name in result.reason and "1 to 1000" in result.reason


@PROPERTY
@given(st.text(max_size=12))
def test_choices(value: str) -> None:
    result = engineer(BASE, "method", value)
    assert result.accepted == (value in ("nullspace", "constrained", "limits"))
    if not result.accepted:
        assert "method" in result.reason and "one of: nullspace, constrained, limits" in result.reason


@pytest.mark.parametrize(
    ("name", "value", "problem"),
    [
        ("stand_off_m", "1.8 m/s", "stand_off_m: '1.8 m/s': unit 'm/s' is not valid for a length"),
        ("stand_off_m", "far", "is not 'number unit'"),
        ("stand_off_m", True, "is not a number"),
        ("stand_off_m", [1.5], "is not a number"),
        ("pump_limit_m3s", "150 L/h", "unit 'L/h' is not valid for a flow"),
        ("servo_gain_per_s", "8 Hz", "unit 'Hz' is not valid for a rate"),
        ("deadband", "0.1 m", "is not a number"),
        ("measurements_per_scan", 361.0, "is not a whole number"),
        ("method", 1, "is not a name"),
        ("nullspace_gains_per_s", "1 1/s", "is not a list"),
        ("nullspace_gains_per_s", ["1 1/s", "2 Hz", "1 1/s"], "entry 1: unit 'Hz'"),
    ],
)
def test_a_value_of_the_wrong_type_or_unit_is_refused(name: str, value: object, problem: str) -> None:
    result = engineer(BASE, name, value)
    assert not result.accepted and result.parameters is BASE
    assert problem in result.reason and name in result.reason
    assert BASE.spec(name).range_text() in result.reason
    assert result.new_value is None and result.new_text == repr(
        value if not isinstance(value, list) else tuple(value)
    )


def test_quantity_strings_in_any_unit_of_the_dimension() -> None:
    assert engineer(BASE, "stand_off_m", "1800 mm").parameters.number("stand_off_m") == pytest.approx(1.8)
    assert engineer(BASE, "pump_limit_m3s", "25 L/min").accepted is True
    assert engineer(BASE, "pump_limit_m3s", "25 L/min").parameters.number("pump_limit_m3s") == pytest.approx(
        25 * LPM, rel=1e-12
    )
    turned = engineer(BASE, "max_angular_speed_rad_s", "30 deg/s").parameters
    assert turned.number("max_angular_speed_rad_s") == pytest.approx(math.radians(30), rel=1e-12)
    gains = engineer(BASE, "nullspace_gains_per_s", ["2 1/s", 3, "0.5 1/s"]).parameters
    assert gains.vector("nullspace_gains_per_s") == (2.0, 3.0, 0.5)
    assert engineer(BASE, "measurements_per_scan", "181").parameters.count("measurements_per_scan") == 181


# -- roles and motion ----------------------------------------------------------------------


def test_operator_and_engineer_rights() -> None:
    for spec in BASE.specs.values():
        value = spec.choices[-1] if spec.kind == "choice" else spec.high if spec.kind == "number" else None
        if value is None:
            continue
        as_operator = BASE.apply(change(spec.name, value), moving=False, role="operator")
        as_engineer = BASE.apply(change(spec.name, value), moving=False, role="engineer")
        assert as_engineer.accepted, as_engineer.reason
        assert as_operator.accepted == (spec.role == "operator"), spec.name
        if not as_operator.accepted:
            assert as_operator.reason == f"{spec.name}: only an engineer may change it, not an operator"
            assert as_operator.parameters is BASE
    stranger = BASE.apply(change("stand_off_m", 2.0), moving=False, role="visitor")
    assert (
        not stranger.accepted and "role 'visitor' is not valid; valid: operator, engineer" in stranger.reason
    )


def test_an_unknown_name_is_refused_listing_the_valid_ones() -> None:
    result = engineer(BASE, "stand_off", "1.5 m")
    assert not result.accepted and result.parameters is BASE
    assert result.reason.startswith("unknown parameter 'stand_off'; valid: stand_off_m, ")
    assert all(name in result.reason for name in PARAMETERS)
    assert result.old_value is None and result.old_text == ""


@pytest.mark.parametrize("spec", [s for s in PARAMETERS.values() if not s.live], ids=lambda s: s.name)
def test_a_parameter_that_is_not_live_is_refused_while_the_arm_moves(spec: ParameterSpec) -> None:
    spec = BASE.spec(spec.name)
    value: object = spec.low
    if spec.kind == "choice":
        value = spec.choices[-1]
    elif spec.kind == "vector":
        value = tuple([spec.high] * spec.length)
    elif spec.kind == "count":
        value = int(spec.low)
    moving = BASE.apply(change(spec.name, value), moving=True, role="engineer")
    assert not moving.accepted and moving.parameters is BASE
    assert moving.reason == f"{spec.name}: {MOVING_REFUSAL}"
    stopped = BASE.apply(change(spec.name, value), moving=False, role="engineer")
    assert stopped.accepted and stopped.parameters[spec.name] == value


def test_the_stand_off_while_moving_within_its_step_and_rate() -> None:
    step = BASE.apply(change("stand_off_m", "1.7 m", t_s=10.0), moving=True, role="operator")
    assert step.accepted and step.parameters.number("stand_off_m") == pytest.approx(1.7)
    jump = BASE.apply(change("stand_off_m", "1.8 m", t_s=10.0), moving=True, role="operator")
    assert not jump.accepted and jump.parameters is BASE
    assert "a change by 0.3 m at once is refused while the arm moves" in jump.reason
    assert "at most 0.2 m per change" in jump.reason
    params = step.parameters
    again = params.apply(change("stand_off_m", "1.9 m", t_s=10.5), moving=True, role="operator")
    assert not again.accepted and "once per 1 s" in again.reason and "from t = 11 s" in again.reason
    later = params.apply(
        change("stand_off_m", "1.9 m", t_s=10.0 + MIN_CHANGE_INTERVAL_S), moving=True, role="operator"
    )
    assert later.accepted and later.parameters.number("stand_off_m") == pytest.approx(1.9)
    stopped = BASE.apply(change("stand_off_m", "3 m", t_s=10.0), moving=False, role="operator")
    assert stopped.accepted and stopped.parameters.number("stand_off_m") == 3.0


@pytest.mark.parametrize("spec", [s for s in PARAMETERS.values() if s.live], ids=lambda s: s.name)
def test_every_live_parameter_has_a_step_bound_while_moving(spec: ParameterSpec) -> None:
    assert spec.max_step is not None
    old = BASE.number(spec.name)
    direction = 1.0 if old + 1.5 * spec.max_step <= spec.high else -1.0
    small = BASE.apply(change(spec.name, old + direction * spec.max_step), moving=True, role="operator")
    assert small.accepted, small.reason
    big = BASE.apply(change(spec.name, old + direction * 1.5 * spec.max_step), moving=True, role="operator")
    assert not big.accepted and f"at most {spec.text(spec.max_step)} per change" in big.reason


NAMES = sorted(PARAMETERS)


def _any_value(spec: ParameterSpec) -> st.SearchStrategy[object]:
    if spec.kind == "choice":
        return st.sampled_from([*spec.choices, "other"])
    if spec.kind == "count":
        return st.integers(-5, 1500)
    wide = st.floats(spec.low - (spec.high - spec.low), spec.high + (spec.high - spec.low), allow_nan=False)
    if spec.kind == "vector":
        return st.lists(wide, min_size=spec.length - 1, max_size=spec.length + 1)
    return wide | st.just(f"{spec.default} furlong")


@st.composite
def requests(draw: st.DrawFn) -> tuple[ParameterChange, bool, str]:
    name = draw(st.sampled_from([*NAMES, "nozzle_colour"]))
    value = draw(_any_value(BASE.spec(name))) if name in PARAMETERS else 1.0
    t_s = draw(st.floats(0.0, 100.0))
    return (
        change(name, value, t_s=t_s),
        draw(st.booleans()),
        draw(st.sampled_from(["operator", "engineer", "x"])),
    )


@PROPERTY
@given(st.lists(requests(), max_size=30))
def test_any_sequence_of_requests_keeps_a_valid_set(
    sequence: list[tuple[ParameterChange, bool, str]],
) -> None:
    """A refused change leaves the set as it was; an accepted one changes that parameter
    only, by at most its step while the arm moves, and never a parameter that is not
    live; every value always passes its spec."""
    params = BASE
    last_moving_change: dict[str, float] = {}
    for request, moving, role in sequence:
        before = dict(params)
        result = params.apply(request, moving=moving, role=role)
        assert dict(params) == before  # the set a request is judged against never changes
        assert result.reason and result.who == request.who and result.t_s == request.t_s
        if not result.accepted:
            assert result.parameters is params
            continue
        after = dict(result.parameters)
        assert {k for k in after if after[k] != before[k]} <= {request.name}
        spec = params.spec(request.name)
        assert role == "engineer" or spec.role == "operator"
        if moving and after[request.name] != before[request.name]:
            assert spec.live and spec.max_step is not None
            assert abs(after[request.name] - before[request.name]) <= spec.max_step * (1 + 1e-9)  # type: ignore[operator]
            last = last_moving_change.get(request.name)
            assert last is None or request.t_s - last >= MIN_CHANGE_INTERVAL_S
            last_moving_change[request.name] = request.t_s
        for name, value in after.items():
            params.spec(name).check(value)
        params = result.parameters


def test_the_result_carries_what_the_protocol_records() -> None:
    result = BASE.apply(change("stand_off_m", "1700 mm", t_s=12.5, who="op-1"), moving=True, role="operator")
    assert result.accepted and result.parameters.number("stand_off_m") == pytest.approx(1.7)
    recorded = (
        result.name,
        result.old_value,
        result.old_text,
        result.new_text,
        result.who,
        result.role,
        result.t_s,
    )
    assert recorded == ("stand_off_m", 1.5, "1.5 m", "1.7 m", "op-1", "operator", 12.5)
    assert (
        result.new_value == pytest.approx(1.7) and result.reason == "accepted: effective from the next tick"
    )
    refused = BASE.apply(change("pump_limit_m3s", "200 L/min", who="op-1"), moving=False, role="engineer")
    assert (refused.old_text, refused.new_text) == ("160 L/min", "200 L/min")
    assert refused.reason == "pump_limit_m3s: 200 L/min is outside the valid range 16 to 160 L/min"
    same = BASE.apply(change("method", "nullspace"), moving=True, role="engineer")
    assert same.accepted and same.reason == "accepted: unchanged" and same.parameters is BASE


def test_a_bad_request_object_is_an_input_error() -> None:
    with pytest.raises(InputError, match="who"):
        ParameterChange("stand_off_m", 1.5, who="", t_s=0.0)
    with pytest.raises(InputError, match="t_s"):
        ParameterChange("stand_off_m", 1.5, who="op", t_s=math.nan)
    with pytest.raises(InputError, match="moving"):
        BASE.apply(change("stand_off_m", 1.5), moving="yes", role="operator")  # type: ignore[arg-type]


# -- immutability --------------------------------------------------------------------------


def test_the_set_is_immutable() -> None:
    params = HostParameters.from_description(ROBOT, HYDRAULICS)
    with pytest.raises(TypeError):
        params["stand_off_m"] = 2.0  # type: ignore[index]
    with pytest.raises(AttributeError):
        params.stand_off_m = 2.0  # type: ignore[attr-defined]
    with pytest.raises(AttributeError):
        params._values = {}  # type: ignore[misc]
    with pytest.raises(TypeError):
        params._values["stand_off_m"] = 2.0  # type: ignore[index]
    with pytest.raises(TypeError):
        params.specs["stand_off_m"] = PARAMETERS["deadband"]  # type: ignore[index]
    with pytest.raises(TypeError):
        PARAMETERS["x"] = PARAMETERS["deadband"]  # type: ignore[index]
    with pytest.raises(dataclasses.FrozenInstanceError):
        PARAMETERS["stand_off_m"].high = 10.0  # type: ignore[misc]
    result = engineer(params, "stand_off_m", 2.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.accepted = False  # type: ignore[misc]
    assert (
        params == BASE
        and params.number("stand_off_m") == 1.5
        and result.parameters.number("stand_off_m") == 2.0
    )
    weights = list(params.vector("oil_weights"))
    weights[0] = 1.0
    assert params.vector("oil_weights")[0] == 37.0
    np.testing.assert_array_equal(ROBOT.redundancy.weights, [37, 78, 100, 39, 25, 25, 12, 9])


def test_copies_and_pickles_are_the_same_set() -> None:
    params = engineer(BASE, "stand_off_m", 2.0).parameters
    assert copy.copy(params) is params and copy.deepcopy(params) is params
    restored = pickle.loads(pickle.dumps(params))
    assert restored == params and restored.specs == params.specs and restored.number("stand_off_m") == 2.0
    result = engineer(BASE, "deadband", 0.1)
    assert (
        dataclasses.asdict(result)["parameters"] is result.parameters
    )  # a protocol writer may take it whole


def test_the_constructor_checks_every_value() -> None:
    assert HostParameters({"stand_off_m": "2 m"}).number("stand_off_m") == 2.0
    with pytest.raises(InputError, match=r"unknown parameter\(s\) \['colour'\]"):
        HostParameters({"colour": 1})
    with pytest.raises(InputError, match=r"^deadband: 0\.7 is outside the valid range 0 to 0\.5$"):
        HostParameters({"deadband": 0.7})


# -- site files ------------------------------------------------------------------------------


def test_the_example_site_file() -> None:
    params = BASE.with_site_file(SITE)
    assert params.number("stand_off_m") == 1.5
    assert params.choice("method") == "nullspace"
    assert params.number("pump_limit_m3s") == pytest.approx(150 * LPM, rel=1e-12)
    assert params.number("max_angular_speed_rad_s") == pytest.approx(math.radians(20), rel=1e-12)
    assert params.number("scan_station_step_m") == pytest.approx(0.05, rel=1e-12)
    assert params.number("automatic_max_speed_m_s") == 0.25
    assert params.number("servo_gain_per_s") == BASE.number("servo_gain_per_s")  # not in the file
    assert BASE.number("pump_limit_m3s") == pytest.approx(160 * LPM, rel=1e-12)  # BASE is unchanged


def test_a_site_file_may_set_every_parameter(tmp_path: Path) -> None:
    lines = ["format: sprayarm-site/2", "parameters:"]
    for spec in BASE.specs.values():
        if spec.kind == "vector":
            assert isinstance(spec.default, tuple) and spec.edge_factor == 1.0
            entries = ", ".join(f"{v!r} {spec.edge_unit}".strip() for v in spec.default)
            lines.append(f"  {spec.key}: [{entries}]")
        else:
            lines.append(f"  {spec.key}: {spec.text(spec.high if spec.kind == 'number' else spec.default)}")
    path = tmp_path / "all.yaml"
    path.write_text("\n".join([*lines, "..."]) + "\n", encoding="utf-8")
    params = BASE.with_site_file(path)
    for spec in NUMBERS:
        assert params.number(spec.name) == pytest.approx(spec.high, rel=1e-9), spec.name
    assert params.vector("oil_weights") == BASE.vector("oil_weights")


BAD_SITES = [
    ("unknown key", "  colour: red\n", 3, "parameters.colour: unknown key; valid: stand_off, "),
    ("bare number", "  stand_off: 1.5\n", 3, "parameters.stand_off (stand_off_m): 1.5 has no unit"),
    (
        "wrong unit",
        "  stand_off: 1.5 m/s\n",
        3,
        "stand_off (stand_off_m): '1.5 m/s': unit 'm/s' is not valid for a length",
    ),
    (
        "out of range",
        "  stand_off: 3.5 m\n",
        3,
        "stand_off (stand_off_m): 3.5 m is outside the valid range 0.5 to 3 m",
    ),
    (
        "pump above its max",
        "  pump_limit: 170 L/min\n",
        3,
        "170 L/min is outside the valid range 16 to 160 L/min",
    ),
    ("bare gain", "  servo_gain: 8\n", 3, "servo_gain (servo_gain_per_s): 8 has no unit"),
    ("a count", "  measurements_per_scan: 1 m\n", 3, "'1 m' is not a whole number"),
    ("a choice", "  method: pseudo\n", 3, "'pseudo' is not valid; one of: nullspace, constrained"),
    ("twice", "  deadband: 0.1\n  deadband: 0.2\n", 4, "parameters.deadband: given twice"),
    ("short list", "  nullspace_gains: [1 1/s, 1 1/s]\n", 3, "2 values given; valid: 3 values"),
    (
        "list entry",
        "  nullspace_gains:\n    - 1 1/s\n    - 1\n    - 1 1/s\n",
        5,
        "parameters.nullspace_gains[1] (nullspace_gains_per_s): 1 has no unit",
    ),
    ("not a list", "  oil_weights: 37\n", 3, "oil_weights (oil_weights): expected a list"),
    (
        "alias",
        "  max_linear_speed: &v 0.3 m/s\n  max_tcp_speed: *v\n",
        3,
        "anchors and aliases are not allowed",
    ),
    ("nested", "  stand_off: {value: 1.5 m}\n", 3, "stand_off (stand_off_m): expected a single value"),
]


@pytest.mark.parametrize(("what", "body", "line", "message"), BAD_SITES, ids=[b[0] for b in BAD_SITES])
def test_a_bad_site_file_is_refused_naming_file_line_and_key(
    tmp_path: Path, what: str, body: str, line: int, message: str
) -> None:
    path = tmp_path / "site.yaml"
    path.write_text("format: sprayarm-site/2\nparameters:\n" + body + "...\n", encoding="utf-8")
    with pytest.raises(InputError) as err:
        BASE.with_site_file(path)
    text = str(err.value)
    assert text.startswith(f"{path}: line {line}: "), text
    assert message in text, text


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("parameters: {}\n", "line 1: missing key 'format'"),
        ("format: sprayarm-site/2\n...\n", "line 1: missing key 'parameters'"),
        (
            "format: sprayarm-site/9\nparameters: {}\n...\n",
            "line 1: format: this version reads 'sprayarm-site/2'",
        ),
        (
            "format: sprayarm-site/1\nparameters: {}\n",
            "line 1: format: this version reads 'sprayarm-site/2' (sprayarm-site/1: it has no end marker",
        ),
        ("format: sprayarm-site/2\nparameters: {}\nsite: x\n...\n", "line 3: site: unknown key"),
        ("- stand_off: 1 m\n...\n", "line 1: a site file is a mapping"),
        ("format: sprayarm-site/2\nparameters: [1\n", "not valid YAML"),
        (
            "format: sprayarm-site/2\nparameters:\n  stand_off: !!python/object:os.system x\n...\n",
            "line 3: parameters.stand_off",
        ),
        ("format: sprayarm-site/2\nparameters: 3\n...\n", "line 2: parameters: expected a mapping"),
        ("format: sprayarm-site/2\nparameters:\n  stand_off: 2 m\n", "line 4: the file ends without its end"),
        ("format: sprayarm-site/2\nparameters:\n  stand_off: 2 m\n..\n", "not valid YAML"),
        ("format: sprayarm-site/2\nparameters: {}\n...\nformat: x\n", "not valid YAML"),
    ],
)
def test_a_malformed_site_file_is_refused(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "site.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(InputError) as err:
        BASE.with_site_file(path)
    assert str(err.value).startswith(str(path)) and message in str(err.value), str(err.value)


def test_a_site_file_too_large_missing_or_not_text_is_refused(tmp_path: Path) -> None:
    large = tmp_path / "large.yaml"
    large.write_text(
        "format: sprayarm-site/2\nparameters: {}\n...\n" + "#" * MAX_SITE_FILE_BYTES, encoding="utf-8"
    )
    with pytest.raises(
        InputError, match=r"large\.yaml: the site file is larger than 1048576 bytes \(1 MiB\)"
    ):
        BASE.with_site_file(large)
    exact = tmp_path / "exact.yaml"
    head = "format: sprayarm-site/2\nparameters: {}\n...\n#"
    exact.write_text(head + "x" * (MAX_SITE_FILE_BYTES - len(head)), encoding="utf-8")
    assert BASE.with_site_file(exact) == BASE
    with pytest.raises(InputError, match="does not exist"):
        BASE.with_site_file(tmp_path / "none.yaml")
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(InputError, match="not UTF-8"):
        BASE.with_site_file(binary)


def test_a_bad_site_file_changes_nothing(tmp_path: Path) -> None:
    """All values are checked before any is taken: a file whose last value is bad gives
    no set at all, and the set it was read into is unchanged."""
    path = tmp_path / "site.yaml"
    path.write_text(
        "format: sprayarm-site/2\nparameters:\n  stand_off: 2 m\n  deadband: 0.9\n...\n", encoding="utf-8"
    )
    before = dict(BASE)
    with pytest.raises(InputError, match=r"line 4: parameters\.deadband"):
        BASE.with_site_file(path)
    assert dict(BASE) == before


# -- the host panel and the documentation -------------------------------------------------


def test_rows_of_the_host_panel() -> None:
    rows = BASE.with_site_file(SITE).as_rows()
    assert [row.name for row in rows] == list(PARAMETERS)
    by_name = {row.name: row for row in rows}
    assert (by_name["pump_limit_m3s"].value, by_name["pump_limit_m3s"].unit) == ("150", "L/min")
    assert by_name["pump_limit_m3s"].range == "16 to 160 L/min"
    assert (by_name["max_angular_speed_rad_s"].value, by_name["max_angular_speed_rad_s"].unit) == (
        "20",
        "deg/s",
    )
    assert (by_name["input_timeout_s"].value, by_name["input_timeout_s"].unit) == ("100", "ms")
    assert by_name["stand_off_m"].live and by_name["stand_off_m"].role == "operator"
    assert by_name["stand_off_m"].while_moving == "yes, at most 0.2 m per change, one change per 1 s"
    assert not by_name["method"].live and by_name["method"].while_moving == "no"
    assert by_name["oil_weights"].value == "(37, 78, 100, 39, 25, 25, 12, 9)"
    for row in rows:
        assert row.description and row.range == BASE.spec(row.name).range_text()


def _section(text: str, begin: str, end: str) -> str:
    return text[text.index(begin) + len(begin) : text.index(end)].strip("\n") + "\n"


def test_the_documentation_holds_the_table() -> None:
    """docs/parameters.md holds the table generated from PARAMETERS; regenerate it with
    `python -c "from sprayarm.runtime.parameters import parameters_markdown as m; print(m())"`."""
    doc = DOC.read_text(encoding="utf-8")
    table = _section(doc, "<!-- parameters: begin -->", "<!-- parameters: end -->")
    assert table == parameters_markdown(), "docs/parameters.md disagrees with PARAMETERS"
    for spec in PARAMETERS.values():
        row = next(line for line in table.splitlines() if line.startswith(f"| `{spec.name}` |"))
        assert f"`{spec.key}`" in row and spec.range_text() in row and spec.step_text() in row


def test_the_documentation_shows_the_example_site_file() -> None:
    doc = DOC.read_text(encoding="utf-8")
    shown = _section(doc, "<!-- site: begin -->\n```yaml", "```\n<!-- site: end -->")
    assert shown == SITE.read_text(encoding="utf-8")
