"""The exact sign of a * b - c * d for float64 inputs (Numba, inlined), as in Shewchuk's
robust predicates: the float result when it is clearly away from 0, else the products as
exact two-term expansions and their difference as a four-term expansion, whose sign is
the sign of its largest nonzero term. Exact unless a product overflows or underflows
(|values| between about 1e-150 and 1e150 are safe).

NumPy reference: reference.exact_sign (Python fractions).
"""

from __future__ import annotations

import numba as nb

SPLITTER = 134217729.0  # 2^27 + 1
#: |float result| above this times (|a b| + |c d|) has the exact sign: 2 eps plus margin.
ERROR_BOUND = 3.0 * 2.0**-53


@nb.njit(cache=True, inline="always")
def _split(a):  # type: ignore[no-untyped-def]
    c = SPLITTER * a
    big = c - a
    high = c - big
    return high, a - high


@nb.njit(cache=True, inline="always")
def _two_product(a, b):  # type: ignore[no-untyped-def]
    """(x, y) with a * b = x + y exactly."""
    x = a * b
    a_high, a_low = _split(a)
    b_high, b_low = _split(b)
    err1 = x - a_high * b_high
    err2 = err1 - a_low * b_high
    err3 = err2 - a_high * b_low
    return x, a_low * b_low - err3


@nb.njit(cache=True, inline="always")
def _two_sum(a, b):  # type: ignore[no-untyped-def]
    x = a + b
    b_virtual = x - a
    a_virtual = x - b_virtual
    return x, (a - a_virtual) + (b - b_virtual)


@nb.njit(cache=True, inline="always")
def _two_diff(a, b):  # type: ignore[no-untyped-def]
    x = a - b
    b_virtual = a - x
    a_virtual = x + b_virtual
    return x, (a - a_virtual) + (b_virtual - b)


# the rare slow path: called, not inlined into the callers' Numba IR (three times in each
# ray-triangle test), which cost compile time on a first run
@nb.njit(cache=True)
def exact_sign_of_products(a, b, c, d):  # type: ignore[no-untyped-def]
    """-1, 0 or +1: the sign of a * b - c * d, exactly."""
    x1, x0 = _two_product(a, b)
    y1, y0 = _two_product(c, d)
    # (x1 + x0) - (y1 + y0) as the expansion z3 + z2 + z1 + z0 (Two_Two_Diff)
    i, z0 = _two_diff(x0, y0)
    j, k = _two_sum(x1, i)
    i, z1 = _two_diff(k, y1)
    z3, z2 = _two_sum(j, i)
    for term in (z3, z2, z1, z0):
        if term > 0.0:
            return 1
        if term < 0.0:
            return -1
    return 0


@nb.njit(cache=True, inline="always")
def sign_of_products(a, b, c, d):  # type: ignore[no-untyped-def]
    """(value, sign): a * b - c * d in floating point and its exact sign."""
    ab = a * b
    cd = c * d
    value = ab - cd
    if abs(value) > ERROR_BOUND * (abs(ab) + abs(cd)):
        return value, 1 if value > 0.0 else -1
    return value, exact_sign_of_products(a, b, c, d)
