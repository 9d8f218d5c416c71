"""The `canopen` machine backend: CiA 408 valves and CiA 406 encoders on a CAN bus.

- `CanopenMachine` (backend): the CANopen master behind the machine interface
  (read/write/shutdown), with NMT start-up, device checks, heartbeat consumer, SYNC, PDOs,
  EMCY decoding and the bus counts.
- `SimulatedNodes` (nodes): the arm's valves and encoders driven by the hydraulic plant,
  answering on the bus; `NodesProcess` (nodes_process) runs them in a process of their
  own on a pipe bus (pipe_bus.PipeBus), the default of the virtual interface.
- dictionary: the EDS files (descriptions/sc30/*.eds) and the PDO layouts; profiles: the
  CiA 408 device state machine, EMCY codes and scaling.

See docs/machine.md.
"""

from __future__ import annotations

from sprayarm.machine.canopen.backend import BusFault, BusFigures, CanopenMachine
from sprayarm.machine.canopen.nodes import NodeFaults, SimulatedNodes
from sprayarm.machine.canopen.nodes_process import NodesProcess, NodesProcessError
from sprayarm.machine.canopen.profiles import Emergency, ValveState, ValveStateMachine

__all__ = [
    "BusFault",
    "BusFigures",
    "CanopenMachine",
    "Emergency",
    "NodeFaults",
    "NodesProcess",
    "NodesProcessError",
    "SimulatedNodes",
    "ValveState",
    "ValveStateMachine",
]
