"""Fuzzing the file readers: random bytes, truncations and corrupted bytes of valid files.
Only PointCloudError (StreamError for streams) may come out, never another exception; a
truncated LAS or PLY file is always refused. Examples are bounded and derandomised."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sprayarm.errors import PointCloudError, StreamError
from sprayarm.io import PointCloud, read_csv, read_las, read_ply, write_csv, write_las, write_ply
from sprayarm.io.streams import read_stream

READERS: dict[str, Callable[[Path], Any]] = {".las": read_las, ".ply": read_ply, ".csv": read_csv}
FUZZ = settings(
    max_examples=120, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)


def valid_cloud() -> PointCloud:
    rng = np.random.default_rng(21)
    points = rng.uniform([6.0, -5.0, 0.0], [9.0, 5.0, 7.0], size=(40, 3))
    thickness = rng.uniform(0.05, 0.15, 40)
    thickness[3] = np.nan
    return PointCloud(
        points, thickness_m=thickness, scan_index=np.arange(40) // 8, valid=rng.random(40) > 0.2
    )


@pytest.fixture(scope="module")
def originals(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, bytes]]:
    folder = tmp_path_factory.mktemp("valid")
    cloud = valid_cloud()
    write_las(folder / "c.las", cloud)
    write_ply(folder / "c.ply", cloud)
    write_csv(folder / "c.csv", cloud)
    (folder / "s.csv").write_text(
        "time_s,vx,vy,vz,wx,wy,wz\n" + "".join(f"{0.02 * i:.2f},0.5,0,0,0,0,-0.25\n" for i in range(20))
    )
    yield {name: (folder / name).read_bytes() for name in ("c.las", "c.ply", "c.csv", "s.csv")}


@pytest.fixture(scope="module")
def scratch(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


def read_cloud(folder: Path, suffix: str, data: bytes) -> PointCloud | None:
    """The reader's cloud, or None when it refused the file with a PointCloudError; any
    other exception fails the test."""
    file = folder / f"f{suffix}"
    file.write_bytes(data)
    try:
        cloud = READERS[suffix](file)
    except PointCloudError as err:
        assert str(file) in str(err)
        return None
    assert isinstance(cloud, PointCloud)
    return cloud


@pytest.mark.parametrize("suffix", list(READERS))
@FUZZ
@given(data=st.binary(max_size=2048))
def test_random_bytes_give_a_cloud_or_a_point_cloud_error(scratch: Path, suffix: str, data: bytes) -> None:
    read_cloud(scratch, suffix, data)


@pytest.mark.parametrize("suffix", list(READERS))
@FUZZ
@given(
    prefix=st.sampled_from([b"LASF\x00\x00\x10\x00", b"ply\nformat binary_little_endian 1.0\n", b"x_m,"]),
    tail=st.binary(max_size=1024),
)
def test_a_right_magic_on_garbage_gives_a_point_cloud_error(
    scratch: Path, suffix: str, prefix: bytes, tail: bytes
) -> None:
    read_cloud(scratch, suffix, prefix + tail)


@pytest.mark.parametrize("suffix", list(READERS))
@FUZZ
@given(fraction=st.floats(min_value=0.0, max_value=1.0, exclude_max=True))
def test_a_truncated_file_is_refused(
    originals: dict[str, bytes], scratch: Path, suffix: str, fraction: float
) -> None:
    data = originals["c" + suffix]
    cloud = read_cloud(scratch, suffix, data[: int(fraction * len(data))])
    if suffix != ".csv":  # a CSV cut at a line end is a shorter valid CSV
        assert cloud is None


@pytest.mark.parametrize("suffix", list(READERS))
@FUZZ
@given(changes=st.lists(st.tuples(st.floats(0.0, 1.0, exclude_max=True), st.integers(0, 255)), max_size=8))
def test_corrupted_bytes_give_a_cloud_or_a_point_cloud_error(
    originals: dict[str, bytes], scratch: Path, suffix: str, changes: list[tuple[float, int]]
) -> None:
    data = bytearray(originals["c" + suffix])
    for where, value in changes:
        data[int(where * len(data))] = value
    read_cloud(scratch, suffix, bytes(data))


@FUZZ
@given(
    cut=st.floats(0.0, 1.0),
    changes=st.lists(st.tuples(st.floats(0.0, 1.0, exclude_max=True), st.integers(0, 255)), max_size=6),
    garbage=st.binary(max_size=256),
)
def test_a_damaged_stream_gives_a_stream_or_a_stream_error(
    originals: dict[str, bytes], scratch: Path, cut: float, changes: list[tuple[float, int]], garbage: bytes
) -> None:
    data = bytearray(originals["s.csv"])
    for where, value in changes:
        data[int(where * len(data))] = value
    file = scratch / "stream.csv"
    file.write_bytes(bytes(data[: int(cut * len(data))]) + garbage)
    try:
        read_stream(file)
    except StreamError as err:
        assert str(file) in str(err)


PLY_TYPES = ["float", "double", "uchar", "int", "short", "list uchar int", "float32", "half"]
PLY_NAMES = ["x", "y", "z", "thickness_mm", "has_thickness", "vertex_indices", "nx"]


@FUZZ
@given(
    properties=st.lists(st.tuples(st.sampled_from(PLY_TYPES), st.sampled_from(PLY_NAMES)), max_size=6),
    count=st.integers(0, 5),
    faces=st.none() | st.integers(0, 3),
    body=st.integers(0, 200),
)
def test_a_made_up_ply_header_gives_a_cloud_or_a_point_cloud_error(
    scratch: Path, properties: list[tuple[str, str]], count: int, faces: int | None, body: int
) -> None:
    """Headers built from real PLY words: duplicate, list, unknown and missing properties,
    face elements, any body length (a duplicate property once gave a bare ValueError)."""
    lines = ["ply", "format binary_little_endian 1.0", f"element vertex {count}"]
    lines += [f"property {kind} {name}" for kind, name in properties]
    if faces is not None:
        lines += [f"element face {faces}", "property list uchar int vertex_indices"]
    header = ("\n".join([*lines, "end_header"]) + "\n").encode()
    read_cloud(scratch, ".ply", header + bytes([3]) * body)


CSV_FIELDS = ["1", "-2.5", "", " ", "nan", "inf", "1e400", "x", '"', '"1,2"', "\0", "1" * 131_073]


@FUZZ
@given(
    header=st.sampled_from(["x_m,y_m,z_m", "x_m,y_m,z_m,thickness_mm", "x_mm,y_mm,z_mm", ""]),
    rows=st.lists(st.lists(st.sampled_from(CSV_FIELDS), min_size=1, max_size=5), max_size=4),
)
def test_a_made_up_csv_gives_a_cloud_or_a_point_cloud_error(
    scratch: Path, header: str, rows: list[list[str]]
) -> None:
    """CSVs built from troublesome fields: quotes, NUL, non-numbers, a field over the csv
    module's limit of 131 072 characters (which once gave a bare _csv.Error)."""
    text = header + "\n" + "".join(",".join(row) + "\n" for row in rows)
    read_cloud(scratch, ".csv", text.encode())


@FUZZ
@given(rows=st.lists(st.lists(st.sampled_from(CSV_FIELDS), min_size=1, max_size=8), max_size=4))
def test_a_made_up_stream_gives_a_stream_or_a_stream_error(scratch: Path, rows: list[list[str]]) -> None:
    file = scratch / "made_up_stream.csv"
    file.write_text("time_s,vx,vy,vz,wx,wy,wz\n" + "".join(",".join(row) + "\n" for row in rows))
    try:
        read_stream(file)
    except StreamError as err:
        assert str(file) in str(err)


LAS_FIELDS = [  # (offset, struct format) of the public header block's numbers, LAS 1.4
    (6, "<H"), (24, "<B"), (25, "<B"), (94, "<H"), (96, "<I"), (100, "<I"), (104, "<B"), (105, "<H"),
    (107, "<I"), (131, "<d"), (155, "<d"), (227, "<Q"), (235, "<Q"), (243, "<I"), (247, "<Q"),
    (375 + 20, "<H"),  # the first VLR's length after its header
]  # fmt: skip


@FUZZ
@given(
    fields=st.lists(
        st.tuples(st.sampled_from(LAS_FIELDS), st.integers(0, 2**64 - 1), st.sampled_from([0, 1, 2, 7])),
        min_size=1,
        max_size=3,
    )
)
def test_a_las_header_with_made_up_numbers_gives_a_cloud_or_a_point_cloud_error(
    originals: dict[str, bytes], scratch: Path, fields: list[tuple[tuple[int, str], int, int]]
) -> None:
    """Header numbers set to anything their field can hold (or small values near the
    right ones): only a cloud with as many points as the file holds, or PointCloudError."""
    import struct

    data = bytearray(originals["c.las"])
    for (offset, fmt), value, small in fields:
        size = struct.calcsize(fmt)
        if fmt == "<d":
            struct.pack_into(fmt, data, offset, [0.0, 1e-4, -1.0, float("nan")][small % 4])
        else:
            current = int.from_bytes(data[offset : offset + size], "little")
            choice = value % 2 ** (8 * size) if small == 7 else (current + small - 1) % 2 ** (8 * size)
            struct.pack_into(fmt, data, offset, choice)
    cloud = read_cloud(scratch, ".las", bytes(data))
    if cloud is not None:
        assert cloud.count == 40
