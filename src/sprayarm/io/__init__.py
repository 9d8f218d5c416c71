"""Files in and out: point clouds (LAS, PLY, CSV) and the thickness colour maps."""

from sprayarm.io.pointcloud import (
    BOUND_M,
    LAS_SCALE_M,
    PointCloud,
    WriteResult,
    read_csv,
    read_las,
    read_ply,
    write_csv,
    write_las,
    write_ply,
)
from sprayarm.io.thickness_map import unrolled_figure, wall_figure_3d, write_thickness_html

__all__ = [
    "BOUND_M",
    "LAS_SCALE_M",
    "PointCloud",
    "WriteResult",
    "read_csv",
    "read_las",
    "read_ply",
    "unrolled_figure",
    "wall_figure_3d",
    "write_csv",
    "write_las",
    "write_ply",
    "write_thickness_html",
]
