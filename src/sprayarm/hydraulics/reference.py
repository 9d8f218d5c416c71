"""Plain NumPy hydraulic plant: the readable reference of the kernels (kernels.py), used by
the tests. Same equations, vectorised over the joints, computed from `HydraulicParams`
and geometry.py rather than from the packed array (so the tests also check the packing).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sprayarm.hydraulics.geometry import displacement
from sprayarm.hydraulics.params import HydraulicParams

FloatArray = NDArray[np.float64]


class ReferenceStep(NamedTuple):
    """State after `advance` and what the step drew from the pump."""

    q: FloatArray  # (n,) [rad] or [m]
    qdot: FloatArray  # (n,) velocity of the last sub-step [rad/s] or [m/s]
    spool: FloatArray  # (n,) spool positions in [-1, 1]
    flows: FloatArray  # (n,) signed flow per joint averaged over dt [m^3/s]
    pump_demand_m3s: float  # demand averaged over dt [m^3/s]
    supply_factor: float  # flow-sharing factor averaged over the sub-steps


def spool_target(params: HydraulicParams, command: Any) -> FloatArray:
    """Deadband-processed command: 0 for |c| <= deadband (and NaN), linear to +-1 at the
    saturation, +-1 beyond; commands are clipped to [-1, 1] first."""
    c = np.clip(np.asarray(command, dtype=float), -1.0, 1.0)
    magnitude = np.abs(c)
    inside = ~(magnitude > params.deadband)
    opening = np.minimum((magnitude - params.deadband) * (1.0 / (params.saturation - params.deadband)), 1.0)
    return np.where(inside, 0.0, np.where(c > 0.0, opening, -opening))


def _valve_flow(params: HydraulicParams, spool: FloatArray, q: FloatArray) -> FloatArray:
    flow = params.rated_flow_m3s * spool
    blocked = ((flow > 0.0) & (q >= params.upper)) | ((flow < 0.0) & (q <= params.lower))
    return np.where(blocked, 0.0, flow)


def advance(
    params: HydraulicParams, q: Any, qdot: Any, spool: Any, command: Any, dt: float, substeps: int
) -> ReferenceStep:
    """The plant of kernels.plant_advance_inline over dt [s] in `substeps` sub-steps."""
    q = np.array(q, dtype=float)
    qdot = np.array(qdot, dtype=float)
    spool = np.array(spool, dtype=float)
    count = max(int(substeps), 1)
    h = dt / count
    target = spool_target(params, command)
    gain = np.minimum(h * (1.0 / params.spool_time_constant_s), 1.0)
    pump = params.pump.max_flow_m3s
    flows = np.zeros_like(q)
    demand_total = factor_total = 0.0
    for _ in range(count):
        spool = spool + (target - spool) * gain
        flow = _valve_flow(params, spool, q)
        demand = float(np.sum(np.abs(flow)))
        factor = pump / demand if demand > pump else 1.0
        flow = flow * factor
        d = displacement(params, q, flow)
        moving = (flow != 0.0) & (d > 0.0)
        flow = np.where(moving, flow, 0.0)
        velocity = np.where(moving, flow / np.where(moving, d, 1.0), 0.0)
        moved = q + velocity * h
        over = (velocity > 0.0) & (moved > params.upper)
        under = (velocity < 0.0) & (moved < params.lower)
        stop = np.where(over, params.upper, np.where(under, params.lower, moved))
        clamped = over | under
        actual = (stop - q) / h
        safe = np.where(clamped, velocity, 1.0)
        flow = np.where(clamped, flow * (actual / safe), flow)
        velocity = np.where(clamped, actual, velocity)
        q, qdot = stop, velocity
        flows += flow
        demand_total += demand
        factor_total += factor
    inverse = 1.0 / count
    return ReferenceStep(q, qdot, spool, flows * inverse, demand_total * inverse, factor_total * inverse)


def steady_velocity(params: HydraulicParams, q: Any, command: Any) -> FloatArray:
    """The joint velocity a constant command gives once the spool has settled (no flow
    sharing, no stops), shape (n,)."""
    flow = params.rated_flow_m3s * spool_target(params, command)
    d = displacement(params, q, flow)
    return np.where(flow != 0.0, flow / d, 0.0)


def valve_command_for_velocity(params: HydraulicParams, q: Any, qdot_wanted: Any) -> FloatArray:
    """The command giving qdot_wanted in steady state (deadband compensated), in [-1, 1]."""
    wanted = np.asarray(qdot_wanted, dtype=float)
    opening = np.minimum(np.abs(wanted) * displacement(params, q, wanted) / params.rated_flow_m3s, 1.0)
    command = np.minimum(params.deadband + opening * (params.saturation - params.deadband), 1.0)
    moving = (wanted > 0.0) | (wanted < 0.0)
    return np.where(moving, np.where(wanted > 0.0, command, -command), 0.0)


def velocity_capacity(params: HydraulicParams, q: Any) -> FloatArray:
    """Velocity at full valve opening, the smaller of both directions, shape (n,)."""
    largest = np.maximum(displacement(params, q, 1.0), displacement(params, q, -1.0))
    return np.where(largest > 0.0, params.rated_flow_m3s / np.where(largest > 0.0, largest, 1.0), 0.0)


def flow_for_velocity(params: HydraulicParams, q: Any, qdot: Any) -> tuple[FloatArray, float]:
    """(|Q_i| (n,) [m^3/s], their sum) needed for qdot at q."""
    qdot = np.asarray(qdot, dtype=float)
    flows = np.abs(qdot) * displacement(params, q, qdot)
    return flows, float(np.sum(flows))


def encoder_read(params: HydraulicParams, q: Any, noise: Any) -> FloatArray:
    """q quantized to the encoder resolution (nearest count, halves up) + noise * sigma."""
    counts = np.floor(np.asarray(q, dtype=float) * (1.0 / params.encoder_step) + 0.5)
    return np.asarray(
        counts * params.encoder_step + np.asarray(noise, dtype=float) * params.encoder_noise_sigma
    )
