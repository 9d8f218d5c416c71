"""The robot description: a URDF plus one parameter file for what URDF cannot hold.

The parameter file (YAML, `format: sprayarm-description/1`) gives the oil weights W
(paper eq. 14), the static constraints of paper 3.1 (eqs. 3-5), the null-space constraints
of paper 3.2.2 (eqs. 3, 4, 15 in the form of eq. 16) with their gains, the task feedback
gain, and which joint is the nozzle circling joint 9. Every value is validated; an error
names the file, the element and the value.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from sprayarm import _validate
from sprayarm.errors import DescriptionError, InputError

FORMAT = "sprayarm-description/1"


@dataclass(frozen=True)
class LinearConstraint:
    """sum_j coefficients[j] * q_j + constant = 0, over the kinematic joints."""

    name: str
    coefficients: NDArray[np.float64]  # (n,)
    constant: float
    hold_joint: int = -1  # >= 0: q[hold_joint] = value given per solve (paper eq. 5)
    drive_joint: int = -1  # null space: the entry of phi_dot that carries it (eq. 16)
    gain: float = 0.0  # null space: k_i of eq. (16) [1/s], phi_dot[drive] = k_i c_i

    def __post_init__(self) -> None:
        self.coefficients.setflags(write=False)


@dataclass(frozen=True)
class NozzleCircling:
    """Joint 9: circles the jet; not part of the kinematic model."""

    joint: str
    frequency_hz: float
    cone_half_angle_deg: float


@dataclass(frozen=True)
class Redundancy:
    """Redundancy-resolution parameters, in the order of the kinematic joints."""

    weights: NDArray[np.float64]  # (n,) diagonal of W, eq. (14)
    static_constraints: tuple[LinearConstraint, ...]
    nullspace_constraints: tuple[LinearConstraint, ...]
    task_feedback_gain: float  # [1/s]

    def __post_init__(self) -> None:
        self.weights.setflags(write=False)


class SourceMapping(dict[Any, Any]):
    """A mapping read from a parameter file that knows where it was written: the file,
    the line of the mapping and the line of each of its keys (1-based)."""

    def __init__(self, file: Path, line: int) -> None:
        super().__init__()
        self.file = file
        self.line = line
        self.key_lines: dict[Any, int] = {}

    def line_of(self, key: Any) -> int:
        """The line of `key` (of the mapping when the key is not in it)."""
        return self.key_lines.get(key, self.line)

    def where(self, key: Any = None) -> str:
        """'FILE: line N' of the key (of the mapping for None), for messages."""
        return f"{self.file}: line {self.line if key is None else self.line_of(key)}"


def line_of(node: Any, key: Any = None) -> int | None:
    """The line of `key` in a mapping read from a file (of the mapping for None); None
    when the mapping was not read from a file."""
    if not isinstance(node, SourceMapping):
        return None
    return node.line if key is None else node.line_of(key)


def error(file: Path, element: str, problem: str, line: int | None = None) -> DescriptionError:
    """A DescriptionError "FILE: line N: ELEMENT: PROBLEM" (without the line when it is
    not known); its `element` is the element alone."""
    if line is None:
        return DescriptionError(file, element, problem)
    err = DescriptionError(file, f"line {line}: {element}", problem)
    err.element = element
    return err


class _ParameterLoader(_validate.BoundedLoader):
    """The bounded safe loader, building SourceMappings and refusing duplicate keys."""

    def __init__(self, stream: str, file: Path) -> None:
        super().__init__(stream)
        self.file = file

    def construct_source_mapping(self, node: yaml.MappingNode) -> Iterator[SourceMapping]:
        data = SourceMapping(self.file, node.start_mark.line + 1)
        yield data
        explicit = sum(1 for key, _ in node.value if key.tag != "tag:yaml.org,2002:merge")
        self.flatten_mapping(node)  # merge keys (<<) first, then the keys written here
        written: set[Any] = set()
        for index, (key_node, value_node) in enumerate(node.value):
            key = self.construct_object(key_node, deep=True)
            if not isinstance(key, Hashable):
                raise yaml.constructor.ConstructorError(
                    "while reading a mapping",
                    node.start_mark,
                    "found a list or mapping as key",
                    key_node.start_mark,
                )
            if index >= len(node.value) - explicit:
                if key in written:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"the key {_validate.shown(key)} is given twice", key_node.start_mark
                    )
                written.add(key)
            data[key] = self.construct_object(value_node, deep=True)
            data.key_lines[key] = key_node.start_mark.line + 1


_ParameterLoader.add_constructor("tag:yaml.org,2002:map", _ParameterLoader.construct_source_mapping)


def read_yaml(path: Path) -> Any:
    """The data of a YAML parameter file, its mappings SourceMappings. The file is read
    with the bounds of sprayarm._validate (size, nesting, aliases). Raises DescriptionError."""
    return _parse_yaml(path, _read_text(path))


def _read_text(path: Path) -> str:
    try:
        return _validate.read_text(path)
    except _validate.FileReadError as problem:
        raise error(path, "file", problem.problem, problem.line or None) from None


def _parse_yaml(path: Path, text: str) -> Any:
    try:
        return _validate.load_yaml(text, lambda stream: _ParameterLoader(stream, path))
    except _validate.FileReadError as problem:
        if problem.problem.startswith("not valid YAML: "):
            raise error(
                path, "YAML", problem.problem[len("not valid YAML: ") :], problem.line or None
            ) from None
        raise error(path, "file", problem.problem, problem.line or None) from None


@dataclass(frozen=True)
class ParameterFile:
    """The parsed parameter file, before the joints are known."""

    path: Path
    name: str
    urdf: Path
    base_link: str | None
    tip_link: str | None
    circling: NozzleCircling | None
    raw_redundancy: Mapping[str, Any]
    raw_hydraulics: Mapping[str, Any] | None  # read by sprayarm.hydraulics
    raw_scanner: Mapping[str, Any] | None  # read by sprayarm.tunnel.scanner_from_mapping


def check_keys(
    file: Path,
    element: str,
    node: Any,
    required: set[str],
    optional: set[str],
    *,
    line: int | None = None,
) -> None:
    """node is a mapping with all `required` keys and no key beyond `optional`.
    line: where node is written, when node does not know it (a SourceMapping does)."""
    if not isinstance(node, Mapping):
        raise error(file, element, f"expected a mapping, got {_validate.shown(node)}", line)
    unknown = set(node) - required - optional
    if unknown:
        first = min(unknown, key=lambda key: line_of(node, key) or 0)
        raise error(
            file,
            element,
            f"unknown key(s) {sorted(map(str, unknown))}; valid: {sorted(required | optional)}",
            line_of(node, first),
        )
    missing = required - set(node)
    if missing:
        raise error(file, element, f"missing key(s) {sorted(missing)}", line_of(node))


def number(
    file: Path,
    element: str,
    value: Any,
    *,
    low: float = -math.inf,
    high: float = math.inf,
    line: int | None = None,
) -> float:
    """A finite number in [low, high]; also accepts a fraction string "a/b".
    line: where the value is written, for the message."""
    result: float
    if isinstance(value, bool):
        raise error(file, element, f"expected a number, got {value!r}", line)
    if isinstance(value, (int, float)):
        try:
            result = float(value)
        except OverflowError:
            raise error(
                file, element, f"{_validate.shown(value)} is outside [{low}, {high}] (too large)", line
            ) from None
    elif isinstance(value, str):
        parts = value.split("/")
        try:
            if len(parts) == 1:
                result = float(parts[0])
            elif len(parts) == 2:
                result = float(parts[0]) / float(parts[1])
            else:
                raise ValueError(value)
        except (ValueError, ZeroDivisionError, OverflowError):
            raise error(
                file, element, f"{_validate.shown(value)} is not a number or a fraction a/b", line
            ) from None
    else:
        raise error(file, element, f"expected a number, got {_validate.shown(value)}", line)
    if not math.isfinite(result):
        raise error(file, element, f"{_validate.shown(value)} is not finite", line)
    if not low <= result <= high:
        raise error(file, element, f"{_validate.shown(value)} is outside [{low}, {high}]", line)
    return result


def _text(file: Path, doc: Mapping[str, Any], key: str, *, optional: bool = False) -> str | None:
    """A str (or a number written as a name) at doc[key]; None when optional and absent."""
    value = doc.get(key)
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, (str, int, float)):
        raise error(
            file, key, f"{_validate.shown(value)} is not valid; expected a name (text)", line_of(doc, key)
        )
    return str(value)


def _urdf_path(file: Path, doc: Mapping[str, Any]) -> Path:
    """The URDF named by the `urdf` field, relative to the parameter file."""
    value = doc["urdf"]
    line = line_of(doc, "urdf")
    expected = "expected the URDF's file name, relative to this file (e.g. 'sc30.urdf')"
    if not isinstance(value, str) or not value.strip():
        raise error(file, "urdf", f"{_validate.shown(value)} is not valid; {expected}", line)
    try:
        _validate.check_path(value, "urdf")
    except InputError:
        raise error(
            file,
            "urdf",
            f"{_validate.shown(value)} is not a usable file name (at most {_validate.MAX_PATH_CHARACTERS}"
            f" characters, {_validate.MAX_NAME_BYTES} bytes a name, no NUL); {expected}",
            line,
        ) from None
    urdf = file.parent / value
    try:
        directory = urdf.is_dir()
    except OSError as err:
        raise error(
            file, "urdf", f"{_validate.shown(value)} cannot be used ({err.strerror}); {expected}", line
        ) from None
    if directory or value.endswith(("/", "\\")):
        raise error(file, "urdf", f"{_validate.shown(value)} names a directory; {expected}", line)
    return urdf


#: Parameter files parsed in this process, by (path, text): a file is parsed once while its
#: text is unchanged (load_robot, load_hydraulics and the scanner all read the same file,
#: and parsing it costs more than a short run's set-up should).
_PARSED: dict[tuple[str, str], ParameterFile] = {}
_PARSED_KEPT = 8


def read_parameter_file(path: Path) -> ParameterFile:
    """Read and check the top level of a parameter file. The result is shared by every
    call that reads the same text from the same path (its raw sections are read-only)."""
    text = _read_text(path)
    key = (str(path), text)
    parsed = _PARSED.get(key)
    if parsed is None:
        parsed = _parameter_file(path, _parse_yaml(path, text))
        if len(_PARSED) >= _PARSED_KEPT:
            _PARSED.clear()
        _PARSED[key] = parsed
    return parsed


def _parameter_file(path: Path, doc: Any) -> ParameterFile:
    check_keys(
        path,
        "top level",
        doc,
        {"format", "urdf", "redundancy"},
        {"name", "base_link", "tip_link", "nozzle_circling", "hydraulics", "scanner"},
        line=1,
    )
    if doc["format"] != FORMAT:
        raise error(
            path,
            "format",
            f"{_validate.shown(doc['format'])}; this version reads {FORMAT!r}",
            line_of(doc, "format"),
        )
    urdf = _urdf_path(path, doc)
    name = _text(path, doc, "name", optional=True)
    base_link = _text(path, doc, "base_link", optional=True)
    tip_link = _text(path, doc, "tip_link", optional=True)
    circling = None
    if doc.get("nozzle_circling") is not None:
        node = doc["nozzle_circling"]
        check_keys(path, "nozzle_circling", node, {"joint"}, {"frequency_hz", "cone_half_angle_deg"})
        circling = NozzleCircling(
            joint=str(_text(path, node, "joint")),
            frequency_hz=number(
                path,
                "nozzle_circling.frequency_hz",
                node.get("frequency_hz", 1.0),
                low=0.0,
                high=20.0,
                line=line_of(node, "frequency_hz"),
            ),
            cone_half_angle_deg=number(
                path,
                "nozzle_circling.cone_half_angle_deg",
                node.get("cone_half_angle_deg", 6.5),
                low=0.0,
                high=30.0,
                line=line_of(node, "cone_half_angle_deg"),
            ),
        )
    for section in ("hydraulics", "scanner"):
        if doc.get(section) is not None and not isinstance(doc[section], Mapping):
            raise error(
                path,
                section,
                f"expected a mapping, got {_validate.shown(doc[section])}",
                line_of(doc, section),
            )
    return ParameterFile(
        path=path,
        name=path.stem if name is None else name,
        urdf=urdf,
        base_link=base_link,
        tip_link=tip_link,
        circling=circling,
        raw_redundancy=doc["redundancy"],
        raw_hydraulics=doc.get("hydraulics"),
        raw_scanner=doc.get("scanner"),
    )


def _joint_index(
    file: Path, element: str, name: Any, joint_names: tuple[str, ...], line: int | None = None
) -> int:
    if not isinstance(name, str) or name not in joint_names:
        raise error(
            file,
            element,
            f"joint {_validate.shown(name)} is not a kinematic joint; valid: {list(joint_names)}",
            line,
        )
    return joint_names.index(name)


def _constraint(
    file: Path, element: str, node: Any, joint_names: tuple[str, ...], *, nullspace: bool, line: int | None
) -> LinearConstraint:
    n = len(joint_names)
    if not nullspace and isinstance(node, Mapping) and "hold" in node:
        check_keys(file, element, node, {"hold"}, {"name"}, line=line)
        hold = _joint_index(file, f"{element}.hold", node["hold"], joint_names, line_of(node, "hold"))
        coefficients = np.zeros(n)
        coefficients[hold] = 1.0
        return LinearConstraint(
            name=str(node.get("name", f"hold {node['hold']}")),
            coefficients=coefficients,
            constant=0.0,
            hold_joint=hold,
        )
    required = {"coefficients"} | ({"drive", "gain"} if nullspace else set())
    check_keys(file, element, node, required, {"name", "constant"}, line=line)
    coefficients = np.zeros(n)
    raw = node["coefficients"]
    if not isinstance(raw, Mapping) or not raw:
        raise error(
            file,
            f"{element}.coefficients",
            f"expected joint: number pairs, got {_validate.shown(raw)}",
            line_of(node, "coefficients"),
        )
    for joint, value in raw.items():
        index = _joint_index(file, f"{element}.coefficients", joint, joint_names, line_of(raw, joint))
        coefficients[index] = number(file, f"{element}.coefficients.{joint}", value, line=line_of(raw, joint))
    constant = number(file, f"{element}.constant", node.get("constant", 0.0), line=line_of(node, "constant"))
    name = str(node.get("name", element))
    if not nullspace:
        return LinearConstraint(name=name, coefficients=coefficients, constant=constant)
    drive = _joint_index(file, f"{element}.drive", node["drive"], joint_names, line_of(node, "drive"))
    if coefficients[drive] == 0.0:
        raise error(
            file,
            f"{element}.drive",
            f"joint {node['drive']!r} does not appear in the constraint",
            line_of(node, "drive"),
        )
    gain = number(file, f"{element}.gain", node["gain"], low=-1e3, high=1e3, line=line_of(node, "gain"))
    return LinearConstraint(
        name=name, coefficients=coefficients, constant=constant, drive_joint=drive, gain=gain
    )


def _constraints(
    file: Path, node: Mapping[str, Any], key: str, joint_names: tuple[str, ...]
) -> tuple[LinearConstraint, ...]:
    """The list `key` of the redundancy section (absent or empty: none)."""
    items = node.get(key)
    if items is None:
        return ()
    if not isinstance(items, list):
        raise error(
            file,
            f"redundancy.{key}",
            f"{_validate.shown(items)} is not valid; expected a list of constraints",
            line_of(node, key),
        )
    return tuple(
        _constraint(
            file,
            f"redundancy.{key}[{i}]",
            item,
            joint_names,
            nullspace=key == "nullspace_constraints",
            line=line_of(node, key),
        )
        for i, item in enumerate(items)
    )


def _check_independent(
    file: Path, element: str, constraints: tuple[LinearConstraint, ...], line: int | None
) -> None:
    if constraints:
        matrix = np.array([c.coefficients for c in constraints])
        if np.linalg.matrix_rank(matrix) < len(constraints):
            raise error(file, element, "the constraints are linearly dependent", line)


def parse_redundancy(file: Path, node: Any, joint_names: tuple[str, ...]) -> Redundancy:
    """The redundancy section, resolved against the kinematic joint names."""
    check_keys(
        file,
        "redundancy",
        node,
        {"weights"},
        {"static_constraints", "nullspace_constraints", "task_feedback_gain"},
    )
    weights_node = node["weights"]
    if not isinstance(weights_node, Mapping):
        raise error(
            file,
            "redundancy.weights",
            f"expected joint: weight pairs, got {_validate.shown(weights_node)}",
            line_of(node, "weights"),
        )
    missing = [j for j in joint_names if j not in weights_node]
    if missing:
        raise error(file, "redundancy.weights", f"no weight for joint(s) {missing}", line_of(weights_node))
    weights = np.empty(len(joint_names))
    for joint, value in weights_node.items():
        line = line_of(weights_node, joint)
        index = _joint_index(file, "redundancy.weights", joint, joint_names, line)
        weights[index] = number(file, f"redundancy.weights.{joint}", value, low=1e-9, high=1e9, line=line)
    static = _constraints(file, node, "static_constraints", joint_names)
    null = _constraints(file, node, "nullspace_constraints", joint_names)
    _check_independent(file, "redundancy.static_constraints", static, line_of(node, "static_constraints"))
    _check_independent(file, "redundancy.nullspace_constraints", null, line_of(node, "nullspace_constraints"))
    if sum(c.hold_joint >= 0 for c in static) > 1:
        raise error(
            file,
            "redundancy.static_constraints",
            "at most one hold constraint",
            line_of(node, "static_constraints"),
        )
    if len(null) > max(len(joint_names) - 5, 0):
        raise error(
            file,
            "redundancy.nullspace_constraints",
            f"{len(null)} constraints, but the null space has only {len(joint_names) - 5} dimensions",
            line_of(node, "nullspace_constraints"),
        )
    gain = number(
        file,
        "redundancy.task_feedback_gain",
        node.get("task_feedback_gain", 5.0),
        low=0.0,
        high=1e4,
        line=line_of(node, "task_feedback_gain"),
    )
    return Redundancy(
        weights=weights, static_constraints=static, nullspace_constraints=null, task_feedback_gain=gain
    )


def default_redundancy(n: int) -> Redundancy:
    """For a bare URDF: unit weights, no constraints, feedback gain 5 1/s."""
    return Redundancy(
        weights=np.ones(n), static_constraints=(), nullspace_constraints=(), task_feedback_gain=5.0
    )
