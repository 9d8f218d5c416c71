"""The pump's flow as the machine reports it: the supervisor's pump check (safety.md:
"Pump flow or pressure too low: scale the Cartesian speed to the flow available; below
a minimum, hold").

The machine reports, per tick, the oil its valves asked for (demand [m^3/s]) and the
pump's supply factor (1: enough oil; below 1 the valves share what the pump gives: the
pump is at its limit, its pressure drops). A factor below 1 reveals the flow the pump
gives now: demand x factor. `PumpMonitor` keeps that as the flow available; while the
pump keeps up it lets the estimate recover towards the set limit over `recover_s` (the
pump may have come back; a pump still weak saturates again at once and the estimate
falls back). The controller plans the resolution with the smaller of the set limit and
the estimate (control.kernels: the path-keeping scale slows the nozzle to the flow
there is, on its path), and holds with a fault when the estimate falls below the
minimum.

Plain Python, a few operations a tick, between the compiled ticks.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from sprayarm.errors import InputError

#: A supply factor below this is a pump at its limit (the plant's factor is exactly 1
#: while it keeps up).
SATURATED_BELOW = 1.0 - 1e-9
#: The time over which the estimate recovers from nothing to the set limit while the
#: pump keeps up [s].
RECOVER_S = 2.0
#: The planning limit follows the estimate down at once, and up in steps of this share
#: of the set limit (each step a new set of the compiled parameters).
RAISE_STEP = 0.05


class PumpState(NamedTuple):
    """The monitor after a report: the flow available [m^3/s], the pump at its limit in
    the last report, the flow below the minimum."""

    available_m3s: float
    saturated: bool
    low: bool


class PumpMonitor:
    """The flow the pump gives, from the machine's reports (module docstring).

    limit_m3s: the flow the resolution may plan with (the host parameter pump_limit);
    minimum_m3s: below it the arm holds; dt: the period between reports [s]."""

    def __init__(
        self, limit_m3s: float, *, minimum_m3s: float, dt: float, recover_s: float = RECOVER_S
    ) -> None:
        for label, value in (("limit_m3s", limit_m3s), ("dt", dt), ("recover_s", recover_s)):
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"{label}: {value!r} is not valid; expected a positive number")
        if not (math.isfinite(minimum_m3s) and 0 <= minimum_m3s < limit_m3s):
            raise InputError(
                f"minimum_m3s: {minimum_m3s!r} is not valid; expected 0 to the limit {limit_m3s!r} m^3/s"
            )
        self.limit_m3s = float(limit_m3s)
        self.minimum_m3s = float(minimum_m3s)
        self.raise_per_tick = self.limit_m3s * float(dt) / float(recover_s)
        self.available_m3s = self.limit_m3s
        self.saturated = False

    def set_limit(self, limit_m3s: float) -> None:
        """A new set limit [m^3/s] (a parameter change); the estimate stays below it."""
        self.limit_m3s = float(limit_m3s)
        self.available_m3s = min(self.available_m3s, self.limit_m3s)

    def report(self, demand_m3s: Any, supply: Any) -> PumpState:
        """The reports (demand [m^3/s], supply factor) of one tick or of several in order
        (arrays); reports that are not finite (a bus without the pump's figures) are
        skipped. Returns the state after the last."""
        demands = np.atleast_1d(np.asarray(demand_m3s, dtype=np.float64))
        supplies = np.atleast_1d(np.asarray(supply, dtype=np.float64))
        if self.available_m3s >= self.limit_m3s and bool((supplies >= SATURATED_BELOW).all()):
            self.saturated = False  # a pump that keeps up (a batch run's many ticks at once)
            return self.state
        for demand, factor in zip(demands.tolist(), supplies.tolist(), strict=True):
            if not (math.isfinite(demand) and math.isfinite(factor)):
                continue
            self.saturated = factor < SATURATED_BELOW and demand > 0.0
            if self.saturated:
                self.available_m3s = min(demand * factor, self.limit_m3s)  # what the pump gives now
            else:
                recovered = max(self.available_m3s, demand) + self.raise_per_tick
                self.available_m3s = min(recovered, self.limit_m3s)
        return self.state

    @property
    def state(self) -> PumpState:
        return PumpState(self.available_m3s, self.saturated, self.available_m3s < self.minimum_m3s)

    def planning_limit(self, applied_m3s: float) -> float:
        """The limit to plan with, given the one applied now: the estimate when it is
        lower, else the applied one raised in steps of RAISE_STEP of the set limit."""
        estimate = self.available_m3s
        if estimate < applied_m3s:
            return estimate
        if estimate - applied_m3s >= RAISE_STEP * self.limit_m3s or estimate >= self.limit_m3s:
            return estimate
        return applied_m3s
