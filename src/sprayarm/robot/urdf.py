"""Read a serial chain of revolute, continuous and prismatic joints from a URDF file.

Only what the kinematics needs is read: joint types, origins, axes and limits along the
chain from the base link to the tip link. Fixed joints (and joints the caller excludes,
such as the nozzle circling joint) are folded into the origin of the next moving joint.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm import _validate
from sprayarm.errors import DescriptionError

REVOLUTE = 0
PRISMATIC = 1
_MOVING_TYPES = {"revolute": REVOLUTE, "continuous": REVOLUTE, "prismatic": PRISMATIC}
_ALL_TYPES = set(_MOVING_TYPES) | {"fixed"}


@dataclass(frozen=True)
class UrdfJoint:
    """One joint as written in the URDF (SI units)."""

    name: str
    type: str
    parent: str
    child: str
    origin: NDArray[np.float64]  # (4, 4) pose of the joint frame in the parent link
    axis: NDArray[np.float64]  # (3,) unit axis in the joint frame
    lower: float  # [rad] or [m]; -inf for a continuous joint
    upper: float
    velocity: float  # [rad/s] or [m/s]; inf when not given for a continuous joint


@dataclass(frozen=True)
class Chain:
    """A serial kinematic chain with fixed joints folded away.

    `origins[i]` is the pose of moving joint i's frame in the frame after joint i-1
    (the base link for i = 0); `tip` is the pose of the tip link after the last joint.
    """

    robot_name: str
    base_link: str
    tip_link: str
    joint_names: tuple[str, ...]
    joint_types: NDArray[np.int64]  # (n,) REVOLUTE or PRISMATIC
    origins: NDArray[np.float64]  # (n, 4, 4)
    axes: NDArray[np.float64]  # (n, 3)
    lower: NDArray[np.float64]  # (n,)
    upper: NDArray[np.float64]  # (n,)
    velocity_limits: NDArray[np.float64]  # (n,)
    tip: NDArray[np.float64]  # (4, 4) pose of the tip link after the last joint's motion
    excluded_joints: tuple[str, ...]  # moving joints of the URDF held at 0 (e.g. joint 9)


def rpy_matrix(roll: float, pitch: float, yaw: float) -> NDArray[np.float64]:
    """URDF fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll). Shape (3, 3)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _floats(file: Path, element: str, text: str | None, count: int, default: str) -> list[float]:
    raw = default if text is None else text
    parts = raw.split()
    if len(parts) != count:
        raise DescriptionError(file, element, f"expected {count} numbers, got {_validate.shown(raw)}")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise DescriptionError(file, element, f"not a number in {_validate.shown(raw)}") from None
    if not all(math.isfinite(v) for v in values):
        raise DescriptionError(
            file, element, f"non-finite value in {_validate.shown(raw)}; values must be finite"
        )
    return values


def _limit(file: Path, element: str, node: ET.Element | None, key: str) -> float | None:
    if node is None or node.get(key) is None:
        return None
    return _floats(file, f"{element} <limit {key}>", node.get(key), 1, "")[0]


def _read_joint(file: Path, node: ET.Element) -> UrdfJoint:
    name = node.get("name")
    if not name:
        raise DescriptionError(file, "<joint>", "a joint without a name attribute")
    element = f"joint {_validate.shown(name)}"
    jtype = node.get("type", "")
    if jtype not in _ALL_TYPES:
        raise DescriptionError(
            file, element, f"type {_validate.shown(jtype)} is not supported; valid: {sorted(_ALL_TYPES)}"
        )
    parent, child = node.find("parent"), node.find("child")
    if parent is None or child is None or not parent.get("link") or not child.get("link"):
        raise DescriptionError(file, element, "needs <parent link=...> and <child link=...>")
    origin_node = node.find("origin")
    xyz = _floats(
        file,
        f"{element} <origin xyz>",
        None if origin_node is None else origin_node.get("xyz"),
        3,
        "0 0 0",
    )
    rpy = _floats(
        file,
        f"{element} <origin rpy>",
        None if origin_node is None else origin_node.get("rpy"),
        3,
        "0 0 0",
    )
    origin = np.eye(4)
    origin[:3, :3] = rpy_matrix(*rpy)
    origin[:3, 3] = xyz
    axis_node = node.find("axis")
    axis = np.array(
        _floats(
            file,
            f"{element} <axis xyz>",
            None if axis_node is None else axis_node.get("xyz"),
            3,
            "1 0 0",
        )
    )
    norm = float(np.linalg.norm(axis))
    if jtype != "fixed" and norm < 1e-12:
        raise DescriptionError(file, f"{element} <axis xyz>", "the axis is the zero vector")
    axis = axis / norm if norm > 0 else axis
    limit = node.find("limit")
    lower, upper = _limit(file, element, limit, "lower"), _limit(file, element, limit, "upper")
    velocity = _limit(file, element, limit, "velocity")
    if jtype in ("revolute", "prismatic"):
        if limit is None or lower is None or upper is None or velocity is None:
            raise DescriptionError(file, element, f"a {jtype} joint needs <limit lower= upper= velocity=>")
        if not lower < upper:
            raise DescriptionError(
                file, f"{element} <limit>", f"lower {lower} must be less than upper {upper}"
            )
    if jtype == "continuous":
        lower, upper = -math.inf, math.inf
    if velocity is not None and velocity <= 0:
        raise DescriptionError(file, f"{element} <limit velocity>", f"{velocity} must be positive")
    return UrdfJoint(
        name=name,
        type=jtype,
        parent=str(parent.get("link")),
        child=str(child.get("link")),
        origin=origin,
        axis=axis,
        lower=-math.inf if lower is None else lower,
        upper=math.inf if upper is None else upper,
        velocity=math.inf if velocity is None else velocity,
    )


def read_urdf_joints(file: Path) -> tuple[str, list[str], list[UrdfJoint]]:
    """Parse a URDF: (robot name, link names, joints). Raises DescriptionError.

    The file is read with the bounds of sprayarm._validate (at most 16 MiB); joint and
    link names must be unique, as the URDF specification requires."""
    try:
        data = _validate.read_bytes(file)
    except _validate.FileReadError as problem:
        raise DescriptionError(file, "file", problem.problem) from None
    try:
        root = ET.fromstring(data)
    except ET.ParseError as err:
        raise DescriptionError(file, "XML", str(err)) from err
    if root.tag != "robot":
        raise DescriptionError(file, f"<{root.tag}>", "the root element must be <robot>")
    links = [str(link.get("name")) for link in root.findall("link")]
    if any(not link.get("name") for link in root.findall("link")):
        raise DescriptionError(file, "<link>", "a link without a name attribute")
    joints = [_read_joint(file, node) for node in root.findall("joint")]
    for kind, names in (("link", links), ("joint", [j.name for j in joints])):
        seen: set[str] = set()
        for name in names:
            if name in seen:
                raise DescriptionError(
                    file,
                    f"{kind} {_validate.shown(name)}",
                    f"two {kind}s have this name; every {kind} needs its own name",
                )
            seen.add(name)
    return str(root.get("name", file.stem)), links, joints


def load_chain(
    file: str | Path,
    *,
    base_link: str | None = None,
    tip_link: str | None = None,
    exclude: tuple[str, ...] = (),
) -> Chain:
    """Load the serial chain base_link -> tip_link of a URDF.

    base_link defaults to the root link, tip_link to the single leaf link. Joints named in
    `exclude` are held at zero and folded into the chain like fixed joints.
    """
    file = Path(file)
    robot_name, links, joints = read_urdf_joints(file)
    by_child = {}
    for joint in joints:
        if joint.child in by_child:
            raise DescriptionError(
                file, f"link {_validate.shown(joint.child)}", "has two parent joints; a chain needs one"
            )
        by_child[joint.child] = joint
    for name in exclude:
        if name not in {j.name for j in joints}:
            raise DescriptionError(
                file, f"joint {_validate.shown(name)}", "named for exclusion, not in the URDF"
            )
    parents = {j.parent for j in joints}
    roots = [link for link in links if link not in by_child]
    leaves = [link for link in links if link not in parents]
    if base_link is None:
        if len(roots) != 1:
            raise DescriptionError(file, "links", f"expected one root link, found {roots}")
        base_link = roots[0]
    if tip_link is None:
        if len(leaves) != 1:
            raise DescriptionError(
                file, "links", f"not a serial chain: leaf links {leaves}; name the tip link"
            )
        tip_link = leaves[0]
    for role, link in (("base link", base_link), ("tip link", tip_link)):
        if link not in links:
            raise DescriptionError(file, role, f"link {_validate.shown(link)} is not in the URDF")
    path: list[UrdfJoint] = []
    link = tip_link
    seen = {link}
    while link != base_link:
        if link not in by_child or by_child[link].parent in seen:
            raise DescriptionError(
                file,
                f"link {_validate.shown(tip_link)}",
                f"is not below the base link {_validate.shown(base_link)}",
            )
        joint = by_child[link]
        path.append(joint)
        link = joint.parent
        seen.add(link)
    path.reverse()

    names, types, origins, axes, lower, upper, vel, excluded = [], [], [], [], [], [], [], []
    pending = np.eye(4)
    for joint in path:
        pending = pending @ joint.origin
        if joint.type == "fixed" or joint.name in exclude:
            if joint.name in exclude:
                excluded.append(joint.name)
            continue
        names.append(joint.name)
        types.append(_MOVING_TYPES[joint.type])
        origins.append(pending)
        axes.append(joint.axis)
        lower.append(joint.lower)
        upper.append(joint.upper)
        vel.append(joint.velocity)
        pending = np.eye(4)
    if not names:
        raise DescriptionError(
            file,
            "chain",
            f"no moving joint between {_validate.shown(base_link)} and {_validate.shown(tip_link)}",
        )

    def frozen(values: list[Any], dtype: type = np.float64) -> NDArray[Any]:
        array: NDArray[Any] = np.array(values, dtype=dtype)
        array.setflags(write=False)
        return array

    pending.setflags(write=False)
    return Chain(
        robot_name=robot_name,
        base_link=base_link,
        tip_link=tip_link,
        joint_names=tuple(names),
        joint_types=frozen(types, np.int64),
        origins=frozen(origins),
        axes=frozen(axes),
        lower=frozen(lower),
        upper=frozen(upper),
        velocity_limits=frozen(vel),
        tip=pending,
        excluded_joints=tuple(excluded),
    )
