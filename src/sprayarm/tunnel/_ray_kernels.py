"""Compiled ray casting against a triangle mesh (Numba, cached); NumPy reference in
reference.py.

The ray-triangle test is Moller-Trumbore's barycentric test written in the watertight
form of Woop, Benthin and Wald (JCGT 2013): the triangle is moved into a frame sheared
along the ray, where the ray is the origin of a plane and each edge gives one 2D cross
product. A shared edge gives the two triangles the same cross product with opposite
signs, bit for bit, so a ray never slips between them. The sign of every cross product
is exact (_exact.py); a cross product that is exactly zero (the ray through an edge or a
vertex) is decided by a fixed rule: the point is moved by (eps, eps^2) in the sheared
plane (simulation of simplicity), so that it lies inside exactly one triangle of a
surface crossed there. A ray through a shared edge or vertex therefore hits one
triangle, once.

Triangles are given as rows of 9 numbers (their vertices); the uniform grid over them
(raycast.MeshIndex) lists the triangles overlapping each cell. Rays walk the grid cell
by cell (Amanatides and Woo) and stop at the first cell whose exit lies beyond the
closest hit found.

    grid (GRID_STRIDE):  origin (3), cell edge [m], cells along x, y, z
"""

from __future__ import annotations

import math
from typing import Any

import numba as nb

from sprayarm._jit import njit_on_first_call
from sprayarm.tunnel._exact import sign_of_products

I64 = nb.int64
F64 = nb.float64
F1 = nb.float64[::1]
I1 = nb.int64[::1]
IN1 = nb.types.Array(nb.float64, 1, "C", readonly=True)
IN2 = nb.types.Array(nb.float64, 2, "C", readonly=True)
INI1 = nb.types.Array(nb.int64, 1, "C", readonly=True)

OK = 0
BAD_SHAPE = 1
GRID_STRIDE = 7


@nb.njit(cache=True)
def _tie(py, qy, px, qx, orientation):  # type: ignore[no-untyped-def]
    """True when the point moved by (eps, eps^2) lies on the inner side (orientation) of
    an edge whose cross product cross(P, Q) is exactly 0."""
    if py != qy:
        return (1 if py > qy else -1) == orientation
    if qx != px:
        return (1 if qx > px else -1) == orientation
    return False


@nb.njit(cache=True)
def ray_setup(dx, dy, dz):  # type: ignore[no-untyped-def]
    """(kx, ky, kz, sx, sy, sz): the axes of the sheared frame and the shear."""
    ax, ay, az = abs(dx), abs(dy), abs(dz)
    kz = 0 if ax >= ay and ax >= az else (1 if ay >= az else 2)
    kx = (kz + 1) % 3
    ky = (kx + 1) % 3
    d = (dx, dy, dz)
    if d[kz] < 0.0:  # keep the winding
        kx, ky = ky, kx
    return kx, ky, kz, d[kx] / d[kz], d[ky] / d[kz], 1.0 / d[kz]


@nb.njit(cache=True, inline="always")
def hit_triangle(o, kx, ky, kz, sx, sy, sz, tri):  # type: ignore[no-untyped-def]
    """Distance t along the ray (in units of the direction's length) to the triangle
    tri (9,), NaN when the ray misses it or runs in its plane."""
    a = (tri[0] - o[0], tri[1] - o[1], tri[2] - o[2])
    b = (tri[3] - o[0], tri[4] - o[1], tri[5] - o[2])
    c = (tri[6] - o[0], tri[7] - o[1], tri[8] - o[2])
    ax, ay = a[kx] - sx * a[kz], a[ky] - sy * a[kz]
    bx, by = b[kx] - sx * b[kz], b[ky] - sy * b[kz]
    cx, cy = c[kx] - sx * c[kz], c[ky] - sy * c[kz]
    u, su = sign_of_products(cx, by, cy, bx)  # cross(C, B)
    v, sv = sign_of_products(ax, cy, ay, cx)  # cross(A, C)
    w, sw = sign_of_products(bx, ay, by, ax)  # cross(B, A)
    if (su < 0 or sv < 0 or sw < 0) and (su > 0 or sv > 0 or sw > 0):
        return math.nan
    orientation = su + sv + sw
    if orientation == 0:
        return math.nan
    orientation = 1 if orientation > 0 else -1
    if su == 0 and not _tie(cy, by, cx, bx, orientation):
        return math.nan
    if sv == 0 and not _tie(ay, cy, ax, cx, orientation):
        return math.nan
    if sw == 0 and not _tie(by, ay, bx, ax, orientation):
        return math.nan
    det = u + v + w
    if det != 0.0 and (det > 0.0) == (orientation > 0):
        return (u * sz * a[kz] + v * sz * b[kz] + w * sz * c[kz]) / det
    # a cross product so close to 0 that det lost its sign: t from the triangle's plane
    e1 = (b[0] - a[0], b[1] - a[1], b[2] - a[2])
    e2 = (c[0] - a[0], c[1] - a[1], c[2] - a[2])
    normal = (
        e1[1] * e2[2] - e1[2] * e2[1],
        e1[2] * e2[0] - e1[0] * e2[2],
        e1[0] * e2[1] - e1[1] * e2[0],
    )
    along = (normal[kx] * sx + normal[ky] * sy + normal[kz]) / sz  # normal . direction
    if along == 0.0:
        return math.nan
    return (normal[0] * a[0] + normal[1] * a[1] + normal[2] * a[2]) / along


@nb.njit(cache=True)
def _axis_start(origin, direction, t0, low, size, cells):  # type: ignore[no-untyped-def]
    """(cell, step, t of the next cell boundary, t across one cell) along one axis."""
    index = math.floor((origin + t0 * direction - low) / size)
    cell = min(max(index, 0), cells - 1)
    if direction > 0.0:
        return cell, 1, (low + (cell + 1) * size - origin) / direction, size / direction
    if direction < 0.0:
        return cell, -1, (low + cell * size - origin) / direction, -size / direction
    return cell, 0, math.inf, math.inf


@nb.njit(cache=True)
def _cast_grid(o, d, t_max, tris, grid, cell_start, cell_items):  # type: ignore[no-untyped-def]
    """(t, triangle) of the closest hit in (0, t_max); (inf, -1) for none."""
    kx, ky, kz, sx, sy, sz = ray_setup(d[0], d[1], d[2])
    size = grid[3]
    n = (int(grid[4]), int(grid[5]), int(grid[6]))
    t0, t1 = 0.0, t_max
    for axis in range(3):
        low = grid[axis]
        high = low + n[axis] * size
        if d[axis] == 0.0:
            if not low <= o[axis] <= high:
                return math.inf, -1
        else:
            ta, tb = (low - o[axis]) / d[axis], (high - o[axis]) / d[axis]
            t0 = max(t0, min(ta, tb))
            t1 = min(t1, max(ta, tb))
    if t0 > t1:
        return math.inf, -1
    nx, ny, nz = n
    cx, step_x, next_x, delta_x = _axis_start(o[0], d[0], t0, grid[0], size, nx)
    cy, step_y, next_y, delta_y = _axis_start(o[1], d[1], t0, grid[1], size, ny)
    cz, step_z, next_z, delta_z = _axis_start(o[2], d[2], t0, grid[2], size, nz)
    best, best_tri = math.inf, -1
    while True:
        flat = (cz * ny + cy) * nx + cx
        for k in range(cell_start[flat], cell_start[flat + 1]):
            tri = cell_items[k]
            t = hit_triangle(o, kx, ky, kz, sx, sy, sz, tris[tri])
            if 0.0 < t < best and t < t_max:
                best, best_tri = t, tri
        if next_x <= next_y and next_x <= next_z:
            if best <= next_x or next_x > t1:
                break
            cx += step_x
            next_x += delta_x
            if not 0 <= cx < nx:
                break
        elif next_y <= next_z:
            if best <= next_y or next_y > t1:
                break
            cy += step_y
            next_y += delta_y
            if not 0 <= cy < ny:
                break
        else:
            if best <= next_z or next_z > t1:
                break
            cz += step_z
            next_z += delta_z
            if not 0 <= cz < nz:
                break
    return best, best_tri


@nb.njit(cache=True)
def _cast_shapes_ok(origins, directions, tris, grid, t_out, tri_out):  # type: ignore[no-untyped-def]
    n = origins.shape[0]
    return (
        origins.shape[1] == 3
        and directions.shape[0] == n
        and directions.shape[1] == 3
        and t_out.shape[0] == n
        and tri_out.shape[0] == n
        and tris.shape[1] == 9
        and grid.shape[0] == GRID_STRIDE
    )


@njit_on_first_call(I64(IN2, IN2, F64, IN2, IN1, INI1, INI1, F1, I1), parallel=True, nogil=True)
def cast_kernel(origins, directions, t_max, tris, grid, cell_start, cell_items, t_out, tri_out):  # type: ignore[no-untyped-def]
    """Closest hit of N rays (origins, directions (N, 3)) in (0, t_max): t in units of
    each direction's length (inf for none) and the triangle index (-1 for none)."""
    if not _cast_shapes_ok(origins, directions, tris, grid, t_out, tri_out):
        return BAD_SHAPE
    for i in nb.prange(origins.shape[0]):
        t, tri = _cast_grid(origins[i], directions[i], t_max, tris, grid, cell_start, cell_items)
        t_out[i] = t
        tri_out[i] = tri
    return OK


@njit_on_first_call(I64(IN2, IN2, F64, IN2, IN1, INI1, INI1, F1, I1), live=True, nogil=True)
def cast_serial_kernel(origins, directions, t_max, tris, grid, cell_start, cell_items, t_out, tri_out):  # type: ignore[no-untyped-def]
    """cast_kernel on the calling thread alone, without the interpreter lock: for a
    thread beside a real-time loop (the live scanner), where a parallel launch would
    compete with the loop for the cores."""
    if not _cast_shapes_ok(origins, directions, tris, grid, t_out, tri_out):
        return BAD_SHAPE
    for i in range(origins.shape[0]):
        t, tri = _cast_grid(origins[i], directions[i], t_max, tris, grid, cell_start, cell_items)
        t_out[i] = t
        tri_out[i] = tri
    return OK


def _cast_all(origins, directions, t_max, tris, t_out, tri_out, count_out):  # type: ignore[no-untyped-def]
    """Every triangle tested (no grid): the closest hit as cast_kernel, and the number of
    triangles each ray crosses in (0, t_max). Compiled by cast_all_kernel."""
    n = origins.shape[0]
    if (
        origins.shape[1] != 3
        or directions.shape[0] != n
        or directions.shape[1] != 3
        or t_out.shape[0] != n
        or tri_out.shape[0] != n
        or count_out.shape[0] != n
        or tris.shape[1] != 9
    ):
        return BAD_SHAPE
    for i in nb.prange(n):
        o, d = origins[i], directions[i]
        kx, ky, kz, sx, sy, sz = ray_setup(d[0], d[1], d[2])
        best, best_tri, count = math.inf, -1, 0
        for tri in range(tris.shape[0]):
            t = hit_triangle(o, kx, ky, kz, sx, sy, sz, tris[tri])
            if 0.0 < t < t_max:
                count += 1
                if t < best:
                    best, best_tri = t, tri
        t_out[i] = best
        tri_out[i] = best_tri
        count_out[i] = count
    return OK


CAST_ALL_SIGNATURE = I64(IN2, IN2, F64, IN2, F1, I1, I1)
_CAST_ALL: list[Any] = []  # the compiled _cast_all, once it was needed


def cast_all_kernel(
    origins: Any, directions: Any, t_max: float, tris: Any, t_out: Any, tri_out: Any, count_out: Any
) -> int:
    """_cast_all compiled (explicit signature, cached, parallel) at its first call, not at
    import: only the checks of the grid use it (MeshIndex.cast_all), and a first run of the
    commands should not compile it."""
    if not _CAST_ALL:
        _CAST_ALL.append(nb.njit(CAST_ALL_SIGNATURE, cache=True, parallel=True, nogil=True)(_cast_all))
    return int(_CAST_ALL[0](origins, directions, t_max, tris, t_out, tri_out, count_out))
