"""The fault campaign: the 24 fault-injection cases of the safety requirements run over
the real code path, each judged by what the arm, the valves and the pump did and by what
was recorded (docs/machine.md lists them with their records).

- machine_side: the machine backends (`sim`, `canopen` over the virtual bus): encoder
  plausibility, bus-off, heartbeats, the valves' own deadline and faults (cases 5-7, 9-12);
- session_side: a whole headless session with its protocol: the space mouse unplugged,
  the device's clock 10 s off, a stalled loop (cases 1, 2, 18);
- controller_side: the live controller (runtime.controller) with the simulated machine or
  a machine backend, recorded in a protocol as a live session records it: silence, NaN
  and inf, a joint outside its range, the pump, a stuck joint, the singularity, a
  hardware fault and its reset, a mode change while moving, the e-stop in automatic
  spraying, and the encoder faults of 5 and 6 judged by the controller's own supervisor
  (3-6, 8, 13-17, 24);
- scan_side: the scanner, the measuring process and the wall model (19-21);
- protocol_side: the host's parameter changes and the protocol through a power loss (22, 23).

`run_campaign(out)` (`sprayarm faults --out DIR`) writes faults.json (one FaultRecord a
record) and faults.md (the table, the details).
"""

from __future__ import annotations

from typing import Any

#: The package's names and the modules they come from (imported on first use, so that a
#: child process running one module, e.g. power_loss, does not load the whole campaign).
_EXPORTS = {
    "cases": "campaign", "run_campaign": "campaign", "table": "campaign",
    "DT": "machine_side", "MOVE": "machine_side", "EncoderCheck": "machine_side",
    "Context": "records", "FaultRecord": "records",
}  # fmt: skip

__all__ = ["DT", "MOVE", "Context", "EncoderCheck", "FaultRecord", "cases", "run_campaign", "table"]


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
