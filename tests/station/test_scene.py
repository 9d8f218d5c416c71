"""What the station draws: the arm's links from its URDF, the jet, the lamps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sprayarm.errors import InputError
from sprayarm.robot import load_robot
from sprayarm.station.page import lamps_html
from sprayarm.station.scene import ArmModel, jet_segment, tunnel_wall, wxyz


@pytest.fixture(scope="module")
def robot():  # type: ignore[no-untyped-def]
    return load_robot()


def test_the_tip_link_sits_where_the_kinematics_put_it(robot) -> None:  # type: ignore[no-untyped-def]
    arm = ArmModel(robot)
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = rng.uniform(robot.lower, robot.upper)
        poses = arm.link_poses(q)
        np.testing.assert_allclose(poses[arm.tip_link], robot.forward(q), atol=1e-12)
    assert set(poses) == set(arm.links)
    assert {v.link for v in arm.visuals} <= set(arm.links) and len(arm.visuals) >= 8


def quaternion_matrix(w: float, x: float, y: float, z: float) -> np.ndarray:
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_quaternions_round_trip(robot) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(5)
    for _ in range(200):
        q = rng.uniform(robot.lower, robot.upper)
        rotation = robot.forward(q)[:3, :3]
        w, x, y, z = wxyz(rotation)
        assert w * w + x * x + y * y + z * z == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(quaternion_matrix(w, x, y, z), rotation, atol=1e-12)
    for turn in (np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])):
        np.testing.assert_allclose(quaternion_matrix(*wxyz(turn)), turn, atol=1e-12)  # half turns


def test_the_jet_ends_on_the_wall(robot) -> None:  # type: ignore[no-untyped-def]
    wall = tunnel_wall()
    tip = np.eye(4)
    tip[:3, 3] = (8.0, 0.0, 5.5)  # the start pose: jet straight up under the crown
    start, hit = jet_segment(wall, tip)
    assert hit is not None
    np.testing.assert_allclose(hit[:2], start[:2], atol=1e-9)
    crown = 2.2 + 5.25  # the design crown; the rock lies within a few rms of it
    assert abs(hit[2] - crown) < 0.5
    tip[:3, 2] = (0.0, 0.0, -1.0)
    tip[:3, 3] = (8.0, 0.0, 50.0)  # far above the crown: beyond the jet's reach
    assert jet_segment(wall, tip)[1] is None


def test_a_lamp_is_lit_only_when_named() -> None:
    text = lamps_html(frozenset({"mode_cartesian", "enable"}), None)
    assert 'id="lamp-mode_cartesian" data-on="1"' in text and 'id="lamp-enable" data-on="1"' in text
    assert 'id="lamp-mode_manual" data-on="0"' in text and 'id="lamp-fault" data-on="0"' in text
    faulted = lamps_html(frozenset({"fault"}), "following error <joint 2>")
    assert 'id="lamp-fault" data-on="1"' in faulted and "FAULT: following error &lt;joint 2&gt;" in faulted


def test_the_wall_model_mesh_lies_on_the_model_and_skips_unknown_cells() -> None:
    from sprayarm.station.scene import model_mesh
    from sprayarm.tunnel.wall_model import WallGrid, WallModel

    grid = WallGrid(7.0, 7.4, 4, -0.2, 0.2, 5, centre_y_m=0.5, centre_z_m=3.0)
    radius = np.full((4, 5), 5.0) + 0.01 * np.arange(5)  # a little farther out to +y
    radius[1, 2] = np.nan  # a cell without data
    model = WallModel(grid, radius, np.ones((4, 5), dtype=np.int64), np.zeros((4, 5)))
    vertices, faces = model_mesh(model)
    assert len(vertices) == 19  # one a known cell
    distance = np.hypot(vertices[:, 1] - 0.5, vertices[:, 2] - 3.0)
    assert np.allclose(distance, radius[np.isfinite(radius)])
    # 3 x 4 squares of neighbours, 4 of them touch the unknown cell: two triangles each of the rest
    assert len(faces) == 2 * (3 * 4 - 4) and faces.max() < len(vertices)
    # every triangle faces the axis, where the arm is
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    normal = np.cross(b - a, c - a)
    inward = np.column_stack([np.zeros(len(a)), 0.5 - a[:, 1], 3.0 - a[:, 2]])
    assert (np.einsum("ij,ij->i", normal, inward) > 0).all()


def test_the_layer_is_coloured_on_the_reports_scale() -> None:
    from sprayarm.io.thickness_map import BAND_COLOR
    from sprayarm.station.scene import LAYER_SHOWN_FROM_M, layer_bins

    target = 0.1
    thickness = np.array([0.0, 0.0004, 0.01, 0.05, 0.08, 0.09, 0.1, 0.114, 0.13, 0.18, 0.25])
    bins = layer_bins(thickness, target)
    chosen = np.zeros(len(thickness), dtype=int)
    for mask, _ in bins:
        chosen += mask
    assert (chosen == (thickness >= LAYER_SHOWN_FROM_M)).all()  # each shown cell in one colour
    colour_of = {int(i): colour for mask, colour in bins for i in np.flatnonzero(mask)}
    band = tuple(int(v) for v in BAND_COLOR[4:-1].split(","))
    assert colour_of[6] == colour_of[7] == colour_of[5] == band  # within +-15 % of the target
    assert colour_of[4] != band and colour_of[8] != band
    red, blue = colour_of[2], colour_of[10]
    assert red[0] > red[2] and blue[2] > blue[0]  # thin red, thick blue


def test_the_layer_mesh_lies_in_front_of_the_rock() -> None:
    from sprayarm.station.scene import LAYER_OFFSET_M, layer_mesh

    wall = tunnel_wall()
    mesh = wall.mesh
    faces = np.array([10, 500, 2000])
    vertices, triangles = layer_mesh(mesh, faces)
    assert vertices.shape == (9, 3) and triangles.tolist() == [[0, 1, 2], [3, 4, 5], [6, 7, 8]]
    rock = mesh.vertices[mesh.faces[faces]].reshape(-1, 3)
    pole = np.r_[0.0, wall.pole]
    # each corner moved LAYER_OFFSET_M, towards the tunnel's axis
    assert np.allclose(
        np.sort(np.linalg.norm(vertices - rock[[0, 2, 1, 3, 5, 4, 6, 8, 7]], axis=1)), LAYER_OFFSET_M
    )
    radial = np.hypot(*(vertices - pole)[:, 1:].T) - np.hypot(
        *(rock[[0, 2, 1, 3, 5, 4, 6, 8, 7]] - pole)[:, 1:].T
    )
    assert (radial < 0).all()
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    normal = np.cross(b - a, c - a)
    towards_axis = np.column_stack([np.zeros(3), pole[1] - a[:, 1], pole[2] - a[:, 2]])
    assert (np.einsum("ij,ij->i", normal, towards_axis) > 0).all()


def test_the_layer_exports_as_las_and_ply_that_other_readers_open(tmp_path: Path) -> None:
    import laspy
    import trimesh

    from sprayarm.station.page import layer_file

    mesh = tunnel_wall().mesh
    faces = np.array([3, 40, 41, 900])
    thickness = np.array([0.01, 0.1, 0.12, 0.002])
    centres = mesh.vertices[mesh.faces[faces]].mean(axis=1)
    las = tmp_path / "layer.las"
    las.write_bytes(layer_file(mesh, faces, thickness, "las"))
    read = laspy.read(las)
    assert read.header.version.minor == 4 and len(read.points) == 4
    assert np.allclose(np.column_stack([read.x, read.y, read.z]), centres, atol=1e-4)
    assert np.allclose(read["thickness_mm"], 1000.0 * thickness, atol=1e-3)
    ply = tmp_path / "layer.ply"
    ply.write_bytes(layer_file(mesh, faces, thickness, "ply"))
    cloud = trimesh.load(ply)
    assert np.allclose(np.asarray(cloud.vertices), centres, atol=1e-5)
    with pytest.raises(InputError, match="format 'csv'"):
        layer_file(mesh, faces, thickness, "csv")


def test_the_drawn_wall_stays_behind_the_layer() -> None:
    """The page draws the rock meshed coarser (scene.shown_wall) than the cells the layer
    is drawn on: seen from the tunnel's axis through every cell's centre, the drawn wall
    is nowhere in front of the layer drawn LAYER_OFFSET_M before the rock."""
    from sprayarm.station.engine import MODEL_INWARD_M
    from sprayarm.station.scene import LAYER_OFFSET_M, over_the_road, shown_wall
    from sprayarm.tunnel.raycast import MeshIndex

    wall = tunnel_wall()
    shown = shown_wall(wall).mesh
    drawn_faces = over_the_road(shown.vertices, shown.faces)
    assert drawn_faces.shape[0] < 0.5 * wall.mesh.faces.shape[0]  # what it is for
    seen = over_the_road(wall.mesh.vertices, wall.mesh.faces)  # the cells over the road
    corners = wall.mesh.vertices[seen]
    normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    along = np.abs(normal[:, 0]) / np.linalg.norm(normal, axis=1)
    centres = corners[along < 0.9].mean(axis=1)  # the wall's cells, not the face's
    pole = np.asarray(wall.pole)
    axis = np.column_stack([centres[:, 0], np.broadcast_to(pole, (len(centres), 2))])
    direction = centres - axis
    radius = np.linalg.norm(direction, axis=1)
    hits = MeshIndex(shown.vertices, drawn_faces).cast(axis, direction / radius[:, None], max_distance_m=20.0)
    drawn = np.linalg.norm(hits.points - axis, axis=1)
    found = np.isfinite(drawn)
    assert found.mean() > 0.99
    in_front = radius[found] - drawn[found]  # > 0: the drawn wall nearer the axis than the rock
    assert in_front.max() < LAYER_OFFSET_M - 0.002, in_front.max()
    # the measured wall model, drawn MODEL_INWARD_M before the rock it fits, too, and behind the layer
    assert in_front.max() < MODEL_INWARD_M - 0.002 < LAYER_OFFSET_M, in_front.max()


def test_the_baked_wall_colours_are_the_rock_grey_lit_by_the_lamp() -> None:
    from sprayarm.station.scene import baked_face_colours, faceted, rock_grey, shown_wall

    wall = tunnel_wall()
    mesh = shown_wall(wall).mesh
    colours = baked_face_colours(mesh, wall)
    corners = mesh.vertices[mesh.faces]
    grey = rock_grey(corners.mean(axis=1), wall)
    assert colours.shape == (len(mesh.faces), 3)
    ratio = colours / grey  # the light: 0.25 turned away, at most 1
    assert np.allclose(ratio, ratio[:, :1]) and ratio.min() >= 0.25 - 1e-12 and ratio.max() <= 1.0
    assert ratio.max() - ratio.min() > 0.3  # lit and unlit facets differ
    vertices, faces, per_vertex = faceted(mesh.vertices, mesh.faces, colours)
    np.testing.assert_array_equal(vertices[faces], corners)
    np.testing.assert_array_equal(per_vertex[faces[:, 1]], colours)


def test_display_colours_become_linear_by_the_srgb_curve() -> None:
    from sprayarm.station.scene import linear_from_srgb

    values = np.linspace(0.0, 1.0, 101)
    linear = linear_from_srgb(values)
    assert linear[0] == 0.0 and linear[-1] == pytest.approx(1.0, abs=1e-12)
    assert np.all(np.diff(linear) > 0)
    encoded = np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * linear ** (1 / 2.4) - 0.055)
    np.testing.assert_allclose(encoded, values, atol=1e-12)  # IEC 61966-2-1 both ways
    assert linear_from_srgb(0.5) == pytest.approx(0.2140, abs=1e-4)


def test_only_the_invert_under_the_road_is_left_out() -> None:
    from sprayarm.station.scene import ROAD_TOP_M, ROAD_WIDTH_M, over_the_road, shown_wall

    mesh = shown_wall(tunnel_wall()).mesh
    kept = over_the_road(mesh.vertices, mesh.faces)
    left = np.array(sorted(set(map(tuple, mesh.faces.tolist())) - set(map(tuple, kept.tolist()))))
    assert len(kept) + len(left) == len(mesh.faces) and len(left) > 0.2 * len(mesh.faces)
    corners = mesh.vertices[left]  # every corner of a left-out triangle under the road
    assert (corners[..., 2] < ROAD_TOP_M).all() and (np.abs(corners[..., 1]) < ROAD_WIDTH_M / 2).all()
    above = mesh.vertices[mesh.faces][..., 2].max(axis=1) >= ROAD_TOP_M
    assert len(kept) >= int(above.sum())  # every triangle reaching above the road is drawn
