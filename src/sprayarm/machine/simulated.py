"""The simulated machine (`sim` backend): the hydraulic plant in process.

`SimulatedMachine` is the Python face of the compiled machine step (machine.kernels) for
a controller that steps one tick at a time: `read()` gives the encoders, `write(command)`
applies the valve commands for one period. Encoder noise comes in order from the seed, so
that the same seed gives the same run however it is stepped.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm import _validate
from sprayarm.errors import InputError
from sprayarm.hydraulics import HydraulicParams, pack_hydraulics
from sprayarm.machine.kernels import PlantOutcome, PlantParams, plant_read, plant_state, plant_write

FloatArray = NDArray[np.float64]


class SimulatedMachine:
    """The plant of `hydraulics` at rest at q0 (n,), stepped at dt [s] in `substeps`."""

    name = "sim"

    def __init__(
        self, hydraulics: HydraulicParams, q0: Any, *, dt: float, substeps: int = 4, seed: int = 0
    ) -> None:
        self.n = hydraulics.n_joints
        q0 = _validate.vector("q0", q0, self.n)
        if not (np.isfinite(dt) and 0.0 < dt <= 0.1):
            raise InputError(f"dt: {dt!r} is not valid; expected a period in (0, 0.1] s")
        if isinstance(substeps, bool) or not isinstance(substeps, int) or not 1 <= substeps <= 100:
            raise InputError(f"substeps: {substeps!r} is not valid; expected an integer 1 to 100")
        packed = pack_hydraulics(hydraulics)
        self.params = PlantParams(packed, float(dt), int(substeps))
        self.state = plant_state(q0)
        self._rng = np.random.default_rng(seed)
        self._q_meas = np.empty(self.n)
        self.last = PlantOutcome(0.0, 1.0)
        self.closed = False

    def read(self) -> FloatArray:
        """The encoders now (n,) [rad, m] (a copy)."""
        plant_read(self.state, self.params, self._rng.standard_normal(self.n), self._q_meas)
        return self._q_meas.copy()

    def write(self, command: Any) -> PlantOutcome:
        """Apply valve commands (n,) in [-1, 1] for one period (all closed after shutdown);
        returns the pump's figures."""
        checked = _validate.vector("command", command, self.n)
        if (np.abs(checked) > 1.0).any():
            raise InputError(f"command: {checked.tolist()} is not valid; expected values in [-1, 1]")
        if self.closed:
            checked = np.zeros(self.n)
        self.last = plant_write(self.state, self.params, checked)
        return self.last

    def shutdown(self) -> None:
        """Command every valve closed from now on (idempotent): the boom holds on its valves."""
        self.closed = True
