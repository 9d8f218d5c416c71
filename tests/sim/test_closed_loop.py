"""The closed loop: determinism, flow conservation, path-keeping saturation, both
methods, the supervisor, and the files of a run."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from sprayarm.cli import main
from sprayarm.sim.run import RunResult, run_scenario
from sprayarm.sim.scenario import ArcPath, LinePath, Scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
ARC = Scenario(
    name="short-arc",
    trajectory=ArcPath(station_m=8.0, from_rad=-0.3, to_rad=0.3, stand_off_m=1.5, speed_m_s=0.3),
    seed=5,
)
FAST_TRANSLATION = Scenario(
    name="fast-translation",
    trajectory=LinePath(start=(7.0, 0.0, 5.95, 0.0, 0.0), end=(9.5, 0.0, 5.95, 0.0, 0.0), speed_m_s=1.0),
    seed=6,
)


@pytest.fixture(scope="module")
def arc_run() -> RunResult:
    return run_scenario(ARC)


@pytest.fixture(scope="module")
def fast_run() -> RunResult:
    return run_scenario(FAST_TRANSLATION)


def test_same_seed_same_run(arc_run: RunResult) -> None:
    """A scenario and its seed fix the run bit for bit; another seed changes the noise."""
    again = run_scenario(ARC)
    np.testing.assert_array_equal(again.q, arc_run.q)
    np.testing.assert_array_equal(again.flows_m3s, arc_run.flows_m3s)
    other = run_scenario(dataclasses.replace(ARC, seed=99))
    assert not np.array_equal(other.q, arc_run.q)
    assert np.abs(other.q - arc_run.q[: len(other.q)]).max() < 1e-3  # noise, not a new run


def test_follows_the_path(arc_run: RunResult) -> None:
    """The arc at 0.3 m/s completes within 5 mm and 0.1 deg, unsaturated."""
    s = arc_run.summary
    assert s["completed"] and s["fault"] is None
    assert s["tracking_error_max_m"] < 5e-3
    assert s["angle_error_max_rad"] < math.radians(0.1)
    assert s["saturation_time_s"] == 0.0
    assert s["path_duration_s"] == pytest.approx(s["nominal_path_duration_s"], abs=2e-3)


def test_oil_flow_never_exceeds_the_pump(arc_run: RunResult, fast_run: RunResult) -> None:
    """Per tick the joints' oil flows sum to at most the pump's flow (flow sharing)."""
    for run in (arc_run, fast_run):
        total = np.abs(run.flows_m3s).sum(axis=1)
        assert total.max() <= run.pump_limit_m3s * (1 + 1e-9)
        np.testing.assert_allclose(run.summary["oil_l"], total.sum() * 1e-3 * 1000.0, rtol=1e-9)


def test_saturation_keeps_the_path(fast_run: RunResult) -> None:
    """At 1 m/s the telescopes and the pump cannot keep up: the nozzle slows down (sigma
    < 1, the limiting joint or the pump reported each tick) and stays on the path."""
    s = fast_run.summary
    assert s["completed"]
    assert s["saturation_time_s"] > 1.0
    assert fast_run.sigma.min() < 0.7
    limiting = set(np.unique(fast_run.limited_by[fast_run.sigma < 0.99]).astype(int))
    assert limiting and limiting <= set(range(9))
    assert s["path_duration_s"] > 1.2 * s["nominal_path_duration_s"]
    assert s["tracking_error_max_m"] < 10e-3
    assert s["peak_pump_demand_lpm"] <= s["pump_limit_lpm"]


def test_constrained_method_runs_and_stops_when_unreachable() -> None:
    """Paper 3.1 in the loop: the short arc completes; a translation beyond what q3 =
    0.6 m allows stops with a fault instead of leaving the path: its setpoints brake at
    telescope 2's end of stroke (less the margin), the path cannot advance ('blocked')
    before the solver runs out of solutions."""
    arc = run_scenario(dataclasses.replace(ARC, method="constrained"))
    assert arc.summary["completed"] and arc.summary["tracking_error_max_m"] < 5e-3
    far = dataclasses.replace(
        FAST_TRANSLATION,
        method="constrained",
        trajectory=LinePath(start=(7.0, 0.0, 5.95, 0.0, 0.0), end=(10.5, 0.0, 5.95, 0.0, 0.0), speed_m_s=0.5),
    )
    result = run_scenario(far)
    assert not result.summary["completed"]
    assert result.summary["fault"] == "blocked"
    assert result.summary["tracking_error_max_m"] < 10e-3
    assert result.q_set[:, 5].max() <= 3.0 - 0.005 + 1e-9  # telescope 2, stroke 3 m


def test_cli_run_writes_the_files(tmp_path: Path) -> None:
    """`sprayarm run` writes the time series, summary.json (strict JSON with the named
    figures) and report.html; Parquet reads back with pyarrow."""
    scenario = tmp_path / "s.yaml"
    scenario.write_text(
        "format: sprayarm-scenario/1\nname: cli\ntrajectory:\n  kind: arc\n  station: 8 m\n"
        "  from: -5 deg\n  to: 5 deg\n  stand_off: 1.5 m\n  speed: 0.3 m/s\n",
        encoding="utf-8",
    )
    assert main(["run", str(scenario), "--out", str(tmp_path / "out"), "--format", "parquet"]) == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text(), parse_constant=lambda c: 1 / 0)
    for key in (
        "method",
        "duration_s",
        "tracking_error_max_m",
        "tracking_error_rms_m",
        "angle_error_max_rad",
        "oil_l",
        "peak_pump_demand_lpm",
        "saturation_time_s",
        "realtime_factor",
    ):
        assert key in summary
    import pyarrow.parquet as pq

    table = pq.read_table(tmp_path / "out" / "timeseries.parquet")
    assert table.num_rows > 100 and "q_telescope_1" in table.column_names
    report = (tmp_path / "out" / "report.html").read_text(encoding="utf-8")
    assert "plotly" in report.lower() and "oil flows against the pump limit" in report


def test_cli_run_reports_a_bad_scenario(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A scenario with a wrong unit: exit code 2 and the line and field on stderr."""
    scenario = tmp_path / "bad.yaml"
    scenario.write_text(
        "format: sprayarm-scenario/1\nname: bad\ntrajectory:\n  kind: arc\n  station: 8 m\n"
        "  from: -5 deg\n  to: 5 deg\n  stand_off: 1.5 deg\n  speed: 0.3 m/s\n",
        encoding="utf-8",
    )
    assert main(["run", str(scenario), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "line 8" in err and "trajectory.stand_off" in err
    assert not (tmp_path / "out").exists()
