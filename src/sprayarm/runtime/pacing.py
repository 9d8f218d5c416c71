"""Fixed-period pacing of the live loop: `Pacer.wait()` blocks until the next tick
boundary and returns the `Tick`; `JitterStats` keeps the streaming statistics of how late
the ticks started, the overruns and the loop's CPU use, and `figures()` reports them.

Deadlines are absolute: tick k is due at origin + k * period on the pacer's clock
(integer nanoseconds), so errors never accumulate into drift. The bulk of a wait is
slept (`time.sleep`, which CPython 3.11 implements with an absolute
`clock_nanosleep(CLOCK_MONOTONIC)`), the last `spin_s` is spent reading the clock until
the boundary: sleeping wakes up late by tens of microseconds, the short spin absorbs that.

Overrun policy: when `wait()` is called after the deadline it would wait for (the tick's
work, or a late start, took longer than the period), the passed deadlines are skipped
and the loop resynchronises to the next boundary still ahead: a tick k whose work takes
3.5 periods is followed by tick k + 4; the 3 skipped deadlines are reported in
`Tick.missed` and the overrun is counted once. There is never a burst of catch-up ticks.
See docs/realtime.md for the measured figures.
"""

from __future__ import annotations

import ctypes
import gc
import math
import os
import sys
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np

from sprayarm.errors import InputError

#: the Linux PM QoS device for the CPUs' wake-up latency, and the largest request taken [us]
CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"
MAX_CPU_LATENCY_US = 2_000_000_000
#: the wake-up latency the live loops ask for [us]: 0, the CPUs poll when idle instead of
#: halting (root only; refused and reported elsewhere). On the 2-core virtual machine a
#: halted CPU woken for the bus session's frames or its timer cost that session a quarter
#: of its tick and most of its overruns (docs/realtime.md, "Idle CPUs").
LOOP_CPU_LATENCY_US = 0

GcMode = Literal["freeze", "disable", "keep"]
GC_MODES: tuple[GcMode, ...] = ("freeze", "disable", "keep")

#: default final spin [s]: on the 2-core machine a 0.7 ms sleep overshoots by 24 us at
#: the median and 51 us at p99 with 1 ns timer slack (docs/realtime.md)
DEFAULT_SPIN_S = 100e-6
MIN_PERIOD_S = 1e-5
MAX_PERIOD_S = 3600.0
MAX_BINS = 1_000_000  # of a JitterStats histogram
_PR_SET_TIMERSLACK = 29  # linux/prctl.h


class Tick(NamedTuple):
    """One tick as `Pacer.wait()` started it. Times are the pacer's clock [ns]."""

    number: int  # k: the tick is due at origin + k * period; skipped deadlines skip numbers
    deadline_ns: int
    start_ns: int  # when wait() saw the clock at or past the deadline
    lateness_s: float  # start - deadline [s], >= 0
    missed: int  # deadlines skipped just before this tick (0 unless the previous tick overran)


@dataclass(frozen=True)
class PacingFigures:
    """What a paced loop measured. Jitter is the lateness of a tick's start after its
    deadline [s], exact to half a bin (1 us bins; beyond the histogram range exact)."""

    ticks: int  # ticks started
    period_s: float
    jitter_p50_s: float  # NaN without ticks
    jitter_p90_s: float
    jitter_p99_s: float
    jitter_max_s: float
    beyond_range: int  # ticks later than the histogram range (kept exactly)
    overruns: int  # ticks whose next deadline had passed when wait() was called
    overrun_share: float  # overruns / ticks
    missed_deadlines: int  # deadlines skipped by the overruns
    wall_s: float  # from begin() to end() (or now)
    cpu_share: float  # the loop thread's CPU time / wall time (1.0 = one core)
    spin_share: float  # time in the pacer's final spin / wall time (busy, of one core)
    realtime_policy: str  # "SCHED_FIFO 50", or "default" and why not
    gc_policy: str  # "freeze", "disable" or "keep"


class JitterStats:
    """Streaming statistics of tick errors [ns] in a fixed histogram (bins of `bin_s` up to
    `range_s`; errors beyond it are kept exactly, at most one per `range_s` of a paced
    loop's wall time), overruns, and the wall and CPU time between begin() and end().

    cpu_clock measures the calling thread (time.thread_time_ns): call begin() and end()
    in the loop's thread.
    """

    def __init__(
        self,
        period_s: float,
        *,
        bin_s: float = 1e-6,
        range_s: float = 0.02,
        clock: Callable[[], int] = time.perf_counter_ns,
        cpu_clock: Callable[[], int] = time.thread_time_ns,
    ) -> None:
        self.period_s = _positive("period_s", period_s, MIN_PERIOD_S, MAX_PERIOD_S)
        self.bin_ns = round(_positive("bin_s", bin_s, 1e-9, 1.0) * 1e9)
        span = _positive("range_s", range_s, bin_s, 1.0)
        if span * 1e9 / self.bin_ns > MAX_BINS:
            raise InputError(f"range_s: {range_s!r} / bin_s: {bin_s!r} makes more than {MAX_BINS} bins")
        self._counts = [0] * math.ceil(span * 1e9 / self.bin_ns)
        self.range_ns = len(self._counts) * self.bin_ns
        self._beyond: list[int] = []
        self._clock, self._cpu_clock = clock, cpu_clock
        self.ticks = self.overruns = self.missed_deadlines = 0
        self.max_ns = 0
        self.min_ns: int | None = None
        self.spin_ns = 0
        self.realtime_policy = "default"
        self.gc_policy: str = "keep"
        self._wall: tuple[int, int | None] | None = None  # (begin, end) [ns]
        self._cpu: tuple[int, int | None] | None = None

    def begin(self) -> None:
        """Start the wall and CPU time of the loop."""
        self._wall, self._cpu = (self._clock(), None), (self._cpu_clock(), None)

    def end(self) -> None:
        """Freeze the wall and CPU time (figures() measures up to now until then)."""
        if self._wall is not None and self._cpu is not None and self._wall[1] is None:
            self._wall, self._cpu = (self._wall[0], self._clock()), (self._cpu[0], self._cpu_clock())

    def add(self, error_ns: int, *, spin_ns: int = 0) -> None:
        """One tick's error [ns] (a negative error counts by its magnitude) and the time
        the pacer spun for it [ns]."""
        error_ns = -error_ns if error_ns < 0 else error_ns
        slot = error_ns // self.bin_ns
        if slot < len(self._counts):
            self._counts[slot] += 1
        else:
            self._beyond.append(error_ns)
        self.ticks += 1
        self.spin_ns += spin_ns
        self.max_ns = max(self.max_ns, error_ns)
        if self.min_ns is None or error_ns < self.min_ns:
            self.min_ns = error_ns

    def add_overrun(self, missed: int) -> None:
        """One overrun that skipped `missed` deadlines."""
        self.overruns += 1
        self.missed_deadlines += missed

    def percentiles_s(self, qs: Collection[float]) -> list[float]:
        """The q-th percentiles (0-100) of the errors [s], linear interpolation between
        order statistics as numpy.percentile; each order statistic is the middle of its
        bin (clipped to the exact minimum and maximum), so within bin_s / 2 of numpy's.
        NaN without ticks."""
        if self.ticks == 0 or self.min_ns is None:
            return [math.nan for _ in qs]
        cumulative = np.cumsum(self._counts)
        beyond = np.sort(np.asarray(self._beyond, dtype=np.float64))

        def order_statistic(rank: int) -> float:  # the rank-th smallest error [ns], 0-based
            if rank >= cumulative[-1]:
                return float(beyond[rank - cumulative[-1]])
            slot = int(np.searchsorted(cumulative, rank, side="right"))
            return min(max((slot + 0.5) * self.bin_ns, float(self.min_ns or 0)), float(self.max_ns))

        result = []
        for q in qs:
            position = min(max(float(q), 0.0), 100.0) / 100.0 * (self.ticks - 1)
            low = math.floor(position)
            value = order_statistic(low)
            if position > low:
                value += (position - low) * (order_statistic(low + 1) - value)
            result.append(value / 1e9)
        return result

    def figures(self) -> PacingFigures:
        """The figures so far (wall and CPU time up to end(), or up to now)."""
        p50, p90, p99 = self.percentiles_s((50.0, 90.0, 99.0))
        wall_ns = cpu_ns = 0
        if self._wall is not None and self._cpu is not None:
            wall_end = self._clock() if self._wall[1] is None else self._wall[1]
            cpu_end = self._cpu_clock() if self._cpu[1] is None else self._cpu[1]
            wall_ns, cpu_ns = wall_end - self._wall[0], cpu_end - self._cpu[0]
        return PacingFigures(
            ticks=self.ticks,
            period_s=self.period_s,
            jitter_p50_s=p50,
            jitter_p90_s=p90,
            jitter_p99_s=p99,
            jitter_max_s=self.max_ns / 1e9 if self.ticks else math.nan,
            beyond_range=len(self._beyond),
            overruns=self.overruns,
            overrun_share=self.overruns / self.ticks if self.ticks else math.nan,
            missed_deadlines=self.missed_deadlines,
            wall_s=wall_ns / 1e9,
            cpu_share=cpu_ns / wall_ns if wall_ns > 0 else math.nan,
            spin_share=self.spin_ns / wall_ns if wall_ns > 0 else math.nan,
            realtime_policy=self.realtime_policy,
            gc_policy=self.gc_policy,
        )


class Pacer:
    """Paces a loop at a fixed period: `tick = pacer.wait()` once per tick.

    period_s: the period [s], used as a whole number of nanoseconds (`period_ns`).
    clock: monotonic time [ns]; sleep: sleeps a number of seconds (for tests: fakes).
    spin_s: the last part of each wait spent reading the clock instead of sleeping [s].
    realtime_priority: try SCHED_FIFO at this priority (1-99) on start(); None: leave the
        scheduling alone. Refused (no permission, a container) is reported, never raised.
    cpus: pin the loop's thread to these CPUs on start(); None: leave the affinity.
    timer_slack_ns: the thread's timer slack during the loop (Linux; SCHED_FIFO has none);
        None: leave it (50 us by default, added to every sleep).
    cpu_latency_us: while the loop runs, ask the kernel (Linux PM QoS, /dev/cpu_dma_latency)
        to keep every CPU out of idle states that take longer than this to leave [us]; 0:
        idle CPUs poll instead of halting, so a wake-up (the pacer's timer, a frame from the
        nodes) needs no halted CPU woken first. Costs the idle CPUs' power. None: leave it.
        Refused (not root, not Linux) is reported, never raised.
    gc_mode: "freeze" (collect once, then gc.freeze(): the objects of the set-up are never
        traversed again, the tick's own garbage is still collected), "disable" (no automatic
        collection during the loop) or "keep".

    start() applies these to the calling thread and anchors the first deadline one period
    later; stop() restores what start() changed and freezes the statistics. `with
    Pacer(...) as pacer:` does both; wait() calls start() when the pacer is not running.
    Use one pacer from one thread.
    """

    def __init__(
        self,
        period_s: float,
        *,
        clock: Callable[[], int] = time.perf_counter_ns,
        sleep: Callable[[float], None] = time.sleep,
        cpu_clock: Callable[[], int] = time.thread_time_ns,
        spin_s: float = DEFAULT_SPIN_S,
        realtime_priority: int | None = None,
        cpus: Collection[int] | None = None,
        timer_slack_ns: int | None = 1,
        cpu_latency_us: int | None = None,
        gc_mode: GcMode = "freeze",
    ) -> None:
        period_s = _positive("period_s", period_s, MIN_PERIOD_S, MAX_PERIOD_S)
        if not (isinstance(spin_s, int | float) and 0.0 <= spin_s <= period_s):
            raise InputError(
                f"spin_s: {spin_s!r} is not valid; expected 0 <= spin_s <= period_s ({period_s} s)"
            )
        if realtime_priority is not None and not (
            isinstance(realtime_priority, int) and 1 <= realtime_priority <= 99
        ):
            raise InputError(f"realtime_priority: {realtime_priority!r}; valid: None or an integer 1-99")
        if cpus is not None and (
            not cpus or not all(isinstance(c, int) and 0 <= c < (os.cpu_count() or 1) for c in cpus)
        ):
            raise InputError(f"cpus: {cpus!r}; valid: None or CPU numbers 0-{(os.cpu_count() or 1) - 1}")
        if timer_slack_ns is not None and not (isinstance(timer_slack_ns, int) and timer_slack_ns >= 1):
            raise InputError(f"timer_slack_ns: {timer_slack_ns!r}; valid: None or an integer >= 1 [ns]")
        if cpu_latency_us is not None and not (
            isinstance(cpu_latency_us, int)
            and not isinstance(cpu_latency_us, bool)
            and 0 <= cpu_latency_us <= MAX_CPU_LATENCY_US
        ):
            raise InputError(
                f"cpu_latency_us: {cpu_latency_us!r}; valid: None or an integer 0-{MAX_CPU_LATENCY_US} [us]"
            )
        if gc_mode not in GC_MODES:
            raise InputError(f"gc_mode: {gc_mode!r}; valid: {', '.join(map(repr, GC_MODES))}")
        self.period_ns = max(1, round(period_s * 1e9))
        self.period_s = self.period_ns / 1e9
        self.spin_ns = round(spin_s * 1e9)
        self._clock, self._sleep = clock, sleep
        self.realtime_priority, self.cpus = realtime_priority, None if cpus is None else set(cpus)
        self.timer_slack_ns, self.gc_mode = timer_slack_ns, gc_mode
        self.cpu_latency_us = cpu_latency_us
        self._cpu_clock = cpu_clock
        self.stats = JitterStats(self.period_s, clock=clock, cpu_clock=cpu_clock)
        self.origin_ns: int | None = None  # the deadline of tick 0 [ns]
        self.running = False
        self._next = 0
        self._undo: list[Callable[[], None]] = []

    def start(self) -> None:
        """Begin a run: fresh statistics, the thread settings applied, tick 0 due one
        period from now."""
        self.stop()
        self.stats = JitterStats(self.period_s, clock=self._clock, cpu_clock=self._cpu_clock)
        policy, self._undo = _apply_settings(self)
        self.stats.realtime_policy, self.stats.gc_policy = policy, self.gc_mode
        self.stats.begin()
        self.origin_ns, self._next, self.running = self._clock() + self.period_ns, 0, True

    def stop(self) -> None:
        """End the run: freeze the statistics, restore what start() changed (idempotent)."""
        if self.running:
            self.stats.end()
            self.running = False
        while self._undo:
            self._undo.pop()()

    def __enter__(self) -> Pacer:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def wait(self) -> Tick:
        """Block until the next tick boundary still ahead and return that tick."""
        if not self.running:
            self.start()
        origin, period, clock = self.origin_ns or 0, self.period_ns, self._clock
        index, missed = self._next, 0
        deadline = origin + index * period
        now = clock()
        if now > deadline:  # overrun: skip the passed deadlines, resynchronise
            ahead = (now - origin) // period + 1
            missed, index = ahead - index, ahead
            deadline = origin + index * period
        wake = deadline - self.spin_ns
        if wake > now:
            self._sleep((wake - now) / 1e9)
            now = clock()
        spin_from = now
        while now < deadline:
            now = clock()
        self._next = index + 1
        stats = self.stats
        stats.add(now - deadline, spin_ns=now - spin_from)
        if missed:
            stats.add_overrun(missed)
        return Tick(index, deadline, now, (now - deadline) / 1e9, missed)

    def figures(self) -> PacingFigures:
        """The statistics of the loop (see JitterStats.figures)."""
        return self.stats.figures()


def _hold_cpu_latency(latency_us: int) -> tuple[str, Callable[[], None] | None]:
    """Hold a PM QoS request for the CPUs' wake-up latency: the kernel keeps it while the
    file stays open (Documentation/power/pm_qos_interface.rst). The note for the policy
    text, and the step that ends the request (None: refused)."""
    wanted = f"CPU wake-up latency <= {latency_us} us"
    try:
        fd = os.open(CPU_LATENCY_DEVICE, os.O_WRONLY | os.O_CLOEXEC)
    except OSError as err:  # not root, no such device (not Linux, a container)
        return f"{wanted} refused: {err.strerror or err}", None
    try:
        os.write(fd, latency_us.to_bytes(4, sys.byteorder, signed=True))
    except OSError as err:
        os.close(fd)
        return f"{wanted} refused: {err.strerror or err}", None
    return wanted, lambda: os.close(fd)


def _positive(name: str, value: object, low: float, high: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not low <= value <= high:
        raise InputError(
            f"{name}: {value!r} is not valid; expected a number of seconds in [{low:g}, {high:g}]"
        )
    return float(value)


def _apply_settings(pacer: Pacer) -> tuple[str, list[Callable[[], None]]]:
    """Apply the pacer's thread settings; the policy text and the undo steps."""
    undo: list[Callable[[], None]] = []
    notes: list[str] = []
    policy = "default"
    if pacer.realtime_priority is not None:
        wanted = f"SCHED_FIFO {pacer.realtime_priority}"
        try:
            before = os.sched_getscheduler(0), os.sched_getparam(0)
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(pacer.realtime_priority))
        except (OSError, AttributeError) as err:  # no permission, a container, not Linux
            notes.append(f"{wanted} refused: {getattr(err, 'strerror', None) or err}")
        else:
            policy = wanted
            undo.append(lambda: os.sched_setscheduler(0, before[0], before[1]))
    if pacer.cpus is not None:
        try:
            previous = os.sched_getaffinity(0)
            os.sched_setaffinity(0, pacer.cpus)
        except (OSError, AttributeError) as err:
            notes.append(f"CPUs {sorted(pacer.cpus)} refused: {getattr(err, 'strerror', None) or err}")
        else:
            notes.append(f"CPUs {sorted(pacer.cpus)}")
            undo.append(lambda: os.sched_setaffinity(0, previous))
    if pacer.timer_slack_ns is not None and sys.platform.startswith("linux"):
        try:
            prctl = ctypes.CDLL(None, use_errno=True).prctl
            if prctl(_PR_SET_TIMERSLACK, pacer.timer_slack_ns, 0, 0, 0) == 0:
                notes.append(f"timer slack {pacer.timer_slack_ns} ns")
                undo.append(lambda: prctl(_PR_SET_TIMERSLACK, 0, 0, 0, 0))  # 0: the default again
        except (OSError, AttributeError):
            pass
    if pacer.cpu_latency_us is not None:
        note, close = _hold_cpu_latency(pacer.cpu_latency_us)
        notes.append(note)
        if close is not None:
            undo.append(close)
    if pacer.gc_mode == "freeze":
        gc.collect()
        gc.freeze()
        undo.append(gc.unfreeze)
    elif pacer.gc_mode == "disable" and gc.isenabled():
        gc.collect()
        gc.disable()
        undo.append(gc.enable)
    return policy + (f" ({', '.join(notes)})" if notes else ""), undo
