"""Custom profiles from CSV polylines: what is accepted, and bad files rejected with the
file, the line and the value."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sprayarm import InputError
from sprayarm.errors import ProfileFileError
from sprayarm.tunnel import RockWall, load_profile_csv, t_profile

HORSESHOE = [(-4.0, 0.0), (-4.0, 3.0), (-2.0, 5.5), (0.0, 6.0), (2.0, 5.5), (4.0, 3.0), (4.0, 0.0)]


def _write(tmp_path, text, name="profile.csv"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def _csv(points, header="y_m,z_m", scale=1.0):
    return header + "\n" + "".join(f"{y * scale},{z * scale}\n" for y, z in points)


def _area(points):
    p = np.array(points)
    return 0.5 * abs(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))


def test_loads_a_polyline_in_either_direction_and_unit(tmp_path):
    forward = load_profile_csv(_write(tmp_path, _csv(HORSESHOE)))
    backward = load_profile_csv(_write(tmp_path, _csv(HORSESHOE[::-1]), "back.csv"))
    in_mm = load_profile_csv(_write(tmp_path, _csv(HORSESHOE, "y_mm, z_mm", 1000.0), "mm.csv"))
    for profile in (forward, backward, in_mm):
        assert profile.area_m2 == pytest.approx(_area(HORSESHOE), rel=1e-12)
        assert profile.width_at(0.0) == pytest.approx(8.0)
        assert len(profile.segments) == len(HORSESHOE)
    assert forward.name == "profile"
    assert forward.source.endswith("profile.csv")


def test_comments_blank_lines_and_a_repeated_first_point(tmp_path):
    text = "# scanned 2024\n\ny_m,z_m\n" + "".join(f"{y},{z}\n# note\n" for y, z in HORSESHOE) + "-4.0,0.0\n"
    profile = load_profile_csv(_write(tmp_path, text))
    assert len(profile.segments) == len(HORSESHOE)


def test_a_csv_of_a_t_profile_makes_the_same_wall(tmp_path):
    reference = t_profile("T10.5")
    points = reference.polyline(0.05)
    path = _write(tmp_path, "y_m,z_m\n" + "".join(f"{float(y)!r},{float(z)!r}\n" for y, z in points))
    profile = load_profile_csv(path, name="T10.5 polyline")
    assert profile.area_m2 == pytest.approx(reference.area_m2, rel=1e-4)
    wall = RockWall(profile, mesh_spacing_m=0.2)
    angles = np.linspace(-math.pi, math.pi, 50)
    exact = RockWall(reference, mesh_spacing_m=0.2, pole=wall.pole)
    assert wall.design_radius(angles) == pytest.approx(exact.design_radius(angles), abs=1e-3)


def _error(tmp_path, text) -> ProfileFileError:
    path = _write(tmp_path, text)
    with pytest.raises(ProfileFileError) as info:
        load_profile_csv(path)
    error = info.value
    assert isinstance(error, InputError)
    assert str(path) in str(error)
    assert error.file == str(path)
    return error


def test_missing_header(tmp_path):
    error = _error(tmp_path, "-4.0,0.0\n-4.0,3.0\n4.0,3.0\n")
    assert (error.line, error.value) == (1, "-4.0,0.0")
    assert "header y_m,z_m" in str(error)


def test_header_without_units(tmp_path):
    error = _error(tmp_path, "y,z\n-4.0,0.0\n-4.0,3.0\n4.0,3.0\n")
    assert (error.line, error.value) == (1, "y,z")


@pytest.mark.parametrize("bad", ["nan", "NaN", "inf", "-inf", "1e400"])
def test_not_finite_values_name_line_and_value(tmp_path, bad):
    error = _error(tmp_path, f"y_m,z_m\n-4.0,0.0\n-4.0,{bad}\n4.0,3.0\n4.0,0.0\n")
    assert (error.line, error.value) == (3, bad)
    assert "finite" in error.problem


def test_not_a_number(tmp_path):
    error = _error(tmp_path, "y_m,z_m\n-4.0,0.0\n-4.0,3.0m\n4.0,3.0\n")
    assert (error.line, error.value) == (3, "3.0m")


def test_wrong_number_of_fields(tmp_path):
    error = _error(tmp_path, "y_m,z_m\n-4.0,0.0\n-4.0,3.0,1.0\n4.0,3.0\n")
    assert error.line == 3 and "3 fields" in error.problem


def test_too_few_points(tmp_path):
    error = _error(tmp_path, "y_m,z_m\n-4.0,0.0\n4.0,3.0\n")
    assert error.line == 3 and "at least 3" in error.problem
    error = _error(tmp_path, "y_m,z_m\n-4.0,0.0\n4.0,3.0\n-4.0,0.0\n")  # closed: still 2 points
    assert "at least 3" in error.problem


def test_empty_file(tmp_path):
    error = _error(tmp_path, "# nothing\n")
    assert "empty" in error.problem


def test_beyond_the_coordinate_limit(tmp_path):
    error = _error(tmp_path, "y_m,z_m\n-4.0,0.0\n-4.0,300.0\n4.0,3.0\n")
    assert (error.line, error.value) == (3, "300.0")


def test_repeated_point(tmp_path):
    error = _error(tmp_path, "y_m,z_m\n-4.0,0.0\n-4.0,3.0\n-4.0,3.0\n4.0,3.0\n")
    assert error.line == 4 and "line 3" in error.problem


def test_self_intersection_names_both_segments(tmp_path):
    # a bow tie: the segment of lines 3-4 crosses the closing segment (line 5 to line 2)
    error = _error(tmp_path, "y_m,z_m\n-4.0,0.0\n4.0,5.0\n4.0,0.0\n-4.0,5.0\n")
    assert "intersects itself" in error.problem
    assert "line 2" in error.problem and "line 4" in error.problem


def test_touching_and_folding_back_count_as_self_intersection(tmp_path):
    touching = "y_m,z_m\n-4.0,0.0\n0.0,3.0\n4.0,0.0\n4.0,5.0\n0.0,3.0001\n-4.0,5.0\n"
    assert load_profile_csv(_write(tmp_path, touching)).area_m2 > 0.0  # 0.1 mm apart: fine
    error = _error(tmp_path, "y_m,z_m\n-4.0,0.0\n0.0,3.0\n4.0,0.0\n4.0,5.0\n0.0,3.0\n-4.0,5.0\n")
    assert "intersects itself" in error.problem
    error = _error(tmp_path, "y_m,z_m\n-4.0,0.0\n-4.0,3.0\n-4.0,1.0\n4.0,3.0\n")  # back down its own line
    assert "intersects itself" in error.problem
    error = _error(tmp_path, "y_m,z_m\n0.0,0.0\n1.0,0.0\n2.0,0.0\n")  # all on one line
    assert "intersects itself" in error.problem


def test_unreadable_file(tmp_path):
    with pytest.raises(ProfileFileError, match="cannot read"):
        load_profile_csv(tmp_path / "missing.csv")


def test_a_profile_the_pole_cannot_see_is_rejected_by_the_wall(tmp_path):
    # a C shape: the notch hides part of the wall from every pole
    c_shape = [(-4, 0), (-4, 6), (4, 6), (4, 4), (-2, 4), (-2, 2), (4, 2), (4, 0)]
    profile = load_profile_csv(_write(tmp_path, _csv(c_shape)))
    with pytest.raises(InputError, match="star-shaped"):
        RockWall(profile, pole=(-3.0, 3.0))
