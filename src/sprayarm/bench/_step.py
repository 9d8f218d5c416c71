"""Row 1: the null-space step called from Python, against the NumPy reference and
Pinocchio kinematics + NumPy algebra."""

from __future__ import annotations

from typing import Any

import numpy as np

from sprayarm.bench._anchors import pinocchio_arm
from sprayarm.bench._common import (
    FloatArray,
    Outcome,
    Row,
    anchor_row,
    check_line,
    skipped,
    verdict,
    well_conditioned_configurations,
)
from sprayarm.bench._timing import format_time, time_calls
from sprayarm.resolve import reference
from sprayarm.resolve.nullspace import NullSpaceResolver
from sprayarm.robot.model import Robot

STEP_TARGET_NS = 1_500.0
STEP_TARGET_RATIO = 20.0  # against Pinocchio + NumPy
CALLS_PER_BLOCK = 1000  # of the kernel's step; the anchors get about 2 ms a block


def bench_step(robot: Robot, *, blocks: int) -> Outcome:
    """NullSpaceResolver.step against the NumPy reference and Pinocchio + NumPy."""
    rng = np.random.default_rng(1)
    configurations = well_conditioned_configurations(robot, rng, 100)
    velocities = rng.normal(scale=0.1, size=(100, 5))  # [m/s, rad/s]
    arg_sets = [(q.copy(), xdot.copy()) for q, xdot in zip(configurations, velocities, strict=True)]
    resolver = NullSpaceResolver(robot)
    weights = robot.redundancy.weights
    gains = np.array([c.gain for c in robot.redundancy.nullspace_constraints])

    def numpy_step(q: FloatArray, xdot: FloatArray) -> FloatArray:
        return reference.nullspace_step(robot, q, xdot, weights=weights, gains=gains)

    arm = pinocchio_arm(robot)
    worst = max(float(np.abs(resolver.step(*a) - numpy_step(*a)).max()) for a in arg_sets)
    line, passed = check_line(
        f"step: max |qdot_kernel - qdot_numpy| over {len(arg_sets)} configurations", worst
    )
    checks = [line]
    if arm is not None:
        worst = max(float(np.abs(resolver.step(*a) - arm.nullspace_step(*a)).max()) for a in arg_sets)
        line, agree = check_line("step: max |qdot_kernel - qdot_pinocchio+numpy|", worst)
        checks.append(line)
        passed = passed and agree

    ours = time_calls(resolver.step, arg_sets, blocks=blocks, calls=CALLS_PER_BLOCK)
    numpy_time = time_calls(numpy_step, arg_sets, blocks=blocks)
    failures = []
    if ours.median_ns > STEP_TARGET_NS:
        failures.append(f"{format_time(ours.median_ns)} > {format_time(STEP_TARGET_NS)}")
    versus = [f"{numpy_time.median_ns / ours.median_ns:.0f}x faster than NumPy reference"]
    figures: dict[str, Any] = {"median_ns": ours.median_ns, "p90_ns": ours.p90_ns, "blocks": ours.samples}
    figures["ratio_numpy"] = numpy_time.median_ns / ours.median_ns
    pin_what = "anchor: Pinocchio FK + frame Jacobian, NumPy task rows + reference.nullspace_step"
    pin_row = skipped("1b", pin_what, "Pinocchio not installed")
    if arm is not None:
        pin_time = time_calls(arm.nullspace_step, arg_sets, blocks=blocks)
        ratio = pin_time.median_ns / ours.median_ns
        figures["ratio_pinocchio"] = ratio
        versus.insert(0, f"{ratio:.1f}x faster than Pinocchio + NumPy")
        if ratio < STEP_TARGET_RATIO:
            failures.append(f"{ratio:.1f}x < {STEP_TARGET_RATIO:g}x")
        pin_row = anchor_row("1b", pin_what, pin_time.median_ns, pin_time.p90_ns)
    else:
        failures.append("no Pinocchio anchor to compare against")
    row = Row(
        "1",
        "null-space step: NullSpaceResolver(robot).step(q, xdot) from Python",
        format_time(ours.median_ns),
        format_time(ours.p90_ns),
        "; ".join(versus),
        f"<= {format_time(STEP_TARGET_NS)}; >= {STEP_TARGET_RATIO:g}x vs Pinocchio + NumPy",
        verdict(failures),
        not failures,
        figures,
    )
    numpy_row = anchor_row(
        "1a", "anchor: NumPy reference.nullspace_step", numpy_time.median_ns, numpy_time.p90_ns
    )
    return Outcome([row, numpy_row, pin_row], checks, passed)
