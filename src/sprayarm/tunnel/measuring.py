"""The measuring process (paper 5): the arm runs a scan program over the area the
operator selects, the scanner scans at every pose, and every reading is placed in frame O
through forward kinematics and the mount: T_O_scanner = T_O_tcp @ T_tcp_scanner.

Readings that are not a measurement stay in the point cloud, marked, with NaN points:
MISSING (no return: +inf or the maximum range), INVALID (NaN, 0, negative or -inf) and
TOO_CLOSE (below min_valid_range_m: window echoes, the nozzle). An unknown reading never
becomes a point at 0 m.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sprayarm import _validate
from sprayarm.errors import InputError
from sprayarm.robot import Robot
from sprayarm.tunnel.raycast import MeshIndex
from sprayarm.tunnel.scanner import LaserScanner, Scan, ScannerSpec
from sprayarm.tunnel.wall import RockWall

FloatArray = NDArray[np.float64]

VALID = 0
MISSING = 1
INVALID = 2
TOO_CLOSE = 3
STATUSES = ("valid", "missing", "invalid", "too close")
#: Readings closer than this are not taken as rock [m] (the nozzle tip is 0.3 m ahead).
MIN_VALID_RANGE_M = 0.5


class ScanCloud(NamedTuple):
    """Every reading of a measurement, one row a beam."""

    points: FloatArray  # (N, 3) in frame O; NaN unless status is VALID
    ranges_m: FloatArray  # (N,) as reported
    beam_angles_rad: FloatArray  # (N,)
    scan_index: NDArray[np.int64]  # (N,) which scan
    status: NDArray[np.int8]  # (N,) VALID, MISSING, INVALID or TOO_CLOSE
    poses: FloatArray  # (S, 4, 4) T_O_scanner of each scan
    times_s: FloatArray  # (S,) time of each scan

    @property
    def valid(self) -> NDArray[np.bool_]:
        """True for the readings that are measurements, (N,)."""
        return np.asarray(self.status == VALID)

    def valid_points(self) -> FloatArray:
        """The measured points (M, 3) in frame O."""
        return self.points[self.valid]

    def counts(self) -> dict[str, int]:
        """Number of readings of each status."""
        return {name: int((self.status == code).sum()) for code, name in enumerate(STATUSES)}


def classify(
    ranges_m: FloatArray, spec: ScannerSpec, *, min_valid_range_m: float = MIN_VALID_RANGE_M
) -> NDArray[np.int8]:
    """Status of each reported range (module docstring)."""
    ranges = np.asarray(ranges_m, dtype=np.float64)
    status = np.full(ranges.shape, VALID, dtype=np.int8)
    status[ranges < min_valid_range_m] = TOO_CLOSE
    status[ranges >= spec.range_max_m] = MISSING  # +inf and the raw maximum
    status[~(ranges > 0.0) | (ranges == -math.inf)] = INVALID  # NaN, 0, negative
    return status


def scan_cloud(
    scans: Sequence[Scan], spec: ScannerSpec, *, min_valid_range_m: float = MIN_VALID_RANGE_M
) -> ScanCloud:
    """The readings of scans placed in frame O by each scan's pose."""
    if not scans:
        raise InputError("scans: empty; a point cloud needs at least one scan")
    directions = spec.beam_directions()
    parts = []
    for index, scan in enumerate(scans):
        status = classify(scan.ranges_m, spec, min_valid_range_m=min_valid_range_m)
        world = directions @ scan.pose[:3, :3].T  # (beams, 3) in O
        ranges = np.where(status == VALID, scan.ranges_m, np.nan)
        parts.append((scan.pose[:3, 3] + ranges[:, None] * world, scan, status, np.full(len(status), index)))
    return ScanCloud(
        np.concatenate([p[0] for p in parts]),
        np.concatenate([p[1].ranges_m for p in parts]),
        np.concatenate([p[1].beam_angles_rad for p in parts]),
        np.concatenate([p[3] for p in parts]).astype(np.int64),
        np.concatenate([p[2] for p in parts]),
        np.stack([p[1].pose for p in parts]),
        np.array([p[1].time_s for p in parts]),
    )


def measure(
    robot: Robot,
    target: MeshIndex,
    qs: Any,
    scanner: LaserScanner,
    *,
    min_valid_range_m: float = MIN_VALID_RANGE_M,
    dark: Any = None,
) -> tuple[ScanCloud, tuple[Scan, ...]]:
    """Scan at each arm configuration of qs (P, n), one scan per pose at the scanner's
    scan rate: (the point cloud in frame O, the scans). dark: triangles of the target that
    return no light (LaserScanner.scan)."""
    qs = _validate.matrix_rows("qs", qs, robot.n_joints)
    scans = []
    for k, q in enumerate(qs):
        pose = robot.forward(q) @ scanner.mount_matrix  # T_O_scanner = T_O_tcp @ T_tcp_scanner
        scans.append(scanner.scan(target, pose, time_s=k / scanner.spec.scan_rate_hz, dark=dark))
    return scan_cloud(scans, scanner.spec, min_valid_range_m=min_valid_range_m), tuple(scans)


class ScanProgram(NamedTuple):
    """Arm poses that aim the jet at points of the design wall from a stand-off."""

    stations_m: FloatArray  # (P,) aim points on the wall
    angles_rad: FloatArray  # (P,) wall angles of the aim points
    targets: FloatArray  # (P, 5) task poses [x, y, z, alpha, beta]
    qs: FloatArray  # (P, n) joint values (the last iterate where not converged)
    converged: NDArray[np.bool_]  # (P,)
    reasons: tuple[str, ...]  # (P,) the solver's outcome

    @property
    def reachable(self) -> FloatArray:
        """The joint values of the poses that were reached within the limits."""
        return self.qs[self.converged]


def scan_program(
    robot: Robot,
    wall: RockWall,
    *,
    stations_m: tuple[float, float],
    angles_rad: tuple[float, float],
    station_step_m: float = 0.5,
    angle_step_rad: float = math.radians(30.0),
    stand_off_m: float = 1.5,
    q3: float = 0.6,
) -> ScanProgram:
    """Poses over an area of the wall (stations x wall angles, both ends included): the
    nozzle at stand_off_m from the design line, the jet along its normal; solved with
    sprayarm.solve_constrained (paper 3.1, q3 the telescope), from the crown outwards so
    that each solve starts from its neighbour (or the same angle one station back). A
    pose counts as converged only within the joint limits."""
    from sprayarm.resolve import solve_constrained  # the arm's motion is the resolver's part

    for name, value in (
        ("station_step_m", station_step_m),
        ("angle_step_rad", angle_step_rad),
        ("stand_off_m", stand_off_m),
    ):
        if not (math.isfinite(value) and value > 0.0):
            raise InputError(f"{name}: {value!r}; must be positive")
    stations = _steps(stations_m, station_step_m, "stations_m")
    angles = _steps(angles_rad, angle_step_rad, "angles_rad")
    order = np.argsort(np.abs(angles), kind="stable")  # from the crown outwards
    rows = []
    seed = np.zeros(robot.n_joints)
    seed[2], seed[3] = q3, 1.0 / 6.0
    previous: dict[int, FloatArray] = {}
    for station in stations:
        back, previous = previous, {}
        for k in order:
            neighbour = int(k + 1 if angles[k] < 0 else k - 1)
            q_seed = previous.get(neighbour, back.get(int(k), seed))
            point, normal = wall.design_points(station, angles[k])
            nozzle = point + stand_off_m * normal
            jet = -normal
            target = np.array(
                [*nozzle, math.atan2(-jet[1], jet[2]), math.asin(float(np.clip(jet[0], -1.0, 1.0)))]
            )
            result = solve_constrained(robot, target, q_seed, q3=q3)
            ok = result.converged and not result.violated_limits
            if ok:
                previous[int(k)] = result.q
            reason = (
                result.reason
                if not result.violated_limits
                else f"{result.reason}; outside {result.violated_limits}"
            )
            rows.append((station, angles[k], target, result.q, ok, reason))
    return ScanProgram(
        np.array([r[0] for r in rows]),
        np.array([r[1] for r in rows]),
        np.array([r[2] for r in rows]),
        np.array([r[3] for r in rows]),
        np.array([r[4] for r in rows], dtype=bool),
        tuple(r[5] for r in rows),
    )


def _steps(bounds: tuple[float, float], step: float, name: str) -> FloatArray:
    low, high = (float(v) for v in bounds)
    if not (math.isfinite(low) and math.isfinite(high) and low <= high):
        raise InputError(f"{name}: {bounds!r}; expected (low, high) with low <= high")
    count = max(1, math.floor((high - low) / step + 1e-9) + 1)
    values = low + step * np.arange(count, dtype=np.float64)
    if values[-1] < high - 1e-9:
        values = np.append(values, high)
    return np.asarray(values, dtype=np.float64)
