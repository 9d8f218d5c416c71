"""sprayarm._memo: values kept while their files hold the same bytes; the loaders that use it."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from sprayarm import _validate
from sprayarm._memo import Memo, Same
from sprayarm.errors import DescriptionError
from sprayarm.hydraulics import load_hydraulics
from sprayarm.robot import load_robot
from sprayarm.robot.model import descriptions_dir


def test_a_value_is_kept_while_its_files_are_unchanged(tmp_path: Path) -> None:
    file = tmp_path / "a.txt"
    file.write_text("one")
    memo: Memo[str] = Memo()
    made: list[str] = []

    def load() -> str:
        made.append(_validate.read_text(file))
        return made[-1]

    assert memo.get("k", load) == "one"
    assert memo.get("k", load) == "one"
    assert made == ["one"]
    file.write_text("two")  # the same length or not, the bytes decide
    assert memo.get("k", load) == "two"
    file.unlink()
    with pytest.raises(_validate.FileReadError):
        memo.get("k", load)  # the loader's own error, not the kept value


def test_named_files_and_nested_memos_are_dependencies(tmp_path: Path) -> None:
    file = tmp_path / "b.txt"
    file.write_text("x")
    inner: Memo[str] = Memo()
    outer: Memo[str] = Memo()
    calls = {"inner": 0, "outer": 0}

    def load_inner() -> str:
        calls["inner"] += 1
        return _validate.read_text(file)

    def load_outer() -> str:
        calls["outer"] += 1
        return inner.get("i", load_inner) + "!"

    inner.get("i", load_inner)  # kept before the outer one is made: its file still counts
    assert outer.get("o", load_outer) == "x!"
    file.write_text("y")
    assert outer.get("o", load_outer) == "y!"
    assert calls == {"inner": 2, "outer": 2}
    other = tmp_path / "c.txt"
    other.write_text("1")
    named: Memo[str] = Memo()
    assert named.get("n", other.read_text, files=[other]) == "1"
    other.write_text("2")
    assert named.get("n", other.read_text, files=[other]) == "2"


def test_the_least_recent_value_is_dropped_and_same_compares_identity() -> None:
    memo: Memo[int] = Memo(size=2)
    for key in range(3):
        memo.get(key, lambda key=key: key)
    made: list[int] = []
    assert memo.get(0, lambda: made.append(0) or 10) == 10  # dropped, made again
    array = np.zeros(3)
    assert Same(array) == Same(array)
    assert Same(array) != Same(np.zeros(3))


def test_a_robot_and_its_hydraulics_are_loaded_once_while_the_files_are_unchanged(tmp_path: Path) -> None:
    shutil.copytree(descriptions_dir() / "sc30", tmp_path / "sc30")
    file = tmp_path / "sc30" / "sc30.yaml"
    robot = load_robot(file)
    assert load_robot(file) is robot
    hydraulics = load_hydraulics(robot)
    assert load_hydraulics(robot) is hydraulics
    assert not robot.chain.origins.flags.writeable  # shared: read-only
    text = file.read_text()
    file.write_text(text + "\n# edited\n")
    edited = load_robot(file)
    assert edited is not robot
    np.testing.assert_array_equal(edited.packed, robot.packed)
    urdf = robot.urdf_path
    urdf.write_text(urdf.read_text().replace("<robot", "<robt", 1))
    with pytest.raises(DescriptionError):
        load_robot(file)  # a file read while loading it changed: loaded again, its error
