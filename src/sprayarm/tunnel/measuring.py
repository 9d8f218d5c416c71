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
