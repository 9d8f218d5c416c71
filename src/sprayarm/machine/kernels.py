"""The compiled machine step of the simulated machine: the plant and its encoders.

A machine backend does two things a tick: `read` the encoders before the controller
step, `write` the valve commands after it. For the simulated machine (`sim`), reading is
the encoder model (quantisation and noise, hydraulics.kernels.encoder_read_inline) of the
true joints, and writing advances the hydraulic plant (valves, pump with flow sharing,
cylinders) by one control period in sub-steps (plant_advance_inline). Both are compiled
functions that allocate nothing, called by the fast loop (runtime.loop) beside the
controller step; the CANopen backend puts a bus in their place.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np
from numpy.typing import NDArray

from sprayarm._jit import UNCOUNTED
from sprayarm.hydraulics.kernels import encoder_read_inline, plant_advance_inline

FloatArray = NDArray[np.float64]


class PlantState(NamedTuple):
    """The simulated arm's true state (updated in place by plant_write_inline)."""

    q: FloatArray  # (n,) true joint positions [rad, m]
    qdot: FloatArray  # (n,) true joint velocities
    spool: FloatArray  # (n,) valve spool positions in [-1, 1]
    flows: FloatArray  # (n,) signed oil flow per actuator [m^3/s]


class PlantParams(NamedTuple):
    """The simulated machine's constants."""

    hydraulics: FloatArray  # hydraulics.pack_hydraulics
    dt: float  # control period [s]
    substeps: int  # plant sub-steps per control period


class PlantOutcome(NamedTuple):
    """The pump in the tick just simulated."""

    demand: float  # oil the valves asked for [m^3/s]
    supply: float  # the pump's supply factor: 1 = enough oil, < 1 the valves share it


def plant_state(q0: FloatArray) -> PlantState:
    """The arm at rest at q0 (n,)."""
    n = len(q0)
    return PlantState(np.array(q0, dtype=np.float64), np.zeros(n), np.zeros(n), np.zeros(n))


# called by the fast loop, not inlined into its Numba IR (that cost compile time on a first
# run); the loop's error model (numpy: a division by zero gives inf, not an exception);
# without reference counting (sprayarm._jit.UNCOUNTED: they allocate nothing): counting
# each array of their tuples in and out cost the two about 0.1 us a tick
@nb.njit(cache=True, error_model="numpy", **UNCOUNTED)
def plant_read_inline(plant, params, noise, q_meas):  # type: ignore[no-untyped-def]
    """The encoders (n,) into q_meas: the true joints quantised, with noise (n,) of
    standard normals drawn beforehand (a seed fixes the run)."""
    encoder_read_inline(plant.q, noise, params.hydraulics, q_meas)


@nb.njit(cache=True, error_model="numpy", **UNCOUNTED)
def plant_write_inline(plant, params, command):  # type: ignore[no-untyped-def]
    """Apply the valve commands (n,) in [-1, 1] for one control period: the plant
    advances by params.dt. Returns the PlantOutcome of the period."""
    demand, supply = plant_advance_inline(
        plant.q, plant.qdot, plant.spool, command, params.dt, params.substeps, params.hydraulics, plant.flows
    )
    return PlantOutcome(demand, supply)


@nb.njit(cache=True)
def plant_read(plant, params, noise, q_meas):  # type: ignore[no-untyped-def]
    """Entry point of plant_read_inline from Python."""
    plant_read_inline(plant, params, noise, q_meas)


@nb.njit(cache=True)
def plant_write(plant, params, command):  # type: ignore[no-untyped-def]
    """Entry point of plant_write_inline from Python."""
    return plant_write_inline(plant, params, command)
