"""Ray casting against triangle meshes (safety.md case 21: rays through edges and
vertices): exact predicates, the tie rule on exactly degenerate rays, the grid against a
test of every triangle and against the NumPy reference, and against trimesh on 10,000
rays aimed at vertices, along edges and at random."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from sprayarm import InputError
from sprayarm.tunnel import Alignment, MeshIndex, RockWall, _exact, reference, t_profile

PROPERTY = settings(max_examples=300, deadline=None, derandomize=True, database=None)
# the exact sign is exact while no product underflows (_exact.py): magnitudes 1e-60..1e60
finite = st.one_of(
    st.just(0.0),
    st.builds(
        lambda m, e, s: s * m * 10.0**e,
        st.floats(1.0, 10.0),
        st.integers(-60, 60),
        st.sampled_from([-1.0, 1.0]),
    ),
)


@pytest.fixture(scope="module")
def tunnel():
    """A closed 4 m section of a rough T9.5 tunnel, 0.3 m mesh (about 4,000 triangles)."""
    wall = RockWall(t_profile("T9.5"), alignment=Alignment(0.0, 4.0), mesh_spacing_m=0.3, close_start=True)
    return wall, MeshIndex(wall.mesh.vertices, wall.mesh.faces)


def _grid_plane(half: int = 4, height: float = 1.0):
    """The square [-half, half]^2 at z = height cut into unit squares, each in two
    triangles along alternating diagonals (integer vertices)."""
    xs = np.arange(-half, half + 1, dtype=np.float64)
    vertices = np.array([[x, y, height] for y in xs for x in xs])
    n = len(xs)
    faces = []
    for j in range(n - 1):
        for i in range(n - 1):
            a, b, c, d = j * n + i, j * n + i + 1, (j + 1) * n + i + 1, (j + 1) * n + i
            faces += [(a, b, c), (a, c, d)] if (i + j) % 2 == 0 else [(a, b, d), (b, c, d)]
    return vertices, np.array(faces)


# -- the exact sign ----------------------------------------------------------------------


@PROPERTY
@given(a=finite, b=finite, c=finite, d=finite)
def test_exact_sign_of_random_products(a, b, c, d):
    assert _exact.exact_sign_of_products(a, b, c, d) == reference.exact_sign(a, b, c, d)
    assert _exact.sign_of_products(a, b, c, d)[1] == reference.exact_sign(a, b, c, d)


@PROPERTY
@given(a=finite, b=finite, ulps=st.integers(-4, 4), scale=st.sampled_from([1.0, 1e-8, 1e8]))
def test_exact_sign_when_the_products_nearly_cancel(a, b, ulps, scale):
    if b == 0.0:
        b = 1.0
    c = a * scale
    d = b / scale
    d = float(np.nextafter(d, math.inf * np.sign(ulps))) if ulps else d
    expected = Fraction(a) * Fraction(b) - Fraction(c) * Fraction(d)
    assert _exact.sign_of_products(a, b, c, d)[1] == (expected > 0) - (expected < 0)


def test_exact_sign_of_exact_zeros():
    assert _exact.sign_of_products(0.1, 0.3, 0.3, 0.1)[1] == 0
    assert _exact.sign_of_products(3.0, 5.0, 15.0, 1.0)[1] == 0
    assert _exact.sign_of_products(0.0, 5.0, 0.0, -1.0)[1] == 0


# -- exactly degenerate rays: through vertices and along edges ---------------------------


def _aimed_at(points, origin):
    return np.tile(origin, (len(points), 1)), points - origin


def test_rays_through_the_vertices_and_edges_of_a_plane_hit_it_once():
    vertices, faces = _grid_plane()
    index = MeshIndex(vertices, faces, cell_size_m=1.0)
    inner = vertices[(np.abs(vertices[:, 0]) < 4) & (np.abs(vertices[:, 1]) < 4)]
    edges = np.concatenate(
        [
            inner + np.array([0.5, 0.0, 0.0]),
            inner + np.array([0.0, 0.5, 0.0]),
            inner + np.array([0.5, 0.5, 0.0]),
        ]
    )
    targets = np.concatenate([inner, edges, inner + np.array([0.25, 0.75, 0.0])])
    for origin in ([0.0, 0.0, 0.0], [0.5, -0.5, 0.0], [0.0, 0.0, 3.0], [2.0, 1.0, -0.5]):
        origins, directions = _aimed_at(targets, np.array(origin))
        hits, crossings = index.cast_all(origins, directions)
        assert (crossings == 1).all(), f"from {origin}: crossings {np.bincount(crossings)}"
        grid = index.cast(origins, directions)
        assert grid.distances_m == pytest.approx(np.linalg.norm(directions, axis=1), rel=1e-15)
        assert np.array_equal(grid.distances_m, hits.distances_m)
        _, _, expected = reference.cast_rays(origins, directions, index.triangles)
        assert (expected == 1).all()


def test_a_ray_through_the_apex_of_a_fan_hits_one_triangle():
    count = 12
    angles = 2.0 * math.pi * np.arange(count) / count
    vertices = np.vstack(
        [[0.0, 0.0, 1.0], np.column_stack([np.cos(angles), np.sin(angles), np.full(count, 1.2)])]
    )
    faces = np.array([(0, 1 + k, 1 + (k + 1) % count) for k in range(count)])
    index = MeshIndex(vertices, faces)
    rng = np.random.default_rng(1)
    origins = np.column_stack(
        [rng.uniform(-0.3, 0.3, 200), rng.uniform(-0.3, 0.3, 200), rng.uniform(-1.0, 0.5, 200)]
    )
    _, crossings = index.cast_all(origins, vertices[0] - origins)
    assert (crossings == 1).all()


def test_rays_from_inside_a_closed_convex_mesh_cross_it_once():
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=2.0)
    index = MeshIndex(sphere.vertices, sphere.faces)
    edges = sphere.vertices[sphere.edges_unique]
    rng = np.random.default_rng(2)
    along = rng.uniform(0.0, 1.0, (len(edges), 1))
    targets = np.concatenate(
        [
            sphere.vertices,
            edges.mean(axis=1),
            edges[:, 0] + along * (edges[:, 1] - edges[:, 0]),
            sphere.triangles_center,
        ]
    )
    for origin in (np.zeros(3), np.array([0.3, -0.2, 0.5]), np.array([0.0, 0.0, 1.5])):
        origins, directions = _aimed_at(targets, origin)
        _, crossings = index.cast_all(origins, directions)
        assert (crossings == 1).all()
        assert np.isfinite(index.cast(origins, directions).distances_m).all()


# -- the tunnel mesh ---------------------------------------------------------------------


def _tunnel_rays(wall, count_each=2500, seed=3):
    """10,000 rays from inside: at vertices, at edge midpoints, at random points of edges
    and in random directions."""
    mesh = wall.mesh
    rng = np.random.default_rng(seed)
    origins = np.column_stack(
        [
            rng.uniform(0.5, 3.5, 4 * count_each),
            rng.uniform(-2.5, 2.5, 4 * count_each),
            rng.uniform(1.0, 4.5, 4 * count_each),
        ]
    )
    vertices = mesh.vertices[rng.integers(0, len(mesh.vertices), count_each)]

    def edges():  # the two ends of random edges of random triangles, each (n, 3)
        faces = mesh.faces[rng.integers(0, len(mesh.faces), count_each)]
        k = rng.integers(0, 3, count_each)
        rows = np.arange(count_each)
        return mesh.vertices[faces[rows, k]], mesh.vertices[faces[rows, (k + 1) % 3]]

    first, second = edges()
    midpoints = 0.5 * (first + second)
    first, second = edges()
    on_edges = first + rng.uniform(0.0, 1.0, (count_each, 1)) * (second - first)
    targets = np.concatenate([vertices, midpoints, on_edges])
    directions = np.concatenate([targets - origins[: 3 * count_each], rng.normal(size=(count_each, 3))])
    return origins, directions


def test_grid_equals_every_triangle_and_the_reference(tunnel):
    wall, index = tunnel
    origins, directions = _tunnel_rays(wall, 250)
    grid = index.cast(origins, directions)
    every, crossings = index.cast_all(origins, directions)
    assert np.array_equal(grid.distances_m, every.distances_m)
    assert np.array_equal(grid.triangles, every.triangles)
    distances, _, expected = reference.cast_rays(origins, directions, index.triangles)
    assert np.array_equal(crossings, expected)
    assert grid.distances_m == pytest.approx(distances, rel=1e-12)


def test_no_ray_slips_through_the_closed_tunnel(tunnel):
    wall, index = tunnel
    origins, directions = _tunnel_rays(wall)
    assert len(origins) == 10_000
    hits, crossings = index.cast_all(origins, directions)
    assert np.isfinite(hits.distances_m).all()
    assert (crossings % 2 == 1).all()  # from inside to outside: an odd number of crossings
    grid = index.cast(origins, directions)
    assert np.array_equal(grid.distances_m, hits.distances_m)


def test_against_trimesh_on_10000_rays(tunnel):
    wall, index = tunnel
    origins, directions = _tunnel_rays(wall)
    unit = directions / np.linalg.norm(directions, axis=1)[:, None]
    ours = index.cast(origins, unit)
    mesh = wall.to_trimesh()
    theirs = np.full(len(origins), np.inf)
    for first in range(0, len(origins), 1000):
        rows = slice(first, first + 1000)
        locations, rays, _ = mesh.ray.intersects_location(origins[rows], unit[rows], multiple_hits=False)
        theirs[first + rays] = np.linalg.norm(locations - origins[rows][rays], axis=1)
    assert np.array_equal(np.isfinite(ours.distances_m), np.isfinite(theirs))
    assert ours.distances_m == pytest.approx(theirs, abs=1e-9)
    aimed = np.linalg.norm(directions[:7500], axis=1)
    assert (ours.distances_m[:7500] <= aimed + 1e-9).all()  # nothing is hit beyond the aim point


@pytest.mark.parametrize("cell", [0.15, 0.5, 2.0])
def test_results_do_not_depend_on_the_grid(tunnel, cell):
    wall, index = tunnel
    origins, directions = _tunnel_rays(wall, 500)
    other = MeshIndex(wall.mesh.vertices, wall.mesh.faces, cell_size_m=cell)
    assert np.array_equal(
        other.cast(origins, directions).distances_m, index.cast(origins, directions).distances_m
    )


def test_distance_limit_and_rays_from_outside_the_grid():
    vertices, faces = _grid_plane()
    index = MeshIndex(vertices, faces)
    hits = index.cast(
        [[0.1, 0.2, 0.0], [0.1, 0.2, 0.0], [0.1, 0.2, -50.0], [20.0, 0.0, 0.0]],
        [[0, 0, 1]] * 4,
        max_distance_m=10.0,
    )
    assert hits.distances_m.tolist() == [1.0, 1.0, math.inf, math.inf]
    assert hits.triangles[2:].tolist() == [-1, -1]
    assert np.isnan(hits.points[2:]).all()
    assert index.cast([[0.1, 0.2, -50.0]], [[0, 0, 1]]).distances_m[0] == pytest.approx(51.0)
    assert index.cast([[0.1, 0.2, 2.0]], [[0, 0, 1]]).distances_m[0] == math.inf  # behind the origin


_PLANE: dict[str, MeshIndex] = {}


@given(x=st.floats(-3.9, 3.9), y=st.floats(-3.9, 3.9), z=st.floats(-5.0, 0.9))
@settings(max_examples=200, deadline=None, derandomize=True, database=None)
def test_any_ray_at_the_plane_hits_where_it_should(x, y, z):
    index = _PLANE.get("index") or _PLANE.setdefault("index", MeshIndex(*_grid_plane()))
    target = np.array([x, y, 1.0])
    origin = np.array([0.3, -0.1, z])
    hits = index.cast([origin], [target - origin])
    assert hits.points[0] == pytest.approx(target, abs=1e-12)


def test_bad_meshes_and_rays():
    vertices, faces = _grid_plane()
    with pytest.raises(InputError, match="faces"):
        MeshIndex(vertices, faces + len(vertices))
    with pytest.raises(InputError, match="faces"):
        MeshIndex(vertices, faces.astype(float))
    with pytest.raises(InputError, match="vertices"):
        MeshIndex(np.full((3, 3), math.nan), [[0, 1, 2]])
    index = MeshIndex(vertices, faces)
    with pytest.raises(InputError, match="zero length"):
        index.cast([[0.0, 0.0, 0.0]], [[0.0, 0.0, 0.0]])
    with pytest.raises(InputError, match="rows"):
        index.cast([[0.0, 0.0, 0.0]], [[0.0, 0.0, 1.0]] * 2)
    with pytest.raises(InputError, match="not finite"):
        index.cast([[0.0, math.inf, 0.0]], [[0.0, 0.0, 1.0]])
