"""The comparison with the three methods on any scenario files (sprayarm compare
--scenarios FILE... --methods M...), and the limits method in the closed loop."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sprayarm.cli import main
from sprayarm.errors import ScenarioError
from sprayarm.sim.compare import METHODS, compare, scenario_files, with_speed
from sprayarm.sim.run import run_scenario
from sprayarm.sim.scenario import load_scenario

LINE = """format: sprayarm-scenario/1
name: {name}
description: a short stroke, not one of the shipped scenarios
method: nullspace
control_rate: 1000 Hz
seed: 4
trajectory:
  kind: line
  from: {{x: 8 m, y: -3.2 m, z: 2.0 m, alpha: 90 deg, beta: 0 deg}}
  to: {{x: 8.6 m, y: -3.2 m, z: 2.6 m, alpha: 90 deg, beta: 0 deg}}
  speed: 0.3 m/s
"""
STREAM = """format: sprayarm-scenario/1
name: stream
trajectory:
  kind: stream
  file: input.csv
  start: {x: 7.5 m, y: 0 m, z: 5.8 m, alpha: 0 deg, beta: 0 deg}
"""


def _line(folder: Path, name: str = "short-stroke") -> Path:
    path = folder / f"{name}.yaml"
    path.write_text(LINE.format(name=name), encoding="utf-8")
    return path


def test_compare_runs_any_scenario_file_with_the_chosen_methods(tmp_path: Path) -> None:
    """A scenario file the suite does not hold, two methods at two speeds: comparison.json
    keeps its shape (scenarios.NAME.methods.METHOD with the three figures)."""
    scenarios = scenario_files((_line(tmp_path),))
    compare(tmp_path / "out", speeds=(0.3, 1.0), scenarios=scenarios, methods=("nullspace", "limits"),
            progress=False)  # fmt: skip
    data = json.loads((tmp_path / "out" / "comparison.json").read_text(encoding="utf-8"))
    methods = data["scenarios"]["short-stroke"]["methods"]
    assert methods.keys() == {"nullspace", "limits"}
    for entry in methods.values():
        assert entry["highest_tracked_speed_m_s"] in (0.3, 1.0)
        assert entry["oil_per_metre_l"] > 0 and entry["peak_pump_demand_lpm"] > 0
        assert [r["speed_m_s"] for r in entry["runs"]] == [0.3, 1.0]
    assert data["section_reach"].keys() == {"nullspace", "limits"}
    text = (tmp_path / "out" / "comparison.md").read_text(encoding="utf-8")
    assert "| short-stroke | limits |" in text and "Limits, speed:" in text


def test_scenario_files_are_checked_before_any_run(tmp_path: Path) -> None:
    """A trajectory without a nozzle speed, and two files of one name: ScenarioError
    naming the file."""
    stream = tmp_path / "stream.yaml"
    stream.write_text(STREAM, encoding="utf-8")
    rows = "time_s,vx,vy,vz,wx,wy,wz\n0.000,0,0,0,0,0,0\n0.020,0,0,0,0,0,0\n"
    (tmp_path / "input.csv").write_text(rows, encoding="utf-8")
    with pytest.raises(ScenarioError, match=r"stream\.yaml: trajectory: kind 'stream' has no nozzle speed"):
        scenario_files((_line(tmp_path), stream))
    other = tmp_path / "other"
    other.mkdir()
    with pytest.raises(ScenarioError, match="is the name of another scenario file"):
        scenario_files((_line(tmp_path), _line(other)))
    with pytest.raises(ScenarioError, match="methods: 'fastest' is not valid"):
        compare(tmp_path / "out", scenarios=[], methods=("fastest",), progress=False)  # type: ignore[arg-type]


def test_cli_compare_takes_scenarios_and_methods(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """sprayarm compare --scenarios FILE --methods limits --quick: exit 0, the folder
    written; a bad file: exit 2 before any run, the folder not created."""
    out = tmp_path / "out"
    assert main(["compare", "--quick", "--scenarios", str(_line(tmp_path)), "--methods", "limits",
                 "--out", str(out)]) == 0  # fmt: skip
    data = json.loads((out / "comparison.json").read_text(encoding="utf-8"))
    assert list(data["scenarios"]["short-stroke"]["methods"]) == ["limits"]
    assert "comparison.md" in capsys.readouterr().out
    missing = tmp_path / "nowhere.yaml"
    assert main(["compare", "--scenarios", str(missing), "--out", str(tmp_path / "bad")]) == 2
    assert "nowhere.yaml" in capsys.readouterr().err and not (tmp_path / "bad").exists()


def test_the_default_methods_are_all_three() -> None:
    assert METHODS == ("constrained", "nullspace", "limits")


def test_limits_keeps_a_fast_path_within_the_pump(tmp_path: Path) -> None:
    """The short stroke at 2 m/s with the limits method: the pump's demand stays within
    its supply (160 L/min) over the whole run and the nozzle stays on the path (within the
    10 mm of the comparison), slowed down where the limits require."""
    base = load_scenario(_line(tmp_path))
    result = run_scenario(with_speed(base, "limits", 2.0), progress=False)
    summary = result.summary
    assert summary["completed"] and summary["fault"] is None
    assert summary["saturation_time_s"] > 0.5  # the limits slowed it down (nominal 0.85 s)
    assert summary["path_duration_s"] > 1.2 * summary["nominal_path_duration_s"]
    assert summary["peak_pump_demand_lpm"] <= 160.0
    assert summary["tracking_error_max_m"] <= 0.010


def test_compare_on_a_local_cluster_is_the_serial_comparison(tmp_path: Path) -> None:
    """The same comparison serially and as Dask tasks on a LocalCluster of 2 worker
    processes: identical comparison.json."""
    from sprayarm.sim.sweep import dask_client

    scenarios = scenario_files((_line(tmp_path),))
    options = {
        "speeds": (0.3, 1.0),
        "scenarios": scenarios,
        "methods": ("nullspace", "limits"),
        "progress": False,
    }
    serial = compare(tmp_path / "serial", **options)  # type: ignore[arg-type]
    with dask_client(workers=2) as client:
        assert client is not None and len(client.scheduler_info()["workers"]) == 2
        parallel = compare(tmp_path / "dask", client=client, **options)  # type: ignore[arg-type]
    assert parallel == serial
    assert (tmp_path / "dask" / "comparison.json").read_bytes() == (
        tmp_path / "serial" / "comparison.json"
    ).read_bytes()


def test_a_scenario_file_may_name_the_limits_method(tmp_path: Path) -> None:
    """method: limits is read from a file; an unknown method names the valid ones."""
    path = _line(tmp_path)
    path.write_text(path.read_text(encoding="utf-8").replace("method: nullspace", "method: limits"))
    assert load_scenario(path).method == "limits"
    path.write_text(path.read_text(encoding="utf-8").replace("method: limits", "method: fastest"))
    with pytest.raises(
        ScenarioError, match="method: fastest is not valid; valid: nullspace, constrained, limits"
    ):
        load_scenario(path)


def test_a_scheduler_that_does_not_answer_is_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--scheduler naming an address where no Dask scheduler listens: exit 2 after the
    connection's 10 s timeout, naming the address, before any run; --workers 0 likewise."""
    out = tmp_path / "out"
    line = str(_line(tmp_path))
    assert main(["compare", "--scenarios", line, "--scheduler", "tcp://127.0.0.1:9", "--out", str(out)]) == 2
    assert "scheduler: 'tcp://127.0.0.1:9': no Dask scheduler answered there" in capsys.readouterr().err
    assert main(["compare", "--scenarios", line, "--workers", "0", "--out", str(out)]) == 2
    assert "workers: 0 is not valid" in capsys.readouterr().err
    assert not out.exists()
