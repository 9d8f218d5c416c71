"""What the station draws: the arm as its URDF's visuals, posed from the joint values; the
tunnel's rough rock wall as a triangle mesh; the road; the jet from the nozzle to the wall.

`ArmModel` reads the URDF's links, their <visual> boxes and cylinders and the joints
between them (the kinematic joints take the controller's q, the others stay at 0) and
gives the pose of every link in frame O: T_O_link = T_O_parent @ origin @ motion(q).
Its tip agrees with Robot.forward (tests/station/test_scene.py).
"""

from __future__ import annotations

import itertools
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import DescriptionError
from sprayarm.io.thickness_map import BAND_COLOR, thickness_color_scale
from sprayarm.robot import Robot
from sprayarm.robot.urdf import read_urdf_joints, rpy_matrix
from sprayarm.runtime.measuring import TUNNEL_DIAMETER_M, check_wall
from sprayarm.tunnel import RockWall, WallMesh
from sprayarm.tunnel.wall_model import WallModel

FloatArray = NDArray[np.float64]

#: The jet is drawn to the wall, at most this far [m].
JET_REACH_M = 8.0


class Visual(NamedTuple):
    """One <visual> of a link: its pose in the link (4, 4), shape "box" (size (3,) [m]) or
    "cylinder" (radius, length [m], along z), colour (r, g, b) in [0, 1]."""

    link: str
    origin: FloatArray
    shape: str
    size: tuple[float, ...]
    colour: tuple[float, float, float]


@dataclass(frozen=True)
class _Joint:
    parent: str
    child: str
    origin: FloatArray  # (4, 4)
    axis: FloatArray  # (3,)
    prismatic: bool
    index: int  # into q, -1 for a joint the controller does not move


def _origin(node: ET.Element | None) -> FloatArray:
    transform = np.eye(4)
    if node is not None:
        xyz = [float(v) for v in node.get("xyz", "0 0 0").split()]
        rpy = [float(v) for v in node.get("rpy", "0 0 0").split()]
        transform[:3, :3] = rpy_matrix(*rpy)
        transform[:3, 3] = xyz
    return transform


def _visuals(file: Path) -> list[Visual]:
    root = ET.parse(file).getroot()
    colours: dict[str, tuple[float, float, float]] = {}
    for material in root.iter("material"):
        rgba = material.find("color")
        if material.get("name") and rgba is not None:
            r, g, b, *_ = (float(v) for v in rgba.get("rgba", "0.6 0.6 0.6 1").split())
            colours[str(material.get("name"))] = (r, g, b)
    found = []
    for link in root.findall("link"):
        for node in link.findall("visual"):
            geometry = node.find("geometry")
            paint = node.find("material")
            colour = colours.get(paint.get("name", "") if paint is not None else "", (0.6, 0.6, 0.6))
            box = geometry.find("box") if geometry is not None else None
            cylinder = geometry.find("cylinder") if geometry is not None else None
            name, origin = str(link.get("name")), _origin(node.find("origin"))
            if box is not None:
                size = tuple(float(v) for v in box.get("size", "0.1 0.1 0.1").split())
                found.append(Visual(name, origin, "box", size, colour))
            elif cylinder is not None:
                size = (float(cylinder.get("radius", "0.05")), float(cylinder.get("length", "0.1")))
                found.append(Visual(name, origin, "cylinder", size, colour))
    return found


def _motion(axis: FloatArray, value: float, prismatic: bool) -> FloatArray:
    """The joint's own motion (4, 4) by value [rad] or [m] along/about the unit axis."""
    transform = np.eye(4)
    if prismatic:
        transform[:3, 3] = axis * value
        return transform
    x, y, z = axis
    c, s = math.cos(value), math.sin(value)
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    transform[:3, :3] = np.eye(3) + s * k + (1.0 - c) * (k @ k)  # Rodrigues
    return transform


class ArmModel:
    """The arm's links and visuals from the robot's URDF (module docstring)."""

    def __init__(self, robot: Robot) -> None:
        name, links, joints = read_urdf_joints(robot.urdf_path)
        index = {joint: i for i, joint in enumerate(robot.joint_names)}
        self.links: tuple[str, ...] = tuple(links)
        children = {j.child for j in joints}
        roots = [link for link in links if link not in children]
        if len(roots) != 1:
            raise DescriptionError(robot.urdf_path, "<link>", f"expected one root link, found {roots}")
        self.root = roots[0]
        by_child = {
            j.child: _Joint(
                j.parent, j.child, np.asarray(j.origin), np.asarray(j.axis), j.type == "prismatic",
                index.get(j.name, -1),
            )
            for j in joints
        }  # fmt: skip
        order: list[str] = []
        pending = [self.root]
        while pending:  # parents before children
            link = pending.pop(0)
            order.append(link)
            pending += [j.child for j in joints if j.parent == link]
        self._order = tuple(order)
        self._joints = by_child
        self.visuals: tuple[Visual, ...] = tuple(_visuals(robot.urdf_path))
        self.robot_name = name
        self.tip_link = robot.chain.tip_link

    def link_poses(self, q: Any) -> dict[str, FloatArray]:
        """Pose T_O_link (4, 4) of every link for joint values q (n,) [rad, m]."""
        values = np.asarray(q, dtype=np.float64)
        poses = {self.root: np.eye(4)}
        for link in self._order[1:]:
            joint = self._joints[link]
            value = float(values[joint.index]) if joint.index >= 0 else 0.0
            poses[link] = poses[joint.parent] @ joint.origin @ _motion(joint.axis, value, joint.prismatic)
        return poses


def tunnel_wall() -> RockWall:
    """The station's rock wall: the live controller's check tunnel (runtime.measuring),
    the wall its scanner measures."""
    return check_wall()


def model_mesh(model: WallModel, *, inward_m: float = 0.0) -> tuple[FloatArray, NDArray[np.int64]]:
    """The wall model as a triangle mesh: a vertex at the centre of every cell with data
    (station, and the cell's radius less inward_m at its angle about the axis), two
    triangles for every square of four such neighbours; (vertices (V, 3) [m] in frame O,
    faces (F, 3), their normals towards the axis)."""
    grid = model.grid
    stations, angles = grid.cell_centres()
    radius = np.asarray(model.radius_m, dtype=np.float64)
    known = np.isfinite(radius)
    index = np.full(radius.shape, -1, dtype=np.int64)
    index[known] = np.arange(int(known.sum()))
    s, a = np.meshgrid(stations, angles, indexing="ij")
    r = radius[known] - inward_m
    vertices = np.column_stack(
        [s[known], grid.centre_y_m + r * np.sin(a[known]), grid.centre_z_m + r * np.cos(a[known])]
    )
    corners = (index[:-1, :-1], index[1:, :-1], index[1:, 1:], index[:-1, 1:])
    whole = np.logical_and.reduce([c >= 0 for c in corners])
    i00, i10, i11, i01 = (c[whole] for c in corners)
    faces = np.vstack([np.column_stack([i00, i11, i10]), np.column_stack([i00, i01, i11])])
    return vertices, faces


#: A sprayed triangle is drawn from this layer on [m], this far in front of the rock [m].
LAYER_SHOWN_FROM_M = 0.5e-3
LAYER_OFFSET_M = 0.05


Bins = list[tuple[NDArray[np.bool_], tuple[int, int, int]]]


def layer_bins(thickness_m: Any, target_m: float, tolerance: float = 0.15) -> Bins:
    """The sprayed cells by colour, on the one thickness scale of the reports
    (io.thickness_map.thickness_color_scale): three shades of red below the band
    (1 - tolerance) target, the band's light colour, two shades of blue above it up to
    twice the target, the darkest blue beyond; (mask over the cells, rgb) for each
    colour with cells, cells under LAYER_SHOWN_FROM_M in none."""
    thickness = np.asarray(thickness_m, dtype=np.float64)
    scale = thickness_color_scale(target_m, tolerance=tolerance)
    stops = [(position, _rgb(colour)) for position, colour in scale.colorscale]
    low, high, top = (1.0 - tolerance) * target_m, (1.0 + tolerance) * target_m, 2.0 * target_m
    edges = (LAYER_SHOWN_FROM_M, low / 3.0, 2.0 * low / 3.0, low, high, (high + top) / 2.0, top)
    bins = []
    for first, last in zip(edges, (*edges[1:], math.inf), strict=True):
        mask = (thickness >= first) & (thickness < last)
        if mask.any():
            middle = min(0.5 * (first + last), top)
            colour = _rgb(BAND_COLOR) if first == low else _at(stops, middle / top)
            bins.append((mask, colour))
    return bins


def _rgb(text: str) -> tuple[int, int, int]:
    red, green, blue = (int(v) for v in text.removeprefix("rgb(").removesuffix(")").split(","))
    return red, green, blue


def _at(stops: list[tuple[float, tuple[int, int, int]]], position: float) -> tuple[int, int, int]:
    """The colour of a plotly colour scale at position in [0, 1] (linear between stops)."""
    for (p0, c0), (p1, c1) in itertools.pairwise(stops):
        if p0 <= position <= p1 and p1 > p0:
            w = (position - p0) / (p1 - p0)
            return tuple(round(a + w * (b - a)) for a, b in zip(c0, c1, strict=True))  # type: ignore[return-value]
    return stops[-1][1] if position > stops[-1][0] else stops[0][1]


def layer_mesh(mesh: WallMesh, faces: Any) -> tuple[FloatArray, NDArray[np.int64]]:
    """The triangles `faces` (indices into the mesh's faces) of a wall mesh wound into the
    rock, each with vertices of its own moved LAYER_OFFSET_M into the tunnel and wound to
    face it: (vertices (3 F, 3), faces (F, 3))."""
    chosen = mesh.faces[np.asarray(faces, dtype=np.int64)]
    a, b, c = (mesh.vertices[chosen[:, k]] for k in range(3))
    normal = np.cross(b - a, c - a)
    inward = -normal / np.linalg.norm(normal, axis=1, keepdims=True)
    corners = np.stack([a, c, b], axis=1) + LAYER_OFFSET_M * inward[:, None, :]
    return corners.reshape(-1, 3), np.arange(3 * len(chosen), dtype=np.int64).reshape(-1, 3)


def wall_colours(mesh: WallMesh, wall: RockWall) -> FloatArray:
    """A grey per vertex (V, 3) in [0, 1], lighter where the rock stands out (overbreak
    darker), so the roughness reads without lights."""
    return rock_grey(mesh.vertices, wall)


def rock_grey(points: Any, wall: RockWall) -> FloatArray:
    """The rock's grey (N, 3) in [0, 1] at points (N, 3) [m] of its surface: lighter
    where it stands out of the design circle, darker in overbreak."""
    relative = np.asarray(points, dtype=np.float64)[:, 1:] - wall.pole
    radius = np.hypot(relative[:, 0], relative[:, 1])
    design = TUNNEL_DIAMETER_M / 2.0
    shade = np.clip(0.55 + (design - radius) * 1.5, 0.25, 0.85)
    colours: FloatArray = np.repeat(shade[:, None], 3, axis=1) * np.array([1.0, 0.97, 0.92])
    return colours


#: The drawn wall's mesh spacing [m]: the same rock meshed coarser than the one the scanner
#: and the layer use (runtime.measuring.WALL_MESH_SPACING_M), a quarter of its triangles,
#: each of which costs a software renderer; it stays behind the layer (LAYER_OFFSET_M,
#: tested: at most 4.0 cm in front of the rock).
WALL_SHOWN_SPACING_M = 0.7


def shown_wall(wall: RockWall) -> RockWall:
    """The wall as the page draws it: the same profile, alignment, roughness and pole,
    meshed WALL_SHOWN_SPACING_M apart."""
    return RockWall(
        wall.profile, alignment=wall.alignment, roughness=wall.roughness, pole=wall.pole,
        mesh_spacing_m=max(WALL_SHOWN_SPACING_M, wall.mesh_spacing_m), close_start=wall.close_start,
        mesh_stations=wall.mesh_stations,
    )  # fmt: skip


#: The road on the flat invert of the check tunnel (z = 0): its width [m] and its top, a
#: little above the invert (z [m] in frame O); it hides the invert under it, which the
#: page does not draw.
ROAD_WIDTH_M = 9.0
ROAD_TOP_M = 0.02
#: A triangle counts as under the road this far inside its edges [m].
UNDER_ROAD_MARGIN_M = 0.1


def over_the_road(vertices: Any, faces: Any) -> NDArray[np.int64]:
    """The triangles faces (F, 3) of a wall mesh that the road does not hide: those with a
    corner above ROAD_TOP_M or beyond the road's edges less UNDER_ROAD_MARGIN_M (the
    invert under the road is a third of the check tunnel's triangles, and a software
    renderer pays for every one, seen or not). The faces kept, (K, 3)."""
    corners = np.asarray(vertices, dtype=np.float64)[np.asarray(faces, dtype=np.int64)]  # (F, 3, 3)
    under = (corners[..., 2] < ROAD_TOP_M) & (
        np.abs(corners[..., 1]) < ROAD_WIDTH_M / 2.0 - UNDER_ROAD_MARGIN_M
    )
    kept: NDArray[np.int64] = np.asarray(faces, dtype=np.int64)[~under.all(axis=1)]
    return kept


def linear_from_srgb(colours: Any) -> FloatArray:
    """Display (sRGB) colours in [0, 1] as the linear values a glTF colour holds (the
    browser encodes them back to sRGB on the screen): IEC 61966-2-1."""
    c = np.clip(np.asarray(colours, dtype=np.float64), 0.0, 1.0)
    linear: FloatArray = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return linear


#: The lamp that lights the drawn wall: on the carrier, over the arm's base [m] in frame O,
#: its light falling to half at LAMP_HALF_M.
WALL_LAMP_M = (0.0, 0.0, 4.0)
LAMP_HALF_M = 15.0


def baked_face_colours(mesh: WallMesh, wall: RockWall, lamp_m: Any = WALL_LAMP_M) -> FloatArray:
    """The colour of every triangle of a wall mesh (F, 3) in [0, 1] (display values) with
    its lighting baked in, for an unlit material (station.glb): the grey of rock_grey
    at its centre times 0.25 + 0.75 a cos i, i the angle between the triangle's normal
    (towards the tunnel) and the direction to a lamp at lamp_m (3,) [m], a = 1 / (1 +
    (d / LAMP_HALF_M)^2) its fall with the distance d; a triangle turned away keeps 0.25.
    Flat per triangle, the rock's facets read as they do lit."""
    corners = mesh.vertices[mesh.faces]  # (F, 3, 3)
    centres = corners.mean(axis=1)  # (F, 3)
    inward = -np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])  # wound into the rock
    inward /= np.maximum(np.linalg.norm(inward, axis=1, keepdims=True), 1e-12)
    to_lamp = np.asarray(lamp_m, dtype=np.float64) - centres
    distance = np.maximum(np.linalg.norm(to_lamp, axis=1), 1e-9)
    cosine = np.clip(np.einsum("ij,ij->i", inward, to_lamp) / distance, 0.0, 1.0)
    fall = 1.0 / (1.0 + (distance / LAMP_HALF_M) ** 2)
    grey = rock_grey(centres, wall)  # (F, 3)
    baked: FloatArray = grey * (0.25 + 0.75 * cosine * fall)[:, None]
    return baked


def faceted(vertices: Any, faces: Any, face_colours: Any) -> tuple[FloatArray, NDArray[np.int64], FloatArray]:
    """A mesh with a colour per triangle as one with a colour per vertex: every triangle
    its own three vertices; (vertices (3 F, 3), faces (F, 3), colours (3 F, 3))."""
    triangles = np.asarray(faces, dtype=np.int64)
    corners = np.asarray(vertices, dtype=np.float64)[triangles].reshape(-1, 3)
    colours = np.repeat(np.asarray(face_colours, dtype=np.float64), 3, axis=0)
    return corners, np.arange(len(corners), dtype=np.int64).reshape(-1, 3), colours


def jet_segment(wall: RockWall, tip_pose: FloatArray) -> tuple[FloatArray, FloatArray | None]:
    """The jet from the nozzle tip along its z axis: (start (3,), the hit on the wall (3,)
    or None when it hits nothing within JET_REACH_M)."""
    origin = tip_pose[:3, 3].copy()
    direction = tip_pose[:3, 2].copy()
    hits = wall.cast(origin[None, :], direction[None, :], max_distance_m=JET_REACH_M)
    point = hits.points[0]
    return origin, (point.copy() if np.all(np.isfinite(point)) else None)


def wxyz(rotation: FloatArray) -> tuple[float, float, float, float]:
    """The unit quaternion (w, x, y, z) of a rotation matrix (3, 3)."""
    m = rotation
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0.0:
        s = math.sqrt(trace + 1.0) * 2.0
        w, x, y, z = 0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2.0
        w, x, y, z = (m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2.0
        w, x, y, z = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2.0
        w, x, y, z = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s
    return (float(w), float(x), float(y), float(z))
