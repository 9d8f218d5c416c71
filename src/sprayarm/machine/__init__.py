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
from dataclasses import dataclass
from typing import Any, Protocol

from numpy.typing import NDArray

from sprayarm.errors import InputError

#: the bit rates a classic CAN bus may have [bit/s]
BITRATE_RANGE_BPS = (10_000, 1_000_000)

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


@dataclass(frozen=True)
class MachineSettings:
    """Which backend drives the arm and, for `canopen`, on which bus: a site file's
    `machine:` section (runtime.parameters.site_machine), or these defaults.

    backend: a name of BACKENDS. can_interface, can_channel: python-can's names (`virtual`
    and a fresh channel by default: simulated nodes answer); can_bitrate_bps: the bus's bit
    rate [bit/s], handed to interfaces that set it (socketcan's is set with `ip link`) and
    the rate the loop's traffic is checked against (None: not checked)."""

    backend: str = "sim"
    can_interface: str = "virtual"
    can_channel: str | None = None
    can_bitrate_bps: int | None = None

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise InputError(
                f"machine backend {self.backend!r} is not known; valid: {', '.join(sorted(BACKENDS))}"
            )

    def options(self) -> dict[str, Any]:
        """The backend's keyword arguments for the bus (none for `sim`)."""
        if not self.on_a_bus:
            return {}
        return {"interface": self.can_interface, "channel": self.can_channel, "bitrate": self.can_bitrate_bps}

    def describe(self) -> str:
        """A line for an operator: the backend and its bus."""
        if not self.on_a_bus:
            return "sim (the simulated plant)"
        if self.can_interface == "virtual":
            return f"{self.backend} on the virtual bus (simulated nodes)"
        rate = "" if self.can_bitrate_bps is None else f" at {self.can_bitrate_bps / 1e3:g} kbit/s"
        return f"{self.backend} on {self.can_interface} {self.can_channel}{rate}"

    @property
    def on_a_bus(self) -> bool:
        """True for a backend on a bus (it has bus counts and can record a bus log)."""
        return self.backend != "sim"


def settings(machine: str | MachineSettings | None, site: MachineSettings | None = None) -> MachineSettings:
    """The settings of a run: `machine` (a backend's name, e.g. from --machine, or whole
    settings) over a site file's. The site's bus goes with the site's backend: a name other
    than the site's gives that backend's defaults."""
    base = site if site is not None else MachineSettings()
    if machine is None:
        return base
    if isinstance(machine, MachineSettings):
        return machine
    if not isinstance(machine, str):
        raise InputError(f"machine: {machine!r}; expected a backend's name: {', '.join(sorted(BACKENDS))}")
    return base if machine == base.backend else MachineSettings(machine)


def backend(name: str) -> type[Any]:
    """The class of the named backend. Raises InputError for an unknown name."""
    if not isinstance(name, str) or name not in BACKENDS:
        raise InputError(f"machine backend {name!r} is not known; valid: {', '.join(sorted(BACKENDS))}")
    module, _, attribute = BACKENDS[name].partition(":")
    cls: type[Any] = getattr(importlib.import_module(module), attribute)
    return cls


def open_machine(
    chosen: MachineSettings,
    hydraulics: Any,
    q0: Any,
    *,
    dt: float,
    seed: int = 0,
    can_log: Any = None,
    nodes_priority: int | None = None,
) -> Any:
    """The backend of `chosen` for a live controller, started (on a bus: its nodes checked
    and started), or None for `sim`, whose plant the controller runs in its compiled tick.
    can_log: a file of all bus traffic, which only a backend on a bus has; nodes_priority:
    SCHED_FIFO of the simulated nodes' thread (None: the default scheduling)."""
    if not chosen.on_a_bus:
        if can_log is not None:
            raise InputError("can_log: only a machine on a bus has one (machine 'canopen')")
        return None
    options = chosen.options()
    if can_log is not None:
        options["can_log"] = can_log
    if nodes_priority is not None:
        options["nodes_priority"] = nodes_priority
    return backend(chosen.backend)(hydraulics, q0, dt=dt, seed=seed, **options)


__all__ = [
    "BACKENDS",
    "BITRATE_RANGE_BPS",
    "Machine",
    "MachineSettings",
    "backend",
    "open_machine",
    "settings",
]
