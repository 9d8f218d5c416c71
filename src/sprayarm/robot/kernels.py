"""Compiled kinematics kernels (Numba, cached): the hot path.

The chain is packed into one float64 array so that a call from Python unboxes few
arguments (see `pack_chain`). The mathematics is that of `reference.py`; the tests check
the two against each other and against Pinocchio.

Packed layout, n moving joints (JOINT_STRIDE = 17 numbers a joint):
    model[0]                  n
    model[1 + 17 i : ...]     joint i: origin rotation (9, row-major), origin
                              translation (3), unit axis (3), motion code (1), 1.0 when
                              the origin rotation is the identity (1)
    model[1 + 17 n : ...]     tip pose after the last joint: rotation (9), translation
                              (3), identity flag (1)

Motion codes: PRISMATIC_CODE, REVOLUTE_GENERAL (Rodrigues about any axis), and
REVOLUTE_X/Y/Z for an axis along +-x, +-y, +-z of the joint frame (the common case, two
columns of the rotation change).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

from sprayarm._jit import njit_on_first_call
from sprayarm.robot.urdf import PRISMATIC

JOINT_STRIDE = 17
TIP_STRIDE = 13
REVOLUTE_GENERAL = 0.0
PRISMATIC_CODE = 1.0
REVOLUTE_X = 2.0
REVOLUTE_Y = 3.0
REVOLUTE_Z = 4.0

# Signature types: explicit signatures make a call with a wrong type fail fast with a
# TypeError (the Python wrappers then validate and explain) instead of compiling anew.
I64 = nb.int64
F1 = nb.float64[::1]
F2 = nb.float64[:, ::1]
F3 = nb.float64[:, :, ::1]
MODEL = nb.types.Array(nb.float64, 1, "C", readonly=True)  # the packed chain, read-only
# inputs that are only read: read-only types accept writable and read-only arrays alike
IN1 = nb.types.Array(nb.float64, 1, "C", readonly=True)
IN2 = nb.types.Array(nb.float64, 2, "C", readonly=True)
POSE = nb.types.UniTuple(nb.float64, 12)  # type: ignore[no-untyped-call]  # the tip pose of chain_inline


def model_length(n: int) -> int:
    """Length of the packed chain of n joints."""
    return 1 + JOINT_STRIDE * n + TIP_STRIDE


def _motion_code(joint_type: int, axis: NDArray[np.float64]) -> float:
    if joint_type == PRISMATIC:
        return PRISMATIC_CODE
    for k, code in enumerate((REVOLUTE_X, REVOLUTE_Y, REVOLUTE_Z)):
        if abs(abs(axis[k]) - 1.0) < 1e-15 and np.count_nonzero(axis) == 1:
            return code
    return REVOLUTE_GENERAL


def pack_chain(
    origins: NDArray[np.float64],
    axes: NDArray[np.float64],
    types: NDArray[np.int64],
    tip: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Pack a chain (origins (n, 4, 4), axes (n, 3), types (n,), tip (4, 4)) for the kernels."""
    n = len(types)
    model = np.zeros(model_length(n))
    model[0] = n
    for i in range(n):
        base = 1 + JOINT_STRIDE * i
        model[base : base + 9] = origins[i][:3, :3].ravel()
        model[base + 9 : base + 12] = origins[i][:3, 3]
        model[base + 12 : base + 15] = axes[i]
        model[base + 15] = _motion_code(int(types[i]), axes[i])
        model[base + 16] = float(np.array_equal(origins[i][:3, :3], np.eye(3)))
    base = 1 + JOINT_STRIDE * n
    model[base : base + 9] = tip[:3, :3].ravel()
    model[base + 9 : base + 12] = tip[:3, 3]
    model[base + 12] = float(np.array_equal(tip[:3, :3], np.eye(3)))
    return model


@nb.njit(cache=True, inline="always")
def _mat3_mul(r00, r01, r02, r10, r11, r12, r20, r21, r22, m00, m01, m02, m10, m11, m12, m20, m21, m22):  # type: ignore[no-untyped-def]
    """R @ M of two 3 x 3 matrices given row-major, as a 9-tuple."""
    return (
        r00 * m00 + r01 * m10 + r02 * m20,
        r00 * m01 + r01 * m11 + r02 * m21,
        r00 * m02 + r01 * m12 + r02 * m22,
        r10 * m00 + r11 * m10 + r12 * m20,
        r10 * m01 + r11 * m11 + r12 * m21,
        r10 * m02 + r11 * m12 + r12 * m22,
        r20 * m00 + r21 * m10 + r22 * m20,
        r20 * m01 + r21 * m11 + r22 * m21,
        r20 * m02 + r21 * m12 + r22 * m22,
    )


@nb.njit(cache=True, inline="always")
def _compose(model, b, r00, r01, r02, r10, r11, r12, r20, r21, r22, px, py, pz):  # type: ignore[no-untyped-def]
    """pose @ T(model[b:b+12]): rotation (9, row-major) and translation (3) at b; the
    identity flag at b + flag_offset is read by the caller."""
    tx, ty, tz = model[b + 9], model[b + 10], model[b + 11]
    px, py, pz = (
        px + r00 * tx + r01 * ty + r02 * tz,
        py + r10 * tx + r11 * ty + r12 * tz,
        pz + r20 * tx + r21 * ty + r22 * tz,
    )
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = _mat3_mul(
        r00, r01, r02, r10, r11, r12, r20, r21, r22,
        model[b], model[b + 1], model[b + 2],
        model[b + 3], model[b + 4], model[b + 5],
        model[b + 6], model[b + 7], model[b + 8],
    )  # fmt: skip
    return r00, r01, r02, r10, r11, r12, r20, r21, r22, px, py, pz


# chain_inline and task_rows_inline are called, not inlined into their callers' Numba IR
# (inline="always"): every kernel of the chain (the steps, Newton-Raphson, the control
# loop) calls them, and inlining their IR at each call site cost more compile time than
# anything else on a first run; LLVM still inlines the compiled code where it pays.
# Its explicit signature (q read-only) serves callers with writable q as well: one
# compile instead of one per mutability of q.


@nb.njit(POSE(IN1, MODEL, F2), cache=True)
def chain_inline(q, model, jac6):  # type: ignore[no-untyped-def]
    """Walk the chain. Fills jac6 (6, n) (rows [v; omega] in O, v of the tip origin) and
    returns the tip pose as (r00, r01, ..., r22, px, py, pz)."""
    n = int(model[0])
    r00, r01, r02 = 1.0, 0.0, 0.0
    r10, r11, r12 = 0.0, 1.0, 0.0
    r20, r21, r22 = 0.0, 0.0, 1.0
    px, py, pz = 0.0, 0.0, 0.0
    for i in range(n):
        b = 1 + JOINT_STRIDE * i
        # pose = pose @ origin_i
        if model[b + 16] == 1.0:
            tx, ty, tz = model[b + 9], model[b + 10], model[b + 11]
            px += r00 * tx + r01 * ty + r02 * tz
            py += r10 * tx + r11 * ty + r12 * tz
            pz += r20 * tx + r21 * ty + r22 * tz
        else:
            r00, r01, r02, r10, r11, r12, r20, r21, r22, px, py, pz = _compose(
                model, b, r00, r01, r02, r10, r11, r12, r20, r21, r22, px, py, pz
            )
        ax, ay, az = model[b + 12], model[b + 13], model[b + 14]
        # joint axis in O
        zx = r00 * ax + r01 * ay + r02 * az
        zy = r10 * ax + r11 * ay + r12 * az
        zz = r20 * ax + r21 * ay + r22 * az
        code = model[b + 15]
        value = q[i]
        if code == PRISMATIC_CODE:
            jac6[0, i] = zx
            jac6[1, i] = zy
            jac6[2, i] = zz
            jac6[3, i] = 0.0
            jac6[4, i] = 0.0
            jac6[5, i] = 0.0
            px += zx * value
            py += zy * value
            pz += zz * value
            continue
        # revolute: store -(z x p_i) now, add z x p_tip at the end
        jac6[0, i] = -(zy * pz - zz * py)
        jac6[1, i] = -(zz * px - zx * pz)
        jac6[2, i] = -(zx * py - zy * px)
        jac6[3, i] = zx
        jac6[4, i] = zy
        jac6[5, i] = zz
        if code == REVOLUTE_X:  # pose @ Rx(+-q): columns 1 and 2 turn
            angle = value * ax
            c = math.cos(angle)
            s = math.sin(angle)
            r01, r02 = c * r01 + s * r02, c * r02 - s * r01
            r11, r12 = c * r11 + s * r12, c * r12 - s * r11
            r21, r22 = c * r21 + s * r22, c * r22 - s * r21
        elif code == REVOLUTE_Y:  # pose @ Ry(+-q): columns 2 and 0 turn
            angle = value * ay
            c = math.cos(angle)
            s = math.sin(angle)
            r00, r02 = c * r00 - s * r02, c * r02 + s * r00
            r10, r12 = c * r10 - s * r12, c * r12 + s * r10
            r20, r22 = c * r20 - s * r22, c * r22 + s * r20
        elif code == REVOLUTE_Z:  # pose @ Rz(+-q): columns 0 and 1 turn
            angle = value * az
            c = math.cos(angle)
            s = math.sin(angle)
            r00, r01 = c * r00 + s * r01, c * r01 - s * r00
            r10, r11 = c * r10 + s * r11, c * r11 - s * r10
            r20, r21 = c * r20 + s * r21, c * r21 - s * r20
        else:  # Rodrigues about a general unit axis
            c = math.cos(value)
            s = math.sin(value)
            v = 1.0 - c
            m00 = c + ax * ax * v
            m01 = ax * ay * v - az * s
            m02 = ax * az * v + ay * s
            m10 = ay * ax * v + az * s
            m11 = c + ay * ay * v
            m12 = ay * az * v - ax * s
            m20 = az * ax * v - ay * s
            m21 = az * ay * v + ax * s
            m22 = c + az * az * v
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = _mat3_mul(
                r00, r01, r02, r10, r11, r12, r20, r21, r22, m00, m01, m02, m10, m11, m12, m20, m21, m22
            )
    b = 1 + JOINT_STRIDE * n
    if model[b + 12] == 1.0:
        tx, ty, tz = model[b + 9], model[b + 10], model[b + 11]
        px += r00 * tx + r01 * ty + r02 * tz
        py += r10 * tx + r11 * ty + r12 * tz
        pz += r20 * tx + r21 * ty + r22 * tz
    else:
        r00, r01, r02, r10, r11, r12, r20, r21, r22, px, py, pz = _compose(
            model, b, r00, r01, r02, r10, r11, r12, r20, r21, r22, px, py, pz
        )
    for i in range(n):
        if model[1 + JOINT_STRIDE * i + 15] != PRISMATIC_CODE:
            zx, zy, zz = jac6[3, i], jac6[4, i], jac6[5, i]
            jac6[0, i] += zy * pz - zz * py
            jac6[1, i] += zz * px - zx * pz
            jac6[2, i] += zx * py - zy * px
    return r00, r01, r02, r10, r11, r12, r20, r21, r22, px, py, pz


@nb.njit(cache=True)
def task_rows_inline(pose, jac6, x, jac5):  # type: ignore[no-untyped-def]
    """Task coordinates x (5,) and the analytic Jacobian jac5 (5, n) from the tip pose and
    jac6. Returns cos(beta) = hypot(d_y, d_z); the angle rows are undefined at 0."""
    n = jac6.shape[1]
    dx, dy, dz = pose[2], pose[5], pose[8]  # jet = third column of the rotation
    cos2 = dy * dy + dz * dz
    cosb = math.sqrt(cos2)
    x[0] = pose[9]
    x[1] = pose[10]
    x[2] = pose[11]
    x[3] = math.atan2(-dy, dz)
    x[4] = math.atan2(dx, cosb)
    inv_cos2 = 1.0 / cos2 if cos2 > 0.0 else 0.0
    inv_cos = 1.0 / cosb if cosb > 0.0 else 0.0
    for i in range(n):
        wx, wy, wz = jac6[3, i], jac6[4, i], jac6[5, i]
        ddx = wy * dz - wz * dy  # d_dot = omega x d
        ddy = wz * dx - wx * dz
        ddz = wx * dy - wy * dx
        jac5[0, i] = jac6[0, i]
        jac5[1, i] = jac6[1, i]
        jac5[2, i] = jac6[2, i]
        jac5[3, i] = (dy * ddz - dz * ddy) * inv_cos2
        jac5[4, i] = ddx * inv_cos
    return cosb


OK = 0
BAD_LENGTH = 1
NOT_FINITE = 2


MAX_MAGNITUDE = 1e9  # as sprayarm._validate.MAX_MAGNITUDE


@nb.njit(cache=True, inline="always")
def check_vector(values, length):  # type: ignore[no-untyped-def]
    """OK, BAD_LENGTH or NOT_FINITE (NaN, inf or a magnitude beyond MAX_MAGNITUDE)."""
    if values.shape[0] != length:
        return BAD_LENGTH
    for i in range(length):
        if not abs(values[i]) <= MAX_MAGNITUDE:
            return NOT_FINITE
    return OK


@nb.njit(I64(IN1, MODEL, F2), cache=True)
def forward_kernel(q, model, pose_out):  # type: ignore[no-untyped-def]
    """Tip pose T_O_tip into pose_out (4, 4). Returns a status (OK, BAD_LENGTH, NOT_FINITE)."""
    status = check_vector(q, int(model[0]))
    if status != OK:
        return status
    jac6 = np.empty((6, q.shape[0]))
    pose = chain_inline(q, model, jac6)
    for r in range(3):
        for c in range(3):
            pose_out[r, c] = pose[3 * r + c]
        pose_out[r, 3] = pose[9 + r]
        pose_out[3, r] = 0.0
    pose_out[3, 3] = 1.0
    return OK


@njit_on_first_call(I64(IN1, MODEL, F2))
def geometric_jacobian_kernel(q, model, jac6_out):  # type: ignore[no-untyped-def]
    """Geometric Jacobian (6, n), rows [v; omega] in O. Returns a status."""
    status = check_vector(q, int(model[0]))
    if status != OK:
        return status
    chain_inline(q, model, jac6_out)
    return OK


@nb.njit(I64(IN1, MODEL, F1, F2), cache=True)
def task_kernel(q, model, x_out, jac5_out):  # type: ignore[no-untyped-def]
    """Task coordinates (5,) and task Jacobian (5, n). Returns a status."""
    status = check_vector(q, int(model[0]))
    if status != OK:
        return status
    jac6 = np.empty((6, q.shape[0]))
    pose = chain_inline(q, model, jac6)
    task_rows_inline(pose, jac6, x_out, jac5_out)
    return OK


@njit_on_first_call(nb.void(IN2, MODEL, F2, F3, I64), parallel=True)
def task_batch_kernel(qs, model, xs_out, jacs_out, blocks):  # type: ignore[no-untyped-def]
    """Task coordinates (B, 5) and Jacobians (B, 5, n) of B configurations (B, n).

    The batch is cut into `blocks` blocks (one per thread) so that each thread allocates
    its scratch Jacobian once."""
    count, n = qs.shape
    for block in nb.prange(blocks):
        jac6 = np.empty((6, n))
        for k in range(block * count // blocks, (block + 1) * count // blocks):
            pose = chain_inline(qs[k], model, jac6)
            task_rows_inline(pose, jac6, xs_out[k], jacs_out[k])
