"""The benchmark rows of the first run and of the short scenarios: what they set up (the
timings themselves are the suite's, never asserted here)."""

from __future__ import annotations

from pathlib import Path

import sprayarm
from sprayarm.bench import _compile, _loop


def test_the_cold_copy_holds_the_package_and_its_descriptions_without_a_compile_cache(tmp_path: Path) -> None:
    package = Path(sprayarm.__file__).resolve().parent
    (package / "__pycache__").mkdir(exist_ok=True)  # the source tree has caches (this run's)
    path = _compile.cold_copy(package, tmp_path / "src")
    copied = path / "sprayarm"
    assert (copied / "__init__.py").is_file() and (copied / "robot" / "kernels.py").is_file()
    assert (copied / "descriptions" / "sc30" / "sc30.yaml").is_file()
    cached = [p for p in copied.rglob("*") if p.name == "__pycache__" or p.suffix in (".nbi", ".nbc")]
    assert cached == []


def test_the_cold_commands_are_a_first_users(tmp_path: Path) -> None:
    commands = dict(_compile._commands(Path("/s"), tmp_path, quick=False))
    assert commands["demo"][:4] == ["demo", "--headless", "--duration", "2"]
    assert commands["run"][:2] == ["run", "/s/crown-arc.yaml"]
    assert commands["area run"][:2] == ["run", "/s/auto-spray-t10.5.yaml"]
    assert dict(_compile._commands(Path("/s"), tmp_path, quick=True))["demo"][3] == "0.5"


def test_the_short_scenario_rows_run_shipped_files() -> None:
    folder = Path(sprayarm.__file__).resolve().parents[2] / "scenarios"
    for name in _loop.SHORT_SCENARIOS:
        assert (folder / f"{name}.yaml").is_file()
    assert "SCENARIO_FILE" in _loop.SHORT_CODE


def test_a_pass_refuses_a_command_that_failed(tmp_path: Path) -> None:
    """A command that exits with an error (here: bad options) has no first-run time."""
    import pytest

    path = Path(sprayarm.__file__).resolve().parents[1]
    with pytest.raises(RuntimeError, match="demo: exit 2"):
        _compile._one_pass(path, [("demo", ["demo", "--headless"])])  # no --out: exit 2
