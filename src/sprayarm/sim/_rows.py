"""The rows of the benchmark table: what each measures, against which anchor."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sprayarm.resolve import reference
from sprayarm.resolve.constrained import ConstrainedSolver
from sprayarm.resolve.nullspace import NullSpaceResolver
from sprayarm.robot.model import Robot
from sprayarm.sim._anchors import pinocchio_arm, toolbox_arm
from sprayarm.sim._timing import (
    format_rate,
    format_time,
    summarise,
    time_block,
    time_calls,
    time_process,
)

FloatArray = NDArray[np.float64]

AGREEMENT_TOLERANCE = 1e-9  # |qdot_a - qdot_b| and |T_a - T_b| entries of the cross-checks
STEP_TARGET_NS = 1_500.0
STEP_TARGET_RATIO = 20.0  # against Pinocchio + NumPy
NEWTON_TARGET_NS = 5_000.0  # a 7-iteration solve
NEWTON_REFERENCE_ITERATIONS = 7
BATCH_TARGET_PER_S = 3e6
STARTUP_TARGET_NS = 1e9
STARTUP_CODE = (
    "import sprayarm, numpy as np; r = sprayarm.load_robot(); "
    "sprayarm.NullSpaceResolver(r).step(np.zeros(8) + 0.1, np.zeros(5))"
)
SEED_OFFSET = 0.1  # Newton seeds: each joint 0.1 rad or 0.1 m from the solution


@dataclass(frozen=True)
class Row:
    """One line of the table, as printed, with its raw figures."""

    key: str
    what: str
    median: str
    p90: str
    versus: str
    target: str
    verdict: str
    met: bool | None  # None: an anchor or a skipped row, no target
    figures: dict[str, Any] = field(default_factory=dict)


class Outcome(NamedTuple):
    """Rows of one benchmark with its cross-checks."""

    rows: list[Row]
    checks: list[str]
    passed: bool


def _anchor_row(key: str, what: str, median_ns: float, p90_ns: float, versus: str, **figures: Any) -> Row:
    return Row(
        key,
        what,
        format_time(median_ns),
        format_time(p90_ns),
        versus,
        "-",
        "anchor",
        None,
        {"median_ns": median_ns, "p90_ns": p90_ns, **figures},
    )


def _skipped(key: str, what: str, note: str) -> Row:
    return Row(key, what, "-", "-", "-", "-", f"skipped: {note}", None, {"skipped": note})


def _verdict(failures: list[str]) -> str:
    return "met" if not failures else "NOT MET: " + "; ".join(failures)


def _well_conditioned_configurations(robot: Robot, rng: np.random.Generator, count: int) -> FloatArray:
    """Random in-limit configurations whose jet is at least 30 deg off the tunnel axis
    (|cos beta| >= 0.5), where every method is well defined."""
    found: list[FloatArray] = []
    while len(found) < count:
        q = rng.uniform(robot.lower, robot.upper)
        if abs(np.cos(robot.task(q)[4])) >= 0.5:
            found.append(q)
    return np.array(found)


# -- 1. the null-space step ---------------------------------------------------------------


def bench_step(robot: Robot, *, blocks: int) -> Outcome:
    """NullSpaceResolver.step against the NumPy reference and Pinocchio + NumPy."""
    rng = np.random.default_rng(1)
    configurations = _well_conditioned_configurations(robot, rng, 100)
    velocities = rng.normal(scale=0.1, size=(100, 5))  # [m/s, rad/s]
    arg_sets = [(q.copy(), xdot.copy()) for q, xdot in zip(configurations, velocities, strict=True)]
    resolver = NullSpaceResolver(robot)
    weights = robot.redundancy.weights
    gains = np.array([c.gain for c in robot.redundancy.nullspace_constraints])

    def numpy_step(q: FloatArray, xdot: FloatArray) -> FloatArray:
        return reference.nullspace_step(robot, q, xdot, weights=weights, gains=gains)

    arm = pinocchio_arm(robot)
    checks = []
    worst_numpy = max(float(np.abs(resolver.step(*a) - numpy_step(*a)).max()) for a in arg_sets)
    passed = worst_numpy <= AGREEMENT_TOLERANCE
    checks.append(
        f"step: max |qdot_kernel - qdot_numpy| = {worst_numpy:.2e} over {len(arg_sets)} configurations"
        f" ({'agree' if passed else 'DISAGREE'} to {AGREEMENT_TOLERANCE:g})"
    )
    if arm is not None:
        worst_pin = max(float(np.abs(resolver.step(*a) - arm.nullspace_step(*a)).max()) for a in arg_sets)
        agree = worst_pin <= AGREEMENT_TOLERANCE
        passed = passed and agree
        checks.append(
            f"step: max |qdot_kernel - qdot_pinocchio+numpy| = {worst_pin:.2e}"
            f" ({'agree' if agree else 'DISAGREE'} to {AGREEMENT_TOLERANCE:g})"
        )

    ours = time_calls(resolver.step, arg_sets, blocks=blocks, calls=1000)
    numpy_time = time_calls(numpy_step, arg_sets, blocks=blocks)
    rows = []
    failures = []
    if ours.median_ns > STEP_TARGET_NS:
        failures.append(f"{format_time(ours.median_ns)} > {format_time(STEP_TARGET_NS)}")
    versus = [f"{numpy_time.median_ns / ours.median_ns:.0f}x faster than NumPy reference"]
    figures: dict[str, Any] = {"median_ns": ours.median_ns, "p90_ns": ours.p90_ns, "blocks": ours.samples}
    figures["ratio_numpy"] = numpy_time.median_ns / ours.median_ns
    pin_row = _skipped("1b", "anchor: Pinocchio kinematics + NumPy algebra", "Pinocchio not installed")
    if arm is not None:
        pin_time = time_calls(arm.nullspace_step, arg_sets, blocks=blocks)
        ratio = pin_time.median_ns / ours.median_ns
        figures["ratio_pinocchio"] = ratio
        versus.insert(0, f"{ratio:.1f}x faster than Pinocchio + NumPy")
        if ratio < STEP_TARGET_RATIO:
            failures.append(f"{ratio:.1f}x < {STEP_TARGET_RATIO:g}x")
        pin_row = _anchor_row(
            "1b",
            "anchor: Pinocchio FK + frame Jacobian, NumPy task rows + reference.nullspace_step",
            pin_time.median_ns,
            pin_time.p90_ns,
            "-",
        )
    else:
        failures.append("no Pinocchio anchor to compare against")
    rows.append(
        Row(
            "1",
            "null-space step: NullSpaceResolver(robot).step(q, xdot) from Python",
            format_time(ours.median_ns),
            format_time(ours.p90_ns),
            "; ".join(versus),
            f"<= {format_time(STEP_TARGET_NS)}; >= {STEP_TARGET_RATIO:g}x vs Pinocchio + NumPy",
            _verdict(failures),
            not failures,
            figures,
        )
    )
    rows.append(
        _anchor_row(
            "1a", "anchor: NumPy reference.nullspace_step", numpy_time.median_ns, numpy_time.p90_ns, "-"
        )
    )
    rows.append(pin_row)
    return Outcome(rows, checks, passed)


# -- 2. Newton-Raphson ---------------------------------------------------------------------


class Target(NamedTuple):
    """A Newton-Raphson problem: a reachable task pose and a nearby seed."""

    solution: FloatArray  # (n,) in-limit joints satisfying the static constraints
    x_target: FloatArray  # (5,) task(solution)
    seed: FloatArray  # (n,) solution +- SEED_OFFSET per joint
    held: float  # q3 of the solution [m]


def newton_targets(robot: Robot, count: int, rng: np.random.Generator) -> list[Target]:
    """Targets from random in-limit configurations with q5 = -q1/3 and q4 = (1 + q2)/6
    (the sc30's static constraints), away from the beta = +-90 deg singularity. Joints are
    drawn SEED_OFFSET inside their limits so that the seeds are in limits too."""
    targets: list[Target] = []
    lower, upper = robot.lower + SEED_OFFSET, robot.upper - SEED_OFFSET
    while len(targets) < count:
        q = rng.uniform(lower, upper)
        q[4] = -q[0] / 3.0  # eq. (3)
        q[3] = (1.0 + q[1]) / 6.0  # eq. (4)
        x = robot.task(q)
        if not robot.within_limits(q).all() or robot.near_singular(x):
            continue
        seed = q + SEED_OFFSET * rng.choice([-1.0, 1.0], size=q.shape)
        targets.append(Target(q, x, seed, float(q[2])))
    return targets


def bench_newton(robot: Robot, *, targets: int, calls: int, toolbox_calls: int) -> Outcome:
    """ConstrainedSolver.solve against roboticstoolbox's C++ ik_LM on the 6-DOF pose."""
    problems = newton_targets(robot, targets, np.random.default_rng(2))
    solver = ConstrainedSolver(robot)
    first = problems[0]
    for _ in range(100):  # load the compiled kernel, warm the caches
        solver.solve(first.x_target, first.seed, first.held)
    per_call, iterations, converged = [], [], 0
    for p in problems:
        per_call.append(time_block(solver.solve, (p.x_target, p.seed, p.held), calls))
        result = solver.solve(p.x_target, p.seed, p.held)
        iterations.append(result.iterations)
        converged += result.converged
    ours = summarise(per_call)
    scaled = summarise(
        [t * NEWTON_REFERENCE_ITERATIONS / k for t, k in zip(per_call, iterations, strict=True) if k > 0]
    )
    median_iterations = float(np.median(iterations))
    toolbox_row, toolbox_median, checks, passed = _toolbox_newton(robot, problems, toolbox_calls)
    versus = (
        "-" if toolbox_median is None else f"{toolbox_median / ours.median_ns:.1f}x faster than rtb ik_LM"
    )
    figures = {
        "median_ns": ours.median_ns,
        "p90_ns": ours.p90_ns,
        "targets": len(problems),
        "converged": converged,
        "median_iterations": median_iterations,
        "scaled_7_median_ns": scaled.median_ns,
        "scaled_7_p90_ns": scaled.p90_ns,
    }
    failures = []
    if scaled.median_ns > NEWTON_TARGET_NS:
        failures.append(f"{format_time(scaled.median_ns)} > {format_time(NEWTON_TARGET_NS)}")
    if converged < len(problems):
        failures.append(f"only {converged}/{len(problems)} converged")
    rows = [
        Row(
            "2",
            f"Newton-Raphson: ConstrainedSolver(robot).solve, {converged}/{len(problems)} converged, "
            f"median {median_iterations:g} iterations",
            format_time(ours.median_ns),
            format_time(ours.p90_ns),
            versus,
            "-",
            "see 2*",
            None,
            figures,
        ),
        Row(
            "2*",
            f"the same, scaled to {NEWTON_REFERENCE_ITERATIONS} iterations (t x 7 / iterations, per target)",
            format_time(scaled.median_ns),
            format_time(scaled.p90_ns),
            "-",
            f"<= {format_time(NEWTON_TARGET_NS)}",
            _verdict(failures),
            not failures,
            figures,
        ),
        toolbox_row,
    ]
    return Outcome(rows, checks, passed)


def _toolbox_newton(
    robot: Robot, problems: list[Target], calls: int
) -> tuple[Row, float | None, list[str], bool]:
    what = "anchor: roboticstoolbox ets.ik_LM(Tep, q0=seed) (C++), 6-DOF pose"
    arm = toolbox_arm(robot)
    if arm is None:
        return _skipped("2a", what, "roboticstoolbox not installed"), None, [], True
    configurations = _well_conditioned_configurations(robot, np.random.default_rng(3), 50)
    error = arm.fkine_error(robot, configurations)
    agree = error <= AGREEMENT_TOLERANCE
    checks = [
        f"rtb: {arm.source}; max |fkine - robot.forward| = {error:.2e} over 50 configurations"
        f" ({'agree' if agree else 'DISAGREE'} to {AGREEMENT_TOLERANCE:g})"
    ]
    if not agree:
        return _skipped("2a", what, "fkine disagrees with robot.forward"), None, checks, False
    poses = [robot.forward(p.solution) for p in problems]
    ik = arm.ets.ik_LM
    for _ in range(20):
        ik(poses[0], problems[0].seed)
    per_call, successes, iterations, searches = [], 0, [], []
    for pose, p in zip(poses, problems, strict=True):
        per_call.append(time_block(ik, (pose, p.seed), calls))
        solution = ik(pose, p.seed)
        successes += int(bool(solution.success))
        iterations.append(int(solution.iterations))
        searches.append(int(solution.searches))
    timing = summarise(per_call)
    what += (
        f", converged {successes}/{len(problems)}, median {np.median(iterations):g} iterations,"
        f" {np.mean(searches):.2f} searches on average"
    )
    row = _anchor_row(
        "2a",
        what,
        timing.median_ns,
        timing.p90_ns,
        "-",
        converged=successes,
        median_iterations=float(np.median(iterations)),
        source=arm.source,
    )
    return row, timing.median_ns, checks, True


# -- 3. batch kinematics -------------------------------------------------------------------


def bench_batch(robot: Robot, *, size: int, repeats: int, subset: int) -> Outcome:
    """robot.task_batch throughput against a Python loop over Pinocchio."""
    rng = np.random.default_rng(4)
    configurations = rng.uniform(robot.lower, robot.upper, (size, robot.n_joints))
    xs, jacs = robot.task_batch(configurations[:1000])  # load the compiled kernel
    worst = 0.0
    for k in range(0, 1000, 10):
        x, jac = robot.task_and_jacobian(configurations[k])
        worst = max(worst, float(np.abs(xs[k] - x).max()), float(np.abs(jacs[k] - jac).max()))
    passed = worst <= AGREEMENT_TOLERANCE
    checks = [f"task_batch: max difference to task_and_jacobian = {worst:.2e} over 100 configurations"]
    elapsed_ns = []
    for _ in range(repeats):
        start = time.perf_counter_ns()
        xs, jacs = robot.task_batch(configurations)
        elapsed_ns.append(float(time.perf_counter_ns() - start))
        del xs, jacs
    timing = summarise(elapsed_ns)
    rate, slow_rate = size * 1e9 / timing.median_ns, size * 1e9 / timing.p90_ns
    figures: dict[str, Any] = {"configurations": size, "median_per_s": rate, "p90_per_s": slow_rate}
    failures = (
        [] if rate >= BATCH_TARGET_PER_S else [f"{format_rate(rate)} < {format_rate(BATCH_TARGET_PER_S)}"]
    )
    arm = pinocchio_arm(robot)
    anchor = _skipped("3a", "anchor: Pinocchio loop", "Pinocchio not installed")
    versus = "-"
    if arm is not None:
        subset_list = [q.copy() for q in configurations[:subset]]
        jacobian = arm.geometric_jacobian
        loop_ns = []
        for _ in range(3):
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
        f"batch FK + task Jacobian: robot.task_batch(qs), {size:,} configurations, configs/s",
        format_rate(rate),
        format_rate(slow_rate),
        versus,
        f">= {format_rate(BATCH_TARGET_PER_S)}",
        _verdict(failures),
        not failures,
        figures,
    )
    return Outcome([row, anchor], checks, passed)


# -- 4. start-up ---------------------------------------------------------------------------


def bench_startup(*, runs: int) -> Outcome:
    """A fresh process: import + load + first step, compile cache warm."""
    ours = time_process([sys.executable, "-c", STARTUP_CODE], runs=runs)
    numpy_only = time_process([sys.executable, "-c", "import numpy"], runs=runs)
    failures = [] if ours.median_ns <= STARTUP_TARGET_NS else [f"{format_time(ours.median_ns)} > 1 s"]
    extra = ours.median_ns - numpy_only.median_ns
    rows = [
        Row(
            "4",
            "new process: import sprayarm, load_robot, first NullSpaceResolver step (cache warm)",
            format_time(ours.median_ns),
            format_time(ours.p90_ns),
            f"{ours.median_ns / numpy_only.median_ns:.1f}x import numpy (+{format_time(extra)})",
            "<= 1 s",
            _verdict(failures),
            not failures,
            {"median_ns": ours.median_ns, "p90_ns": ours.p90_ns, "runs": runs},
        ),
        _anchor_row(
            "4a",
            'anchor: new process, python -c "import numpy"',
            numpy_only.median_ns,
            numpy_only.p90_ns,
            "-",
        ),
    ]
    return Outcome(rows, [], True)
