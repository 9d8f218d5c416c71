"""Scenarios: what to run, as a YAML file in scenarios/ or built in Python.

    format: sprayarm-scenario/1
    name: crown-arc
    method: nullspace            # nullspace (paper 3.2) | constrained (paper 3.1)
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
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

from sprayarm.errors import ScenarioError, UnitError
from sprayarm.plan import paths
from sprayarm.units import parse_quantity

FORMAT = "sprayarm-scenario/1"
Method = Literal["nullspace", "constrained"]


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
        if not self.station_from_m < self.station_to_m:
            raise ScenarioError(
                f"trajectory.station_from {self.station_from_m!r} m must be less than"
                f" trajectory.station_to {self.station_to_m!r} m"
            )
        if not self.from_rad < self.to_rad:
            raise ScenarioError(f"trajectory.from {self.from_rad!r} rad must be less than to {self.to_rad!r}")
        checks = (
            ("thickness", self.thickness_m, 1e-3, 1.0, "m"),
            ("flow", self.flow_m3s, 1e-5, 0.1, "m3/s"),
            ("stand_off", self.stand_off_m, 0.3, 5.0, "m"),
            ("max_speed", self.max_speed_m_s, 0.01, 5.0, "m/s"),
            ("scan.station_step", self.scan_station_step_m, 0.005, 2.0, "m"),
            ("scan.angle_step", self.scan_angle_step_rad, 0.01, math.pi, "rad"),
            ("scan.dust_dropout", self.dust_dropout, 0.0, 0.9, ""),
            ("cell", self.cell_m, 0.02, 1.0, "m"),
        )
        for name, value, low, high, unit in checks:
            if not (math.isfinite(value) and low <= value <= high):
                raise ScenarioError(f"trajectory.{name}: {value!r} is outside [{low:g}, {high:g}] {unit}")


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
        if not (self.station_from_m < self.station_to_m and self.from_rad < self.to_rad):
            raise ScenarioError(
                f"trajectory: the scanned area {self.station_from_m!r}..{self.station_to_m!r} m,"
                f" {self.from_rad!r}..{self.to_rad!r} rad: each 'from' must be less than its 'to'"
            )
        checks: list[tuple[str, float, float, float, str]] = [
            ("stand_off", self.stand_off_m, 0.3, 5.0, "m"),
            ("max_speed", self.max_speed_m_s, 0.01, 2.0, "m/s"),
            ("deadband", self.deadband, 0.0, 0.9, ""),
            ("timeout", self.timeout_s, 0.001, 10.0, "s"),
            ("thickness", self.thickness_m, 1e-3, 1.0, "m"),
            ("scan.station_step", self.scan_station_step_m, 0.005, 2.0, "m"),
            ("scan.angle_step", self.scan_angle_step_rad, 0.01, math.pi, "rad"),
            ("scan.dust_dropout", self.dust_dropout, 0.0, 0.9, ""),
            ("cell", self.cell_m, 0.02, 1.0, "m"),
        ]
        if self.flow_m3s is not None:
            checks.append(("flow", self.flow_m3s, 1e-5, 0.1, "m3/s"))
        for name, value, low, high, unit in checks:
            if not (math.isfinite(value) and low <= value <= high):
                raise ScenarioError(f"trajectory.{name}: {value!r} is outside [{low:g}, {high:g}] {unit}")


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
            raise ScenarioError(f"event action {self.action!r}; valid: {', '.join(ACTIONS)}")
        if not (math.isfinite(self.at_s) and self.at_s >= 0):
            raise ScenarioError(f"event time {self.at_s!r} must be finite and >= 0")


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

    def __post_init__(self) -> None:
        if self.method not in ("nullspace", "constrained"):
            raise ScenarioError(f"method: {self.method!r}; valid: 'nullspace', 'constrained'")
        if self.constraint_motion not in ("paper", "exact"):
            raise ScenarioError(f"constraint_motion: {self.constraint_motion!r}; valid: 'paper', 'exact'")
        checks = (
            ("control_rate_hz", self.control_rate_hz, 10.0, 100_000.0),
            ("plant_substeps", self.plant_substeps, 1, 1000),
            ("servo_gain", self.servo_gain, 0.0, 1000.0),
            ("settle_s", self.settle_s, 0.0, 3600.0),
        )
        for name, value, low, high in checks:
            if not (math.isfinite(value) and low <= value <= high):
                raise ScenarioError(f"{name}: {value!r} is outside [{low}, {high}]")

    def path_table(self) -> paths.PathTable:
        """The sampled path of this scenario."""
        spec = self.trajectory
        if isinstance(spec, AreaPath | AutomaticPath):
            raise ScenarioError(
                f"an {spec.kind} trajectory is planned from a scan of the wall: run it with"
                " sprayarm run (sim.area_run, sim.automatic_run)"
            )
        if isinstance(spec, StreamPath):
            from sprayarm.control import CartesianConfig, Frame
            from sprayarm.io.streams import read_stream
            from sprayarm.sim.stream import stream_path

            config = CartesianConfig(
                max_linear_speed=spec.max_linear_speed_m_s,
                max_angular_speed=spec.max_angular_speed_rad_s,
                max_tcp_speed=spec.max_tcp_speed_m_s,
                deadband=spec.deadband,
            )
            frame = Frame.NOZZLE if spec.frame == "nozzle" else Frame.VEHICLE
            table, _ = stream_path(
                read_stream(spec.file),
                np.array(spec.start),
                frame=frame,
                config=config,
                timeout_s=spec.timeout_s,
                dt=1.0 / self.control_rate_hz,
            )
            return table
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
    """Values of a composed YAML document with the line of every key."""

    def __init__(self, path: Path, text: str) -> None:
        self.path = path
        try:
            root = yaml.compose(text, Loader=yaml.SafeLoader)
        except yaml.YAMLError as err:
            raise ScenarioError(f"{path}: not valid YAML: {str(err).replace(chr(10), ' ')}") from err
        if not isinstance(root, yaml.MappingNode):
            raise ScenarioError(f"{path}: line 1: the scenario must be a mapping of keys")
        self.root = root

    def fail(self, node: yaml.Node, field_name: str, problem: str) -> ScenarioError:
        return ScenarioError(f"{self.path}: line {node.start_mark.line + 1}: {field_name}: {problem}")

    def mapping(
        self, node: yaml.Node, where: str, required: set[str], optional: set[str]
    ) -> dict[str, yaml.Node]:
        if not isinstance(node, yaml.MappingNode):
            raise self.fail(node, where, "expected a mapping of keys")
        out: dict[str, yaml.Node] = {}
        for key_node, value_node in node.value:
            key = str(key_node.value)
            name = f"{where}.{key}" if where else key
            if key not in required | optional:
                raise self.fail(
                    key_node, name, f"unknown key; valid here: {', '.join(sorted(required | optional))}"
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
            raise self.fail(node, name, "expected a single value")
        return yaml.safe_load(yaml.serialize(node))

    def quantity(self, node: yaml.Node, name: str, dimension: str) -> float:
        try:
            return parse_quantity(self.scalar(node, name), dimension)
        except UnitError as err:
            raise self.fail(node, name, str(err)) from None

    def number(self, node: yaml.Node, name: str, *, integer: bool = False) -> float:
        value = self.scalar(node, name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.fail(node, name, f"{value!r} is not a finite number")
        if integer and value != int(value):
            raise self.fail(node, name, f"{value!r} is not a whole number")
        return float(value)

    def choice(self, node: yaml.Node, name: str, valid: tuple[str, ...]) -> str:
        value = self.scalar(node, name)
        if value not in valid:
            raise self.fail(node, name, f"{value!r}; valid: {', '.join(valid)}")
        return str(value)


_POSE_KEYS = {"x": "length", "y": "length", "z": "length", "alpha": "angle", "beta": "angle"}


def _pose(reader: _Reader, node: yaml.Node, name: str) -> tuple[float, float, float, float, float]:
    fields = reader.mapping(node, name, set(_POSE_KEYS), set())
    x, y, z, alpha, beta = (reader.quantity(fields[k], f"{name}.{k}", d) for k, d in _POSE_KEYS.items())
    return (x, y, z, alpha, beta)


def _trajectory(reader: _Reader, node: yaml.Node) -> PathSpec:
    if not isinstance(node, yaml.MappingNode):
        raise reader.fail(node, "trajectory", "expected a mapping with a kind")
    kinds = {str(k.value): v for k, v in node.value}
    if "kind" not in kinds:
        raise reader.fail(node, "trajectory", "missing field(s): kind")
    kind = reader.choice(
        kinds["kind"], "trajectory.kind", ("line", "arc", "raster", "stream", "area", "automatic")
    )
    q = reader.quantity
    if kind == "area":
        return _area(reader, node)
    if kind == "automatic":
        return _automatic(reader, node)
    if kind == "stream":
        optional = {"frame", "max_linear_speed", "max_angular_speed", "max_tcp_speed", "deadband", "timeout"}
        f = reader.mapping(node, "trajectory", {"kind", "file", "start"}, optional)
        values: dict[str, Any] = {
            "file": reader.path.parent / str(reader.scalar(f["file"], "trajectory.file")),
            "start": _pose(reader, f["start"], "trajectory.start"),
        }
        if "frame" in f:
            values["frame"] = reader.choice(f["frame"], "trajectory.frame", ("vehicle", "nozzle"))
        for key, dimension in (
            ("max_linear_speed", "speed"),
            ("max_angular_speed", "angular_speed"),
            ("max_tcp_speed", "speed"),
            ("timeout", "time"),
        ):
            if key in f:
                suffix = {"speed": "_m_s", "angular_speed": "_rad_s", "time": "_s"}[dimension]
                values[key + suffix] = q(f[key], f"trajectory.{key}", dimension)
        if "deadband" in f:
            values["deadband"] = reader.number(f["deadband"], "trajectory.deadband")
        return StreamPath(**values)
    if kind == "line":
        f = reader.mapping(node, "trajectory", {"kind", "from", "to", "speed"}, set())
        return LinePath(
            start=_pose(reader, f["from"], "trajectory.from"),
            end=_pose(reader, f["to"], "trajectory.to"),
            speed_m_s=q(f["speed"], "trajectory.speed", "speed"),
        )
    if kind == "arc":
        f = reader.mapping(node, "trajectory", {"kind", "station", "from", "to", "stand_off", "speed"}, set())
        return ArcPath(
            station_m=q(f["station"], "trajectory.station", "length"),
            from_rad=q(f["from"], "trajectory.from", "angle"),
            to_rad=q(f["to"], "trajectory.to", "angle"),
            stand_off_m=q(f["stand_off"], "trajectory.stand_off", "length"),
            speed_m_s=q(f["speed"], "trajectory.speed", "speed"),
        )
    keys = {"kind", "station_from", "station_to", "from", "to", "spacing", "stand_off", "speed"}
    f = reader.mapping(node, "trajectory", keys, set())
    return RasterPath(
        station_from_m=q(f["station_from"], "trajectory.station_from", "length"),
        station_to_m=q(f["station_to"], "trajectory.station_to", "length"),
        theta_from_rad=q(f["from"], "trajectory.from", "angle"),
        theta_to_rad=q(f["to"], "trajectory.to", "angle"),
        spacing_m=q(f["spacing"], "trajectory.spacing", "length"),
        stand_off_m=q(f["stand_off"], "trajectory.stand_off", "length"),
        speed_m_s=q(f["speed"], "trajectory.speed", "speed"),
    )


def _bounds(reader: _Reader, f: dict[str, yaml.Node]) -> dict[str, float]:
    """The area's stations and wall angles of an area or automatic trajectory."""
    q = reader.quantity
    return {
        "station_from_m": q(f["station_from"], "trajectory.station_from", "length"),
        "station_to_m": q(f["station_to"], "trajectory.station_to", "length"),
        "from_rad": q(f["from"], "trajectory.from", "angle"),
        "to_rad": q(f["to"], "trajectory.to", "angle"),
    }


def _area(reader: _Reader, node: yaml.Node) -> AreaPath:
    required = {"kind", "station_from", "station_to", "from", "to", "thickness", "flow"}
    optional = {"stand_off", "spacing", "overlap", "clearance", "max_speed", "scan", "cell"}
    f = reader.mapping(node, "trajectory", required, optional)
    q = reader.quantity
    values: dict[str, Any] = {
        **_bounds(reader, f),
        "thickness_m": q(f["thickness"], "trajectory.thickness", "thickness"),
        "flow_m3s": q(f["flow"], "trajectory.flow", "flow"),
    }
    lengths = {"stand_off": "stand_off_m", "spacing": "spacing_m", "overlap": "overlap_m"}
    lengths |= {"clearance": "clearance_m", "cell": "cell_m"}
    for key, name in lengths.items():
        if key in f:
            values[name] = q(f[key], f"trajectory.{key}", "length")
    if "max_speed" in f:
        values["max_speed_m_s"] = q(f["max_speed"], "trajectory.max_speed", "speed")
    if "scan" in f:
        _scan_fields(reader, f["scan"], values, margin=True)
    try:
        return AreaPath(**values)
    except ScenarioError as err:
        raise reader.fail(node, "trajectory", str(err)) from None


def _scan_fields(reader: _Reader, node: yaml.Node, values: dict[str, Any], *, margin: bool) -> None:
    keys = {"station_step", "angle_step", "dust_dropout"} | ({"margin"} if margin else set())
    scan = reader.mapping(node, "trajectory.scan", set(), keys)
    q = reader.quantity
    if "station_step" in scan:
        values["scan_station_step_m"] = q(scan["station_step"], "trajectory.scan.station_step", "length")
    if "angle_step" in scan:
        values["scan_angle_step_rad"] = q(scan["angle_step"], "trajectory.scan.angle_step", "angle")
    if "margin" in scan:
        values["scan_margin_m"] = q(scan["margin"], "trajectory.scan.margin", "length")
    if "dust_dropout" in scan:
        values["dust_dropout"] = reader.number(scan["dust_dropout"], "trajectory.scan.dust_dropout")


def _automatic(reader: _Reader, node: yaml.Node) -> AutomaticPath:
    required = {"kind", "file", "start", "station_from", "station_to", "from", "to"}
    optional = {"stand_off", "max_speed", "deadband", "timeout", "flow", "thickness", "scan", "cell"}
    f = reader.mapping(node, "trajectory", required, optional)
    q = reader.quantity
    start = reader.mapping(f["start"], "trajectory.start", {"station", "angle"}, set())
    values: dict[str, Any] = {
        "file": reader.path.parent / str(reader.scalar(f["file"], "trajectory.file")),
        "start_station_m": q(start["station"], "trajectory.start.station", "length"),
        "start_angle_rad": q(start["angle"], "trajectory.start.angle", "angle"),
        **_bounds(reader, f),
    }
    for key, name, dimension in (
        ("stand_off", "stand_off_m", "length"),
        ("max_speed", "max_speed_m_s", "speed"),
        ("timeout", "timeout_s", "time"),
        ("flow", "flow_m3s", "flow"),
        ("thickness", "thickness_m", "thickness"),
        ("cell", "cell_m", "length"),
    ):
        if key in f:
            values[name] = q(f[key], f"trajectory.{key}", dimension)
    if "deadband" in f:
        values["deadband"] = reader.number(f["deadband"], "trajectory.deadband")
    if "scan" in f:
        _scan_fields(reader, f["scan"], values, margin=False)
    try:
        return AutomaticPath(**values)
    except ScenarioError as err:
        raise reader.fail(node, "trajectory", str(err)) from None


_SHAPES = {"circular": ("diameter", "centre_height"), "horseshoe": ("width", "wall_height")}


def _shaped_profile(reader: _Reader, node: yaml.Node) -> dict[str, Any]:
    """{kind: circular, diameter, centre_height} or {kind: horseshoe, width, wall_height}."""
    kinds = {str(k.value): v for k, v in node.value}
    if "kind" not in kinds:
        raise reader.fail(node, "tunnel.profile", "missing field(s): kind (circular or horseshoe)")
    kind = reader.choice(kinds["kind"], "tunnel.profile.kind", tuple(_SHAPES))
    first, second = _SHAPES[kind]
    f = reader.mapping(node, "tunnel.profile", {"kind", first, second}, set())
    size = (
        reader.quantity(f[first], f"tunnel.profile.{first}", "length"),
        reader.quantity(f[second], f"tunnel.profile.{second}", "length"),
    )
    return {"profile": kind, "profile_size_m": size}


def _tunnel(reader: _Reader, node: yaml.Node) -> TunnelSpec:
    f = reader.mapping(
        node, "tunnel", set(), {"profile", "stations", "roughness", "mesh_spacing", "wet_patches"}
    )
    values: dict[str, Any] = {}
    if "profile" in f and isinstance(f["profile"], yaml.MappingNode):
        values.update(_shaped_profile(reader, f["profile"]))
    elif "profile" in f:
        profile = str(reader.scalar(f["profile"], "tunnel.profile"))
        if profile.lower().endswith(".csv"):
            values["profile"], values["profile_file"] = Path(profile).stem, reader.path.parent / profile
        else:
            from sprayarm.tunnel.profile import T_PROFILES

            name = profile.strip().upper()
            names = {n.upper(): n for n in T_PROFILES} | {"T14": "T14.0"}
            if name not in names:
                raise reader.fail(
                    f["profile"],
                    "tunnel.profile",
                    f"{profile!r}; valid: {', '.join(T_PROFILES)} or a .csv file",
                )
            values["profile"] = names[name]
    if "stations" in f:
        stations = reader.mapping(f["stations"], "tunnel.stations", {"from", "to"}, set())
        values["start_station_m"] = reader.quantity(stations["from"], "tunnel.stations.from", "length")
        values["face_station_m"] = reader.quantity(stations["to"], "tunnel.stations.to", "length")
    if "roughness" in f:
        rough = reader.mapping(
            f["roughness"], "tunnel.roughness", set(), {"rms", "mean", "correlation_length", "seed"}
        )
        for key, name in (("rms", "roughness_rms_m"), ("mean", "roughness_mean_m")):
            if key in rough:
                values[name] = reader.quantity(rough[key], f"tunnel.roughness.{key}", "length")
        if "correlation_length" in rough:
            values["correlation_length_m"] = reader.quantity(
                rough["correlation_length"], "tunnel.roughness.correlation_length", "length"
            )
        if "seed" in rough:
            values["roughness_seed"] = int(
                reader.number(rough["seed"], "tunnel.roughness.seed", integer=True)
            )
    if "mesh_spacing" in f:
        values["mesh_spacing_m"] = reader.quantity(f["mesh_spacing"], "tunnel.mesh_spacing", "length")
    if "wet_patches" in f:
        node = f["wet_patches"]
        if not isinstance(node, yaml.SequenceNode):
            raise reader.fail(
                node, "tunnel.wet_patches", "expected a list of {stations: {from, to}, angles: {from, to}}"
            )
        patches = []
        for k, item in enumerate(node.value):
            name = f"tunnel.wet_patches[{k}]"
            patch = reader.mapping(item, name, {"stations", "angles"}, set())
            stations = reader.mapping(patch["stations"], f"{name}.stations", {"from", "to"}, set())
            angles = reader.mapping(patch["angles"], f"{name}.angles", {"from", "to"}, set())
            box = (
                reader.quantity(stations["from"], f"{name}.stations.from", "length"),
                reader.quantity(stations["to"], f"{name}.stations.to", "length"),
                reader.quantity(angles["from"], f"{name}.angles.from", "angle"),
                reader.quantity(angles["to"], f"{name}.angles.to", "angle"),
            )
            if not (box[0] < box[1] and box[2] < box[3]):
                raise reader.fail(item, name, f"{box!r}: each 'from' must be less than its 'to'")
            patches.append(box)
        values["wet_patches"] = tuple(patches)
    return TunnelSpec(**values)


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario file. Raises ScenarioError naming the file, line and field."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"{path}: the scenario file does not exist") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ScenarioError(f"{path}: cannot be read: {err}") from err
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
        raise reader.fail(f["format"], "format", f"this version reads {FORMAT!r}")
    values: dict[str, Any] = {"name": str(reader.scalar(f["name"], "name"))}
    values["trajectory"] = _trajectory(reader, f["trajectory"])
    if "description" in f:
        values["description"] = str(reader.scalar(f["description"], "description"))
    if "robot" in f:
        robot = str(reader.scalar(f["robot"], "robot"))
        values["robot"] = None if robot == "sc30" else (path.parent / robot)
    if "method" in f:
        values["method"] = reader.choice(f["method"], "method", ("nullspace", "constrained"))
    if "constraint_motion" in f:
        values["constraint_motion"] = reader.choice(
            f["constraint_motion"], "constraint_motion", ("paper", "exact")
        )
    if "control_rate" in f:
        values["control_rate_hz"] = reader.quantity(f["control_rate"], "control_rate", "frequency")
    if "plant_substeps" in f:
        values["plant_substeps"] = int(reader.number(f["plant_substeps"], "plant_substeps", integer=True))
    if "seed" in f:
        values["seed"] = int(reader.number(f["seed"], "seed", integer=True))
    if "servo_gain" in f:
        values["servo_gain"] = reader.number(f["servo_gain"], "servo_gain")
    if "settle" in f:
        values["settle_s"] = reader.quantity(f["settle"], "settle", "time")
    if "events" in f:
        node = f["events"]
        if not isinstance(node, yaml.SequenceNode):
            raise reader.fail(node, "events", "expected a list of {at: time, do: action}")
        events = []
        for i, item in enumerate(node.value):
            e = reader.mapping(item, f"events[{i}]", {"at", "do"}, set())
            events.append(
                Event(
                    at_s=reader.quantity(e["at"], f"events[{i}].at", "time"),
                    action=reader.choice(e["do"], f"events[{i}].do", ACTIONS),
                )
            )
        values["events"] = tuple(events)
    if "tunnel" in f:
        values["tunnel"] = _tunnel(reader, f["tunnel"])
    if "start" in f:
        start = reader.mapping(f["start"], "start", set(), {"q3"})
        if "q3" in start:
            values["q3_start_m"] = reader.quantity(start["q3"], "start.q3", "length")
    if "wall" in f:
        wall = reader.mapping(f["wall"], "wall", set(), {"radius", "centre_height"})
        values["wall"] = paths.Wall(
            radius_m=reader.quantity(wall["radius"], "wall.radius", "length") if "radius" in wall else 5.25,
            centre_height_m=(
                reader.quantity(wall["centre_height"], "wall.centre_height", "length")
                if "centre_height" in wall
                else 2.2
            ),
        )
    try:
        return Scenario(**values)
    except ScenarioError as err:
        raise ScenarioError(f"{path}: {err}") from None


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
