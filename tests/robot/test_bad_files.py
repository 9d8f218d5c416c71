"""Bad robot description files: each is a DescriptionError (or an InputError for an
argument that is not a path) naming the file, the line and the field, never a bare Python
exception; YAML aliases cannot blow a small file up; a URDF's names are unique."""

from __future__ import annotations

import os
import re
import shutil
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

import sprayarm
from sprayarm import _validate
from sprayarm.hydraulics import load_hydraulics
from sprayarm.robot.description import read_parameter_file


@pytest.fixture
def sc30(tmp_path: Path, robot: sprayarm.Robot) -> tuple[Path, Path]:
    """Copies of sc30.urdf and sc30.yaml in tmp_path: (urdf, yaml)."""
    urdf = Path(shutil.copy(robot.urdf_path, tmp_path / "sc30.urdf"))
    assert robot.parameter_path is not None
    yaml = Path(shutil.copy(robot.parameter_path, tmp_path / "sc30.yaml"))
    return urdf, yaml


def replace(path: Path, old: str, new: str) -> None:
    text = path.read_text(encoding="utf-8")
    assert text.count(old) == 1, f"{old!r} occurs {text.count(old)} times in {path.name}"
    path.write_text(text.replace(old, new), encoding="utf-8")


def line_of(path: Path, text: str) -> int:
    """1-based line of the first line of `path` that holds `text`."""
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if text in line:
            return number
    raise AssertionError(f"{text!r} not in {path}")


def load_error(path: object) -> sprayarm.DescriptionError:
    with pytest.raises(sprayarm.DescriptionError) as info:
        sprayarm.load_robot(path)  # type: ignore[arg-type]
    return info.value


# -- item: bare Python exceptions ----------------------------------------------------------


@pytest.mark.parametrize(
    ("value", "problem"),
    [("''", "is not valid"), (".", "names a directory"), ("a" * 5000, "not a usable file name")],
    ids=["empty", "dot", "5000-characters"],
)
def test_a_bad_urdf_field_names_the_parameter_file_line_and_field(
    sc30: tuple[Path, Path], value: str, problem: str
) -> None:
    """urdf: "" and urdf: . were an IsADirectoryError, a long name an OSError (ENAMETOOLONG)."""
    _, yaml = sc30
    replace(yaml, "urdf: sc30.urdf", f"urdf: {value}")
    err = load_error(yaml)
    assert err.file == str(yaml)
    assert err.element == "urdf"
    assert str(err).startswith(f"{yaml}: line {line_of(yaml, 'urdf:')}: urdf: ")
    assert problem in str(err)
    assert len(str(err)) < 500  # the 5000-character name is shortened


def test_urdf_field_must_be_text(sc30: tuple[Path, Path]) -> None:
    _, yaml = sc30
    replace(yaml, "urdf: sc30.urdf", "urdf: [sc30.urdf]")
    assert "urdf" in str(load_error(yaml))


def test_static_constraints_that_are_not_a_list(sc30: tuple[Path, Path]) -> None:
    """static_constraints: 5 was a TypeError ('int' object is not iterable)."""
    _, yaml = sc30
    text = yaml.read_text(encoding="utf-8")
    start, end = text.index("  static_constraints:\n"), text.index("  # Paper 3.2.2")
    yaml.write_text(text[:start] + "  static_constraints: 5\n\n" + text[end:], encoding="utf-8")
    err = load_error(yaml)
    assert err.element == "redundancy.static_constraints"
    assert str(err) == (
        f"{yaml}: line {line_of(yaml, 'static_constraints: 5')}: redundancy.static_constraints:"
        " 5 is not valid; expected a list of constraints"
    )


def test_deep_nesting_is_refused(tmp_path: Path) -> None:
    """5,000 nested lists were a RecursionError."""
    path = tmp_path / "deep.yaml"
    path.write_text("format: sprayarm-description/1\nname: " + "[" * 5000 + "]" * 5000 + "\n")
    err = load_error(path)
    assert str(err).startswith(f"{path}: line 2: YAML: ")
    assert f"deeper than {_validate.MAX_YAML_DEPTH} levels" in str(err)


def test_nesting_within_the_bound_is_read(tmp_path: Path) -> None:
    """The depth bound refuses only what is deeper: 60 levels are read (and then refused
    for what they are, a name that is a list)."""
    path = tmp_path / "nested.yaml"
    path.write_text(
        "format: sprayarm-description/1\nurdf: x.urdf\nredundancy: {}\nname: " + "[" * 60 + "]" * 60 + "\n"
    )
    err = load_error(path)
    assert "deeper" not in str(err)


@pytest.mark.parametrize("argument", [123, 4.5, b"sc30.yaml", ["sc30.yaml"], "", "  "])
def test_load_robot_of_something_that_is_not_a_path(argument: object) -> None:
    """load_robot(123) was a TypeError."""
    with pytest.raises(sprayarm.InputError, match=r"^path: .* is not valid; expected a"):
        sprayarm.load_robot(argument)  # type: ignore[arg-type]


@pytest.mark.skipif(not Path("/dev/zero").exists(), reason="no /dev/zero")
def test_a_description_linked_to_dev_zero_is_refused_after_16_mib(tmp_path: Path) -> None:
    """Reading /dev/zero went on until MemoryError; now at most 16 MiB are read."""
    link = tmp_path / "zero.yaml"
    os.symlink("/dev/zero", link)
    tracemalloc.start()
    try:
        err = load_error(link)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert str(err) == (
        f"{link}: file: is larger than 16 MiB, the largest input file read; expected a text file of a few kB"
    )
    assert peak < 4 * _validate.MAX_FILE_BYTES


@pytest.mark.skipif(not Path("/dev/zero").exists(), reason="no /dev/zero")
def test_a_urdf_linked_to_dev_zero_is_refused(sc30: tuple[Path, Path]) -> None:
    urdf, yaml = sc30
    urdf.unlink()
    os.symlink("/dev/zero", urdf)
    err = load_error(yaml)
    assert err.file == str(urdf)
    assert "larger than 16 MiB" in str(err)


def test_a_binary_file_names_the_line_of_the_bad_byte(sc30: tuple[Path, Path]) -> None:
    """The raw 'utf-8' codec error said 'position 1234' and nothing of a line."""
    _, yaml = sc30
    data = yaml.read_bytes().replace(b"name: sc30", b"name: sc\xff30")
    yaml.write_bytes(data)
    line = data[: data.index(b"\xff")].count(b"\n") + 1
    err = load_error(yaml)
    assert str(err) == (
        f"{yaml}: line {line}: file: byte 0xff at column 9 is not valid; expected UTF-8 text"
        " (is it a binary file?)"
    )
    assert "codec" not in str(err)


def test_a_directory_named_as_the_description(tmp_path: Path) -> None:
    folder = tmp_path / "sc30.yaml"
    folder.mkdir()
    (tmp_path / "other.yaml").mkdir()
    err = load_error(tmp_path)
    assert "found 2" in str(err) or "directory" in str(err)


def test_a_key_given_twice_is_refused(sc30: tuple[Path, Path]) -> None:
    """A second 'boom_slew:' silently replaced the first weight."""
    _, yaml = sc30
    replace(yaml, "    boom_slew: 37\n", "    boom_slew: 37\n    boom_slew: 38\n")
    err = load_error(yaml)
    assert str(err).startswith(f"{yaml}: line {line_of(yaml, 'boom_slew: 38')}: YAML: ")
    assert "'boom_slew' is given twice" in str(err)


# -- item: YAML aliases --------------------------------------------------------------------


def alias_bomb(levels: int = 9, width: int = 9) -> str:
    """A sequence whose level k holds `width` aliases of level k - 1: width**levels leaves."""
    parts = ["&a0 lolololololololololol"]
    for level in range(1, levels + 1):
        parts.append(f"&a{level} [" + ", ".join([f"*a{level - 1}"] * width) + "]")
    return "[" + ", ".join(parts) + "]"


def test_an_alias_bomb_in_the_name_is_refused_at_once(sc30: tuple[Path, Path]) -> None:
    """A description of 6 kB whose name: nests aliases took 18 s and 446 MB and gave a
    name of 226 million characters; now it is refused while it is composed."""
    _, yaml = sc30
    replace(yaml, "name: sc30", f"name: {alias_bomb()}")
    assert yaml.stat().st_size < 8000
    tracemalloc.start()
    try:
        err = load_error(yaml)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert str(err).startswith(f"{yaml}: line {line_of(yaml, 'name: [')}: YAML: ")
    assert f"repeat more than {_validate.MAX_ALIAS_EXPANSION} characters" in str(err)
    assert peak < 20e6  # [bytes]; the bomb took 446 MB


def test_a_recursive_alias_is_refused(sc30: tuple[Path, Path]) -> None:
    _, yaml = sc30
    replace(yaml, "name: sc30", "name: &loop [*loop]")
    err = load_error(yaml)
    assert "recursive" in str(err)


def test_a_few_aliases_still_read_the_same(sc30: tuple[Path, Path], robot: sprayarm.Robot) -> None:
    """Anchors and aliases that repeat a valve block (and a merge key) are fine: the same
    robot and hydraulics as the file written out."""
    _, yaml = sc30
    valve = "{rated_flow_lpm: 15, deadband: 0.10, saturation: 1.0, time_constant_s: 0.05}"
    text = yaml.read_text(encoding="utf-8")
    first = text.index(f"valve: {valve}")
    text = text[:first] + f"valve: &valve15 {valve}" + text[first + len(f"valve: {valve}") :]
    text = text.replace(f"valve: {valve}", "valve: *valve15")
    text = text.replace(
        "encoder: {counts_per_rev: 16384, noise_sigma_counts: 0.5}\n    main_boom_lift:",
        "encoder: &rev {counts_per_rev: 16384, noise_sigma_counts: 0.5}\n    main_boom_lift:",
    )
    text = text.replace("encoder: {counts_per_rev: 16384, noise_sigma_counts: 0.5}", "encoder: {<<: *rev}")
    yaml.write_text(text, encoding="utf-8")
    assert text.count("*valve15") == 1 and text.count("<<: *rev") == 5
    arm = sprayarm.load_robot(yaml)
    np.testing.assert_array_equal(arm.redundancy.weights, robot.redundancy.weights)
    ours, reference = load_hydraulics(arm), load_hydraulics(robot)
    np.testing.assert_array_equal(ours.rated_flow_m3s, reference.rated_flow_m3s)
    np.testing.assert_array_equal(ours.encoder_step, reference.encoder_step)


# -- item: URDF names ----------------------------------------------------------------------


def test_two_joints_of_the_same_name_are_refused(sc30: tuple[Path, Path]) -> None:
    urdf, yaml = sc30
    replace(
        urdf, '<joint name="knuckle_lift" type="revolute">', '<joint name="main_boom_lift" type="revolute">'
    )
    err = load_error(yaml)
    assert err.file == str(urdf)
    assert err.element == "joint 'main_boom_lift'"
    assert "two joints have this name" in str(err)


def test_two_links_of_the_same_name_are_refused(tmp_path: Path) -> None:
    urdf = tmp_path / "twice.urdf"
    urdf.write_text(
        '<robot name="r"><link name="a"/><link name="a"/><link name="b"/>'
        '<joint name="j" type="revolute"><parent link="a"/><child link="b"/>'
        '<limit lower="-1" upper="1" velocity="1"/></joint></robot>'
    )
    err = load_error(urdf)
    assert err.element == "link 'a'"


# -- item: lines in description messages ---------------------------------------------------


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ("    telescope_2: 25\n", "    telescope_2: -25\n", "redundancy.weights.telescope_2"),
        ("frequency_hz: 1.0", "frequency_hz: 99", "nozzle_circling.frequency_hz"),
        ("task_feedback_gain: 5.0", "task_feedback_gain: yes", "redundancy.task_feedback_gain"),
        (
            'gain: 1.0\n    - name: "eq4',
            'gain: 1e9\n    - name: "eq4',
            "redundancy.nullspace_constraints[0].gain",
        ),
        ("hold: telescope_1", "hold: [telescope_1]", "redundancy.static_constraints[2].hold"),
        ("urdf: sc30.urdf\n", "urdf: sc30.urdf\ncolour: yellow\n", "top level"),
    ],
)
def test_description_errors_name_the_line(sc30: tuple[Path, Path], old: str, new: str, field: str) -> None:
    """A value out of range, of the wrong type, an unknown key: FILE: line N: FIELD: ..."""
    _, yaml = sc30
    replace(yaml, old, new)
    changed = next(line for line in new.splitlines() if line not in old.splitlines())
    err = load_error(yaml)
    line = line_of(yaml, changed.strip())
    assert re.match(rf"^{re.escape(str(yaml))}: line {line}: {re.escape(field)}: ", str(err)), str(err)


def test_the_parameter_file_keeps_where_each_section_is(sc30: tuple[Path, Path]) -> None:
    _, yaml = sc30
    params = read_parameter_file(yaml)
    assert params.raw_scanner is not None
    assert params.raw_scanner.line_of("fan_deg") == line_of(yaml, "fan_deg:")  # type: ignore[attr-defined]
    assert params.raw_scanner == {**params.raw_scanner}  # still a plain mapping of the values
