"""A paced loop over the bus: a machine backend read and written at a fixed period on the
wall clock (runtime.pacing.Pacer), with its jitter, overruns and bus counts.

The commands are slow sinusoids of every valve (amplitude 0.4, periods 2 to 6 s), as an
operator's motion would give; the loop measures the machine and the bus, not a
controller. Run it from the command line:

    python -m sprayarm.sim.bus_loop --rate 500 --seconds 20 [--machine sim]

It prints one table row per backend; `paced_run` returns the figures.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError
from sprayarm.runtime.pacing import LOOP_CPU_LATENCY_US, Pacer, PacingFigures

FloatArray = NDArray[np.float64]
#: the interpreter's switch interval during the loop [s] (the bus threads hand it back soon)
SWITCH_INTERVAL_S = 1e-4
#: the loop's SCHED_FIFO priority, and the simulated nodes' just below it: on a busy machine
#: the nodes must answer within the period as hardware would (docs/machine.md)
LOOP_PRIORITY = 50
NODES_PRIORITY = 49


@dataclass(frozen=True)
class LoopFigures:
    """A paced run of a machine: the pacing figures, the bus counts (None for `sim`),
    the ticks whose read() gave a NaN joint, and the backend's first fault (kind, node,
    detail)."""

    machine: str
    pacing: PacingFigures
    bus: Any  # BusFigures or None
    nan_reads: int
    fault: str | None


def sinusoid_commands(n: int, ticks: int, period_s: float) -> FloatArray:
    """Valve commands (ticks, n) in [-0.4, 0.4]: joint i a sine of period 2 + 4 i / n [s]."""
    t = np.arange(ticks)[:, None] * period_s
    periods = 2.0 + 4.0 * np.arange(n)[None, :] / max(n, 1)
    return 0.4 * np.sin(2.0 * math.pi * t / periods)


def paced_run(
    machine: Any,
    *,
    period_s: float,
    ticks: int,
    realtime_priority: int | None = LOOP_PRIORITY,
    cpu_latency_us: int | None = LOOP_CPU_LATENCY_US,
    switch_interval_s: float = SWITCH_INTERVAL_S,
) -> LoopFigures:
    """Read and write `machine` once per period for `ticks` ticks on the wall clock; the
    machine is not shut down."""
    if isinstance(ticks, bool) or not isinstance(ticks, int) or ticks < 1:
        raise InputError(f"ticks: {ticks!r} is not valid; expected a positive integer")
    commands = sinusoid_commands(machine.n, ticks, period_s)
    nan_reads = 0
    switch = sys.getswitchinterval()
    sys.setswitchinterval(switch_interval_s)
    try:
        with Pacer(period_s, realtime_priority=realtime_priority, cpu_latency_us=cpu_latency_us) as pacer:
            for k in range(ticks):
                pacer.wait()
                q = machine.read()
                if not np.isfinite(q).all():
                    nan_reads += 1
                machine.write(commands[k])
            figures = pacer.figures()
    finally:
        sys.setswitchinterval(switch)
    bus = machine.figures() if hasattr(machine, "figures") else None
    faults = getattr(machine, "faults", [])
    first = f"{faults[0].kind} ({faults[0].node}: {faults[0].detail})" if faults else None
    return LoopFigures(machine.name, figures, bus, nan_reads, first)


def _row(result: LoopFigures) -> str:
    p = result.pacing
    bus = result.bus
    if bus is not None:
        counts = f"{bus.frames_sent:>7} {bus.frames_received:>8} {bus.pdo_timeouts:>5} "
        counts += f"{bus.sdo_timeouts:>4} {bus.bus_errors:>4}"
    else:
        counts = f"{'-':>7} {'-':>8} {'-':>5} {'-':>4} {'-':>4}"
    return (
        f"{result.machine:<8} {p.ticks:>7} {p.jitter_p50_s * 1e6:>7.1f} {p.jitter_p99_s * 1e6:>7.1f} "
        f"{p.jitter_max_s * 1e6:>8.1f} {p.overruns:>6} {p.overrun_share * 100:>7.3f} {p.cpu_share:>5.2f} "
        f"{counts} {result.nan_reads:>4} {result.fault or '-'}  ({p.realtime_policy})"
    )


def main(argv: list[str] | None = None) -> int:
    """The command line: one paced run per backend named, a table on stdout."""
    from sprayarm.hydraulics import load_hydraulics
    from sprayarm.machine import backend
    from sprayarm.robot import load_robot

    parser = argparse.ArgumentParser(prog="python -m sprayarm.sim.bus_loop", description=__doc__)
    parser.add_argument("--rate", type=float, default=500.0, help="loop rate [Hz], 100 to 500 (default 500)")
    parser.add_argument("--seconds", type=float, default=10.0, help="length of each run [s] (default 10)")
    parser.add_argument("--machine", action="append", choices=("sim", "canopen"), help="backend (repeatable)")
    parser.add_argument("--can-log", default=None, help="record the canopen run's bus (.asc, .blf, .log)")
    args = parser.parse_args(argv)
    if not 100.0 <= args.rate <= 500.0:
        parser.error(f"--rate {args.rate}: expected 100 to 500 Hz")
    period_s = 1.0 / args.rate
    ticks = max(1, round(args.seconds * args.rate))
    robot = load_robot()
    hydraulics = load_hydraulics(robot)
    q0 = np.clip(np.zeros(robot.n_joints), hydraulics.lower, hydraulics.upper) * 0.5 + 0.5 * (
        0.5 * (hydraulics.lower + hydraulics.upper)
    )
    print(
        f"{'machine':<8} {'ticks':>7} {'p50 us':>7} {'p99 us':>7} {'max us':>8} {'overr':>6} {'overr %':>7} "
        f"{'cpu':>5} {'sent':>7} {'received':>8} {'pdoTO':>5} {'sdoT':>4} {'err':>4} {'nan':>4} fault"
    )
    for name in args.machine or ["sim", "canopen"]:
        options: dict[str, Any] = {"dt": period_s, "seed": 0}
        if name == "canopen":
            options["nodes_priority"] = NODES_PRIORITY
            if args.can_log:
                options["can_log"] = args.can_log
        machine = backend(name)(hydraulics, q0, **options)
        try:
            print(_row(paced_run(machine, period_s=period_s, ticks=ticks)), flush=True)
        finally:
            machine.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
