"""Bad point-cloud and stream files give a named error (PointCloudError, StreamError),
never a bare Python exception: a duplicate PLY property, an over-long CSV field, a
directory, an empty file, binary garbage."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sprayarm.errors import PointCloudError, StreamError
from sprayarm.io import PointCloud, read_csv, read_las, read_ply, write_ply
from sprayarm.io.streams import read_stream

READERS: dict[str, Callable[[Path], Any]] = {".las": read_las, ".ply": read_ply, ".csv": read_csv}
STREAM_HEADER = "time_s,vx,vy,vz,wx,wy,wz\n"
CSV_FIELD_LIMIT = 131_072  # the csv module's default field size limit [characters]


def ply_with(properties: list[str], count: int = 1) -> bytes:
    lines = ["ply", "format binary_little_endian 1.0", f"element vertex {count}"]
    lines += [f"property float {name}" for name in properties]
    return ("\n".join([*lines, "end_header"]) + "\n").encode() + bytes(4 * len(properties) * count)


def test_ply_with_a_duplicate_property_names_the_file_and_line(tmp_path: Path) -> None:
    file = tmp_path / "dup.ply"
    file.write_bytes(ply_with(["x", "y", "y", "z"]))
    with pytest.raises(PointCloudError, match=r"dup\.ply: header line 6: vertex property 'y' appears twice"):
        read_ply(file)


def test_ply_without_vertex_properties_is_refused(tmp_path: Path) -> None:
    file = tmp_path / "none.ply"
    file.write_bytes(ply_with([], count=3))
    with pytest.raises(PointCloudError, match=r"none\.ply: vertex properties \['x', 'y', 'z'\] are missing"):
        read_ply(file)


def test_ply_face_with_a_vertex_index_out_of_range_is_refused(tmp_path: Path) -> None:
    file = tmp_path / "mesh.ply"
    vertices = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    write_ply(file, PointCloud(vertices), faces=np.array([[0, 1, 2]]))
    data = bytearray(file.read_bytes())
    data[-4:] = np.int32(7).tobytes()  # the last corner of the one face
    file.write_bytes(bytes(data))
    with pytest.raises(PointCloudError, match=r"mesh\.ply: face 0 .* vertex 7.*3 vertices"):
        read_ply(file)


def test_csv_field_over_the_csv_limit_names_the_file_and_line(tmp_path: Path) -> None:
    file = tmp_path / "long.csv"
    file.write_text("x_m,y_m,z_m\n1,2,3\n" + "1" * (CSV_FIELD_LIMIT + 10) + ",2,3\n")
    with pytest.raises(PointCloudError, match=r"long\.csv: line 3: .*field .*131072"):
        read_csv(file)


def test_stream_field_over_the_csv_limit_names_the_file_and_line(tmp_path: Path) -> None:
    file = tmp_path / "long.csv"
    file.write_text(STREAM_HEADER + "0,0,0,0,0,0,0\n" + "1" * (CSV_FIELD_LIMIT + 10) + ",0,0,0,0,0,0\n")
    with pytest.raises(StreamError, match=r"long\.csv: line 3: .*field .*131072"):
        read_stream(file)


@pytest.mark.parametrize("suffix", list(READERS))
def test_a_directory_is_named_as_one(tmp_path: Path, suffix: str) -> None:
    folder = tmp_path / f"scan{suffix}"
    folder.mkdir()
    with pytest.raises(PointCloudError, match=rf"scan\{suffix}: is a directory"):
        READERS[suffix](folder)


@pytest.mark.parametrize("suffix", list(READERS))
def test_an_empty_file_is_named_as_one(tmp_path: Path, suffix: str) -> None:
    file = tmp_path / f"scan{suffix}"
    file.write_bytes(b"")
    with pytest.raises(PointCloudError, match=rf"scan\{suffix}: empty file"):
        READERS[suffix](file)


@pytest.mark.parametrize("suffix", list(READERS))
def test_binary_garbage_is_refused_with_the_file_named(tmp_path: Path, suffix: str) -> None:
    file = tmp_path / f"scan{suffix}"
    file.write_bytes(np.random.default_rng(11).bytes(4096))
    with pytest.raises(PointCloudError, match=rf"scan\{suffix}: "):
        READERS[suffix](file)


def test_csv_with_nul_bytes_is_refused(tmp_path: Path) -> None:
    file = tmp_path / "nul.csv"
    file.write_bytes(b"x_m,y_m,z_m\n1,2,3\n1,\0\0,3\n")
    with pytest.raises(PointCloudError, match=r"nul\.csv: line 3"):
        read_csv(file)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "is a directory"),
        (b"", "line 1: the header must be"),
        (bytes(range(256)) * 8, "cannot be read"),
        (STREAM_HEADER.encode() + b"0,0,0,\0,0,0,0\n", "line 2"),
    ],
)
def test_bad_stream_files_are_named(tmp_path: Path, content: bytes | None, message: str) -> None:
    path = tmp_path / "stream.csv"
    if content is None:
        path.mkdir()
    else:
        path.write_bytes(content)
    with pytest.raises(StreamError, match=rf"stream\.csv: {message}"):
        read_stream(path)
