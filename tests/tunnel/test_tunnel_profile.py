"""Tunnel cross-sections: the T-profile table as read (widths, touching arcs, joins), the
circle and the horseshoe against closed forms, and what the other readings would give."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sprayarm import InputError
from sprayarm.tunnel import T_PROFILES, circular_profile, horseshoe_profile, t_profile, two_radius_profile
from sprayarm.tunnel._curve import ARC, LINE, Profile, line

PROPERTY = settings(max_examples=100, deadline=None, derandomize=True, database=None)
NAMES = sorted(T_PROFILES)

#: Measured (tunnel/profile.py): width at the road minus the name [m], and the miss of
#: the wall and crown circles, centre distance - |Rh - Rv| [m].
WIDTH_EXCESS_M = {"T8.5": -0.00005, "T9.5": 0.00079, "T10.5": 0.00079, "T12.5": 0.00079, "T14.0": 0.00079}
CIRCLE_MISS_M = {"T8.5": 0.00141, "T9.5": -0.00001, "T10.5": 0.00037, "T12.5": 0.00051, "T14.0": 0.00025}


def _miss(row) -> float:
    side = 1.0 if row.rh_m > row.rv_m else -1.0
    distance = math.hypot(side * row.x_m / 2.0, row.yv_m - row.yh_m)
    return distance - abs(row.rh_m - row.rv_m)


@pytest.mark.parametrize("name", NAMES)
def test_t_profile_width_at_the_road_is_its_name(name):
    row = T_PROFILES[name]
    profile = t_profile(name)
    assert profile.width_at(0.0) == pytest.approx(row.width_m, abs=1e-3)
    assert profile.width_at(0.0) - row.width_m == pytest.approx(WIDTH_EXCESS_M[name], abs=1e-5)
    # the closed form of the reading: 2 (X/2 + sqrt(Rv^2 - Yv^2)) with the centres crossed for T8.5
    side = 1.0 if row.rh_m > row.rv_m else -1.0
    closed_form = 2.0 * (side * row.x_m / 2.0 + math.sqrt(row.rv_m**2 - row.yv_m**2))
    assert profile.width_at(0.0) == pytest.approx(closed_form, abs=1e-12)


@pytest.mark.parametrize("name", NAMES)
def test_t_profile_wall_and_crown_circles_touch_within_the_table_rounding(name):
    row = T_PROFILES[name]
    assert _miss(row) == pytest.approx(CIRCLE_MISS_M[name], abs=1e-5)
    assert abs(_miss(row)) < 1.5e-3


@pytest.mark.parametrize("name", NAMES)
def test_t_profile_is_closed_and_its_arcs_join_nearly_tangent(name):
    row = T_PROFILES[name]
    profile = t_profile(name)
    joins = profile.joins()
    assert max(j.gap_m for j in joins) == 0.0  # closed bit for bit
    arcs = [s for s in profile.segments if s.kind == ARC]
    assert [a.radius_m for a in arcs] == [row.rv_m, row.rh_m, row.rv_m]
    road = profile.segments[-1]
    assert road.kind == LINE and road.start[1] == road.end[1] == 0.0
    if _miss(row) >= 0.0:  # the circles cross: one point, a small kink
        assert len(profile.segments) == 4
        kinks = [j.kink_deg for j in joins[:2]]
        assert max(kinks) < 0.5
    else:  # T9.5: same tangent at the touching point, a radial step of the miss closes it
        assert len(profile.segments) == 6
        steps = [s for s in profile.segments[:-1] if s.kind == LINE]
        assert [s.length_m for s in steps] == pytest.approx([abs(_miss(row))] * 2, abs=1e-9)
        wall, crown = profile.segments[0], profile.segments[2]
        wall_end = wall.points(np.array([wall.length_m]))[1][0]
        crown_start = crown.points(np.array([0.0]))[1][0]
        assert wall_end == pytest.approx(crown_start, abs=1e-12)
    # the road corners
    corner_kinks = [joins[-2].kink_deg, joins[-1].kink_deg]
    assert corner_kinks[0] == pytest.approx(corner_kinks[1], abs=1e-9)
    assert 60.0 < corner_kinks[0] < 75.0


@pytest.mark.parametrize("name", NAMES)
def test_t_profile_crown_and_wall_centres(name):
    row = T_PROFILES[name]
    profile = t_profile(name)
    right_wall, crown = profile.segments[0], [s for s in profile.segments if s.kind == ARC][1]
    side = 1.0 if row.rh_m > row.rv_m else -1.0
    assert right_wall.centre == pytest.approx((-side * row.x_m / 2.0, row.yv_m), abs=1e-15)
    assert crown.centre == (0.0, row.yh_m)
    assert profile.bounds()[3] == pytest.approx(row.yh_m + row.rh_m, abs=1e-6)  # top of the crown
    if side > 0:  # the widest point is at the wall centres' height
        assert profile.width_at(row.yv_m) == pytest.approx(row.x_m + 2.0 * row.rv_m, abs=1e-9)
    assert profile.width_at(row.yh_m + row.rh_m + 0.01) == 0.0


@pytest.mark.parametrize("name", NAMES)
def test_other_readings_of_x_do_not_give_the_named_width(name):
    """X as the distance of each centre from the axis, on the opposite or the own side."""
    row = T_PROFILES[name]
    half = math.sqrt(row.rv_m**2 - row.yv_m**2)
    opposite = 2.0 * (half - row.x_m)
    own = 2.0 * (half + row.x_m)
    assert abs(opposite - row.width_m) > 0.35
    assert abs(own - row.width_m) > 0.35
    for offset in (row.x_m, -row.x_m):
        distance = math.hypot(offset, row.yv_m - row.yh_m)
        assert abs(distance - abs(row.rh_m - row.rv_m)) > 0.1


@pytest.mark.parametrize("text", ["T14", "t10.5", " T9.5 ", "T8.50"])
def test_t_profile_names(text):
    assert t_profile(text).name in T_PROFILES


@pytest.mark.parametrize("text", ["T11", "X9.5", "", "T", "Tnan"])
def test_unknown_t_profile_names_the_valid_ones(text):
    with pytest.raises(InputError, match=r"T10\.5"):
        t_profile(text)


@PROPERTY
@given(name=st.sampled_from(NAMES), fraction=st.floats(0.001, 0.999))
def test_width_at_height_matches_a_fine_polyline(name, fraction):
    profile = t_profile(name)
    top = profile.bounds()[3]
    height = fraction * top
    points = profile.polyline(0.002)
    closed = np.vstack([points, points[:1]])
    ys = []
    for a, b in itertools.pairwise(closed):
        if (a[1] - height) * (b[1] - height) <= 0.0 and a[1] != b[1]:
            ys.append(a[0] + (b[0] - a[0]) * (height - a[1]) / (b[1] - a[1]))
    assert profile.width_at(height) == pytest.approx(max(ys) - min(ys), abs=1e-3)


@pytest.mark.parametrize(("diameter", "height"), [(10.5, 2.2), (8.0, -1.0), (12.0, 0.0)])
def test_circle_against_closed_forms(diameter, height):
    radius = diameter / 2.0
    profile = circular_profile(diameter, height)
    half = math.sqrt(radius**2 - height**2)
    assert profile.width_at(0.0) == pytest.approx(2.0 * half, abs=1e-12)
    assert profile.bounds()[3] == pytest.approx(height + radius, abs=1e-6)
    angle = 2.0 * math.acos(height / radius)  # the part below the road, seen from the centre
    below = radius**2 / 2.0 * (angle - math.sin(angle))
    assert profile.area_m2 == pytest.approx(math.pi * radius**2 - below, rel=1e-12)
    assert profile.perimeter_m == pytest.approx(radius * (2.0 * math.pi - angle) + 2.0 * half, rel=1e-12)
    assert max(j.gap_m for j in profile.joins()) < 1e-12


def test_horseshoe_against_closed_forms():
    profile = horseshoe_profile(8.0, 3.0)
    assert profile.area_m2 == pytest.approx(8.0 * 3.0 + math.pi * 16.0 / 2.0, rel=1e-12)
    assert profile.width_at(1.0) == 8.0
    assert profile.width_at(5.0) == pytest.approx(2.0 * math.sqrt(16.0 - 4.0), abs=1e-12)
    assert [round(j.kink_deg, 9) for j in profile.joins()] == [0.0, 0.0, 90.0, 90.0]


def test_points_at_arc_length_follow_the_segments():
    profile = t_profile("T10.5")
    s = np.linspace(0.0, profile.perimeter_m, 2001)
    points, tangents = profile.points_at(s)
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    # chords are a little shorter than the arc length, across a road corner shorter still
    assert (steps <= np.diff(s) + 1e-12).all()
    assert (steps >= np.cos(np.radians(71.0) / 2.0) * np.diff(s)).all()
    assert np.linalg.norm(tangents, axis=1) == pytest.approx(np.ones(len(s)), abs=1e-12)
    assert points[0] == pytest.approx(points[-1], abs=1e-12)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: circular_profile(10.0, 5.0), "must cut the circle"),
        (lambda: circular_profile(-1.0, 0.0), "positive"),
        (lambda: horseshoe_profile(8.0, math.nan), "positive"),
        (lambda: two_radius_profile(0.45, 1.57, 4.79, 1.5, 5.212), "do not touch"),
        (lambda: two_radius_profile(0.45, 1.57, 4.79, 1.213, 4.79), "one circle"),
        (lambda: two_radius_profile(0.45, 5.0, 4.79, 1.213, 5.212), "must cut the wall circle"),
    ],
)
def test_bad_profile_parameters(call, match):
    with pytest.raises(InputError, match=match):
        call()


def test_profile_must_be_closed_and_run_the_right_way():
    square = [(-1.0, 0.0), (-1.0, 2.0), (1.0, 2.0), (1.0, 0.0)]
    segments = tuple(line(square[k], square[(k + 1) % 4]) for k in range(4))
    assert Profile("square", segments).area_m2 == pytest.approx(4.0)
    with pytest.raises(InputError, match="closed"):
        Profile("open", segments[:-1])
    reverse = tuple(line(s.end, s.start) for s in reversed(segments))
    with pytest.raises(InputError, match="signed area"):
        Profile("reversed", reverse)


def test_every_public_name_of_the_package_resolves():
    from sprayarm import tunnel

    for name in tunnel.__all__:
        assert getattr(tunnel, name) is not None, name
    with pytest.raises(AttributeError):
        tunnel.no_such_name  # noqa: B018
