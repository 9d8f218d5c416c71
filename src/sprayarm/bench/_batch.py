"""Row 3: batch forward kinematics + task Jacobians, against a Python loop over Pinocchio."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from sprayarm.bench._anchors import pinocchio_arm
from sprayarm.bench._common import Outcome, Row, check_line, skipped, verdict
from sprayarm.bench._timing import format_rate, summarise
from sprayarm.robot.model import Robot

BATCH_TARGET_PER_S = 3e6
ANCHOR_REPEATS = 3


def bench_batch(robot: Robot, *, size: int, repeats: int, subset: int) -> Outcome:
    """robot.task_batch throughput against a Python loop over Pinocchio."""
    rng = np.random.default_rng(4)
    configurations = rng.uniform(robot.lower, robot.upper, (size, robot.n_joints))
    xs, jacs = robot.task_batch(configurations[:1000])  # load the compiled kernel
    worst = 0.0
    for k in range(0, 1000, 10):
        x, jac = robot.task_and_jacobian(configurations[k])
        worst = max(worst, float(np.abs(xs[k] - x).max()), float(np.abs(jacs[k] - jac).max()))
    line, passed = check_line(
        "task_batch: max difference to task_and_jacobian over 100 configurations", worst
    )
    start = time.perf_counter_ns()
    xs, jacs = robot.task_batch(configurations)  # untimed in the median: faults in fresh pages
    first_rate = size * 1e9 / (time.perf_counter_ns() - start)
    del xs, jacs
    elapsed_ns = []
    for _ in range(repeats):
        start = time.perf_counter_ns()
        xs, jacs = robot.task_batch(configurations)
        elapsed_ns.append(float(time.perf_counter_ns() - start))
        del xs, jacs
    timing = summarise(elapsed_ns)
    rate, slow_rate = size * 1e9 / timing.median_ns, size * 1e9 / timing.p90_ns
    figures: dict[str, Any] = {
        "configurations": size,
        "median_per_s": rate,
        "p90_per_s": slow_rate,
        "first_call_per_s": first_rate,
        "repeats": repeats,
    }
    failures = (
        [] if rate >= BATCH_TARGET_PER_S else [f"{format_rate(rate)} < {format_rate(BATCH_TARGET_PER_S)}"]
    )
    arm = pinocchio_arm(robot)
    anchor = skipped("3a", "anchor: Pinocchio loop", "Pinocchio not installed")
    versus = "-"
    if arm is not None:
        subset_list = [q.copy() for q in configurations[:subset]]
        jacobian = arm.geometric_jacobian
        loop_ns = []
        for _ in range(ANCHOR_REPEATS):
            start = time.perf_counter_ns()
            for q in subset_list:
                jacobian(q)
            loop_ns.append(float(time.perf_counter_ns() - start))
        loop = summarise(loop_ns)
        loop_rate, loop_slow = subset * 1e9 / loop.median_ns, subset * 1e9 / loop.p90_ns
        versus = f"{rate / loop_rate:.1f}x the Pinocchio loop"
        figures["ratio_pinocchio"] = rate / loop_rate
        anchor = Row(
            "3a",
            f"anchor: Python loop of Pinocchio forwardKinematics + computeFrameJacobian, {subset:,} configs",
            format_rate(loop_rate),
            format_rate(loop_slow),
            "-",
            "-",
            "anchor",
            None,
            {"configurations": subset, "median_per_s": loop_rate, "p90_per_s": loop_slow},
        )
    row = Row(
        "3",
        f"batch FK + task Jacobian: robot.task_batch(qs), {size:,} configurations, configs/s "
        f"(median of {repeats} calls after an untimed first call at {format_rate(first_rate)})",
        format_rate(rate),
        format_rate(slow_rate),
        versus,
        f">= {format_rate(BATCH_TARGET_PER_S)}",
        verdict(failures),
        not failures,
        figures,
    )
    return Outcome([row, anchor], [line], passed)
