"""Row 2: the Newton-Raphson solve of paper 3.1, against roboticstoolbox's ik_LM."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sprayarm.bench._anchors import toolbox_arm
from sprayarm.bench._common import (
    FloatArray,
    Outcome,
    Row,
    anchor_row,
    check_line,
    over_target,
    skipped,
    verdict,
    well_conditioned_configurations,
)
from sprayarm.bench._timing import format_time, summarise, time_block
from sprayarm.resolve.constrained import ConstrainedSolver
from sprayarm.robot.model import Robot

NEWTON_TARGET_NS = 5_000.0  # a 7-iteration solve
REFERENCE_ITERATIONS = 7
SEED_OFFSET = 0.1  # seeds: each joint 0.1 rad or 0.1 m from the solution
FAR_SEED_OFFSET = 0.4  # seeds for the measured 7-iteration solves


class Target(NamedTuple):
    """A Newton-Raphson problem: a reachable task pose and a nearby seed."""

    solution: FloatArray  # (n,) in-limit joints satisfying the static constraints
    x_target: FloatArray  # (5,) task(solution)
    seed: FloatArray  # (n,) solution +- the seed offset per joint
    held: float  # q3 of the solution [m]


def newton_targets(robot: Robot, count: int, rng: np.random.Generator, *, offset: float) -> list[Target]:
    """Targets from random in-limit configurations with q5 = -q1/3 and q4 = (1 + q2)/6
    (the sc30's static constraints), away from the beta = +-90 deg singularity; each
    seed is the solution with every joint moved by +-offset [rad] or [m]. Joints are
    drawn offset inside their limits so that the seeds are in limits too."""
    targets: list[Target] = []
    lower, upper = robot.lower + offset, robot.upper - offset
    while len(targets) < count:
        q = rng.uniform(lower, upper)
        q[4] = -q[0] / 3.0  # eq. (3)
        q[3] = (1.0 + q[1]) / 6.0  # eq. (4)
        x = robot.task(q)
        if not robot.within_limits(q).all() or robot.near_singular(x):
            continue
        seed = q + offset * rng.choice([-1.0, 1.0], size=q.shape)
        targets.append(Target(q, x, seed, float(q[2])))
    return targets


class Solves(NamedTuple):
    """Per-target figures of a set of solves."""

    per_call_ns: list[float]
    iterations: list[int]
    converged: int


def _time_solves(solver: ConstrainedSolver, problems: list[Target], calls: int) -> Solves:
    per_call, iterations, converged = [], [], 0
    for p in problems:
        per_call.append(time_block(solver.solve, (p.x_target, p.seed, p.held), calls))
        result = solver.solve(p.x_target, p.seed, p.held)
        iterations.append(result.iterations)
        converged += result.converged
    return Solves(per_call, iterations, converged)


def _problems_taking(solver: ConstrainedSolver, robot: Robot, iterations: int, count: int) -> list[Target]:
    """Up to count targets whose solve from seeds FAR_SEED_OFFSET away converges in
    exactly `iterations` iterations (drawn from 20 count candidates)."""
    candidates = newton_targets(robot, 20 * count, np.random.default_rng(5), offset=FAR_SEED_OFFSET)
    found = []
    for p in candidates:
        result = solver.solve(p.x_target, p.seed, p.held)
        if result.converged and result.iterations == iterations:
            found.append(p)
            if len(found) == count:
                break
    return found


def bench_newton(robot: Robot, *, targets: int, calls: int, toolbox_calls: int) -> Outcome:
    """ConstrainedSolver.solve against roboticstoolbox's C++ ik_LM on the 6-DOF pose."""
    problems = newton_targets(robot, targets, np.random.default_rng(2), offset=SEED_OFFSET)
    solver = ConstrainedSolver(robot)
    first = problems[0]
    for _ in range(100):  # load the compiled kernel, warm the caches
        solver.solve(first.x_target, first.seed, first.held)
    solves = _time_solves(solver, problems, calls)
    ours = summarise(solves.per_call_ns)
    pairs = zip(solves.per_call_ns, solves.iterations, strict=True)
    scaled = summarise([t * REFERENCE_ITERATIONS / k for t, k in pairs if k > 0])
    seven_problems = _problems_taking(solver, robot, REFERENCE_ITERATIONS, targets)
    seven = summarise(_time_solves(solver, seven_problems, calls).per_call_ns)
    median_iterations = float(np.median(solves.iterations))
    toolbox_row, toolbox_median, checks, passed = _toolbox_newton(robot, problems, toolbox_calls)
    versus = "-"
    if toolbox_median is not None:
        versus = f"{toolbox_median / ours.median_ns:.1f}x faster than rtb ik_LM"
    count, converged = len(problems), solves.converged
    figures = {
        "median_ns": ours.median_ns,
        "p90_ns": ours.p90_ns,
        "targets": count,
        "converged": converged,
        "median_iterations": median_iterations,
        "seed_offset": SEED_OFFSET,
    }
    target = f"<= {format_time(NEWTON_TARGET_NS)} ({REFERENCE_ITERATIONS} iterations)"
    all_converged = converged == count
    rows = [
        Row(
            "2",
            f"Newton-Raphson: ConstrainedSolver(robot).solve, seeds {SEED_OFFSET:g} rad/m off, "
            f"{converged}/{count} converged, median {median_iterations:g} iterations",
            format_time(ours.median_ns),
            format_time(ours.p90_ns),
            versus,
            "all converge",
            "see 2**" if all_converged else f"NOT MET: only {converged}/{count} converged",
            None if all_converged else False,
            figures,
        ),
        Row(
            "2*",
            f"the same scaled to {REFERENCE_ITERATIONS} iterations: time x {REFERENCE_ITERATIONS} / "
            "iterations, per target",
            format_time(scaled.median_ns),
            format_time(scaled.p90_ns),
            "-",
            "- (see 2**)",
            "upper bound only: it scales the fixed per-call cost as well",
            None,
            {"median_ns": scaled.median_ns, "p90_ns": scaled.p90_ns},
        ),
        Row(
            "2**",
            f"measured: {len(seven_problems)} targets whose solve from seeds {FAR_SEED_OFFSET:g} rad/m off "
            f"took exactly {REFERENCE_ITERATIONS} iterations",
            format_time(seven.median_ns),
            format_time(seven.p90_ns),
            "-",
            target,
            verdict(over_target(seven.median_ns, NEWTON_TARGET_NS)),
            seven.median_ns <= NEWTON_TARGET_NS,
            {"median_ns": seven.median_ns, "p90_ns": seven.p90_ns, "targets": len(seven_problems)},
        ),
        toolbox_row,
    ]
    return Outcome(rows, checks, passed)


def _toolbox_newton(
    robot: Robot, problems: list[Target], calls: int
) -> tuple[Row, float | None, list[str], bool]:
    """The ik_LM anchor row, its median time [ns], its cross-check and whether it passed."""
    what = "anchor: roboticstoolbox ets.ik_LM(Tep, q0=seed) (C++), 6-DOF pose"
    arm = toolbox_arm(robot)
    if arm is None:
        return skipped("2a", what, "roboticstoolbox not installed"), None, [], True
    configurations = well_conditioned_configurations(robot, np.random.default_rng(3), 50)
    line, agree = check_line(
        f"rtb: {arm.source}; max |fkine - robot.forward| over 50 configurations",
        arm.fkine_error(robot, configurations),
    )
    if not agree:
        return skipped("2a", what, "fkine disagrees with robot.forward"), None, [line], False
    poses = [robot.forward(p.solution) for p in problems]
    solve = arm.ets.ik_LM
    for _ in range(20):
        solve(poses[0], problems[0].seed)
    per_call, successes, iterations, searches, residuals = [], 0, [], [], []
    for pose, p in zip(poses, problems, strict=True):
        per_call.append(time_block(solve, (pose, p.seed), calls))
        solution = solve(pose, p.seed)
        successes += int(bool(solution.success))
        iterations.append(int(solution.iterations))
        searches.append(int(solution.searches))
        residuals.append(float(solution.residual))
    timing = summarise(per_call)
    what += (
        f", converged {successes}/{len(problems)}, median {np.median(iterations):g} iterations,"
        f" {np.mean(searches):.2f} searches on average, median final E = {np.median(residuals):.1e}"
        " (rtb residual E; its tol 1e-6)"
    )
    row = anchor_row(
        "2a",
        what,
        timing.median_ns,
        timing.p90_ns,
        converged=successes,
        median_iterations=float(np.median(iterations)),
        source=arm.source,
    )
    return row, timing.median_ns, [line], True
