"""The headless demo: the sc30 follows a programmed path along a tunnel wall with the
null-space method (paper 3.2) and prints a summary.

The wall is a circular profile 10.5 m wide, centred 2.2 m above the road on the tunnel
axis (the check profile of the reference robot). The nozzle keeps a 1.5 m stand-off with
the jet normal to the wall: first a crown arc from -60 to +60 deg at 8 m ahead of the
base, then a 1.5 m stroke along the tunnel at +60 deg. The start pose is found with the
static constraints and Newton-Raphson (paper 3.1); the path is then followed by
integrating qdot = step(q, xdot, x_ref) at 1 kHz (explicit Euler, the way a controller
integrates its joint setpoints). The path tables are those of sim.trajectory (ramps at
both ends).

Kinematics only: the integrated joint setpoints are taken as the joint positions; no
valves, cylinders, pump or servos, no joint speed or pump limits, so nothing saturates
(the summary shows where a joint would exceed its speed). The same kind of path with the
hydraulic plant in the closed loop is `sprayarm run scenarios/crown-arc.yaml`, and a live
session of the controller with the simulated machine `sprayarm demo --headless`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sprayarm.plan import paths as trajectory
from sprayarm.plan.paths import PathTable, Wall
from sprayarm.resolve import NullSpaceResolver, constrained_seed, solve_constrained
from sprayarm.robot import Robot, load_robot
from sprayarm.robot.reference import task_error

FloatArray = NDArray[np.float64]

STAND_OFF_M = 1.5
ARC_STATION_M = 8.0
WALL = Wall(radius_m=5.25, centre_height_m=2.2)


@dataclass(frozen=True)
class WallPath:
    """The demo path: a crown arc between two angles [rad] at ARC_STATION_M, then a stroke
    along the tunnel [m] at the arc's end angle, both at speed [m/s] with the ramps of
    sim.trajectory."""

    arc_from_rad: float = math.radians(-60.0)
    arc_to_rad: float = math.radians(60.0)
    stroke_m: float = 1.5
    speed_m_s: float = 0.3

    def table(self) -> PathTable:
        """The path as one table (the stroke appended after the arc)."""
        arc = trajectory.arc(
            WALL, ARC_STATION_M, self.arc_from_rad, self.arc_to_rad, STAND_OFF_M, self.speed_m_s
        )
        end = arc.x[-1]
        stroke_end = end.copy()
        stroke_end[0] += self.stroke_m
        stroke = trajectory.line(end, stroke_end, self.speed_m_s)
        step = float(arc.s[1] - arc.s[0])
        x = np.vstack([arc.x, stroke.x[1:]])
        return trajectory.path_table_from(x, step * (len(x) - 1), f"{arc.description}; {stroke.description}")


@dataclass(frozen=True)
class DemoSummary:
    """What the demo measured."""

    duration_s: float
    control_rate_hz: float
    path_length_m: float
    start_solve_iterations: int
    tracking_error_max_m: float
    tracking_error_rms_m: float
    angle_error_max_rad: float
    peak_velocity_ratio: FloatArray  # (n,) max |qdot_i| / v_max_i
    oil_paper_units: float  # sum over time of sum_i w_i |qdot_i| dt (paper eq. 11)
    final_constraint_residuals: FloatArray  # (m,) eqs. 3, 4, 15
    left_limits: tuple[str, ...]
    step_time_us_median: float
    joint_names: tuple[str, ...]


def run_demo(robot: Robot | None = None, *, path: WallPath | None = None) -> DemoSummary:
    """Run the demo path at the 1 kHz of its table and measure it."""
    robot = load_robot() if robot is None else robot
    table = (WallPath() if path is None else path).table()
    resolver = NullSpaceResolver(robot)
    dt = float(table.s[1] - table.s[0])
    # start pose: paper 3.1 from the home pose, telescope 1 at a third of its stroke
    start = solve_constrained(robot, table.x[0], constrained_seed(robot, 0.0), q3=0.6)
    if not start.converged:
        raise RuntimeError(f"the demo's start pose was not found: {start.reason}")
    q = start.q.copy()
    steps = len(table.s) - 1
    weights = robot.redundancy.weights
    peak = np.zeros(robot.n_joints)
    errors = np.empty(steps + 1)
    angle_errors = np.empty(steps + 1)
    oil = 0.0
    left: set[str] = set()
    step_times = np.empty(steps)
    for k in range(steps + 1):
        x_ref, xdot = table.x[k], table.dxds[k]
        err = task_error(x_ref, robot.task(q))
        errors[k] = math.sqrt(err[0] ** 2 + err[1] ** 2 + err[2] ** 2)
        angle_errors[k] = max(abs(err[3]), abs(err[4]))
        if k == steps:
            break
        t0 = time.perf_counter_ns()
        qdot = resolver.step(q, xdot, x_ref=x_ref)
        step_times[k] = time.perf_counter_ns() - t0
        np.maximum(peak, np.abs(qdot) / robot.velocity_limits, out=peak)
        oil += float(np.sum(weights * np.abs(qdot))) * dt
        q = q + dt * qdot
        if k % 100 == 0:
            left.update(robot.violated_limits(q))
    return DemoSummary(
        duration_s=table.duration_s,
        control_rate_hz=1.0 / dt,
        path_length_m=table.length_m,
        start_solve_iterations=start.iterations,
        tracking_error_max_m=float(errors.max()),
        tracking_error_rms_m=float(np.sqrt(np.mean(errors**2))),
        angle_error_max_rad=float(angle_errors.max()),
        peak_velocity_ratio=peak,
        oil_paper_units=oil,
        final_constraint_residuals=resolver.constraint_residuals(q),
        left_limits=tuple(sorted(left)),
        step_time_us_median=float(np.median(step_times)) / 1000.0,
        joint_names=robot.joint_names,
    )


def format_summary(summary: DemoSummary) -> str:
    """The summary as the demo prints it."""
    lines = [
        "sprayarm demo: sc30 along a T10.5-size circular wall, null-space method (paper 3.2)",
        "  kinematics only: the joint setpoints are taken as the joint positions (no hydraulics,"
        " no speed limits); the closed loop with the hydraulic plant: sprayarm run scenarios/crown-arc.yaml",
        f"  path: crown arc -60..+60 deg at {ARC_STATION_M} m, then 1.5 m along the tunnel;"
        f" {summary.path_length_m:.2f} m in {summary.duration_s:.0f} s at {summary.control_rate_hz:.0f} Hz",
        f"  stand-off {STAND_OFF_M} m, jet normal to the wall; start pose by Newton-Raphson"
        f" (paper 3.1) in {summary.start_solve_iterations} iterations",
        f"  tracking error: max {summary.tracking_error_max_m * 1e3:.4f} mm,"
        f" rms {summary.tracking_error_rms_m * 1e3:.4f} mm;"
        f" jet angle error max {math.degrees(summary.angle_error_max_rad):.5f} deg",
        f"  oil (paper eq. 11, sum w_i |qdot_i| dt): {summary.oil_paper_units:.2f}",
        "  constraint residuals at the end (eqs. 3, 4, 15): "
        + ", ".join(f"{c:+.2e}" for c in summary.final_constraint_residuals),
        "  peak joint speed / limit:",
    ]
    for name, ratio in zip(summary.joint_names, summary.peak_velocity_ratio, strict=True):
        flag = "  over the limit (kinematics only: the closed loop saturates it)" if ratio > 1 else ""
        lines.append(f"    {name:<18} {ratio:6.2f}{flag}")
    lines.append("  joints that left their limits: " + (", ".join(summary.left_limits) or "none"))
    lines.append(f"  resolver step: median {summary.step_time_us_median:.2f} us (called from Python)")
    return "\n".join(lines)


def main() -> int:
    """`sprayarm demo`."""
    from sprayarm import _warmup

    summary = run_demo()
    _warmup.finish()  # the first run's compile line ended before the summary
    print(format_summary(summary))
    return 0
