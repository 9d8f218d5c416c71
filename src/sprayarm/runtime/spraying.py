"""Concrete on the rock while a live session sprays: the deposition model of
sprayarm.spray on the site's wall mesh (one cell per triangle), fed by the controller.

Every tick that concrete flows (the pump on and the nozzle moving, the loop's `pump_on`)
adds the host's concrete flow times the period to a block; every SPRAY_EVERY ticks, and
when the flow stops, the block is placed from the nozzle's pose of that tick (its jet
from the pose's alpha and beta). So the concrete that left the nozzle is the flowing
ticks times the flow, exactly, and the wall's cells, the rebound and the overspray
account for all of it (`result().balance_m3` is 0 up to rounding). A block costs one
compiled deposit (a few tens of microseconds), between two ticks.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import SprayarmError
from sprayarm.robot import Robot
from sprayarm.robot.jet import jets_of
from sprayarm.spray import Deposition, SprayModel, triangle_cells
from sprayarm.spray import kernels as spray_kernels
from sprayarm.spray.deposition import SprayResult

FloatArray = NDArray[np.float64]

#: Ticks of concrete placed at once (100 Hz at 1 kHz, as the batch runs place it).
SPRAY_EVERY = 10


class LiveSpray:
    """The layer a live session sprays on the cells of a wall mesh (vertices (V, 3),
    faces (F, 3) wound with their normals into the rock, as tunnel.RockWall's mesh)."""

    def __init__(self, robot: Robot, vertices: Any, faces: Any) -> None:
        self.deposition = Deposition(
            triangle_cells(vertices, faces, flip_normals=True), SprayModel.from_robot(robot)
        )
        self.thickness_m = np.zeros(self.deposition.cells.count)  # (F,) [m] per triangle
        self._totals = np.zeros(spray_kernels.TOTALS_LENGTH)
        self._block_m3 = 0.0  # concrete of the block not yet placed
        self.blocks = 0  # blocks placed (a view can redraw when it changes)

    def flow(self, volume_m3: float) -> None:
        """Concrete of one flowing tick [m^3], to the current block."""
        self._block_m3 += float(volume_m3)

    def place(self, x: FloatArray, time_s: float) -> None:
        """The block from the nozzle pose x (5,) at time_s [s] (the circling's angle)."""
        if self._block_m3 <= 0.0:
            return
        position = np.ascontiguousarray(x[:3], dtype=np.float64)
        jet = np.ascontiguousarray(jets_of(x[None, :])[0])
        status = spray_kernels.deposit_step(
            *self.deposition.arrays,
            position,
            jet,
            self._block_m3,
            float(time_s),
            self.thickness_m,
            self._totals,
        )
        if status != spray_kernels.OK:
            raise SprayarmError(f"deposit_step returned status {status} at the nozzle pose {x.tolist()}")
        self._block_m3 = 0.0
        self.blocks += 1

    def warm(self) -> None:
        """Load the deposition kernel (compile it on a first run) without placing anything:
        a paced loop must not wait for it at the first block."""
        arrays, scratch = self.deposition.arrays, np.zeros(spray_kernels.TOTALS_LENGTH)
        position, jet = np.zeros(3), np.array([0.0, 0.0, 1.0])
        spray_kernels.deposit_step(*arrays, position, jet, 0.0, 0.0, np.zeros_like(self.thickness_m), scratch)

    def result(self) -> SprayResult:
        """The layer and the concrete's account so far (placed blocks only)."""
        t = self._totals
        return SprayResult(
            thickness_m=self.thickness_m.copy(),
            sprayed_m3=float(t[spray_kernels.TOTAL_SPRAYED]),
            on_wall_m3=float(t[spray_kernels.TOTAL_ON_WALL]),
            rebound_m3=float(t[spray_kernels.TOTAL_REBOUND]),
            overspray_m3=float(t[spray_kernels.TOTAL_OVERSPRAY]),
        )

    def figures(self) -> dict[str, float]:
        """The account of result() for a summary: m^3 and the thickest cell [mm]."""
        result = self.result()
        return {
            "sprayed_m3": result.sprayed_m3,
            "on_wall_m3": result.on_wall_m3,
            "rebound_m3": result.rebound_m3,
            "overspray_m3": result.overspray_m3,
            "max_thickness_mm": float(self.thickness_m.max() * 1000.0) if self.thickness_m.size else 0.0,
        }
