"""The fixed-period pacer and its statistics: absolute deadlines, the overrun policy,
the histogram's percentiles against numpy.percentile, the figures; on a fake clock and
sleep (deterministic), plus one short run on the real clock that checks structure only."""

from __future__ import annotations

import dataclasses
import gc
import math
import os
import random
import sys
from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sprayarm.errors import InputError
from sprayarm.runtime import pacing
from sprayarm.runtime.pacing import JitterStats, Pacer, PacingFigures, Tick

PERIOD_NS = 1_000_000  # 1 kHz


class FakeTime:
    """A clock that advances by a (random) read cost at every read, a sleep that
    oversleeps by a (random) amount, and work that takes a given time; all [ns]."""

    def __init__(self, *, seed: int = 1, read_ns: tuple[int, int] = (1_000, 1_000), overshoot_ns: int = 0):
        self.now = 5_000_000_000
        self.cpu = 0
        self.rng = random.Random(seed)
        self.read_ns = read_ns
        self.overshoot_ns = overshoot_ns
        self.sleeps: list[float] = []

    def clock(self) -> int:
        step = self.rng.randint(*self.read_ns)
        self.now += step
        self.cpu += step  # reading the clock is busy time
        return self.now

    def sleep(self, seconds: float) -> None:
        assert seconds > 0
        self.sleeps.append(seconds)
        over = self.rng.randint(0, self.overshoot_ns)
        self.now += round(seconds * 1e9) + over

    def work(self, ns: int) -> None:
        self.now += ns
        self.cpu += ns

    def cpu_clock(self) -> int:
        return self.cpu


def fake_pacer(
    fake: FakeTime, *, spin_s: float = 100e-6, gc_mode: str = "keep", cpu_latency_us: int | None = None
) -> Pacer:
    return Pacer(
        PERIOD_NS / 1e9,
        clock=fake.clock,
        sleep=fake.sleep,
        cpu_clock=fake.cpu_clock,
        spin_s=spin_s,
        timer_slack_ns=None,
        cpu_latency_us=cpu_latency_us,
        gc_mode=gc_mode,  # type: ignore[arg-type]
    )


def test_deadlines_are_absolute_over_10000_ticks_of_a_jittering_clock() -> None:
    # reads cost 0.2-5 us, sleeps oversleep by up to 150 us (beyond the 100 us spin),
    # the work takes 0-600 us: none of it may shift the grid of deadlines
    fake = FakeTime(seed=7, read_ns=(200, 5_000), overshoot_ns=150_000)
    pacer = fake_pacer(fake)
    ticks = []
    with pacer:
        origin = pacer.origin_ns
        assert origin is not None
        for _ in range(10_000):
            tick = pacer.wait()
            ticks.append(tick)
            fake.work(fake.rng.randint(0, 600_000))
    indices = np.array([t.number for t in ticks])
    deadlines = np.array([t.deadline_ns for t in ticks])
    starts = np.array([t.start_ns for t in ticks])
    np.testing.assert_array_equal(indices, np.arange(10_000))  # no overrun: every deadline kept
    np.testing.assert_array_equal(deadlines, origin + indices * PERIOD_NS)
    lateness = starts - deadlines
    assert lateness.min() >= 0  # never early
    # late only by the oversleep beyond the spin and one clock read
    assert lateness.max() <= 150_000 - 100_000 + 2 * 5_000
    # the last tick starts on the grid: no drift accumulated over 10 s of ticks
    assert starts[-1] - (origin + 9_999 * PERIOD_NS) <= 150_000 - 100_000 + 2 * 5_000
    figures = pacer.figures()
    assert figures.ticks == 10_000 and figures.overruns == 0 and figures.missed_deadlines == 0
    assert [t.lateness_s for t in ticks[:3]] == [
        (s - d) / 1e9 for s, d in zip(starts[:3], deadlines[:3], strict=True)
    ]


def test_the_spin_hits_the_boundary_when_the_sleep_is_punctual() -> None:
    fake = FakeTime(read_ns=(1_000, 1_000))
    pacer = fake_pacer(fake)
    for _ in range(100):
        tick = pacer.wait()
        assert 0 <= tick.start_ns - tick.deadline_ns <= 1_000
        fake.work(300_000)
    # each wait slept to 100 us before the boundary, then spun (about 100 reads)
    assert all(abs(s - 0.0006) < 2e-6 for s in fake.sleeps[1:])
    assert pacer.figures().spin_share == pytest.approx(0.1, abs=0.005)


def test_an_overrun_of_3_5_periods_skips_3_deadlines_once_and_resynchronises() -> None:
    fake = FakeTime()
    pacer = fake_pacer(fake)
    ticks = []
    for k in range(12):
        ticks.append(pacer.wait())
        fake.work(3_500_000 if k == 5 else 200_000)
    indices = [t.number for t in ticks]
    assert indices == [0, 1, 2, 3, 4, 5, 9, 10, 11, 12, 13, 14]  # deadlines 6, 7, 8 skipped
    assert [t.missed for t in ticks] == [0] * 6 + [3] + [0] * 5
    late = ticks[6]
    assert late.deadline_ns == pacer.origin_ns + 9 * PERIOD_NS  # back on the grid
    assert 0 <= late.lateness_s <= 1e-6  # it waited for the boundary, no burst
    assert late.start_ns - ticks[5].start_ns >= 3_500_000
    figures = pacer.figures()
    assert (figures.ticks, figures.overruns, figures.missed_deadlines) == (12, 1, 3)
    assert figures.overrun_share == pytest.approx(1 / 12)


def test_each_late_tick_counts_one_overrun() -> None:
    fake = FakeTime()
    pacer = fake_pacer(fake)
    works = [200_000, 1_200_000, 200_000, 2_100_000, 1_100_000, 200_000]
    ticks = []
    for work in works:
        ticks.append(pacer.wait())
        fake.work(work)
    ticks.append(pacer.wait())
    assert [t.missed for t in ticks] == [0, 0, 1, 0, 2, 1, 0]
    assert [t.number for t in ticks] == [0, 1, 3, 4, 7, 9, 10]
    figures = pacer.figures()
    assert (figures.overruns, figures.missed_deadlines) == (3, 4)


def test_a_wait_called_exactly_at_the_deadline_is_on_time() -> None:
    fake = FakeTime(read_ns=(1, 1))
    pacer = fake_pacer(fake)
    first = pacer.wait()
    fake.work(first.deadline_ns + PERIOD_NS - fake.now - 1)  # wait() reads the next deadline itself
    second = pacer.wait()
    assert (second.number, second.missed, second.lateness_s) == (1, 0, 0.0)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    samples=st.lists(
        st.one_of(st.integers(0, 3_000), st.integers(0, 25_000_000)),  # ns; some beyond 20 ms
        min_size=1,
        max_size=300,
    ),
    q=st.floats(0.0, 100.0),
)
def test_histogram_percentiles_agree_with_numpy_to_half_a_bin(samples: list[int], q: float) -> None:
    stats = JitterStats(1e-3)
    for sample in samples:
        stats.add(sample)
    (ours,) = stats.percentiles_s([q])
    assert abs(ours - np.percentile(np.array(samples) / 1e9, q)) <= 0.5e-6 + 1e-15
    figures = stats.figures()
    assert figures.jitter_max_s == max(samples) / 1e9  # exact
    assert figures.beyond_range == sum(s >= 20_000_000 for s in samples)


def test_histogram_percentiles_of_a_large_sample() -> None:
    rng = np.random.default_rng(3)
    samples = np.concatenate([rng.exponential(30_000, 100_000), rng.uniform(0, 4e7, 50)]).astype(np.int64)
    stats = JitterStats(1e-3, bin_s=1e-6)
    for sample in samples.tolist():
        stats.add(sample)
    qs = [0, 1, 50, 90, 99, 99.9, 99.99, 100]
    np.testing.assert_allclose(stats.percentiles_s(qs), np.percentile(samples / 1e9, qs), rtol=0, atol=0.5e-6)
    coarse = JitterStats(1e-3, bin_s=10e-6)  # the bound follows the bin width
    for sample in samples.tolist():
        coarse.add(sample)
    np.testing.assert_allclose(coarse.percentiles_s(qs), np.percentile(samples / 1e9, qs), rtol=0, atol=5e-6)
    assert not np.allclose(coarse.percentiles_s(qs), np.percentile(samples / 1e9, qs), rtol=0, atol=0.5e-6)


def test_negative_errors_count_by_their_magnitude() -> None:
    stats = JitterStats(1e-3)
    stats.add(-4_000)
    stats.add(2_000)
    assert stats.figures().jitter_max_s == 4e-6


def test_figures_fields() -> None:
    fake = FakeTime(read_ns=(1_000, 1_000))
    pacer = fake_pacer(fake, gc_mode="keep")
    with pacer:
        for k in range(50):
            pacer.wait()
            fake.work(1_500_000 if k == 10 else 100_000)
    figures = pacer.figures()
    assert isinstance(figures, PacingFigures)
    assert [f.name for f in dataclasses.fields(figures)] == [
        "ticks",
        "period_s",
        "jitter_p50_s",
        "jitter_p90_s",
        "jitter_p99_s",
        "jitter_max_s",
        "beyond_range",
        "overruns",
        "overrun_share",
        "missed_deadlines",
        "wall_s",
        "cpu_share",
        "spin_share",
        "realtime_policy",
        "gc_policy",
    ]
    assert (figures.ticks, figures.period_s, figures.overruns, figures.missed_deadlines) == (50, 1e-3, 1, 1)
    assert figures.overrun_share == 1 / 50
    assert 0 <= figures.jitter_p50_s <= figures.jitter_p90_s <= figures.jitter_p99_s <= figures.jitter_max_s
    assert figures.jitter_max_s <= 1e-6
    # 51 periods: one before tick 0, one skipped, 49 between ticks; plus the last work
    assert figures.wall_s == pytest.approx(51e-3 + 100e-6, abs=5e-6)
    # busy: the work and the clock reads (the spin); the sleeps are not CPU time
    assert figures.cpu_share == pytest.approx((49 * 100e-6 + 1.5e-3 + 50 * 100e-6) / figures.wall_s, abs=0.01)
    assert figures.spin_share == pytest.approx(50 * 100e-6 / figures.wall_s, abs=0.01)
    assert (figures.realtime_policy, figures.gc_policy) == ("default", "keep")
    with pytest.raises(dataclasses.FrozenInstanceError):
        figures.ticks = 0  # type: ignore[misc]
    fake.work(10_000_000)
    assert pacer.figures() == figures  # frozen at stop()


def test_figures_without_ticks_are_nan() -> None:
    figures = JitterStats(1e-3).figures()
    assert figures.ticks == 0 and math.isnan(figures.jitter_p99_s) and math.isnan(figures.overrun_share)


def test_start_begins_a_fresh_run() -> None:
    fake = FakeTime()
    pacer = fake_pacer(fake)
    with pacer:
        for _ in range(5):
            pacer.wait()
    fake.work(50 * PERIOD_NS)
    with pacer:
        tick = pacer.wait()
    assert (tick.number, tick.missed, pacer.figures().ticks) == (0, 0, 1)


def test_realtime_refused_is_reported_not_raised(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*args: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    monkeypatch.setattr(os, "sched_setaffinity", refuse)
    fake = FakeTime()
    pacer = Pacer(1e-3, clock=fake.clock, sleep=fake.sleep, realtime_priority=50, cpus=[0], gc_mode="keep")
    with pacer:
        pacer.wait()
    assert pacer.figures().realtime_policy.startswith(
        "default (SCHED_FIFO 50 refused: Operation not permitted, CPUs [0] refused: Operation not permitted"
    )


def test_realtime_applied_or_refused_and_restored() -> None:
    if not hasattr(os, "sched_getscheduler"):
        pytest.skip("no POSIX scheduling interface on this platform")
    before = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority, os.sched_getaffinity(0)
    fake = FakeTime()
    pacer = Pacer(1e-3, clock=fake.clock, sleep=fake.sleep, realtime_priority=10, cpus=[0], gc_mode="keep")
    with pacer:
        applied = os.sched_getscheduler(0) == os.SCHED_FIFO
        pacer.wait()
    policy = pacer.figures().realtime_policy
    assert (
        policy.startswith("SCHED_FIFO 10") if applied else policy.startswith("default (SCHED_FIFO 10 refused")
    )
    after = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority, os.sched_getaffinity(0)
    assert after == before


def _cpu_latency_now() -> int:
    """The kernel's current CPU wake-up latency target [us]: reading the device gives it."""
    with open(pacing.CPU_LATENCY_DEVICE, "rb") as device:
        return int.from_bytes(device.read(4), sys.byteorder, signed=True)


def test_cpu_latency_held_while_the_loop_runs_and_released() -> None:
    try:
        before = _cpu_latency_now()
        os.close(os.open(pacing.CPU_LATENCY_DEVICE, os.O_WRONLY))
    except OSError as err:
        pytest.skip(f"{pacing.CPU_LATENCY_DEVICE} cannot be opened here: {err.strerror}")
    assert before > 0, "another program already holds the CPUs at 0 us"
    fake = FakeTime()
    with fake_pacer(fake, cpu_latency_us=0) as pacer:
        pacer.wait()
        during = _cpu_latency_now()
    assert (during, _cpu_latency_now()) == (0, before)
    assert "CPU wake-up latency <= 0 us)" in pacer.figures().realtime_policy


def test_cpu_latency_refused_is_reported_not_raised(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setattr(pacing, "CPU_LATENCY_DEVICE", str(tmp_path / "absent" / "cpu_dma_latency"))
    fake = FakeTime()
    with fake_pacer(fake, cpu_latency_us=20) as pacer:
        pacer.wait()
    policy = pacer.figures().realtime_policy
    assert "CPU wake-up latency <= 20 us refused: No such file or directory" in policy


@pytest.mark.parametrize(("mode", "frozen", "enabled"), [("freeze", True, True), ("disable", False, False)])
def test_gc_mode_during_the_loop_and_restored(mode: str, frozen: bool, enabled: bool) -> None:
    gc.unfreeze()  # a simulated machine on the bus, started by an earlier test, froze its objects
    assert gc.isenabled() and gc.get_freeze_count() == 0
    fake = FakeTime()
    with fake_pacer(fake, gc_mode=mode) as pacer:
        pacer.wait()
        assert (gc.get_freeze_count() > 0, gc.isenabled()) == (frozen, enabled)
    assert gc.isenabled() and gc.get_freeze_count() == 0
    assert pacer.figures().gc_policy == mode


@pytest.mark.parametrize(
    ("options", "named"),
    [
        ({"period_s": 0.0}, "period_s"),
        ({"period_s": -1e-3}, "period_s"),
        ({"period_s": math.nan}, "period_s"),
        ({"period_s": math.inf}, "period_s"),
        ({"period_s": "1ms"}, "period_s"),
        ({"period_s": True}, "period_s"),
        ({"spin_s": -1e-6}, "spin_s"),
        ({"spin_s": 2e-3}, "spin_s"),
        ({"realtime_priority": 0}, "realtime_priority"),
        ({"realtime_priority": 100}, "realtime_priority"),
        ({"cpus": []}, "cpus"),
        ({"cpus": [10_000]}, "cpus"),
        ({"timer_slack_ns": 0}, "timer_slack_ns"),
        ({"cpu_latency_us": -1}, "cpu_latency_us"),
        ({"cpu_latency_us": 1.5}, "cpu_latency_us"),
        ({"cpu_latency_us": True}, "cpu_latency_us"),
        ({"gc_mode": "off"}, "gc_mode"),
    ],
)
def test_bad_options_are_refused_before_any_work(options: dict[str, object], named: str) -> None:
    arguments: dict[str, object] = {"period_s": 1e-3, **options}
    period = arguments.pop("period_s")
    with pytest.raises(InputError, match=named):
        Pacer(period, **arguments)  # type: ignore[arg-type]


def test_bad_histogram_options_are_refused() -> None:
    with pytest.raises(InputError, match="bin_s"):
        JitterStats(1e-3, bin_s=0.0)
    with pytest.raises(InputError, match="range_s"):
        JitterStats(1e-3, bin_s=1e-9, range_s=1.0)


def test_real_clock_smoke_200_ticks_at_1_khz() -> None:
    # structure only: on a loaded machine any lateness and overrun is possible
    with Pacer(1e-3, gc_mode="keep") as pacer:
        ticks = [pacer.wait() for _ in range(200)]
    assert all(isinstance(t, Tick) for t in ticks)
    assert all(later.number > earlier.number for earlier, later in pairwise(ticks))
    assert all(t.deadline_ns == pacer.origin_ns + t.number * PERIOD_NS for t in ticks)
    assert all(t.start_ns >= t.deadline_ns for t in ticks)
    figures = pacer.figures()
    assert figures.ticks == 200
    assert figures.overruns == sum(t.missed > 0 for t in ticks)
    numbers = [v for v in dataclasses.asdict(figures).values() if isinstance(v, float)]
    assert all(math.isfinite(v) for v in numbers)
