"""Fuzzing the robot description: whatever a value of sc30.yaml is replaced with, reading
the description (the robot, its hydraulics and its scanner section) either works or
raises a SprayarmError naming the file, never a bare Python exception."""

from __future__ import annotations

import re
import shutil
import tempfile
from pathlib import Path
from typing import NamedTuple

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import sprayarm
from sprayarm.hydraulics import load_hydraulics
from sprayarm.robot.description import read_parameter_file
from sprayarm.tunnel import scanner_from_mapping

SC30 = Path(sprayarm.load_robot().parameter_path or "")
TEXT = SC30.read_text(encoding="utf-8")
FRACTION = re.compile(r"^-?[0-9.]+/[0-9.]+$")


class Scalar(NamedTuple):
    """A scalar of sc30.yaml: its field ('a.b[0].c'), its text span and its line."""

    field: str
    start: int
    end: int
    line: int
    numeric: bool


def scalars() -> list[Scalar]:
    """Every value of sc30.yaml (not the keys), in the order of the file."""
    found: list[Scalar] = []

    def walk(node: yaml.Node, field: str) -> None:
        if isinstance(node, yaml.MappingNode):
            for key, value in node.value:
                walk(value, f"{field}.{key.value}" if field else str(key.value))
        elif isinstance(node, yaml.SequenceNode):
            for index, item in enumerate(node.value):
                walk(item, f"{field}[{index}]")
        else:
            numeric = node.tag.endswith(("int", "float")) or bool(FRACTION.match(str(node.value)))
            found.append(
                Scalar(field, node.start_mark.index, node.end_mark.index, node.start_mark.line + 1, numeric)
            )

    walk(yaml.compose(TEXT), "")
    return found


SCALARS = scalars()
NUMERIC = [s for s in SCALARS if s.numeric]


def read_everything(path: Path) -> None:
    """What a run reads of a description: the robot, its hydraulics, its scanner."""
    robot = sprayarm.load_robot(path)
    load_hydraulics(robot)
    node = read_parameter_file(path).raw_scanner
    if node is not None:
        scanner_from_mapping(node)


def test_sc30_has_120_numeric_fields() -> None:
    """The numbers (and fractions a/b) of sc30.yaml that the next test corrupts."""
    assert len(NUMERIC) == 120


@pytest.mark.parametrize("scalar", NUMERIC, ids=[s.field for s in NUMERIC])
def test_a_400_digit_integer_in_any_numeric_field(tmp_path: Path, scalar: Scalar) -> None:
    """Each of the 120 numbers replaced by a 400-digit integer (an OverflowError before):
    an error naming the file and the field; the file's line too for every section read
    by the robot description (redundancy, nozzle circling, scanner)."""
    shutil.copy(SC30.parent / "sc30.urdf", tmp_path / "sc30.urdf")
    path = tmp_path / "sc30.yaml"
    path.write_text(TEXT[: scalar.start] + "9" * 400 + TEXT[scalar.end :], encoding="utf-8")
    with pytest.raises(sprayarm.SprayarmError) as info:
        read_everything(path)
    message = str(info.value)
    assert isinstance(info.value, sprayarm.DescriptionError | sprayarm.InputError)
    assert message.startswith(str(path))
    field = re.sub(r"\[\d+\]$", "", scalar.field)  # a list's entry: the list is named
    assert field in message
    if not scalar.field.startswith("hydraulics."):
        assert message.startswith(f"{path}: line {scalar.line}: ")
    assert "99999999999999999999999999999999999999999999999999999999999999" not in message  # shortened


GARBAGE = st.one_of(
    st.integers(min_value=-(10**500), max_value=10**500).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(
        [
            "true",
            "false",
            "null",
            "~",
            "''",
            "[]",
            "{}",
            "[1, 2, 3]",
            "{a: 1}",
            ".inf",
            "-.inf",
            ".nan",
            "1/0",
            "0/0",
            "1/3/4",
            "!!binary aGVsbG8=",
            "!!timestamp 2001-12-14",
            "!!python/object:os.system ls",
            "*undefined",
            "&anchor 5",
            "[" * 100 + "]" * 100,
            "'" + "x" * 5000 + "'",
            "sc30.urdf",
            "nozzle_circling",
            "boom_slew",
            "-0",
            "0x7fffffffffffffff",
            "1e400",
            "1_000",
        ]
    ),
    st.text(
        alphabet=st.characters(blacklist_categories=["Cs"], blacklist_characters="\n\r"), max_size=20
    ).map(lambda text: "'" + text.replace("'", "''") + "'"),
)


@settings(max_examples=300, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(SCALARS), GARBAGE), min_size=1, max_size=3))
def test_corrupted_descriptions_raise_only_sprayarm_errors(changes: list[tuple[Scalar, str]]) -> None:
    """Up to three values of sc30.yaml replaced by garbage: a robot or a SprayarmError
    whose message starts with the name of the file (the description or its URDF)."""
    text = TEXT
    for scalar, garbage in sorted(dict(changes).items(), key=lambda change: -change[0].start):
        text = text[: scalar.start] + garbage + text[scalar.end :]
    with tempfile.TemporaryDirectory() as folder:
        shutil.copy(SC30.parent / "sc30.urdf", Path(folder) / "sc30.urdf")
        path = Path(folder) / "sc30.yaml"
        path.write_text(text, encoding="utf-8")
        try:
            read_everything(path)
        except sprayarm.SprayarmError as err:
            # the description, or the URDF it names (which may be missing or a directory)
            assert str(err).startswith(folder), str(err)
            assert len(str(err)) < 2000
