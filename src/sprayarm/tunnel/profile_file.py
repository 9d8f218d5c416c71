"""A custom tunnel profile from a CSV polyline.

Format: comment lines start with '#'; the first other line is the header naming the two
columns with their unit, `y_m,z_m` or `y_mm,z_mm` (frame O: y left, z up, the road at
z = 0, the tunnel axis at y = 0); then one point a line. The polyline is closed (its last
point joins its first; a repeated first point at the end is dropped) and may run either
way round. Checked: the header, two finite numbers a line within +-MAX_COORDINATE_M, at
least 3 distinct points, no zero-length segment, no self-intersection. Every error is a
ProfileFileError naming the file, the line and the value.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import ProfileFileError
from sprayarm.tunnel._curve import Profile, line

#: Column headers accepted and the factor to metres.
UNITS = {("y_m", "z_m"): 1.0, ("y_mm", "z_mm"): 1e-3}
#: Largest |y| or |z| accepted [m]: beyond any tunnel.
MAX_COORDINATE_M = 100.0


def _header(path: Path, number: int, text: str) -> float:
    names = tuple(part.strip().lower() for part in text.split(","))
    if names in UNITS:
        return UNITS[names]
    valid = " or ".join(",".join(key) for key in UNITS)
    raise ProfileFileError(path, number, text, f"expected the header {valid} (column names with their unit)")


def _point(path: Path, number: int, text: str, scale: float) -> tuple[float, float]:
    parts = [part.strip() for part in text.split(",")]
    if len(parts) != 2:
        raise ProfileFileError(path, number, text, f"expected 2 numbers y,z, found {len(parts)} fields")
    values = []
    for part in parts:
        try:
            value = float(part) * scale
        except ValueError:
            raise ProfileFileError(path, number, part, "not a number") from None
        if not math.isfinite(value):
            raise ProfileFileError(path, number, part, "not a finite number")
        if abs(value) > MAX_COORDINATE_M:
            raise ProfileFileError(path, number, part, f"beyond +-{MAX_COORDINATE_M:g} m")
        values.append(value)
    return values[0], values[1]


def _orientation(
    a: NDArray[np.float64], b: NDArray[np.float64], c: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Sign of the turn a -> b -> c for arrays of points (..., 2)."""
    turn = (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (
        c[..., 0] - a[..., 0]
    )
    return np.sign(turn)


def _on_box(a: NDArray[np.float64], b: NDArray[np.float64], p: NDArray[np.float64]) -> NDArray[np.bool_]:
    """p within the bounding box of segment a-b (for collinear points)."""
    low, high = np.minimum(a, b), np.maximum(a, b)
    return np.asarray(((p >= low) & (p <= high)).all(axis=-1))


def first_self_intersection(points: NDArray[np.float64]) -> tuple[int, int] | None:
    """(i, j), i < j, of the first two edges of the closed polygon (edge k from point k to
    k + 1) that cross or touch without being neighbours, or that fold back on each other
    as neighbours; None when the polygon is simple."""
    count = len(points)
    starts, ends = points, np.roll(points, -1, axis=0)
    for i in range(count):
        a, b = starts[i], ends[i]
        following = (i + 1) % count
        turn = (b - a) @ (ends[following] - starts[following])
        cross = _orientation(a, b, ends[following])
        if cross == 0.0 and turn < 0.0:
            return (i, following) if i < following else (following, i)
        j = np.arange(i + 2, count if i > 0 else count - 1)
        if len(j) == 0:
            continue
        c, d = starts[j], ends[j]
        o1, o2 = _orientation(a, b, c), _orientation(a, b, d)
        o3, o4 = _orientation(c, d, a[None]), _orientation(c, d, b[None])
        proper = (o1 * o2 < 0) & (o3 * o4 < 0)
        touching = (
            ((o1 == 0) & _on_box(a, b, c))
            | ((o2 == 0) & _on_box(a, b, d))
            | ((o3 == 0) & _on_box(c, d, a[None]))
            | ((o4 == 0) & _on_box(c, d, b[None]))
        )
        hits = np.flatnonzero(proper | touching)
        if len(hits):
            return i, int(j[hits[0]])
    return None


def load_profile_csv(path: str | Path, *, name: str | None = None) -> Profile:
    """Read a closed polyline profile (module docstring). The profile's name defaults to
    the file's stem."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ProfileFileError(path, 0, "", f"cannot read the file ({err})") from err
    scale: float | None = None
    points: list[tuple[float, float]] = []
    lines: list[int] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        stripped = raw.strip()
        if not stripped or stripped.startswith("#"):
            continue
        if scale is None:
            scale = _header(path, number, stripped)
            continue
        point = _point(path, number, stripped, scale)
        if points and point == points[-1]:
            raise ProfileFileError(
                path, number, stripped, f"repeats the point of line {lines[-1]} (a zero-length segment)"
            )
        points.append(point)
        lines.append(number)
    if scale is None:
        raise ProfileFileError(path, 1, "", "empty file: expected the header y_m,z_m and at least 3 points")
    if len(points) > 1 and points[-1] == points[0]:
        points.pop()
        lines.pop()
    if len(points) < 3:
        raise ProfileFileError(
            path,
            lines[-1] if lines else 1,
            str(len(points)),
            "too few points: a profile needs at least 3 distinct points",
        )
    array = np.array(points)
    crossing = first_self_intersection(array)
    if crossing is not None:
        i, j = crossing
        count = len(points)
        raise ProfileFileError(
            path,
            lines[j],
            f"{points[j]} -> {points[(j + 1) % count]}",
            f"the polyline intersects itself: the segment from line {lines[j]}"
            f" to line {lines[(j + 1) % count]}"
            f" crosses the segment from line {lines[i]} to line {lines[(i + 1) % count]}",
        )
    area = 0.5 * float(
        np.sum(array[:, 0] * np.roll(array[:, 1], -1) - np.roll(array[:, 0], -1) * array[:, 1])
    )
    if area > 0.0:  # the profile's orientation: negative signed area (see _curve.py)
        array = array[::-1]
    vertices = [(float(y), float(z)) for y, z in array]
    segments = tuple(line(vertices[k], vertices[(k + 1) % len(vertices)]) for k in range(len(vertices)))
    return Profile(name or path.stem, segments, str(path))
