"""A triangle mesh with a colour per vertex as binary glTF 2.0 (GLB) whose material is
unlit (KHR_materials_unlit): the browser draws its colours as they are, with no lighting
per pixel. The station draws the rock wall so, its shading baked into the colours
(scene.baked_face_colours): a software WebGL renderer spends most of a frame on the
pixels of the wall, which fills the view, and an unlit pixel is the cheapest.

    data = unlit_glb(vertices, faces, colours)   # bytes for viser's scene.add_glb
    mesh = read_glb(data)                        # the same arrays back (tests)

Layout (glTF 2.0 spec, "GLB File Format Specification"): a 12-byte header (magic
"glTF", version 2, total length), a JSON chunk padded with spaces and a BIN chunk padded
with zeros to 4 bytes. Positions and colours are float32 VEC3, indices uint32.
"""

from __future__ import annotations

import json
import struct
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError

_MAGIC = b"glTF"
_JSON, _BIN = b"JSON", b"BIN\0"
_FLOAT, _UINT = 5126, 5125  # glTF componentType
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963  # glTF bufferView target


class GlbMesh(NamedTuple):
    """A mesh read back from a GLB: vertices (V, 3) [m], faces (F, 3), colours (V, 3) in
    [0, 1], and whether its material is unlit."""

    vertices: NDArray[np.float32]
    faces: NDArray[np.uint32]
    colours: NDArray[np.float32]
    unlit: bool


def unlit_glb(vertices: Any, faces: Any, colours: Any) -> bytes:
    """The mesh as GLB bytes (module docstring): vertices (V, 3) [m], faces (F, 3) of
    vertex indices, colours (V, 3) in [0, 1] (clipped)."""
    positions = np.ascontiguousarray(vertices, dtype=np.float32)
    triangles = np.asarray(faces)
    paint = np.ascontiguousarray(np.clip(np.asarray(colours, dtype=np.float64), 0.0, 1.0), dtype=np.float32)
    if positions.ndim != 2 or positions.shape[1] != 3 or len(positions) == 0:
        raise InputError(f"vertices: shape {positions.shape}; expected (V, 3) with V >= 1")
    if triangles.ndim != 2 or triangles.shape[1] != 3 or len(triangles) == 0:
        raise InputError(f"faces: shape {triangles.shape}; expected (F, 3) with F >= 1")
    if paint.shape != positions.shape:
        raise InputError(f"colours: shape {paint.shape}; expected {positions.shape}, one per vertex")
    if not np.all(np.isfinite(positions)):
        raise InputError("vertices: not all finite")
    if triangles.min() < 0 or triangles.max() >= len(positions):
        raise InputError(
            f"faces: indices {triangles.min()}..{triangles.max()}; expected 0..{len(positions) - 1}"
        )
    indices = np.ascontiguousarray(triangles, dtype=np.uint32).reshape(-1)
    blobs = (positions.tobytes(), paint.tobytes(), indices.tobytes())
    views, offset = [], 0
    for blob, target in zip(blobs, (_ARRAY_BUFFER, _ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER), strict=True):
        views.append({"buffer": 0, "byteOffset": offset, "byteLength": len(blob), "target": target})
        offset += len(blob)  # each a multiple of 4 bytes: no padding between them
    document = {
        "asset": {"version": "2.0", "generator": "sprayarm.station.glb"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [
            {"primitives": [{"attributes": {"POSITION": 0, "COLOR_0": 1}, "indices": 2, "material": 0}]}
        ],
        "materials": [
            {
                "pbrMetallicRoughness": {"baseColorFactor": [1, 1, 1, 1], "metallicFactor": 0.0},
                "extensions": {"KHR_materials_unlit": {}},
            }
        ],
        "extensionsUsed": ["KHR_materials_unlit"],
        "accessors": [
            {
                "bufferView": 0,
                "componentType": _FLOAT,
                "count": len(positions),
                "type": "VEC3",
                "min": positions.min(axis=0).tolist(),
                "max": positions.max(axis=0).tolist(),
            },
            {"bufferView": 1, "componentType": _FLOAT, "count": len(paint), "type": "VEC3"},
            {"bufferView": 2, "componentType": _UINT, "count": len(indices), "type": "SCALAR"},
        ],
        "bufferViews": views,
        "buffers": [{"byteLength": offset}],
    }
    text = json.dumps(document, separators=(",", ":")).encode("utf-8")
    text += b" " * (-len(text) % 4)
    binary = b"".join(blobs)
    binary += b"\0" * (-len(binary) % 4)
    total = 12 + 8 + len(text) + 8 + len(binary)
    return b"".join(
        (
            struct.pack("<4sII", _MAGIC, 2, total),
            struct.pack("<I4s", len(text), _JSON),
            text,
            struct.pack("<I4s", len(binary), _BIN),
            binary,
        )
    )


def read_glb(data: bytes) -> GlbMesh:
    """The first primitive of a GLB written by unlit_glb (or any with float32 VEC3
    POSITION and COLOR_0 and uint32 indices); InputError for anything else."""
    if len(data) < 28:
        raise InputError(f"GLB: {len(data)} bytes; a GLB has at least 28")
    magic, version, total = struct.unpack_from("<4sII", data, 0)
    if magic != _MAGIC or version != 2 or total != len(data):
        raise InputError(
            f"GLB: header {magic!r} version {version} length {total}; expected b'glTF' 2 {len(data)}"
        )
    json_length, json_kind = struct.unpack_from("<I4s", data, 12)
    if json_kind != _JSON:
        raise InputError(f"GLB: first chunk {json_kind!r}; expected {_JSON!r}")
    document = json.loads(data[20 : 20 + json_length])
    bin_at = 20 + json_length
    bin_length, bin_kind = struct.unpack_from("<I4s", data, bin_at)
    if bin_kind != _BIN:
        raise InputError(f"GLB: second chunk {bin_kind!r}; expected {_BIN!r}")
    binary = data[bin_at + 8 : bin_at + 8 + bin_length]
    primitive = document["meshes"][0]["primitives"][0]

    def accessor(index: int, dtype: type, width: int) -> NDArray[Any]:
        spec = document["accessors"][index]
        view = document["bufferViews"][spec["bufferView"]]
        start = view.get("byteOffset", 0) + spec.get("byteOffset", 0)
        values: NDArray[Any] = np.frombuffer(binary, dtype=dtype, count=spec["count"] * width, offset=start)
        return values.reshape(-1, width) if width > 1 else values

    vertices = accessor(primitive["attributes"]["POSITION"], np.float32, 3)
    colours = accessor(primitive["attributes"]["COLOR_0"], np.float32, 3)
    faces = accessor(primitive["indices"], np.uint32, 1).reshape(-1, 3)
    material = document["materials"][primitive.get("material", 0)]
    unlit = "KHR_materials_unlit" in material.get("extensions", {})
    return GlbMesh(vertices.copy(), faces.copy(), colours.copy(), unlit)
