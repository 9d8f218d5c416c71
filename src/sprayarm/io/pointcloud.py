"""Point clouds in frame O and their files: LAS 1.4 (laspy), PLY (trimesh) and CSV.

A `PointCloud` holds points (N, 3) [m] in frame O and optional per-point fields. A point
with a non-finite coordinate is invalid (a scanner dropout); no file format here stores
it, so the writers drop such points and say how many in their `WriteResult`. A NaN
thickness means "no data": it is never written as 0 or as a sentinel value. LAS and PLY
carry a `has_thickness` flag (uint8) next to `thickness_mm` (0 where the flag is 0); CSV
leaves the field empty. The readers give NaN back for those points.

LAS files follow LAS 1.4 R15 (ASPRS) for point format 6: the coordinate reference system
is an OGC WKT record (user id LASF_Projection, record id 2112) with the WKT bit of the
global encoding set; by default FRAME_O_WKT, the local engineering system of frame O, or
a site system given as WKT. Every point is a single return (return number = number of
returns = 1).

Every reader checks the file before it trusts it: it is a file and not empty, the point
count of the header matches the data (truncated, or more points than announced), every
coordinate is finite, the units are metres (CSV header names end in `_m`, LAS scale
within SCALE_RANGE_M) and the points lie within BOUND_M of O. A bad file raises
`PointCloudError` naming the file, the problem and the offending value, row or line;
never a bare Python exception.

Precision: LAS stores coordinates as integers at LAS_SCALE_M (0.1 mm); PLY as written by
trimesh stores float32 (within +-1 km of O about 0.03 mm); thickness is float32 in mm.
"""

from __future__ import annotations

import csv
import math
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError, PointCloudError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

#: LAS coordinate resolution [m] (0.1 mm).
LAS_SCALE_M = 1e-4
#: LAS scales accepted by the reader [m]: 1 um to 1 cm. Anything else is not a file in metres.
SCALE_RANGE_M = (1e-6, 1e-2)
#: Largest |coordinate| accepted by the readers and writers [m].
BOUND_M = 1000.0
#: Column names of the CSV format.
CSV_HEADER = ("x_m", "y_m", "z_m", "thickness_mm")
#: The coordinate reference system of frame O as OGC WKT (OGC 01-009 section 7, the WKT
#: that LAS 1.4 names): a local engineering system on the vehicle, x along the tunnel
#: axis, y left, z up, in metres. Written into every LAS file unless a site CRS is given.
FRAME_O_WKT = (
    'LOCAL_CS["sprayarm frame O of the vehicle",'
    'LOCAL_DATUM["frame O: x along the tunnel axis, y left, z up",32767],'
    'UNIT["metre",1,AUTHORITY["EPSG","9001"]],'
    'AXIS["x (along the tunnel axis)",OTHER],AXIS["y (left)",OTHER],AXIS["z (up)",UP]]'
)
#: The first keywords of a coordinate system in WKT: OGC 01-009 (WKT1, as LAS 1.4 names
#: it) and ISO 19162 (WKT2, as PROJ and laspy write it).
WKT_KEYWORDS = (
    "PROJCS", "GEOGCS", "GEOCCS", "VERT_CS", "COMPD_CS", "LOCAL_CS", "FITTED_CS",
    "PROJCRS", "PROJECTEDCRS", "GEOGCRS", "GEOGRAPHICCRS", "GEODCRS", "GEODETICCRS", "VERTCRS",
    "VERTICALCRS", "COMPOUNDCRS", "ENGCRS", "ENGINEERINGCRS", "BOUNDCRS", "DERIVEDPROJCRS",
)  # fmt: skip
#: The LAS record of an OGC coordinate system WKT: (user id, record id).
LAS_WKT_RECORD = ("LASF_Projection", 2112)


def _optional(name: str, value: Any, count: int, dtype: type) -> NDArray[Any] | None:
    if value is None:
        return None
    array = np.asarray(value)
    if array.shape != (count,):
        raise InputError(f"{name}: shape {array.shape} is not valid; expected ({count},), one per point")
    if dtype is np.bool_:
        if array.dtype != np.bool_:
            raise InputError(f"{name}: dtype {array.dtype} is not valid; expected bool")
    elif dtype is np.int64:
        if array.dtype.kind not in "iu":
            raise InputError(f"{name}: dtype {array.dtype} is not valid; expected integers")
        if array.size and (array.min() < 0 or array.max() > np.iinfo(np.uint32).max):
            raise InputError(f"{name}: values outside [0, 2^32) in {array[:10].tolist()}")
    elif array.dtype.kind not in "biuf":
        raise InputError(f"{name}: dtype {array.dtype} is not valid; expected real numbers")
    out: NDArray[Any] = np.array(array, dtype=dtype)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class PointCloud:
    """N points in frame O with optional per-point fields (arrays read-only).

    points: Shape (N, 3), coordinates [m]; a row with a non-finite entry is an invalid
        point (not stored by any writer).
    thickness_m: Shape (N,) or None, layer thickness [m]; NaN = no data.
    scan_index: Shape (N,) or None, index of the scan (profile) a point belongs to, >= 0.
    beam_angle_rad: Shape (N,) or None, beam angle within the scanner fan [rad].
    valid: Shape (N,) or None, the scanner's validity flag of each return.
    crs_wkt: The coordinate reference system of the points as WKT, when a file said so
        (read_las); None: frame O (FRAME_O_WKT) or unknown.
    """

    points: FloatArray
    thickness_m: FloatArray | None = field(default=None)
    scan_index: IntArray | None = field(default=None)
    beam_angle_rad: FloatArray | None = field(default=None)
    valid: BoolArray | None = field(default=None)
    crs_wkt: str | None = field(default=None)

    def __post_init__(self) -> None:
        raw = np.asarray(self.points)
        if raw.ndim != 2 or raw.shape[1] != 3 or raw.dtype.kind not in "biuf":
            raise InputError(f"points: shape {raw.shape}, dtype {raw.dtype}; expected real numbers (N, 3)")
        points = np.array(raw, dtype=np.float64)
        points.setflags(write=False)
        count = len(points)
        object.__setattr__(self, "points", points)
        thickness = _optional("thickness_m", self.thickness_m, count, np.float64)
        if thickness is not None and np.isinf(thickness).any():
            bad = np.flatnonzero(np.isinf(thickness))[:10].tolist()
            raise InputError(f"thickness_m: entries {bad} are infinite; use NaN for no data")
        object.__setattr__(self, "thickness_m", thickness)
        object.__setattr__(self, "scan_index", _optional("scan_index", self.scan_index, count, np.int64))
        beam = _optional("beam_angle_rad", self.beam_angle_rad, count, np.float64)
        object.__setattr__(self, "beam_angle_rad", beam)
        object.__setattr__(self, "valid", _optional("valid", self.valid, count, np.bool_))
        if self.crs_wkt is not None:
            check_wkt(self.crs_wkt, "crs_wkt")

    @property
    def count(self) -> int:
        """Number of points N (valid or not)."""
        return len(self.points)

    @property
    def finite(self) -> BoolArray:
        """Shape (N,): True where all three coordinates are finite (the points a file stores)."""
        return np.asarray(np.isfinite(self.points).all(axis=1), dtype=np.bool_)

    def subset(self, mask: BoolArray) -> PointCloud:
        """The points where `mask` (N,) is True, with their fields."""

        def pick(values: NDArray[Any] | None) -> NDArray[Any] | None:
            return None if values is None else values[mask]

        return PointCloud(
            points=self.points[mask],
            thickness_m=pick(self.thickness_m),
            scan_index=pick(self.scan_index),
            beam_angle_rad=pick(self.beam_angle_rad),
            valid=pick(self.valid),
            crs_wkt=self.crs_wkt,
        )


def check_wkt(text: object, name: str) -> str:
    """`text` if it is a coordinate system in WKT (one of WKT_KEYWORDS, then balanced
    brackets, no NUL, at most 65534 bytes of UTF-8 so that it fits a LAS record), else
    InputError naming `name` and the value."""

    def refuse(problem: str) -> InputError:
        shown = repr(text) if len(repr(text)) <= 80 else repr(text)[:77] + "..."
        return InputError(f"{name}: {shown} {problem}; expected a coordinate system as OGC WKT")

    if not isinstance(text, str):
        raise refuse(f"is a {type(text).__name__}, not a string")
    keyword = text.strip().split("[", 1)[0].strip().upper()
    if keyword not in WKT_KEYWORDS or not text.strip().endswith("]"):
        raise refuse(f"does not start with one of {', '.join(WKT_KEYWORDS[:7])} ... and end with ']'")
    if "\0" in text:
        raise refuse("holds a NUL character")
    depth, quoted = 0, False
    for char in text:
        if char == '"':
            quoted = not quoted
        elif not quoted and char in "[]":
            depth += 1 if char == "[" else -1
            if depth < 0:
                break
    if depth != 0 or quoted:
        raise refuse("has unbalanced brackets or quotes")
    try:
        size = len(text.encode("utf-8"))
    except UnicodeEncodeError:
        raise refuse("is not encodable as UTF-8") from None
    if size > 65534:
        raise refuse(f"is {size} bytes long; a LAS record holds at most 65534")
    return text


@dataclass(frozen=True)
class WriteResult:
    """What a writer stored: `written` points, `dropped_invalid` points with non-finite
    coordinates left out."""

    path: Path
    written: int
    dropped_invalid: int


def _check_bounds(file: object, points: FloatArray) -> None:
    """PointCloudError unless every coordinate is finite and within +-BOUND_M."""
    good = np.abs(points) <= BOUND_M
    if not good.all():
        row = int(np.flatnonzero(~good.all(axis=1))[0])
        what = "is not finite" if not np.isfinite(points[row]).all() else f"is beyond +-{BOUND_M:g} m of O"
        raise PointCloudError(
            file, f"point {row} = {points[row].tolist()} {what}; coordinates must be finite metres in frame O"
        )


def _prepare(path: str | os.PathLike[str], cloud: PointCloud) -> tuple[Path, PointCloud, int]:
    target = Path(path)
    keep = cloud.finite
    stored = cloud.subset(keep)
    _check_bounds(target, stored.points)
    return target, stored, int((~keep).sum())


def _thickness_fields(cloud: PointCloud) -> tuple[NDArray[np.float32], NDArray[np.uint8]] | None:
    """(thickness_mm float32 with 0 where there is no data, has_thickness uint8) or None."""
    if cloud.thickness_m is None:
        return None
    have = ~np.isnan(cloud.thickness_m)
    thickness_mm = np.where(have, cloud.thickness_m * 1000.0, 0.0).astype(np.float32)
    return thickness_mm, have.astype(np.uint8)


def _thickness_from(file: object, thickness_mm: NDArray[Any], flag: NDArray[Any]) -> FloatArray:
    thickness = np.asarray(thickness_mm, dtype=np.float64)
    have = np.asarray(flag) != 0
    bad = np.flatnonzero(have & ~np.isfinite(thickness))
    if bad.size:
        raise PointCloudError(file, f"point {int(bad[0])}: thickness_mm {thickness[bad[0]]!r} is not finite")
    return np.where(have, thickness / 1000.0, np.nan)


def _require_file(file: Path, expected: str) -> None:
    """PointCloudError unless `file` is a file that is not empty (`expected`: what it should hold)."""
    if file.is_dir():
        raise PointCloudError(file, f"is a directory; expected {expected}")
    if not file.is_file():
        raise PointCloudError(file, "no such file")
    if file.stat().st_size == 0:
        raise PointCloudError(file, f"empty file; expected {expected}")


# ---------------------------------------------------------------------------------- LAS


def write_las(path: str | os.PathLike[str], cloud: PointCloud, *, crs_wkt: str | None = None) -> WriteResult:
    """Write a LAS 1.4 file (point format 6), coordinates at LAS_SCALE_M with offsets at
    the middle of the data rounded to 1 m, every point a single return. Extra dimensions:
    thickness_mm (float32) and has_thickness (uint8), valid (uint8), scan_index (uint32),
    beam_angle_rad (float32), each only when the cloud has the field (LAS allows 32-byte
    descriptions).

    crs_wkt: The coordinate reference system of the points as OGC WKT (a site system);
        None: the cloud's own `crs_wkt`, else FRAME_O_WKT. Stored as the OGC coordinate
        system WKT record with the WKT bit of the global encoding set (LAS 1.4 requires
        both for point formats 6-10). A string that is not WKT raises InputError before
        anything is written.
    """
    import laspy  # type: ignore[import-untyped]
    from laspy.vlrs.known import WktCoordinateSystemVlr  # type: ignore[import-untyped]

    wkt = check_wkt(crs_wkt if crs_wkt is not None else cloud.crs_wkt or FRAME_O_WKT, "crs_wkt")
    target, stored, dropped = _prepare(path, cloud)
    las = laspy.create(point_format=6, file_version="1.4")
    las.header.vlrs.append(WktCoordinateSystemVlr(wkt))
    las.header.global_encoding.wkt = True
    extras: list[tuple[str, NDArray[Any], str]] = []
    fields = _thickness_fields(stored)
    if fields is not None:
        extras.append(("thickness_mm", fields[0], "layer thickness [mm], see flag"))
        extras.append(("has_thickness", fields[1], "1 thickness_mm is data, 0 none"))
    if stored.valid is not None:
        extras.append(("valid", stored.valid.astype(np.uint8), "scanner validity flag, 1 valid"))
    if stored.scan_index is not None:
        extras.append(("scan_index", stored.scan_index.astype(np.uint32), "index of the profile scan"))
    if stored.beam_angle_rad is not None:
        extras.append(
            ("beam_angle_rad", stored.beam_angle_rad.astype(np.float32), "beam angle in the fan [rad]")
        )
    if extras:
        las.add_extra_dims(
            [laspy.ExtraBytesParams(name, values.dtype, description=text) for name, values, text in extras]
        )
    points = stored.points
    middle = (points.min(axis=0) + points.max(axis=0)) / 2.0 if len(points) else np.zeros(3)
    las.header.scales = np.full(3, LAS_SCALE_M)
    las.header.offsets = np.round(middle)
    las.x, las.y, las.z = points[:, 0], points[:, 1], points[:, 2]
    las.return_number = np.ones(len(points), dtype=np.uint8)  # a scanner reading is one return
    las.number_of_returns = np.ones(len(points), dtype=np.uint8)
    for name, values, _ in extras:
        las[name] = values
    las.write(str(target))
    return WriteResult(path=target, written=len(points), dropped_invalid=dropped)


#: The public header block's fields checked before laspy reads a file (LAS 1.0-1.4).
_LAS_FIXED = struct.Struct("<4s2xH16xBB64x4xHIIBHI")  # signature .. legacy point count, 111 bytes
LAS_MAX_RECORD_BYTES = 1024
_WAVEFORM_INTERNAL = 0b10  # global encoding bit 1: waveform data packets in the file (LAS 1.3)


def _check_las_header(file: Path, size: int) -> None:
    """The header's sizes and counts against the file's size, before laspy sees it: a
    corrupt header must give an error, not make the reader allocate for its numbers."""
    with file.open("rb") as stream:
        head = stream.read(375)
    if len(head) < _LAS_FIXED.size or head[:4] != b"LASF":
        raise PointCloudError(file, "not a readable LAS header (no LASF signature)")
    fixed = _LAS_FIXED.unpack_from(head)
    _, encoding, major, minor, header_size, offset, vlrs, point_format, record, legacy = fixed
    problems = []
    if major != 1 or minor > 4:
        problems.append(f"version {major}.{minor} (1.0 to 1.4 are read)")
    if point_format & 0xC0:
        problems.append("compressed point data (LAZ); write it as plain LAS")
    if not 227 <= header_size <= min(size, 375 + 65535):
        problems.append(f"header size {header_size} bytes")
    if not header_size <= offset <= size:
        problems.append(f"offset to the point data {offset} (file of {size} bytes)")
    if vlrs * 54 > max(offset - header_size, 0):
        problems.append(f"{vlrs} variable-length records in {max(offset - header_size, 0)} bytes")
    if not 20 <= record <= LAS_MAX_RECORD_BYTES:
        problems.append(f"point record length {record} bytes")
    if problems:
        raise PointCloudError(file, "not a readable LAS header: " + "; ".join(problems))
    count, end = legacy, size  # the point data: from the offset to `end` (what follows, or the file's end)
    if minor >= 3 and header_size >= 235 and len(head) >= 235 and encoding & _WAVEFORM_INTERNAL:
        (waveform_start,) = struct.unpack_from("<Q", head, 227)
        if not offset <= waveform_start <= size:
            raise PointCloudError(file, f"not a readable LAS header: waveform data at byte {waveform_start}")
        end = min(end, waveform_start)
    if minor >= 4 and header_size >= 375 and len(head) >= 255:
        evlr_start, evlrs, count_64 = struct.unpack_from("<QIQ", head, 235)
        if evlrs and not (offset <= evlr_start <= size and evlrs * 60 <= size - evlr_start):
            raise PointCloudError(
                file, f"not a readable LAS header: {evlrs} extended records at byte {evlr_start}"
            )
        if evlrs:
            end = min(end, evlr_start)
        if count_64 and legacy and legacy != count_64:
            raise PointCloudError(
                file,
                f"the header's legacy point count {legacy} disagrees with its point count {count_64}"
                " (LAS 1.4: the legacy count is 0 or the same number)",
            )
        count = count_64 or legacy
    held, rest = divmod(end - offset, record)
    if count > held:
        raise PointCloudError(
            file,
            f"truncated: the header announces {count} points ({offset + count * record} bytes) but the file"
            f" has {size} bytes; the point data holds {held} points of {record} bytes",
        )
    if count != held or rest:
        more = f" and {rest} bytes more" if rest else ""
        raise PointCloudError(
            file,
            f"the header announces {count} points but the point data holds {held} points of {record}"
            f" bytes{more} (bytes {offset} to {end}); the header does not describe this file",
        )


def read_las(path: str | os.PathLike[str]) -> PointCloud:
    """Read a LAS file written by `write_las` (or any uncompressed LAS in metres)."""
    import laspy  # type: ignore[import-untyped]

    file = Path(path)
    _require_file(file, "a LAS file (signature LASF)")
    size = file.stat().st_size
    _check_las_header(file, size)
    try:
        with laspy.open(str(file)) as reader:
            header = reader.header
    except Exception as err:
        raise PointCloudError(file, f"not a readable LAS header ({err})") from err
    crs_wkt = _las_wkt(file, header)
    count = int(header.point_count)
    needed = int(header.offset_to_point_data) + count * int(header.point_format.size)
    if size < needed:
        raise PointCloudError(
            file,
            f"truncated: the header announces {count} points ({needed} bytes) but the file has {size} bytes",
        )
    scales = np.asarray(header.scales, dtype=float)
    low, high = SCALE_RANGE_M
    if not ((scales >= low) & (scales <= high)).all():
        raise PointCloudError(
            file,
            f"scale {scales.tolist()} is not a plausible resolution in metres; expected {low:g}..{high:g} m",
        )
    try:
        las = laspy.read(str(file))
    except Exception as err:
        raise PointCloudError(file, f"corrupt point data ({err})") from err
    points = np.column_stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)]).astype(np.float64)
    if len(points) != count:
        raise PointCloudError(file, f"the header announces {count} points, the data holds {len(points)}")
    _check_bounds(file, points)
    names = set(las.point_format.extra_dimension_names)
    for name in {"thickness_mm", "has_thickness", "scan_index", "beam_angle_rad", "valid"} & names:
        if np.asarray(las[name]).shape != (count,):
            raise PointCloudError(file, f"extra dimension {name!r} is not one number per point")
    thickness = None
    if "thickness_mm" in names:
        flag = np.asarray(las["has_thickness"]) if "has_thickness" in names else np.ones(count, np.uint8)
        thickness = _thickness_from(file, np.asarray(las["thickness_mm"]), flag)
    scan_index = None
    if "scan_index" in names:
        scan_index = np.asarray(las["scan_index"])
        if scan_index.dtype.kind not in "iu" or (scan_index.size and scan_index.min() < 0):
            raise PointCloudError(file, "extra dimension 'scan_index' is not a count >= 0 per point")
    return PointCloud(
        points=points,
        thickness_m=thickness,
        scan_index=None if scan_index is None else scan_index.astype(np.int64),
        beam_angle_rad=np.asarray(las["beam_angle_rad"], dtype=float) if "beam_angle_rad" in names else None,
        valid=np.asarray(las["valid"]) != 0 if "valid" in names else None,
        crs_wkt=crs_wkt,
    )


def _las_wkt(file: Path, header: Any) -> str | None:
    """The OGC coordinate system WKT of a LAS header (LAS_WKT_RECORD, in a VLR or an
    EVLR), None without one; PointCloudError when the record is not WKT."""
    records = [*header.vlrs, *(header.evlrs or [])]
    for record in records:
        if (record.user_id, record.record_id) != LAS_WKT_RECORD:
            continue
        text = getattr(record, "string", None)
        if text is None:
            text = bytes(getattr(record, "record_data", b"")).decode("utf-8", errors="replace")
        text = text.rstrip("\0")
        if not text.strip():
            return None  # an empty record: no coordinate system given
        try:
            return check_wkt(text, "the coordinate system record (LASF_Projection 2112)")
        except InputError as err:
            raise PointCloudError(file, str(err)) from None
    return None


# ---------------------------------------------------------------------------------- PLY

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip


def write_ply(path: str | os.PathLike[str], cloud: PointCloud, *, faces: Any = None) -> WriteResult:
    """Write a binary PLY through trimesh: a point cloud, or with `faces` (F, 3) vertex
    indices a wall mesh. Vertex properties: x, y, z (float32), thickness_mm (float32) and
    has_thickness (uint8) when the cloud has a thickness. With faces every point must be
    valid (dropping a vertex would renumber the faces)."""
    import trimesh

    if faces is not None and not cloud.finite.all():
        bad = np.flatnonzero(~cloud.finite)[:10].tolist()
        raise InputError(f"cloud: vertices {bad} are not finite; a mesh needs every vertex")
    target, stored, dropped = _prepare(path, cloud)
    triangles = np.zeros((0, 3), dtype=np.int64) if faces is None else np.asarray(faces)
    if triangles.ndim != 2 or triangles.shape[1] != 3 or triangles.dtype.kind not in "iu":
        raise InputError(f"faces: shape {triangles.shape}, dtype {triangles.dtype}; expected integers (F, 3)")
    if triangles.size and (triangles.min() < 0 or triangles.max() >= stored.count):
        raise InputError(f"faces: vertex indices outside [0, {stored.count})")
    mesh = trimesh.Trimesh(vertices=stored.points, faces=triangles, process=False)
    fields = _thickness_fields(stored)
    if fields is not None:
        mesh.vertex_attributes["thickness_mm"] = fields[0]
        mesh.vertex_attributes["has_thickness"] = fields[1]
    exported = mesh.export(file_type="ply", encoding="binary")
    target.write_bytes(exported if isinstance(exported, bytes) else str(exported).encode())
    return WriteResult(path=target, written=stored.count, dropped_invalid=dropped)


#: A PLY element of the header: (name, count, its property lines as (line number, words)).
_PlyElement = tuple[str, int, list[tuple[int, list[str]]]]


def _ply_header(file: Path, data: bytes) -> tuple[int, list[_PlyElement]]:
    """(length of the header in bytes, elements)."""
    end = data.find(b"end_header\n")
    if not data.startswith(b"ply\n") or end < 0:
        raise PointCloudError(file, "not a PLY file (no 'ply' magic or no 'end_header')")
    lines = data[:end].decode("ascii", errors="replace").splitlines()
    if "format binary_little_endian 1.0" not in lines:
        raise PointCloudError(
            file, f"format {lines[1:2]!r} is not supported; expected binary_little_endian 1.0"
        )
    elements: list[_PlyElement] = []
    for number, line in enumerate(lines, start=1):
        words = line.split()
        if words[:1] == ["element"]:
            if len(words) != 3 or not words[2].isdigit():
                raise PointCloudError(file, f"header line {number} {line!r} is not 'element <name> <count>'")
            elements.append((words[1], int(words[2]), []))
        elif words[:1] == ["property"]:
            if not elements:
                raise PointCloudError(file, f"header line {number}: property before any element")
            elements[-1][2].append((number, words[1:]))
    return end + len(b"end_header\n"), elements


def _ply_dtype(file: Path, properties: list[tuple[int, list[str]]]) -> np.dtype[Any]:
    fields: list[tuple[str, str]] = []
    first_line: dict[str, int] = {}
    for number, words in properties:
        if len(words) != 2 or words[0] not in _PLY_TYPES:
            raise PointCloudError(
                file, f"header line {number}: vertex property {' '.join(words)!r} is not a supported scalar"
            )
        name = words[1]
        if name in first_line:
            raise PointCloudError(
                file,
                f"header line {number}: vertex property {name!r} appears twice (first on line"
                f" {first_line[name]}); each property needs its own name",
            )
        first_line[name] = number
        fields.append((name, "<" + _PLY_TYPES[words[0]]))
    return np.dtype(fields)


def read_ply(path: str | os.PathLike[str]) -> PointCloud:
    """Read a binary little-endian PLY (a point cloud or a triangle mesh as written by
    `write_ply`; faces are checked, not returned) with its thickness_mm / has_thickness."""
    file = Path(path)
    _require_file(file, "a binary little-endian PLY file")
    data = file.read_bytes()
    start, elements = _ply_header(file, data)
    names = [element[0] for element in elements]
    if names[:1] != ["vertex"] or not set(names) <= {"vertex", "face"}:
        raise PointCloudError(file, f"elements {names} are not supported; expected vertex, then face")
    _, count, properties = elements[0]
    vertex_dtype = _ply_dtype(file, properties)
    missing = {"x", "y", "z"} - set(vertex_dtype.names or ())
    if missing:
        raise PointCloudError(file, f"vertex properties {sorted(missing)} are missing")
    face_bytes = 0
    if len(elements) > 1:
        _, faces, face_properties = elements[1]
        if faces and [words for _, words in face_properties] != [["list", "uchar", "int", "vertex_indices"]]:
            shown = [" ".join(words) for _, words in face_properties]
            raise PointCloudError(file, f"face properties {shown} are not supported")
        face_bytes = faces * (1 + 3 * 4)  # triangles: a uchar count of 3 and three int32
    needed = start + count * vertex_dtype.itemsize + face_bytes
    if len(data) != needed:
        raise PointCloudError(
            file,
            f"the header announces {count} vertices ({elements[1][1] if len(elements) > 1 else 0} faces),"
            f" {needed} bytes in all, but the file has {len(data)} bytes (truncated or wrong count)",
        )
    if face_bytes:
        triangle = np.dtype([("corners", "u1"), ("vertices", "<i4", (3,))])
        faces_read = np.frombuffer(data, dtype=triangle, offset=needed - face_bytes)
        corners = faces_read["corners"]
        if (corners != 3).any():
            raise PointCloudError(file, f"face {int(np.flatnonzero(corners != 3)[0])} is not a triangle")
        outside = (faces_read["vertices"] < 0) | (faces_read["vertices"] >= count)
        if outside.any():
            face, corner = (int(i) for i in np.argwhere(outside)[0])
            raise PointCloudError(
                file,
                f"face {face} names vertex {int(faces_read['vertices'][face, corner])}; the file has"
                f" {count} vertices",
            )
    vertices = np.frombuffer(data, dtype=vertex_dtype, count=count, offset=start)
    points = np.column_stack([vertices["x"], vertices["y"], vertices["z"]]).astype(np.float64)
    _check_bounds(file, points)
    thickness = None
    if "thickness_mm" in (vertex_dtype.names or ()):
        flag = vertices["has_thickness"] if "has_thickness" in (vertex_dtype.names or ()) else np.ones(count)
        thickness = _thickness_from(file, vertices["thickness_mm"], flag)
    return PointCloud(points=points, thickness_m=thickness)


# ---------------------------------------------------------------------------------- CSV


def write_csv(path: str | os.PathLike[str], cloud: PointCloud) -> WriteResult:
    """Write `x_m,y_m,z_m,thickness_mm`, one row per valid point; the thickness field is
    empty where there is no data (or where the cloud has no thickness at all)."""
    target, stored, dropped = _prepare(path, cloud)
    thickness = stored.thickness_m if stored.thickness_m is not None else np.full(stored.count, np.nan)
    with target.open("w", newline="", encoding="ascii") as stream:
        writer = csv.writer(stream, lineterminator="\n")
        writer.writerow(CSV_HEADER)
        for point, layer in zip(stored.points, thickness, strict=True):
            text = "" if math.isnan(layer) else repr(float(layer * 1000.0))
            writer.writerow([repr(float(point[0])), repr(float(point[1])), repr(float(point[2])), text])
    return WriteResult(path=target, written=stored.count, dropped_invalid=dropped)


def read_csv(path: str | os.PathLike[str]) -> PointCloud:
    """Read a CSV with the header `x_m,y_m,z_m[,thickness_mm]`; an empty thickness is no
    data (NaN). A header in other units (e.g. x_mm) is refused, not converted."""
    file = Path(path)
    _require_file(file, "the header " + ",".join(CSV_HEADER))
    rows: list[list[str]] = []
    with file.open(newline="", encoding="ascii", errors="replace") as stream:
        reader = csv.reader(stream)
        try:
            rows.extend(reader)
        except csv.Error as err:
            raise PointCloudError(
                file, f"line {reader.line_num}: {err}; expected numbers separated by commas"
            ) from None
    if not rows:
        raise PointCloudError(file, "empty file; expected the header " + ",".join(CSV_HEADER))
    header = [name.strip() for name in rows[0]]
    if tuple(header) not in (CSV_HEADER, CSV_HEADER[:3]):
        raise PointCloudError(
            file,
            f"header {','.join(header)!r} is not valid; expected {','.join(CSV_HEADER)!r}"
            " (coordinates in metres, names ending in _m; thickness in mm)",
        )
    width = len(header)
    values = np.empty((len(rows) - 1, width))
    for number, row in enumerate(rows[1:], start=2):
        if len(row) != width:
            raise PointCloudError(file, f"line {number} {row!r} has {len(row)} fields; expected {width}")
        try:
            values[number - 2] = [float(text) if text.strip() else math.nan for text in row]
        except ValueError:
            raise PointCloudError(file, f"line {number} {row!r} is not numeric") from None
    points = values[:, :3]
    bad = ~np.isfinite(points).all(axis=1)
    if bad.any():
        line = int(np.flatnonzero(bad)[0])
        raise PointCloudError(
            file, f"line {line + 2} {rows[line + 1]!r}: coordinates must be finite (empty or NaN is not)"
        )
    _check_bounds(file, points)
    thickness = None
    if width == 4:
        layer = values[:, 3]
        if np.isinf(layer).any():
            line = int(np.flatnonzero(np.isinf(layer))[0])
            raise PointCloudError(file, f"line {line + 2} {rows[line + 1]!r}: thickness is infinite")
        thickness = layer / 1000.0
    return PointCloud(points=points, thickness_m=thickness)
