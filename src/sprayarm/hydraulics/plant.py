"""The simulated hydraulic plant as a Python object: valves -> cylinders -> joints ->
encoders, one step per control tick. A thin wrapper of the compiled kernels (kernels.py)
that checks its input; a simulation loop compiled with Numba calls the kernels directly.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sprayarm import _validate
from sprayarm.errors import InputError
from sprayarm.hydraulics import kernels
from sprayarm.hydraulics.params import HydraulicParams

FloatArray = NDArray[np.float64]

MAX_SUBSTEPS = 10_000


class PlantStep(NamedTuple):
    """The plant after one `Plant.step` (copies; SI units)."""

    q: FloatArray  # (n,) joint positions [rad] or [m]
    qdot: FloatArray  # (n,) joint velocities of the last sub-step [rad/s] or [m/s]
    spool: FloatArray  # (n,) valve spool positions in [-1, 1]
    flows_m3s: FloatArray  # (n,) signed oil flow per joint averaged over the step [m^3/s]
    pump_demand_m3s: float  # oil the valves asked for, averaged over the step [m^3/s]
    supply_factor: float  # flow-sharing factor: 1 when the pump sufficed, else supply/demand


class FlowDemand(NamedTuple):
    """Oil flow a joint velocity needs."""

    per_joint_m3s: FloatArray  # (n,) |Q_i| [m^3/s]
    total_m3s: float  # sum [m^3/s]


def _readonly(array: FloatArray) -> FloatArray:
    array.setflags(write=False)
    return array


class Plant:
    """The hydraulic plant of one arm: a state (q, qdot, spool) advanced by valve commands.

    params: the hydraulic parameters (`load_hydraulics(robot)`).
    q: initial joint positions (n,) within the limits; None: 0 clipped into the limits.
    substeps: explicit sub-steps per `step` (4 at a 1 kHz tick: 0.25 ms each).
    """

    def __init__(self, params: HydraulicParams, q: Any = None, *, substeps: int = 4) -> None:
        if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)):
            raise InputError(f"substeps: {substeps!r} is not an integer; expected 1 .. {MAX_SUBSTEPS}")
        if not 1 <= substeps <= MAX_SUBSTEPS:
            raise InputError(f"substeps: {substeps} is outside 1 .. {MAX_SUBSTEPS}")
        self.params = params
        self.packed = kernels.pack_hydraulics(params)
        self.substeps = int(substeps)
        n = params.n_joints
        self._q = np.zeros(n)
        self._qdot = np.zeros(n)
        self._spool = np.zeros(n)
        self._flows = np.zeros(n)
        self.reset(q)

    @property
    def n_joints(self) -> int:
        """Number of joints n."""
        return self.params.n_joints

    @property
    def q(self) -> FloatArray:
        """Joint positions (n,) [rad] or [m] (a copy)."""
        return self._q.copy()

    @property
    def qdot(self) -> FloatArray:
        """Joint velocities (n,) of the last sub-step [rad/s] or [m/s] (a copy)."""
        return self._qdot.copy()

    @property
    def spool(self) -> FloatArray:
        """Valve spool positions (n,) in [-1, 1] (a copy)."""
        return self._spool.copy()

    def _vector(self, name: str, value: Any, what: str) -> FloatArray:
        return _validate.vector(name, value, self.n_joints, what=what)

    def _positions(self, name: str, value: Any) -> FloatArray:
        q = self._vector(name, value, f"joint positions of {self.params.joint_names}")
        outside = ~((q >= self.params.lower) & (q <= self.params.upper))
        if outside.any():
            bad = [self.params.joint_names[i] for i in np.flatnonzero(outside)]
            raise InputError(f"{name}: {q.tolist()} puts {bad} outside their joint limits")
        return q

    def reset(self, q: Any = None) -> None:
        """Rest at q (n,) within the limits (None: 0 clipped into the limits), valves closed."""
        if q is None:
            q = np.clip(np.zeros(self.n_joints), self.params.lower, self.params.upper)
        self._q[:] = self._positions("q", q)
        self._qdot[:] = 0.0
        self._spool[:] = 0.0
        self._flows[:] = 0.0

    def step(self, command: Any, dt: float) -> PlantStep:
        """Apply valve commands (n,) in [-1, 1] (clipped beyond) for dt [s].

        Raises InputError for a command of the wrong shape or with NaN or inf entries, or a
        dt outside (0, 10] s.
        """
        command = self._vector("command", command, "valve commands in [-1, 1], one per joint")
        valid = isinstance(dt, (int, float, np.floating)) and not isinstance(dt, bool)
        if not (valid and 0.0 < dt <= kernels.MAX_DT):
            raise InputError(f"dt: {dt!r} is not valid; expected a time step in (0, {kernels.MAX_DT}] s")
        demand, factor = kernels.plant_advance(
            self._q, self._qdot, self._spool, command, float(dt), self.substeps, self.packed, self._flows
        )
        return PlantStep(self.q, self.qdot, self.spool, self._flows.copy(), float(demand), float(factor))

    def read_encoders(self, noise: Any = None) -> FloatArray:
        """Encoder readings of the current q (n,): quantized, plus noise (n,) standard normal
        draws scaled by each encoder's sigma (None: no noise)."""
        noise = np.zeros(self.n_joints) if noise is None else self._vector("noise", noise, "standard normal")
        out = np.empty(self.n_joints)
        kernels.encoder_read(self._q, noise, self.packed, out)
        return out

    # -- the steady-state model, for controllers ---------------------------------------------

    def valve_command_for_velocity(self, q: Any, qdot_wanted: Any) -> FloatArray:
        """Commands (n,) in [-1, 1] that give qdot_wanted at q once the spools settle."""
        q = self._vector("q", q, "joint positions")
        wanted = self._vector("qdot_wanted", qdot_wanted, "joint velocities")
        out = np.empty(self.n_joints)
        kernels.valve_command_for_velocity(q, wanted, self.packed, out)
        return _readonly(out)

    def velocity_capacity(self, q: Any) -> FloatArray:
        """Velocity (n,) at full valve opening at q, the smaller of both directions."""
        out = np.empty(self.n_joints)
        kernels.velocity_capacity(self._vector("q", q, "joint positions"), self.packed, out)
        return _readonly(out)

    def flow_for_velocity(self, q: Any, qdot: Any) -> FlowDemand:
        """Oil flow |Q_i| (n,) [m^3/s] that qdot needs at q, and its sum."""
        q = self._vector("q", q, "joint positions")
        qdot = self._vector("qdot", qdot, "joint velocities")
        out = np.empty(self.n_joints)
        total = kernels.flow_for_velocity(q, qdot, self.packed, out)
        return FlowDemand(_readonly(out), float(total))
