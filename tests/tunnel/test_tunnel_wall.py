"""The rough rock wall: kernels against the NumPy reference, the offset field's
statistics and determinism, the mesh (watertight, on the analytic wall), and the analytic
queries against the mesh."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from sprayarm import InputError
from sprayarm.tunnel import (
    SMOOTH,
    Alignment,
    RockWall,
    Roughness,
    circular_profile,
    horseshoe_profile,
    reference,
    t_profile,
)
from sprayarm.tunnel import _wall_kernels as codes
from sprayarm.tunnel.raycast import MeshIndex

PROPERTY = settings(max_examples=60, deadline=None, derandomize=True, database=None)
KERNEL_TOL = 1e-12  # [m] kernels against the reference
PROFILES = {
    "T8.5": lambda: t_profile("T8.5"),
    "T9.5": lambda: t_profile("T9.5"),
    "T14.0": lambda: t_profile("T14.0"),
    "circle": lambda: circular_profile(10.5, 2.2),
    "horseshoe": lambda: horseshoe_profile(8.0, 3.0),
}


@pytest.fixture(scope="module")
def walls():
    return {
        name: RockWall(make(), alignment=Alignment(0.0, 12.0), mesh_spacing_m=0.15, close_start=True)
        for name, make in PROFILES.items()
    }


@pytest.fixture(scope="module")
def t10(request):
    """A T10.5 tunnel 40 m long for the statistics (no mesh needed)."""
    return RockWall(t_profile("T10.5"), alignment=Alignment(0.0, 40.0))


# -- the kernels against the reference ---------------------------------------------------


@pytest.mark.parametrize("name", sorted(PROFILES))
def test_design_and_wall_radius_match_the_reference(walls, name):
    wall = walls[name]
    rng = np.random.default_rng(5)
    theta = np.concatenate(
        [rng.uniform(-math.pi, math.pi, 300), [-math.pi, 0.0, math.pi / 2, math.pi - 1e-12]]
    )
    x = rng.uniform(0.0, 12.0, theta.size)
    values = wall._evaluate(x, theta)
    r, dr, s = reference.design_polar(wall, theta)
    assert values[:, 0] == pytest.approx(r, abs=KERNEL_TOL)
    assert values[:, 1] == pytest.approx(dr, abs=1e-6)  # the reference differentiates numerically
    perimeter = wall.chain.perimeter_m
    seam = (
        values[:, 2] - s + perimeter / 2.0
    ) % perimeter - perimeter / 2.0  # s = 0 and s = L below the pole
    assert seam == pytest.approx(np.zeros_like(s), abs=KERNEL_TOL)
    assert values[:, 3] == pytest.approx(reference.wall_radius(wall, x, theta), abs=KERNEL_TOL)
    assert np.array_equal(wall.wall_radius(x, theta), values[:, 3])  # the radius-only kernel
    assert np.array_equal(wall.design_radius(theta), values[:, 0])


@pytest.mark.parametrize("name", ["T9.5", "circle"])
def test_wall_derivatives_against_finite_differences(walls, name):
    wall = walls[name]
    rng = np.random.default_rng(6)
    theta, x = rng.uniform(-math.pi, math.pi, 200), rng.uniform(1.0, 11.0, 200)
    step = 1e-6
    values = wall._evaluate(x, theta)
    d_x = (wall.wall_radius(x + step, theta) - wall.wall_radius(x - step, theta)) / (2 * step)
    d_theta = (wall.wall_radius(x, theta + step) - wall.wall_radius(x, theta - step)) / (2 * step)
    assert values[:, 4] == pytest.approx(d_x, abs=1e-6)
    # away from the kinks of the design (the road corners)
    smooth = np.abs(values[:, 5] - d_theta) < 1e-3
    assert smooth.mean() > 0.97
    assert values[smooth, 5] == pytest.approx(d_theta[smooth], abs=1e-6)


@pytest.mark.parametrize("name", ["T9.5", "T14.0", "circle"])
def test_normals_are_perpendicular_to_the_wall_and_point_inside(walls, name):
    wall = walls[name]
    rng = np.random.default_rng(7)
    theta, x = rng.uniform(-3.0, 3.0, 200), rng.uniform(1.0, 11.0, 200)
    points, normals = wall.wall_points(x, theta)
    step = 1e-6
    along_x = (wall.wall_points(x + step, theta)[0] - wall.wall_points(x - step, theta)[0]) / (2 * step)
    along_theta = (wall.wall_points(x, theta + step)[0] - wall.wall_points(x, theta - step)[0]) / (2 * step)
    assert np.linalg.norm(normals, axis=1) == pytest.approx(np.ones(200), abs=1e-12)
    assert (np.abs(np.einsum("ij,ij->i", normals, along_x)) < 1e-6).all()
    assert (
        np.abs(np.einsum("ij,ij->i", normals, along_theta)) < 1e-5 * np.linalg.norm(along_theta, axis=1)
    ).all()
    towards_pole = np.column_stack([np.zeros(200), wall.pole - points[:, 1:]])
    assert (np.einsum("ij,ij->i", normals, towards_pole) > 0.0).all()


def test_analytic_ray_cast_matches_marching_and_bisection(walls):
    wall = walls["T9.5"]
    rng = np.random.default_rng(8)
    origins = np.column_stack(
        [rng.uniform(2.0, 10.0, 30), rng.uniform(-2.0, 2.0, 30), rng.uniform(1.0, 4.5, 30)]
    )
    directions = rng.normal(size=(30, 3)) * [0.2, 1.0, 1.0]
    hits = wall.cast(origins, directions)
    for i in np.flatnonzero(hits.surfaces == codes.WALL):
        assert hits.distances_m[i] == pytest.approx(
            reference.cast_wall(wall, origins[i], directions[i]), abs=1e-9
        )
    on_wall = hits.surfaces == codes.WALL
    points = hits.points[on_wall]
    radius = wall.wall_radius(points[:, 0], wall.angles_of(points))
    assert np.hypot(*(points[:, 1:] - wall.pole).T) == pytest.approx(radius, abs=1e-9)
    _, normals = wall.wall_points(points[:, 0], wall.angles_of(points))
    assert hits.normals[on_wall] == pytest.approx(normals, abs=1e-9)


def test_rays_along_the_tunnel_hit_the_face_and_the_start(walls):
    wall = walls["T9.5"]
    origins = np.array([[5.0, 0.0, 2.0], [5.0, 1.0, 3.0], [5.0, 0.0, 2.0]])
    directions = np.array([[1.0, 0.0, 0.0], [3.0, 0.1, 0.1], [-1.0, 0.0, 0.0]])
    hits = wall.cast(origins, directions)
    assert hits.surfaces.tolist() == [codes.FACE, codes.FACE, codes.START]
    assert hits.distances_m[0] == pytest.approx(7.0, abs=1e-12)
    assert hits.points[:, 0] == pytest.approx([12.0, 12.0, 0.0], abs=1e-12)
    assert hits.normals.tolist() == [[-1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]
    open_start = RockWall(wall.profile, alignment=wall.alignment, mesh_spacing_m=0.5)
    assert open_start.cast(origins[2:], directions[2:]).surfaces.tolist() == [codes.MISS]
    assert wall.cast(origins[:1], directions[:1], max_distance_m=6.0).surfaces.tolist() == [codes.MISS]


def test_rays_from_outside_and_bad_rays(walls):
    wall = walls["T9.5"]
    hits = wall.cast([[5.0, 20.0, 2.0], [13.0, 0.0, 2.0], [5.0, 0.0, 2.0]], [[0, 1, 0], [1, 0, 0], [0, 0, 0]])
    assert hits.surfaces.tolist() == [codes.OUTSIDE] * 3
    assert np.isnan(hits.distances_m).all() and np.isnan(hits.points).all()
    with pytest.raises(InputError, match="not finite"):
        wall.cast([[5.0, math.nan, 2.0]], [[0.0, 1.0, 0.0]])
    with pytest.raises(InputError, match="not finite"):
        wall.radial_offset([1.0, math.inf], 0.0)


# -- the offset field --------------------------------------------------------------------


def _rock_part(wall, count=400):
    """Angles where the wall is above the road taper, (count,)."""
    theta = np.linspace(-math.pi, math.pi, 4000, endpoint=False)
    points, _ = wall.design_points(0.0, theta)
    above = points[:, 2] > (wall.roughness.road_taper_m or 0.0) + 0.1
    return theta[above][:: max(1, above.sum() // count)]


def test_offset_statistics_match_the_roughness(t10):
    theta = _rock_part(t10)
    x = np.linspace(0.0, 40.0, 400)
    offset = t10.radial_offset(x[:, None], theta[None, :])
    assert offset.mean() == pytest.approx(t10.roughness.mean_m, abs=0.03)
    assert offset.std() == pytest.approx(t10.roughness.rms_m, rel=0.2)
    # overbreak and underbreak of 0.1 to 0.5 m (process.md)
    assert 0.25 < offset.max() < 0.6
    assert -0.4 < offset.min() < -0.05


def test_offset_is_correlated_over_the_correlation_length(t10):
    rough = t10.roughness
    theta = _rock_part(t10, 200)
    x = np.linspace(0.0, 36.0, 361)  # 0.1 m apart
    offset = t10.radial_offset(x[:, None], theta[None, :]) - rough.mean_m

    def correlation(lag_m):
        k = round(lag_m / 0.1)
        a, b = offset[:-k], offset[k:]
        return float((a * b).mean() / offset.var())

    assert correlation(rough.along_m) == pytest.approx(math.exp(-0.5), abs=0.15)
    assert abs(correlation(3.0 * rough.along_m)) < 0.2
    assert correlation(0.1) > 0.9


def test_the_field_is_deterministic_per_seed():
    profile = t_profile("T10.5")
    first = RockWall(profile, roughness=Roughness(seed=3), mesh_spacing_m=0.5)
    again = RockWall(profile, roughness=Roughness(seed=3), mesh_spacing_m=0.5)
    other = RockWall(profile, roughness=Roughness(seed=4), mesh_spacing_m=0.5)
    assert np.array_equal(first.packed, again.packed)
    assert np.array_equal(first.mesh.vertices, again.mesh.vertices)
    assert np.array_equal(first.mesh.faces, again.mesh.faces)
    assert not np.allclose(first.mesh.vertices, other.mesh.vertices)


def test_the_road_is_flat_and_the_offset_fades_in_above_it(walls):
    wall = walls["T9.5"]
    x = np.linspace(0.0, 12.0, 50)
    theta = np.linspace(-math.pi, math.pi, 3000)
    points, _ = wall.design_points(0.0, theta)
    road = points[:, 2] < 1e-9
    offset = wall.radial_offset(x[:, None], theta[None, :])
    assert (offset[:, road] == 0.0).all()
    # continuous across the taper: neighbouring angles differ little
    assert np.abs(np.diff(offset, axis=1)).max() < 0.01


def test_rough_road_and_the_seam_below_the_pole():
    wall = RockWall(t_profile("T9.5"), roughness=Roughness(road_taper_m=None), mesh_spacing_m=0.5)
    x = np.linspace(0.0, 30.0, 20)
    below = wall.radial_offset(x, -math.pi)
    assert np.abs(below).max() > 0.0
    assert wall.radial_offset(x, math.pi - 1e-9) == pytest.approx(below, abs=1e-8)


def test_smooth_wall_is_the_design_line():
    wall = RockWall(t_profile("T12.5"), roughness=SMOOTH, mesh_spacing_m=0.5)
    theta = np.linspace(-3.0, 3.0, 100)
    assert (wall.radial_offset(5.0, theta) == 0.0).all()
    points, _ = wall.wall_points(5.0, theta)
    assert wall.profile.width_at(0.0) == pytest.approx(12.5008, abs=1e-4)
    assert points[:, 2].max() == pytest.approx(wall.profile.bounds()[3], abs=1e-3)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("rms_m", -0.1),
        ("rms_m", math.nan),
        ("mean_m", 3.0),
        ("correlation_length_m", 0.0),
        ("modes", 0),
        ("seed", -1),
    ],
)
def test_bad_roughness(field, value):
    with pytest.raises(InputError, match=field):
        Roughness(**{field: value})


def test_roughness_too_large_for_the_profile():
    with pytest.raises(InputError, match="inwards"):
        RockWall(horseshoe_profile(2.0, 0.5), roughness=Roughness(rms_m=0.5, mean_m=-0.5))


# -- the mesh ----------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(PROFILES))
def test_closed_mesh_is_watertight_and_wound_outwards(walls, name):
    wall = walls[name]
    mesh = wall.to_trimesh()
    assert mesh.is_watertight
    assert mesh.is_winding_consistent
    assert mesh.volume > 0.0
    assert mesh.area_faces.min() > 0.05 * wall.mesh_spacing_m**2  # no slivers
    # the volume: section area x length plus the mean overbreak, to the chordal error
    expected = wall.profile.area_m2 * wall.alignment.length_m
    assert abs(mesh.volume - expected) < 0.05 * expected


def test_smooth_closed_mesh_has_the_section_volume():
    wall = RockWall(
        circular_profile(10.0, 2.0),
        roughness=SMOOTH,
        alignment=Alignment(0, 5),
        mesh_spacing_m=0.1,
        close_start=True,
    )
    volume = wall.to_trimesh().volume
    assert volume == pytest.approx(wall.profile.area_m2 * 5.0, rel=2e-4)  # chords cut the circle


def test_open_start_leaves_one_boundary_ring(walls):
    closed = walls["T9.5"]
    wall = RockWall(closed.profile, alignment=closed.alignment, mesh_spacing_m=0.15)
    mesh = wall.to_trimesh()
    assert not mesh.is_watertight
    boundary = trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1)
    edges = mesh.edges_sorted[boundary]
    assert len(edges) == len(wall.mesh.arc_lengths)
    assert (mesh.vertices[edges.ravel(), 0] == 0.0).all()


@pytest.mark.parametrize("name", sorted(PROFILES))
def test_wall_vertices_lie_on_the_analytic_wall(walls, name):
    wall = walls[name]
    mesh = wall.mesh
    on_wall = np.unique(mesh.faces[mesh.surfaces == codes.WALL])
    points = mesh.vertices[on_wall]
    radius = wall.wall_radius(points[:, 0], wall.angles_of(points))
    assert np.hypot(*(points[:, 1:] - wall.pole).T) == pytest.approx(radius, abs=1e-12)


def test_mesh_keeps_the_road_corners(walls):
    wall = walls["T9.5"]
    half = wall.profile.width_at(0.0) / 2.0
    ring = wall.mesh.vertices[: len(wall.mesh.arc_lengths)]
    for y in (-half, half):
        assert np.min(np.hypot(ring[:, 1] - y, ring[:, 2])) < 1e-9


@pytest.mark.parametrize("name", ["T9.5", "circle", "T14.0"])
def test_analytic_wall_points_are_on_the_mesh_within_the_chordal_error(walls, name):
    wall = walls[name]
    mesh = wall.to_trimesh()
    rng = np.random.default_rng(9)
    theta = rng.uniform(-math.pi, math.pi, 3000)
    points, _ = wall.wall_points(rng.uniform(0.2, 11.8, 3000), theta)
    _, distance, _ = trimesh.proximity.closest_point(mesh, points)
    tolerance = wall.chordal_error_m
    assert 0.0 < tolerance < 0.01  # about (0.15 m)^2 times the curvature of the offset
    assert distance.max() <= tolerance


@PROPERTY
@given(seed=st.integers(0, 10_000))
def test_analytic_and_mesh_ray_hits_agree_within_the_chordal_error(walls, seed):
    wall = walls["T9.5"]
    index = _index(wall)
    rng = np.random.default_rng(seed)
    origins = np.column_stack(
        [rng.uniform(1.0, 11.0, 20), rng.uniform(-2.0, 2.0, 20), rng.uniform(1.0, 4.5, 20)]
    )
    directions = rng.normal(size=(20, 3)) * [0.3, 1.0, 1.0]
    analytic = wall.cast(origins, directions)
    meshed = index.cast(origins, directions)
    unit = directions / np.linalg.norm(directions, axis=1)[:, None]
    cosine = np.abs(np.einsum("ij,ij->i", analytic.normals, unit))
    hit = analytic.surfaces <= codes.START
    assert np.isfinite(meshed.distances_m[hit]).all()
    # a grazing ray may meet the other side of a bump: compare the others
    steep = hit & (cosine > 0.2)
    gap = np.abs(analytic.distances_m[steep] - meshed.distances_m[steep])
    assert (gap <= 2.0 * wall.chordal_error_m / cosine[steep]).all()


_INDEXES: dict[int, MeshIndex] = {}


def _index(wall):
    if id(wall) not in _INDEXES:
        _INDEXES[id(wall)] = MeshIndex(wall.mesh.vertices, wall.mesh.faces)
    return _INDEXES[id(wall)]


def test_bad_wall_arguments():
    profile = t_profile("T9.5")
    with pytest.raises(InputError, match="mesh_spacing_m"):
        RockWall(profile, mesh_spacing_m=0.0)
    with pytest.raises(InputError, match="face"):
        Alignment(10.0, 10.0)
    with pytest.raises(InputError, match="pole"):
        RockWall(profile, pole=(0.0, math.nan))
    with pytest.raises(InputError, match="pole"):
        RockWall(profile, pole=(0.0, 20.0))
