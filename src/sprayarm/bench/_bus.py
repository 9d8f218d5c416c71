"""Row 11: the live loop over the virtual CAN bus at 500 Hz (issue of the machine
interface): `sprayarm demo --headless --machine canopen --rate 500`, the built-in operator's
session on the wall clock in a fresh process, its period jitter, overruns and bus counts
from the session's summary; against the same session with the simulated machine at the
same rate (11a), whose largest tracking error the bus session's must stay within 1.5x of.

    python -m sprayarm.bench._bus [--quick]     # this row alone
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from sprayarm.bench._common import Outcome, Row, verdict

RATE_HZ = 500.0
P99_TARGET_S = 500e-6
OVERRUN_TARGET = 0.001  # share of ticks
TRACKING_RATIO_TARGET = 1.5  # the bus session's largest tracking error over the sim session's
QUICK_S = 8.0  # --quick: the first seconds of the built-in session
CLI = "import sys; from sprayarm.cli import main; sys.exit(main(sys.argv[1:]))"


def _session(machine: str, seconds: float | None, out: Path) -> dict[str, Any]:
    """One headless session in a fresh process; its summary.json."""
    argv = ["demo", "--headless", "--machine", machine, "--rate", f"{RATE_HZ:g}", "--out", str(out)]
    if seconds is not None:
        argv += ["--duration", f"{seconds:g}"]
    done = subprocess.run(
        [sys.executable, "-c", CLI, *argv], capture_output=True, text=True, check=False, timeout=900
    )
    if done.returncode != 0:
        raise RuntimeError(f"demo --machine {machine}: exit {done.returncode}: {done.stderr.strip()[-400:]}")
    summary: dict[str, Any] = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    return summary


def _us(seconds: float) -> str:
    return f"{seconds * 1e6:.0f} us"


def _share(summary: dict[str, Any]) -> float:
    return float(summary["overruns"]) / max(int(summary["ticks"]), 1)


def bench_bus(*, quick: bool) -> Outcome:
    """Rows 11 and 11a: each session once after an untimed 1 s session of each (the
    kernels loaded, the bus and its nodes started once before)."""
    seconds = QUICK_S if quick else None
    with tempfile.TemporaryDirectory(prefix="sprayarm-bus-") as folder:
        root = Path(folder)
        for machine in ("canopen", "sim"):
            _session(machine, 1.0, root / f"warm-{machine}")
        bus = _session("canopen", seconds, root / "canopen")
        sim = _session("sim", seconds, root / "sim")
    share, sim_share = _share(bus), _share(sim)
    ratio = bus["tracking_error_max_m"] / max(sim["tracking_error_max_m"], 1e-12)
    failures = []
    if bus["jitter_p99_s"] > P99_TARGET_S:
        failures.append(f"p99 {_us(bus['jitter_p99_s'])} > {_us(P99_TARGET_S)}")
    if share >= OVERRUN_TARGET:
        failures.append(f"overruns {100 * share:.2f} % >= {100 * OVERRUN_TARGET:.1f} %")
    if ratio > TRACKING_RATIO_TARGET:
        failures.append(f"tracking {ratio:.2f}x the sim session's > {TRACKING_RATIO_TARGET}x")
    if bus["fault"] is not None:
        failures.append(f"fault: {bus['fault']}")
    counts = bus["bus"]
    row = Row(
        "11",
        f"live loop over the virtual CAN bus: demo --headless --machine canopen --rate {RATE_HZ:g},"
        f" the built-in operator for {bus['duration_s']:.0f} s, fresh process; lateness of the tick"
        " starts after their deadlines",
        f"{_us(bus['jitter_p50_s'])} late",
        "-",
        f"p99 {_us(bus['jitter_p99_s'])}, max {_us(bus['jitter_max_s'])}; overruns {bus['overruns']} of"
        f" {bus['ticks']} ({100 * share:.2f} %); largest tracking error"
        f" {bus['tracking_error_max_m'] * 1e3:.1f} mm, {ratio:.2f}x 11a's; {counts['syncs']} SYNCs,"
        f" {counts['frames_sent']} frames sent, {counts['frames_received']} received,"
        f" {counts['pdo_timeouts']} PDO and {counts['sdo_timeouts']} SDO timeouts,"
        f" {counts['bus_errors']} bus errors; CPU {100 * bus['cpu_share']:.0f} % of a core",
        f"p99 <= {_us(P99_TARGET_S)}; overruns < {100 * OVERRUN_TARGET:.1f} %; tracking <="
        f" {TRACKING_RATIO_TARGET}x 11a's",
        verdict(failures),
        not failures,
        {"canopen": bus, "sim": sim, "tracking_ratio": ratio, "overrun_share": share},
    )
    anchor = Row(
        "11a",
        f"the same session with the simulated machine at {RATE_HZ:g} Hz (demo --headless --rate {RATE_HZ:g})",
        f"{_us(sim['jitter_p50_s'])} late",
        "-",
        f"p99 {_us(sim['jitter_p99_s'])}, max {_us(sim['jitter_max_s'])}; overruns {sim['overruns']} of"
        f" {sim['ticks']} ({100 * sim_share:.2f} %); largest tracking error"
        f" {sim['tracking_error_max_m'] * 1e3:.1f} mm",
        "-",
        "anchor",
        None,
        {},
    )
    return Outcome([row, anchor], [], True)


def main(argv: list[str] | None = None) -> int:
    """Measure this row alone and print it as a table with the load of the machine."""
    from sprayarm.bench import table
    from sprayarm.bench._machine import load_average

    parser = argparse.ArgumentParser(prog="python -m sprayarm.bench._bus", description=__doc__)
    parser.add_argument("--quick", action="store_true", help=f"the first {QUICK_S:g} s of the session")
    args = parser.parse_args(argv)
    print(f"load at start: {load_average()} (1, 5, 15 min)", file=sys.stderr)
    print(table(bench_bus(quick=args.quick).rows))
    print(f"load at end: {load_average()} (1, 5, 15 min)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
