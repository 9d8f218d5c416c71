"""Spraying a wall: the Python face of the deposition kernels.

    cells = flat_wall(width_m=4, height_m=3, cell_m=0.03)   # or cells from the tunnel
    deposition = Deposition(cells, SprayModel())           # tree and packing, once
    result = deposition.spray(positions, jets, pump_on, flow_m3s, dt_s, stride=10)
    result.thickness_m                                     # (M,) [m]
    result.sprayed_m3 == result.on_wall_m3 + result.rebound_m3 + result.overspray_m3

`Deposition.arrays` hands the packed arrays to another kernel (kernels.deposit_inline).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sprayarm import _validate
from sprayarm.errors import InputError, SprayarmError
from sprayarm.spray import kernels
from sprayarm.spray._tree import Tree, build_tree
from sprayarm.spray.cells import UNIT_TOLERANCE, WallCells, unit_rows
from sprayarm.spray.model import SprayModel, pack_model

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class SprayResult:
    """Concrete placed by a spray, accumulated over every call that led to it.

    thickness_m: Shape (M,), layer on each cell [m], in the cells' order.
    sprayed_m3: concrete that left the nozzle, sum of pump_on Q dt [m^3].
    on_wall_m3: concrete that stuck, sum of thickness * area [m^3].
    rebound_m3: concrete that reached the wall and bounced off [m^3].
    overspray_m3: concrete that met no cell (past the wall's edge, the cut-off or the
        maximum distance) [m^3].
    """

    thickness_m: FloatArray
    sprayed_m3: float
    on_wall_m3: float
    rebound_m3: float
    overspray_m3: float

    def __post_init__(self) -> None:
        self.thickness_m.setflags(write=False)

    @property
    def balance_m3(self) -> float:
        """sprayed - on wall - rebound - overspray: zero up to rounding [m^3]."""
        return self.sprayed_m3 - self.on_wall_m3 - self.rebound_m3 - self.overspray_m3

    @property
    def rebound_share(self) -> float:
        """rebound / (on wall + rebound): the rebound of what reached the wall (NaN if none)."""
        reached = self.on_wall_m3 + self.rebound_m3
        return self.rebound_m3 / reached if reached > 0.0 else math.nan


class DepositionArrays(NamedTuple):
    """The packed arrays of the kernels (layouts in kernels.py), read-only."""

    cells: FloatArray  # (M, 8) in tree order
    order: IntArray  # (M,) cell index of each tree position
    spheres: FloatArray  # (N, 4)
    ranges: IntArray  # (N, 2)
    params: FloatArray  # (PARAMS_LENGTH,)


def pack_cells(cells: WallCells, model: SprayModel, tree: Tree) -> FloatArray:
    """Cell rows (M, 8) in tree order: centre, normal, area, orientation rebound."""
    up = np.asarray(model.up, dtype=float)
    rows = np.empty((cells.count, kernels.CELL_STRIDE))
    rows[:, 0:3] = cells.centres[tree.order]
    rows[:, 3:6] = cells.normals[tree.order]
    rows[:, kernels.C_AREA] = cells.areas[tree.order]
    rows[:, kernels.C_REBOUND] = model.rebound.orientation(cells.normals[tree.order] @ up)
    rows.setflags(write=False)
    return rows


@dataclass(frozen=True, eq=False)
class Deposition:
    """A wall prepared for spraying with a model: the tree over its cells and the packed
    arrays. Immutable; every `spray` returns a new result.

    leaf_size: at most this many cells in a leaf of the tree (16: a footprint of 2,000
        cells visits about 200 nodes).
    """

    cells: WallCells
    model: SprayModel = field(default_factory=SprayModel)
    leaf_size: int = 16
    arrays: DepositionArrays = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.cells, WallCells):
            raise InputError(f"cells: {type(self.cells).__name__} is not WallCells")
        if not isinstance(self.model, SprayModel):
            raise InputError(f"model: {type(self.model).__name__} is not a SprayModel")
        if not (isinstance(self.leaf_size, int) and 1 <= self.leaf_size <= 4096):
            raise InputError(f"leaf_size: {self.leaf_size!r} must be an integer in [1, 4096]")
        tree = build_tree(self.cells.centres, leaf_size=self.leaf_size)
        arrays = DepositionArrays(
            pack_cells(self.cells, self.model, tree),
            tree.order,
            tree.spheres,
            tree.ranges,
            pack_model(self.model),
        )
        object.__setattr__(self, "arrays", arrays)

    def spray(
        self,
        positions: Any,
        jets: Any,
        pump_on: Any,
        flow_m3s: Any,
        dt_s: float,
        *,
        stride: int = 1,
        t0_s: float = 0.0,
        start: SprayResult | None = None,
    ) -> SprayResult:
        """Spray along a time series of nozzle poses.

        positions: Shape (T, 3), nozzle [m] in O.
        jets: Shape (T, 3), unit jet directions (the nozzle axis; circled by the model
            when its circling is "explicit").
        pump_on: Shape (T,) or one value: concrete flows only where true.
        flow_m3s: Shape (T,) or one value: concrete flow Q [m^3/s] >= 0 while on.
        dt_s: sample period [s] > 0.
        stride: deposit every `stride` samples, each with the concrete of its block (see
            kernels.py); 10 at 1 kHz places the concrete at 100 Hz.
        t0_s: time of sample 0 [s] (the circling angle).
        start: a previous result to add to (same cells).
        """
        positions = _validate.matrix_rows("positions", positions, 3)
        count = len(positions)
        jets = _unit_jets(jets, count)
        pump = _per_sample("pump_on", pump_on, count, boolean=True)
        flow = _per_sample("flow_m3s", flow_m3s, count)
        bad = np.flatnonzero(flow < 0.0)
        if bad.size:
            raise InputError(
                f"flow_m3s: entries {bad[:10].tolist()} are {flow[bad[:10]].tolist()};"
                " the concrete flow must be >= 0"
            )
        dt = _positive("dt_s", dt_s)
        if not math.isfinite(t0_s):
            raise InputError(f"t0_s: {t0_s!r} must be finite [s]")
        if not (isinstance(stride, int) and stride >= 1):
            raise InputError(f"stride: {stride!r} must be an integer >= 1")
        thickness, totals = self._start(start)
        status = kernels.deposit_series(
            *self.arrays, positions, jets, pump, flow, dt, float(t0_s), stride, thickness, totals
        )
        if status != kernels.OK:  # pragma: no cover - the checks above prevent it
            raise SprayarmError(f"deposit_series returned status {status}")
        return _result(thickness, totals)

    def rate(self, position: Any, jet: Any, *, flow_m3s: float, time_s: float = 0.0) -> SprayResult:
        """What one pose sprays in one second at flow Q [m^3/s]: thickness_m is then the
        layer rate [m/s] and the totals are rates [m^3/s]."""
        position = _validate.vector("position", position, 3)
        jet = _unit_jets(np.reshape(np.asarray(jet, dtype=float), (1, 3)), 1)[0]
        flow = _per_sample("flow_m3s", flow_m3s, 1)
        if flow[0] < 0.0:
            raise InputError(f"flow_m3s: {flow_m3s!r}; the concrete flow must be >= 0")
        if not math.isfinite(time_s):
            raise InputError(f"time_s: {time_s!r} must be finite [s]")
        thickness, totals = self._start(None)
        status = kernels.deposit_step(
            *self.arrays, position, jet, float(flow[0]), float(time_s), thickness, totals
        )
        if status != kernels.OK:  # pragma: no cover - the checks above prevent it
            raise SprayarmError(f"deposit_step returned status {status}")
        return _result(thickness, totals)

    def _start(self, start: SprayResult | None) -> tuple[FloatArray, FloatArray]:
        if start is None:
            return np.zeros(self.cells.count), np.zeros(kernels.TOTALS_LENGTH)
        if start.thickness_m.shape != (self.cells.count,):
            raise InputError(
                f"start: a result of {start.thickness_m.shape[0]} cells; this wall has {self.cells.count}"
            )
        totals = np.array([start.sprayed_m3, start.on_wall_m3, start.rebound_m3, start.overspray_m3])
        return np.array(start.thickness_m), totals


def _result(thickness: FloatArray, totals: FloatArray) -> SprayResult:
    return SprayResult(
        thickness_m=thickness,
        sprayed_m3=float(totals[kernels.TOTAL_SPRAYED]),
        on_wall_m3=float(totals[kernels.TOTAL_ON_WALL]),
        rebound_m3=float(totals[kernels.TOTAL_REBOUND]),
        overspray_m3=float(totals[kernels.TOTAL_OVERSPRAY]),
    )


def _unit_jets(value: Any, count: int) -> FloatArray:
    jets = unit_rows("jets", value, f"jet directions (tolerance {UNIT_TOLERANCE:g})")
    if len(jets) != count:
        raise InputError(f"jets: {len(jets)} rows for {count} positions; expected one per sample")
    return jets


def _per_sample(name: str, value: Any, count: int, *, boolean: bool = False) -> FloatArray:
    raw = np.asarray(value)
    if raw.ndim == 0:
        raw = np.full(count, raw)
    if boolean:
        if raw.dtype.kind not in "biuf" or not np.isin(raw, (0, 1)).all():
            raise InputError(
                f"{name}: {_validate._describe(raw)} must be booleans (or 0 and 1), one per sample"
            )
        raw = raw.astype(np.float64)
    return _validate.vector(name, raw, count, what="one value per sample")


def _positive(name: str, value: Any) -> float:
    number = isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool)
    if not (number and 0.0 < float(value) < math.inf):
        raise InputError(f"{name}: {value!r} must be a finite number > 0")
    return float(value)
