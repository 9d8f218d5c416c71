"""Small dense solvers for the compiled kernels (k <= about 10), written out so that a
control step needs no LAPACK call and no allocation beyond its scratch arrays."""

from __future__ import annotations

import numba as nb

from sprayarm._jit import njit_on_first_call

# (a (k, k) block, b (k,), k, relative tolerance) -> solved
SOLVE = nb.boolean(nb.float64[:, ::1], nb.float64[::1], nb.int64, nb.float64)


@nb.njit(cache=True, inline="always")
def cholesky_factor(a, k, relative_tolerance):  # type: ignore[no-untyped-def]
    """Cholesky factor L of a symmetric positive definite (k, k) block of `a`, in place
    (lower triangle). Returns False when a pivot is below relative_tolerance times the
    largest diagonal entry (singular)."""
    scale = 0.0
    for i in range(k):
        scale = max(scale, a[i, i])
    threshold = relative_tolerance * scale
    if scale <= 0.0:
        return False
    for j in range(k):
        pivot = a[j, j]
        for p in range(j):
            pivot -= a[j, p] * a[j, p]
        if not pivot > threshold:
            return False
        pivot = pivot**0.5
        a[j, j] = pivot
        for i in range(j + 1, k):
            value = a[i, j]
            for p in range(j):
                value -= a[i, p] * a[j, p]
            a[i, j] = value / pivot
    return True


@nb.njit(cache=True, inline="always")
def cholesky_substitute(a, b, k):  # type: ignore[no-untyped-def]
    """Solve L L^T x = b in place (b becomes x) with the factor from cholesky_factor."""
    for i in range(k):  # forward: L y = b
        value = b[i]
        for p in range(i):
            value -= a[i, p] * b[p]
        b[i] = value / a[i, i]
    for i in range(k - 1, -1, -1):  # back: L^T x = y
        value = b[i]
        for p in range(i + 1, k):
            value -= a[p, i] * b[p]
        b[i] = value / a[i, i]


# cholesky_solve and lu_solve are called, not inlined into the kernels' Numba IR: the
# Newton-Raphson kernel solves in five places, and inlining each cost compile time on a
# first run (every division is behind a pivot check: no error model to match); their
# explicit signatures keep a literal k (lu_solve(..., 5, ...)) from compiling a second copy
@njit_on_first_call(SOLVE, live=True)
def cholesky_solve(a, b, k, relative_tolerance):  # type: ignore[no-untyped-def]
    """Solve a x = b for a symmetric positive definite (k, k) block of `a`, in place:
    `a` becomes its Cholesky factor and `b` becomes x. False when singular."""
    if not cholesky_factor(a, k, relative_tolerance):
        return False
    cholesky_substitute(a, b, k)
    return True


@njit_on_first_call(SOLVE, live=True)
def lu_solve(a, b, k, relative_tolerance):  # type: ignore[no-untyped-def]
    """Solve a x = b for a square (k, k) block of `a` by Gaussian elimination with partial
    pivoting, in place (b becomes x). Returns False when the matrix is singular to
    relative_tolerance times its largest entry."""
    scale = 0.0
    for i in range(k):
        for j in range(k):
            scale = max(scale, abs(a[i, j]))
    if scale <= 0.0:
        return False
    threshold = relative_tolerance * scale
    for col in range(k):
        best = col
        for row in range(col + 1, k):
            if abs(a[row, col]) > abs(a[best, col]):
                best = row
        if not abs(a[best, col]) > threshold:
            return False
        if best != col:
            for j in range(col, k):
                a[col, j], a[best, j] = a[best, j], a[col, j]
            b[col], b[best] = b[best], b[col]
        pivot = a[col, col]
        for row in range(col + 1, k):
            factor = a[row, col] / pivot
            if factor != 0.0:
                for j in range(col + 1, k):
                    a[row, j] -= factor * a[col, j]
                b[row] -= factor * b[col]
    for row in range(k - 1, -1, -1):
        value = b[row]
        for j in range(row + 1, k):
            value -= a[row, j] * b[j]
        b[row] = value / a[row, row]
    return True
