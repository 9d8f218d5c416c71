"""The simulated laser scanner and the measuring process: beams, mount, noise and
resolution, missing, invalid and too-close readings (safety.md cases 19 and 20: an
unknown reading never becomes 0 m), determinism, and a flat test wall scanned through
forward kinematics landing where it is."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sprayarm import InputError
from sprayarm.plan import scan_program
from sprayarm.tunnel import (
    INVALID,
    MISSING,
    SMOOTH,
    TOO_CLOSE,
    VALID,
    Alignment,
    LaserScanner,
    MeshIndex,
    RockWall,
    ScannerMount,
    ScannerSpec,
    classify,
    measure,
    scan_cloud,
    scanner_from_mapping,
    t_profile,
)
from sprayarm.tunnel import scanner as causes

CEILING_Z = 7.0  # [m] height of the flat test wall


@pytest.fixture(scope="module")
def ceiling():
    """A flat test wall: the plane z = CEILING_Z, 400 m x 400 m around the arm."""
    corners = [[-200.0, -200.0], [200.0, -200.0], [200.0, 200.0], [-200.0, 200.0]]
    vertices = np.array([[x, y, CEILING_Z] for x, y in corners])
    return MeshIndex(vertices, [[0, 1, 2], [0, 2, 3]])


def _pose(origin=(0.0, 0.0, 0.0), rotation=None):
    pose = np.eye(4)
    pose[:3, 3] = origin
    if rotation is not None:
        pose[:3, :3] = rotation
    return pose


EXACT = ScannerSpec(range_noise_sigma_m=0.0, range_resolution_m=0.0)


# -- the scanner -------------------------------------------------------------------------


@pytest.mark.parametrize(("beams", "step_deg"), [(181, 1.0), (361, 0.5)])
def test_beams_fan_over_180_degrees_in_the_scanner_y_z_plane(beams, step_deg):
    spec = ScannerSpec(beams=beams)
    angles = spec.beam_angles_rad()
    assert np.degrees(np.diff(angles)) == pytest.approx(np.full(beams - 1, step_deg))
    assert np.degrees(angles[[0, -1]]).tolist() == pytest.approx([-90.0, 90.0])
    directions = spec.beam_directions()
    assert np.linalg.norm(directions, axis=1) == pytest.approx(np.ones(beams))
    assert (directions[:, 0] == 0.0).all()
    assert directions[beams // 2] == pytest.approx([0.0, 0.0, 1.0])  # the boresight: z
    assert directions[-1] == pytest.approx([0.0, 1.0, 0.0], abs=1e-15)  # +90 deg: +y


def test_exact_ranges_to_a_plane(ceiling):
    scanner = LaserScanner(EXACT)
    scan = scanner.scan(ceiling, _pose((1.0, 2.0, 3.0)))
    height = CEILING_Z - 3.0
    expected = np.where(np.cos(scan.beam_angles_rad) > 1e-9, height / np.cos(scan.beam_angles_rad), np.inf)
    reach = expected <= EXACT.range_max_m
    assert scan.ranges_m[reach] == pytest.approx(expected[reach], rel=1e-12)
    assert (scan.ranges_m[~reach] == math.inf).all()  # beyond 80 m: no return
    assert (scan.causes[~reach] == causes.NO_TARGET).all()


def test_noise_and_resolution(ceiling):
    spec = ScannerSpec(range_noise_sigma_m=0.01, range_resolution_m=0.001)
    scans = [LaserScanner(spec, seed=s).scan(ceiling, _pose()) for s in range(20)]
    hits = np.concatenate([s.causes for s in scans]) == causes.RETURN
    error = (
        np.concatenate([s.ranges_m for s in scans])[hits]
        - np.concatenate([s.true_ranges_m for s in scans])[hits]
    )
    hits = np.ones(len(error), dtype=bool)
    assert error[hits].std() == pytest.approx(0.01, rel=0.1)
    assert abs(error[hits].mean()) < 0.001
    ranges = np.concatenate([s.ranges_m for s in scans])
    finite = ranges[np.isfinite(ranges)]
    assert finite / 0.001 == pytest.approx(np.round(finite / 0.001), abs=1e-6)


def test_same_seed_same_scans_new_noise_each_scan(ceiling):
    spec = ScannerSpec(dropout_probability=0.2, window_contamination=0.1)
    first, again = LaserScanner(spec, seed=7), LaserScanner(spec, seed=7)
    a1, a2 = first.scan(ceiling, _pose()), first.scan(ceiling, _pose())
    b1, b2 = again.scan(ceiling, _pose()), again.scan(ceiling, _pose())
    assert np.array_equal(a1.ranges_m, b1.ranges_m, equal_nan=True)
    assert np.array_equal(a2.ranges_m, b2.ranges_m, equal_nan=True)
    assert not np.array_equal(a1.ranges_m, a2.ranges_m, equal_nan=True)


@pytest.mark.parametrize("invalid_value", [math.nan, 0.0])
def test_dust_dropouts_are_reported_invalid_and_stay_unknown(ceiling, invalid_value):
    spec = ScannerSpec(dropout_probability=0.3, invalid_value=invalid_value, fan_deg=120.0)
    scans = [LaserScanner(spec, seed=s).scan(ceiling, _pose()) for s in range(10)]
    cloud = scan_cloud(scans, spec)
    dust = np.concatenate([s.causes for s in scans]) == causes.DUST
    assert dust.mean() == pytest.approx(0.3, abs=0.04)
    reported = cloud.ranges_m[dust]
    assert (np.isnan(reported) if math.isnan(invalid_value) else reported == 0.0).all()
    assert (cloud.status[dust] == INVALID).all()
    assert np.isnan(cloud.points[dust]).all()  # never a point at the scanner
    assert (cloud.status[~dust] == VALID).all()
    assert cloud.valid_points()[:, 2] == pytest.approx(np.full((~dust).sum(), CEILING_Z), abs=0.05)


def test_dark_triangles_return_nothing(ceiling):
    """Beams that meet a triangle marked dark (a wet patch) report invalid_value and
    become no point; the other triangle's beams are measured."""
    spec = ScannerSpec(range_noise_sigma_m=0.0, range_resolution_m=0.0, fan_deg=120.0)
    dark = np.array([True, False])
    scan = LaserScanner(spec).scan(ceiling, _pose(), dark=dark)
    truth, triangles = LaserScanner(spec)._cast(ceiling, _pose())
    hit_dark = triangles == 0
    assert 0 < hit_dark.sum() < len(truth)
    assert (scan.causes[hit_dark] == causes.DARK).all()
    assert np.isnan(scan.ranges_m[hit_dark]).all()
    assert scan.ranges_m[~hit_dark] == pytest.approx(truth[~hit_dark])
    cloud = scan_cloud([scan], spec)
    assert np.isnan(cloud.points[hit_dark]).all()
    assert (cloud.status[hit_dark] == INVALID).all()
    with pytest.raises(InputError, match="dark"):
        LaserScanner(spec).scan(ceiling, _pose(), dark=np.array([1, 0]))


@pytest.mark.parametrize("missing_value", [math.inf, 80.0])
def test_missing_returns(ceiling, missing_value):
    spec = ScannerSpec(missing_value=missing_value, range_noise_sigma_m=0.0)
    down = _pose(rotation=np.diag([1.0, -1.0, -1.0]))  # boresight down: nothing below within 80 m
    scan = LaserScanner(spec).scan(ceiling, down)
    assert (scan.ranges_m == missing_value).sum() > spec.beams - 3
    cloud = scan_cloud([scan], spec)
    assert (cloud.status[scan.causes == causes.NO_TARGET] == MISSING).all()
    assert np.isnan(cloud.points[cloud.status == MISSING]).all()


def test_contaminated_window_shortens_the_reach_blocks_and_echoes(ceiling):
    clean = LaserScanner(EXACT).scan(ceiling, _pose((0.0, 0.0, -20.0)))
    assert np.isfinite(clean.ranges_m).sum() > 250  # beyond +-70 deg the plane is over 80 m away
    spec = ScannerSpec(window_contamination=0.75, range_noise_sigma_m=0.0, range_resolution_m=0.0)
    assert spec.reach_m == pytest.approx(40.0)
    scans = [LaserScanner(spec, seed=s).scan(ceiling, _pose((0.0, 0.0, -20.0))) for s in range(5)]
    cloud = scan_cloud(scans, spec)
    truth = np.concatenate([s.causes for s in scans])
    ranges = cloud.ranges_m
    assert (truth == causes.WINDOW_BLOCKED).mean() == pytest.approx(0.375, abs=0.05)
    assert (truth == causes.WINDOW_ECHO).mean() == pytest.approx(0.375, abs=0.05)
    echoes = truth == causes.WINDOW_ECHO
    assert (ranges[echoes] < spec.window_echo_range_m).all()
    assert (cloud.status[echoes] == TOO_CLOSE).all()
    assert (cloud.status[truth == causes.WINDOW_BLOCKED] == INVALID).all()
    returns = truth == causes.RETURN
    assert (ranges[returns] <= 40.0).all()  # beyond the shortened reach: no return
    assert (cloud.status[truth == causes.NO_TARGET] == MISSING).all()
    assert np.isnan(cloud.points[~returns]).all()


def test_classify_every_kind_of_reading():
    spec = ScannerSpec()
    readings = np.array([1.5, math.inf, 80.0, math.nan, 0.0, -0.2, 0.1, 0.49, 0.5, -math.inf, 79.99])
    assert classify(readings, spec).tolist() == [
        VALID,
        MISSING,
        MISSING,
        INVALID,
        INVALID,
        INVALID,
        TOO_CLOSE,
        TOO_CLOSE,
        VALID,
        INVALID,
        VALID,
    ]


def test_point_cloud_keeps_every_reading_marked(ceiling):
    spec = ScannerSpec(fan_deg=120.0)
    scan = LaserScanner(spec).scan(ceiling, _pose())
    ranges = scan.ranges_m.copy()
    ranges[[180, 190, 200, 210]] = [math.nan, 0.0, math.inf, 0.2]
    cloud = scan_cloud([scan._replace(ranges_m=ranges)], spec)
    assert len(cloud.points) == spec.beams
    assert (classify(scan.ranges_m, spec) == VALID).all()
    assert cloud.status[[180, 190, 200, 210]].tolist() == [INVALID, INVALID, MISSING, TOO_CLOSE]
    assert np.isnan(cloud.points[[180, 190, 200, 210]]).all()
    assert not (np.linalg.norm(cloud.valid_points(), axis=1) < 0.5).any()
    assert cloud.counts() == {"valid": int(cloud.valid.sum()), "missing": 1, "invalid": 2, "too close": 1}
    with pytest.raises(InputError, match="empty"):
        scan_cloud([], spec)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("beams", 1),
        ("fan_deg", 0.0),
        ("range_max_m", math.inf),
        ("dropout_probability", 1.5),
        ("window_contamination", -0.1),
        ("missing_value", 10.0),
        ("invalid_value", -1.0),
        ("range_noise_sigma_m", math.nan),
    ],
)
def test_bad_scanner_spec(field, value):
    with pytest.raises(InputError, match=field):
        ScannerSpec(**{field: value})


# -- the mount ---------------------------------------------------------------------------


def test_mount_matrix_uses_the_urdf_rpy_convention():
    roll, pitch, yaw = 0.1, -0.4, 0.7

    def rot(axis, angle):
        c, s = math.cos(angle), math.sin(angle)
        i, j = [(1, 2), (2, 0), (0, 1)][axis]
        r = np.eye(3)
        r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
        return r

    mount = ScannerMount((0.1, 0.2, -0.3), (roll, pitch, yaw))
    matrix = mount.matrix()
    assert matrix[:3, :3] == pytest.approx(rot(2, yaw) @ rot(1, pitch) @ rot(0, roll), abs=1e-15)
    assert matrix[:3, 3].tolist() == [0.1, 0.2, -0.3]
    assert ScannerMount().matrix() == pytest.approx(
        np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, -0.3], [0, 0, 0, 1]])
    )


def test_mount_from_a_description_mapping():
    mount = ScannerMount.from_mapping({"xyz_m": [0.0, 0.15, -0.3], "rpy_deg": [0.0, 0.0, 90.0]})
    assert mount.rpy_rad == pytest.approx((0.0, 0.0, math.pi / 2))
    assert mount.xyz_m == (0.0, 0.15, -0.3)
    for bad in (
        {"xyz_m": [0.0, 0.0]},
        {"xyz": [0, 0, 0]},
        {"rpy_deg": ["a", 0, 0]},
        {"xyz_m": [0.0, math.nan, 0.0]},
    ):
        with pytest.raises(InputError):
            ScannerMount.from_mapping(bad)
    with pytest.raises(InputError, match="5 m"):
        ScannerMount((0.0, 0.0, -9.0))


def test_scanner_from_the_proposed_description_section():
    import yaml

    node = yaml.safe_load(
        """
        model: LMS200-class
        mount: {xyz_m: [0.0, 0.0, -0.30], rpy_deg: [0.0, 0.0, 0.0]}
        fan_deg: 180
        beams: 361
        scan_rate_hz: 75
        range_max_m: 80
        range_resolution_m: 0.01
        range_noise_sigma_m: 0.005
        """
    )
    scanner = scanner_from_mapping(node)
    assert scanner.spec == ScannerSpec()
    assert scanner.mount == ScannerMount()
    with pytest.raises(InputError, match="unknown key"):
        scanner_from_mapping({**node, "beam": 181})
    with pytest.raises(InputError, match="not a number"):
        scanner_from_mapping({**node, "beams": "181"})
    with pytest.raises(InputError, match="beams"):
        scanner_from_mapping({**node, "beams": 180.5})


# -- the measuring process ---------------------------------------------------------------


def _upward_configurations(robot, count, seed):
    """Configurations with the jet within 60 deg of straight up and the scanner below the
    test wall."""
    rng = np.random.default_rng(seed)
    found = []
    while len(found) < count:
        q = rng.uniform(robot.lower, robot.upper)
        pose = robot.forward(q)
        if pose[2, 2] > 0.5 and pose[2, 3] < CEILING_Z - 1.0:
            found.append(q)
    return np.array(found)


def test_a_flat_wall_scanned_through_forward_kinematics_lands_where_it_is(robot, ceiling):
    mount = ScannerMount((0.1, -0.05, -0.3), (0.05, -0.1, 0.2))
    scanner = LaserScanner(EXACT, mount)
    qs = _upward_configurations(robot, 12, seed=11)
    cloud, scans = measure(robot, ceiling, qs, scanner)
    assert len(cloud.points) == 12 * EXACT.beams and len(scans) == 12
    assert cloud.scan_index.tolist() == np.repeat(np.arange(12), EXACT.beams).tolist()
    assert cloud.times_s == pytest.approx(np.arange(12) / EXACT.scan_rate_hz)
    valid = cloud.valid
    assert valid.mean() > 0.5
    assert cloud.points[valid, 2] == pytest.approx(np.full(valid.sum(), CEILING_Z), abs=1e-9)
    # independently: the reference kinematics, the mount and the ray-plane intersection
    directions = EXACT.beam_directions()
    for k, q in enumerate(qs):
        pose = robot.reference_forward(q) @ mount.matrix()
        assert cloud.poses[k] == pytest.approx(pose, abs=1e-12)
        world = directions @ pose[:3, :3].T
        t = (CEILING_Z - pose[2, 3]) / world[:, 2]
        rows = slice(k * EXACT.beams, (k + 1) * EXACT.beams)
        hit = valid[rows]
        expected = pose[:3, 3] + t[:, None] * world
        assert cloud.points[rows][hit] == pytest.approx(expected[hit], abs=1e-9)
        assert ((t > 0) & (t <= EXACT.range_max_m))[hit].all()
        assert (cloud.beam_angles_rad[rows] == EXACT.beam_angles_rad()).all()


def test_the_mount_is_applied(robot, ceiling):
    qs = _upward_configurations(robot, 3, seed=12)
    behind, _ = measure(robot, ceiling, qs, LaserScanner(EXACT))
    at_tip, _ = measure(robot, ceiling, qs, LaserScanner(EXACT, ScannerMount((0.0, 0.0, 0.0))))
    both = behind.valid & at_tip.valid
    # 0.3 m further back along the jet: the same beams travel further
    assert (behind.ranges_m[both] > at_tip.ranges_m[both]).all()
    assert behind.points[both, 2] == pytest.approx(at_tip.points[both, 2], abs=1e-9)


def test_scan_program_aims_the_middle_beam_at_the_wall_from_the_stand_off(robot):
    wall = RockWall(t_profile("T10.5"), roughness=SMOOTH, alignment=Alignment(0.0, 20.0), mesh_spacing_m=0.1)
    program = scan_program(
        robot,
        wall,
        stations_m=(7.0, 9.0),
        angles_rad=(-math.radians(90.0), math.radians(90.0)),
        station_step_m=1.0,
        angle_step_rad=math.radians(30.0),
        stand_off_m=1.5,
    )
    assert len(program.targets) == 3 * 7
    assert program.converged.all(), program.reasons
    index = MeshIndex(wall.mesh.vertices, wall.mesh.faces)
    cloud, scans = measure(robot, index, program.reachable, LaserScanner(EXACT))
    middle = EXACT.beams // 2
    for scan, target in zip(scans, program.targets, strict=True):
        # along the jet: 0.3 m from the scanner to the tip, 1.5 m to the design line;
        # the mesh's chords lie inside the design line by up to about 0.3 mm
        assert scan.ranges_m[middle] == pytest.approx(1.8, abs=1e-3)
        assert robot.task(program.qs[0]).shape == (5,)
        assert scan.pose[:3, 3] == pytest.approx(target[:3] - 0.3 * scan.pose[:3, 2], abs=1e-9)
    points = cloud.valid_points()
    on_wall = points[:, 0] < 19.9
    radius = wall.design_radius(wall.angles_of(points[on_wall]))
    rho = np.hypot(*(points[on_wall][:, 1:] - wall.pole).T)
    assert np.abs(rho - radius).max() < 2e-3


def test_scan_program_reports_unreachable_poses(robot):
    wall = RockWall(t_profile("T10.5"), alignment=Alignment(0.0, 30.0), mesh_spacing_m=0.5)
    program = scan_program(robot, wall, stations_m=(20.0, 20.0), angles_rad=(0.0, 0.0))
    assert program.converged.tolist() == [False]
    assert len(program.reachable) == 0
    with pytest.raises(InputError, match="station_step_m"):
        scan_program(robot, wall, stations_m=(5.0, 6.0), angles_rad=(0.0, 0.0), station_step_m=0.0)
    with pytest.raises(InputError, match="stations_m"):
        scan_program(robot, wall, stations_m=(6.0, 5.0), angles_rad=(0.0, 0.0))


def test_measure_rejects_bad_configurations(robot, ceiling):
    with pytest.raises(InputError, match="qs"):
        measure(robot, ceiling, np.zeros((2, 7)), LaserScanner())
    with pytest.raises(InputError, match="qs"):
        measure(robot, ceiling, np.full((1, robot.n_joints), math.nan), LaserScanner())
    with pytest.raises(InputError, match="pose"):
        LaserScanner().scan(ceiling, np.eye(3))


def test_a_scan_cloud_goes_into_the_point_cloud_files(tmp_path, ceiling):
    from sprayarm.io import PointCloud, read_csv, write_csv

    spec = ScannerSpec(dropout_probability=0.2, fan_deg=120.0)
    cloud = scan_cloud([LaserScanner(spec, seed=3).scan(ceiling, _pose())], spec)
    exported = PointCloud(
        points=cloud.points,
        scan_index=cloud.scan_index,
        beam_angle_rad=cloud.beam_angles_rad,
        valid=cloud.valid,
    )
    result = write_csv(tmp_path / "scan.csv", exported)
    back = read_csv(tmp_path / "scan.csv")
    assert len(back.points) == int(cloud.valid.sum()) == len(cloud.points) - result.dropped_invalid
    assert back.points == pytest.approx(cloud.valid_points(), abs=1e-6)


# -- errors in a description's scanner section name the file and the line ------------------


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("fan_deg: 180", "fan_deg: 900", "scanner.fan_deg: 900 is not valid; expected 1 to 360 deg"),
        ("fan_deg: 180", "fan_deg: true", "scanner.fan_deg: True is not a number; expected 1 to 360 deg"),
        (
            "beams: 361 ",
            "beams: 180.5 ",
            "scanner.beams: 180.5 is not valid; expected an integer from 2 to 100000",
        ),
        ("beams: 361 ", "beams: " + "9" * 400 + " ", "scanner.beams: 999999999999999999999999999999..."),
        ("range_max_m: 80", "range_max_m: " + "9" * 400, "scanner.range_max_m: 9999999999999"),
        ("scan_rate_hz: 75", "scan_rate: 75", "scanner.scan_rate: unknown key(s) ['scan_rate']"),
        (
            "xyz_m: [0.0, 0.0, -0.30]",
            "xyz_m: [0.0, 0.0]",
            "scanner.mount.xyz_m: [0.0, 0.0] is not valid; expected [x, y, z]: three numbers [m]",
        ),
        ("xyz_m: [0.0, 0.0, -0.30]", "xyz_m: [0.0, 0.0, " + "9" * 400 + "]", "scanner.mount.xyz_m: "),
        (
            "xyz_m: [0.0, 0.0, -0.30]",
            "xyz_m: [0.0, true, -0.3]",
            "scanner.mount.xyz_m: [0.0, True, -0.3] is not valid",
        ),
        (
            "xyz_m: [0.0, 0.0, -0.30]",
            "xyz_m: [0.0, 0.0, -9.0]",
            "scanner.mount.xyz_m: mount xyz_m: [0.0, 0.0,"
            " -9.0]; the scanner must sit within 5 m of the nozzle tip",
        ),
        ("rpy_deg: [0.0, 0.0, 0.0]", "rpy_deg: nope", "scanner.mount.rpy_deg: 'nope' is not valid"),
    ],
)
def test_scanner_section_errors_name_the_file_and_line(tmp_path, old, new, message):
    """Errors of the scanner: section said 'scanner: ...' and named no file and no line;
    a 400-digit number was an OverflowError."""
    import shutil
    from pathlib import Path

    from sprayarm import load_robot
    from sprayarm.robot.description import read_parameter_file

    robot = load_robot()
    shutil.copy(robot.urdf_path, tmp_path / "sc30.urdf")
    path = tmp_path / "sc30.yaml"
    text = Path(robot.parameter_path).read_text(encoding="utf-8")
    assert text.count(old) == 1
    path.write_text(text.replace(old, new), encoding="utf-8")
    line = next(n for n, row in enumerate(path.read_text().splitlines(), 1) if new.strip() in row)
    node = read_parameter_file(path).raw_scanner
    with pytest.raises(InputError) as info:
        scanner_from_mapping(node)
    assert str(info.value).startswith(f"{path}: line {line}: {message}"), str(info.value)
    assert len(str(info.value)) < 500


def test_a_plain_scanner_mapping_keeps_its_source_name():
    """Outside a description file, the source given names the section, as before."""
    with pytest.raises(InputError, match=r"^my scanner: fan_deg: 900 is not valid; expected 1 to 360 deg"):
        scanner_from_mapping({"fan_deg": 900}, source="my scanner")
    with pytest.raises(InputError, match=r"^scanner mount: xyz_m: \[0, 0\] is not valid"):
        ScannerMount.from_mapping({"xyz_m": [0, 0]})
