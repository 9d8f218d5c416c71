"""Point-cloud files: round trips checked with laspy and trimesh themselves, and the
readers' refusal of truncated, corrupt, non-finite, out-of-bounds and wrong-unit files."""

from __future__ import annotations

from pathlib import Path

import laspy
import numpy as np
import pytest
import trimesh

from sprayarm.errors import InputError, PointCloudError
from sprayarm.io import (
    LAS_SCALE_M,
    PointCloud,
    read_csv,
    read_las,
    read_ply,
    write_csv,
    write_las,
    write_ply,
)


def sample_cloud(count: int = 200, seed: int = 7) -> PointCloud:
    rng = np.random.default_rng(seed)
    points = rng.uniform([-20.0, -6.0, -1.0], [40.0, 6.0, 7.0], size=(count, 3))
    points[[3, 50]] = np.nan  # scanner dropouts: invalid points
    points[60, 1] = np.inf
    thickness = rng.uniform(0.05, 0.15, count)
    thickness[[5, 6, 100]] = np.nan  # no data
    return PointCloud(
        points=points,
        thickness_m=thickness,
        scan_index=np.arange(count) // 10,
        beam_angle_rad=rng.uniform(-1.5, 1.5, count),
        valid=rng.random(count) > 0.1,
    )


def test_las_round_trip_with_laspy_and_reader(tmp_path: Path) -> None:
    cloud = sample_cloud()
    keep = cloud.finite
    result = write_las(tmp_path / "c.las", cloud)
    assert (result.written, result.dropped_invalid) == (197, 3)

    las = laspy.read(str(tmp_path / "c.las"))  # independent of our reader
    assert str(las.header.version) == "1.4"
    assert np.allclose(las.header.scales, LAS_SCALE_M)
    xyz = np.column_stack([las.x, las.y, las.z])
    assert np.abs(xyz - cloud.points[keep]).max() <= LAS_SCALE_M / 2 + 1e-9
    assert cloud.thickness_m is not None
    expected = cloud.thickness_m[keep]
    flag = np.asarray(las.has_thickness)
    assert np.array_equal(flag, ~np.isnan(expected))
    assert np.all(np.asarray(las.thickness_mm)[flag == 0] == 0.0)
    assert np.array_equal(
        np.asarray(las.thickness_mm)[flag == 1], (expected[flag == 1] * 1000).astype(np.float32)
    )
    names = {dim.name: dim for dim in las.point_format.extra_dimensions}
    assert "thickness" in (names["thickness_mm"].description or "")

    back = read_las(tmp_path / "c.las")
    assert np.abs(back.points - cloud.points[keep]).max() <= LAS_SCALE_M / 2 + 1e-9
    assert back.thickness_m is not None
    assert np.array_equal(np.isnan(back.thickness_m), np.isnan(expected))  # NaN back, never 0
    have = ~np.isnan(expected)
    assert np.allclose(back.thickness_m[have], expected[have], rtol=1e-6, atol=0)
    assert cloud.scan_index is not None and cloud.valid is not None and cloud.beam_angle_rad is not None
    assert np.array_equal(back.scan_index, cloud.scan_index[keep])  # type: ignore[arg-type]
    assert np.array_equal(back.valid, cloud.valid[keep])  # type: ignore[arg-type]
    assert np.allclose(back.beam_angle_rad, cloud.beam_angle_rad[keep], rtol=1e-6)  # type: ignore[arg-type]


def test_las_truncated_is_refused(tmp_path: Path) -> None:
    file = tmp_path / "c.las"
    write_las(file, sample_cloud())
    data = file.read_bytes()
    file.write_bytes(data[:-100])
    with pytest.raises(PointCloudError, match=r"c\.las: truncated: the header announces 197 points"):
        read_las(file)
    file.write_bytes(data[:200])  # the header itself cut
    with pytest.raises(PointCloudError, match=r"c\.las"):
        read_las(file)


def test_las_in_wrong_units_or_out_of_bounds_is_refused(tmp_path: Path) -> None:
    las = laspy.create(point_format=6, file_version="1.4")
    las.header.scales = [1.0, 1.0, 1.0]  # 1 m resolution: not a file in metres at mm detail
    las.header.offsets = [0.0, 0.0, 0.0]
    las.x, las.y, las.z = np.array([1.0, 2.0]), np.array([1.0, 2.0]), np.array([1.0, 2.0])
    las.write(str(tmp_path / "coarse.las"))
    with pytest.raises(PointCloudError, match="scale"):
        read_las(tmp_path / "coarse.las")
    far = tmp_path / "far.las"
    las.header.scales = [0.001] * 3
    las.x = np.array([1.0, 5000.0])
    las.write(str(far))
    with pytest.raises(PointCloudError, match=r"point 1 .* beyond \+-1000 m"):
        read_las(far)


def test_missing_file_is_named(tmp_path: Path) -> None:
    for reader in (read_las, read_ply, read_csv):
        with pytest.raises(PointCloudError, match=r"nothere.*no such file"):
            reader(tmp_path / "nothere")


def test_writer_refuses_out_of_bounds(tmp_path: Path) -> None:
    with pytest.raises(PointCloudError, match="beyond"):
        write_las(tmp_path / "x.las", PointCloud(points=np.array([[0.0, 0.0, 2000.0]])))


def test_ply_round_trip_with_trimesh_and_reader(tmp_path: Path) -> None:
    cloud = sample_cloud()
    keep = cloud.finite
    result = write_ply(tmp_path / "c.ply", cloud)
    assert (result.written, result.dropped_invalid) == (197, 3)
    loaded = trimesh.load(str(tmp_path / "c.ply"), process=False)
    float32_tolerance = 50.0 * np.finfo(np.float32).eps  # |x| <= 50 m
    assert np.abs(np.asarray(loaded.vertices) - cloud.points[keep]).max() <= float32_tolerance
    back = read_ply(tmp_path / "c.ply")
    assert np.abs(back.points - cloud.points[keep]).max() <= float32_tolerance
    assert cloud.thickness_m is not None and back.thickness_m is not None
    expected = cloud.thickness_m[keep]
    assert np.array_equal(np.isnan(back.thickness_m), np.isnan(expected))
    have = ~np.isnan(expected)
    assert np.allclose(back.thickness_m[have], expected[have], rtol=1e-6, atol=0)


def test_ply_wall_mesh_with_vertex_thickness(tmp_path: Path) -> None:
    vertices = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]])
    faces = np.array([[0, 1, 2], [1, 3, 2]])
    cloud = PointCloud(points=vertices, thickness_m=np.array([0.1, np.nan, 0.12, 0.08]))
    write_ply(tmp_path / "m.ply", cloud, faces=faces)
    mesh = trimesh.load(str(tmp_path / "m.ply"), process=False)
    assert np.array_equal(np.asarray(mesh.faces), faces)
    back = read_ply(tmp_path / "m.ply")
    assert back.thickness_m is not None
    assert np.isnan(back.thickness_m[1])
    assert np.allclose(back.thickness_m[[0, 2, 3]], [0.1, 0.12, 0.08], rtol=1e-6)
    with pytest.raises(InputError, match="not finite"):
        write_ply(tmp_path / "bad.ply", PointCloud(points=vertices * np.nan), faces=faces)


@pytest.mark.parametrize("announced", [150, 300])
def test_ply_wrong_vertex_count_in_header_is_refused(tmp_path: Path, announced: int) -> None:
    file = tmp_path / "c.ply"
    write_ply(file, sample_cloud())
    data = file.read_bytes().replace(b"element vertex 197\n", f"element vertex {announced}\n".encode(), 1)
    file.write_bytes(data)
    with pytest.raises(PointCloudError, match=rf"c\.ply: the header announces {announced} vertices"):
        read_ply(file)


def test_ply_truncated_is_refused(tmp_path: Path) -> None:
    file = tmp_path / "c.ply"
    write_ply(file, sample_cloud())
    file.write_bytes(file.read_bytes()[:-7])
    with pytest.raises(PointCloudError, match="truncated"):
        read_ply(file)


def test_ply_non_finite_vertex_is_refused(tmp_path: Path) -> None:
    file = tmp_path / "c.ply"
    write_ply(file, PointCloud(points=np.zeros((3, 3))))
    data = bytearray(file.read_bytes())
    start = data.index(b"end_header\n") + len(b"end_header\n")
    data[start + 12 + 4 : start + 12 + 8] = np.float32(np.nan).tobytes()  # vertex 1, y
    file.write_bytes(bytes(data))
    with pytest.raises(PointCloudError, match=r"point 1 .* not finite"):
        read_ply(file)


def test_csv_round_trip(tmp_path: Path) -> None:
    cloud = sample_cloud()
    keep = cloud.finite
    result = write_csv(tmp_path / "c.csv", cloud)
    assert result.dropped_invalid == 3
    lines = (tmp_path / "c.csv").read_text().splitlines()
    assert lines[0] == "x_m,y_m,z_m,thickness_mm"
    assert lines[6].endswith(",")  # point 5: no data, an empty field
    back = read_csv(tmp_path / "c.csv")
    assert np.array_equal(back.points, cloud.points[keep])
    assert cloud.thickness_m is not None and back.thickness_m is not None
    assert np.allclose(back.thickness_m, cloud.thickness_m[keep], rtol=1e-12, equal_nan=True)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("x_mm,y_mm,z_mm,thickness_mm\n1000,2000,3000,100\n", "header 'x_mm,y_mm,z_mm,thickness_mm'"),
        ("x_m,y_m,z_m,thickness_mm\n1,2,3,100\n1,nan,3,100\n", r"line 3 .*must be finite"),
        ("x_m,y_m,z_m,thickness_mm\n1,2,3,100\n1,,3,100\n", r"line 3 .*must be finite"),
        ("x_m,y_m,z_m,thickness_mm\n1,2,3,100\n1,2\n", r"line 3 .* has 2 fields; expected 4"),
        ("x_m,y_m,z_m,thickness_mm\n1,2,abc,100\n", r"line 2 .* not numeric"),
        ("x_m,y_m,z_m,thickness_mm\n1,2,3e4,100\n", r"beyond \+-1000 m"),
        ("x_m,y_m,z_m,thickness_mm\n1,2,3,inf\n", "thickness is infinite"),
        ("", "empty file"),
    ],
)
def test_csv_bad_files_are_refused(tmp_path: Path, text: str, message: str) -> None:
    file = tmp_path / "bad.csv"
    file.write_text(text)
    with pytest.raises(PointCloudError, match=message) as caught:
        read_csv(file)
    assert "bad.csv" in str(caught.value)
    assert isinstance(caught.value, InputError)


def test_point_cloud_validates_fields() -> None:
    with pytest.raises(InputError, match="points"):
        PointCloud(points=np.zeros((3, 2)))
    with pytest.raises(InputError, match="thickness_m: shape"):
        PointCloud(points=np.zeros((3, 3)), thickness_m=np.zeros(2))
    with pytest.raises(InputError, match="infinite"):
        PointCloud(points=np.zeros((1, 3)), thickness_m=np.array([np.inf]))


@pytest.mark.parametrize(
    ("offset", "fmt", "value", "message"),
    [
        (100, "<I", 2_000_000_000, "variable-length records"),  # number of VLRs
        (96, "<I", 4_000_000_000, "offset to the point data"),
        (105, "<H", 65_000, "point record length"),
        (247, "<Q", 10**15, "truncated"),  # LAS 1.4 point count
        (104, "<B", 0x86, "compressed"),  # the LAZ bit
        (24, "<B", 2, "version"),
    ],
)
def test_las_with_a_corrupt_header_field_is_refused_before_reading(
    tmp_path: Path, offset: int, fmt: str, value: int, message: str
) -> None:
    """A header whose counts or sizes do not fit the file raises PointCloudError naming
    the field; the reader never allocates for the announced numbers (a garbage VLR
    count once made the LAS library take 24 GB)."""
    import struct

    write_las(tmp_path / "c.las", sample_cloud())
    data = bytearray((tmp_path / "c.las").read_bytes())
    struct.pack_into(fmt, data, offset, value)
    (tmp_path / "bad.las").write_bytes(bytes(data))
    with pytest.raises(PointCloudError, match=message):
        read_las(tmp_path / "bad.las")


@pytest.mark.parametrize(("announced", "words"), [(100, "holds 197 points"), (0, "holds 197 points")])
def test_las_header_announcing_fewer_points_than_the_file_holds_is_refused(
    tmp_path: Path, announced: int, words: str
) -> None:
    """A header that claims fewer points than the point data holds was read in part (the
    layer came out of 100 of 197 points, without a word): refused, naming both counts."""
    import struct

    write_las(tmp_path / "c.las", sample_cloud())
    data = bytearray((tmp_path / "c.las").read_bytes())
    struct.pack_into("<Q", data, 247, announced)  # the LAS 1.4 point count
    (tmp_path / "bad.las").write_bytes(bytes(data))
    with pytest.raises(PointCloudError, match=rf"bad\.las: the header announces {announced} points.*{words}"):
        read_las(tmp_path / "bad.las")


def test_las_point_data_that_is_not_whole_records_is_refused(tmp_path: Path) -> None:
    write_las(tmp_path / "c.las", sample_cloud())
    data = (tmp_path / "c.las").read_bytes()
    (tmp_path / "bad.las").write_bytes(data + b"\0" * 7)  # 197 records and 7 bytes
    with pytest.raises(PointCloudError, match=r"bad\.las: the header announces 197 points.*7 bytes"):
        read_las(tmp_path / "bad.las")


def test_las_legacy_count_that_disagrees_is_refused(tmp_path: Path) -> None:
    import struct

    write_las(tmp_path / "c.las", sample_cloud())
    data = bytearray((tmp_path / "c.las").read_bytes())
    struct.pack_into("<I", data, 107, 50)  # legacy point count, neither 0 nor the 197 of the 1.4 count
    (tmp_path / "bad.las").write_bytes(bytes(data))
    with pytest.raises(PointCloudError, match=r"bad\.las: .*legacy point count 50.*197"):
        read_las(tmp_path / "bad.las")


def test_las_without_a_crs_from_another_writer_is_read(tmp_path: Path) -> None:
    las = laspy.create(point_format=6, file_version="1.4")
    las.header.scales = [0.001] * 3
    las.header.offsets = [0.0] * 3
    las.x, las.y, las.z = np.array([1.0, 2.0]), np.array([1.0, 2.0]), np.array([1.0, 2.0])
    las.write(str(tmp_path / "plain.las"))
    back = read_las(tmp_path / "plain.las")
    assert back.count == 2 and back.crs_wkt is None
