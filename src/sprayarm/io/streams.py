"""Recorded operator input streams: what the control unit received, one row a sample,

    time_s,vx,vy,vz,wx,wy,wz
    0.000,0,0,0,0,0,0
    0.020,0.5,0,0,0,0,0

the receiver's time of each sample [s] and the six normalised deflections in [-1, 1].
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import StreamError

FloatArray = NDArray[np.float64]
COLUMNS = ("time_s", "vx", "vy", "vz", "wx", "wy", "wz")


@dataclass(frozen=True)
class Stream:
    """Samples of a recorded stream: receiver times (N,) [s], deflections (N, 6)."""

    time_s: FloatArray
    deflections: FloatArray
    source: str


def read_stream(path: str | Path) -> Stream:
    """Read a stream CSV. Rows with non-finite or out-of-range deflections are kept (the
    Cartesian mode rejects them at run time, as it would on the machine); a bad header,
    a bad time, a non-number or a line the CSV reader cannot parse raise StreamError
    naming the line; a missing, unreadable or non-UTF-8 file raises StreamError too."""
    path = Path(path)
    if path.is_dir():
        raise StreamError(f"{path}: is a directory; expected a stream CSV file ({','.join(COLUMNS)})")
    rows: list[list[str]] = []
    try:
        with path.open(newline="", encoding="utf-8") as handle:
            reader = csv.reader(handle)
            try:
                rows.extend(reader)
            except csv.Error as err:
                raise StreamError(
                    f"{path}: line {reader.line_num}: {err}; expected numbers separated by commas"
                ) from None
    except FileNotFoundError:
        raise StreamError(f"{path}: the stream file does not exist") from None
    except (OSError, UnicodeDecodeError) as err:
        raise StreamError(f"{path}: cannot be read: {err}") from err
    if not rows or tuple(c.strip() for c in rows[0]) != COLUMNS:
        raise StreamError(f"{path}: line 1: the header must be {','.join(COLUMNS)}")
    times: list[float] = []
    values: list[list[float]] = []
    for number, row in enumerate(rows[1:], start=2):
        if len(row) != len(COLUMNS):
            raise StreamError(f"{path}: line {number}: {len(row)} fields, expected {len(COLUMNS)}")
        try:
            numbers = [float(v) for v in row]
        except ValueError:
            raise StreamError(f"{path}: line {number}: {row!r} holds a value that is not a number") from None
        if not math.isfinite(numbers[0]) or (times and numbers[0] <= times[-1]):
            raise StreamError(f"{path}: line {number}: time {row[0]!r} must be finite and increasing")
        times.append(numbers[0])
        values.append(numbers[1:])
    if len(times) < 2:
        raise StreamError(f"{path}: at least two samples are needed, found {len(times)}")
    return Stream(np.array(times), np.array(values), str(path))
