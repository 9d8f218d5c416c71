"""The run budget (sim.budget): a run's ticks, simulated time and memory from its
scenario, refused before any work starts when beyond a bound; and the part of a long
tunnel an area run meshes."""

from __future__ import annotations

import math
import re
import tracemalloc
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sprayarm.errors import ScenarioError, StreamError
from sprayarm.robot import Robot, load_robot
from sprayarm.sim import budget
from sprayarm.sim.area_run import rock_wall, run_area_spray, scan_grid
from sprayarm.sim.budget import MAX_SIMULATED_S, Budget, check_budget, mesh_stations
from sprayarm.sim.compare import scenarios_dir
from sprayarm.sim.scenario import ArcPath, LinePath, RasterPath, Scenario, load_scenario
from sprayarm.tunnel.raycast import MeshIndex

#: A refused scenario costs less than this at the peak [B] (the robot description, the
#: stream's ends): the runs refused here would have asked for gigabytes.
SMALL_PEAK_B = 20e6
SHIPPED = sorted(scenarios_dir().glob("*.yaml"))
SC30 = load_robot()


def scenario_with(tmp_path: Path, name: str, *edits: tuple[str, str]) -> Scenario:
    """A shipped scenario file with its text edited (old, new), loaded from tmp_path (its
    stream files copied beside it)."""
    return load_scenario(scenario_file(tmp_path, name, *edits))


def scenario_file(tmp_path: Path, name: str, *edits: tuple[str, str]) -> Path:
    """The edited scenario file of scenario_with, not loaded."""
    text = (scenarios_dir() / f"{name}.yaml").read_text(encoding="utf-8")
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new)
    for csv in scenarios_dir().glob("*.csv"):
        (tmp_path / csv.name).write_bytes(csv.read_bytes())
    path = tmp_path / f"{name}.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def peak_of(call: Callable[[], Any]) -> tuple[Any, float]:
    """(what call returned or raised, its peak of traced memory [B])."""
    tracemalloc.start()
    try:
        try:
            outcome: Any = call()
        except ScenarioError as err:
            outcome = err
        return outcome, float(tracemalloc.get_traced_memory()[1])
    finally:
        tracemalloc.stop()


# -- every shipped scenario is within the budget ----------------------------------------


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_every_shipped_scenario_passes(path: Path) -> None:
    scenario = load_scenario(path)
    found = check_budget(scenario, robot=SC30)
    assert isinstance(found, Budget)
    assert 0.0 < found.path_s < found.simulated_s <= MAX_SIMULATED_S
    dt = 1.0 / scenario.control_rate_hz
    assert found.ticks == round(found.path_s / dt) + 2 * round(scenario.settle_s / dt) + 1
    assert found.log_mb == pytest.approx(found.ticks * budget.bytes_per_tick(SC30.n_joints) / 1e6)
    assert 0.0 < found.memory_mb < budget.MAX_MEMORY_BYTES / 1e6
    assert found.plant_steps == found.ticks * scenario.plant_substeps
    if scenario.trajectory.kind in ("area", "automatic"):
        assert found.scan_readings > 0 and found.mesh_vertices > 0


@pytest.mark.parametrize(
    "name", ["crown-arc", "side-wall-stroke", "tunnel-translation", "wall-raster", "space-mouse"]
)
def test_the_estimate_is_the_path_tables_duration(name: str) -> None:
    """Without building it, the budget has the path table's nominal duration and its
    sample count (and the closed loop's ticks: the baseline runs log 27,967 and
    129,448 ticks for crown-arc and wall-raster)."""
    scenario = load_scenario(scenarios_dir() / f"{name}.yaml")
    table = scenario.path_table()
    found = check_budget(scenario, robot=SC30)
    assert found.path_s == pytest.approx(table.duration_s, abs=1e-9)
    assert found.path_samples == len(table.s)
    assert found.path_mb == pytest.approx(len(table.s) * budget.PATH_BYTES_PER_SAMPLE / 1e6)


@settings(max_examples=60, deadline=None)
@given(
    kind=st.sampled_from(["line", "arc", "raster"]),
    size=st.floats(0.05, 3.0),
    speed=st.floats(0.02, 2.0),
    spacing=st.floats(0.05, 1.0),
)
def test_the_path_duration_matches_any_path_table(
    kind: str, size: float, speed: float, spacing: float
) -> None:
    """Lines, arcs and rasters of any size and speed: the estimate is the built table's
    duration to 1e-9 s."""
    spec: LinePath | ArcPath | RasterPath
    if kind == "line":
        spec = LinePath((8.0, 3.5, 1.5, -1.5, 0.0), (8.0, 3.5 - size / 2, 1.5 + size, -1.2, 0.1), speed)
    elif kind == "arc":
        spec = ArcPath(8.0, -0.2, -0.2 + size / 3.75, 1.5, speed)
    else:
        spec = RasterPath(7.0, 7.0 + size, math.radians(90), math.radians(60), spacing, 1.5, speed)
    scenario = Scenario(name="random", trajectory=spec)
    try:
        found = check_budget(scenario, robot=SC30)
    except ScenarioError:  # refused: then the path is indeed beyond the bound
        assert scenario.path_table().duration_s + 2 * scenario.settle_s > budget.MAX_SIMULATED_S
        return
    table = scenario.path_table()
    assert found.path_s == pytest.approx(table.duration_s, abs=1e-9)
    assert found.path_samples == len(table.s)


# -- runs beyond the budget are refused before any work ----------------------------------


def refused(scenario: Scenario | Path, *patterns: str) -> ScenarioError:
    """check_budget refuses the scenario with a message matching every pattern, and its
    peak memory stays below SMALL_PEAK_B. A scenario file (a Path) that the loader itself
    refuses, naming the trajectory's line, is refused before the budget too (its own
    bound on a path's time, or on positions): that refusal is checked instead."""
    if isinstance(scenario, Path):
        loaded, peak = peak_of(lambda: load_scenario(scenario))
        if isinstance(loaded, ScenarioError):
            assert re.search(r": line \d+: trajectory", str(loaded)), str(loaded)
            assert peak < SMALL_PEAK_B, f"peak {peak / 1e6:.1f} MB"
            return loaded
        scenario = loaded
    outcome, peak = peak_of(lambda: check_budget(scenario))
    assert isinstance(outcome, ScenarioError), f"not refused: {outcome}"
    for pattern in patterns:
        assert re.search(pattern, str(outcome)), f"{pattern!r} not in {outcome}"
    assert peak < SMALL_PEAK_B, f"peak {peak / 1e6:.1f} MB"
    return outcome


@pytest.mark.parametrize("speed", ["1e-6 m/s", "1e-4 m/s"])
def test_a_crawling_line_is_refused(tmp_path: Path, speed: str) -> None:
    """side-wall-stroke at 1e-6 m/s asked the path table for 18.6 GiB; at 1e-4 m/s the
    run for 5.3 GB: both exceed 2 h of simulated time."""
    scenario = scenario_file(tmp_path, "side-wall-stroke", ("speed: 0.3 m/s", f"speed: {speed}"))
    refused(
        scenario,
        r"trajectory\.speed",
        re.escape(f"{float(speed.split(maxsplit=1)[0]):g} m/s"),
        r"7200 s",
        r"2\.5 m line",
    )


def test_a_line_of_a_thousand_kilometres_is_refused(tmp_path: Path) -> None:
    """Refused by the loader (positions beyond 10 km) or by the budget: never built."""
    scenario = scenario_file(tmp_path, "tunnel-translation", ("x: 10.5 m, y: 0 m", "x: 1000007 m, y: 0 m"))
    refused(scenario, r"trajectory\.speed", r"0\.3 m/s over the 1e\+06 m line", r"at most 7200 s")
    near = scenario_file(tmp_path, "tunnel-translation", ("x: 10.5 m, y: 0 m", "x: 9007 m, y: 0 m"))
    refused(near, r"trajectory\.speed", r"0\.3 m/s over the 9000 m line", r"at most 7200 s")


def test_a_long_settle_at_a_high_rate_is_refused(tmp_path: Path) -> None:
    """100 kHz and settle 3600 s, both inside their ranges: 7.2e8 ticks, 420 GB of logs."""
    scenario = scenario_with(
        tmp_path, "side-wall-stroke", ("control_rate: 1000 Hz", "control_rate: 100 kHz\nsettle: 3600 s")
    )
    error = refused(scenario, r"settle: 3600 s", r"control_rate: 100000 Hz", r"4 GiB of logs", r"7200 s")
    assert "MAX_LOG_BYTES" in str(error) and "MAX_SIMULATED_S" in str(error)


def test_a_high_rate_alone_is_refused_by_its_logs(tmp_path: Path) -> None:
    """wall-raster's 129 s at 100 kHz: within 2 h, but 1.3e7 ticks, 7.5 GB of logs."""
    scenario = scenario_with(tmp_path, "wall-raster", ("control_rate: 1000 Hz", "control_rate: 100 kHz"))
    error = refused(scenario, r"control_rate: 100000 Hz", r"1\.29e\+07 ticks", r"at most 4 GiB of logs")
    assert "MAX_SIMULATED_S" not in str(error)


def test_a_stream_lasting_a_billion_seconds_is_refused(tmp_path: Path) -> None:
    (tmp_path / "long.csv").write_text("time_s,vx,vy,vz,wx,wy,wz\n0,0,0,0,0,0,0\n1e9,0.5,0,0,0,0,0\n")
    scenario = scenario_with(tmp_path, "space-mouse", ("file: space-mouse.csv", "file: long.csv"))
    refused(scenario, r"trajectory\.file", r"long\.csv's samples from 0 s to 1e\+09 s", r"at most 7200 s")


def test_a_broken_stream_is_reported_as_the_reader_does(tmp_path: Path) -> None:
    """A stream whose ends do not parse is read in full, and its error names the line."""
    (tmp_path / "bad.csv").write_text("time_s,vx,vy,vz,wx,wy,wz\n0,0,0,0,0,0,0\nlater,0,0,0,0,0,0\n")
    scenario = scenario_with(tmp_path, "space-mouse", ("file: space-mouse.csv", "file: bad.csv"))
    with pytest.raises(StreamError, match=r"bad\.csv: line 3"):
        check_budget(scenario)


def test_a_huge_area_is_refused_by_its_scans_and_its_mesh(tmp_path: Path) -> None:
    """A kilometre of a 10 km tunnel scanned every 5 mm: 1.4e8 readings and 3 million
    mesh vertices, refused before the wall is meshed or scanned."""
    scenario = scenario_with(
        tmp_path,
        "auto-spray-t10.5",
        ("to: 16 m", "to: 10000 m"),
        ("station_from: 7 m", "station_from: 10 m"),
        ("station_to: 9 m", "station_to: 1010 m"),
        ("station_step: 50 mm", "station_step: 5 mm"),
    )
    refused(
        scenario,
        r"trajectory\.flow: 100 mm at 20 m3/h",
        r"the scans \(trajectory\.scan\.station_step",
        "8 GiB",
    )


def test_an_area_run_checks_its_budget_first(tmp_path: Path) -> None:
    """run_area_spray refuses the area at 100 kHz (2.4e7 ticks) before scanning."""
    scenario = scenario_with(tmp_path, "auto-spray-t10.5", ("seed: 1", "seed: 1\ncontrol_rate: 100 kHz"))
    outcome, peak = peak_of(lambda: run_area_spray(scenario))
    assert isinstance(outcome, ScenarioError) and "control_rate: 100000 Hz" in str(outcome)
    assert peak < 3 * SMALL_PEAK_B  # the analytic wall, not the mesh or the scans


# -- a long tunnel costs what the part a run needs costs -----------------------------------


def area_with_tunnel(face_m: float) -> Scenario:
    scenario = load_scenario(scenarios_dir() / "auto-spray-t10.5.yaml")
    return replace(scenario, tunnel=replace(scenario.tunnel, face_station_m=face_m))


def survey_mesh(scenario: Scenario, robot: Robot) -> Iterator[Any]:
    """The rock wall an area run scans (the margin as run_area_spray's), its mesh and the
    mesh's ray-casting index."""
    margin = 1.5 * 0.19262395540002086 + 0.1  # overlap 1.5 sigma_eff at 1.5 m, + 0.1 m
    wall = rock_wall(scenario.tunnel, stations_m=mesh_stations(scenario, margin, robot))
    yield wall
    yield wall.mesh
    yield MeshIndex(wall.mesh.vertices, wall.mesh.faces)


def test_a_long_tunnel_costs_what_twenty_metres_cost() -> None:
    """tunnel.stations.to 1000 m took 4.8 GB (the whole tunnel meshed for 2 m scanned),
    longer gave no answer in 120 s: now the mesh covers the scanned and sprayed stations
    only, the same vertices and triangles for 20 m, 1000 m and 10 km (the loader's bound),
    at the same peak memory; the budget agrees."""
    meshes, peaks = [], []
    for face in (20.0, 1000.0, 1e4):
        scenario = area_with_tunnel(face)
        parts, peak = peak_of(lambda scenario=scenario: list(survey_mesh(scenario, SC30)))
        meshes.append(parts[1])
        peaks.append(peak)
        found = check_budget(scenario, robot=SC30)
        assert found.mesh_vertices == len(parts[1].vertices)
    for other in meshes[1:]:
        np.testing.assert_array_equal(other.vertices, meshes[0].vertices)
        np.testing.assert_array_equal(other.faces, meshes[0].faces)
    assert len(meshes[0].vertices) < 25_000  # 20 m meshed whole: 57,914
    assert max(peaks) < 1.05 * min(peaks), [p / 1e6 for p in peaks]
    assert max(peaks) < 40e6


def test_the_mesh_covers_the_scanned_area_and_the_deposition() -> None:
    """The meshed stations hold the wall model's grid and SCAN_REACH_M beyond it, and the
    deposition's cells (the overlap and 4.5 sigma_eff beyond the grid), and one mesh edge
    more."""
    scenario = load_scenario(scenarios_dir() / "auto-spray-t10.5.yaml")
    sigma = 0.19262395540002086
    margin = 1.5 * sigma + 0.1
    low, high = mesh_stations(scenario, margin, SC30)
    wall = rock_wall(scenario.tunnel, stations_m=(low, high))
    grid = scan_grid(wall, scenario.trajectory, margin)  # type: ignore[arg-type]
    reach = max(1.5 * sigma + 4.5 * sigma, budget.SCAN_REACH_M) + scenario.tunnel.mesh_spacing_m
    assert low == pytest.approx(grid.station_from_m - reach)
    assert high == pytest.approx(grid.station_to_m + reach)
    rings = wall.mesh.stations
    assert rings[0] <= low and rings[-1] >= high
    assert rings[0] > low - wall.mesh_spacing_m and rings[-1] < high + wall.mesh_spacing_m


def test_stations_outside_the_tunnel_are_refused() -> None:
    tunnel = load_scenario(scenarios_dir() / "auto-spray-t10.5.yaml").tunnel
    with pytest.raises(ScenarioError, match=r"trajectory: stations 20\.\.30 m lie outside the tunnel"):
        rock_wall(tunnel, stations_m=(20.0, 30.0))
