"""The `sprayarm` command: version, help and exit codes, the checks made before any work,
stopped runs, and the progress output."""

from __future__ import annotations

import io
import json
import os
import sys
from pathlib import Path
from typing import Any

import pytest

import sprayarm
from sprayarm.cli import main
from sprayarm.errors import ScenarioError
from sprayarm.sim.compare import scenarios_dir

SHORT = scenarios_dir() / "side-wall-stroke.yaml"  # about 10 s simulated
AREA = scenarios_dir() / "auto-spray-t10.5.yaml"


class _WorkStartedError(Exception):
    """Raised by a stand-in for the work: the command started working."""


@pytest.fixture
def no_work(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Every kind of work a command does, replaced by a stand-in that records its call
    and stops the command."""
    import sprayarm.sim.area_run
    import sprayarm.sim.automatic_run
    import sprayarm.sim.compare
    import sprayarm.sim.layer_files
    import sprayarm.sim.run

    calls: list[str] = []

    def stand_in(name: str) -> Any:
        def work(*args: object, **kwargs: object) -> None:
            calls.append(name)
            raise _WorkStartedError(name)

        return work

    for module, name in (
        (sprayarm.sim.run, "run_scenario"),
        (sprayarm.sim.area_run, "run_area_spray"),
        (sprayarm.sim.automatic_run, "run_automatic"),
        (sprayarm.sim.compare, "compare"),
        (sprayarm.sim.layer_files, "measure_files"),
        (sprayarm.sim.layer_files, "read_points"),
    ):
        monkeypatch.setattr(module, name, stand_in(f"{module.__name__}.{name}"))
    return calls


def _layer_args(out: Path) -> list[str]:
    return ["layer", "before.las", "after.las", "--stations", "7 m..9 m", "--angles", "40 deg..80 deg",
            "--target", "100 mm", "--profile", "T10.5", "--out", str(out)]  # fmt: skip


COMMANDS = {
    "run": lambda out: ["run", str(SHORT), "--out", str(out)],
    "area run": lambda out: ["run", str(AREA), "--out", str(out)],
    "layer": _layer_args,
    "compare": lambda out: ["compare", "--quick", "--out", str(out)],
}


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out == f"sprayarm {sprayarm.__version__}\n"
    assert sprayarm.__version__ == "0.1.0"


@pytest.mark.parametrize(
    ("command", "codes"),
    [
        ([], "01234"),
        (["run"], "01234"),
        (["layer"], "012"),
        (["compare"], "012"),
        (["demo"], "012"),
        (["bench"], "012"),
    ],
)
def test_help_lists_the_exit_codes(
    command: list[str], codes: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as stop:
        main([*command, "--help"])
    assert stop.value.code == 0
    text = capsys.readouterr().out
    listed = text[text.index("exit codes:") :].splitlines()[1:]
    assert "".join(line.split()[0] for line in listed if line.startswith("  ")) == codes


def test_bench_and_run_help_name_their_options(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["bench", "--help"])
    text = capsys.readouterr().out
    assert "--quick" in text and "--json PATH" in text
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    assert "sprayarm[parquet]" in capsys.readouterr().out


@pytest.mark.parametrize("command", list(COMMANDS))
@pytest.mark.parametrize("problem", ["a file", "under a file", "a symbolic link", "foreign files", "in use"])
def test_a_bad_out_is_refused_before_any_work(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    no_work: list[str],
    command: str,
    problem: str,
) -> None:
    """Exit 2 with one line on stderr naming --out, and the work never started."""
    from sprayarm.sim.outdir import output_folder

    monkeypatch.chdir(tmp_path)
    out = tmp_path / "out"
    expected = {
        "a file": "a file, not a folder",
        "under a file": "is a file",
        "a symbolic link": "a symbolic link",
        "foreign files": "holds files sprayarm did not write (notes.txt)",
        "in use": f"is in use by another sprayarm run (pid {os.getpid()})",
    }[problem]
    if problem == "a file":
        out.write_text("not a folder", encoding="utf-8")
    elif problem == "under a file":
        (tmp_path / "file").write_text("", encoding="utf-8")
        out = tmp_path / "file" / "out"
    elif problem == "a symbolic link":
        (tmp_path / "elsewhere").mkdir()
        out.symlink_to(tmp_path / "elsewhere")
    elif problem == "foreign files":
        out.mkdir()
        (out / "notes.txt").write_text("mine", encoding="utf-8")
        (out / "summary.json").write_text("{}", encoding="utf-8")
    before = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))
    if problem == "in use":
        with output_folder(out):  # another run holds the folder
            code = main(COMMANDS[command](out))
        before = []
    else:
        code = main(COMMANDS[command](out))
    err = capsys.readouterr().err
    assert code == 2
    assert no_work == []
    assert err.count("\n") == 1 and expected in err and str(out.name) in err
    if problem != "in use":
        assert sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*")) == before


@pytest.mark.parametrize("command", ["run", "area run"])
def test_parquet_without_pyarrow_is_refused_before_any_work(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    no_work: list[str],
    command: str,
) -> None:
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow raises ImportError
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    out = tmp_path / "out"
    assert main([*COMMANDS[command](out), "--format", "parquet"]) == 2
    err = capsys.readouterr().err
    assert no_work == []
    assert err.count("\n") == 1 and "pip install 'sprayarm[parquet]'" in err
    assert not out.exists()
    assert os.listdir(tmp_path) == []


def test_missing_point_cloud_writers_are_refused_before_an_area_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], no_work: list[str]
) -> None:
    monkeypatch.setitem(sys.modules, "laspy", None)
    assert main(COMMANDS["area run"](tmp_path / "out")) == 2
    assert no_work == [] and "laspy" in capsys.readouterr().err
    assert os.listdir(tmp_path) == []


def test_a_bad_json_path_for_bench_is_refused_before_measuring(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import sprayarm.bench

    def measure(*args: object, **kwargs: object) -> None:
        raise _WorkStartedError("bench")

    monkeypatch.setattr(sprayarm.bench, "run", measure)
    for path in (tmp_path, tmp_path / "missing" / "bench.json"):
        with pytest.raises(SystemExit) as stop:
            main(["bench", "--quick", "--json", str(path)])
        assert stop.value.code == 2
        assert "--json" in capsys.readouterr().err


TRANSLATION_CONSTRAINED = (scenarios_dir() / "tunnel-translation.yaml").read_text(encoding="utf-8")


def test_a_run_the_supervisor_stops_exits_4(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The static constraints cannot follow the translation (telescope 1 held): the
    supervisor stops the run ("blocked" at telescope 2's end of stroke); the summary and
    the files are written, stderr says where it stopped, and the exit code is 4."""
    scenario = tmp_path / "translation.yaml"
    text = TRANSLATION_CONSTRAINED.replace("method: nullspace", "method: constrained")
    assert text != TRANSLATION_CONSTRAINED
    scenario.write_text(text, encoding="utf-8")
    out = tmp_path / "out"
    assert main(["run", str(scenario), "--out", str(out)]) == 4
    captured = capsys.readouterr()
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["fault"] == "blocked" and not summary["completed"]
    assert f"stopped: blocked at t = {summary['duration_s']:.2f} s" in captured.err
    assert captured.err.count("\n") == 1
    assert "tunnel-translation: constrained" in captured.out  # the summary as for any run
    assert (out / "timeseries.csv").stat().st_size > 1000 and (out / "report.html").exists()


def test_a_completed_run_exits_0_quietly(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A complete run: exit 0, nothing on stderr (no progress bar: stderr is not a terminal)."""
    assert main(["run", str(SHORT), "--out", str(tmp_path / "out")]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    assert f"summary: {tmp_path / 'out' / 'summary.json'}" in captured.out


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def _fast_compare(monkeypatch: pytest.MonkeyPatch) -> None:
    """compare() without its runs: every run refused at once, the section reach a stub."""
    import sprayarm.sim.compare as comparison

    def refuse(*args: object, **kwargs: object) -> None:
        raise ScenarioError("start pose out of reach")

    def reach(robot: object, method: str) -> dict[str, Any]:
        return {"profile": "T10.5", "share": 0.5, "nozzle_yz_m": [], "reached": []}

    monkeypatch.setattr(comparison, "run_scenario", refuse)
    monkeypatch.setattr(comparison, "section_reach", reach)


def test_compare_shows_a_progress_bar_on_a_terminal_only(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from sprayarm.sim.compare import compare

    _fast_compare(monkeypatch)
    compare(tmp_path / "quiet", speeds=(0.3,), suite=("crown-arc",))
    assert capsys.readouterr().err == ""  # stderr is not a terminal
    terminal = _Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    monkeypatch.setenv("COLUMNS", "200")  # the bar is cut to the terminal's width
    compare(tmp_path / "shown", speeds=(0.3,), suite=("crown-arc",))
    shown = terminal.getvalue()
    # 5 candidates (3 q3 values for the static constraints, 1 null space, 1 limits) and 3
    # section reaches
    assert shown.count("\rcompare: [") == 8
    assert "   8/8 runs, section reach, limits" in shown and shown.endswith("\n")
    assert "[####################]" in shown
    assert capsys.readouterr().out == ""  # nothing on stdout any more


def test_cli_compare_writes_its_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    _fast_compare(monkeypatch)
    out = tmp_path / "out"
    assert main(["compare", "--quick", "--out", str(out)]) == 0
    names = sorted(os.listdir(out))
    assert names == [".sprayarm-files", "comparison.json", "comparison.md"]
    assert f"wrote {out / 'comparison.md'}" in capsys.readouterr().out
    assert sorted(os.listdir(tmp_path)) == ["out"]  # no lock file, no leftovers


def test_an_error_during_the_work_leaves_out_as_it_was(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A scenario that fails inside the run (here a stand-in raising ScenarioError after
    the checks): exit 2, the previous folder unchanged, no leftovers."""
    import sprayarm.sim.run

    out = tmp_path / "out"
    assert main(["run", str(SHORT), "--out", str(out)]) == 0
    before = {name: (out / name).read_bytes() for name in os.listdir(out)}

    def fail(*args: object, **kwargs: object) -> None:
        raise ScenarioError("the start pose is not reachable")

    monkeypatch.setattr(sprayarm.sim.run, "run_scenario", fail)
    assert main(["run", str(SHORT), "--out", str(out)]) == 2
    assert "the start pose is not reachable" in capsys.readouterr().err
    assert {name: (out / name).read_bytes() for name in os.listdir(out)} == before
    assert sorted(os.listdir(tmp_path)) == ["out"]


def _site(tmp_path: Path, section: str) -> Path:
    text = (Path(__file__).resolve().parents[1] / "descriptions" / "sc30" / "site.yaml").read_text(
        encoding="utf-8"
    )
    path = tmp_path / "site.yaml"
    path.write_text(text[: -len("...\n")] + section + "...\n", encoding="utf-8")
    return path


def test_a_run_takes_the_machine_of_its_params_file_and_machine_sim_overrides_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    params = _site(tmp_path, "machine:\n  backend: canopen\n")
    assert main(["run", str(SHORT), "--params", str(params), "--out", str(tmp_path / "bus")]) == 0
    bus = json.loads((tmp_path / "bus" / "summary.json").read_text(encoding="utf-8"))
    assert bus["machine"] == "canopen" and bus["bus"]["syncs"] > 1000 and bus["bus"]["bus_load"] is None
    sim = ["run", str(SHORT), "--params", str(params), "--machine", "sim", "--out", str(tmp_path / "sim")]
    assert main(sim) == 0
    assert json.loads((tmp_path / "sim" / "summary.json").read_text(encoding="utf-8"))["machine"] == "sim"
    capsys.readouterr()
    slow_bus = _site(tmp_path, "machine:\n  backend: canopen\n  can_bitrate: 1 Mbit/s\n")  # the run's 1 kHz
    assert main(["run", str(SHORT), "--params", str(slow_bus), "--out", str(tmp_path / "slow")]) == 2
    assert "does not fit the bus" in capsys.readouterr().err


def test_the_station_refuses_live_options_with_a_replay(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["demo", "--replay", str(tmp_path / "p.sqlite"), "--machine", "canopen"])
    assert code == 2
    assert "machine are for a live controller, not a replay" in capsys.readouterr().err


def test_the_station_on_a_bus_too_slow_for_its_rate_is_refused_before_it_serves(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    site = _site(tmp_path, "machine:\n  can_bitrate: 1 Mbit/s\n")
    assert main(["demo", "--site", str(site), "--port", "0", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "does not fit the bus" in err and "at least 2.85 ms (351 Hz)" in err
    assert not (tmp_path / "out").exists()
