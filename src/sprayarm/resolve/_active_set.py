"""A small dense QP for the compiled limit- and flow-aware resolution (resolve.limits):
the dual active-set method of Goldfarb and Idnani (Math. Programming 27, 1983), for a
diagonal positive Hessian, written out so that a control tick needs no LAPACK call.

    minimise   1/2 x^T diag(h) x + g^T x
    subject to rows[i] . x  = rhs[i]   (i < n_eq)
               rows[i] . x >= rhs[i]   (n_eq <= i < n_rows)
               x[T] >= sum_j d_j(sign x_j) |x_j|   (j < n_joints; the oil epigraph)

The last constraint is the convex, piecewise linear flow of all actuators (d_plus for
x_j > 0, d_minus for x_j < 0). It is the intersection of 2^n half-spaces, one per sign
pattern s: x[T] - sum_j s_j d_j(s_j) x_j >= 0. The solver never lists them: at each
iterate the most violated one is the pattern of sign(x), which it adds as a row when it
is violated (a "facet", at most MAX_FACETS of them). This is the same feasible set as
the split-variable form (x_j = p_j - m_j, p, m >= 0) of the tests, with n variables
fewer.

Starting from the unconstrained minimum -g / h, the dual method adds the most violated
constraint, steps in the primal and dual space, and drops a constraint whose multiplier
would turn negative; the objective rises monotonically, so it ends in finitely many
steps. The Cholesky factor of S = A diag(h)^-1 A^T of the active rows A grows by one row
per added constraint and is refactored from S (kept) when one is dropped (k <= len(x)). A last solve
from the final active set ("polish") and one step of iterative refinement remove the
rounding that the steps accumulated.
"""

from __future__ import annotations

import math

import numba as nb

from sprayarm._jit import njit_on_first_call

# Explicit signatures where a caller passes a counter that starts as a constant (k = 0,
# leaving = -1): without them, Numba's type inference compiles a copy for the literal
# first (Literal[int](0)) and then the int64 one, a second compile for nothing.
F1 = nb.float64[::1]
F2 = nb.float64[:, ::1]
I1 = nb.int64[::1]
I64 = nb.int64
F64 = nb.float64
PAIR = nb.types.UniTuple(nb.float64, 2)  # type: ignore[no-untyped-call]

OK = 0
SINGULAR = 3  # the equality rows are dependent and inconsistent (the task Jacobian lost rank)
MAX_ITERATIONS = 5  # no solution within MAX_STEPS steps
INFEASIBLE = 8  # the constraints have no common point (not expected: x = 0 is feasible)
FACETS_FULL = 9  # more than MAX_FACETS facets of the oil epigraph were needed

MAX_FACETS = 16
MAX_STEPS = 80
#: A constraint counts as violated below -FEASIBILITY (in its own units).
FEASIBILITY = 1e-10
#: An added row whose part outside the active rows is below this share of its norm is
#: taken as dependent on them.
DEPENDENT = 1e-12
#: A violated row that depends on the active rows, with no active inequality to release,
#: proves the problem infeasible in exact arithmetic; when its violation is within
#: ROUNDING (in its own units) it is rounding of the active rows' solve instead (at a
#: vertex held by as many rows as variables, with the large multipliers of the priority
#: weights) and the row is skipped until the point moves.
ROUNDING = 1e-7
SKIPPED = 2  # the flag of such a row


@nb.njit(cache=True, error_model="numpy", inline="always")
def _slack(rows, rhs, p, x):  # type: ignore[no-untyped-def]
    s = -rhs[p]
    for i in range(x.shape[0]):
        s += rows[p, i] * x[i]
    return s


@nb.njit(cache=True, error_model="numpy", inline="always")
def _cho_solve(chol, k, b, y, out):  # type: ignore[no-untyped-def]
    """S out = b for the k active rows, S = L L^T (chol): L y = b, then L^T out = y."""
    for q in range(k):
        s = b[q]
        for c in range(q):
            s -= chol[q, c] * y[c]
        y[q] = s / chol[q, q]
    for q in range(k - 1, -1, -1):
        s = y[q]
        for c in range(q + 1, k):
            s -= chol[c, q] * out[c]
        out[q] = s / chol[q, q]


@njit_on_first_call(PAIR(F2, I1, I64, F1, F2, I64, F1, F1, F1, F1), live=True, error_model="numpy")
def _direction(rows, active, k, hinv, chol, p, w, y, r, z):  # type: ignore[no-untyped-def]
    """For adding row p to the k active rows: w = A H^-1 a_p, y = L^-1 w, r = S^-1 w and
    the primal direction z = H^-1 (a_p - A^T r). Returns z . a_p and a_p H^-1 a_p."""
    nv = z.shape[0]
    for q in range(k):
        row = active[q]
        s = 0.0
        for i in range(nv):
            s += rows[row, i] * hinv[i] * rows[p, i]
        w[q] = s
    _cho_solve(chol, k, w, y, r)
    for i in range(nv):
        s = rows[p, i]
        for q in range(k):
            s -= rows[active[q], i] * r[q]
        z[i] = hinv[i] * s
    norm = 0.0
    for i in range(nv):
        norm += rows[p, i] * hinv[i] * rows[p, i]
    zz = 0.0
    for i in range(nv):
        zz += z[i] * rows[p, i]
    return zz, norm


@nb.njit(cache=True, error_model="numpy")
def _refactor(gram, k, chol):  # type: ignore[no-untyped-def]
    """The Cholesky factor of S (the k active rows' gram, rows . H^-1 rows) from scratch.
    False if singular."""
    for a in range(k):
        for b in range(a + 1):
            s = gram[a, b]
            for c in range(b):
                s -= chol[a, c] * chol[b, c]
            if a == b:
                if not s > 0.0:
                    return False
                chol[a, a] = math.sqrt(s)
            else:
                chol[a, b] = s / chol[b, b]
    return True


@njit_on_first_call(nb.void(I1, F1, F2, F2, I64, I64, F64, F1, F1, F64, F64), live=True, error_model="numpy")
def _append(active, u, gram, chol, k, p, u_p, w, y, zz, norm):  # type: ignore[no-untyped-def]
    """Row p joins the k active rows with multiplier u_p: S grows by the column w and the
    diagonal norm, its factor by the row y and sqrt(zz) (zz = norm - y . y)."""
    active[k] = p
    u[k] = u_p
    for c in range(k):
        gram[k, c] = w[c]
        gram[c, k] = w[c]
        chol[k, c] = y[c]
    gram[k, k] = norm
    chol[k, k] = math.sqrt(zz)


@nb.njit(cache=True, error_model="numpy")
def _facet(x, n_joints, d_plus, d_minus):  # type: ignore[no-untyped-def]
    """Slack of the oil epigraph's facet of sign(x): x[T] - sum_j d_j |x_j|."""
    s = x[x.shape[0] - 1]
    for j in range(n_joints):
        v = x[j]
        s -= d_plus[j] * v if v >= 0.0 else -d_minus[j] * v
    return s


@nb.njit(cache=True, error_model="numpy")
def _add_facet(rows, rhs, n_rows, n_fixed, x, n_joints, d_plus, d_minus):  # type: ignore[no-untyped-def]
    """The row of the facet of sign(x): an existing one, or a new one at n_rows. Returns
    (its index, the new n_rows); index -1 when MAX_FACETS are in use."""
    nv = x.shape[0]
    for f in range(n_fixed, n_rows):  # the same pattern again (dropped earlier): reuse it
        same = True
        for j in range(n_joints):
            wanted = -d_plus[j] if x[j] >= 0.0 else d_minus[j]
            if rows[f, j] != wanted:
                same = False
                break
        if same:
            return f, n_rows
    if n_rows - n_fixed >= MAX_FACETS:
        return -1, n_rows
    for i in range(nv):
        rows[n_rows, i] = 0.0
    for j in range(n_joints):
        rows[n_rows, j] = -d_plus[j] if x[j] >= 0.0 else d_minus[j]
    rows[n_rows, nv - 1] = 1.0
    rhs[n_rows] = 0.0
    return n_rows, n_rows + 1


@njit_on_first_call(nb.void(I1, F1, F2, I64, I64), live=True, error_model="numpy")
def _drop(active, u, gram, k, q):  # type: ignore[no-untyped-def]
    """Active row at position q leaves: the list, the multipliers and S close up."""
    nv = u.shape[0]
    active[nv + active[q]] = 0
    for c in range(q, k - 1):
        active[c] = active[c + 1]
        u[c] = u[c + 1]
    for a in range(q, k - 1):
        for b in range(k):
            gram[a, b] = gram[a + 1, b]
    for b in range(q, k - 1):
        for a in range(k - 1):
            gram[a, b] = gram[a, b + 1]


@nb.njit(cache=True, error_model="numpy")
def solve_oil_qp(  # type: ignore[no-untyped-def]
    h, g, rows, rhs, n_eq, first, first_end, n_fixed, n_joints, d_plus, d_minus, x, work, active
):
    """Solve the QP of the module docstring into x (nv,). rows (n_fixed + MAX_FACETS, nv)
    with the first n_fixed filled, rhs likewise; h, g (nv,); d_plus, d_minus (n_joints,)
    the epigraph's coefficients (x[nv - 1] is its variable); work: at least
    nv * (2 nv + 7) floats; active: nv + len(rows) integers (the first k: the final
    active rows; then a flag per row). Rows first..first_end-1, when violated, are added
    before the most violated one (a better order, not a different solution).
    Returns (status, steps, active count)."""
    nv = x.shape[0]
    hinv = work[0:nv]
    w = work[nv : 2 * nv]
    y = work[2 * nv : 3 * nv]
    r = work[3 * nv : 4 * nv]
    z = work[4 * nv : 5 * nv]
    u = work[5 * nv : 6 * nv]
    b_act = work[6 * nv : 7 * nv]
    chol = work[7 * nv : 7 * nv + nv * nv].reshape((nv, nv))
    gram = work[7 * nv + nv * nv : 7 * nv + 2 * nv * nv].reshape((nv, nv))
    for i in range(nv):
        hinv[i] = 1.0 / h[i]
        x[i] = -g[i] * hinv[i]
    flags = active[nv:]  # 1 for a row in the active set, SKIPPED (2), else 0
    for i in range(flags.shape[0]):
        flags[i] = 0
    k = 0
    n_rows = n_fixed
    steps = 0
    skipped = False  # some row is flagged SKIPPED
    for p in range(n_eq):  # the equalities first; their multipliers are free, never dropped
        zz, norm = _direction(rows, active, k, hinv, chol, p, w, y, r, z)
        slack = _slack(rows, rhs, p, x)
        if zz <= DEPENDENT * norm:
            if abs(slack) > FEASIBILITY * (1.0 + abs(rhs[p])):
                return SINGULAR, steps, k
            continue  # dependent but consistent: already held
        t = -slack / zz
        for i in range(nv):
            x[i] += t * z[i]
        for q in range(k):
            u[q] -= t * r[q]
        _append(active, u, gram, chol, k, p, t, w, y, zz, norm)
        k += 1
    k_eq = k
    while True:
        worst = -FEASIBILITY
        p = -1
        for i in range(first, first_end):  # rows to try first, in order
            if flags[i] == 0 and _slack(rows, rhs, i, x) < -FEASIBILITY:
                p = i
                break
        if p < 0:  # else the most violated row, or the facet of sign(x)
            for i in range(n_eq, n_rows):
                if flags[i] != 0:
                    continue
                slack = _slack(rows, rhs, i, x)
                if slack < worst:
                    worst, p = slack, i
            if _facet(x, n_joints, d_plus, d_minus) < worst:
                f, n_rows = _add_facet(rows, rhs, n_rows, n_fixed, x, n_joints, d_plus, d_minus)
                if f < 0:
                    return FACETS_FULL, steps, k
                if flags[f] != SKIPPED:
                    p = f
        if p < 0:
            break
        u_p = 0.0
        while True:  # add row p, dropping the rows whose multipliers reach 0 on the way
            steps += 1
            if steps > MAX_STEPS:
                return MAX_ITERATIONS, steps, k
            zz, norm = _direction(rows, active, k, hinv, chol, p, w, y, r, z)
            partial = math.inf
            leaving = -1
            for q in range(k_eq, k):
                if r[q] > 0.0 and u[q] / r[q] < partial:
                    partial = u[q] / r[q]
                    leaving = q
            slack = _slack(rows, rhs, p, x)
            if zz <= DEPENDENT * norm:  # only a dual step is possible
                if leaving < 0:
                    if abs(slack) <= ROUNDING * (1.0 + abs(rhs[p])):
                        flags[p] = SKIPPED  # implied by the active rows but for rounding
                        skipped = True
                        break
                    return INFEASIBLE, steps, k
                for q in range(k):
                    u[q] -= partial * r[q]
                u_p += partial
                _drop(active, u, gram, k, leaving)
                k -= 1
                if not _refactor(gram, k, chol):
                    return SINGULAR, steps, k
                continue
            full = -slack / zz
            t = min(full, partial)
            for i in range(nv):
                x[i] += t * z[i]
            for q in range(k):
                u[q] -= t * r[q]
            u_p += t
            if full <= partial:
                _append(active, u, gram, chol, k, p, u_p, w, y, zz, norm)
                flags[p] = 1
                k += 1
                if skipped:  # the point moved: the rows skipped before are judged again
                    for i in range(flags.shape[0]):
                        if flags[i] == SKIPPED:
                            flags[i] = 0
                    skipped = False
                break
            _drop(active, u, gram, k, leaving)
            k -= 1
            if not _refactor(gram, k, chol):
                return SINGULAR, steps, k
    # polish: S u = b_A + A H^-1 g, x = H^-1 (A^T u - g)
    for q in range(k):
        row = active[q]
        s = rhs[row]
        for i in range(nv):
            s += rows[row, i] * hinv[i] * g[i]
        b_act[q] = s
    _cho_solve(chol, k, b_act, y, u)
    for i in range(nv):
        s = -g[i]
        for q in range(k):
            s += rows[active[q], i] * u[q]
        x[i] = hinv[i] * s
    # one step of iterative refinement: the multipliers are large (the priority weights),
    # x their small difference; S du = b_A - A x, x += H^-1 A^T du
    for q in range(k):
        b_act[q] = -_slack(rows, rhs, active[q], x)
    _cho_solve(chol, k, b_act, y, r)
    for i in range(nv):
        s = 0.0
        for q in range(k):
            s += rows[active[q], i] * r[q]
        x[i] += hinv[i] * s
    return OK, steps, k
