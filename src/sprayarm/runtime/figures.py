"""The figures of a run accumulated over its logs chunk by chunk, so that a live session
of any length and a batch run are measured by the same sums (sim.run.summarise adds a
batch run's whole logs at once; the live controller its window as it moves).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm.hydraulics import M3S_TO_LPM

__all__ = ["M3S_TO_LPM", "RunningFigures"]  # M3S_TO_LPM: the flow unit of the figures

FloatArray = NDArray[np.float64]


class RunningFigures:
    """Sums over the rows of a run's logs (runtime.loop.Logs), added in tick order.

    dt: the control period [s]; joint_names: (n,); paper_weights (n,): the weights of the
    paper's oil measure (eq. 11); pump_limit_m3s: the pump's supply [m^3/s]."""

    def __init__(
        self, dt: float, joint_names: tuple[str, ...], paper_weights: FloatArray, pump_limit_m3s: float
    ) -> None:
        self.dt = float(dt)
        self.joint_names = tuple(joint_names)
        self.weights = np.asarray(paper_weights, dtype=np.float64)
        self.pump_limit_m3s = float(pump_limit_m3s)
        n = len(self.joint_names)
        self.rows = 0
        self.error_max = 0.0
        self.error_squares = 0.0
        self.angle_max = 0.0
        self.joint_oil_m3 = np.zeros(n)
        self.peak_demand = 0.0
        self.starved_rows = 0
        self.failures = 0
        self.concrete_rows = 0
        self.paper_oil = 0.0
        self.commanded_length_m = 0.0
        self._q_last: FloatArray | None = None
        self._x_ref_last: FloatArray | None = None

    def add(self, logs: Any, start: int, stop: int) -> None:
        """Rows start .. stop - 1 of logs (runtime.loop.Logs, or anything with its fields,
        e.g. sim.run.RunResult): the next rows after those added before."""
        if stop <= start:
            return
        part = slice(start, stop)
        error = logs.position_error_m[part]
        self.rows += stop - start
        self.error_max = max(self.error_max, float(error.max()))
        self.error_squares += float(np.sum(error**2))
        self.angle_max = max(self.angle_max, float(logs.angle_error_rad[part].max()))
        self.joint_oil_m3 += np.abs(logs.flows_m3s[part]).sum(axis=0) * self.dt
        self.peak_demand = max(self.peak_demand, float(logs.pump_demand_m3s[part].max()))
        self.starved_rows += int((logs.supply_factor[part] < 0.999).sum())
        self.failures += int(logs.solver_failed[part].sum())
        if logs.pump_on is not None:  # a RunResult without the tick's pump state
            self.concrete_rows += int((logs.pump_on[part] > 0.5).sum())
        q = logs.q[part] if self._q_last is None else np.vstack([self._q_last, logs.q[part]])
        x_ref = logs.x_ref[part, :3]
        if self._x_ref_last is not None:
            x_ref = np.vstack([self._x_ref_last, x_ref])
        if len(q) > 1:
            self.paper_oil += float((np.abs(np.diff(q, axis=0)) * self.weights).sum())
            self.commanded_length_m += float(np.linalg.norm(np.diff(x_ref, axis=0), axis=1).sum())
        self._q_last = logs.q[stop - 1].copy()
        self._x_ref_last = logs.x_ref[stop - 1, :3].copy()

    def figures(self, length_m: float | None = None) -> dict[str, Any]:
        """The figures so far (SI, the unit in each name); length_m: the path's length for
        oil per metre (default: the commanded nozzle path's)."""
        dt = self.dt
        length = self.commanded_length_m if length_m is None else float(length_m)
        oil_l = float(self.joint_oil_m3.sum()) * 1000.0
        return {
            "ticks_measured": self.rows,
            "tracking_error_max_m": self.error_max,
            "tracking_error_rms_m": math.sqrt(self.error_squares / self.rows) if self.rows else 0.0,
            "angle_error_max_rad": self.angle_max,
            "oil_l": oil_l,
            "oil_per_metre_l": oil_l / length if length > 0 else None,
            "oil_paper_units": self.paper_oil,
            "peak_pump_demand_lpm": self.peak_demand * M3S_TO_LPM,
            "pump_limit_lpm": self.pump_limit_m3s * M3S_TO_LPM,
            "pump_starved_time_s": self.starved_rows * dt,
            "solver_failures": self.failures,
            "concrete_time_s": self.concrete_rows * dt,
            "commanded_path_length_m": self.commanded_length_m,
            "joint_oil_l": {
                name: float(self.joint_oil_m3[i] * 1000.0) for i, name in enumerate(self.joint_names)
            },
        }
