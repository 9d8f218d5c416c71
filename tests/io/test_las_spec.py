"""The LAS files sprayarm writes, checked byte by byte against the rules of LAS 1.4 R15
(ASPRS): the public header block, the variable-length records, the coordinate reference
system as OGC WKT and the point records. The bytes are decoded here with struct, not by
the LAS library that wrote them."""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from sprayarm.errors import InputError
from sprayarm.io import PointCloud, read_las, write_las
from sprayarm.io.pointcloud import FRAME_O_WKT

HEADER_SIZE_14 = 375  # LAS 1.4: the public header block
VLR_HEADER = struct.Struct("<H16sHH32s")  # reserved, user id, record id, length after header, description
PDRF6_SIZE = 30  # point data record format 6 without extra bytes
WKT_BIT = 1 << 4
SITE_WKT = (
    'PROJCS["ETRS89 / UTM zone 32N",GEOGCS["ETRS89",DATUM["European_Terrestrial_Reference_System_1989",'
    'SPHEROID["GRS 1980",6378137,298.257222101,AUTHORITY["EPSG","7019"]],AUTHORITY["EPSG","6258"]],'
    'PRIMEM["Greenwich",0,AUTHORITY["EPSG","8901"]],UNIT["degree",0.0174532925199433,'
    'AUTHORITY["EPSG","9122"]],AUTHORITY["EPSG","4258"]],PROJECTION["Transverse_Mercator"],'
    'PARAMETER["latitude_of_origin",0],PARAMETER["central_meridian",9],PARAMETER["scale_factor",0.9996],'
    'PARAMETER["false_easting",500000],PARAMETER["false_northing",0],UNIT["metre",1,'
    'AUTHORITY["EPSG","9001"]],AXIS["Easting",EAST],AXIS["Northing",NORTH],AUTHORITY["EPSG","25832"]]'
)


@dataclass
class Vlr:
    user_id: str
    record_id: int
    payload: bytes


@dataclass
class LasFile:
    """The fields of a LAS 1.4 file, decoded from its bytes."""

    size: int
    version: tuple[int, int]
    global_encoding: int
    header_size: int
    offset_to_points: int
    point_format: int
    record_length: int
    legacy_count: int
    legacy_by_return: tuple[int, ...]
    scales: tuple[float, ...]
    offsets: tuple[float, ...]
    maxs: tuple[float, ...]
    mins: tuple[float, ...]
    waveform_start: int
    evlr_start: int
    evlr_count: int
    count: int
    by_return: tuple[int, ...]
    vlrs: list[Vlr]
    vlrs_end: int
    records: bytes


def decode(path: Path) -> LasFile:
    data = path.read_bytes()
    assert data[:4] == b"LASF"
    header_size, offset, vlr_count, point_format, record_length, legacy = struct.unpack_from(
        "<HIIBHI", data, 94
    )
    bounds = struct.unpack_from("<6d", data, 179)  # max x, min x, max y, min y, max z, min z
    vlrs, at = [], header_size
    for _ in range(vlr_count):
        _, user_id, record_id, length, _ = VLR_HEADER.unpack_from(data, at)
        start = at + VLR_HEADER.size
        vlrs.append(Vlr(user_id.rstrip(b"\0").decode("ascii"), record_id, data[start : start + length]))
        at = start + length
    waveform, evlr_start, evlr_count, count = struct.unpack_from("<QQIQ", data, 227)
    return LasFile(
        size=len(data),
        version=(data[24], data[25]),
        global_encoding=struct.unpack_from("<H", data, 6)[0],
        header_size=header_size,
        offset_to_points=offset,
        point_format=point_format,
        record_length=record_length,
        legacy_count=legacy,
        legacy_by_return=struct.unpack_from("<5I", data, 111),
        scales=struct.unpack_from("<3d", data, 131),
        offsets=struct.unpack_from("<3d", data, 155),
        maxs=bounds[0::2],
        mins=bounds[1::2],
        waveform_start=waveform,
        evlr_start=evlr_start,
        evlr_count=evlr_count,
        count=count,
        by_return=struct.unpack_from("<15Q", data, 255),
        vlrs=vlrs,
        vlrs_end=at,
        records=data[offset:],
    )


def check_las_14(path: Path, *, wkt: str = FRAME_O_WKT) -> LasFile:
    """Every rule of LAS 1.4 R15 that applies to a point format 6 file sprayarm writes."""
    las = decode(path)
    assert las.version == (1, 4)
    assert las.header_size == HEADER_SIZE_14
    assert las.point_format == 6  # no LAZ bits
    # global encoding: the CRS is WKT (required for formats 6-10); no waveform packets; bits 6-15 zero
    assert las.global_encoding & WKT_BIT
    assert las.global_encoding & 0b110 == 0
    assert las.global_encoding >> 6 == 0
    # the variable-length records end where the point data starts
    assert las.vlrs_end == las.offset_to_points
    crs = [v for v in las.vlrs if v.user_id == "LASF_Projection"]
    assert [v.record_id for v in crs] == [2112]  # OGC coordinate system WKT, no GeoTIFF keys
    payload = crs[0].payload
    assert payload.endswith(b"\0") and b"\0" not in payload[:-1]  # null-terminated
    assert payload[:-1].decode("utf-8") == wkt
    # the points: whole records from the offset to the end of the file (no EVLRs)
    assert las.record_length >= PDRF6_SIZE
    assert (las.evlr_count, las.waveform_start) == (0, 0)
    assert las.size == las.offset_to_points + las.count * las.record_length
    # legacy counts: a format 6 file keeps no legacy compatibility, so zero (or consistent)
    assert las.legacy_count in (0, las.count)
    assert las.legacy_by_return == (0,) * 5 or sum(las.legacy_by_return) == las.count
    records = np.frombuffer(las.records, dtype=np.uint8).reshape(las.count, las.record_length)
    return_number = records[:, 14] & 0x0F
    returns = records[:, 14] >> 4
    assert ((return_number >= 1) & (return_number <= 15)).all()
    assert ((returns >= 1) & (returns <= 15) & (return_number <= returns)).all()
    expected_by_return = np.bincount(return_number, minlength=16)[1:16]
    assert las.by_return == tuple(int(n) for n in expected_by_return)
    assert sum(las.by_return) == las.count
    # the bounding box of the header holds the stored coordinates
    xyz = np.frombuffer(records[:, :12].tobytes(), dtype="<i4").reshape(-1, 3)
    coordinates = xyz * np.array(las.scales) + np.array(las.offsets)
    if las.count:
        half_step = np.array(las.scales) / 2
        assert np.all(coordinates.min(axis=0) >= np.array(las.mins) - half_step)
        assert np.all(coordinates.max(axis=0) <= np.array(las.maxs) + half_step)
    return las


def cloud(count: int = 120, seed: int = 3) -> PointCloud:
    rng = np.random.default_rng(seed)
    points = rng.uniform([6.0, -5.0, 0.0], [9.0, 5.0, 7.0], size=(count, 3))
    points[[4, 40]] = np.nan
    thickness = rng.uniform(0.05, 0.15, count)
    thickness[7] = np.nan
    return PointCloud(points, thickness_m=thickness, scan_index=np.arange(count) // 12)


def test_write_las_follows_las_14_with_the_frame_o_crs(tmp_path: Path) -> None:
    file = tmp_path / "c.las"
    write_las(file, cloud())
    las = check_las_14(file)
    assert las.count == 118
    assert read_las(file).crs_wkt == FRAME_O_WKT


def test_frame_o_wkt_is_an_ogc_local_cs_in_metres() -> None:
    """OGC 01-009 section 7: LOCAL_CS["name", LOCAL_DATUM["name", type], UNIT, AXIS...],
    a local datum type within 10000..32767, three axes x, y, z; brackets balance."""
    text = FRAME_O_WKT
    assert text.startswith('LOCAL_CS["')
    assert 'UNIT["metre",1' in text
    datum = text.split("LOCAL_DATUM[", 1)[1].split("]", 1)[0]
    assert 10000 <= int(datum.rsplit(",", 1)[1]) <= 32767
    assert text.count("AXIS[") == 3 and text.endswith('AXIS["z (up)",UP]]')
    depth = 0
    for char in text.replace('"', "").strip():
        depth += {"[": 1, "]": -1}.get(char, 0)
        assert depth >= 0
    assert depth == 0
    assert text.isascii() and "\0" not in text


def test_empty_cloud_still_follows_las_14(tmp_path: Path) -> None:
    file = tmp_path / "empty.las"
    write_las(file, PointCloud(np.zeros((0, 3))))
    assert check_las_14(file).count == 0


def test_a_site_crs_goes_into_the_file_and_back(tmp_path: Path) -> None:
    file = tmp_path / "site.las"
    write_las(file, cloud(), crs_wkt=SITE_WKT)
    check_las_14(file, wkt=SITE_WKT)
    back = read_las(file)
    assert back.crs_wkt == SITE_WKT
    again = tmp_path / "again.las"  # a cloud read with its CRS keeps it when written again
    write_las(again, back)
    check_las_14(again, wkt=SITE_WKT)


@pytest.mark.parametrize(
    "bad", ["", "   ", "EPSG:25832", 'PROJCS["a",GEOGCS["b"]', 'LOCAL_CS["a"]\0', 'FOO["a"]', 25832]
)
def test_a_crs_that_is_not_wkt_is_refused(tmp_path: Path, bad: Any) -> None:
    with pytest.raises(InputError, match="crs_wkt"):
        write_las(tmp_path / "x.las", cloud(), crs_wkt=bad)
    assert not (tmp_path / "x.las").exists()


def scan(points: np.ndarray) -> SimpleNamespace:
    count = len(points)
    return SimpleNamespace(
        points=points, scan_index=np.arange(count) // 10, beam_angles_rad=np.linspace(-1.0, 1.0, count)
    )


def test_scan_files_of_an_area_run_follow_las_14(tmp_path: Path) -> None:
    """scan_before.las and scan_after.las of a run (a refused area: no layer, no run)."""
    from sprayarm.sim.output import write_area_run

    rng = np.random.default_rng(5)
    before = rng.uniform([6.0, -5.0, 0.0], [9.0, 5.0, 7.0], size=(80, 3))
    before[[3, 30]] = np.nan  # readings without a position
    area_run = SimpleNamespace(
        scan_before=scan(before), scan_after=scan(before[::2] - 0.05), summary={}, layer=None, run=None
    )
    files = write_area_run(area_run, tmp_path)  # type: ignore[arg-type]
    assert check_las_14(files["scan_before_las"]).count == 78
    assert check_las_14(files["scan_after_las"]).count == 39


def wall(radius_m: float, seed: int) -> PointCloud:
    """A wall of radius_m about the axis (y 0, z 2.2 m), stations 6.8-8.2 m, 1 mm noise."""
    rng = np.random.default_rng(seed)
    x, t = np.meshgrid(np.arange(6.8, 8.2, 0.02), np.arange(0.7, 1.3, 0.004), indexing="ij")
    r = radius_m + rng.normal(0.0, 0.001, x.shape)
    return PointCloud(np.column_stack([x.ravel(), (r * np.sin(t)).ravel(), (2.2 + r * np.cos(t)).ravel()]))


@pytest.mark.parametrize("site", [False, True])
def test_thickness_las_of_the_layer_command_follows_las_14(tmp_path: Path, site: bool) -> None:
    """`sprayarm layer` writes thickness.las in frame O, or in the CRS of the scan after
    when that file has one (its points are the scan after's)."""
    from sprayarm.sim.layer_files import measure_files
    from sprayarm.sim.output import write_layer_files
    from sprayarm.spray.layer import Selection, layer_grid

    area = Selection(7.0, 8.0, 0.8, 1.2)
    grid = layer_grid(area, cell_m=0.1, margin_m=0.1, centre_y_m=0.0, centre_z_m=2.2, radius_m=5.0)
    write_las(tmp_path / "before.las", wall(5.0, 1))
    write_las(tmp_path / "after.las", wall(4.9, 2), crs_wkt=SITE_WKT if site else None)
    measured = measure_files(tmp_path / "before.las", tmp_path / "after.las", area, grid, target_m=0.1)
    files = write_layer_files(measured, tmp_path / "out")
    las = check_las_14(files["thickness_las"], wkt=SITE_WKT if site else FRAME_O_WKT)
    assert las.count == wall(4.9, 2).count
