"""Row 5: a 60 s closed-loop scenario at 1 kHz, in a fresh process (cache warm), against
real time, with the process's peak memory. Rows 5b-5d: the short shipped scenarios
(10-14 s), where the fixed set-up of a run (description, start pose, settling) weighs
most, the same way."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sprayarm.bench._common import Outcome, Row, skipped, verdict
from sprayarm.bench._timing import fresh_process_figures

REALTIME_TARGET = 200.0
MEMORY_TARGET_MB = 500.0
# the crown arc of scenarios/crown-arc.yaml at the speed that makes it last about 60 s
LOOP_CODE = """
import json, time
from sprayarm.bench._machine import peak_mb
from sprayarm.sim.run import run_scenario
from sprayarm.sim.scenario import ArcPath, Scenario
scenario = Scenario(name="bench-60s", seed=1, control_rate_hz=1000.0, plant_substeps=4,
    trajectory=ArcPath(station_m=8.0, from_rad=-1.0471975511965976, to_rad=1.0471975511965976,
                       stand_off_m=1.5, speed_m_s=0.1325))
run_scenario(scenario)  # warm: compile cache loaded
started = time.perf_counter()
result = run_scenario(scenario)
wall = time.perf_counter() - started
print(json.dumps({"simulated_s": result.summary["duration_s"], "wall_s": wall,
                  "loop_wall_s": result.summary["wall_time_s"],
                  "ticks": len(result.time_s), "completed": result.summary["completed"],
                  "max_rss_mb": peak_mb()}))
"""


def bench_closed_loop(*, runs: int) -> Outcome:
    """Median over fresh processes of the whole run_scenario call (start pose, setup,
    the compiled loop, the summary) for a 60 s scenario at 1 kHz with 4 plant sub-steps,
    after one untimed process that warms the compile cache."""
    figures = fresh_process_figures(LOOP_CODE, runs=runs)
    factors = [f["simulated_s"] / f["wall_s"] for f in figures]
    factor = float(np.median(factors))
    memory = max(f["max_rss_mb"] for f in figures)
    simulated = figures[0]["simulated_s"]
    failures = []
    if factor < REALTIME_TARGET:
        failures.append(f"{factor:.0f}x < {REALTIME_TARGET:.0f}x")
    if memory > MEMORY_TARGET_MB:
        failures.append(f"{memory:.0f} MB > {MEMORY_TARGET_MB:.0f} MB")
    if not all(f["completed"] for f in figures):
        failures.append("the scenario did not complete")
    row = Row(
        "5",
        f"closed loop: run_scenario of a {simulated:.0f} s crown arc at 1 kHz, 4 plant sub-steps,"
        f" one core, fresh process (median of {runs}); peak memory of the process",
        f"{factor:.0f}x real time",
        f"{min(factors):.0f}x",
        f"{memory:.0f} MB peak",
        f">= {REALTIME_TARGET:.0f}x real time; < {MEMORY_TARGET_MB:.0f} MB",
        verdict(failures),
        not failures,
        {"realtime_factor": factor, "factors": factors, "max_rss_mb": memory, "runs": figures},
    )
    return Outcome([row], [], True)


SHORT_SCENARIOS = ("side-wall-stroke", "space-mouse", "tunnel-translation")
# a shipped scenario file (SCENARIO_FILE), run twice in one process: the first loads the compile cache
# and makes what every later run of the process keeps (sprayarm._memo: description, start pose, path)
SHORT_CODE = """
import json, time
from sprayarm.sim.run import run_scenario
from sprayarm.sim.scenario import load_scenario
scenario = load_scenario(SCENARIO_FILE)
run_scenario(scenario)
started = time.perf_counter()
result = run_scenario(scenario)
wall = time.perf_counter() - started
print(json.dumps({"simulated_s": result.summary["duration_s"], "wall_s": wall,
                  "loop_wall_s": result.summary["wall_time_s"], "completed": result.summary["completed"]}))
"""


def bench_short_scenarios(*, runs: int) -> Outcome:
    """Rows 5b-5d: run_scenario of each short shipped scenario file, the whole call as in
    row 5 (the file loaded once, outside the timing), median over fresh processes."""
    import sprayarm

    folder = Path(sprayarm.__file__).resolve().parent.parent.parent / "scenarios"
    rows = []
    for key, name in zip("bcd", SHORT_SCENARIOS, strict=True):
        what = f"closed loop, short scenario: run_scenario of scenarios/{name}.yaml"
        if not (folder / f"{name}.yaml").is_file():
            rows.append(skipped(f"5{key}", what, f"no {name}.yaml in {folder}"))
            continue
        code = SHORT_CODE.replace("SCENARIO_FILE", repr(str(folder / f"{name}.yaml")))
        figures = fresh_process_figures(code, runs=runs)
        factors = [f["simulated_s"] / f["wall_s"] for f in figures]
        factor = float(np.median(factors))
        setup_ms = float(np.median([(f["wall_s"] - f["loop_wall_s"]) * 1e3 for f in figures]))
        failures = [f"{factor:.0f}x < {REALTIME_TARGET:.0f}x"] if factor < REALTIME_TARGET else []
        if not all(f["completed"] for f in figures):
            failures.append("the scenario did not complete")
        rows.append(
            Row(
                f"5{key}",
                f"{what} ({figures[0]['simulated_s']:.1f} s), fresh process (median of {runs})",
                f"{factor:.0f}x real time",
                f"{min(factors):.0f}x",
                f"set-up outside the loop {setup_ms:.0f} ms",
                f">= {REALTIME_TARGET:.0f}x real time",
                verdict(failures),
                not failures,
                {"realtime_factor": factor, "factors": factors, "setup_ms": setup_ms, "runs": figures},
            )
        )
    return Outcome(rows, [], True)
