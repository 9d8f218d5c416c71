"""Scenarios: what to run, as a YAML file in scenarios/ or built in Python.

    format: sprayarm-scenario/1
    name: crown-arc
    method: nullspace            # nullspace (paper 3.2) | constrained (paper 3.1) | limits
    control_rate: 1000 Hz
    trajectory:
      kind: arc                  # line | arc | raster | stream | area
      station: 8 m
      from: -60 deg
      to: 60 deg
      stand_off: 1.5 m
      speed: 0.3 m/s

Dimensional values carry their unit ("0.3 m/s", "60 deg"); SI inside. An unknown key, a
missing field, a bare number or a wrong unit raises ScenarioError naming the file, the
line and the field. docs/scenarios.md lists every key.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

from sprayarm import _validate
from sprayarm.errors import InputError, ScenarioError, UnitError
from sprayarm.plan import paths
from sprayarm.units import parse_quantity

FORMAT = "sprayarm-scenario/1"
Method = Literal["nullspace", "constrained", "limits"]
#: The redundancy resolutions a scenario may name: the paper's two and the limit- and
#: flow-aware QP per tick (sprayarm.resolve.limits).
METHODS: tuple[Method, ...] = ("nullspace", "constrained", "limits")

# -- valid ranges ---------------------------------------------------------------------------

#: unit in which a dimension's range is shown to the writer of a file: (unit, its SI value)
_SHOWN_UNIT = {
    "length": ("m", 1.0),
    "speed": ("m/s", 1.0),
    "angle": ("deg", math.pi / 180.0),
    "angular_speed": ("deg/s", math.pi / 180.0),
    "time": ("s", 1.0),
    "frequency": ("Hz", 1.0),
    "flow": ("m3/h", 1.0 / 3600.0),
    "thickness": ("mm", 1e-3),
    "": ("", 1.0),
}
_SI_UNIT = {"angle": "rad", "angular_speed": "rad/s", "flow": "m3/s", "thickness": "m"}
_NOUN = {"": "a number", "angle": "an angle", "angular_speed": "an angular speed"}


@dataclass(frozen=True)
class _Limits:
    """The valid values of a field [SI]: low to high, each end open or closed."""

    low: float
    high: float
    low_open: bool = False
    high_open: bool = False

    def contains(self, value: float) -> bool:
        above = self.low < value if self.low_open else self.low <= value
        below = value < self.high if self.high_open else value <= self.high
        return math.isfinite(value) and above and below

    def describe(self, dimension: str, *, si: bool = False) -> str:
        """'a speed > 0 and <= 5 m/s', in the unit of the file (or SI)."""
        unit, factor = _SHOWN_UNIT[dimension]
        if si:
            unit, factor = _SI_UNIT.get(dimension, unit), 1.0
        noun = _NOUN.get(dimension, f"a {dimension}")
        suffix = f" {unit}" if unit else ""
        low, high = self.low / factor, self.high / factor
        if high == math.inf:
            return f"{noun} {'>' if self.low_open else '>='} {low:g}{suffix}"
        if not (self.low_open or self.high_open):
            return f"{noun} from {low:g} to {high:g}{suffix}"
        above = ">" if self.low_open else ">="
        below = "<" if self.high_open else "<="
        return f"{noun} {above} {low:g} and {below} {high:g}{suffix}"


_POSITION = _Limits(-1e4, 1e4)  # [m]: stations and coordinates in the vehicle frame
_ANGLE = _Limits(-2.0 * math.pi, 2.0 * math.pi)  # [rad]: wall angles, alpha
_BETA = _Limits(-math.pi / 2.0, math.pi / 2.0)  # [rad]: the jet's beta (paper eq. 2)
_PATH_SPEED = _Limits(0.0, 5.0, low_open=True)  # [m/s]
_PATH_STAND_OFF = _Limits(0.0, 10.0, low_open=True)  # [m]
_SEED = (0, 2**63 - 1)  # random seeds: whole numbers
MAX_PATH_S = 3600.0  # the longest programmed path (line, arc, raster) at its speed [s]

# attribute: (field in the file, dimension, valid values)
_FieldTable = dict[str, tuple[str, str, _Limits]]
_SCAN_FIELDS: _FieldTable = {
    "scan_station_step_m": ("scan.station_step", "length", _Limits(0.005, 2.0)),
    "scan_angle_step_rad": ("scan.angle_step", "angle", _Limits(0.01, math.pi)),
    "dust_dropout": ("scan.dust_dropout", "", _Limits(0.0, 0.9)),
    "cell_m": ("cell", "length", _Limits(0.02, 1.0)),
}
_BOUNDS_FIELDS: _FieldTable = {
    "station_from_m": ("station_from", "length", _POSITION),
    "station_to_m": ("station_to", "length", _POSITION),
    "from_rad": ("from", "angle", _ANGLE),
    "to_rad": ("to", "angle", _ANGLE),
}
_AREA_FIELDS: _FieldTable = {
    **_BOUNDS_FIELDS,
    "thickness_m": ("thickness", "thickness", _Limits(1e-3, 1.0)),
    "flow_m3s": ("flow", "flow", _Limits(1e-5, 0.1)),
    "stand_off_m": ("stand_off", "length", _Limits(0.3, 5.0)),
    "spacing_m": ("spacing", "length", _Limits(0.0, 5.0, low_open=True)),
    "overlap_m": ("overlap", "length", _Limits(0.0, 5.0)),
    "clearance_m": ("clearance", "length", _Limits(0.0, 5.0)),
    "max_speed_m_s": ("max_speed", "speed", _Limits(0.01, 5.0)),
    "scan_margin_m": ("scan.margin", "length", _Limits(0.0, 10.0)),
    **_SCAN_FIELDS,
}
_AUTOMATIC_FIELDS: _FieldTable = {
    **_BOUNDS_FIELDS,
    "start_station_m": ("start.station", "length", _POSITION),
    "start_angle_rad": ("start.angle", "angle", _ANGLE),
    "stand_off_m": ("stand_off", "length", _Limits(0.3, 5.0)),
    "max_speed_m_s": ("max_speed", "speed", _Limits(0.01, 2.0)),
    "deadband": ("deadband", "", _Limits(0.0, 0.9)),
    "timeout_s": ("timeout", "time", _Limits(0.001, 10.0)),
    "flow_m3s": ("flow", "flow", _Limits(1e-5, 0.1)),
    "thickness_m": ("thickness", "thickness", _Limits(1e-3, 1.0)),
    **_SCAN_FIELDS,
}
_STREAM_FIELDS: _FieldTable = {
    "max_linear_speed_m_s": ("max_linear_speed", "speed", _Limits(0.0, 10.0, low_open=True)),
    "max_angular_speed_rad_s": ("max_angular_speed", "angular_speed", _Limits(0.0, 10.0, low_open=True)),
    "max_tcp_speed_m_s": ("max_tcp_speed", "speed", _Limits(0.0, 10.0, low_open=True)),
    "deadband": ("deadband", "", _Limits(0.0, 1.0, high_open=True)),
    "timeout_s": ("timeout", "time", _Limits(0.001, 10.0)),
}
_TUNNEL_FIELDS: _FieldTable = {
    "start_station_m": ("stations.from", "length", _POSITION),
    "face_station_m": ("stations.to", "length", _POSITION),
    "roughness_rms_m": ("roughness.rms", "length", _Limits(0.0, 2.0)),
    "roughness_mean_m": ("roughness.mean", "length", _Limits(-2.0, 2.0)),
    "correlation_length_m": ("roughness.correlation_length", "length", _Limits(0.01, 100.0)),
    "mesh_spacing_m": ("mesh_spacing", "length", _Limits(0.01, 2.0)),
}
_PROFILE_SIZE = {  # kind: the two sizes of profile_size_m, as in the file
    "circular": (("diameter", _Limits(0.0, 100.0, low_open=True)), ("centre_height", _Limits(-100.0, 100.0))),
    "horseshoe": (
        ("width", _Limits(0.0, 100.0, low_open=True)),
        ("wall_height", _Limits(0.0, 100.0, low_open=True)),
    ),
}
_SCENARIO_FIELDS: _FieldTable = {
    "control_rate_hz": ("control_rate", "frequency", _Limits(10.0, 100_000.0)),
    "q3_start_m": ("start.q3", "length", _Limits(-100.0, 100.0)),
    "servo_gain": ("servo_gain", "", _Limits(0.0, 1000.0)),
    "settle_s": ("settle", "time", _Limits(0.0, 3600.0)),
}
_WALL_FIELDS: _FieldTable = {
    "radius_m": ("wall.radius", "length", _Limits(0.5, 100.0)),
    "centre_height_m": ("wall.centre_height", "length", _Limits(-100.0, 100.0)),
}


def _check_fields(spec: object, table: _FieldTable, prefix: str = "trajectory.") -> None:
    """Each attribute of `spec` in `table` (None: not given) within its range; raises
    ScenarioError naming the attribute and the field of the file."""
    for attribute, (key, dimension, limits) in table.items():
        value = getattr(spec, attribute)
        if value is None:
            continue
        real = isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))
        if not (real and limits.contains(float(value))):
            raise ScenarioError(
                f"{prefix}{key} ({attribute}): {value!r} is not valid; expected"
                f" {limits.describe(dimension, si=True)}"
            )


def _check_whole(name: str, value: object, low: int, high: int) -> None:
    """An int or NumPy integer (not a bool) from low to high."""
    whole = isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))
    if not (whole and low <= int(value) <= high):  # type: ignore[call-overload]
        raise ScenarioError(f"{name}: {value!r} is not valid; expected a whole number from {low} to {high}")


@dataclass(frozen=True)
class LinePath:
    """Straight nozzle motion between two poses [m, rad] at a speed [m/s]."""

    start: tuple[float, float, float, float, float]
    end: tuple[float, float, float, float, float]
    speed_m_s: float
    kind: Literal["line"] = "line"


@dataclass(frozen=True)
class ArcPath:
    """Nozzle along a wall cross-section, jet normal to the wall."""

    station_m: float
    from_rad: float
    to_rad: float
    stand_off_m: float
    speed_m_s: float
    kind: Literal["arc"] = "arc"


@dataclass(frozen=True)
class RasterPath:
    """Passes along the tunnel over a wall patch, from the bottom up."""

    station_from_m: float
    station_to_m: float
    theta_from_rad: float
    theta_to_rad: float
    spacing_m: float
    stand_off_m: float
    speed_m_s: float
    kind: Literal["raster"] = "raster"


@dataclass(frozen=True)
class StreamPath:
    """A recorded space-mouse stream (io.streams) from a start pose [m, rad]."""

    file: Path
    start: tuple[float, float, float, float, float]
    frame: Literal["vehicle", "nozzle"] = "vehicle"
    max_linear_speed_m_s: float = 0.3
    max_angular_speed_rad_s: float = 0.3
    max_tcp_speed_m_s: float = 0.4
    deadband: float = 0.05
    timeout_s: float = 0.1
    kind: Literal["stream"] = "stream"


@dataclass(frozen=True)
class AreaPath:
    """Automatic area spraying (sim.area_run): scan the area, plan the raster
    (plan.plan_area), spray it in the closed loop, scan again and measure the layer.
    Angles from the crown towards +y [rad]; None: the planner's default."""

    station_from_m: float
    station_to_m: float
    from_rad: float
    to_rad: float
    thickness_m: float
    flow_m3s: float
    stand_off_m: float = 1.5
    spacing_m: float | None = None
    overlap_m: float | None = None
    clearance_m: float | None = None
    max_speed_m_s: float = 1.0
    scan_station_step_m: float = 0.05
    scan_angle_step_rad: float = math.radians(35.0)
    scan_margin_m: float | None = None  # the scanned area beyond the selected one (None: overlap + 0.1 m)
    dust_dropout: float = 0.0  # probability of a dust dropout per beam
    cell_m: float = 0.1  # cells of the wall model (the thickness map)
    kind: Literal["area"] = "area"

    def __post_init__(self) -> None:
        _check_fields(self, _AREA_FIELDS)
        if not self.station_from_m < self.station_to_m:
            raise ScenarioError(
                f"trajectory.station_from {self.station_from_m!r} m must be less than"
                f" trajectory.station_to {self.station_to_m!r} m"
            )
        if not self.from_rad < self.to_rad:
            raise ScenarioError(f"trajectory.from {self.from_rad!r} rad must be less than to {self.to_rad!r}")


@dataclass(frozen=True)
class AutomaticPath:
    """The automatic mode (paper 1 and 5; sim.automatic_run): the arm scans the area, then
    a recorded space-mouse stream (the io.streams CSV; vx along the tunnel, vy along the
    profile towards +angle, the other axes unused) moves the nozzle along the measured
    wall at the stand-off with the jet normal to it, from a start point on the wall. With
    a concrete flow the pump runs while the operator drives, and the layer is measured by
    a second scan against `thickness_m` (the reference layer of the statistics)."""

    file: Path
    start_station_m: float
    start_angle_rad: float
    station_from_m: float
    station_to_m: float
    from_rad: float
    to_rad: float
    stand_off_m: float = 1.5
    max_speed_m_s: float = 0.3
    deadband: float = 0.05
    timeout_s: float = 0.1
    flow_m3s: float | None = None
    thickness_m: float = 0.1
    scan_station_step_m: float = 0.05
    scan_angle_step_rad: float = math.radians(35.0)
    dust_dropout: float = 0.0
    cell_m: float = 0.1
    kind: Literal["automatic"] = "automatic"

    def __post_init__(self) -> None:
        _check_fields(self, _AUTOMATIC_FIELDS)
        if not (self.station_from_m < self.station_to_m and self.from_rad < self.to_rad):
            raise ScenarioError(
                f"trajectory: the scanned area {self.station_from_m!r}..{self.station_to_m!r} m,"
                f" {self.from_rad!r}..{self.to_rad!r} rad: each 'from' must be less than its 'to'"
            )


@dataclass(frozen=True)
class TunnelSpec:
    """The simulated tunnel of an area run: profile (a T-profile name or a CSV file),
    stations [m], rock roughness, mesh edge [m]."""

    profile: str = "T10.5"  # a T-profile name, "circular", "horseshoe" or a CSV file's stem
    profile_file: Path | None = None
    # circular: (diameter, centre height above the road) [m]; horseshoe: (width, wall height)
    profile_size_m: tuple[float, float] | None = None
    start_station_m: float = 0.0
    face_station_m: float = 16.0
    roughness_rms_m: float = 0.1
    roughness_mean_m: float = 0.1
    correlation_length_m: float = 1.0
    roughness_seed: int = 0
    mesh_spacing_m: float = 0.1
    # wet, dark patches the scanner gets no return from: (station_from, station_to,
    # angle_from, angle_to) [m, rad], angles from the crown towards +y
    wet_patches: tuple[tuple[float, float, float, float], ...] = ()

    def __post_init__(self) -> None:
        _check_fields(self, _TUNNEL_FIELDS, "tunnel.")
        _check_whole("tunnel.roughness.seed (roughness_seed)", self.roughness_seed, *_SEED)
        if not self.face_station_m - self.start_station_m >= 0.1:
            raise ScenarioError(
                f"tunnel.stations: {self.start_station_m!r} to {self.face_station_m!r} m is not valid;"
                " expected the face at least 0.1 m beyond the start"
            )
        if self.profile_file is None:
            _check_profile(self.profile, self.profile_size_m)
        for k, box in enumerate(self.wet_patches):
            inside = len(box) == 4 and all(
                limits.contains(v)
                for v, limits in zip(box, (_POSITION, _POSITION, _ANGLE, _ANGLE), strict=True)
            )
            if not (inside and box[0] < box[1] and box[2] < box[3]):
                raise ScenarioError(
                    f"tunnel.wet_patches[{k}]: {box!r} is not valid; expected (station_from, station_to,"
                    " angle_from, angle_to) [m, rad], each 'from' less than its 'to'"
                )


def _check_profile(profile: str, size: tuple[float, float] | None) -> None:
    """A T-profile name, or "circular" or "horseshoe" with its two sizes [m]."""
    from sprayarm.tunnel.profile import T_PROFILES

    if profile in _PROFILE_SIZE:
        (first, first_limits), (second, second_limits) = _PROFILE_SIZE[profile]
        if size is None or len(size) != 2:
            raise ScenarioError(
                f"tunnel.profile: {profile!r} needs profile_size_m = ({first}, {second}) [m]; got {size!r}"
            )
        for name, value, limits in ((first, size[0], first_limits), (second, size[1], second_limits)):
            if not limits.contains(value):
                raise ScenarioError(
                    f"tunnel.profile.{name}: {value!r} is not valid; expected {limits.describe('length')}"
                )
        if profile == "circular" and not abs(size[1]) < size[0] / 2.0:
            raise ScenarioError(
                f"tunnel.profile.centre_height: {size[1]!r} m is not valid; expected the road (z = 0) to cut"
                f" the circle: |centre_height| < diameter / 2 = {size[0] / 2.0:g} m"
            )
    elif profile not in T_PROFILES:
        raise ScenarioError(
            f"tunnel.profile: {profile!r} is not valid; valid: {', '.join(T_PROFILES)}, circular, horseshoe"
            " or a .csv profile file"
        )


PathSpec = LinePath | ArcPath | RasterPath | StreamPath | AreaPath | AutomaticPath

ACTIONS = (
    "emergency_stop",
    "reset",
    "press_enable",
    "release_enable",
    "pump_on",
    "pump_off",
    "mode_off",
    "mode_cartesian",
    "mode_manual",
)


@dataclass(frozen=True)
class Event:
    """An operator action on the control unit at a time of the run [s]."""

    at_s: float
    action: str

    def __post_init__(self) -> None:
        if self.action not in ACTIONS:
            raise ScenarioError(f"event action: {self.action!r} is not valid; valid: {', '.join(ACTIONS)}")
        if (
            isinstance(self.at_s, bool)
            or not isinstance(self.at_s, (int, float))
            or not _EVENT_TIME.contains(self.at_s)
        ):
            raise ScenarioError(
                f"event at_s: {self.at_s!r} is not valid; expected {_EVENT_TIME.describe('time')}"
            )


_EVENT_TIME = _Limits(0.0, math.inf)  # [s]


@dataclass(frozen=True)
class Scenario:
    """A closed-loop run: robot, method, rates and the programmed path."""

    name: str
    trajectory: PathSpec
    method: Method = "nullspace"
    constraint_motion: Literal["paper", "exact"] = "paper"
    robot: Path | None = None  # a description file or directory; None: the sc30
    control_rate_hz: float = 1000.0
    plant_substeps: int = 4
    seed: int = 0
    q3_start_m: float = 0.6  # telescope 1 for the start pose (and held by "constrained")
    wall: paths.Wall = field(default_factory=paths.Wall)
    servo_gain: float = 8.0  # joint position feedback [1/s]
    events: tuple[Event, ...] = ()  # operator actions on the control unit
    settle_s: float = 0.5  # time at the start pose before the path starts
    description: str = ""
    tunnel: TunnelSpec = field(default_factory=TunnelSpec)  # the rock wall of an area run
    # where the scenario was read: "FILE: line N" of its trajectory ("" when built in
    # Python), so that an error building the path names it
    source: str = field(default="", repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            valid = ", ".join(repr(m) for m in METHODS)
            raise ScenarioError(f"method: {self.method!r} is not valid; valid: {valid}")
        if self.constraint_motion not in ("paper", "exact"):
            raise ScenarioError(
                f"constraint_motion: {self.constraint_motion!r} is not valid; valid: 'paper', 'exact'"
            )
        _check_fields(self, _SCENARIO_FIELDS, "")
        _check_fields(self.wall, _WALL_FIELDS, "")
        _check_whole("plant_substeps", self.plant_substeps, 1, 1000)
        _check_whole("seed", self.seed, *_SEED)

    def path_table(self) -> paths.PathTable:
        """The sampled path of this scenario. Bad values raise InputError; ScenarioError
        naming the file and line of the trajectory for a scenario read from a file."""
        if not self.source:
            return self._path_table()
        try:
            return self._path_table()
        except ScenarioError:
            raise
        except InputError as err:
            raise ScenarioError(f"{self.source}: trajectory: {err}") from None

    def _path_table(self) -> paths.PathTable:
        spec = self.trajectory
        if isinstance(spec, AreaPath | AutomaticPath):
            raise ScenarioError(
                f"an {spec.kind} trajectory is planned from a scan of the wall: run it with"
                " sprayarm run (sim.area_run, sim.automatic_run)"
            )
        if isinstance(spec, StreamPath):
            # the stream drives the Cartesian mode tick by tick (sim.run): its table is the
            # start pose held for the stream's duration, no path integrated beforehand
            from sprayarm.io.streams import read_stream

            stream = read_stream(spec.file)
            start = np.array(spec.start, dtype=np.float64)
            duration = max(float(stream.time_s[-1] - stream.time_s[0]), 1e-3)
            description = f"space-mouse stream {spec.file.name} in the Cartesian mode"
            return paths.path_table_from(np.vstack([start, start, start]), duration, description)
        if isinstance(spec, LinePath):
            return paths.line(spec.start, spec.end, spec.speed_m_s)  # type: ignore[arg-type]
        if isinstance(spec, ArcPath):
            return paths.arc(
                self.wall, spec.station_m, spec.from_rad, spec.to_rad, spec.stand_off_m, spec.speed_m_s
            )
        return paths.raster(
            self.wall,
            spec.station_from_m,
            spec.station_to_m,
            spec.theta_from_rad,
            spec.theta_to_rad,
            spec.spacing_m,
            spec.stand_off_m,
            spec.speed_m_s,
        )


# -- reading files, with line numbers ---------------------------------------------------


class _Reader:
    """Values of a composed YAML document with the line of every key. Each problem is a
    ScenarioError "FILE: line N: FIELD: VALUE is not valid; expected ..."."""

    def __init__(self, path: Path, text: str) -> None:
        self.path = path
        try:
            root = _validate.compose_yaml(text)
        except _validate.FileReadError as problem:
            raise ScenarioError(f"{path}: line {max(problem.line, 1)}: {problem.problem}") from None
        if not isinstance(root, yaml.MappingNode):
            raise ScenarioError(f"{path}: line 1: the scenario must be a mapping of keys")
        self.root = root

    def where(self, node: yaml.Node) -> str:
        return f"{self.path}: line {node.start_mark.line + 1}"

    def fail(self, node: yaml.Node, field_name: str, problem: str) -> ScenarioError:
        return ScenarioError(f"{self.where(node)}: {field_name}: {problem}")

    @staticmethod
    def text(node: yaml.Node) -> str:
        """The value as written (shortened), for a message."""
        if isinstance(node, yaml.ScalarNode):
            return _validate.shorten(str(node.value)) if node.value else "''"
        return "a list" if isinstance(node, yaml.SequenceNode) else "a mapping"

    def mapping(
        self, node: yaml.Node, where: str, required: set[str], optional: set[str]
    ) -> dict[str, yaml.Node]:
        if not isinstance(node, yaml.MappingNode):
            raise self.fail(
                node, where or "scenario", f"{self.text(node)} is not valid; expected a mapping of keys"
            )
        out: dict[str, yaml.Node] = {}
        for key_node, value_node in node.value:
            if not isinstance(key_node, yaml.ScalarNode):
                raise self.fail(key_node, where or "scenario", f"{self.text(key_node)} is not valid as a key")
            key = str(key_node.value)
            name = f"{where}.{key}" if where else key
            if key not in required | optional:
                raise self.fail(
                    key_node,
                    _validate.shorten(name),
                    f"unknown key; valid here: {', '.join(sorted(required | optional))}",
                )
            if key in out:
                raise self.fail(key_node, name, "given twice")
            out[key] = value_node
        missing = required - set(out)
        if missing:
            raise self.fail(node, where or "scenario", f"missing field(s): {', '.join(sorted(missing))}")
        return out

    def scalar(self, node: yaml.Node, name: str) -> Any:
        if not isinstance(node, yaml.ScalarNode):
            raise self.fail(node, name, f"{self.text(node)} is not valid; expected a single value")
        try:
            return yaml.constructor.SafeConstructor().construct_object(node, deep=True)
        except (yaml.YAMLError, ValueError, OverflowError) as err:  # e.g. a bad !!timestamp
            problem = getattr(err, "problem", None) or str(err)
            raise self.fail(node, name, f"{self.text(node)} is not valid ({problem})") from None

    def quantity(self, node: yaml.Node, name: str, dimension: str, limits: _Limits | None = None) -> float:
        try:
            value = parse_quantity(self.scalar(node, name), dimension)
        except UnitError as err:
            raise self.fail(node, name, str(err)) from None
        if limits is not None and not limits.contains(value):
            raise self.fail(
                node, name, f"{self.text(node)} is not valid; expected {limits.describe(dimension)}"
            )
        return value

    def number(self, node: yaml.Node, name: str, limits: _Limits) -> float:
        """A bare number (no unit) within limits."""
        value = self.scalar(node, name)
        expected = f"{self.text(node)} is not valid; expected {limits.describe('')}"
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(node, name, expected)
        try:
            number = float(value)
        except OverflowError:
            raise self.fail(node, name, expected) from None
        if not limits.contains(number):
            raise self.fail(node, name, expected)
        return number

    def whole(self, node: yaml.Node, name: str, low: int, high: int) -> int:
        """A whole number from low to high (4.0 counts as 4)."""
        value = self.scalar(node, name)
        expected = f"{self.text(node)} is not valid; expected a whole number from {low} to {high}"
        if isinstance(value, float) and math.isfinite(value) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
            raise self.fail(node, name, expected)
        return value

    def choice(self, node: yaml.Node, name: str, valid: tuple[str, ...]) -> str:
        value = self.scalar(node, name)
        if not isinstance(value, str) or value not in valid:
            raise self.fail(node, name, f"{self.text(node)} is not valid; valid: {', '.join(valid)}")
        return value

    def name(self, node: yaml.Node, name: str) -> str:
        """A text (a name, a description)."""
        return str(self.scalar(node, name))

    def file(self, node: yaml.Node, name: str, what: str, *, directory: bool = False) -> Path:
        """A file (or a directory) that exists, relative to the scenario file."""
        value = self.scalar(node, name)
        expected = f"expected {what}, relative to the scenario file"
        if not isinstance(value, str):
            raise self.fail(node, name, f"{self.text(node)} is not valid; {expected}")
        try:
            _validate.check_path(value, name)
        except InputError:
            raise self.fail(node, name, f"{self.text(node)} is not valid; {expected}") from None
        path = self.path.parent / value
        try:
            found = path.is_file() or (directory and path.is_dir())
        except OSError as err:
            raise self.fail(
                node, name, f"{self.text(node)} cannot be read ({err.strerror}); {expected}"
            ) from None
        if not found:
            raise self.fail(node, name, f"{self.text(node)} is not valid: {path} does not exist; {expected}")
        return path

    def field(
        self, node: yaml.Node, table: _FieldTable, attribute: str, prefix: str = "trajectory."
    ) -> float:
        """The value of `attribute` of a field table, checked against its range."""
        key, dimension, limits = table[attribute]
        if dimension:
            return self.quantity(node, prefix + key, dimension, limits)
        return self.number(node, prefix + key, limits)

    def ordered(
        self, low: yaml.Node, high: yaml.Node, low_name: str, high_name: str, values: tuple[float, float]
    ) -> None:
        """values[0] < values[1], else an error at `high`."""
        if not values[0] < values[1]:
            raise self.fail(
                high,
                high_name,
                f"{self.text(high)} is not valid; expected more than {low_name} ({self.text(low)})",
            )


_POSE_KEYS = {"x": ("length", _POSITION), "y": ("length", _POSITION), "z": ("length", _POSITION)}
_POSE_KEYS |= {"alpha": ("angle", _ANGLE), "beta": ("angle", _BETA)}


def _pose(reader: _Reader, node: yaml.Node, name: str) -> tuple[float, float, float, float, float]:
    fields = reader.mapping(node, name, set(_POSE_KEYS), set())
    x, y, z, alpha, beta = (
        reader.quantity(fields[k], f"{name}.{k}", d, lim) for k, (d, lim) in _POSE_KEYS.items()
    )
    return (x, y, z, alpha, beta)


def _trajectory(reader: _Reader, node: yaml.Node, wall: paths.Wall) -> PathSpec:
    if not isinstance(node, yaml.MappingNode):
        raise reader.fail(
            node, "trajectory", f"{reader.text(node)} is not valid; expected a mapping with a kind"
        )
    kinds = {str(k.value): v for k, v in node.value if isinstance(k, yaml.ScalarNode)}
    if "kind" not in kinds:
        raise reader.fail(node, "trajectory", "missing field(s): kind")
    kind = reader.choice(
        kinds["kind"], "trajectory.kind", ("line", "arc", "raster", "stream", "area", "automatic")
    )
    if kind == "area":
        return _area(reader, node)
    if kind == "automatic":
        return _automatic(reader, node)
    if kind == "stream":
        return _stream(reader, node)
    spec = _programmed(reader, node, kind, wall)
    duration = _path_duration_s(spec, wall)
    if not duration <= MAX_PATH_S:
        raise reader.fail(
            node,
            "trajectory",
            f"the {kind} would take about {duration:.3g} s; expected at most {MAX_PATH_S:g} s"
            " (a higher speed or a shorter path)",
        )
    return spec


def _stream(reader: _Reader, node: yaml.Node) -> StreamPath:
    optional = {"frame", "max_linear_speed", "max_angular_speed", "max_tcp_speed", "deadband", "timeout"}
    f = reader.mapping(node, "trajectory", {"kind", "file", "start"}, optional)
    values: dict[str, Any] = {
        "file": reader.file(f["file"], "trajectory.file", "a recorded stream (CSV)"),
        "start": _pose(reader, f["start"], "trajectory.start"),
    }
    if "frame" in f:
        values["frame"] = reader.choice(f["frame"], "trajectory.frame", ("vehicle", "nozzle"))
    for attribute, (key, _, _) in _STREAM_FIELDS.items():
        if key in f:
            values[attribute] = reader.field(f[key], _STREAM_FIELDS, attribute)
    return StreamPath(**values)


def _programmed(
    reader: _Reader, node: yaml.Node, kind: str, wall: paths.Wall
) -> LinePath | ArcPath | RasterPath:
    """A line, arc or raster, with the checks of plan.paths done here, on the file's fields."""
    q = reader.quantity
    if kind == "line":
        f = reader.mapping(node, "trajectory", {"kind", "from", "to", "speed"}, set())
        start, end = _pose(reader, f["from"], "trajectory.from"), _pose(reader, f["to"], "trajectory.to")
        if start[:3] == end[:3]:
            raise reader.fail(
                f["to"],
                "trajectory.to",
                "the same position as trajectory.from is not valid; expected a line with a length",
            )
        return LinePath(
            start=start, end=end, speed_m_s=q(f["speed"], "trajectory.speed", "speed", _PATH_SPEED)
        )
    if kind == "arc":
        f = reader.mapping(node, "trajectory", {"kind", "station", "from", "to", "stand_off", "speed"}, set())
        arc = ArcPath(
            station_m=q(f["station"], "trajectory.station", "length", _POSITION),
            from_rad=q(f["from"], "trajectory.from", "angle", _ANGLE),
            to_rad=q(f["to"], "trajectory.to", "angle", _ANGLE),
            stand_off_m=q(f["stand_off"], "trajectory.stand_off", "length", _PATH_STAND_OFF),
            speed_m_s=q(f["speed"], "trajectory.speed", "speed", _PATH_SPEED),
        )
        if arc.from_rad == arc.to_rad:
            raise reader.fail(
                f["to"],
                "trajectory.to",
                f"{reader.text(f['to'])} is not valid; expected an angle other than trajectory.from",
            )
        _check_stand_off(reader, f["stand_off"], arc.stand_off_m, wall)
        return arc
    keys = {"kind", "station_from", "station_to", "from", "to", "spacing", "stand_off", "speed"}
    f = reader.mapping(node, "trajectory", keys, set())
    raster = RasterPath(
        station_from_m=q(f["station_from"], "trajectory.station_from", "length", _POSITION),
        station_to_m=q(f["station_to"], "trajectory.station_to", "length", _POSITION),
        theta_from_rad=q(f["from"], "trajectory.from", "angle", _ANGLE),
        theta_to_rad=q(f["to"], "trajectory.to", "angle", _ANGLE),
        spacing_m=q(f["spacing"], "trajectory.spacing", "length", _Limits(0.0, 5.0, low_open=True)),
        stand_off_m=q(f["stand_off"], "trajectory.stand_off", "length", _PATH_STAND_OFF),
        speed_m_s=q(f["speed"], "trajectory.speed", "speed", _PATH_SPEED),
    )
    if raster.station_from_m == raster.station_to_m:
        raise reader.fail(
            f["station_to"],
            "trajectory.station_to",
            f"{reader.text(f['station_to'])} is not valid; expected a station other than"
            " trajectory.station_from",
        )
    _check_stand_off(reader, f["stand_off"], raster.stand_off_m, wall)
    return raster


def _check_stand_off(reader: _Reader, node: yaml.Node, stand_off_m: float, wall: paths.Wall) -> None:
    if not stand_off_m < wall.radius_m:
        raise reader.fail(
            node,
            "trajectory.stand_off",
            f"{reader.text(node)} is not valid; expected less than the wall radius ({wall.radius_m:g} m)",
        )


def _path_duration_s(spec: LinePath | ArcPath | RasterPath, wall: paths.Wall) -> float:
    """About how long the path takes at its speed [s] (its length / speed)."""
    if isinstance(spec, LinePath):
        length = math.dist(spec.start[:3], spec.end[:3])
    elif isinstance(spec, ArcPath):
        length = (wall.radius_m - spec.stand_off_m) * abs(spec.to_rad - spec.from_rad)
    else:
        sweep = abs(spec.theta_to_rad - spec.theta_from_rad)
        passes = math.floor(sweep * wall.radius_m / spec.spacing_m + 1e-9) + 1
        length = passes * abs(spec.station_to_m - spec.station_from_m) + sweep * wall.radius_m
    return length / spec.speed_m_s


def _bounds(reader: _Reader, f: dict[str, yaml.Node], table: _FieldTable) -> dict[str, float]:
    """The area's stations and wall angles of an area or automatic trajectory."""
    values = {
        a: reader.field(f[table[a][0]], table, a)
        for a in ("station_from_m", "station_to_m", "from_rad", "to_rad")
    }
    stations = (values["station_from_m"], values["station_to_m"])
    reader.ordered(
        f["station_from"], f["station_to"], "trajectory.station_from", "trajectory.station_to", stations
    )
    reader.ordered(
        f["from"], f["to"], "trajectory.from", "trajectory.to", (values["from_rad"], values["to_rad"])
    )
    return values


def _table_fields(
    reader: _Reader,
    f: dict[str, yaml.Node],
    table: _FieldTable,
    values: dict[str, Any],
    within: str = "",
    prefix: str = "trajectory.",
) -> None:
    """Every field of `table` in the mapping f, read from the file section `within`
    (e.g. "scan." of the trajectory, "roughness." of the tunnel, under `prefix`)."""
    for attribute, (key, _, _) in table.items():
        short = key.removeprefix(within)
        if key.startswith(within) and "." not in short and short in f:
            values[attribute] = reader.field(f[short], table, attribute, prefix)


def _area(reader: _Reader, node: yaml.Node) -> AreaPath:
    required = {"kind", "station_from", "station_to", "from", "to", "thickness", "flow"}
    optional = {"stand_off", "spacing", "overlap", "clearance", "max_speed", "scan", "cell"}
    f = reader.mapping(node, "trajectory", required, optional)
    values: dict[str, Any] = _bounds(reader, f, _AREA_FIELDS)
    _table_fields(reader, f, {a: v for a, v in _AREA_FIELDS.items() if a not in values}, values)
    if "scan" in f:
        scan = reader.mapping(
            f["scan"], "trajectory.scan", set(), {"station_step", "angle_step", "dust_dropout", "margin"}
        )
        _table_fields(reader, scan, _AREA_FIELDS, values, "scan.")
    try:
        return AreaPath(**values)
    except ScenarioError as err:  # pragma: no cover - the checks above come first
        raise reader.fail(node, "trajectory", str(err)) from None


def _automatic(reader: _Reader, node: yaml.Node) -> AutomaticPath:
    required = {"kind", "file", "start", "station_from", "station_to", "from", "to"}
    optional = {"stand_off", "max_speed", "deadband", "timeout", "flow", "thickness", "scan", "cell"}
    f = reader.mapping(node, "trajectory", required, optional)
    start = reader.mapping(f["start"], "trajectory.start", {"station", "angle"}, set())
    values: dict[str, Any] = {
        "file": reader.file(f["file"], "trajectory.file", "a recorded stream (CSV)"),
        "start_station_m": reader.field(start["station"], _AUTOMATIC_FIELDS, "start_station_m"),
        "start_angle_rad": reader.field(start["angle"], _AUTOMATIC_FIELDS, "start_angle_rad"),
        **_bounds(reader, f, _AUTOMATIC_FIELDS),
    }
    _table_fields(reader, f, {a: v for a, v in _AUTOMATIC_FIELDS.items() if a not in values}, values)
    if "scan" in f:
        scan = reader.mapping(
            f["scan"], "trajectory.scan", set(), {"station_step", "angle_step", "dust_dropout"}
        )
        _table_fields(reader, scan, _AUTOMATIC_FIELDS, values, "scan.")
    try:
        return AutomaticPath(**values)
    except ScenarioError as err:  # pragma: no cover - the checks above come first
        raise reader.fail(node, "trajectory", str(err)) from None


def _shaped_profile(reader: _Reader, node: yaml.MappingNode) -> dict[str, Any]:
    """{kind: circular, diameter, centre_height} or {kind: horseshoe, width, wall_height}."""
    kinds = {str(k.value): v for k, v in node.value if isinstance(k, yaml.ScalarNode)}
    if "kind" not in kinds:
        raise reader.fail(node, "tunnel.profile", "missing field(s): kind (circular or horseshoe)")
    kind = reader.choice(kinds["kind"], "tunnel.profile.kind", tuple(_PROFILE_SIZE))
    (first, first_limits), (second, second_limits) = _PROFILE_SIZE[kind]
    f = reader.mapping(node, "tunnel.profile", {"kind", first, second}, set())
    size = (
        reader.quantity(f[first], f"tunnel.profile.{first}", "length", first_limits),
        reader.quantity(f[second], f"tunnel.profile.{second}", "length", second_limits),
    )
    if kind == "circular" and not abs(size[1]) < size[0] / 2.0:
        raise reader.fail(
            f[second],
            f"tunnel.profile.{second}",
            f"{reader.text(f[second])} is not valid; expected less than half the diameter in magnitude"
            f" ({size[0] / 2.0:g} m): the road (z = 0) must cut the circle",
        )
    return {"profile": kind, "profile_size_m": size}


def _profile(reader: _Reader, node: yaml.Node) -> dict[str, Any]:
    if isinstance(node, yaml.MappingNode):
        return _shaped_profile(reader, node)
    from sprayarm.tunnel.profile import T_PROFILES

    profile = reader.name(node, "tunnel.profile")
    if profile.lower().endswith(".csv"):
        return {
            "profile": Path(profile).stem,
            "profile_file": reader.file(node, "tunnel.profile", "a profile .csv file"),
        }
    names = {n.upper(): n for n in T_PROFILES} | {"T14": "T14.0"}
    if profile.strip().upper() not in names:
        raise reader.fail(
            node,
            "tunnel.profile",
            f"{reader.text(node)} is not valid; valid: {', '.join(T_PROFILES)}, a .csv file or"
            " {kind: circular, ...} or {kind: horseshoe, ...}",
        )
    return {"profile": names[profile.strip().upper()]}


def _tunnel(reader: _Reader, node: yaml.Node) -> TunnelSpec:
    f = reader.mapping(
        node, "tunnel", set(), {"profile", "stations", "roughness", "mesh_spacing", "wet_patches"}
    )
    values: dict[str, Any] = _profile(reader, f["profile"]) if "profile" in f else {}
    if "stations" in f:
        stations = reader.mapping(f["stations"], "tunnel.stations", {"from", "to"}, set())
        start = reader.field(stations["from"], _TUNNEL_FIELDS, "start_station_m", "tunnel.")
        face = reader.field(stations["to"], _TUNNEL_FIELDS, "face_station_m", "tunnel.")
        if not face - start >= 0.1:
            raise reader.fail(
                stations["to"],
                "tunnel.stations.to",
                f"{reader.text(stations['to'])} is not valid; expected at least 0.1 m beyond"
                f" tunnel.stations.from ({reader.text(stations['from'])})",
            )
        values["start_station_m"], values["face_station_m"] = start, face
    if "roughness" in f:
        rough = reader.mapping(
            f["roughness"], "tunnel.roughness", set(), {"rms", "mean", "correlation_length", "seed"}
        )
        _table_fields(reader, rough, _TUNNEL_FIELDS, values, "roughness.", "tunnel.")
        if "seed" in rough:
            values["roughness_seed"] = reader.whole(rough["seed"], "tunnel.roughness.seed", *_SEED)
    if "mesh_spacing" in f:
        values["mesh_spacing_m"] = reader.field(
            f["mesh_spacing"], _TUNNEL_FIELDS, "mesh_spacing_m", "tunnel."
        )
    if "wet_patches" in f:
        values["wet_patches"] = _wet_patches(reader, f["wet_patches"])
    try:
        return TunnelSpec(**values)
    except ScenarioError as err:  # pragma: no cover - the checks above come first
        raise reader.fail(node, "tunnel", str(err)) from None


def _wet_patches(reader: _Reader, node: yaml.Node) -> tuple[tuple[float, float, float, float], ...]:
    if not isinstance(node, yaml.SequenceNode):
        raise reader.fail(
            node,
            "tunnel.wet_patches",
            f"{reader.text(node)} is not valid; expected a list of"
            " {stations: {from, to}, angles: {from, to}}",
        )
    patches = []
    for k, item in enumerate(node.value):
        name = f"tunnel.wet_patches[{k}]"
        patch = reader.mapping(item, name, {"stations", "angles"}, set())
        stations = reader.mapping(patch["stations"], f"{name}.stations", {"from", "to"}, set())
        angles = reader.mapping(patch["angles"], f"{name}.angles", {"from", "to"}, set())
        box = (
            reader.quantity(stations["from"], f"{name}.stations.from", "length", _POSITION),
            reader.quantity(stations["to"], f"{name}.stations.to", "length", _POSITION),
            reader.quantity(angles["from"], f"{name}.angles.from", "angle", _ANGLE),
            reader.quantity(angles["to"], f"{name}.angles.to", "angle", _ANGLE),
        )
        reader.ordered(
            stations["from"], stations["to"], f"{name}.stations.from", f"{name}.stations.to", box[:2]
        )
        reader.ordered(angles["from"], angles["to"], f"{name}.angles.from", f"{name}.angles.to", box[2:])
        patches.append(box)
    return tuple(patches)


def _events(reader: _Reader, node: yaml.Node) -> tuple[Event, ...]:
    if not isinstance(node, yaml.SequenceNode):
        raise reader.fail(
            node, "events", f"{reader.text(node)} is not valid; expected a list of {{at: time, do: action}}"
        )
    events = []
    for i, item in enumerate(node.value):
        e = reader.mapping(item, f"events[{i}]", {"at", "do"}, set())
        events.append(
            Event(
                at_s=reader.quantity(e["at"], f"events[{i}].at", "time", _EVENT_TIME),
                action=reader.choice(e["do"], f"events[{i}].do", ACTIONS),
            )
        )
    return tuple(events)


def _wall(reader: _Reader, node: yaml.Node) -> paths.Wall:
    wall = reader.mapping(node, "wall", set(), {"radius", "centre_height"})
    values = {}
    for attribute, (key, _, _) in _WALL_FIELDS.items():
        short = key.removeprefix("wall.")
        if short in wall:
            values[attribute] = reader.field(wall[short], _WALL_FIELDS, attribute, "")
    return paths.Wall(**values)


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario file. Raises ScenarioError "FILE: line N: FIELD: VALUE is not
    valid; expected ..." naming the file, the line and the field of any problem."""
    try:
        path = _validate.check_path(path)
    except InputError as err:
        raise ScenarioError(f"scenario file: {err}") from None
    try:
        text = _validate.read_text(path)
    except _validate.FileReadError as problem:
        if problem.problem == "does not exist":
            raise ScenarioError(f"{path}: the scenario file does not exist") from None
        raise ScenarioError(f"{path}: {problem}") from None
    reader = _Reader(path, text)
    optional = {
        "description",
        "robot",
        "method",
        "constraint_motion",
        "control_rate",
        "plant_substeps",
        "seed",
        "start",
        "wall",
        "servo_gain",
        "settle",
        "events",
        "tunnel",
    }
    f = reader.mapping(reader.root, "", {"format", "name", "trajectory"}, optional)
    if reader.scalar(f["format"], "format") != FORMAT:
        raise reader.fail(
            f["format"], "format", f"{reader.text(f['format'])} is not valid; this version reads {FORMAT!r}"
        )
    values: dict[str, Any] = {"name": reader.name(f["name"], "name")}
    wall = _wall(reader, f["wall"]) if "wall" in f else paths.Wall()
    values["wall"] = wall
    values["trajectory"] = _trajectory(reader, f["trajectory"], wall)
    values["source"] = reader.where(f["trajectory"])
    if "description" in f:
        values["description"] = reader.name(f["description"], "description")
    if "robot" in f:
        robot = reader.name(f["robot"], "robot")
        if robot != "sc30":
            values["robot"] = reader.file(
                f["robot"],
                "robot",
                "sc30 or a robot description (a .yaml or .urdf file or a folder)",
                directory=True,
            )
    if "method" in f:
        values["method"] = reader.choice(f["method"], "method", METHODS)
    if "constraint_motion" in f:
        values["constraint_motion"] = reader.choice(
            f["constraint_motion"], "constraint_motion", ("paper", "exact")
        )
    if "plant_substeps" in f:
        values["plant_substeps"] = reader.whole(f["plant_substeps"], "plant_substeps", 1, 1000)
    if "seed" in f:
        values["seed"] = reader.whole(f["seed"], "seed", *_SEED)
    for attribute, (key, _, _) in _SCENARIO_FIELDS.items():
        if key in f:
            values[attribute] = reader.field(f[key], _SCENARIO_FIELDS, attribute, "")
    if "start" in f:
        start = reader.mapping(f["start"], "start", set(), {"q3"})
        if "q3" in start:
            values["q3_start_m"] = reader.field(start["q3"], _SCENARIO_FIELDS, "q3_start_m", "")
    if "events" in f:
        values["events"] = _events(reader, f["events"])
    if "tunnel" in f:
        values["tunnel"] = _tunnel(reader, f["tunnel"])
    try:
        return Scenario(**values)
    except ScenarioError as err:  # pragma: no cover - the checks above come first
        raise reader.fail(reader.root, "scenario", str(err)) from None


def scenario_to_mapping(scenario: Scenario) -> Mapping[str, Any]:
    """The scenario as plain values (SI), for summaries."""
    spec = scenario.trajectory
    return {
        "name": scenario.name,
        "method": scenario.method,
        "constraint_motion": scenario.constraint_motion,
        "control_rate_hz": scenario.control_rate_hz,
        "plant_substeps": scenario.plant_substeps,
        "seed": scenario.seed,
        "trajectory": {k: v for k, v in vars(spec).items()},
    }
