"""Row 9: the fixed-period pacing of the live loop at 1 kHz, in a fresh process: how late
the ticks start, the overruns and the loop's CPU use, with about 50 us of compiled work per
tick; against a naive `time.sleep(period)` loop (9a) and the pacer without its final spin
(9b), measured in the same process.

    python -m sprayarm.bench._pacing [--quick]     # this row alone
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import subprocess
import sys
import time
from dataclasses import asdict
from typing import Any

from sprayarm.bench._common import Outcome, Row, verdict
from sprayarm.bench._timing import format_time

PERIOD_S = 1e-3
P99_TARGET_S = 500e-6
OVERRUN_TARGET = 0.001  # share of ticks
CPU_TARGET = 0.30  # of one core, the whole tick (work and pacing)
PRIORITY = 50  # SCHED_FIFO priority tried for the loop's thread
WORK_CALLS = 26  # null-space steps per tick: about 50 us on the 2-core machine

CHILD_CODE = """
import json, sys
from sprayarm.bench._pacing import measure
print(json.dumps(measure(float(sys.argv[1]), float(sys.argv[2]))))
"""


def _work_function() -> tuple[Any, float]:
    """The tick's work (WORK_CALLS null-space steps of the reference robot) and its
    median time [s] over 500 calls."""
    import numpy as np

    from sprayarm import NullSpaceResolver, load_robot

    robot = load_robot()
    step = NullSpaceResolver(robot).step
    q = (robot.lower + robot.upper) / 2 + 0.05
    xdot = np.array([0.05, -0.02, 0.01, 0.02, -0.01])

    def work() -> None:
        for _ in range(WORK_CALLS):
            step(q, xdot)

    times = []
    for _ in range(500):
        started = time.perf_counter_ns()
        work()
        times.append(time.perf_counter_ns() - started)
    return work, float(np.median(times)) / 1e9


def _collection_s() -> tuple[float, float]:
    """A full garbage collection [s] of this process as it is, and after gc.freeze()."""
    gc.collect()
    started = time.perf_counter_ns()
    gc.collect()
    plain = (time.perf_counter_ns() - started) / 1e9
    gc.freeze()
    started = time.perf_counter_ns()
    gc.collect()
    frozen = (time.perf_counter_ns() - started) / 1e9
    gc.unfreeze()
    return plain, frozen


def _paced(seconds: float, work: Any, *, spin_s: float) -> dict[str, Any]:
    """The pacer for `seconds` with `work` every tick: its figures and the errors of the
    intervals between tick starts (against the whole periods between their deadlines)."""
    from sprayarm.runtime.pacing import LOOP_CPU_LATENCY_US, JitterStats, Pacer

    intervals = JitterStats(PERIOD_S)
    pacer = Pacer(
        PERIOD_S, spin_s=spin_s, realtime_priority=PRIORITY, cpu_latency_us=LOOP_CPU_LATENCY_US,
        gc_mode="freeze",
    )  # fmt: skip
    ticks = round(seconds / PERIOD_S)
    with pacer:
        previous = pacer.wait()
        work()
        while previous.number < ticks:
            tick = pacer.wait()
            expected = (tick.number - previous.number) * pacer.period_ns
            intervals.add(tick.start_ns - previous.start_ns - expected)
            previous = tick
            work()
    between = intervals.figures()
    interval = {"p50_s": between.jitter_p50_s, "p99_s": between.jitter_p99_s, "max_s": between.jitter_max_s}
    return {**asdict(pacer.figures()), "interval": interval}


def _naive(seconds: float, work: Any) -> dict[str, Any]:
    """The loop written without a pacer: time.sleep(period) after the work; the errors of
    the intervals between tick starts against one period."""
    from sprayarm.runtime.pacing import JitterStats

    intervals = JitterStats(PERIOD_S)
    period_ns = round(PERIOD_S * 1e9)
    intervals.begin()
    started = previous = time.perf_counter_ns()
    ticks = 0
    while previous - started < seconds * 1e9:
        time.sleep(PERIOD_S)
        now = time.perf_counter_ns()
        intervals.add(now - previous - period_ns)
        previous = now
        ticks += 1
        work()
    intervals.end()
    figures = asdict(intervals.figures())
    figures["rate_hz"] = ticks / figures["wall_s"]
    return figures


def measure(seconds: float, anchor_seconds: float) -> dict[str, Any]:
    """Run in the fresh process: the paced loop (seconds), then the anchors
    (anchor_seconds each); all figures as a JSON-able dict."""
    work, work_s = _work_function()
    plain, frozen = _collection_s()
    load_start = os.getloadavg()
    paced = _paced(seconds, work, spin_s=100e-6)
    load_end = os.getloadavg()
    naive = _naive(anchor_seconds, work)
    sleep_only = _paced(anchor_seconds, work, spin_s=0.0)
    return {
        "seconds": seconds,
        "anchor_seconds": anchor_seconds,
        "work_calls": WORK_CALLS,
        "work_s": work_s,
        "full_collection_s": plain,
        "full_collection_frozen_s": frozen,
        "load_during": [load_start, load_end],
        "paced": paced,
        "naive": naive,
        "sleep_only": sleep_only,
    }


def _us(seconds: float) -> str:
    """A time [s] as text; below the 1 us bins of the statistics "< 1 us"."""
    return "< 1 us" if seconds < 1e-6 else format_time(seconds * 1e9)


def _percent(share: float) -> str:
    return f"{100 * share:.2f} %" if share < 0.01 else f"{100 * share:.1f} %"


def bench_pacing(*, seconds: float) -> Outcome:
    """Row 9 and its anchors 9a, 9b from one fresh process: the paced loop for `seconds`,
    the anchors for min(5 s, seconds / 5) each."""
    anchor_seconds = min(5.0, seconds / 5)
    done = subprocess.run(
        [sys.executable, "-c", CHILD_CODE, str(seconds), str(anchor_seconds)],
        capture_output=True,
        text=True,
        check=True,
        timeout=seconds + 2 * anchor_seconds + 300,
    )
    figures = json.loads(done.stdout.strip().splitlines()[-1])
    paced, naive, sleep_only = figures["paced"], figures["naive"], figures["sleep_only"]
    work_share = figures["work_s"] * paced["ticks"] / paced["wall_s"]
    failures = []
    if paced["jitter_p99_s"] > P99_TARGET_S:
        failures.append(f"p99 {_us(paced['jitter_p99_s'])} > {_us(P99_TARGET_S)}")
    if paced["overrun_share"] >= OVERRUN_TARGET:
        failures.append(f"overruns {_percent(paced['overrun_share'])} >= {_percent(OVERRUN_TARGET)}")
    if paced["cpu_share"] >= CPU_TARGET:
        failures.append(f"CPU {_percent(paced['cpu_share'])} >= {_percent(CPU_TARGET)} of a core")
    gc_text = (
        f"GC frozen (a full collection {_us(figures['full_collection_s'])}, "
        f"{_us(figures['full_collection_frozen_s'])} frozen)"
    )
    main = Row(
        "9",
        f"fixed-period pacing: Pacer.wait() at 1 kHz for {paced['wall_s']:.3g} s, {WORK_CALLS} null-space"
        f" steps ({_us(figures['work_s'])}) of work per tick, fresh process; {paced['realtime_policy']};"
        f" {gc_text}; lateness of the tick starts after their deadlines",
        f"{_us(paced['jitter_p50_s'])} late",
        _us(paced["jitter_p90_s"]),
        f"p99 {_us(paced['jitter_p99_s'])}, max {_us(paced['jitter_max_s'])}; overruns"
        f" {paced['overruns']} of {paced['ticks']} ({_percent(paced['overrun_share'])});"
        f" CPU {_percent(paced['cpu_share'])} of a core (work {_percent(work_share)}, final spin"
        f" {_percent(paced['spin_share'])}); start-to-start interval error p99"
        f" {_us(paced['interval']['p99_s'])} vs 9a's {_us(naive['jitter_p99_s'])}",
        f"p99 <= {_us(P99_TARGET_S)}; overruns < {_percent(OVERRUN_TARGET)}; CPU < {_percent(CPU_TARGET)}"
        " of a core",
        verdict(failures),
        not failures,
        figures,
    )
    drift_ms = (naive["wall_s"] - naive["ticks"] * PERIOD_S) * 1e3
    naive_row = Row(
        "9a",
        f"naive loop: time.sleep(period) then the same work, {naive['wall_s']:.3g} s, default scheduling,"
        " GC as is; error of the intervals between tick starts against 1 ms",
        f"{_us(naive['jitter_p50_s'])} off",
        _us(naive["jitter_p90_s"]),
        f"p99 {_us(naive['jitter_p99_s'])}, max {_us(naive['jitter_max_s'])}; {naive['rate_hz']:.0f} Hz"
        f" achieved ({drift_ms:.0f} ms behind after {naive['ticks']} ticks);"
        f" CPU {_percent(naive['cpu_share'])}",
        "-",
        "anchor",
        None,
        naive,
    )
    sleep_row = Row(
        "9b",
        f"the pacer without its final spin (sleep to the deadline only), {sleep_only['wall_s']:.3g} s,"
        f" {sleep_only['realtime_policy']}; lateness",
        f"{_us(sleep_only['jitter_p50_s'])} late",
        _us(sleep_only["jitter_p90_s"]),
        f"p99 {_us(sleep_only['jitter_p99_s'])}, max {_us(sleep_only['jitter_max_s'])}; overruns"
        f" {sleep_only['overruns']} of {sleep_only['ticks']}; CPU {_percent(sleep_only['cpu_share'])}",
        "-",
        "anchor",
        None,
        sleep_only,
    )
    return Outcome([main, naive_row, sleep_row], [], True)


def main(argv: list[str] | None = None) -> int:
    """Measure this row alone and print it as a table with the load of the machine."""
    from sprayarm.bench import table
    from sprayarm.bench._machine import load_average

    parser = argparse.ArgumentParser(prog="python -m sprayarm.bench._pacing", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="10 s instead of 60 s")
    args = parser.parse_args(argv)
    print(f"load at start: {load_average()} (1, 5, 15 min)", file=sys.stderr)
    outcome = bench_pacing(seconds=10.0 if args.quick else 60.0)
    print(table(outcome.rows))
    print(f"load at end: {load_average()} (1, 5, 15 min)")
    print(json.dumps(outcome.rows[0].figures, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
