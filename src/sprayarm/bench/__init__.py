"""The benchmark suite behind `sprayarm bench`: the compiled kernels against their
anchors (NumPy reference, Pinocchio, roboticstoolbox), measured in the same run and
printed as one table. It never asserts a time; it says which targets are met.

    python -m sprayarm.bench [--quick] [--json PATH]

Exit code 0 after a complete run (targets met or not), 1 when a cross-check failed
(the kernel and an anchor disagree, so their times would compare different things).
See docs/benchmarks.md for what each row measures.
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from sprayarm.bench import _machine
from sprayarm.bench._area import bench_area, bench_wall_model
from sprayarm.bench._batch import bench_batch
from sprayarm.bench._bus import bench_bus
from sprayarm.bench._common import Outcome, Row
from sprayarm.bench._compile import bench_compile
from sprayarm.bench._limits import bench_limits
from sprayarm.bench._loop import bench_closed_loop, bench_short_scenarios
from sprayarm.bench._newton import bench_newton
from sprayarm.bench._pacing import bench_pacing
from sprayarm.bench._startup import bench_startup
from sprayarm.bench._step import bench_step
from sprayarm.bench._timing import format_time, loop_overhead_ns


class Settings(NamedTuple):
    """How long to measure."""

    step_blocks: int  # blocks of calls for the null-space step and its anchors
    newton_targets: int  # targets of the Newton-Raphson solve
    newton_calls: int  # timed solves per target
    toolbox_calls: int  # timed ik_LM calls per target
    batch_size: int  # configurations per task_batch call
    batch_repeats: int
    pinocchio_subset: int  # configurations of the Pinocchio loop anchor
    process_runs: int  # timed fresh processes (after one warm-up run)
    pacing_s: float  # seconds of the paced 1 kHz loop (row 9; its anchors min(5 s, pacing_s / 5) each)


FULL = Settings(500, 500, 200, 20, 1_000_000, 9, 50_000, 3, 60.0)
QUICK = Settings(50, 60, 50, 5, 1_000_000, 3, 5_000, 3, 10.0)


@dataclass(frozen=True)
class Report:
    """Everything one run measured."""

    date: str
    quick: bool
    machine: dict[str, str]
    harness_overhead_ns: float
    load_at_end: str
    rows: list[Row]
    checks: list[str] = field(default_factory=list)  # cross-checks, as printed
    checks_passed: bool = True


def run(settings: Settings, *, quick: bool, echo: bool = True) -> Report:
    """Measure every row; print progress to stderr when echo."""
    from sprayarm import load_robot

    machine = _machine.describe()  # before measuring: the load at the start
    robot = load_robot()
    rows: list[Row] = []
    checks: list[str] = []
    passed = True
    stages: tuple[tuple[str, Callable[[], Outcome]], ...] = (
        ("null-space step", lambda: bench_step(robot, blocks=settings.step_blocks)),
        ("limits step", lambda: bench_limits(robot, blocks=settings.step_blocks)),
        (
            "Newton-Raphson",
            lambda: bench_newton(
                robot,
                targets=settings.newton_targets,
                calls=settings.newton_calls,
                toolbox_calls=settings.toolbox_calls,
            ),
        ),
        (
            "batch kinematics",
            lambda: bench_batch(
                robot,
                size=settings.batch_size,
                repeats=settings.batch_repeats,
                subset=settings.pinocchio_subset,
            ),
        ),
        ("start-up", lambda: bench_startup(runs=settings.process_runs)),
        ("closed loop", lambda: bench_closed_loop(runs=settings.process_runs)),
        ("short scenarios", lambda: bench_short_scenarios(runs=settings.process_runs)),
        ("wall model", lambda: bench_wall_model(robot, blocks=settings.step_blocks)),
        ("area end to end", lambda: bench_area(runs=settings.process_runs)),
        ("fixed-period pacing", lambda: bench_pacing(seconds=settings.pacing_s)),
        ("loop over the CAN bus", lambda: bench_bus(quick=quick)),
        ("cold compile", lambda: bench_compile(quick=quick)),
    )
    for name, stage in stages:
        if echo:
            print(f"measuring {name} ...", file=sys.stderr, flush=True)
        outcome = stage()
        rows.extend(outcome.rows)
        checks.extend(outcome.checks)
        passed = passed and outcome.passed
    overhead = loop_overhead_ns(blocks=50).median_ns
    return Report(
        date=datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        quick=quick,
        machine=machine,
        harness_overhead_ns=overhead,
        load_at_end=_machine.load_average(),
        rows=rows,
        checks=checks,
        checks_passed=passed,
    )


HEADER = ("#", "what", "median", "p90", "against the anchor", "target", "verdict")


def table(rows: list[Row]) -> str:
    """The rows as a Markdown table."""
    lines = [HEADER, tuple("---" for _ in HEADER)]
    lines += [(r.key, r.what, r.median, r.p90, r.versus, r.target, r.verdict) for r in rows]
    return "\n".join("| " + " | ".join(cells) + " |" for cells in lines)


def render(report: Report) -> str:
    """The printed report: machine, cross-checks, table, verdicts."""
    out = [f"sprayarm bench{' --quick' if report.quick else ''}, {report.date}", ""]
    out += [f"  {key:<18} {value}" for key, value in report.machine.items()]
    out += ["", "cross-checks (before timing):"]
    out += [f"  {line}" for line in report.checks]
    out += ["", table(report.rows), ""]
    out.append(
        f"Per-call figures include the timing loop: an empty two-argument Python call in the "
        f"same loop costs {format_time(report.harness_overhead_ns)}."
    )
    out.append(
        f"Load average at the end: {report.load_at_end} (1, 5, 15 min); other processes on the "
        "machine slow the figures down, the batch row (all cores) most."
    )
    judged = [r for r in report.rows if r.met is not None]
    met = [r for r in judged if r.met]
    out.append(f"Targets met: {len(met)} of {len(judged)} rows with targets.")
    for row in judged:
        out.append(f"  {row.key} {row.what}: {row.verdict}")
    if not report.checks_passed:
        out.append("A CROSS-CHECK FAILED: the timings above compare different computations.")
    return "\n".join(out)


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def main(argv: list[str] | None = None) -> int:
    """Run the suite, print the table; returns the exit code (1: a cross-check failed)."""
    if argv is None:
        argv = sys.argv[1:]
        if argv[:1] == ["bench"]:  # called through `sprayarm bench`
            argv = argv[1:]
    parser = argparse.ArgumentParser(
        prog="sprayarm bench",
        description="benchmark suite: the compiled kernels against their anchors, measured in the\n"
        "same run and printed as one table (docs/benchmarks.md)",
        epilog="exit codes:\n  0  a complete run (targets met or not)\n  1  a cross-check failed (the kernel"
        " and an anchor disagree), or an internal error\n  2  bad options",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--quick", action="store_true", help="fewer blocks, targets and repeats: a quicker, noisier table"
    )
    parser.add_argument("--json", type=Path, metavar="PATH", help="also write the figures as JSON to PATH")
    args = parser.parse_args(argv)
    if args.json is not None and (args.json.is_dir() or not args.json.parent.is_dir()):
        problem = "a folder" if args.json.is_dir() else f"its folder {args.json.parent} does not exist"
        parser.error(f"--json {args.json}: {problem}; give the path of a file")  # exit 2, before measuring
    report = run(QUICK if args.quick else FULL, quick=args.quick)
    print(render(report))
    if args.json is not None:
        args.json.write_text(json.dumps(_jsonable(asdict(report)), indent=2) + "\n", encoding="utf-8")
        print(f"figures written to {args.json}")
    return 0 if report.checks_passed else 1


if __name__ == "__main__":
    sys.exit(main())
