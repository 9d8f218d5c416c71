"""The host parameters of the live controller: the process parameters the paper's host PC
sets (paper 5: jet-to-wall distance, measurements per scan, the method, speeds, ...), as
one validated, immutable set with units, ranges, rights and rules for changes.

- `ParameterSpec`: one parameter: its SI unit inside, the unit shown at the edge (panel,
  files, protocol) with its factor, its range or choices, default, who may change it and
  whether it may change while the arm moves (`live`, then by at most `max_step` at once).
- `PARAMETERS`: the table, with the values of the reference robot sc30 where a default or
  a range follows the robot description (docs/parameters.md is generated from it).
- `HostParameters`: an immutable mapping name -> value (SI): `from_description(robot,
  hydraulics)`, then `with_site_file(path)` (YAML, `format: sprayarm-site/2`, ending with
  YAML's document end marker `...`: a file cut off in its transfer is refused whole), then
  `apply(ParameterChange, moving=..., role=...)` at run time. `apply` never raises for a
  bad request: it returns a `ChangeResult`, accepted with the new set, or refused with
  the old one and the reason. The caller swaps the new set in between two ticks.

A value is a number [the SI unit of its spec], a count (int), a choice (str) or a tuple
of numbers (one per kinematic joint or one per null-space constraint of the description).
"""

from __future__ import annotations

import math
import numbers
import os
import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal, NamedTuple

import yaml

from sprayarm import _validate
from sprayarm._memo import Memo, Same
from sprayarm.errors import DescriptionError, InputError, UnitError
from sprayarm.hydraulics import HydraulicParams
from sprayarm.machine import BACKENDS, BITRATE_RANGE_BPS, MachineSettings
from sprayarm.robot import Robot
from sprayarm.robot.description import read_parameter_file
from sprayarm.tunnel import scanner_from_mapping
from sprayarm.units import UNITS, parse_quantity

Value = float | int | str | tuple[float, ...]
Kind = Literal["number", "count", "choice", "vector"]
Role = Literal["operator", "engineer"]

#: the roles, each allowed what the ones before it may change
ROLES: tuple[Role, ...] = ("operator", "engineer")
SITE_FORMAT = "sprayarm-site/2"
#: The site file formats that this version no longer reads, and why.
_OLD_SITE_FORMATS = {
    "sprayarm-site/1": "it has no end marker, so a file cut off in its transfer would be taken as a"
    " smaller valid set; write format: sprayarm-site/2 and end the file with a line '...'",
}
MAX_SITE_FILE_BYTES = 1 << 20  # 1 MiB
#: the keys of a site file's `machine:` section
MACHINE_KEYS = ("backend", "can_interface", "can_channel", "can_bitrate")
_BITRATE = re.compile(r"^([0-9]+(?:\.[0-9]+)?) ?(bit/s|kbit/s|Mbit/s)$")
_BITRATE_UNITS = {"bit/s": 1.0, "kbit/s": 1e3, "Mbit/s": 1e6}
#: while the arm moves, one accepted change of a live parameter per this time [s]: with
#: max_step it bounds the rate of change (the stand-off by 0.2 m/s at most)
MIN_CHANGE_INTERVAL_S = 1.0

#: SI unit -> dimension of sprayarm.units.UNITS (or of _EXTRA_UNITS)
_DIMENSIONS = {
    "m": "length",
    "m/s": "speed",
    "rad": "angle",
    "rad/s": "angular_speed",
    "s": "time",
    "m^3/s": "flow",
    "1/s": "rate",
}
#: dimensions that sprayarm.units does not know (yet): gains [1/s]
_EXTRA_UNITS: dict[str, dict[str, float]] = {"rate": {"1/s": 1.0}}
_QUANTITY = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([A-Za-z/0-9]+)\s*$")
_STEP_TOLERANCE = 1e-9  # relative: a step of exactly max_step passes despite rounding


def _g(value: float) -> str:
    return f"{value:.10g}"


def _quantity(value: object, dimension: str) -> float:
    """The SI value of "number unit"; sprayarm.units.parse_quantity for its dimensions."""
    if dimension in UNITS:
        return parse_quantity(value, dimension)
    units = _EXTRA_UNITS[dimension]
    valid = ", ".join(units)
    if isinstance(value, bool) or not isinstance(value, (str, int, float)):
        raise UnitError(f"{value!r} is not a quantity; write a number and a unit ({valid})")
    if not isinstance(value, str):
        raise UnitError(f"{value!r} has no unit; write it with one of: {valid} (e.g. '{value} {valid}')")
    match = _QUANTITY.match(value)
    if not match:
        raise UnitError(f"{value!r} is not 'number unit'; units for a {dimension}: {valid}")
    if match.group(2) not in units:
        raise UnitError(f"unit '{match.group(2)}' is not valid for a {dimension}; valid: {valid}")
    result = float(match.group(1)) * units[match.group(2)]
    if not math.isfinite(result):
        raise UnitError(f"{value!r} is not finite")
    return result


def _real(value: object) -> float:
    """A finite real number from a number or a numeric string (a bool is no number)."""
    if isinstance(value, str):
        try:
            value = float(value)
        except ValueError:
            raise InputError(f"{value!r} is not a number") from None
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InputError(f"{value!r} is not a number")
    result = float(value)
    if not math.isfinite(result):
        raise InputError(f"{value!r} is not finite")
    return result


@dataclass(frozen=True)
class ParameterSpec:
    """One host parameter.

    name: the name inside (its SI unit in it, `stand_off_m`); key: the key of a site file
    (`stand_off`, the unit is in the value). kind: "number", "count", "choice" or "vector"
    (a tuple of numbers, `length` of them, one per `items`). unit: SI unit inside ("m",
    "m/s", "rad/s", "1/s", "m^3/s", "" for counts, choices and fractions); edge_unit: the
    unit shown at the edge, edge_factor its SI value (SI = edge value * edge_factor).
    low, high: the valid range [SI], inclusive (each entry of a vector); choices: the
    valid values of a choice. default: the value without a description (SI). role: the
    least role that may change it. live: it may change while the arm moves, by at most
    max_step [SI] per change (one change per MIN_CHANGE_INTERVAL_S). source: the element
    of the robot description that gives its default or range ("" for none).
    """

    name: str
    key: str
    kind: Kind
    unit: str
    edge_unit: str
    edge_factor: float
    low: float
    high: float
    choices: tuple[str, ...]
    default: Value
    description: str
    role: Role
    live: bool = False
    max_step: float | None = None
    items: str = ""
    length: int = 0
    source: str = ""

    def __post_init__(self) -> None:
        problems = []
        if self.role not in ROLES:
            problems.append(f"role {self.role!r}; valid: {', '.join(ROLES)}")
        if self.kind not in ("number", "count", "choice", "vector"):
            problems.append(f"kind {self.kind!r}")
        if self.unit and self.unit not in _DIMENSIONS:
            problems.append(f"unit {self.unit!r}; valid: {', '.join(_DIMENSIONS)}")
        if not (self.edge_factor > 0 and math.isfinite(self.edge_factor)):
            problems.append(f"edge_factor {self.edge_factor!r}")
        if self.kind == "choice" and not self.choices:
            problems.append("a choice without choices")
        if not self.low <= self.high:
            problems.append(f"range {self.low!r} to {self.high!r}")
        if self.live and (self.kind not in ("number", "count") or not (self.max_step or 0) > 0):
            problems.append("a live parameter needs a number and a positive max_step")
        if problems:
            raise InputError(f"parameter spec {self.name!r}: not valid: {'; '.join(problems)}")
        self.check(self.default)

    @property
    def dimension(self) -> str:
        """The dimension of the unit ("length", "speed", ...; "" for none)."""
        return _DIMENSIONS.get(self.unit, "")

    def _edge(self, value: float) -> str:
        return _g(value / self.edge_factor)

    def value_text(self, value: Value) -> str:
        """The value in the edge unit, without the unit: "1.5", "(1, 1, 1)", "nullspace"."""
        if isinstance(value, tuple):
            return "(" + ", ".join(self._edge(v) for v in value) + ")"
        if isinstance(value, str):
            return value
        if self.kind == "count":
            return str(int(value))
        return self._edge(float(value))

    def text(self, value: Value) -> str:
        """The value in the edge unit, with the unit: "1.5 m", "144 L/min"."""
        return f"{self.value_text(value)} {self.edge_unit}".rstrip()

    def range_text(self) -> str:
        """The valid range in the edge unit: "0.5 to 3 m", "one of: nullspace, constrained"."""
        if self.kind == "choice":
            return "one of: " + ", ".join(self.choices)
        span = f"{self._edge(self.low)} to {self._edge(self.high)} {self.edge_unit}".rstrip()
        if self.kind == "count":
            return f"{span} (a whole number)"
        if self.kind == "vector":
            return f"{self.length} values (one per {self.items}), each {span}"
        return span

    def step_text(self) -> str:
        """What a change may be while the arm moves: "no", or the bound per change."""
        if not self.live or self.max_step is None:
            return "no"
        step = f"{self._edge(self.max_step)} {self.edge_unit}".rstrip()
        return f"yes, at most {step} per change, one change per {_g(MIN_CHANGE_INTERVAL_S)} s"

    def _scalar(self, raw: object, *, bare_si: bool) -> float:
        if self.unit and (isinstance(raw, str) or not bare_si):
            return _quantity(raw, self.dimension)
        return _real(raw)

    def convert(self, raw: object, *, bare_si: bool) -> Value:
        """The SI value of `raw`: a quantity string ("1.5 m", "25 L/min"), a number (SI,
        accepted for a dimensional parameter only with bare_si), a whole number for a
        count, a string for a choice, a list or tuple for a vector. Raises InputError
        (a UnitError for a unit) saying what is wrong; the range is checked by `check`."""
        if self.kind == "choice":
            if not isinstance(raw, str):
                raise InputError(f"{raw!r} is not a name; {self.range_text()}")
            return raw
        if self.kind == "count":
            if isinstance(raw, str) and raw.strip().lstrip("+-").isdigit():
                return int(raw)
            if isinstance(raw, bool) or not isinstance(raw, numbers.Integral):
                raise InputError(f"{raw!r} is not a whole number")
            return int(raw)
        if self.kind == "vector":
            if isinstance(raw, str) or not isinstance(raw, (list, tuple)):
                raise InputError(f"{raw!r} is not a list of {self.length} values")
            entries = []
            for index, entry in enumerate(raw):
                try:
                    entries.append(self.convert_entry(entry, bare_si=bare_si))
                except InputError as err:
                    raise InputError(f"entry {index}: {err}") from None
            return tuple(entries)
        return self._scalar(raw, bare_si=bare_si)

    def convert_entry(self, raw: object, *, bare_si: bool) -> float:
        """One entry of a vector, as `convert` for a number."""
        return self._scalar(raw, bare_si=bare_si)

    def check(self, value: Value) -> None:
        """Raise InputError when `value` (SI, as `convert` gives it) is outside the valid
        range, naming the value and the range with its unit."""
        if self.kind == "choice":
            if value not in self.choices:
                raise InputError(f"{value!r} is not valid; {self.range_text()}")
            return
        if self.kind == "vector":
            if not isinstance(value, tuple) or len(value) != self.length:
                count = len(value) if isinstance(value, tuple) else "not a list of"
                raise InputError(f"{count} values given; valid: {self.range_text()}")
            for index, entry in enumerate(value):
                if not self.low <= entry <= self.high:
                    raise InputError(
                        f"entry {index}: {self._edge(entry)} {self.edge_unit} is outside the valid range:"
                        f" {self.range_text()}"
                    )
            return
        if isinstance(value, (str, tuple)) or not (self.low <= value <= self.high):
            raise InputError(f"{self.text(value)} is outside the valid range {self.range_text()}")


def _factor(unit: str, edge_unit: str) -> float:
    if not unit:
        return 1.0
    dimension = _DIMENSIONS[unit]
    return (UNITS.get(dimension) or _EXTRA_UNITS[dimension])[edge_unit]


def _spec(
    name: str,
    key: str,
    unit: str,
    edge_unit: str,
    span: tuple[float, float],
    default: float | tuple[float, ...],
    description: str,
    *,
    role: Role,
    kind: Kind = "number",
    max_step: float | None = None,
    items: str = "",
    source: str = "",
) -> ParameterSpec:
    """A spec written in its edge unit: span (low, high), default and max_step."""
    factor = _factor(unit, edge_unit)
    si: Value
    if isinstance(default, tuple):
        si = tuple(v * factor for v in default)
    else:
        si = int(default) if kind == "count" else default * factor
    return ParameterSpec(
        name=name,
        key=key,
        kind=kind,
        unit=unit,
        edge_unit=edge_unit,
        edge_factor=factor,
        low=span[0] * factor,
        high=span[1] * factor,
        choices=(),
        default=si,
        description=description,
        role=role,
        live=max_step is not None,
        max_step=None if max_step is None else max_step * factor,
        items=items,
        length=len(default) if isinstance(default, tuple) else 0,
        source=source,
    )


def _choice(
    name: str, choices: tuple[str, ...], default: str, description: str, *, role: Role
) -> ParameterSpec:
    return ParameterSpec(
        name=name,
        key=name,
        kind="choice",
        unit="",
        edge_unit="",
        edge_factor=1.0,
        low=0.0,
        high=0.0,
        choices=choices,
        default=default,
        description=description,
        role=role,
    )


_SC30_PUMP_LPM = 160.0  # descriptions/sc30: hydraulics.pump.max_flow_lpm
_TABLE = (
    _spec("stand_off_m", "stand_off", "m", "m", (0.5, 3.0), 1.5,
          "jet-to-wall distance of the automatic mode and the area plans",
          role="operator", max_step=0.2),
    _spec("wall_clearance_m", "wall_clearance", "m", "m", (0.2, 1.5), 0.4,
          "least distance of the nozzle to the wall model (automatic and Cartesian modes); the"
          " approach slows over the 0.4 m before it and stops at it; at most stand_off",
          role="engineer"),
    _spec("measurements_per_scan", "measurements_per_scan", "", "", (1, 1000), 361,
          "laser beams per scan of the wall", role="operator", kind="count", source="scanner.beams"),
    _spec("scan_station_step_m", "scan_station_step", "m", "mm", (5.0, 2000.0), 50.0,
          "distance along the tunnel between two scans of the measuring run", role="operator"),
    _spec("scan_angle_step_rad", "scan_angle_step", "rad", "deg", (0.5, 180.0), 35.0,
          "angle over the profile between two scans of the measuring run", role="operator"),
    _spec("scan_length_m", "scan_length", "m", "m", (0.1, 20.0), 1.0,
          "length along the tunnel of the area a measuring run scans, centred where the jet"
          " meets the wall", role="operator"),
    _spec("scan_width_rad", "scan_width", "rad", "deg", (1.0, 180.0), 40.0,
          "width over the profile of the area a measuring run scans", role="operator"),
    _spec("concrete_flow_m3s", "concrete_flow", "m^3/s", "m3/h", (1.0, 30.0), 10.0,
          "concrete the pump delivers to the nozzle while it runs (a live session's spraying)",
          role="operator"),
    _spec("layer_target_m", "layer_target", "m", "mm", (10.0, 500.0), 100.0,
          "the layer to spray: the station's thickness colours and the training scores", role="operator"),
    _choice("method", ("nullspace", "constrained", "limits"), "nullspace",
            "redundancy resolution: null space (paper 3.2), static constraints (paper 3.1) or"
            " limits (a QP per tick within the joint and pump limits, least oil)",
            role="engineer"),
    _spec("max_linear_speed_m_s", "max_linear_speed", "m/s", "m/s", (0.01, 1.0), 0.3,
          "Cartesian mode: nozzle speed at full deflection of one space-mouse axis",
          role="operator", max_step=0.1),
    _spec("max_angular_speed_rad_s", "max_angular_speed", "rad/s", "deg/s", (0.5, 60.0), 0.3 * 180 / math.pi,
          "Cartesian mode: jet turning rate at full deflection of one space-mouse axis",
          role="operator", max_step=5.0),
    _spec("max_tcp_speed_m_s", "max_tcp_speed", "m/s", "m/s", (0.01, 1.0), 0.4,
          "Cartesian mode: cap of the nozzle tip's speed", role="operator", max_step=0.1),
    _spec("automatic_max_speed_m_s", "automatic_max_speed", "m/s", "m/s", (0.01, 1.0), 0.3,
          "automatic mode: nozzle speed along the wall at full deflection", role="operator", max_step=0.1),
    _spec("manual_speed_scale", "manual_speed_scale", "", "", (0.0, 1.0), 1.0,
          "manual mode: valve opening at full lever deflection, a fraction", role="operator", max_step=0.1),
    _spec("deadband", "deadband", "", "", (0.0, 0.5), 0.05,
          "input device deadband, a fraction of full deflection", role="engineer"),
    _spec("input_timeout_s", "input_timeout", "s", "ms", (20.0, 1000.0), 100.0,
          "command watchdog: an operator sample older than this is no command", role="engineer"),
    _spec("servo_gain_per_s", "servo_gain", "1/s", "1/s", (0.0, 50.0), 8.0,
          "joint servos: position feedback gain K", role="engineer"),
    _spec("task_feedback_gain_per_s", "task_feedback_gain", "1/s", "1/s", (0.0, 50.0), 5.0,
          "null space: feedback gain of the task error", role="engineer",
          source="redundancy.task_feedback_gain"),
    _spec("nullspace_gains_per_s", "nullspace_gains", "1/s", "1/s", (0.0, 20.0), (1.0, 1.0, 1.0),
          "null space: gains k_i of the constraint motion (paper eq. 16)", role="engineer",
          kind="vector", items="null-space constraint", source="redundancy.nullspace_constraints[i].gain"),
    _spec("oil_weights", "oil_weights", "", "", (1e-3, 1e6), (37.0, 78.0, 100.0, 39.0, 25.0, 25.0, 12.0, 9.0),
          "null space: oil weights W of the weighted pseudoinverse (paper eq. 14)", role="engineer",
          kind="vector", items="kinematic joint", source="redundancy.weights"),
    _spec("pump_limit_m3s", "pump_limit", "m^3/s", "L/min", (0.1 * _SC30_PUMP_LPM, _SC30_PUMP_LPM),
          _SC30_PUMP_LPM,
          "pump flow the resolution may plan with, before the cap margin; from 10 % of the"
          " pump's max flow to all of it", role="engineer", source="hydraulics.pump.max_flow_lpm"),
    _spec("cap_margin", "cap_margin", "", "", (0.5, 1.0), 0.9,
          "share of each joint's velocity cap and of pump_limit the resolution may use", role="engineer"),
)  # fmt: skip
#: the host parameters, in panel order (the sc30's values where the description gives them)
PARAMETERS: Mapping[str, ParameterSpec] = MappingProxyType({spec.name: spec for spec in _TABLE})


# -- run-time changes --------------------------------------------------------------------


@dataclass(frozen=True)
class ParameterChange:
    """A request to change one parameter: name (as in PARAMETERS), value (an SI number,
    a quantity string "1.8 m", a choice, or a list of those for a vector), who asks
    (a person or station, for the protocol) and when, t_s [s] on the controller's clock."""

    name: str
    value: object
    who: str
    t_s: float

    def __post_init__(self) -> None:
        if not isinstance(self.name, str):
            raise InputError(f"parameter change name: {self.name!r} is not a string")
        if not isinstance(self.who, str) or not self.who.strip():
            raise InputError(f"parameter change who: {self.who!r}; expected a non-empty name")
        if (
            isinstance(self.t_s, bool)
            or not isinstance(self.t_s, numbers.Real)
            or not math.isfinite(self.t_s)
        ):
            raise InputError(f"parameter change t_s: {self.t_s!r}; expected a finite time [s]")
        if isinstance(self.value, list):
            object.__setattr__(self, "value", tuple(self.value))


@dataclass(frozen=True)
class ChangeResult:
    """What `HostParameters.apply` made of a request, and what the protocol records.

    accepted: the change is made; parameters: the new set (accepted) or the old one,
    unchanged (refused). old_value, new_value: SI (None when unknown: an unknown name,
    a value that is not valid); old_text, new_text: the values as text in the edge unit
    (new_text the request as given when it could not be read). reason: "accepted ..." or
    why it was refused, naming the parameter, the value and what is valid."""

    accepted: bool
    parameters: HostParameters
    name: str
    old_value: Value | None
    new_value: Value | None
    old_text: str
    new_text: str
    who: str
    role: str
    t_s: float
    reason: str


@dataclass(frozen=True)
class ParameterRow:
    """One row of the host panel: value and range in the edge unit."""

    name: str
    key: str  # the key of a site file
    value: str  # in the edge unit, without it
    unit: str  # the edge unit
    range: str
    description: str
    role: Role  # the least role that may change it
    live: bool
    while_moving: str  # "no", or the bound per change


def _may_change(role: str, needed: Role) -> bool:
    """role (one of ROLES) may change a parameter that needs `needed`."""
    return ROLES.index(role) >= ROLES.index(needed)  # type: ignore[arg-type]


# -- the set -----------------------------------------------------------------------------


#: The default parameters of the robots of this process (kept while their files are unchanged).
_DEFAULTS: Memo[HostParameters] = Memo()


class HostParameters(Mapping[str, Value]):
    """An immutable set of host parameters: name -> value (SI), in the order of its specs.

    HostParameters(values, specs=...) checks every value (SI numbers or quantity
    strings) against its spec and fills the others with the defaults; an invalid one
    raises InputError naming the parameter, the value and the valid range with its unit.
    specs: PARAMETERS, or the table for a robot description (`from_description`).
    """

    __slots__ = ("_changed_at", "_specs", "_values")
    _specs: Mapping[str, ParameterSpec]
    _values: Mapping[str, Value]
    _changed_at: Mapping[str, float]

    def __init__(
        self,
        values: Mapping[str, object] | None = None,
        *,
        specs: Mapping[str, ParameterSpec] | None = None,
        changed_at_s: Mapping[str, float] | None = None,
    ) -> None:
        table = dict(PARAMETERS if specs is None else specs)
        given = dict(values or {})
        unknown = sorted(set(given) - set(table))
        if unknown:
            raise InputError(f"unknown parameter(s) {unknown}; valid: {', '.join(table)}")
        checked: dict[str, Value] = {}
        for name, spec in table.items():
            if name not in given:
                checked[name] = spec.default
                continue
            try:
                value = spec.convert(given[name], bare_si=True)
            except InputError as err:
                raise InputError(f"{name}: {err}; valid: {spec.range_text()}") from None
            try:
                spec.check(value)
            except InputError as err:
                raise InputError(f"{name}: {err}") from None
            checked[name] = value
        object.__setattr__(self, "_specs", MappingProxyType(table))
        object.__setattr__(self, "_values", MappingProxyType(checked))
        object.__setattr__(self, "_changed_at", MappingProxyType(dict(changed_at_s or {})))

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError(f"HostParameters is immutable: {name} cannot be set; use apply()")

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"HostParameters is immutable: {name} cannot be deleted")

    def __getitem__(self, name: str) -> Value:
        return self._values[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def __repr__(self) -> str:
        body = ", ".join(f"{name}={self.text(name)!r}" for name in self._values)
        return f"HostParameters({body})"

    def __copy__(self) -> HostParameters:
        return self  # immutable: a copy is the same set

    def __deepcopy__(self, memo: dict[int, object]) -> HostParameters:
        return self

    def __reduce__(self) -> tuple[Any, ...]:
        return (_restore, (dict(self._values), dict(self._specs), dict(self._changed_at)))

    # -- reading -------------------------------------------------------------------------

    @property
    def specs(self) -> Mapping[str, ParameterSpec]:
        """The specs of this set (read-only): PARAMETERS, or as the description narrows them."""
        return self._specs

    @property
    def changed_at_s(self) -> Mapping[str, float]:
        """name -> time [s] of its last change accepted while the arm moved."""
        return self._changed_at

    def spec(self, name: str) -> ParameterSpec:
        """The spec of a parameter; InputError for an unknown name, listing the valid ones."""
        if name not in self._specs:
            raise InputError(f"unknown parameter {name!r}; valid: {', '.join(self._specs)}")
        return self._specs[name]

    def _typed(self, name: str, kind: Kind) -> Value:
        spec = self.spec(name)
        if spec.kind != kind:
            raise InputError(f"{name} is a {spec.kind}, not a {kind}")
        return self._values[name]

    def number(self, name: str) -> float:
        """The value of a number parameter [SI]."""
        return _as_float(self._typed(name, "number"))

    def count(self, name: str) -> int:
        """The value of a count parameter."""
        return int(_as_float(self._typed(name, "count")))

    def choice(self, name: str) -> str:
        """The value of a choice parameter."""
        return str(self._typed(name, "choice"))

    def vector(self, name: str) -> tuple[float, ...]:
        """The values of a vector parameter [SI], shape (length,)."""
        value = self._typed(name, "vector")
        return value if isinstance(value, tuple) else ()

    def text(self, name: str) -> str:
        """The value with its edge unit, "1.5 m"."""
        return self.spec(name).text(self._values[name])

    def as_rows(self) -> tuple[ParameterRow, ...]:
        """The rows of the host panel, in table order."""
        return tuple(
            ParameterRow(
                name=spec.name,
                key=spec.key,
                value=spec.value_text(self._values[spec.name]),
                unit=spec.edge_unit,
                range=spec.range_text(),
                description=spec.description,
                role=spec.role,
                live=spec.live,
                while_moving=spec.step_text(),
            )
            for spec in self._specs.values()
        )

    # -- building ------------------------------------------------------------------------

    @classmethod
    def from_description(cls, robot: Robot, hydraulics: HydraulicParams) -> HostParameters:
        """The defaults for a robot: the table's, with the description's where it has them
        (the oil weights, null-space gains and task feedback gain of `robot.redundancy`,
        the pump's max flow as pump limit and the top of its range, the beams of the
        description's `scanner:`). A description value outside the table's range raises
        DescriptionError naming the file, the element, the value and the range."""
        return _DEFAULTS.get(  # the same for every run of the robot: made once (sprayarm._memo)
            (cls, robot, Same(hydraulics), os.getcwd()), lambda: cls._from_description(robot, hydraulics)
        )

    @classmethod
    def _from_description(cls, robot: Robot, hydraulics: HydraulicParams) -> HostParameters:
        if tuple(hydraulics.joint_names) != tuple(robot.joint_names):
            raise InputError(
                f"hydraulics of joints {list(hydraulics.joint_names)} do not belong to robot"
                f" {robot.name!r} with joints {list(robot.joint_names)}"
            )
        file = robot.parameter_path if robot.parameter_path is not None else robot.urdf_path
        specs = dict(PARAMETERS)

        def take(
            name: str, element: str, value: Value, *, low: float | None = None, high: float | None = None
        ) -> None:
            spec = specs[name]
            low = spec.low if low is None else low
            high = spec.high if high is None else high
            try:  # the spec checks its new default
                specs[name] = replace(spec, low=low, high=high, length=_length(value, spec), default=value)
            except InputError as err:
                raise DescriptionError(file, element, f"{err} (host parameter {name})") from None

        redundancy = robot.redundancy
        take("oil_weights", "redundancy.weights", tuple(float(w) for w in redundancy.weights))
        gains = tuple(float(c.gain) for c in redundancy.nullspace_constraints)
        take("nullspace_gains_per_s", "redundancy.nullspace_constraints[].gain", gains)
        take(
            "task_feedback_gain_per_s", "redundancy.task_feedback_gain", float(redundancy.task_feedback_gain)
        )
        pump = float(hydraulics.pump.max_flow_m3s)
        take("pump_limit_m3s", "hydraulics.pump.max_flow_lpm", pump, low=0.1 * pump, high=pump)
        beams = _scanner_beams(robot)
        if beams is not None:
            take("measurements_per_scan", "scanner.beams", beams)
        return cls(specs=specs)

    def with_site_file(self, path: str | Path) -> HostParameters:
        """This set with the values of a site file (docs/parameters.md: YAML with
        `format: sprayarm-site/2` and `parameters:` of key: "quantity", ending with the
        document end marker `...`). Every value is checked before anything changes; a bad
        file raises InputError naming the file, the line, the key, the value and the valid
        range with its unit; a file without its end marker (cut off) is refused whole."""
        values = _read_site_file(Path(path), self._specs)
        conflict = _conflict({**self._values, **values}, self._specs)
        if conflict:
            raise InputError(f"{path}: {conflict}")
        return HostParameters({**self._values, **values}, specs=self._specs, changed_at_s=self._changed_at)

    # -- changing ------------------------------------------------------------------------

    def apply(self, change: ParameterChange, *, moving: bool, role: str) -> ChangeResult:
        """Judge a change request and return the result: accepted with the new set (the
        caller swaps it in at the next tick boundary) or refused with this set and the
        reason. moving: motion is commanded now. role: "operator" or "engineer".

        Refused: an unknown name (the valid ones listed), a role without the right, a
        value of the wrong type or unit, or outside its range (name, value, range, unit);
        while the arm moves, a parameter that is not live, a change by more than its
        max_step, or a second change within MIN_CHANGE_INTERVAL_S."""
        if not isinstance(moving, bool):
            raise InputError(f"moving: {moving!r}; expected True or False")
        name = change.name
        spec = self._specs.get(name)
        old = self._values.get(name)
        old_text = spec.text(old) if spec is not None and old is not None else ""

        def result(
            accepted: bool, reason: str, new: Value | None = None, params: HostParameters = self
        ) -> ChangeResult:
            new_text = spec.text(new) if spec is not None and new is not None else repr(change.value)
            return ChangeResult(
                accepted,
                params,
                name,
                old,
                new,
                old_text,
                new_text,
                change.who,
                role,
                float(change.t_s),
                reason,
            )

        if role not in ROLES:
            return result(False, f"role {role!r} is not valid; valid: {', '.join(ROLES)}")
        if spec is None or old is None:
            return result(False, f"unknown parameter {name!r}; valid: {', '.join(self._specs)}")
        if not _may_change(role, spec.role):
            return result(False, f"{name}: only an {spec.role} may change it, not an {role}")
        try:
            new = spec.convert(change.value, bare_si=True)
        except InputError as err:
            return result(False, f"{name}: {_problem(change.value, err)}; valid: {spec.range_text()}")
        try:
            spec.check(new)
        except InputError as err:
            return result(False, f"{name}: {err}", new)
        if new == old:
            return result(True, "accepted: unchanged", new)
        conflict = _conflict({**self._values, name: new}, self._specs)
        if conflict:
            return result(False, f"{name}: {conflict}", new)
        if moving:
            refusal = self._motion_refusal(spec, old, new, float(change.t_s))
            if refusal:
                return result(False, refusal, new)
        changed_at = {**self._changed_at, name: float(change.t_s)} if moving else self._changed_at
        updated = HostParameters({**self._values, name: new}, specs=self._specs, changed_at_s=changed_at)
        return result(True, "accepted: effective from the next tick", new, updated)

    def _motion_refusal(self, spec: ParameterSpec, old: Value, new: Value, t_s: float) -> str:
        """Why a change while the arm moves is refused ("" when it is not)."""
        if not spec.live or spec.max_step is None:
            return (
                f"{spec.name}: refused while the arm moves: it would make the commanded motion jump;"
                " stop the arm first"
            )
        step = abs(_as_float(new) - _as_float(old))
        if step > spec.max_step * (1.0 + _STEP_TOLERANCE):
            return (
                f"{spec.name}: a change by {spec.text(step)} at once is refused while the arm moves: it would"
                f" make the commanded motion jump; at most {spec.text(spec.max_step)} per change"
                f" (one change per {_g(MIN_CHANGE_INTERVAL_S)} s): change it in steps or stop the arm first"
            )
        last = self._changed_at.get(spec.name)
        if last is not None and t_s - last < MIN_CHANGE_INTERVAL_S:
            return (
                f"{spec.name}: refused: changed at t = {_g(last)} s, and while the arm moves it may change"
                f" once per {_g(MIN_CHANGE_INTERVAL_S)} s (at most {spec.text(spec.max_step)} each);"
                f" try again from t = {_g(last + MIN_CHANGE_INTERVAL_S)} s"
            )
        return ""


#: Parameters that must keep an order between them: (lower, higher) names.
_ORDERED = (("wall_clearance_m", "stand_off_m"),)


def _conflict(values: Mapping[str, Value], specs: Mapping[str, ParameterSpec]) -> str:
    """Why a set of values is not consistent between its fields ("" when it is)."""
    for lower, higher in _ORDERED:
        if lower in values and higher in values and _as_float(values[lower]) > _as_float(values[higher]):
            low, high = specs[lower], specs[higher]
            return (
                f"{low.key} {low.text(values[lower])} must not exceed {high.key}"
                f" {high.text(values[higher])} (the nozzle's least distance to the wall is at most the"
                " distance it sprays from)"
            )
    return ""


def _restore(
    values: dict[str, Value], specs: dict[str, ParameterSpec], changed_at_s: dict[str, float]
) -> HostParameters:
    """A pickled set, checked again."""
    return HostParameters(values, specs=specs, changed_at_s=changed_at_s)


def _problem(raw: object, err: InputError) -> str:
    """The message of `err`, with the offending value when it does not show it."""
    text = str(err)
    return text if repr(raw) in text or str(raw) in text else f"{raw!r}: {text}"


def _as_float(value: Value) -> float:
    if isinstance(value, (str, tuple)):
        raise InputError(f"{value!r} is not a number")
    return float(value)


def _length(value: Value, spec: ParameterSpec) -> int:
    return len(value) if isinstance(value, tuple) else spec.length


def _scanner_beams(robot: Robot) -> int | None:
    """Beams per scan of the description's `scanner:`, None without one."""
    if robot.parameter_path is None:
        return None
    node = read_parameter_file(robot.parameter_path).raw_scanner
    if node is None:
        return None
    try:
        return scanner_from_mapping(node).spec.beams
    except InputError as err:
        raise DescriptionError(robot.parameter_path, "scanner", str(err)) from None


# -- site files --------------------------------------------------------------------------


def _site_error(path: Path, node: object, problem: str) -> InputError:
    """An InputError naming the file and the line of a node or a mark."""
    mark = node.start_mark if isinstance(node, yaml.Node) else node
    line = getattr(mark, "line", None)
    where = f"line {line + 1}: " if isinstance(line, int) else ""
    return InputError(f"{path}: {where}{problem}")


def _site_text(path: Path) -> str:
    """The text of a site file of at most MAX_SITE_FILE_BYTES."""
    try:
        with path.open("rb") as stream:
            data = stream.read(MAX_SITE_FILE_BYTES + 1)
    except FileNotFoundError:
        raise InputError(f"{path}: the site file does not exist") from None
    except OSError as err:
        raise InputError(f"{path}: the site file cannot be read: {err}") from err
    if len(data) > MAX_SITE_FILE_BYTES:
        raise InputError(f"{path}: the site file is larger than {MAX_SITE_FILE_BYTES} bytes (1 MiB); refused")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise InputError(f"{path}: the site file is not UTF-8 text: {err}") from None


class _SiteDocument(NamedTuple):
    """A site file composed: its root mapping, and the mark of its end (the explicit
    document end marker `...`, or where the text stopped without one)."""

    root: yaml.MappingNode
    ended: bool  # the document ends with `...`
    end_mark: Any


def _site_root(path: Path, text: str) -> _SiteDocument:
    """The composed document, refused with an alias or anchor (no value may stand for another)."""
    ended, end_mark = False, None
    try:
        for event in yaml.parse(text, Loader=yaml.SafeLoader):
            if isinstance(event, yaml.AliasEvent) or getattr(event, "anchor", None) is not None:
                raise _site_error(
                    path, event.start_mark, "YAML anchors and aliases are not allowed in a site file"
                )
            if isinstance(event, yaml.DocumentEndEvent):
                ended, end_mark = bool(event.explicit), event.start_mark
        root = _validate.compose_yaml(text)  # the package's bounded reader
    except _validate.FileReadError as err:
        raise InputError(f"{path}: {err}") from None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        raise _site_error(path, mark, f"not valid YAML: {str(err).replace(chr(10), ' ')}") from None
    if not isinstance(root, yaml.MappingNode):
        raise _site_error(path, root, "a site file is a mapping with format and parameters")
    return _SiteDocument(root, ended, end_mark)


def _keys(
    path: Path, node: yaml.Node, where: str, valid: tuple[str, ...]
) -> dict[str, tuple[yaml.Node, yaml.Node]]:
    if not isinstance(node, yaml.MappingNode):
        raise _site_error(path, node, f"{where.rstrip('.')}: expected a mapping of keys")
    found: dict[str, tuple[yaml.Node, yaml.Node]] = {}
    for key_node, value_node in node.value:
        key = str(key_node.value)
        if key not in valid:
            raise _site_error(path, key_node, f"{where}{key}: unknown key; valid: {', '.join(valid)}")
        if key in found:
            raise _site_error(path, key_node, f"{where}{key}: given twice")
        found[key] = (key_node, value_node)
    return found


def _scalar(path: Path, node: yaml.Node, where: str) -> Any:
    if not isinstance(node, yaml.ScalarNode):
        raise _site_error(path, node, f"{where}: expected a single value")
    try:
        return _validate.load_yaml(yaml.serialize(node))
    except (yaml.YAMLError, _validate.FileReadError) as err:
        problem = str(err).replace(chr(10), " ").removeprefix("line 1: ")
        raise _site_error(path, node, f"{where}: {problem}") from None


def _site_vector(path: Path, node: yaml.Node, key: str, spec: ParameterSpec) -> tuple[float, ...]:
    if not isinstance(node, yaml.SequenceNode):
        raise _site_error(path, node, f"{key} ({spec.name}): expected a list; valid: {spec.range_text()}")
    entries = []
    for index, item in enumerate(node.value):
        where = f"{key}[{index}] ({spec.name})"
        raw = _scalar(path, item, where)
        try:
            entries.append(spec.convert_entry(raw, bare_si=False))
        except InputError as err:
            raise _site_error(
                path, item, f"{where}: {_problem(raw, err)}; valid: {spec.range_text()}"
            ) from None
    return tuple(entries)


def _site_value(path: Path, node: yaml.Node, key: str, spec: ParameterSpec) -> Value:
    """The SI value of the node of `key` (as "parameters.stand_off"); a bare number is
    refused for a dimensional parameter."""
    where = f"{key} ({spec.name})"
    value: Value
    if spec.kind == "vector":
        value = _site_vector(path, node, key, spec)
    else:
        raw = _scalar(path, node, where)
        try:
            value = spec.convert(raw, bare_si=False)
        except InputError as err:
            raise _site_error(
                path, node, f"{where}: {_problem(raw, err)}; valid: {spec.range_text()}"
            ) from None
    try:
        spec.check(value)
    except InputError as err:
        raise _site_error(path, node, f"{where}: {err}") from None
    return value


def site_machine(path: str | Path) -> MachineSettings:
    """The machine a site file names in its `machine:` section (the defaults without one:
    the `sim` backend); the whole file is checked as `with_site_file` checks it."""
    path = Path(path)
    document = _site_root(path, _site_text(path))
    _read_site_document(path, document, PARAMETERS)
    top = _keys(path, document.root, "", SITE_KEYS)
    return _site_machine(path, top["machine"][1]) if "machine" in top else MachineSettings()


def _bitrate(path: Path, node: yaml.Node) -> int:
    where = "machine.can_bitrate"
    raw = _scalar(path, node, where)
    low, high = BITRATE_RANGE_BPS
    valid = f"valid: {low // 1000} kbit/s to {high // 1_000_000} Mbit/s with its unit (e.g. '500 kbit/s')"
    match = _BITRATE.match(raw.strip()) if isinstance(raw, str) else None
    if match is None:
        raise _site_error(path, node, f"{where}: {raw!r} is not a bit rate; {valid}")
    bps = float(match.group(1)) * _BITRATE_UNITS[match.group(2)]
    if not (low <= bps <= high and bps == round(bps)):
        raise _site_error(path, node, f"{where}: {raw} is outside the valid range; {valid}")
    return int(bps)


def _site_machine(path: Path, node: yaml.Node) -> MachineSettings:
    """The `machine:` section: the backend, and the bus for `canopen` (a can_ key alone
    means `canopen`); every value checked with the line it is on."""
    found = _keys(path, node, "machine.", MACHINE_KEYS)
    texts: dict[str, str] = {}
    for key in ("backend", "can_interface", "can_channel"):
        if key in found:
            value = _scalar(path, found[key][1], f"machine.{key}")
            if isinstance(value, bool) or not isinstance(value, str | int) or not str(value).strip():
                raise _site_error(path, found[key][1], f"machine.{key}: {value!r} is not a name")
            texts[key] = str(value).strip()
    on_bus = [key for key in found if key.startswith("can_")]
    backend = texts.get("backend", "canopen" if on_bus else "sim")
    if backend not in BACKENDS:
        raise _site_error(
            path,
            found["backend"][1],
            f"machine.backend: {backend!r} is not known; valid: {', '.join(BACKENDS)}",
        )
    if backend == "sim" and on_bus:
        key = on_bus[0]
        why = f"machine.{key}: the sim backend has no bus (backend: canopen has one)"
        raise _site_error(path, found[key][0], why)
    if backend == "sim":
        return MachineSettings()
    interface = texts.get("can_interface", "virtual")
    if "can_interface" in found:
        import can  # python-can's names, checked here with the line

        if interface not in can.interfaces.VALID_INTERFACES:
            valid = ", ".join(sorted(can.interfaces.VALID_INTERFACES))
            raise _site_error(
                path, found["can_interface"][1],
                f"machine.can_interface: {interface!r} is not a python-can interface; valid: {valid}",
            )  # fmt: skip
    channel = texts.get("can_channel")
    if channel is None and interface != "virtual":
        raise _site_error(
            path, node, f"machine.can_channel: missing; the {interface!r} interface needs one (e.g. can0)"
        )
    bitrate = _bitrate(path, found["can_bitrate"][1]) if "can_bitrate" in found else None
    return MachineSettings(backend, interface, channel, bitrate)


SITE_KEYS = ("format", "name", "description", "parameters", "machine")


def _read_site_file(path: Path, specs: Mapping[str, ParameterSpec]) -> dict[str, Value]:
    """name -> SI value of every parameter a site file sets, all checked (the machine
    section too)."""
    document = _site_root(path, _site_text(path))
    values = _read_site_document(path, document, specs)
    top = _keys(path, document.root, "", SITE_KEYS)
    if "machine" in top:
        _site_machine(path, top["machine"][1])
    return values


def _read_site_document(
    path: Path, document: _SiteDocument, specs: Mapping[str, ParameterSpec]
) -> dict[str, Value]:
    """The parameters of a composed site file (its format, end marker and parameters checked)."""
    root = document.root
    top = _keys(path, root, "", SITE_KEYS)
    for required in ("format", "parameters"):
        if required not in top:
            raise _site_error(path, root, f"missing key {required!r}")
    format_node = top["format"][1]
    written = _scalar(path, format_node, "format")
    if written != SITE_FORMAT:
        why = f" ({written}: {_OLD_SITE_FORMATS[written]})" if written in _OLD_SITE_FORMATS else ""
        raise _site_error(path, format_node, f"format: this version reads {SITE_FORMAT!r}{why}")
    if not document.ended:
        raise _site_error(
            path, document.end_mark, "the file ends without its end marker '...' on a line of its own:"
            " cut off in its transfer? Nothing is taken"
        )  # fmt: skip
    by_key = {spec.key: spec for spec in specs.values()}
    values: dict[str, Value] = {}
    for key, (_, node) in _keys(path, top["parameters"][1], "parameters.", tuple(by_key)).items():
        spec = by_key[key]
        values[spec.name] = _site_value(path, node, f"parameters.{key}", spec)
    return values


# -- documentation -----------------------------------------------------------------------


def parameters_markdown(specs: Mapping[str, ParameterSpec] | None = None) -> str:
    """The table of docs/parameters.md: every parameter with its site-file key, range,
    default, who may change it and whether it may change while the arm moves."""
    lines = [
        "| name | site-file key | range | default | who | while the arm moves | description |",
        "|---|---|---|---|---|---|---|",
    ]
    for spec in (PARAMETERS if specs is None else specs).values():
        default = spec.text(spec.default)
        if spec.source:
            default += f" (sc30); the description's `{spec.source}`"
        lines.append(
            f"| `{spec.name}` | `{spec.key}` | {spec.range_text()} | {default} | {spec.role}"
            f" | {spec.step_text()} | {spec.description} |"
        )
    return "\n".join(lines) + "\n"
