"""Shotcrete spraying: deposition of the jet onto the wall, rebound, and the thickness
bookkeeping (reference/process.md).

    cells = cylinder_patch(radius_m=5.25, length_m=4, arc_from_rad=0.3, arc_to_rad=2.8,
                           cell_m=0.03)             # or WallCells from the tunnel model
    deposition = Deposition(cells, SprayModel.from_robot(robot))
    result = deposition.spray(positions, jets, pump_on, flow_m3s, dt_s, stride=10)
    zone_statistics(result.thickness_m, cells.areas, target_m=0.1)

Numba kernels for a compiled loop: `sprayarm.spray.kernels` (layouts there); the plain
NumPy reference: `sprayarm.spray.reference`.
"""

from sprayarm.spray.cells import WallCells, cylinder_patch, flat_wall, triangle_cells
from sprayarm.spray.deposition import Deposition, DepositionArrays, SprayResult
from sprayarm.spray.model import SprayModel, raster_mean_layer_m, raster_ripple
from sprayarm.spray.rebound import ReboundCurve
from sprayarm.spray.thickness import VolumePerMetre, ZoneStats, volume_per_metre, zone_statistics

__all__ = [
    "Deposition",
    "DepositionArrays",
    "ReboundCurve",
    "SprayModel",
    "SprayResult",
    "VolumePerMetre",
    "WallCells",
    "ZoneStats",
    "cylinder_patch",
    "flat_wall",
    "raster_mean_layer_m",
    "raster_ripple",
    "triangle_cells",
    "volume_per_metre",
    "zone_statistics",
]
