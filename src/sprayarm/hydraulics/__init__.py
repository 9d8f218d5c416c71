"""Valves, cylinders, pump, flow sharing and oil use: the simulated hydraulic plant.

    params = load_hydraulics(robot)      # the `hydraulics:` section of the robot's file
    plant = Plant(params, q0)            # state q, qdot, spool
    result = plant.step(command, dt)     # PlantStep(q, qdot, spool, flows_m3s, ...)

Numba kernels for a compiled loop: `sprayarm.hydraulics.kernels` (packed layout there).
"""

from sprayarm.hydraulics._actuators import M3S_TO_LPM
from sprayarm.hydraulics.kernels import pack_hydraulics
from sprayarm.hydraulics.oil import (
    OilUse,
    OilVolume,
    flow_history_volume,
    oil_flow,
    paper_coefficients,
    paper_oil_use,
    path_oil_volume,
)
from sprayarm.hydraulics.params import LEVER, ROTARY, TELESCOPE, HydraulicParams, Pump, load_hydraulics
from sprayarm.hydraulics.plant import FlowDemand, Plant, PlantStep

__all__ = [
    "LEVER",
    "M3S_TO_LPM",
    "ROTARY",
    "TELESCOPE",
    "FlowDemand",
    "HydraulicParams",
    "OilUse",
    "OilVolume",
    "Plant",
    "PlantStep",
    "Pump",
    "flow_history_volume",
    "load_hydraulics",
    "oil_flow",
    "pack_hydraulics",
    "paper_coefficients",
    "paper_oil_use",
    "path_oil_volume",
]
