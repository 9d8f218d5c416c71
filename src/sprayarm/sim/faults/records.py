"""The record of one case of the fault campaign (faults.json) and what every case gets."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from sprayarm.hydraulics import HydraulicParams
from sprayarm.robot import Robot

FloatArray = NDArray[np.float64]
#: Where a case finds the fault recorded (FaultRecord.recorded_in).
PROTOCOL = "protocol"  # the session's protocol database, read back (runtime.protocol)
SCAN_CLOUD = "scan cloud"  # the statuses of the scan's readings (tunnel.measuring.ScanCloud)


@dataclass(frozen=True)
class FaultRecord:
    """One case of the campaign (faults.json). detected_after_ticks: control ticks from
    the injection to the first sign of it (an event, a fault, a rejected sample); None:
    not detected. safe_state: the safe state of the case was reached (valves closed, arm
    held, pump off, as the case needs). needs_operator: nothing moved again until an
    operator's action. in_protocol: the fault is recorded where `recorded_in` says.
    detail: the fault as recorded, or what is missing when the case fails."""

    case: int  # number in the list of safety cases
    name: str
    backend: str
    detected_after_ticks: int | None
    safe_state: bool
    needs_operator: bool
    in_protocol: bool
    passed: bool
    detail: str
    recorded_in: str = PROTOCOL


@dataclass(frozen=True)
class Context:
    """What every case gets: the arm, its hydraulics, a start in mid-range of every joint
    (n,) and a folder for the cases' protocols."""

    robot: Robot
    hydraulics: HydraulicParams
    q0: FloatArray
    work: Path


CaseFunction = Callable[[Context], FaultRecord]


def judged(
    case: int,
    name: str,
    backend: str,
    detected: int | None,
    safe: bool,
    held: bool,
    logged: bool,
    detail: str,
    *,
    recorded_in: str = PROTOCOL,
    missing: str = "",
) -> FaultRecord:
    """A record that passes when the fault was detected, the safe state reached, nothing
    moved without the operator, the fault recorded, and nothing is `missing` (the
    behaviour the code does not have yet, said in the detail)."""
    passed = detected is not None and safe and held and logged and not missing
    text = detail if not missing else f"{detail}; missing: {missing}"
    return FaultRecord(case, name, backend, detected, safe, held, logged, passed, text, recorded_in)
