"""Plain NumPy deposition: the readable reference of kernels.py, used by the tests.

Every cell is evaluated at every deposit (no tree), straight from model.py's equations,
the WallCells and the SprayModel (not from the packed arrays, so the tests also check the
packing and the tree).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sprayarm.spray.cells import WallCells
from sprayarm.spray.deposition import SprayResult
from sprayarm.spray.model import SprayModel

FloatArray = NDArray[np.float64]


class Rates(NamedTuple):
    """One pose spraying Q [m^3/s]: per cell (M,)."""

    arriving_m_s: FloatArray  # layer rate reaching the cell, Q c / (2 pi sigma^2) exp(...) [m/s]
    rebound: FloatArray  # rebound fraction R (0 where nothing arrives)
    thickness_m_s: FloatArray  # (1 - R) arriving [m/s]


def rates(cells: WallCells, model: SprayModel, position: Any, jet: Any, flow_m3s: float) -> Rates:
    """The deposition rates of process.md for the nozzle at position (3,) [m] with the unit
    jet (3,) as given (no circling applied here)."""
    p = np.asarray(position, dtype=float)
    d = np.asarray(jet, dtype=float)
    v = cells.centres - p  # (M, 3)
    distance = v @ d  # l (M,)
    radial = v - distance[:, None] * d
    r2 = np.einsum("ij,ij->i", radial, radial)
    variance = model.effective_spread**2 * distance**2  # sigma_eff^2 (M,)
    facing = -np.einsum("ij,ij->i", cells.normals, v)  # -n . v
    with np.errstate(divide="ignore", invalid="ignore"):
        if model.incidence == "axis":
            factor = -(cells.normals @ d)
            cos_incidence = factor
        else:
            factor = facing / distance
            cos_incidence = facing / np.sqrt(np.einsum("ij,ij->i", v, v))
        receives = (
            (distance > 0.0)
            & (distance <= model.max_distance_m)
            & (r2 < model.cutoff_sigmas**2 * variance)
            & (factor > 0.0)
        )
        density = np.where(
            receives, factor / (2.0 * math.pi * variance) * np.exp(-0.5 * r2 / variance), 0.0
        )  # [1/m^2]
    arriving = flow_m3s * density
    normal_up = cells.normals @ np.asarray(model.up, dtype=float)
    rebound = np.where(receives, model.rebound.fraction(cos_incidence, distance, normal_up), 0.0)
    return Rates(arriving, rebound, (1.0 - rebound) * arriving)


def circled_jets(jets: Any, times_s: Any, model: SprayModel) -> FloatArray:
    """Jets (T, 3) tilted by the cone half angle about themselves at the circling angle
    2 pi f t + phase (kernels.circled_jet), times (T,) [s]."""
    d = np.atleast_2d(np.asarray(jets, dtype=float))
    angle = (
        2.0 * math.pi * model.circling_frequency_hz * np.asarray(times_s, dtype=float)
        + model.circling_phase_rad
    )
    near_z = np.abs(d[:, 2]) >= 0.9
    zero = np.zeros(len(d))
    e1 = np.where(
        near_z[:, None],
        np.column_stack([zero, -d[:, 2], d[:, 1]]),  # x cross d
        np.column_stack([-d[:, 1], d[:, 0], zero]),  # z cross d
    )
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(d, e1)
    tilt = model.cone_half_angle_rad
    return np.asarray(
        math.cos(tilt) * d + math.sin(tilt) * (np.cos(angle)[:, None] * e1 + np.sin(angle)[:, None] * e2),
        dtype=np.float64,
    )


def spray(
    cells: WallCells,
    model: SprayModel,
    positions: Any,
    jets: Any,
    pump_on: Any,
    flow_m3s: Any,
    dt_s: float,
    *,
    stride: int = 1,
    t0_s: float = 0.0,
) -> SprayResult:
    """Deposition.spray without the tree: blocks of `stride` samples (kernels.py)."""
    positions = np.asarray(positions, dtype=float)
    jets = np.asarray(jets, dtype=float)
    count = len(positions)
    pump = np.broadcast_to(np.asarray(pump_on, dtype=bool), (count,))
    flow = np.broadcast_to(np.asarray(flow_m3s, dtype=float), (count,))
    thickness = np.zeros(cells.count)
    sprayed: list[float] = []  # per block, summed exactly (math.fsum) at the end
    on_wall: list[float] = []
    bounced: list[float] = []
    overspray: list[float] = []
    for first in range(0, count, stride):
        last = min(first + stride, count)
        volume = moment = 0.0
        for i in range(first, last):
            if pump[i]:
                volume += flow[i] * dt_s
                moment += (i - first) * flow[i] * dt_s
        if not volume > 0.0:
            continue
        sprayed.append(volume)
        k = first + math.floor(moment / volume + 0.5)  # the sample at the volume's middle
        jet = jets[k]
        if model.circling == "explicit":
            jet = circled_jets(jet, [t0_s + k * dt_s], model)[0]
        step = rates(cells, model, positions[k], jet, volume)  # volume over one "second"
        arrived = step.arriving_m_s * cells.areas
        thickness += step.thickness_m_s
        stuck = float(np.sum((1.0 - step.rebound) * arrived))
        rebound = float(np.sum(step.rebound * arrived))
        on_wall.append(stuck)
        bounced.append(rebound)
        overspray.append(volume - stuck - rebound)
    return SprayResult(thickness, *(math.fsum(values) for values in (sprayed, on_wall, bounced, overspray)))
