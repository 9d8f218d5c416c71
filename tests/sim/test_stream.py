"""Recorded space-mouse streams: reading, and the Cartesian mode in the closed loop."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sprayarm.errors import StreamError
from sprayarm.io.streams import Stream, read_stream
from sprayarm.sim.run import run_scenario
from sprayarm.sim.scenario import Scenario, StreamPath, load_scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
START = np.array([7.5, 0.0, 5.8, 0.0, 0.0])
HEADER = "time_s,vx,vy,vz,wx,wy,wz\n"


def stream(times: np.ndarray, deflections: np.ndarray) -> Stream:
    return Stream(np.asarray(times, dtype=float), np.asarray(deflections, dtype=float), "test")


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
    assert result.summary["input"]["rejected_ticks"] == 20  # one NaN sample, newest for 20 ms
    assert result.summary["path_length_m"] > 0.5


def write_stream(path: Path, times: np.ndarray, samples: np.ndarray) -> Path:
    rows = [HEADER.strip()] + [
        ",".join(f"{v:.6g}" for v in (t, *s)) for t, s in zip(times, samples, strict=True)
    ]
    path.write_text("\n".join(rows) + "\n", encoding="utf-8")
    return path


def stream_scenario(file: Path, **options: float) -> Scenario:
    spec = StreamPath(file=file, start=(7.5, 0.0, 5.8, 0.0, 0.0), **options)  # type: ignore[arg-type]
    return Scenario(name="stream-test", trajectory=spec, seed=3)


def test_a_released_stick_stops_the_arm_at_once_whatever_the_saturation(tmp_path: Path) -> None:
    """Full deflection asking 0.8 m/s along the tunnel, more than the arm can follow:
    the command advances only as far as the arm follows, so it never runs ahead; when the
    stick is released the nozzle stops within the ramp of the command (0.6 m/s^2), not
    after catching up with a path integrated ahead of it."""
    times = np.arange(0.0, 6.0, 0.02)
    samples = np.zeros((len(times), 6))
    samples[(times > 0.1) & (times < 3.0), 0] = 1.0
    file = write_stream(tmp_path / "push.csv", times, samples)
    run = run_scenario(stream_scenario(file, max_linear_speed_m_s=0.8, max_tcp_speed_m_s=0.8))
    assert run.summary["completed"] and run.fault is None
    saturated = (run.sigma * run.mu < 0.999) & (run.time_s > 0.5) & (run.time_s < 3.5)
    assert saturated.sum() > 500  # the arm could not follow the command
    lag = np.linalg.norm(run.x_ref[:, :3] - run.x[:, :3], axis=1)
    assert lag.max() < 0.02  # the command never ran ahead of the arm
    every = 50  # speeds over 50 ms
    speed = np.linalg.norm(np.diff(run.x[::every, :3], axis=0), axis=1) / (every * 1e-3)
    t = run.time_s[::every][1:]
    released = 0.5 + 3.0  # the operator starts after the 0.5 s settling
    reached = speed[t < released].max()
    assert reached > 0.45
    stopped_after = released + 0.1 + reached / 0.6 + 0.1  # timeout, ramp, servo settling
    assert speed[t > stopped_after].max() < 0.01
    still = run.time_s > stopped_after
    assert np.linalg.norm(run.x[still, :3][-1] - run.x[still, :3][0]) < 3e-3


def test_a_stream_lost_while_deflected_does_not_move_the_arm_when_it_returns(tmp_path: Path) -> None:
    """Deflected, 1 s silent (unplugged), back deflected: the arm stops within the
    watchdog and its ramp, and does not move again until the input was neutral."""
    times = np.r_[np.arange(0.0, 1.0, 0.02), np.arange(2.0, 4.0, 0.02)]
    samples = np.zeros((len(times), 6))
    samples[1:, 0] = 0.6
    samples[(times >= 3.0) & (times < 3.1), 0] = 0.0  # neutral, then deflected again
    file = write_stream(tmp_path / "gap.csv", times, samples)
    run = run_scenario(stream_scenario(file))
    t = run.time_s - 0.5  # stream time (the operator starts after the settling)
    x = run.x[:, 0]
    back = (t > 2.0) & (t < 3.0)  # deflected again, but after a loss
    assert np.ptp(x[back]) < 1e-3
    assert x[t > 3.9].max() - x[(t > 3.0) & (t < 3.1)].max() > 0.05  # moves after neutral
    assert run.summary["input"]["losses"] >= 1


def test_a_sample_reaches_the_valves_in_the_tick_it_arrives(tmp_path: Path) -> None:
    """Two streams that differ in one sample (received at 1.0 s): every valve command
    before that tick is the same to the bit, and the tick that receives the sample
    already commands the valves differently."""
    times = np.arange(0.0, 2.0, 0.02)
    samples = np.zeros((len(times), 6))
    samples[(times > 0.5), 0] = 0.5
    changed = samples.copy()
    arrival = int(np.flatnonzero(np.isclose(times, 1.0))[0])
    changed[arrival, 1] = 0.9  # one sample deflected sideways as well
    runs = [
        run_scenario(stream_scenario(write_stream(tmp_path / f"{k}.csv", times, s)))
        for k, s in enumerate((samples, changed))
    ]
    first, second = (r.valve_command for r in runs)
    assert first is not None and second is not None
    tick = round((0.5 + 1.0) / 1e-3)  # the operator's stream starts after the 0.5 s settling
    assert np.array_equal(first[:tick], second[:tick])
    assert np.abs(first[tick] - second[tick]).max() > 1e-6
