"""The automatic mode end to end (scenarios/automatic-t10.5.yaml): scan, a recorded
operator stream through the watchdog, the closed loop, and the distance and angle
deviations from the measured wall and from the true rock."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from sprayarm.cli import main
from sprayarm.errors import ScenarioError
from sprayarm.io.streams import read_stream
from sprayarm.sim.area_run import AreaRun
from sprayarm.sim.automatic_run import run_automatic
from sprayarm.sim.compare import scenarios_dir
from sprayarm.sim.scenario import AutomaticPath, load_scenario

SCENARIO = scenarios_dir() / "automatic-t10.5.yaml"


def dry(**changes: object) -> object:
    """The scenario without concrete (and with other trajectory changes)."""
    base = load_scenario(SCENARIO)
    assert isinstance(base.trajectory, AutomaticPath)
    return dataclasses.replace(
        base, trajectory=dataclasses.replace(base.trajectory, flow_m3s=None, **changes)
    )


@pytest.fixture(scope="module")
def dry_run() -> AreaRun:
    return run_automatic(dry())  # type: ignore[arg-type]


def test_keeps_stand_off_and_normal_to_the_rock(dry_run: AreaRun) -> None:
    """The nozzle the loop moved: within 3 mm of the stand-off and 0.5 deg of the normal
    of the measured wall; against the true rock within 20 mm and 5 deg (the fit's cells
    smooth the rock, and at the scan's edge the model ends); the operator's pushes
    reach the edge, which holds the nozzle; the 0.3 s gap in the stream stops it."""
    result = dry_run
    a = result.automatic
    assert a is not None and result.summary is not None and result.summary["completed"]
    assert a["wall_travel_m"] > 4.5  # the aim point: 2.4 m along the tunnel and 2.6 m across
    assert a["held_at_edge_ticks"] > 1000
    assert 200 <= a["stale_ticks"] <= 320  # 0.3 s without samples, less the 0.1 s timeout
    commanded = a["commanded_vs_wall_model"]
    assert commanded["distance_error_max_m"] < 1e-6 and commanded["angle_error_max_rad"] < 1e-6
    nozzle = a["nozzle_vs_wall_model"]
    assert nozzle["samples"] > 1500
    assert nozzle["distance_error_max_m"] < 3e-3
    assert nozzle["angle_error_max_rad"] < math.radians(0.5)
    rock = a["nozzle_vs_rock"]
    assert rock["distance_error_max_m"] < 0.02
    assert rock["angle_error_max_rad"] < math.radians(5.0)
    measured = a["nozzle_vs_rock_on_measured_wall"]
    assert measured["samples"] > 1500
    assert measured["distance_error_max_m"] < 0.01
    assert measured["distance_error_rms_m"] < 3e-3
    assert measured["angle_error_rms_rad"] < math.radians(1.0)
    assert result.layer is None and result.status == "guided"


def test_watchdog_turns_a_gap_in_the_stream_into_no_command(dry_run: AreaRun) -> None:
    """The recorded stream has one gap longer than the timeout: the mode counts the
    silent ticks as stale (no command: the commanded pose holds) and the gap as a loss."""
    stream = read_stream(scenarios_dir() / "automatic.csv")
    gap = np.flatnonzero(np.diff(stream.time_s) > 0.1)
    assert len(gap) == 1
    run = dry_run.run
    assert run is not None and run.live_input is not None
    silent_s = stream.time_s[gap[0] + 1] - stream.time_s[gap[0]] - 0.1
    assert run.live_input["stale_ticks"] >= round(silent_s * 1000) - 1
    assert run.live_input["losses"] == 1
    t = run.time_s - 0.5 - stream.time_s[0]  # stream time: the operator starts after the settling
    silent = (t > stream.time_s[gap[0]] + 0.1 + 2e-3) & (t < stream.time_s[gap[0] + 1] - 1e-3)
    speed = np.linalg.norm(np.diff(run.x_ref[:, :3], axis=0), axis=1)[silent[1:]] / 1e-3
    assert silent.sum() > 200
    assert np.all(np.diff(speed) <= 1e-9)  # no command: the commanded speed only ramps down
    assert speed[0] - speed[-1] > 0.1  # at 0.6 m/s^2 over the 0.2 s without a command


def test_start_outside_the_scan_is_refused() -> None:
    with pytest.raises(ScenarioError, match=r"trajectory\.start.*outside the scanned area"):
        run_automatic(dry(start_station_m=10.0))  # type: ignore[arg-type]


def test_sprayed_run_writes_its_files(tmp_path: Path) -> None:
    """With concrete: the layer is measured by the second scan and the files are written;
    the scanned and deposited layers agree within the scanner's noise."""
    assert main(["run", str(SCENARIO), "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text(encoding="utf-8"))
    assert summary["status"] == "sprayed"
    assert summary["concrete_sprayed_m3"] > 0.03
    compare = summary["scan_vs_deposited"]
    assert abs(compare["mean_difference_mm"]) < compare["scanner_range_noise_mm"] / 3
    for name in ("thickness.las", "thickness.ply", "report.html", "timeseries.csv", "scan_before.las"):
        assert (tmp_path / name).stat().st_size > 1000
