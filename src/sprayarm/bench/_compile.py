"""Row 10: the cold compile of a first run. The commands a new user runs first (`sprayarm
demo --headless`, `sprayarm run` of a programmed path, an area run), one after the other,
each in a fresh process, on a copy of the package with an empty compile cache, so that
every kernel they need is compiled once; against the same three commands right after,
the cache then warm (row 10a)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from sprayarm.bench._common import Outcome, Row, anchor_row, skipped, verdict

COMPILE_TARGET_S = 60.0
WHAT = "cold compile: demo --headless, run crown-arc, run auto-spray-t10.5 (fresh processes, empty cache)"
# runs sprayarm's command in this process and prints, as its last line, what it cost
CHILD = """
import contextlib, io, json, sys, time
started = time.perf_counter()
from sprayarm import _warmup
from sprayarm.cli import main
with contextlib.redirect_stdout(io.StringIO()):
    code = main(sys.argv[1:])
done = _warmup.compiled()
print(json.dumps({"code": code, "kernels": done.kernels, "compile_s": done.seconds,
                  "wall_s": time.perf_counter() - started, "main_cpu_s": time.process_time()}))
"""


def _commands(scenarios: Path, out: Path, *, quick: bool) -> list[tuple[str, list[str]]]:
    demo_s = "0.5" if quick else "2"
    return [
        ("demo", ["demo", "--headless", "--duration", demo_s, "--out", str(out / "demo")]),
        ("run", ["run", str(scenarios / "crown-arc.yaml"), "--out", str(out / "run")]),
        ("area run", ["run", str(scenarios / "auto-spray-t10.5.yaml"), "--out", str(out / "area")]),
    ]


def cold_copy(package: Path, into: Path) -> Path:
    """A copy of the package (and its robot descriptions) without any compile cache;
    returns the folder to put on PYTHONPATH."""
    from sprayarm.robot.model import descriptions_dir

    target = into / "sprayarm"
    shutil.copytree(package, target, ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
    if not (target / "descriptions").is_dir():
        shutil.copytree(descriptions_dir(), target / "descriptions")
    return into


def _one_pass(path: Path, commands: list[tuple[str, list[str]]]) -> list[dict[str, Any]]:
    """Each command in a fresh process with `path` first on PYTHONPATH; its figures (the
    CPU time is that of the process and of the second one compiling beside it on a first
    run, sprayarm._parallel_compile; the kernels and seconds compiling count both)."""
    import os
    import resource

    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}  # the in-tree cache
    env["PYTHONPATH"] = str(path) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    figures = []
    for name, argv in commands:
        started = time.perf_counter()
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        done = subprocess.run(
            [sys.executable, "-c", CHILD, *argv], capture_output=True, text=True, env=env, check=False
        )
        process_s = time.perf_counter() - started
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu_s = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
        lines = done.stdout.strip().splitlines()
        ran = json.loads(lines[-1]) if done.returncode == 0 and lines else {"code": done.returncode}
        if ran["code"] != 0:  # the command failed: its time would not be a first run's
            raise RuntimeError(f"{name}: exit {ran['code']}: {done.stderr.strip()[-400:]}")
        figures.append({"command": name, "process_s": process_s, **ran, "cpu_s": cpu_s})
    return figures


def bench_compile(*, quick: bool) -> Outcome:
    """The three commands on a cold copy (row 10), then again with its cache warm (10a).
    The cold compile cannot be sampled cheaply: one pass of each (--quick: a 0.5 s demo)."""
    import sprayarm

    package = Path(sprayarm.__file__).resolve().parent
    scenarios = package.parent.parent / "scenarios"
    if not (scenarios / "auto-spray-t10.5.yaml").is_file():
        return Outcome([skipped("10", WHAT, f"no scenarios/ beside the package ({scenarios})")], [], True)
    with tempfile.TemporaryDirectory(prefix="sprayarm-cold-") as folder:
        path = cold_copy(package, Path(folder) / "src")
        cold = _one_pass(path, _commands(scenarios, Path(folder) / "cold", quick=quick))
        warm = _one_pass(path, _commands(scenarios, Path(folder) / "warm", quick=quick))
    total = sum(f["process_s"] for f in cold)
    warm_total = sum(f["process_s"] for f in warm)
    compiling = sum(f["compile_s"] for f in cold)
    kernels = sum(f["kernels"] for f in cold)
    cpu = sum(f["cpu_s"] for f in cold)  # the processes' CPU time: less sensitive to other work
    failures = [f"{total:.0f} s > {COMPILE_TARGET_S:.0f} s"] if total > COMPILE_TARGET_S else []
    parts = ", ".join(f"{f['command']} {f['process_s']:.0f} s" for f in cold)
    row = Row(
        "10",
        f"{WHAT}: {parts}",
        f"{total:.0f} s",
        "-",
        f"{total / COMPILE_TARGET_S:.2f}x the target; {total / warm_total:.1f}x the warm runs (10a);"
        f" {kernels} kernels compiled in {compiling:.0f} s; {cpu:.0f} s of CPU",
        f"<= {COMPILE_TARGET_S:.0f} s",
        verdict(failures),
        not failures,
        {"total_s": total, "compile_s": compiling, "cpu_s": cpu, "kernels": kernels}
        | {"cold": cold, "warm": warm},
    )
    anchor = anchor_row(
        "10a", "anchor: the same three commands right after, cache warm", warm_total * 1e9, warm_total * 1e9
    )
    return Outcome([row, anchor], [], True)
