"""A rock wall meshed over some of its stations (RockWall mesh_stations): the whole
tunnel's mesh there, vertex for vertex, at the cost of that part; and the bounds of the
offset field of a long tunnel, which no longer cost a grid per metre."""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sprayarm import InputError
from sprayarm.tunnel import Alignment, RockWall, Roughness, circular_profile, t_profile
from sprayarm.tunnel import _wall_kernels as codes
from sprayarm.tunnel.mesh import mesh_size, ring_stations
from sprayarm.tunnel.raycast import MeshIndex
from sprayarm.tunnel.roughness import MAX_BOUND_STATIONS, field_bounds

PROPERTY = settings(max_examples=40, deadline=None, derandomize=True, database=None)
ROUGH = Roughness(seed=3)


def wall(length_m: float = 12.0, **options: object) -> RockWall:
    return RockWall(
        t_profile("T10.5"), alignment=Alignment(0.0, length_m), roughness=ROUGH, mesh_spacing_m=0.2, **options
    )


@pytest.fixture(scope="module")
def whole() -> RockWall:
    return wall(close_start=True)


def wall_triangles(mesh_of: RockWall) -> np.ndarray:
    """The wall triangles' vertices (F, 3, 3) in the mesh's order."""
    mesh = mesh_of.mesh
    return np.asarray(mesh.vertices[mesh.faces[mesh.surfaces == codes.WALL]])


@PROPERTY
@given(low=st.floats(-3.0, 11.0), length=st.floats(0.05, 14.0))
def test_a_window_is_the_whole_mesh_there(whole: RockWall, low: float, length: float) -> None:
    """The rings, vertices and wall triangles of a window are the whole tunnel's, bit for
    bit and in the same order; the window covers the stations asked for (clipped to the
    tunnel) with at most one ring more on either side."""
    high = min(low + length, 15.0)
    if not (low < 12.0 and high > 0.0):
        return
    part = wall(close_start=True, mesh_stations=(low, high))
    rings = part.mesh.stations
    first = int(np.flatnonzero(whole.mesh.stations == rings[0])[0])
    np.testing.assert_array_equal(rings, whole.mesh.stations[first : first + len(rings)])
    assert rings[0] <= max(low, 0.0) and rings[-1] >= min(high, 12.0)
    assert len(rings) == 2 or (rings[1] > max(low, 0.0) and rings[-2] < min(high, 12.0))
    count = len(whole.mesh.arc_lengths)
    np.testing.assert_array_equal(
        part.mesh.vertices[: len(rings) * count],
        whole.mesh.vertices[first * count : (first + len(rings)) * count],
    )
    cells = len(whole.mesh.stations) - 1  # the wall triangles come in two blocks of cells x count
    both = wall_triangles(whole).reshape(2, cells, count, 3, 3)[:, first : first + len(rings) - 1]
    np.testing.assert_array_equal(wall_triangles(part), both.reshape(-1, 3, 3))


def test_the_face_and_the_start_are_meshed_only_inside(whole: RockWall) -> None:
    def surfaces(stations: tuple[float, float]) -> set[int]:
        return set(np.unique(wall(close_start=True, mesh_stations=stations).mesh.surfaces).tolist())

    assert surfaces((-1.0, 13.0)) == {codes.WALL, codes.FACE, codes.START}
    assert surfaces((4.0, 13.0)) == {codes.WALL, codes.FACE}
    assert surfaces((-1.0, 4.0)) == {codes.WALL, codes.START}
    assert surfaces((4.0, 6.0)) == {codes.WALL}
    ends = wall(close_start=True, mesh_stations=(-1.0, 13.0)).mesh
    np.testing.assert_array_equal(ends.vertices, whole.mesh.vertices)
    np.testing.assert_array_equal(ends.faces, whole.mesh.faces)


def test_rays_in_the_window_hit_what_they_hit_in_the_whole_mesh(whole: RockWall) -> None:
    """Beams of a cross-section scan from inside the window (tilted up to 5 deg out of
    the section) meet the same rock at the same distance, bit for bit."""
    part = wall(close_start=True, mesh_stations=(4.0, 8.0))
    rng = np.random.default_rng(4)
    count = 5_000
    origins = np.column_stack(
        [rng.uniform(5.0, 7.0, count), rng.uniform(-2.0, 2.0, count), rng.uniform(1.0, 4.0, count)]
    )
    phi = rng.uniform(-math.pi, math.pi, count)
    tilt = np.radians(rng.uniform(-5.0, 5.0, count))
    directions = np.column_stack([np.sin(tilt), np.cos(tilt) * np.sin(phi), np.cos(tilt) * np.cos(phi)])
    hits = [
        MeshIndex(w.mesh.vertices, w.mesh.faces).cast(origins, directions, max_distance_m=80.0)
        for w in (whole, part)
    ]
    assert np.isfinite(hits[0].distances_m).all()
    np.testing.assert_array_equal(hits[1].distances_m, hits[0].distances_m)
    np.testing.assert_array_equal(hits[1].points, hits[0].points)


def test_ring_stations_are_those_of_linspace() -> None:
    """Windows of tunnels of any length take np.linspace's stations, bit for bit."""
    for length, spacing in ((16.0, 0.1), (17.3, 0.1), (40.0, 0.15), (1.0, 0.3), (123.456, 0.07)):
        whole = RockWall(
            circular_profile(6.0, 2.0), alignment=Alignment(2.5, 2.5 + length), mesh_spacing_m=spacing
        )
        count = max(2, math.ceil(length / spacing) + 1)
        expected = np.linspace(2.5, 2.5 + length, count)
        np.testing.assert_array_equal(ring_stations(whole).stations, expected)
        for low, high in ((3.0, 4.0), (2.5 + length / 3, 2.5 + length / 2), (0.0, 2.6), (2.4 + length, 1e9)):
            part = RockWall(
                circular_profile(6.0, 2.0),
                alignment=Alignment(2.5, 2.5 + length),
                mesh_spacing_m=spacing,
                mesh_stations=(low, high),
            )
            rings = ring_stations(part)
            first = int(np.flatnonzero(expected == rings.stations[0])[0])
            np.testing.assert_array_equal(rings.stations, expected[first : first + len(rings.stations)])
            assert rings.at_start == (first == 0) and rings.at_face == (rings.stations[-1] == expected[-1])


@pytest.mark.parametrize(
    "options",
    [
        {},
        {"close_start": True},
        {"mesh_stations": (3.0, 5.0)},
        {"mesh_stations": (-3.0, 2.0), "close_start": True},
    ],
)
def test_mesh_size_counts_the_mesh(options: dict[str, object]) -> None:
    for profile in (t_profile("T10.5"), circular_profile(4.0, 1.5)):
        built = RockWall(profile, alignment=Alignment(0.0, 6.0), roughness=ROUGH, **options)  # type: ignore[arg-type]
        assert tuple(mesh_size(built)) == (len(built.mesh.vertices), len(built.mesh.faces))


def test_a_long_tunnel_meshes_at_the_cost_of_its_window() -> None:
    """Six metres of a 1000 m and of a 1e6 m tunnel: the same mesh as of a 20 m one, at
    no more peak memory (the whole 1000 m mesh would hold 3 million vertices; the 20 m
    tunnel's field bounds are sampled, the longer ones' are the sums over the modes)."""
    meshes, peaks = [], []
    for length in (20.0, 1000.0, 1e6):
        tracemalloc.start()
        built = RockWall(
            t_profile("T10.5"), alignment=Alignment(0.0, length), roughness=ROUGH, mesh_stations=(5.0, 11.0)
        )
        meshes.append(built.mesh)
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    for other in meshes[1:]:
        np.testing.assert_array_equal(other.vertices, meshes[0].vertices)
        np.testing.assert_array_equal(other.faces, meshes[0].faces)
    assert len(meshes[0].vertices) == 61 * 304
    assert max(peaks[1:]) <= peaks[0] < 20e6, peaks


@pytest.mark.parametrize(
    "stations", [(5.0, 5.0), (6.0, 5.0), (math.nan, 5.0), (20.0, 30.0), (-5.0, 0.0), "far", (1.0,)]
)
def test_bad_mesh_stations_raise(stations: object) -> None:
    with pytest.raises(InputError, match="mesh_stations"):
        wall(mesh_stations=stations)  # type: ignore[arg-type]


def test_the_repr_names_the_meshed_stations() -> None:
    assert "meshed 4..8 m" in repr(wall(mesh_stations=(4.0, 8.0)))
    assert "meshed" not in repr(wall())


# -- the offset field's bounds over a long tunnel ------------------------------------------


def test_a_long_tunnel_is_bounded_by_the_sums_over_the_modes() -> None:
    """Beyond MAX_BOUND_STATIONS stations (200 m here) the bounds are the sums of
    |amplitude|, |amplitude kx| and |amplitude ks|, which no stretch of tunnel exceeds:
    more than the sampled bounds of its first 50 m, at a cost that does not grow."""
    modes = ROUGH.mode_table(30.3)
    amplitude, kx, ks, _ = modes.T
    sums = (np.abs(amplitude).sum(), np.abs(amplitude * kx).sum(), np.abs(amplitude * ks).sum())
    assert math.ceil(200.0 / 0.05) + 1 > MAX_BOUND_STATIONS
    for length in (200.0, 1e6):
        np.testing.assert_allclose(field_bounds(modes, 0.0, length, 30.3), sums, rtol=1e-15)
    sampled = field_bounds(modes, 0.0, 50.0, 30.3)
    assert all(s < b for s, b in zip(sampled, sums, strict=True))


def test_the_long_tunnels_bounds_hold_along_it() -> None:
    """The offset of a 1e6 m tunnel's wall, sampled anywhere along it, stays within the
    bound, and the analytic ray cast still finds the wall there."""
    long = RockWall(t_profile("T10.5"), alignment=Alignment(0.0, 1e6), roughness=ROUGH)
    bound = field_bounds(long.modes, 0.0, 1e6, long.chain.perimeter_m)[0]
    rng = np.random.default_rng(8)
    stations = rng.uniform(0.0, 1e6, 200_000)
    angles = rng.uniform(-math.pi, math.pi, 200_000)
    offsets = long.radial_offset(stations, angles)
    up = np.abs(angles) < 1.3  # above the road, where the offset is not faded out
    assert np.abs(offsets[up] - ROUGH.mean_m).max() <= bound
    origins = np.column_stack([stations[:2000], np.zeros(2000), np.full(2000, 3.0)])
    directions = np.column_stack([np.zeros(2000), np.sin(angles[:2000]), np.cos(angles[:2000])])
    hits = long.cast(origins, directions, max_distance_m=20.0)
    assert (hits.surfaces == codes.WALL).all()
    radius = long.wall_radius(stations[:2000], long.angles_of(hits.points))
    rho = np.hypot(hits.points[:, 1] - long.pole[0], hits.points[:, 2] - long.pole[1])
    assert np.abs(rho - radius).max() < 1e-9
