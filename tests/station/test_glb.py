"""The unlit GLB the station draws the rock wall with: what it holds reads back the same
with our reader and with trimesh's glTF loader (an independent one), and its material is
unlit."""

from __future__ import annotations

import io
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sprayarm.errors import InputError
from sprayarm.station.glb import read_glb, unlit_glb


def random_mesh(seed: int, vertices: int, faces: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return (
        rng.uniform(-20.0, 20.0, (vertices, 3)),
        rng.integers(0, vertices, (faces, 3)),
        rng.uniform(0.0, 1.0, (vertices, 3)),
    )


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 60), st.integers(1, 90))
def test_a_mesh_reads_back_as_written(seed: int, vertices: int, faces: int) -> None:
    points, triangles, colours = random_mesh(seed, vertices, faces)
    data = unlit_glb(points, triangles, colours)
    assert len(data) % 4 == 0 and struct.unpack_from("<4sII", data)[2] == len(data)
    mesh = read_glb(data)
    np.testing.assert_allclose(mesh.vertices, points, rtol=1e-6, atol=1e-5)  # float32 of values <= 20 m
    np.testing.assert_array_equal(mesh.faces, triangles)
    np.testing.assert_allclose(mesh.colours, colours, atol=1e-7)
    assert mesh.unlit


def test_trimesh_reads_the_same_mesh() -> None:
    trimesh = pytest.importorskip("trimesh")
    points, triangles, colours = random_mesh(5, 40, 70)
    triangles = triangles[(triangles[:, 0] != triangles[:, 1]) & (triangles[:, 1] != triangles[:, 2])]
    triangles = triangles[triangles[:, 0] != triangles[:, 2]]
    loaded = trimesh.load(io.BytesIO(unlit_glb(points, triangles, colours)), file_type="glb", process=False)
    meshes = list(loaded.geometry.values()) if hasattr(loaded, "geometry") else [loaded]
    assert len(meshes) == 1
    mesh = meshes[0]
    np.testing.assert_allclose(mesh.vertices, points, rtol=1e-6, atol=1e-5)
    np.testing.assert_array_equal(mesh.faces, triangles)
    read = np.asarray(mesh.visual.vertex_attributes["color"], dtype=np.float64)  # beside the material
    np.testing.assert_allclose(read[:, :3], colours, atol=1e-7)


def test_colours_are_clipped_to_the_unit_range() -> None:
    points, triangles, _ = random_mesh(1, 4, 2)
    mesh = read_glb(unlit_glb(points, triangles, np.array([[-1.0, 0.5, 2.0]] * 4)))
    np.testing.assert_array_equal(mesh.colours, np.array([[0.0, 0.5, 1.0]] * 4, dtype=np.float32))


@pytest.mark.parametrize(
    ("vertices", "faces", "colours", "says"),
    [
        (np.zeros((3, 2)), [[0, 1, 2]], np.zeros((3, 2)), "vertices"),
        (np.zeros((3, 3)), [[0, 1, 3]], np.zeros((3, 3)), "faces: indices"),
        (np.zeros((3, 3)), np.zeros((0, 3), dtype=int), np.zeros((3, 3)), "faces"),
        (np.zeros((3, 3)), [[0, 1, 2]], np.zeros((2, 3)), "colours"),
        (np.full((3, 3), np.nan), [[0, 1, 2]], np.zeros((3, 3)), "finite"),
    ],
)
def test_a_bad_mesh_is_refused_with_what_is_wrong(vertices, faces, colours, says: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(InputError, match=says):
        unlit_glb(vertices, faces, colours)


def test_bytes_that_are_not_a_glb_are_refused() -> None:
    with pytest.raises(InputError, match="GLB"):
        read_glb(b"not a glb file at all, just some bytes")
