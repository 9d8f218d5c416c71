"""The robot description: a URDF plus one parameter file for what URDF cannot hold.

The parameter file (YAML, `format: sprayarm-description/1`) gives the oil weights W
(paper eq. 14), the static constraints of paper 3.1 (eqs. 3-5), the null-space constraints
of paper 3.2.2 (eqs. 3, 4, 15 in the form of eq. 16) with their gains, the task feedback
gain, and which joint is the nozzle circling joint 9. Every value is validated; an error
names the file, the element and the value.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from sprayarm.errors import DescriptionError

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


def check_keys(file: Path, element: str, node: Any, required: set[str], optional: set[str]) -> None:
    if not isinstance(node, Mapping):
        raise DescriptionError(file, element, f"expected a mapping, got {node!r}")
    unknown = set(node) - required - optional
    if unknown:
        raise DescriptionError(
            file,
            element,
            f"unknown key(s) {sorted(map(str, unknown))}; valid: {sorted(required | optional)}",
        )
    missing = required - set(node)
    if missing:
        raise DescriptionError(file, element, f"missing key(s) {sorted(missing)}")


def number(file: Path, element: str, value: Any, *, low: float = -math.inf, high: float = math.inf) -> float:
    """A finite number in [low, high]; also accepts a fraction string "a/b"."""
    result: float
    if isinstance(value, bool):
        raise DescriptionError(file, element, f"expected a number, got {value!r}")
    if isinstance(value, (int, float)):
        result = float(value)
    elif isinstance(value, str):
        parts = value.split("/")
        try:
            if len(parts) == 1:
                result = float(parts[0])
            elif len(parts) == 2:
                result = float(parts[0]) / float(parts[1])
            else:
                raise ValueError(value)
        except (ValueError, ZeroDivisionError):
            raise DescriptionError(file, element, f"{value!r} is not a number or a fraction a/b") from None
    else:
        raise DescriptionError(file, element, f"expected a number, got {value!r}")
    if not math.isfinite(result):
        raise DescriptionError(file, element, f"{value!r} is not finite")
    if not low <= result <= high:
        raise DescriptionError(file, element, f"{value!r} is outside [{low}, {high}]")
    return result


def read_parameter_file(path: Path) -> ParameterFile:
    """Read and check the top level of a parameter file."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DescriptionError(path, "file", "does not exist") from None
    except (OSError, UnicodeDecodeError) as err:
        raise DescriptionError(path, "file", f"cannot be read: {err}") from err
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise DescriptionError(path, "YAML", str(err).replace("\n", " ")) from err
    check_keys(
        path,
        "top level",
        doc,
        {"format", "urdf", "redundancy"},
        {"name", "base_link", "tip_link", "nozzle_circling", "hydraulics", "scanner"},
    )
    if doc["format"] != FORMAT:
        raise DescriptionError(path, "format", f"{doc['format']!r}; this version reads {FORMAT!r}")
    urdf = path.parent / str(doc["urdf"])
    circling = None
    if doc.get("nozzle_circling") is not None:
        node = doc["nozzle_circling"]
        check_keys(path, "nozzle_circling", node, {"joint"}, {"frequency_hz", "cone_half_angle_deg"})
        circling = NozzleCircling(
            joint=str(node["joint"]),
            frequency_hz=number(
                path, "nozzle_circling.frequency_hz", node.get("frequency_hz", 1.0), low=0.0, high=20.0
            ),
            cone_half_angle_deg=number(
                path,
                "nozzle_circling.cone_half_angle_deg",
                node.get("cone_half_angle_deg", 6.5),
                low=0.0,
                high=30.0,
            ),
        )
    return ParameterFile(
        path=path,
        name=str(doc.get("name", path.stem)),
        urdf=urdf,
        base_link=doc.get("base_link"),
        tip_link=doc.get("tip_link"),
        circling=circling,
        raw_redundancy=doc["redundancy"],
        raw_hydraulics=doc.get("hydraulics"),
        raw_scanner=doc.get("scanner"),
    )


def _joint_index(file: Path, element: str, name: Any, joint_names: tuple[str, ...]) -> int:
    if name not in joint_names:
        raise DescriptionError(
            file, element, f"joint {name!r} is not a kinematic joint; valid: {list(joint_names)}"
        )
    return joint_names.index(name)


def _constraint(
    file: Path, element: str, node: Any, joint_names: tuple[str, ...], *, nullspace: bool
) -> LinearConstraint:
    n = len(joint_names)
    if not nullspace and isinstance(node, Mapping) and "hold" in node:
        check_keys(file, element, node, {"hold"}, {"name"})
        hold = _joint_index(file, f"{element}.hold", node["hold"], joint_names)
        coefficients = np.zeros(n)
        coefficients[hold] = 1.0
        return LinearConstraint(
            name=str(node.get("name", f"hold {node['hold']}")),
            coefficients=coefficients,
            constant=0.0,
            hold_joint=hold,
        )
    required = {"coefficients"} | ({"drive", "gain"} if nullspace else set())
    check_keys(file, element, node, required, {"name", "constant"})
    coefficients = np.zeros(n)
    raw = node["coefficients"]
    if not isinstance(raw, Mapping) or not raw:
        raise DescriptionError(file, f"{element}.coefficients", f"expected joint: number pairs, got {raw!r}")
    for joint, value in raw.items():
        index = _joint_index(file, f"{element}.coefficients", joint, joint_names)
        coefficients[index] = number(file, f"{element}.coefficients.{joint}", value)
    constant = number(file, f"{element}.constant", node.get("constant", 0.0))
    name = str(node.get("name", element))
    if not nullspace:
        return LinearConstraint(name=name, coefficients=coefficients, constant=constant)
    drive = _joint_index(file, f"{element}.drive", node["drive"], joint_names)
    if coefficients[drive] == 0.0:
        raise DescriptionError(
            file, f"{element}.drive", f"joint {node['drive']!r} does not appear in the constraint"
        )
    gain = number(file, f"{element}.gain", node["gain"], low=-1e3, high=1e3)
    return LinearConstraint(
        name=name, coefficients=coefficients, constant=constant, drive_joint=drive, gain=gain
    )


def _check_independent(file: Path, element: str, constraints: tuple[LinearConstraint, ...]) -> None:
    if constraints:
        matrix = np.array([c.coefficients for c in constraints])
        if np.linalg.matrix_rank(matrix) < len(constraints):
            raise DescriptionError(file, element, "the constraints are linearly dependent")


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
        raise DescriptionError(
            file, "redundancy.weights", f"expected joint: weight pairs, got {weights_node!r}"
        )
    missing = [j for j in joint_names if j not in weights_node]
    if missing:
        raise DescriptionError(file, "redundancy.weights", f"no weight for joint(s) {missing}")
    weights = np.empty(len(joint_names))
    for joint, value in weights_node.items():
        index = _joint_index(file, "redundancy.weights", joint, joint_names)
        weights[index] = number(file, f"redundancy.weights.{joint}", value, low=1e-9, high=1e9)
    static = tuple(
        _constraint(file, f"redundancy.static_constraints[{i}]", c, joint_names, nullspace=False)
        for i, c in enumerate(node.get("static_constraints") or [])
    )
    null = tuple(
        _constraint(file, f"redundancy.nullspace_constraints[{i}]", c, joint_names, nullspace=True)
        for i, c in enumerate(node.get("nullspace_constraints") or [])
    )
    _check_independent(file, "redundancy.static_constraints", static)
    _check_independent(file, "redundancy.nullspace_constraints", null)
    if sum(c.hold_joint >= 0 for c in static) > 1:
        raise DescriptionError(file, "redundancy.static_constraints", "at most one hold constraint")
    if len(null) > max(len(joint_names) - 5, 0):
        raise DescriptionError(
            file,
            "redundancy.nullspace_constraints",
            f"{len(null)} constraints, but the null space has only {len(joint_names) - 5} dimensions",
        )
    gain = number(
        file, "redundancy.task_feedback_gain", node.get("task_feedback_gain", 5.0), low=0.0, high=1e4
    )
    return Redundancy(
        weights=weights, static_constraints=static, nullspace_constraints=null, task_feedback_gain=gain
    )


def default_redundancy(n: int) -> Redundancy:
    """For a bare URDF: unit weights, no constraints, feedback gain 5 1/s."""
    return Redundancy(
        weights=np.ones(n), static_constraints=(), nullspace_constraints=(), task_feedback_gain=5.0
    )
