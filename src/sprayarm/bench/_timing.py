"""Wall-clock measurement for the benchmark suite: blocks of calls timed with
`time.perf_counter_ns`, summarised as median and 90th percentile per call.

Nothing here asserts a time; the suite only reports.
"""

from __future__ import annotations

import subprocess
import time
from collections.abc import Callable, Sequence
from itertools import repeat
from typing import Any, NamedTuple

import numpy as np

#: a block of calls is made at least this long so that the clock's resolution and the
#: loop around the calls stay small against it [ns]
MIN_BLOCK_NS = 2_000_000


class Timing(NamedTuple):
    """Per-call times of a measurement [ns]."""

    median_ns: float
    p90_ns: float
    samples: int  # number of blocks (or runs) the statistics are taken over


def summarise(per_call_ns: Sequence[float]) -> Timing:
    """Median and 90th percentile of per-call samples [ns]."""
    values = np.asarray(per_call_ns, dtype=np.float64)
    return Timing(float(np.median(values)), float(np.percentile(values, 90)), len(values))


def time_block(call: Callable[..., Any], args: tuple[Any, ...], calls: int) -> float:
    """Per-call time [ns] of `calls` consecutive calls call(*args)."""
    start = time.perf_counter_ns()
    for _ in repeat(None, calls):
        call(*args)
    return (time.perf_counter_ns() - start) / calls


def calls_per_block(call: Callable[..., Any], args: tuple[Any, ...], *, at_least: int = 1) -> int:
    """Number of calls that makes a block last about MIN_BLOCK_NS (and no fewer than at_least)."""
    calls = max(at_least, 1)
    while True:
        elapsed = time_block(call, args, calls) * calls
        if elapsed >= MIN_BLOCK_NS:
            return calls
        calls = max(calls * 2, int(calls * MIN_BLOCK_NS / max(elapsed, 1.0)))


def time_calls(
    call: Callable[..., Any],
    arg_sets: Sequence[tuple[Any, ...]],
    *,
    blocks: int,
    calls: int | None = None,
    warmup: int = 100,
) -> Timing:
    """Time call(*args) in `blocks` blocks; block k uses arg_sets[k % len(arg_sets)].

    calls: calls per block; None chooses about MIN_BLOCK_NS worth. The first `warmup`
    calls (over the first argument sets) are not timed.
    """
    for k in range(warmup):
        call(*arg_sets[k % len(arg_sets)])
    if calls is None:
        calls = calls_per_block(call, arg_sets[0])
    samples = [time_block(call, arg_sets[k % len(arg_sets)], calls) for k in range(blocks)]
    return summarise(samples)


def loop_overhead_ns(blocks: int) -> Timing:
    """The harness's own cost per call: calling a function that does nothing, with two
    arguments, in the same loop. Included in every per-call figure."""
    arrays = (np.zeros(8), np.zeros(5))
    return time_calls(_nothing, [arrays], blocks=blocks, calls=10_000)


def _nothing(first: Any, second: Any) -> None:
    return None


def time_process(command: Sequence[str], *, runs: int) -> Timing:
    """Wall time [ns] of a fresh process running `command`, after one untimed run."""
    subprocess.run(command, check=True, capture_output=True)
    samples = []
    for _ in range(runs):
        start = time.perf_counter_ns()
        subprocess.run(command, check=True, capture_output=True)
        samples.append(float(time.perf_counter_ns() - start))
    return summarise(samples)


def fresh_process_figures(code: str, *, runs: int) -> list[dict[str, Any]]:
    """Run `python -c code` once untimed (it warms the compile cache), then `runs` times;
    the JSON object each timed run printed on its last line of output."""
    import json
    import sys

    command = [sys.executable, "-c", code]
    subprocess.run(command, capture_output=True, text=True, check=True)
    figures = []
    for _ in range(runs):
        done = subprocess.run(command, capture_output=True, text=True, check=True)
        figures.append(json.loads(done.stdout.strip().splitlines()[-1]))
    return figures


def format_time(ns: float) -> str:
    """A duration with a readable unit: 1.52 us, 38.1 us, 412 ms."""
    for unit, scale in (("s", 1e9), ("ms", 1e6), ("us", 1e3)):
        if ns >= scale:
            return _three_digits(ns / scale) + " " + unit
    return _three_digits(ns) + " ns"


def format_rate(per_second: float) -> str:
    """A rate with a readable prefix: 3.41 M/s."""
    for unit, scale in (("G/s", 1e9), ("M/s", 1e6), ("k/s", 1e3)):
        if per_second >= scale:
            return _three_digits(per_second / scale) + " " + unit
    return _three_digits(per_second) + " /s"


def _three_digits(value: float) -> str:
    if value >= 100:
        return f"{value:.0f}"
    if value >= 10:
        return f"{value:.1f}"
    return f"{value:.2f}"
