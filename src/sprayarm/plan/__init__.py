"""Planning of automatic spraying on the measured wall.

model = fit_wall(points, WallGrid(...))                  # sprayarm.tunnel.wall_model
plan = plan_area(model, station_from_m=7, station_to_m=9, angle_from_rad=0.6,
                 angle_to_rad=1.4, target_thickness_m=0.1, flow_m3s=25 / 3600)
plan.path.x, plan.pump_on                                # (N, 5) task poses at 1 ms
"""

from sprayarm.plan.area import AreaPlan, plan_area
from sprayarm.plan.scan import ScanProgram, scan_program

__all__ = ["AreaPlan", "ScanProgram", "plan_area", "scan_program"]
