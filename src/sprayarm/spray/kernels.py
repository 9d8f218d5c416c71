"""Compiled deposition kernels (Numba, cached): the concrete of a jet onto the wall cells.

The mathematics is that of model.py (process.md's model) and of reference.py, the plain
NumPy version the tests hold these kernels to (1e-12).

    deposit_series(cells, order, spheres, ranges, params, positions, jets, pump_on,
                   flow, dt, t0, stride, thickness, totals) -> status
        a time series of T nozzle poses, in blocks of `stride` samples (below)
    deposit_step(cells, order, spheres, ranges, params, position, jet, volume, time,
                 thickness, totals) -> status
        one deposit of `volume` [m^3] from one pose at `time` [s] (explicit circling)
    deposit_inline(...)  the same without checks, for other kernels (inline="always")

Both add to thickness (M,) [m], in the caller's cell order, and to totals (4,) [m^3]:
TOTAL_SPRAYED, TOTAL_ON_WALL, TOTAL_REBOUND, TOTAL_OVERSPRAY, with sprayed = on wall +
rebound + overspray up to rounding (overspray: the jet's part that meets no cell, beyond
the wall's edge, the cut-off or max distance; each deposit's overspray is its volume less
what stuck and bounced, and deposit_series sums the blocks with compensation, so the
balance closes to about 1e-16 of the volume).

Blocks: samples [k stride, (k + 1) stride) spray V = dt sum(pump_on_i flow_i) from the
pose of one sample, the one nearest to the volume's middle in time (sum i pump_on_i
flow_i / sum pump_on_i flow_i, halves rounded up), at that sample's time t0 + i dt.
stride = 1 is the time series as given; stride = 10 at 1 kHz deposits at 100 Hz: the
nozzle moves a few mm between deposits against a footprint sigma of about 150 mm, every
sample's concrete is placed (the volume is exact, only its place is rounded to within
half a block), and always from a pose the nozzle had (a jump of the path inside a block
is not averaged over).

Layouts (all float64 C-contiguous, read-only accepted where only read):
    cells (M, 8) in tree order: centre (3), unit normal (3), area [m^2], orientation
        rebound R_orient (rebound.py); tree position i is caller's cell order[i]
    spheres (N, 4), ranges (N, 2) int64: the tree of _tree.py
    params: pack_model (model.py, P_* indices)
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from sprayarm._jit import njit_on_first_call
from sprayarm.robot.kernels import IN1, IN2
from sprayarm.spray.model import (
    P_ANGLE_GAIN,
    P_CONE_COS,
    P_CONE_SIN,
    P_CUT2,
    P_EXPLICIT,
    P_FAR,
    P_FAR_SLOPE,
    P_INCIDENCE_AXIS,
    P_KAPPA2,
    P_KNEE_COS,
    P_MAX_DISTANCE,
    P_MAX_REBOUND,
    P_NEAR,
    P_NEAR_SLOPE,
    P_OMEGA,
    P_PHASE,
    P_TILT_COS,
    P_TILT_SIN,
    PARAMS_LENGTH,
)

CELL_STRIDE = 8
C_X, C_Y, C_Z, C_NX, C_NY, C_NZ, C_AREA, C_REBOUND = 0, 1, 2, 3, 4, 5, 6, 7
TOTAL_SPRAYED, TOTAL_ON_WALL, TOTAL_REBOUND, TOTAL_OVERSPRAY = 0, 1, 2, 3
TOTALS_LENGTH = 4
STACK_SIZE = 128  # DFS stack: depth + 2 entries suffice, depth <= 62

OK = 0
BAD_CELLS = 1  # cells not (M, 8), order or thickness not (M,)
BAD_TREE = 2  # spheres, ranges not (N, 4), (N, 2)
BAD_PARAMS = 3  # params not of PARAMS_LENGTH
BAD_SERIES = 4  # positions, jets not (T, 3), pump_on, flow not (T,); position, jet not (3,)
BAD_DT = 5  # dt not > 0
BAD_STRIDE = 6  # stride < 1
BAD_TOTALS = 7  # totals not (4,)
NOT_FINITE = 8  # a position, jet or flow is NaN, inf or beyond MAX_MAGNITUDE
BAD_JET = 9  # a jet is not a unit vector (| |d|^2 - 1 | > JET_TOLERANCE)
BAD_FLOW = 10  # a flow or volume is negative

MAX_MAGNITUDE = 1e9  # as sprayarm._validate.MAX_MAGNITUDE
JET_TOLERANCE = 4e-6  # on |d|^2: the Python checks allow | |d| - 1 | <= 1e-6

INV_TWO_PI = 1.0 / (2.0 * math.pi)

RO_I1 = nb.types.Array(nb.int64, 1, "C", readonly=True)
RO_I2 = nb.types.Array(nb.int64, 2, "C", readonly=True)
F1 = nb.float64[::1]
I64 = nb.int64
F64 = nb.float64


@nb.njit(cache=True, inline="always")
def circled_jet(dx, dy, dz, angle, tilt_cos, tilt_sin):  # type: ignore[no-untyped-def]
    """The jet tilted by the cone half angle (cos, sin) about the nozzle axis d, at the
    circling angle `angle` [rad] measured from e1 = normalise(a x d) towards e2 = d x e1,
    a = z (x when |d_z| >= 0.9). Returns the unit jet (3 floats)."""
    if abs(dz) < 0.9:
        e1x, e1y, e1z = -dy, dx, 0.0
    else:
        e1x, e1y, e1z = 0.0, -dz, dy
    scale = 1.0 / math.sqrt(e1x * e1x + e1y * e1y + e1z * e1z)
    e1x, e1y, e1z = e1x * scale, e1y * scale, e1z * scale
    e2x = dy * e1z - dz * e1y
    e2y = dz * e1x - dx * e1z
    e2z = dx * e1y - dy * e1x
    c = math.cos(angle) * tilt_sin
    s = math.sin(angle) * tilt_sin
    return (
        tilt_cos * dx + c * e1x + s * e2x,
        tilt_cos * dy + c * e1y + s * e2y,
        tilt_cos * dz + c * e1z + s * e2z,
    )


@nb.njit(cache=True, inline="always")
def _rebound(params, orientation, cos_incidence, distance):  # type: ignore[no-untyped-def]
    """rebound.py: R_orient + R_angle + R_distance clipped to [0, maximum]."""
    total = orientation
    below = params[P_KNEE_COS] - cos_incidence
    if below > 0.0:
        total += params[P_ANGLE_GAIN] * below
    if distance < params[P_NEAR]:
        total += params[P_NEAR_SLOPE] * (params[P_NEAR] - distance)
    elif distance > params[P_FAR]:
        total += params[P_FAR_SLOPE] * (distance - params[P_FAR])
    return min(max(total, 0.0), params[P_MAX_REBOUND])


@nb.njit(cache=True, inline="always", error_model="numpy")
def deposit_inline(  # type: ignore[no-untyped-def]
    cells, order, spheres, ranges, params, px, py, pz, dx, dy, dz, volume, thickness, totals, stack
):
    """Deposit `volume` [m^3] from the nozzle at p along the unit jet d (no checks).
    stack: int64 scratch of at least the tree depth + 2 entries."""
    inv_kappa2 = 1.0 / params[P_KAPPA2]
    cut2 = params[P_CUT2]
    knee_cos2 = params[P_KNEE_COS] * params[P_KNEE_COS]
    cone_cos = params[P_CONE_COS]
    cone_sin = params[P_CONE_SIN]
    max_distance = params[P_MAX_DISTANCE]
    axis_incidence = params[P_INCIDENCE_AXIS] != 0.0
    first_leaf = (spheres.shape[0] - 1) // 2
    stuck = 0.0
    bounced = 0.0
    top = 0
    stack[0] = 0
    while top >= 0:
        k = stack[top]
        top -= 1
        radius = spheres[k, 3]
        if radius < 0.0:
            continue
        vx = spheres[k, 0] - px
        vy = spheres[k, 1] - py
        vz = spheres[k, 2] - pz
        along = vx * dx + vy * dy + vz * dz
        if along + radius <= 0.0 or along - radius > max_distance:
            continue
        wx = vx - along * dx
        wy = vy - along * dy
        wz = vz - along * dz
        # distance from the sphere's centre to the cut-off cone, a lower bound
        if math.sqrt(wx * wx + wy * wy + wz * wz) * cone_cos - along * cone_sin >= radius:
            continue
        if k < first_leaf:
            stack[top + 1] = 2 * k + 2
            stack[top + 2] = 2 * k + 1
            top += 2
            continue
        for i in range(ranges[k, 0], ranges[k, 1]):
            vx = cells[i, C_X] - px
            vy = cells[i, C_Y] - py
            vz = cells[i, C_Z] - pz
            distance = vx * dx + vy * dy + vz * dz  # l of process.md [m]
            if not (distance > 0.0) or distance > max_distance:
                continue
            wx = vx - distance * dx
            wy = vy - distance * dy
            wz = vz - distance * dz
            r2 = wx * wx + wy * wy + wz * wz
            inv_distance = 1.0 / distance
            inv_variance = inv_kappa2 * inv_distance * inv_distance  # 1 / sigma_eff^2
            if r2 * inv_variance >= cut2:
                continue
            nx = cells[i, C_NX]
            ny = cells[i, C_NY]
            nz = cells[i, C_NZ]
            if axis_incidence:
                factor = -(nx * dx + ny * dy + nz * dz)
                cos_incidence = factor
            else:
                facing = -(nx * vx + ny * vy + nz * vz)
                factor = facing * inv_distance
                cos_incidence = 1.0  # only needed below the knee of the rebound curve
                v2 = vx * vx + vy * vy + vz * vz
                if facing * facing < knee_cos2 * v2:
                    cos_incidence = facing / math.sqrt(v2)
            if not (factor > 0.0):
                continue
            density = factor * INV_TWO_PI * inv_variance * math.exp(-0.5 * r2 * inv_variance)  # [1/m^2]
            layer = volume * density  # [m] reaching the cell
            share = layer * cells[i, C_AREA]  # [m^3]
            rebound = _rebound(params, cells[i, C_REBOUND], cos_incidence, distance)
            thickness[order[i]] += (1.0 - rebound) * layer
            bounced += rebound * share
            stuck += (1.0 - rebound) * share
    totals[TOTAL_SPRAYED] += volume
    totals[TOTAL_ON_WALL] += stuck
    totals[TOTAL_REBOUND] += bounced
    totals[TOTAL_OVERSPRAY] += volume - stuck - bounced  # the step's balance closes exactly


@nb.njit(cache=True, inline="always")
def _check_wall(cells, order, spheres, ranges, params, thickness, totals):  # type: ignore[no-untyped-def]
    count = cells.shape[0]
    if cells.shape[1] != CELL_STRIDE or order.shape[0] != count or thickness.shape[0] != count:
        return BAD_CELLS
    nodes = spheres.shape[0]
    if spheres.shape[1] != 4 or ranges.shape[0] != nodes or ranges.shape[1] != 2 or nodes % 2 != 1:
        return BAD_TREE
    if params.shape[0] != PARAMS_LENGTH:
        return BAD_PARAMS
    if totals.shape[0] != TOTALS_LENGTH:
        return BAD_TOTALS
    return OK


@nb.njit(cache=True, inline="always")
def _check_pose(positions, jets, k):  # type: ignore[no-untyped-def]
    """OK, NOT_FINITE or BAD_JET for row k of positions and jets (each (T, 3))."""
    for a in range(3):
        if not (abs(positions[k, a]) <= MAX_MAGNITUDE and abs(jets[k, a]) <= MAX_MAGNITUDE):
            return NOT_FINITE
    norm2 = jets[k, 0] * jets[k, 0] + jets[k, 1] * jets[k, 1] + jets[k, 2] * jets[k, 2]
    if not (abs(norm2 - 1.0) <= JET_TOLERANCE):
        return BAD_JET
    return OK


@nb.njit(cache=True, inline="always")
def _jet_at(params, dx, dy, dz, time):  # type: ignore[no-untyped-def]
    if params[P_EXPLICIT] != 0.0:
        angle = params[P_OMEGA] * time + params[P_PHASE]
        return circled_jet(dx, dy, dz, angle, params[P_TILT_COS], params[P_TILT_SIN])
    return dx, dy, dz


@njit_on_first_call(
    I64(IN2, RO_I1, IN2, RO_I2, IN1, IN1, IN1, F64, F64, F1, F1), live=True, error_model="numpy"
)
def deposit_step(cells, order, spheres, ranges, params, position, jet, volume, time, thickness, totals):  # type: ignore[no-untyped-def]
    """One deposit of `volume` [m^3] >= 0 from position (3,) [m] along the unit jet (3,)
    at `time` [s] (the circling angle when explicit). Returns a status (OK, BAD_*,
    NOT_FINITE); the outputs are untouched unless OK."""
    status = _check_wall(cells, order, spheres, ranges, params, thickness, totals)
    if status != OK:
        return status
    if position.shape[0] != 3 or jet.shape[0] != 3:
        return BAD_SERIES
    status = _check_pose(position.reshape((1, 3)), jet.reshape((1, 3)), 0)
    if status != OK:
        return status
    if not (abs(time) <= MAX_MAGNITUDE and abs(volume) <= MAX_MAGNITUDE):
        return NOT_FINITE
    if volume < 0.0:
        return BAD_FLOW
    stack = np.empty(STACK_SIZE, dtype=np.int64)
    dx, dy, dz = _jet_at(params, jet[0], jet[1], jet[2], time)
    deposit_inline(
        cells,
        order,
        spheres,
        ranges,
        params,
        position[0],
        position[1],
        position[2],
        dx,
        dy,
        dz,
        volume,
        thickness,
        totals,
        stack,
    )
    return OK


@njit_on_first_call(
    I64(IN2, RO_I1, IN2, RO_I2, IN1, IN2, IN2, IN1, IN1, F64, F64, I64, F1, F1),
    live=False,
    error_model="numpy",
)
def deposit_series(  # type: ignore[no-untyped-def]
    cells, order, spheres, ranges, params, positions, jets, pump_on, flow, dt, t0, stride, thickness, totals
):
    """Deposit a time series: positions, jets (T, 3), pump_on (T,) (0: off), flow (T,)
    [m^3/s], sample period dt [s], time of sample 0 t0 [s], in blocks of `stride`
    samples (module docstring). Returns a status (OK, BAD_*, NOT_FINITE); the outputs are
    untouched unless OK (the whole series is checked first)."""
    status = _check_wall(cells, order, spheres, ranges, params, thickness, totals)
    if status != OK:
        return status
    count = positions.shape[0]
    if positions.shape[1] != 3 or jets.shape[0] != count or jets.shape[1] != 3:
        return BAD_SERIES
    if pump_on.shape[0] != count or flow.shape[0] != count:
        return BAD_SERIES
    if not (dt > 0.0):
        return BAD_DT
    if stride < 1:
        return BAD_STRIDE
    if not (abs(t0) <= MAX_MAGNITUDE):
        return NOT_FINITE
    for k in range(count):  # nothing is touched unless the whole series is good
        status = _check_pose(positions, jets, k)
        if status != OK:
            return status
        if not (abs(flow[k]) <= MAX_MAGNITUDE and abs(pump_on[k]) <= MAX_MAGNITUDE):
            return NOT_FINITE
        if flow[k] < 0.0:
            return BAD_FLOW
    stack = np.empty(STACK_SIZE, dtype=np.int64)
    step = np.zeros(TOTALS_LENGTH)  # one block's totals
    running = np.zeros(TOTALS_LENGTH)  # compensated sums over the blocks (Neumaier)
    compensation = np.zeros(TOTALS_LENGTH)
    for first in range(0, count, stride):
        last = min(first + stride, count)
        volume = 0.0
        moment = 0.0
        for i in range(first, last):
            if pump_on[i] != 0.0:
                volume += flow[i] * dt
                moment += (i - first) * flow[i] * dt
        if not (volume > 0.0):
            continue
        k = first + math.floor(moment / volume + 0.5)  # the sample at the volume's middle
        dx, dy, dz = _jet_at(params, jets[k, 0], jets[k, 1], jets[k, 2], t0 + k * dt)
        step[:] = 0.0
        deposit_inline(
            cells,
            order,
            spheres,
            ranges,
            params,
            positions[k, 0],
            positions[k, 1],
            positions[k, 2],
            dx,
            dy,
            dz,
            volume,
            thickness,
            step,
            stack,
        )
        for j in range(TOTALS_LENGTH):
            total = running[j] + step[j]
            if abs(running[j]) >= abs(step[j]):
                compensation[j] += (running[j] - total) + step[j]
            else:
                compensation[j] += (step[j] - total) + running[j]
            running[j] = total
    for j in range(TOTALS_LENGTH):
        totals[j] += running[j] + compensation[j]
    return OK
