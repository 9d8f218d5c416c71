"""Compiled redundancy-resolution kernels (Numba, cached): one null-space step (paper
eq. 10 with 16) and the Newton-Raphson solve of paper 3.1. Each is fused with the
kinematics so that a call does the whole job. NumPy references: `reference.py`."""

from __future__ import annotations

import math
from typing import Any

import numba as nb
import numpy as np
from numpy.typing import NDArray

from sprayarm._jit import njit_on_first_call
from sprayarm.resolve._linalg import cholesky_factor, cholesky_solve, cholesky_substitute, lu_solve
from sprayarm.robot.kernels import (
    BAD_LENGTH,
    F1,
    I64,
    IN1,
    JOINT_STRIDE,
    MAX_MAGNITUDE,
    MODEL,
    NOT_FINITE,
    OK,
    PRISMATIC_CODE,
    TIP_STRIDE,
    chain_inline,
    check_vector,
    task_rows_inline,
)

# statuses beyond OK / BAD_LENGTH / NOT_FINITE of the kinematics kernels; the argument
# that failed an input check is reported as status + 10 * argument index
SINGULAR = 3  # the task Jacobian lost rank: no step (null-space) / no Newton step
CONSTRAINT_SINGULAR = 4  # exact constraint motion impossible; the paper's motion was used
MAX_ITERATIONS = 5
STALLED = 6  # the line search found no decrease: a local minimum of the residual
BETA_RANGE = 7  # the target's beta is outside [-pi/2, pi/2]

PAPER = 0  # constraint motion phi_dot of eq. (16), projected by (I - J# J)
EXACT = 1  # constraint motion that makes each constraint decay exactly at its rate k

RANK_TOLERANCE = 1e-13
#: Levenberg-Marquardt damping of a Newton-Raphson step where the system is singular, as a
#: fraction of the largest diagonal entry of J^T J (see _damped_step).
DAMPING = 1e-6
NEWTON_RESULT = nb.types.UniTuple(nb.float64, 5)  # type: ignore[no-untyped-call]


def pack_nullspace(
    weights: NDArray[np.float64],
    coefficients: NDArray[np.float64],
    constants: NDArray[np.float64],
    drives: NDArray[np.int64],
    gains: NDArray[np.float64],
    mode: int,
    task_gain: float,
) -> NDArray[np.float64]:
    """Pack the null-space parameters (n weights, m constraints) into one array."""
    n = len(weights)
    m = len(gains)
    params = np.zeros(3 + n + m * n + 3 * m)
    params[0], params[1], params[2] = m, mode, task_gain
    params[3 : 3 + n] = 1.0 / np.asarray(weights)
    base = 3 + n
    params[base : base + m * n] = np.asarray(coefficients, dtype=np.float64).ravel()
    base += m * n
    params[base : base + m] = constants
    params[base + m : base + 2 * m] = drives
    params[base + 2 * m : base + 3 * m] = gains
    return params


@nb.njit(cache=True, inline="always")
def _step_inputs(q, xdot, x_ref, qdot, n):  # type: ignore[no-untyped-def]
    """The input checks of one step: OK, or status + 10 * the index of the argument."""
    status = check_vector(q, n)
    if status != OK:
        return status
    status = check_vector(xdot, 5)
    if status != OK:
        return status + 10
    if x_ref.shape[0] != 0:
        status = check_vector(x_ref, 5)
        if status != OK:
            return status + 20
    if qdot.shape[0] != n:
        return BAD_LENGTH + 30
    return OK


STEPS_RESULT = nb.types.UniTuple(nb.int64, 2)  # type: ignore[no-untyped-call]


@njit_on_first_call(STEPS_RESULT(IN1, IN1, IN1, MODEL, F1, IN1, F1, nb.boolean), live=True)
def nullspace_steps_kernel(q, xdot, x_ref, packed, qdot, xdot2, qdot2, both):  # type: ignore[no-untyped-def]
    """nullspace_step_kernel(q, xdot, x_ref, packed, qdot) and, with `both`,
    nullspace_step_kernel(q, xdot2, x_ref, packed, qdot2): two task velocities at the
    same q, the kinematics and the factorisations done once (the controller step's a and
    b, control.kernels). The same operations on the same values as two calls, so the
    results are the same to the bit. Returns the two statuses (the second OK without
    `both`)."""
    model = packed
    n = int(model[0])
    params = packed[1 + JOINT_STRIDE * n + TIP_STRIDE :]
    status1 = _step_inputs(q, xdot, x_ref, qdot, n)
    status2 = _step_inputs(q, xdot2, x_ref, qdot2, n) if both else OK
    first = status1 == OK
    second = both and status2 == OK
    if not (first or second):
        return status1, status2
    use_ref = x_ref.shape[0] != 0
    m = int(params[0])
    mode = int(params[1])
    task_gain = params[2]
    winv = params[3 : 3 + n]
    cbase = 3 + n
    # two scratch allocations, cut by rows into the working arrays (m <= n - 5)
    wide = np.empty((13, n))
    jac6 = wide[0:6]
    jac = wide[6:11]
    phidot = wide[11]
    resid = wide[12]
    small = np.empty((14, 5))
    a = small[0:5]
    bmat = small[5:10]
    x = small[10]
    xc = small[11]
    jp = small[12]
    xc2 = small[13]
    pose = chain_inline(q, model, jac6)
    cosb = task_rows_inline(pose, jac6, x, jac)
    for i in range(n):
        if first:
            qdot[i] = 0.0
        if second:
            qdot2[i] = 0.0
    if not cosb > 1e-9:
        return (SINGULAR if first else status1), (SINGULAR if second else status2)
    for r in range(5):
        xc[r] = xdot[r]
        xc2[r] = xdot2[r]
    if use_ref:
        for r in range(5):
            err = x_ref[r] - x[r]
            if r == 3:
                err = (err + math.pi) % (2.0 * math.pi) - math.pi
            xc[r] += task_gain * err
            xc2[r] += task_gain * err
    # particular solution, eq. (9): qdot_p = W^-1 J^T (J W^-1 J^T)^-1 xc
    for r in range(5):
        for c in range(r, 5):
            s = 0.0
            for i in range(n):
                s += jac[r, i] * winv[i] * jac[c, i]
            a[r, c] = s
            a[c, r] = s
    if not cholesky_factor(a, 5, RANK_TOLERANCE):
        return (SINGULAR if first else status1), (SINGULAR if second else status2)
    if first:
        cholesky_substitute(a, xc, 5)
        for i in range(n):
            s = 0.0
            for r in range(5):
                s += jac[r, i] * xc[r]
            qdot[i] = winv[i] * s
    if second:
        cholesky_substitute(a, xc2, 5)
        for i in range(n):
            s = 0.0
            for r in range(5):
                s += jac[r, i] * xc2[r]
            qdot2[i] = winv[i] * s
    if m == 0:
        return (OK if first else status1), (OK if second else status2)
    # constraint residuals c = C q + c0
    for k in range(m):
        s = params[cbase + m * n + k]
        for i in range(n):
            s += params[cbase + k * n + i] * q[i]
        resid[k] = s
    gains = params[cbase + m * n + 2 * m : cbase + m * n + 3 * m]
    # B = J J^T factor, reused for the projection
    for r in range(5):
        for c in range(r, 5):
            s = 0.0
            for i in range(n):
                s += jac[r, i] * jac[c, i]
            bmat[r, c] = s
            bmat[c, r] = s
    if not cholesky_factor(bmat, 5, RANK_TOLERANCE):
        for i in range(n):
            if first:
                qdot[i] = 0.0
            if second:
                qdot2[i] = 0.0
        return (SINGULAR if first else status1), (SINGULAR if second else status2)
    status = OK
    if mode == EXACT:
        # N = I - J^T B^-1 J; CN = C N; qdot_n = CN^T (CN CN^T)^-1 (-K c - C qdot_p)
        bjac = np.empty((5, n))
        col = np.empty(5)
        for i in range(n):
            for r in range(5):
                col[r] = jac[r, i]
            cholesky_substitute(bmat, col, 5)
            for r in range(5):
                bjac[r, i] = col[r]
        cn = np.empty((m, n))
        for k in range(m):
            for j in range(n):
                s = params[cbase + k * n + j]  # C I
                for i in range(n):
                    jb = 0.0
                    for r in range(5):
                        jb += jac[r, i] * bjac[r, j]
                    s -= params[cbase + k * n + i] * jb
                cn[k, j] = s
        smat = np.empty((m, m))
        for k in range(m):
            for l2 in range(k, m):
                s = 0.0
                for j in range(n):
                    s += cn[k, j] * cn[l2, j]
                smat[k, l2] = s
                smat[l2, k] = s
        rhs = np.empty((2, m))
        for k in range(m):
            s = -gains[k] * resid[k]
            s2 = s
            for i in range(n):
                if first:
                    s -= params[cbase + k * n + i] * qdot[i]
                if second:
                    s2 -= params[cbase + k * n + i] * qdot2[i]
            rhs[0, k] = s
            rhs[1, k] = s2
        if cholesky_factor(smat, m, RANK_TOLERANCE):
            for out in range(2):
                if (out == 0 and not first) or (out == 1 and not second):
                    continue
                row = rhs[out]
                cholesky_substitute(smat, row, m)
                target = qdot if out == 0 else qdot2
                for j in range(n):
                    s = 0.0
                    for k in range(m):
                        s += cn[k, j] * row[k]
                    target[j] += s
            return (OK if first else status1), (OK if second else status2)
        status = CONSTRAINT_SINGULAR
    # eq. (16): phi_dot carries constraint i, times k_i, on its drive joint
    for i in range(n):
        phidot[i] = 0.0
    drives = params[cbase + m * n + m : cbase + m * n + 2 * m]
    for k in range(m):
        phidot[int(drives[k])] += gains[k] * resid[k]
    # (I - J# J) phi_dot = phi_dot - J^T B^-1 (J phi_dot)
    for r in range(5):
        s = 0.0
        for i in range(n):
            s += jac[r, i] * phidot[i]
        jp[r] = s
    cholesky_substitute(bmat, jp, 5)
    for i in range(n):
        s = phidot[i]
        for r in range(5):
            s -= jac[r, i] * jp[r]
        if first:
            qdot[i] += s
        if second:
            qdot2[i] += s
    return (status if first else status1), (status if second else status2)


@njit_on_first_call(I64(IN1, IN1, IN1, MODEL, F1), live=True)
def nullspace_step_kernel(q, xdot, x_ref, packed, qdot):  # type: ignore[no-untyped-def]
    """qdot = Jw# xc + (I - J# J) phi_dot  (paper eq. 10), into qdot (n,).

    Jw# = W^-1 J^T (J W^-1 J^T)^-1 (eq. 9), J# = J^T (J J^T)^-1 (eq. 8). xc = xdot, or with
    x_ref of length 5, xdot + k_task * (x_ref - x(q)) with the alpha error wrapped (x_ref
    of length 0: no reference). packed = the chain (pack_chain) followed by the
    parameters (pack_nullspace).
    PAPER: phi_dot[drive_i] = k_i c_i with c_i the constraint residual (eq. 16). EXACT: the
    null-space motion that gives c_dot = -K c while the task is tracked.
    """
    return nullspace_steps_kernel(q, xdot, x_ref, packed, qdot, xdot, qdot, False)[0]


def pack_newton(
    coefficients: NDArray[np.float64],
    constants: NDArray[np.float64],
    hold_index: int,
    max_iterations: int,
    tolerance: float,
    max_step_rad: float,
    max_step_m: float,
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Pack the Newton-Raphson parameters (m static constraints over n joints, limits).

    When the system is square (5 + m = n) the constant constraints are eliminated once
    here: with m dependent joints d and n - m independent joints i (chosen by column
    pivoting), C_i dq_i + C_d dq_d = -f_c gives dq_d = -C_d^-1 f_c - M dq_i with
    M = C_d^-1 C_i, and each Newton step solves only the 5 x 5 system
    (J_i - J_d M) dq_i = -f_t + J_d C_d^-1 f_c.
    """
    n = len(lower)
    coefficients = np.asarray(coefficients, dtype=np.float64).reshape(len(constants), n)
    m = len(constants)
    reduced = m > 0 and m + 5 == n
    head = [m, hold_index, max_iterations, tolerance, max_step_rad, max_step_m, float(reduced)]
    parts: list[NDArray[Any]] = [
        np.array(head, dtype=np.float64),
        coefficients.ravel(),
        constants,
        lower,
        upper,
    ]
    if reduced:
        dependent = _pivot_columns(coefficients)
        independent = [j for j in range(n) if j not in dependent]
        c_dep_inv = np.linalg.inv(coefficients[:, dependent])
        coupling = c_dep_inv @ coefficients[:, independent]  # M (m, n - m)
        parts += [
            np.array(independent, dtype=np.float64),
            np.array(dependent, dtype=np.float64),
            coupling.ravel(),
            c_dep_inv.ravel(),
        ]
    return np.concatenate(parts)


def _pivot_columns(matrix: NDArray[np.float64]) -> list[int]:
    """m well-conditioned columns of a full-rank (m, n) matrix, by Gaussian elimination
    with complete pivoting."""
    work = np.array(matrix, dtype=np.float64)
    chosen: list[int] = []
    rows = list(range(work.shape[0]))
    for _ in range(work.shape[0]):
        sub = np.abs(work[np.ix_(rows, range(work.shape[1]))])
        sub[:, chosen] = -1.0
        r_local, col = np.unravel_index(int(np.argmax(sub)), sub.shape)
        row = rows[int(r_local)]
        chosen.append(int(col))
        for other in rows:
            if other != row:
                work[other] -= work[other, col] / work[row, col] * work[row]
        rows.remove(row)
    return sorted(chosen)


NEWTON_HEAD = 7


# called twice by newton_kernel (the step and the line search): a call, not inlined IR,
# so that it compiles once
@nb.njit(cache=True)
def _newton_residual(q, x_target, hold_value, model, params, f, jac6, jac, x):  # type: ignore[no-untyped-def]
    """f = [x(q) - x_target (alpha wrapped); C q + c0] and jac = [J; C]; returns |f|."""
    n = int(model[0])
    m = int(params[0])
    hold = int(params[1])
    pose = chain_inline(q, model, jac6)
    task_rows_inline(pose, jac6, x, jac)
    for r in range(5):
        err = x[r] - x_target[r]
        if r == 3:
            err = (err + math.pi) % (2.0 * math.pi) - math.pi
        f[r] = err
    cb = NEWTON_HEAD
    for k in range(m):
        s = params[cb + m * n + k]
        if k == hold:
            s = -hold_value
        for i in range(n):
            coef = params[cb + k * n + i]
            jac[5 + k, i] = coef
            s += coef * q[i]
        f[5 + k] = s
    total = 0.0
    for r in range(5 + m):
        total += f[r] * f[r]
    return math.sqrt(total)


@nb.njit(inline="always", cache=True)
def _normal_equations(jac, f, rows, n, system, rhs):  # type: ignore[no-untyped-def]
    """system[:n, :n] = J^T J and rhs[:n] = -J^T f of the stacked system jac (rows, n);
    returns the largest diagonal entry of J^T J."""
    largest = 0.0
    for i in range(n):
        s = 0.0
        for r in range(rows):
            s -= jac[r, i] * f[r]
        rhs[i] = s
        for c in range(n):
            s = 0.0
            for r in range(rows):
                s += jac[r, i] * jac[r, c]
            system[i, c] = s
        largest = max(largest, system[i, i])
    return largest


@nb.njit(inline="always", cache=True)
def _damped_step(jac, f, rows, n, system, rhs, step):  # type: ignore[no-untyped-def]
    """A Levenberg-Marquardt step where the Newton system is singular: step (n,) solves
    (J^T J + lambda I) step = -J^T f for the stacked system jac (rows, n) = [J; C], with
    lambda = DAMPING times the largest diagonal entry of J^T J. A joint that moves
    nothing (a zero column, e.g. the head rotation with the jet along its axis at
    q8 = +-90 deg) stays where it is, and the others take the Gauss-Newton step on the
    rest, which moves the seed off the singular point. system (>= n, >= n) and rhs
    (>= n) are scratch. False when J is zero."""
    largest = _normal_equations(jac, f, rows, n, system, rhs)
    if not largest > 0.0:
        return False
    for i in range(n):
        system[i, i] += DAMPING * largest
    if not cholesky_solve(system, rhs, n, RANK_TOLERANCE):
        return False
    for i in range(n):
        step[i] = rhs[i]
    return True


@njit_on_first_call(NEWTON_RESULT(IN1, IN1, nb.float64, MODEL, F1), live=True)
def newton_kernel(x_target, q_seed, hold_value, packed, q_out):  # type: ignore[no-untyped-def]
    """Newton-Raphson on the 5 task equations and the m static constraints (paper 3.1).

    packed = the chain (pack_chain) followed by the parameters (pack_newton).
    q_out (n,) receives the last iterate. Returns (status, iterations, residual norm,
    cos(beta) of the target, bit mask of the joints outside their limits) as floats.
    Step control: each step is scaled so that no revolute joint moves more than
    max_step_rad and no prismatic joint more than max_step_m, then halved until the
    residual norm decreases (Armijo). A square system is solved with the constraints
    eliminated (pack_newton), a non-square one in the minimum-norm (or least-squares) sense.
    Where that system is singular (a seed on a singular configuration, such as q8 at its
    +-90 deg limit on the sc30), the step is a damped least-squares one instead
    (_damped_step); SINGULAR only when the Jacobian is zero.
    """
    model = packed
    n = int(model[0])
    params = packed[1 + JOINT_STRIDE * n + TIP_STRIDE :]
    status = check_vector(x_target, 5)
    if status != OK:
        return float(status), 0.0, 0.0, 0.0, 0.0
    status = check_vector(q_seed, n)
    if status != OK:
        return float(status + 10), 0.0, 0.0, 0.0, 0.0
    if not abs(hold_value) <= MAX_MAGNITUDE:
        return float(NOT_FINITE + 20), 0.0, 0.0, 0.0, 0.0
    if abs(x_target[4]) > 0.5 * math.pi:
        return float(BETA_RANGE), 0.0, 0.0, 0.0, 0.0
    if q_out.shape[0] != n:
        return float(BAD_LENGTH + 30), 0.0, 0.0, 0.0, 0.0
    m = int(params[0])
    rows = 5 + m
    max_iterations = int(params[2])
    tolerance = params[3]
    max_step_rad = params[4]
    max_step_m = params[5]
    reduced = params[6] == 1.0
    limits_at = NEWTON_HEAD + m * n + m
    ind = params[limits_at + 2 * n : limits_at + 3 * n - m]
    dep = params[limits_at + 3 * n - m : limits_at + 3 * n]
    coupling = params[limits_at + 3 * n : limits_at + 3 * n + m * (n - m)]
    cdinv = params[limits_at + 3 * n + m * (n - m) : limits_at + 3 * n + m * (n - m) + m * m]
    size = max(rows, n)
    wide = np.empty((6 + 2 * rows + 3, n))
    jac6 = wide[0:6]
    jac = wide[6 : 6 + rows]
    jac_new = wide[6 + rows : 6 + 2 * rows]
    q = wide[6 + 2 * rows]
    q_new = wide[7 + 2 * rows]
    step = wide[8 + 2 * rows]
    square = np.empty((size + 4, size))
    system = square[0:size]
    rhs = square[size]
    f = square[size + 1]
    f_new = square[size + 2]
    x = square[size + 3]
    for i in range(n):
        q[i] = q_seed[i]
    norm = _newton_residual(q, x_target, hold_value, model, params, f, jac6, jac, x)
    iterations = 0
    while True:
        if norm <= tolerance:
            status = OK
            break
        if iterations >= max_iterations:
            status = MAX_ITERATIONS
            break
        iterations += 1
        # Newton step: jac step = -f
        if reduced:  # square, constraints eliminated (see pack_newton): a 5 x 5 solve
            free = n - m
            for k in range(m):  # g = C_d^-1 f_c
                s = 0.0
                for l2 in range(m):
                    s += cdinv[k * m + l2] * f[5 + l2]
                rhs[5 + k] = s
            for r in range(5):
                s = -f[r]
                for k in range(m):
                    s += jac[r, int(dep[k])] * rhs[5 + k]
                rhs[r] = s
                for c in range(free):
                    v = jac[r, int(ind[c])]
                    for k in range(m):
                        v -= jac[r, int(dep[k])] * coupling[k * free + c]
                    system[r, c] = v
            solved = lu_solve(system, rhs, 5, 1e-14)
            if solved:
                for c in range(free):
                    step[int(ind[c])] = rhs[c]
                for k in range(m):
                    s = -rhs[5 + k]
                    for c in range(free):
                        s -= coupling[k * free + c] * rhs[c]
                    step[int(dep[k])] = s
        elif rows == n:
            for r in range(rows):
                rhs[r] = -f[r]
                for c in range(n):
                    system[r, c] = jac[r, c]
            solved = lu_solve(system, rhs, n, 1e-14)
            if solved:
                for i in range(n):
                    step[i] = rhs[i]
        elif rows < n:  # minimum norm: step = -J^T (J J^T)^-1 f
            for r in range(rows):
                rhs[r] = -f[r]
                for c in range(rows):
                    s = 0.0
                    for i in range(n):
                        s += jac[r, i] * jac[c, i]
                    system[r, c] = s
            solved = cholesky_solve(system, rhs, rows, RANK_TOLERANCE)
            if solved:
                for i in range(n):
                    s = 0.0
                    for r in range(rows):
                        s += jac[r, i] * rhs[r]
                    step[i] = s
        else:  # least squares: step = -(J^T J)^-1 J^T f
            _normal_equations(jac, f, rows, n, system, rhs)
            solved = cholesky_solve(system, rhs, n, RANK_TOLERANCE)
            if solved:
                for i in range(n):
                    step[i] = rhs[i]
        if not solved and not _damped_step(jac, f, rows, n, system, rhs, step):
            status = SINGULAR
            break
        scale = 1.0
        for i in range(n):
            limit = max_step_m if model[1 + JOINT_STRIDE * i + 15] == PRISMATIC_CODE else max_step_rad
            if abs(step[i]) * scale > limit:
                scale = limit / abs(step[i])
        t = scale
        accepted = False
        new_norm = norm
        for _ in range(40):
            for i in range(n):
                q_new[i] = q[i] + t * step[i]
            new_norm = _newton_residual(q_new, x_target, hold_value, model, params, f_new, jac6, jac_new, x)
            if new_norm <= (1.0 - 1e-4 * t) * norm:
                accepted = True
                break
            t *= 0.5
        if not accepted:
            status = STALLED
            break
        q, q_new = q_new, q
        f, f_new = f_new, f
        jac, jac_new = jac_new, jac
        norm = new_norm
    lower = params[limits_at : limits_at + n]
    upper = params[limits_at + n : limits_at + 2 * n]
    mask = 0
    for i in range(n):
        q_out[i] = q[i]
        if not lower[i] <= q[i] <= upper[i]:
            mask |= 1 << i
    return float(status), float(iterations), norm, math.cos(x_target[4]), float(mask)
