"""The 3D scene of the station's pages: the tunnel's rock wall, the road, the carrier, the
arm posed from its joint values and the jet to the wall while the pump runs (scene.py
computes, this module draws on a viser server)."""

from __future__ import annotations

from typing import Any

import numpy as np
import viser

from sprayarm.robot import Robot
from sprayarm.station.glb import unlit_glb
from sprayarm.station.scene import (
    ROAD_TOP_M,
    ROAD_WIDTH_M,
    ArmModel,
    baked_face_colours,
    faceted,
    jet_segment,
    layer_bins,
    layer_mesh,
    linear_from_srgb,
    over_the_road,
    shown_wall,
    tunnel_wall,
    wxyz,
)

#: The carrier under the arm's base: (name, colour, size (3,) [m], centre (3,) [m]).
_VEHICLE = (
    ("body", (60, 60, 64), (6.0, 2.6, 1.2), (-2.6, 0.0, 0.6)),
    ("cab", (200, 160, 30), (1.6, 2.4, 1.4), (-4.6, 0.0, 1.9)),
)


#: The ambient light's intensity (viser's default lights are two directional ones).
AMBIENT_INTENSITY = 0.4

#: The measured points and the wall model fitted to them.
SCAN_POINT_COLOUR = (255, 190, 40)
WALL_MODEL_COLOUR = (70, 200, 120)


class TunnelView:
    """The scene on one viser server: the tunnel at once, the arm with `add_arm`, then
    `draw(q, spraying=...)` for each state shown (call it inside server.atomic())."""

    def __init__(self, server: viser.ViserServer) -> None:
        self.server = server
        self.arm: ArmModel | None = None
        self._link_frames: dict[str, Any] = {}
        self._layer: dict[str, Any] = {}  # the layer's meshes by colour
        scene = server.scene
        scene.set_up_direction("+z")
        # What a frame costs the browser (docs/station.md): no shadows (a second pass), no
        # environment map (viser's default one lights every pixel of the arm and the road
        # by image-based lighting, about half of a software-rendered frame), an ambient
        # light instead for the sides the two default lights leave dark.
        scene.configure_default_lights(enabled=True, cast_shadow=False)
        scene.configure_environment_map(None)
        scene.add_light_ambient("/lights/ambient", intensity=AMBIENT_INTENSITY)
        self.wall = wall = tunnel_wall()
        # The wall fills the view: unlit, its lighting baked into its colours (station.glb).
        shown = shown_wall(wall).mesh
        seen = over_the_road(shown.vertices, shown.faces)
        colours = baked_face_colours(shown._replace(faces=seen), wall)
        vertices, faces, colours = faceted(shown.vertices, seen[:, ::-1], colours)
        self._wall = scene.add_glb(
            "/tunnel/wall", unlit_glb(vertices, faces, linear_from_srgb(colours)), cast_shadow=False,
            receive_shadow=False,
        )  # fmt: skip
        start, face = wall.alignment.start_station_m, wall.alignment.face_station_m
        scene.add_box(
            "/tunnel/road", color=(48, 48, 52), dimensions=(face - start, ROAD_WIDTH_M, 0.05),
            position=((face + start) / 2, 0.0, ROAD_TOP_M - 0.025), cast_shadow=False, receive_shadow=False,
        )  # fmt: skip
        for name, colour, size, centre in _VEHICLE:
            scene.add_box(
                f"/vehicle/{name}", color=colour, dimensions=size, position=centre, cast_shadow=False,
                receive_shadow=False,
            )  # fmt: skip
        self._jet = scene.add_line_segments(
            "/jet/line", np.zeros((1, 2, 3), dtype=np.float32), colors=(120, 200, 255), thickness=0.05,
            visible=False,
        )  # fmt: skip
        self._footprint = scene.add_icosphere(
            "/jet/footprint", radius=0.25, color=(60, 150, 255), visible=False, scale=(1.0, 1.0, 0.3),
            cast_shadow=False, receive_shadow=False,
        )  # fmt: skip
        self._target = scene.add_icosphere(
            "/training/target", radius=0.04, color=(230, 40, 200), visible=False, cast_shadow=False,
            receive_shadow=False,
        )  # fmt: skip
        server.initial_camera.position = (-4.0, -4.0, 4.5)
        server.initial_camera.look_at = (8.0, 0.5, 4.5)

    def add_arm(self, robot: Robot) -> None:
        """The arm's links and their visuals (once)."""
        if self.arm is not None:
            return
        self.arm = arm = ArmModel(robot)
        scene = self.server.scene
        for name in arm.links:
            self._link_frames[name] = scene.add_frame(f"/arm/{name}", show_axes=False)
        for i, visual in enumerate(arm.visuals):
            r, g, b = (int(255 * c) for c in visual.colour)
            position, rotation = visual.origin[:3, 3], wxyz(visual.origin[:3, :3])
            path = f"/arm/{visual.link}/visual_{i}"
            if visual.shape == "box":
                width, depth, height = visual.size
                scene.add_box(
                    path, color=(r, g, b), dimensions=(width, depth, height), position=position,
                    wxyz=rotation, cast_shadow=False, receive_shadow=False,
                )  # fmt: skip
            else:
                scene.add_cylinder(
                    path, radius=visual.size[0], height=visual.size[1], color=(r, g, b), position=position,
                    wxyz=rotation, cast_shadow=False, receive_shadow=False,
                )  # fmt: skip

    def show_scan(self, points: Any, vertices: Any, faces: Any) -> None:
        """A measuring run's points (M, 3) [m] and its wall model's mesh (vertices (V, 3),
        faces (F, 3)), in place of the last run's."""
        scene = self.server.scene
        points = np.asarray(points, dtype=np.float32)
        if len(points):
            scene.add_point_cloud(
                "/scan/points", points, colors=SCAN_POINT_COLOUR, point_size=0.03, point_shape="circle"
            )  # fmt: skip
        if len(faces):
            scene.add_mesh_simple(
                "/scan/model", np.asarray(vertices, dtype=np.float32), np.asarray(faces, dtype=np.uint32),
                color=WALL_MODEL_COLOUR, opacity=0.55, side="double", flat_shading=False, cast_shadow=False,
                receive_shadow=False,
            )  # fmt: skip

    def show_layer(self, faces: Any, thickness_m: Any, target_m: float) -> None:
        """The sprayed layer: the wall's triangles `faces` (S,) with their thickness (S,)
        [m], coloured on the reports' scale for the target [m] (scene.layer_bins), just in
        front of the rock."""
        faces = np.asarray(faces, dtype=np.int64)
        bins = layer_bins(thickness_m, target_m)
        shown = set()
        for mask, colour in bins:
            vertices, triangles = layer_mesh(self.wall.mesh, faces[mask])
            name = "/layer/{:02x}{:02x}{:02x}".format(*colour)
            self._layer[name] = self.server.scene.add_mesh_simple(
                name, vertices.astype(np.float32), triangles.astype(np.uint32), color=colour, side="front",
                flat_shading=True, cast_shadow=False, receive_shadow=False,
            )  # fmt: skip
            shown.add(name)
        for name in [name for name in self._layer if name not in shown]:
            self._layer.pop(name).remove()

    def show_target(self, target_m: Any) -> None:
        """A training target (3,) [m], or None to hide it."""
        if target_m is None:
            if self._target.visible:
                self._target.visible = False
            return
        self._target.position = np.asarray(target_m, dtype=np.float64)
        self._target.visible = True

    def draw(self, q: Any, *, spraying: bool) -> None:
        """Pose the arm at joint values q (n,) [rad, m]; the jet while spraying."""
        arm = self.arm
        if arm is None:
            return
        poses = arm.link_poses(q)
        for name, handle in self._link_frames.items():
            pose = poses[name]
            handle.position = pose[:3, 3]
            handle.wxyz = wxyz(pose[:3, :3])
        start, hit = jet_segment(self.wall, poses[arm.tip_link])
        shown = spraying and hit is not None
        if shown and hit is not None:
            self._jet.points = np.array([[start, hit]], dtype=np.float32)
            self._footprint.position = hit
        self._jet.visible = shown
        self._footprint.visible = shown
