"""The machine interface: what the controller reads from and writes to, one tick at a time.

A backend reads the encoders (`read() -> q_meas (n,)`) before the controller step and
writes the valve commands (`write(command (n,) in [-1, 1])`) after it; `shutdown()`
closes every valve and is idempotent. Backends are named and imported on first use:

- `sim`: the hydraulic plant in process (machine.simulated, machine.kernels), the default.
- `canopen`: CiA 408 valves and CiA 406 encoders over a CAN bus (machine.canopen, python-can
  and canopen): the `virtual` interface by default, where simulated nodes driven by the
  same plant answer in the same process; any python-can interface and channel by name.

Both take (hydraulics, q0, *, dt, substeps, seed). The batch runs compose the compiled
machine step of `sim` with the controller step in one loop (runtime.loop); a backend on a
bus plugs in behind the same two calls (docs/machine.md).
"""

from __future__ import annotations

import importlib
from typing import Any, Protocol

from numpy.typing import NDArray

from sprayarm.errors import InputError

#: backend name -> "module:class", imported on first use
BACKENDS = {
    "sim": "sprayarm.machine.simulated:SimulatedMachine",
    "canopen": "sprayarm.machine.canopen.backend:CanopenMachine",
}


class Machine(Protocol):
    """What the controller needs of a machine."""

    name: str

    def read(self) -> NDArray[Any]: ...
    def write(self, command: Any) -> Any: ...
    def shutdown(self) -> None: ...


def backend(name: str) -> type[Any]:
    """The class of the named backend. Raises InputError for an unknown name."""
    if not isinstance(name, str) or name not in BACKENDS:
        raise InputError(f"machine backend {name!r} is not known; valid: {', '.join(sorted(BACKENDS))}")
    module, _, attribute = BACKENDS[name].partition(":")
    cls: type[Any] = getattr(importlib.import_module(module), attribute)
    return cls


__all__ = ["BACKENDS", "Machine", "backend"]
