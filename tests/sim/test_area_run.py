"""Automatic area spraying end to end (scenarios/auto-spray-t10.5.yaml): scan, plan,
spray in the closed loop, rescan, measure. Checked against the target, against the
deposited layer (the simulation's truth), by independent mass bookkeeping, by laspy and
trimesh reading the files, and by trimesh's ray casting on the sprayed mesh."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import laspy
import numpy as np
import pytest
import trimesh

from sprayarm.errors import ScenarioError
from sprayarm.sim.area_run import AreaRun, run_area_spray, sprayed_vertices
from sprayarm.sim.compare import scenarios_dir
from sprayarm.sim.output import write_area_run
from sprayarm.sim.scenario import AreaPath, load_scenario

SCENARIO = scenarios_dir() / "auto-spray-t10.5.yaml"
WET = scenarios_dir() / "auto-spray-t10.5-wet-patch.yaml"


@pytest.fixture(scope="module")
def area_run() -> AreaRun:
    return run_area_spray(load_scenario(SCENARIO))


@pytest.fixture(scope="module")
def files(area_run: AreaRun, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return write_area_run(area_run, tmp_path_factory.mktemp("area"))


def test_layer_meets_the_target(area_run: AreaRun) -> None:
    """>= 90 % of the selected area within +-15 % of 100 mm, measured by the scans; the
    mean within 5 %; the whole area measured."""
    s = area_run.summary
    assert s is not None and s["status"] == "sprayed" and s["completed"]
    for key in ("mean_mm", "p10_mm", "within_15pct"):
        assert math.isfinite(s["layer"][key]), key
    assert math.isfinite(s["rebound_fraction"])
    assert s["concrete_sprayed_m3"] > 0.5
    assert s["layer"]["within_15pct"] >= 0.90
    assert s["layer"]["mean_mm"] == pytest.approx(100.0, rel=0.05)
    assert s["layer"]["p10_mm"] > 85.0
    assert s["layer"]["no_data_area_m2"] == 0.0
    assert s["deposited"]["within_15pct"] >= 0.90
    assert 0.15 < s["rebound_fraction"] < 0.5  # walls 15-30 %, overhead 25-50 % (process.md)
    assert len(s["zones"]) == 3  # the area and its two tunnel metres


def test_scanned_layer_agrees_with_the_deposited_one(area_run: AreaRun) -> None:
    """Per cell, scanned minus deposited: mean and rms below one reading's noise (the
    5 mm range noise and the 10 mm resolution step), no cell off by more than 3 of it."""
    d = area_run.summary["scan_vs_deposited"]  # type: ignore[index]
    noise = d["scanner_range_noise_mm"]
    assert noise == pytest.approx(math.sqrt(5.0**2 + 10.0**2 / 12.0))
    assert d["cells"] > 500
    assert abs(d["mean_difference_mm"]) < noise / 3
    assert d["rms_difference_mm"] < noise
    assert d["max_abs_difference_mm"] < 3 * noise


def test_concrete_bookkeeping(area_run: AreaRun) -> None:
    """Sprayed = Q x the time the pump was on (counted here from the plan and the logged
    path); sprayed = on the wall + rebound + overspray; on the wall = the cells' volume;
    the sprayed mesh holds that volume between its two surfaces."""
    run, plan, sprayed, cells = area_run.run, area_run.plan, area_run.sprayed, area_run.cells
    assert run is not None and sprayed is not None and cells is not None and plan.path is not None
    area = area_run.scenario.trajectory
    assert isinstance(area, AreaPath)
    dt = run.time_s[1] - run.time_s[0]
    on = [
        bool(plan.pump_on[min(round(s / 1e-3), len(plan.pump_on) - 1)]) and s > previous
        for previous, s in zip(np.r_[-1.0, run.path_s[:-1]], run.path_s, strict=True)
    ]
    on[0] = False
    assert sprayed.sprayed_m3 == pytest.approx(sum(on) * area.flow_m3s * dt, rel=1e-9)
    assert run.pump_on is not None and np.array_equal(
        run.pump_on.astype(bool), np.array(on)
    )  # the tick's pump
    assert abs(sprayed.balance_m3) < 1e-9 * sprayed.sprayed_m3
    assert float(sprayed.thickness_m @ cells.areas) == pytest.approx(sprayed.on_wall_m3, rel=1e-12)
    assert sprayed.overspray_m3 < 0.01 * sprayed.sprayed_m3  # the cells reach past the footprint
    # between the surfaces: sum over the triangles of area x mean vertex displacement
    mesh = area_run.wall.mesh
    moved = area_run.sprayed_vertices
    assert moved is not None
    shift = np.linalg.norm(moved - mesh.vertices, axis=1)
    a, b, c = (mesh.vertices[mesh.faces[:, k]] for k in range(3))
    areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    held = float(areas @ shift[mesh.faces].mean(axis=1))
    assert held == pytest.approx(sprayed.on_wall_m3, rel=0.01)


def test_sprayed_vertices_move_inward_by_the_layer() -> None:
    """A flat square of two triangles, normals into the rock (-z), 0.1 m on one triangle:
    the shared vertices move by the area-weighted mean, 0.05 m, the others by 0.1 or 0."""
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    faces = np.array([[0, 2, 1], [0, 3, 2]])  # wound so that the normal points to -z
    moved = sprayed_vertices(vertices, faces, np.array([0]), np.array([0.1]))
    assert moved[:, 2].tolist() == pytest.approx([0.05, 0.1, 0.05, 0.0])
    assert np.array_equal(moved[:, :2], vertices[:, :2])


def test_files_open_in_laspy_and_trimesh(area_run: AreaRun, files: dict[str, Path]) -> None:
    """The measured layer per point in LAS (extra dimension thickness_mm), PLY (a vertex
    property) and CSV, the same points in each; summary.json strict JSON; report.html has
    both thickness maps."""
    after = area_run.scan_after
    assert after is not None
    valid = np.isfinite(after.points).all(axis=1)
    las = laspy.read(str(files["thickness_las"]))
    assert len(las.points) == int(valid.sum())
    flag = np.asarray(las.has_thickness) == 1
    assert flag.mean() > 0.3
    thickness = np.asarray(las.thickness_mm)[flag]
    assert 80.0 < float(np.median(thickness)) < 120.0
    cloud = trimesh.load(files["thickness_ply"])
    assert len(cloud.vertices) == int(valid.sum())
    ply_thickness = np.asarray(cloud.metadata["_ply_raw"]["vertex"]["data"]["thickness_mm"])
    assert np.allclose(ply_thickness, np.asarray(las.thickness_mm), atol=1e-3)
    table = np.genfromtxt(files["thickness_csv"], delimiter=",", skip_header=1)
    assert table.shape == (int(valid.sum()), 4)
    assert np.allclose(table[flag, 3], thickness, atol=1e-3)
    before = laspy.read(str(files["scan_before_las"]))
    assert len(before.points) == int(area_run.scan_before.valid.sum())
    summary = json.loads(files["summary"].read_text(encoding="utf-8"))
    assert summary["layer"]["within_15pct"] == area_run.summary["layer"]["within_15pct"]  # type: ignore[index]
    page = files["report"].read_text(encoding="utf-8")
    for div in ("run", "scanned-unrolled", "scanned-3d", "deposited-unrolled", "deposited-3d"):
        assert f'id="{div}"' in page


def test_rescan_hits_the_sprayed_mesh_as_trimesh_does(area_run: AreaRun) -> None:
    """Beams of the scan after: their true ranges are trimesh's first hits on the
    sprayed mesh (a sample of 2,000)."""
    after, moved = area_run.scan_after, area_run.sprayed_vertices
    assert after is not None and moved is not None
    mesh = trimesh.Trimesh(moved, area_run.wall.mesh.faces, process=False)
    rng = np.random.default_rng(0)
    rows = rng.choice(np.flatnonzero(after.valid), 2000, replace=False)
    scan_of = after.scan_index[rows]
    directions = np.column_stack(
        [np.zeros(len(rows)), np.sin(after.beam_angles_rad[rows]), np.cos(after.beam_angles_rad[rows])]
    )
    poses = after.poses[scan_of]
    world = np.einsum("nij,nj->ni", poses[:, :3, :3], directions)
    origins = poses[:, :3, 3]
    locations, index_ray, _ = mesh.ray.intersects_location(origins, world, multiple_hits=False)
    hit = np.full(len(rows), np.inf)
    hit[index_ray] = np.linalg.norm(locations - origins[index_ray], axis=1)
    # the reported range holds noise (5 mm) and the 10 mm step; compare to 4 sigma + step
    assert np.isfinite(hit).all()
    assert np.abs(after.ranges_m[rows] - hit).max() < 4 * 0.005 + 0.005


def test_area_out_of_reach_is_refused_clearly() -> None:
    """An area 20 m down the tunnel: no scan pose is reachable; the error says so."""
    base = load_scenario(SCENARIO)
    area = dataclasses.replace(base.trajectory, station_from_m=26.0, station_to_m=28.0)  # type: ignore[type-var]
    tunnel = dataclasses.replace(base.tunnel, face_station_m=40.0)
    with pytest.raises(ScenarioError, match="out of reach"):
        run_area_spray(dataclasses.replace(base, trajectory=area, tunnel=tunnel))


def test_refused_plan_keeps_the_scan(tmp_path: Path) -> None:
    """A layer too thin for the arm's speed: the plan is refused with its reason, the
    scan and the summary are written, and `sprayarm run` exits with 3."""
    from sprayarm.cli import main

    text = SCENARIO.read_text(encoding="utf-8").replace("thickness: 100 mm", "thickness: 5 mm")
    scenario = tmp_path / "thin.yaml"
    scenario.write_text(text, encoding="utf-8")
    assert main(["run", str(scenario), "--out", str(tmp_path / "out")]) == 3
    summary = json.loads((tmp_path / "out" / "summary.json").read_text(encoding="utf-8"))
    assert summary["status"] == "refused"
    assert "max_speed_m_s" in summary["plan"]["reasons"][0]
    assert len(laspy.read(str(tmp_path / "out" / "scan_before.las")).points) > 10_000


@pytest.mark.parametrize(
    ("old", "new", "named"),
    [
        ("thickness: 100 mm", "thickness: 100", "trajectory.thickness"),
        ("flow: 20 m3/h", "flow: 20 L", "trajectory.flow"),
        ("flow: 20 m3/h", "flow: 20 m/s", "trajectory.flow"),
        ("profile: T10.5", "profile: T11", "tunnel.profile"),
        ("station_to: 9 m", "station_to: 6 m", "station_from"),
        ("dust_dropout: 0.02", "dust_dropout: 1.5", "dust_dropout"),
        ("rms: 100 mm", "rms: 3 m", r"tunnel\.roughness\.rms"),
    ],
)
def test_bad_scenario_values_are_named(tmp_path: Path, old: str, new: str, named: str) -> None:
    text = SCENARIO.read_text(encoding="utf-8")
    assert old in text
    scenario = tmp_path / "bad.yaml"
    scenario.write_text(text.replace(old, new), encoding="utf-8")
    with pytest.raises(ScenarioError, match=named):
        run_area_spray(load_scenario(scenario))


def test_a_wet_patch_stays_unknown_and_gets_no_concrete() -> None:
    """A 0.4 m x 6 deg patch the scanner sees nothing of: its cells have no layer (never
    0, never the target), the concrete on it is the footprint's tail (< 5 % of the
    layer, the simulation's truth), the plan reports the gap, and the ring the pump
    leaves out around it shows as under-sprayed area."""
    wet = run_area_spray(load_scenario(WET))
    s, layer = wet.summary, wet.layer
    assert s is not None and layer is not None and s["status"] == "sprayed"
    patch = 0.4 * math.radians(6.0) * 4.7  # about 4.7 m from the pole there
    assert s["layer"]["no_data_area_m2"] == pytest.approx(patch, rel=0.3)
    assert np.isnan(layer.scanned_m[~wet.model_before.coverage.ravel()]).all()
    assert s["deposited_on_unknown_wall_max_mm"] < 5.0
    assert wet.plan.gap_area_m2 > 1.0 and wet.plan.segments > wet.plan.passes
    assert s["layer"]["under_area_m2"] > 1.0
    assert s["layer"]["within_15pct"] < 0.9  # reported as it is, not hidden


def test_sprayarm_layer_measures_the_runs_own_scan_files(
    area_run: AreaRun, files: dict[str, Path], tmp_path: Path
) -> None:
    """`sprayarm layer` on the run's scan_before.las and scan_after.las, on the run's grid:
    the same summary figures, and 95 % of the cells within 0.2 mm (two LAS steps)."""
    from sprayarm.cli import main
    from sprayarm.sim.layer_files import measure_files
    from sprayarm.spray.layer import Selection, layer_grid

    s = area_run.summary
    assert s is not None
    margin = s["plan"]["overlap_m"] + 0.1
    out = tmp_path / "layer"
    arguments = [str(files["scan_before_las"]), str(files["scan_after_las"])]
    arguments += ["--stations", "7 m..9 m", "--angles", "40 deg..80 deg", "--target", "100 mm"]
    arguments += ["--profile", "T10.5", "--margin", f"{margin!r} m", "--out", str(out)]
    assert main(["layer", *arguments]) == 0
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["layer"]["mean_mm"] == pytest.approx(s["layer"]["mean_mm"], abs=0.05)
    assert summary["layer"]["within_15pct"] == pytest.approx(s["layer"]["within_15pct"], abs=0.01)
    assert (out / "thickness.html").read_text(encoding="utf-8").count("thickness-unrolled") >= 1
    assert len(laspy.read(str(out / "thickness.las")).points) > 10_000
    area = Selection(7.0, 9.0, math.radians(40.0), math.radians(80.0))
    grid = area_run.grid
    again = layer_grid(
        area, cell_m=0.1, margin_m=margin, centre_y_m=grid.centre_y_m, centre_z_m=grid.centre_z_m,
        radius_m=float(area_run.wall.design_radius(np.array([math.radians(60.0)]))[0]),
    )  # fmt: skip
    assert again == grid
    measured = measure_files(files["scan_before_las"], files["scan_after_las"], area, again, target_m=0.1)
    layer = area_run.layer
    assert layer is not None
    both = np.isfinite(layer.scanned_m) & np.isfinite(measured.layer.scanned_m)
    assert both.sum() == np.isfinite(layer.scanned_m).sum()
    difference = np.abs(measured.layer.scanned_m[both] - layer.scanned_m[both])
    # the LAS step moves a few points across a cell edge or the outlier distance
    assert np.quantile(difference, 0.95) < 2e-4
    assert difference.max() < 3e-3


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        ("truncate", "truncated"),
        ("garbage", "not a readable LAS header"),
        ("suffix", "valid point cloud files"),
        ("csv_mm", "coordinates in metres"),
        ("elsewhere", "has no points"),
    ],
)
def test_sprayarm_layer_refuses_bad_files_naming_them(
    files: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], damage: str, message: str
) -> None:
    """Truncated or corrupt LAS, an unknown suffix, a CSV in millimetres, and scans of
    another part of the tunnel: exit 2, the message names the file and the problem."""
    from sprayarm.cli import main

    before = tmp_path / "before.las"
    data = files["scan_before_las"].read_bytes()
    stations = "7 m..9 m"
    if damage == "truncate":
        before.write_bytes(data[: len(data) // 2])
    elif damage == "garbage":
        before.write_bytes(b"LASF" + bytes(range(256)) * 4)
    elif damage == "suffix":
        before = tmp_path / "before.e57"
        before.write_bytes(data)
    elif damage == "csv_mm":
        before = tmp_path / "before.csv"
        before.write_text("x_mm,y_mm,z_mm\n7000,3000,5000\n", encoding="ascii")
    else:
        before.write_bytes(data)
        stations = "12 m..13 m"
    code = main(
        ["layer", str(before), str(files["scan_after_las"]), "--stations", stations, "--angles",
         "40 deg..80 deg", "--target", "100 mm", "--profile", "T10.5", "--out", str(tmp_path / "out")]
    )  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2
    assert message in err
    assert before.name in err or damage == "elsewhere"


def test_a_run_the_loop_stops_is_reported_as_stopped(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The static-constraints method holds telescope 1 at 0.6 m and cannot reach the
    whole raster: the supervisor stops the run (blocked). The area run says
    "stopped" with the fault, measures what was sprayed until then, and exits with 4."""
    from sprayarm.cli import main

    text = SCENARIO.read_text(encoding="utf-8").replace("method: nullspace", "method: constrained")
    scenario = tmp_path / "constrained.yaml"
    scenario.write_text(text, encoding="utf-8")
    assert main(["run", str(scenario), "--out", str(tmp_path / "out")]) == 4
    assert "stopped after" in capsys.readouterr().err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text(encoding="utf-8"))
    assert summary["status"] == "stopped" and summary["fault"] == "blocked"
    assert not summary["completed"]
    assert summary["layer"]["within_15pct"] < 0.9
    assert summary["concrete_sprayed_m3"] > 0.0


HORSESHOE = """format: sprayarm-scenario/1
name: horseshoe
seed: 4
tunnel:
  profile: {kind: horseshoe, width: 10 m, wall_height: 3 m}
  stations: {from: 0 m, to: 16 m}
  roughness: {rms: 100 mm, mean: 100 mm, correlation_length: 1 m, seed: 6}
trajectory:
  kind: area
  station_from: 7 m
  station_to: 9 m
  from: 50 deg
  to: 85 deg
  thickness: 120 mm
  flow: 25 m3/h
  scan: {station_step: 50 mm, angle_step: 35 deg}
"""


@pytest.mark.parametrize("source", ["tbm", "horseshoe"])
def test_other_profiles_meet_the_target(tmp_path: Path, source: str) -> None:
    """The crown of a circular TBM tunnel (scenarios/auto-spray-tbm.yaml) and the
    shoulder of a horseshoe profile (vertical wall into a half-circle crown, 120 mm at
    25 m3/h): >= 90 % within +-15 %, the scans agreeing with the deposited layer."""
    if source == "tbm":
        path = scenarios_dir() / "auto-spray-tbm.yaml"
    else:
        path = tmp_path / "horseshoe.yaml"
        path.write_text(HORSESHOE, encoding="utf-8")
    result = run_area_spray(load_scenario(path))
    s = result.summary
    assert s is not None and s["status"] == "sprayed"
    assert s["layer"]["within_15pct"] >= 0.90
    target = s["target_thickness_mm"]
    assert s["layer"]["mean_mm"] == pytest.approx(target, rel=0.05)
    compare = s["scan_vs_deposited"]
    assert abs(compare["mean_difference_mm"]) < compare["scanner_range_noise_mm"] / 3
    assert compare["rms_difference_mm"] < compare["scanner_range_noise_mm"]


def test_profile_shapes_in_scenario_files(tmp_path: Path) -> None:
    from sprayarm.sim.area_run import rock_wall

    path = tmp_path / "s.yaml"
    path.write_text(HORSESHOE, encoding="utf-8")
    tunnel = load_scenario(path).tunnel
    assert (tunnel.profile, tunnel.profile_size_m) == ("horseshoe", (10.0, 3.0))
    assert rock_wall(tunnel).profile.name == "horseshoe W10 H3"
    path.write_text(HORSESHOE.replace("kind: horseshoe", "kind: oval"), encoding="utf-8")
    with pytest.raises(ScenarioError, match=r"tunnel\.profile\.kind"):
        load_scenario(path)
    path.write_text(HORSESHOE.replace("width: 10 m", "width: 10"), encoding="utf-8")
    with pytest.raises(ScenarioError, match=r"tunnel\.profile\.width"):
        load_scenario(path)


def test_an_area_partly_beyond_the_reach_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Stations 7-12 m from a vehicle that reaches to about 9.5 m: the scan poses beyond
    cannot be reached, so the area is refused (not sprayed in part) with where and why;
    the scan that was made is kept."""
    from sprayarm.cli import main

    scenario = tmp_path / "far.yaml"
    scenario.write_text(
        SCENARIO.read_text(encoding="utf-8").replace("station_to: 9 m", "station_to: 12 m"), encoding="utf-8"
    )
    assert main(["run", str(scenario), "--out", str(tmp_path / "out")]) == 3
    assert "out of reach" in capsys.readouterr().err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text(encoding="utf-8"))
    assert summary["status"] == "refused"
    assert summary["reasons"][0].startswith("out of reach: ")
    assert "move the vehicle" in summary["reasons"][0]
    assert (tmp_path / "out" / "scan_before.las").stat().st_size > 100_000
