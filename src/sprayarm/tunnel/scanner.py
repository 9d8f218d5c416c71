"""The simulated 2D laser scanner on the arm (SICK LMS200 class, process.md and paper 5).

Scanner frame S: the beams lie in its y-z plane, beam angle phi from its z axis (the
boresight) towards +y, direction (0, sin phi, cos phi), phi from -fan/2 to +fan/2. The
scanner sits on the arm near the jet: its pose in the nozzle-tip frame is the mount
T_tcp_scanner, so that T_O_scanner = T_O_tcp @ T_tcp_scanner. The default mount
(ScannerMount()) puts S 0.3 m behind the nozzle tip on the jet axis, S parallel to the
tip frame: the fan plane contains the jet axis, its middle beam runs along the jet (it
measures the stand-off) and, with the jet normal to the wall, the fan is a cross-section
of the tunnel whose beam angles add to the wall angle. (The nozzle body in front of the
scanner is not modelled.)

What a scan reports, beam by beam (`Scan.ranges_m`), and why (`Scan.causes`, the
simulator's truth):
    RETURN          the range to the rock: Gaussian noise of range_noise_sigma_m, then
                    rounded to range_resolution_m
    NO_TARGET       nothing within the reach (range_max_m, shortened by a dirty window):
                    `missing_value` (+inf, or range_max_m as the raw sensor)
    DUST            a dust dropout (probability dropout_probability): `invalid_value`
    WINDOW_BLOCKED  a beam stopped by dirt on the window: `invalid_value`
    WINDOW_ECHO     an echo from dirt on the window: a short range in
                    [0, window_echo_range_m) that looks like a measurement
    DARK            the beam met a triangle marked dark (a wet, dark patch of rock that
                    returns too little light): `invalid_value`
A window contamination c in [0, 1] hits each beam with probability c (half of them
blocked, half echoing) and shortens the reach to range_max_m sqrt(1 - c) (the echo power
falls with the square of the range). invalid_value is NaN or 0 (as raw sensors do).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sprayarm import _validate
from sprayarm.errors import InputError
from sprayarm.robot.description import SourceMapping
from sprayarm.tunnel import _ray_kernels
from sprayarm.tunnel.raycast import MeshIndex

FloatArray = NDArray[np.float64]

RETURN = 0
NO_TARGET = 1
DUST = 2
WINDOW_BLOCKED = 3
WINDOW_ECHO = 4
DARK = 5
CAUSES = ("return", "no target", "dust", "window blocked", "window echo", "dark surface")


def _in_range(name: str, value: float, low: float, high: float, unit: str) -> float:
    value = float(value)
    if not (math.isfinite(value) and low <= value <= high):
        raise InputError(f"scanner {name}: {value!r}; valid: {low:g} to {high:g} {unit}")
    return value


@dataclass(frozen=True)
class ScannerSpec:
    """The scanner's measuring properties (defaults: LMS200 in its 80 m mode at 0.5 deg).

    fan_deg: fan width [deg]. beams: readings per scan (181 or 361 for the LMS200).
    scan_rate_hz: scans per second (5-75). range_max_m: reach [m].
    range_resolution_m: reported range step [m] (0: none; 1 mm to 8 m, 10 mm to 80 m).
    range_noise_sigma_m: standard deviation of the range noise [m].
    dropout_probability: dust dropouts per beam. window_contamination: dirt on the
    window, 0 (clean) to 1 (blind). window_echo_range_m: reach of window echoes [m].
    missing_value: reported for no return (inf or range_max_m). invalid_value: reported
    for an invalid return (NaN or 0).
    """

    fan_deg: float = 180.0
    beams: int = 361
    scan_rate_hz: float = 75.0
    range_max_m: float = 80.0
    range_resolution_m: float = 0.01
    range_noise_sigma_m: float = 0.005
    dropout_probability: float = 0.0
    window_contamination: float = 0.0
    window_echo_range_m: float = 0.2
    missing_value: float = math.inf
    invalid_value: float = math.nan

    def __post_init__(self) -> None:
        _in_range("fan_deg", self.fan_deg, 1.0, 360.0, "deg")
        if not (isinstance(self.beams, int) and 2 <= self.beams <= 100_000):
            raise InputError(f"scanner beams: {self.beams!r}; valid: an integer from 2 to 100000")
        _in_range("scan_rate_hz", self.scan_rate_hz, 0.1, 1000.0, "Hz")
        _in_range("range_max_m", self.range_max_m, 0.1, 1000.0, "m")
        _in_range("range_resolution_m", self.range_resolution_m, 0.0, 1.0, "m")
        _in_range("range_noise_sigma_m", self.range_noise_sigma_m, 0.0, 1.0, "m")
        _in_range("dropout_probability", self.dropout_probability, 0.0, 1.0, "")
        _in_range("window_contamination", self.window_contamination, 0.0, 1.0, "")
        _in_range("window_echo_range_m", self.window_echo_range_m, 0.0, self.range_max_m, "m")
        if self.missing_value not in (math.inf, self.range_max_m):
            raise InputError(f"scanner missing_value: {self.missing_value!r}; valid: inf or range_max_m")
        if not (math.isnan(self.invalid_value) or self.invalid_value == 0.0):
            raise InputError(f"scanner invalid_value: {self.invalid_value!r}; valid: NaN or 0")

    def beam_angles_rad(self) -> FloatArray:
        """Beam angles phi (beams,) [rad], from -fan/2 to +fan/2."""
        half = math.radians(self.fan_deg) / 2.0
        return np.linspace(-half, half, self.beams)

    def beam_directions(self) -> FloatArray:
        """Unit beam directions (beams, 3) in the scanner frame."""
        phi = self.beam_angles_rad()
        return np.column_stack([np.zeros_like(phi), np.sin(phi), np.cos(phi)])

    @property
    def reach_m(self) -> float:
        """The reach [m] with the window's contamination."""
        return self.range_max_m * math.sqrt(1.0 - self.window_contamination)


def _rotation_rpy(roll: float, pitch: float, yaw: float) -> FloatArray:
    """URDF convention: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp, cy, sy = (
        math.cos(roll),
        math.sin(roll),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(yaw),
        math.sin(yaw),
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


@dataclass(frozen=True)
class ScannerMount:
    """The scanner's pose in the nozzle-tip frame, T_tcp_scanner: translation xyz_m [m]
    and rotation rpy_rad [rad] (URDF convention, R = Rz(yaw) Ry(pitch) Rx(roll))."""

    xyz_m: tuple[float, float, float] = (0.0, 0.0, -0.3)
    rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        xyz = _validate.vector("mount xyz_m", list(self.xyz_m), 3)
        rpy = _validate.vector("mount rpy_rad", list(self.rpy_rad), 3)
        if np.abs(xyz).max() > 5.0:
            raise InputError(
                f"mount xyz_m: {xyz.tolist()}; the scanner must sit within 5 m of the nozzle tip"
            )
        object.__setattr__(self, "xyz_m", tuple(float(v) for v in xyz))
        object.__setattr__(self, "rpy_rad", tuple(float(v) for v in rpy))

    def matrix(self) -> FloatArray:
        """T_tcp_scanner (4, 4)."""
        pose = np.eye(4)
        pose[:3, :3] = _rotation_rpy(*self.rpy_rad)
        pose[:3, 3] = self.xyz_m
        return pose

    @classmethod
    def from_mapping(cls, node: Mapping[str, Any], *, source: str = "scanner mount") -> ScannerMount:
        """From a description's mapping {xyz_m: [x, y, z], rpy_deg: [r, p, y]}."""
        if not isinstance(node, Mapping) or set(node) - {"xyz_m", "rpy_deg"}:
            raise InputError(
                f"{_location(node, None, source)}: {_validate.shown(node)} is not valid; expected a mapping"
                " with xyz_m: [x, y, z] and rpy_deg: [roll, pitch, yaw]"
            )
        values = []
        for key, default, expected in (
            ("xyz_m", (0.0, 0.0, -0.3), "expected [x, y, z]: three numbers [m]"),
            ("rpy_deg", (0.0, 0.0, 0.0), "expected [roll, pitch, yaw]: three numbers [deg]"),
        ):
            raw = node.get(key, default)
            try:
                numbers = _validate.vector(key, raw, 3)
            except InputError:
                raise InputError(
                    f"{_location(node, key, source)}: {_validate.shown(raw)} is not valid; {expected}"
                ) from None
            values.append((float(numbers[0]), float(numbers[1]), float(numbers[2])))
        (x, y, z), (roll, pitch, yaw) = values
        try:
            return cls((x, y, z), (math.radians(roll), math.radians(pitch), math.radians(yaw)))
        except InputError as err:
            key = "xyz_m" if "xyz_m" in str(err) else "rpy_deg"
            raise InputError(f"{_location(node, key, source)}: {err}") from None


#: the source of a scanner section read by the robot description (sprayarm.robot)
_SECTION = "scanner"


def _location(node: Any, key: Any, source: str) -> str:
    """Where a value of the scanner section is written: 'FILE: line N: scanner.KEY' for a
    mapping read from a description file, else 'SOURCE: KEY' ('SOURCE' for key None)."""
    if isinstance(node, SourceMapping) and source in (_SECTION, f"{_SECTION}.mount"):
        where = node.where(key)
        return f"{where}: {source}" if key is None else f"{where}: {source}.{key}"
    return source if key is None else f"{source}: {key}"


def _expected(key: str) -> str:
    """What ScannerSpec accepts for a field, in its own words: 'expected 1 to 360 deg'."""
    single: dict[str, Any] = {key: math.nan}
    try:
        ScannerSpec(**single)
    except InputError as err:
        detail = str(err).split("; ", 1)[-1]
        return "expected " + detail.removeprefix("valid: ")
    return "expected a number"  # pragma: no cover - every field refuses NaN


def _spec_from_mapping(node: Mapping[str, Any], source: str) -> ScannerSpec:
    names = {f for f in ScannerSpec.__dataclass_fields__ if f not in ("missing_value", "invalid_value")}
    valid = names | {"mount", "model"}
    unknown = [key for key in node if key not in valid]
    if unknown:
        raise InputError(
            f"{_location(node, unknown[0], source)}: unknown key(s) {sorted(map(str, unknown))};"
            f" valid: {sorted(valid)}"
        )
    values: dict[str, Any] = {}
    for key in (key for key in node if key in names):  # in the order of the file
        value = node[key]
        number: float | int
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(
                f"{_location(node, key, source)}: {_validate.shown(value)} is not a number; {_expected(key)}"
            )
        try:
            number = value  # as written: an int stays an int
            if not math.isfinite(float(value)):  # a 400-digit integer: OverflowError
                raise InputError(key)
            if key == "beams" and float(number).is_integer():
                number = int(number)
            single: dict[str, Any] = {key: number}
            ScannerSpec(**single)  # the field's own check, the others at their defaults
        except (InputError, OverflowError):
            raise InputError(
                f"{_location(node, key, source)}: {_validate.shown(value)} is not valid; {_expected(key)}"
            ) from None
        values[key] = number
    try:
        return ScannerSpec(**values)
    except InputError as err:  # checks across fields (window_echo_range_m <= range_max_m)
        raise InputError(f"{_location(node, None, source)}: {err}") from None


def scanner_from_mapping(node: Any, *, seed: int = 0, source: str = "scanner") -> LaserScanner:
    """A LaserScanner from a description's `scanner` section: the ScannerSpec fields
    (but missing_value and invalid_value, the simulator's choice), `mount` as in
    ScannerMount.from_mapping, and an optional `model` name.

    Raises InputError "FILE: line N: scanner.FIELD: VALUE is not valid; expected ..." for
    a section read by the robot description (source names it otherwise)."""
    if not isinstance(node, Mapping):
        raise InputError(f"{source}: {_validate.shown(node)} is not valid; expected a mapping")
    mount_node = node.get("mount", {})
    if isinstance(node, SourceMapping) and source == _SECTION and isinstance(mount_node, SourceMapping):
        mount = ScannerMount.from_mapping(mount_node, source=f"{_SECTION}.mount")
    else:
        mount = ScannerMount.from_mapping(mount_node, source=_location(node, "mount", source))
    return LaserScanner(_spec_from_mapping(node, source), mount, seed=seed)


class Scan(NamedTuple):
    """One scan: what the scanner reports and, beside it, the simulator's truth."""

    ranges_m: FloatArray  # (beams,) as reported (module docstring)
    beam_angles_rad: FloatArray  # (beams,)
    pose: FloatArray  # (4, 4) T_O_scanner
    time_s: float
    true_ranges_m: FloatArray  # (beams,) distance to the rock, inf beyond the reach
    causes: NDArray[np.int8]  # (beams,) RETURN, NO_TARGET, DUST, WINDOW_BLOCKED, WINDOW_ECHO


#: More beams than this are cast on all cores (by default; LaserScanner.scan).
PARALLEL_BEAMS = 4096


class LaserScanner:
    """A scanner (spec) on its mount, with its own random stream (seed): successive
    scans draw new noise, the same seed gives the same scans."""

    def __init__(
        self, spec: ScannerSpec | None = None, mount: ScannerMount | None = None, *, seed: int = 0
    ) -> None:
        self.spec = spec or ScannerSpec()
        self.mount = mount or ScannerMount()
        self.mount_matrix = self.mount.matrix()
        self._directions = self.spec.beam_directions()
        self._angles = self.spec.beam_angles_rad()
        self._rng = np.random.default_rng(seed)

    def true_ranges(self, target: MeshIndex, pose: FloatArray) -> FloatArray:
        """Distances [m] along the beams from a scanner pose T_O_scanner (4, 4) to the
        mesh, inf where nothing lies within the reach."""
        return self._cast(target, pose)[0]

    def _cast(
        self, target: MeshIndex, pose: FloatArray, *, parallel: bool | None = None
    ) -> tuple[FloatArray, NDArray[np.int64]]:
        """(distances as true_ranges, the triangle hit by each beam or -1)."""
        beams = len(self._directions)
        origins = np.ascontiguousarray(np.broadcast_to(pose[:3, 3], (beams, 3)))
        directions = np.ascontiguousarray(self._directions @ pose[:3, :3].T)
        t = np.empty(beams)
        tri = np.empty(beams, dtype=np.int64)
        threads = beams > PARALLEL_BEAMS if parallel is None else parallel
        kernel = _ray_kernels.cast_kernel if threads else _ray_kernels.cast_serial_kernel
        kernel(
            origins,
            directions,
            self.spec.reach_m,
            target.triangles,
            target.grid,
            target.cell_start,
            target.cell_items,
            t,
            tri,
        )
        return t, tri

    def scan(
        self,
        target: MeshIndex,
        pose: Any,
        *,
        time_s: float = 0.0,
        dark: Any = None,
        parallel: bool | None = None,
    ) -> Scan:
        """One scan of the mesh from the scanner pose T_O_scanner (4, 4). dark: None or a
        boolean mask over the mesh's triangles, True where the rock returns no light.
        parallel: True casts the beams on all cores, False on the calling thread alone
        without holding the interpreter lock (a scanner thread beside the real-time loop),
        None (default) on all cores only for more than PARALLEL_BEAMS beams (a parallel
        launch costs more than a scan of a few hundred beams); the scan is the same."""
        pose = np.asarray(pose, dtype=np.float64)
        if pose.shape != (4, 4) or not np.isfinite(pose).all():
            raise InputError(f"pose: shape {pose.shape}; expected a finite (4, 4) T_O_scanner")
        spec = self.spec
        truth, triangles = self._cast(target, pose, parallel=parallel)
        beams = len(truth)
        rng = self._rng
        causes = np.where(np.isfinite(truth), RETURN, NO_TARGET).astype(np.int8)
        window = rng.random(beams) < spec.window_contamination
        echo = rng.random(beams) < 0.5
        causes[window & echo] = WINDOW_ECHO
        causes[window & ~echo] = WINDOW_BLOCKED
        causes[(causes == RETURN) & (rng.random(beams) < spec.dropout_probability)] = DUST
        if dark is not None:
            mask = np.asarray(dark)
            if mask.dtype != np.bool_ or mask.shape != (len(target.triangles),):
                raise InputError(
                    f"dark: {mask.dtype} of shape {mask.shape}; expected booleans ({len(target.triangles)},),"
                    " one per triangle"
                )
            causes[(causes == RETURN) & (triangles >= 0) & mask[np.maximum(triangles, 0)]] = DARK
        noisy = (
            truth + rng.normal(0.0, spec.range_noise_sigma_m, beams)
            if spec.range_noise_sigma_m
            else truth.copy()
        )
        if spec.range_resolution_m:
            noisy = np.round(noisy / spec.range_resolution_m) * spec.range_resolution_m
        ranges = np.where(causes == RETURN, np.clip(noisy, 0.0, spec.range_max_m), spec.invalid_value)
        ranges[causes == NO_TARGET] = spec.missing_value
        echoes = causes == WINDOW_ECHO
        ranges[echoes] = rng.uniform(0.0, spec.window_echo_range_m, int(echoes.sum()))
        return Scan(ranges, self._angles.copy(), pose.copy(), float(time_s), truth, causes)
