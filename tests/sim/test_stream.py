"""Recorded space-mouse streams: reading, watchdog, rejection, and the closed loop."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sprayarm.control import CartesianConfig, Frame
from sprayarm.errors import StreamError
from sprayarm.io.streams import Stream, read_stream
from sprayarm.sim.run import run_scenario
from sprayarm.sim.scenario import load_scenario
from sprayarm.sim.stream import stream_path

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
START = np.array([7.5, 0.0, 5.8, 0.0, 0.0])
HEADER = "time_s,vx,vy,vz,wx,wy,wz\n"


def stream(times: np.ndarray, deflections: np.ndarray) -> Stream:
    return Stream(np.asarray(times, dtype=float), np.asarray(deflections, dtype=float), "test")


def test_constant_push_moves_at_the_scaled_speed() -> None:
    """Full x deflection for 2 s: the nozzle moves along x at max_linear_speed, after
    the acceleration ramp, and nothing else changes."""
    times = np.arange(0.0, 2.0, 0.02)
    push = np.zeros((len(times), 6))
    push[:, 0] = 1.0
    table, counts = stream_path(stream(times, push), START, config=CartesianConfig(max_linear_speed=0.2))
    assert counts["rejected"] == counts["stale"] == 0
    speed = np.linalg.norm(table.dxds[:, :3], axis=1)
    assert speed.max() == pytest.approx(0.2, rel=1e-6)
    np.testing.assert_allclose(table.x[:, 1:], np.broadcast_to(START[1:], table.x[:, 1:].shape), atol=1e-12)


def test_gap_in_the_stream_stops_the_nozzle() -> None:
    """No sample for 1 s (mouse unplugged while deflected): the watchdog declares the
    stream stale and the nozzle ramps to a stop (0.6 m/s^2 from 0.3 m/s: 0.5 s after
    the 0.1 s timeout); the last command is never repeated."""
    times = np.r_[np.arange(0.0, 1.0, 0.02), np.arange(2.0, 3.0, 0.02)]
    push = np.zeros((len(times), 6))
    push[:, 0] = 1.0
    table, counts = stream_path(stream(times, push), START, timeout_s=0.1)
    assert counts["stale"] > 800
    during_gap = (table.s > 1.65) & (table.s < 1.95)
    assert np.abs(table.dxds[during_gap, 0]).max() < 1e-9


def test_rejected_sample_holds() -> None:
    """A NaN sample is rejected whole while it is the newest: the velocity ramps towards
    zero (0.6 m/s^2) and comes back once valid samples arrive."""
    times = np.arange(0.0, 2.0, 0.02)
    push = np.zeros((len(times), 6))
    push[:, 0] = 0.5
    push[50:60, 0] = np.nan  # 0.2 s of corrupt samples
    table, counts = stream_path(stream(times, push), START)
    assert counts["rejected"] == 200
    speed = table.dxds[:, 0]
    steady = 0.3 * (0.5 - 0.05) / (1 - 0.05)  # deadband 0.05, 0.3 m/s at full deflection
    assert speed[np.searchsorted(table.s, 0.99)] == pytest.approx(steady, rel=1e-6)
    assert speed[np.searchsorted(table.s, 1.19)] < steady - 0.1
    assert speed[np.searchsorted(table.s, 1.7)] == pytest.approx(steady, rel=1e-6)


def test_nozzle_frame_differs_from_vehicle_frame() -> None:
    """With the jet tilted, a push along the nozzle's x is not the vehicle's x."""
    times = np.arange(0.0, 1.0, 0.02)
    push = np.zeros((len(times), 6))
    push[:, 2] = 1.0  # along the jet in the nozzle frame, up in the vehicle frame
    tilted = START.copy()
    tilted[4] = 0.5
    vehicle, _ = stream_path(stream(times, push), tilted, frame=Frame.VEHICLE)
    nozzle, _ = stream_path(stream(times, push), tilted, frame=Frame.NOZZLE)
    assert abs(vehicle.x[-1, 0] - tilted[0]) < 1e-12
    assert nozzle.x[-1, 0] - tilted[0] > 0.05  # sin(0.5) of the motion goes along x


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("time,vx\n0,0\n", "line 1: the header"),
        (HEADER + "0,0,0,0,0,0,0\n0,0,0,0\n", "line 3: 4 fields"),
        (HEADER + "0,0,0,0,0,0,0\n0.1,a,0,0,0,0,0\n", "line 3"),
        (HEADER + "0,0,0,0,0,0,0\n0,0,0,0,0,0,0\n", "line 3: time"),
        (HEADER + "0,0,0,0,0,0,0\n", "at least two samples"),
    ],
)
def test_bad_stream_files(tmp_path: Path, text: str, problem: str) -> None:
    """A bad header, field count, number, time order or length names the file and line."""
    path = tmp_path / "s.csv"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(StreamError) as info:
        read_stream(path)
    assert str(path) in str(info.value) and problem in str(info.value)


def test_stream_scenario_runs_in_the_closed_loop() -> None:
    """scenarios/space-mouse.yaml: the arm follows the commanded path within 5 mm."""
    scenario = load_scenario(SCENARIOS / "space-mouse.yaml")
    result = run_scenario(scenario)
    assert result.summary["completed"]
    assert result.summary["tracking_error_max_m"] < 5e-3
    assert "rejected" in result.summary["path"]
    assert result.summary["path_length_m"] > 0.5
