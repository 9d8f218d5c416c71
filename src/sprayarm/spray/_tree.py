"""A bounding-sphere tree over the cell centres: the acceleration structure of the kernels.

A complete binary tree in heap order (children of node k are 2k + 1 and 2k + 2, the
leaves are the last half), built by median splits along the widest axis of each node's
centres, so that every leaf holds at most `leaf_size` cells. Node k covers the cells
order[start_k:end_k] and carries a sphere (centre, radius) holding all of their centres
(radius -1: an empty node). A query descends only into spheres that touch the cut-off
cone of the jet, so a step touches the cells of its footprint and a few leaves around it,
wherever the wall is and whatever its shape.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np
from numpy.typing import NDArray

from sprayarm._jit import njit_on_first_call
from sprayarm.robot.kernels import IN2

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

I1 = nb.int64[::1]
I2 = nb.int64[:, ::1]
F2 = nb.float64[:, ::1]
#: sphere radii are widened by this (relative and [m]) so that rounding never drops a cell
RADIUS_MARGIN = 1e-9


class Tree(NamedTuple):
    """The tree of `build_tree` (arrays read-only)."""

    order: IntArray  # (M,) cell index of each tree position
    ranges: IntArray  # (N, 2) start and end of each node in `order`
    spheres: FloatArray  # (N, 4) centre [m] and radius [m] of each node; -1: empty
    depth: int  # leaves are at this depth (N = 2^(depth + 1) - 1)


def tree_depth(count: int, leaf_size: int) -> int:
    """The smallest depth whose leaves hold at most leaf_size of count cells."""
    depth = 0
    while -(-count // (1 << depth)) > leaf_size:
        depth += 1
    return depth


@nb.njit(cache=True, inline="always")
def _key(centres, order, i, axis):  # type: ignore[no-untyped-def]
    return centres[order[i], axis]


@nb.njit(cache=True, inline="always")
def _select(centres, order, axis, start, end, middle):  # type: ignore[no-untyped-def]
    """Reorder order[start:end] so that the keys before `middle` are <= the key at
    `middle` <= the keys after it (Hoare's selection)."""
    low = start
    high = end - 1
    while high > low:
        a = _key(centres, order, low, axis)
        b = _key(centres, order, (low + high) // 2, axis)
        c = _key(centres, order, high, axis)
        pivot = max(min(a, b), min(max(a, b), c))  # median of three
        i = low
        j = high
        while i <= j:
            while _key(centres, order, i, axis) < pivot:
                i += 1
            while _key(centres, order, j, axis) > pivot:
                j -= 1
            if i <= j:
                order[i], order[j] = order[j], order[i]
                i += 1
                j -= 1
        if middle <= j:
            high = j
        elif middle >= i:
            low = i
        else:
            break


@njit_on_first_call(nb.void(IN2, I1, I2, F2), live=True)
def _build_kernel(centres, order, ranges, spheres):  # type: ignore[no-untyped-def]
    nodes = ranges.shape[0]
    first_leaf = (nodes - 1) // 2
    ranges[0, 0] = 0
    ranges[0, 1] = centres.shape[0]
    for k in range(nodes):
        start = ranges[k, 0]
        end = ranges[k, 1]
        middle = (start + end) // 2
        if end > start:
            low = np.full(3, np.inf)
            high = np.full(3, -np.inf)
            for i in range(start, end):
                for a in range(3):
                    value = centres[order[i], a]
                    low[a] = min(low[a], value)
                    high[a] = max(high[a], value)
            radius2 = 0.0
            for a in range(3):
                spheres[k, a] = 0.5 * (low[a] + high[a])
            for i in range(start, end):
                total = 0.0
                for a in range(3):
                    offset = centres[order[i], a] - spheres[k, a]
                    total += offset * offset
                radius2 = max(radius2, total)
            radius = np.sqrt(radius2)
            spheres[k, 3] = radius * (1.0 + RADIUS_MARGIN) + RADIUS_MARGIN
            if k < first_leaf and end - start > 1:
                axis = 0
                for a in range(1, 3):
                    if high[a] - low[a] > high[axis] - low[axis]:
                        axis = a
                _select(centres, order, axis, start, end, middle)
        else:
            for a in range(3):
                spheres[k, a] = 0.0
            spheres[k, 3] = -1.0
        if k < first_leaf:
            ranges[2 * k + 1, 0] = start
            ranges[2 * k + 1, 1] = middle
            ranges[2 * k + 2, 0] = middle
            ranges[2 * k + 2, 1] = end


def build_tree(centres: FloatArray, *, leaf_size: int = 16) -> Tree:
    """The tree over centres (M, 3) [m] (finite, checked by the caller)."""
    depth = tree_depth(len(centres), leaf_size)
    nodes = (1 << (depth + 1)) - 1
    order = np.arange(len(centres), dtype=np.int64)
    ranges = np.zeros((nodes, 2), dtype=np.int64)
    spheres = np.zeros((nodes, 4))
    _build_kernel(np.ascontiguousarray(centres, dtype=np.float64), order, ranges, spheres)
    for array in (order, ranges, spheres):
        array.setflags(write=False)
    return Tree(order, ranges, spheres, depth)
