"""A scenario over the virtual CAN bus through the live controller (`sprayarm run
--machine canopen`): the same path tracked within 1.5x of the simulated machine's
error, the bus log read back by python-can's log reader with SYNC at the period and
PDOs to every valve."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import can
import numpy as np

from sprayarm.sim.run import run_scenario
from sprayarm.sim.scenario import LinePath, Scenario

LINE = Scenario(
    name="short-line-over-the-bus",
    trajectory=LinePath(start=(8.0, 0.0, 5.5, 0.0, 0.0), end=(8.6, 0.0, 5.5, 0.0, 0.0), speed_m_s=0.2),
    seed=3,
    control_rate_hz=500.0,
)


def test_a_scenario_over_the_bus_tracks_like_the_simulated_machine() -> None:
    """Measured on a warm process: a first run compiles the nodes' and the loop's kernels
    while the bus runs, and the ticks whose encoders come late then hold (safe, but not
    what the comparison is about)."""
    run_scenario(dataclasses.replace(LINE, control_rate_hz=200.0), machine="canopen", progress=False)
    over_bus = run_scenario(LINE, machine="canopen", progress=False)
    in_process = run_scenario(dataclasses.replace(LINE), progress=False)
    assert over_bus.fault is None and over_bus.summary["completed"]
    bus_error = over_bus.summary["tracking_error_max_m"]
    sim_error = in_process.summary["tracking_error_max_m"]
    assert bus_error <= 1.5 * sim_error, (bus_error, sim_error)
    assert np.abs(over_bus.x[-1, :3] - in_process.x[-1, :3]).max() < 5e-3


def test_the_bus_log_of_a_run_reads_back(tmp_path: Path) -> None:
    """Recording every frame costs the loop's thread 10-20 us a frame (docs/machine.md):
    the recorded run goes at 200 Hz."""
    log = tmp_path / "bus.blf"
    slow = dataclasses.replace(LINE, control_rate_hz=200.0)
    run = run_scenario(slow, machine="canopen", can_log=log, progress=False)
    assert run.fault is None
    frames = list(can.LogReader(str(log)))
    syncs = [f.timestamp for f in frames if f.arbitration_id == 0x80]
    assert len(syncs) >= len(run.time_s) - 5
    rpdo_ids = {f.arbitration_id for f in frames if 0x200 <= f.arbitration_id < 0x280}
    assert len(rpdo_ids) == 8  # one RPDO stream per valve node
    # the run's summary counts the traffic the log holds, but for the shutdown after the
    # run: every valve commanded HOLD, then DISABLED, each with its SYNC
    counts = run.summary["bus"]
    assert run.summary["machine"] == "canopen"
    assert counts["syncs"] + 2 == len(syncs)
    assert counts["rpdos_sent"] + 2 * 8 == sum(1 for f in frames if 0x200 <= f.arbitration_id < 0x280)
    assert counts["pdo_timeouts"] == 0 and counts["bus_errors"] == 0


def test_the_cli_runs_the_fault_campaign_and_a_run_over_the_bus(tmp_path: Path) -> None:
    from sprayarm.cli import main

    code = main(["faults", "--out", str(tmp_path / "faults")])
    assert {"faults.md", "faults.json"} <= {p.name for p in (tmp_path / "faults").iterdir()}
    records = json.loads((tmp_path / "faults" / "faults.json").read_text(encoding="utf-8"))
    assert code == (0 if all(r["passed"] for r in records) else 4)  # 4: a case did not pass
    scenario = Path(__file__).resolve().parents[2] / "scenarios" / "side-wall-stroke.yaml"
    log_without_bus = [
        "run",
        str(scenario),
        "--can-log",
        str(tmp_path / "x.blf"),
        "--out",
        str(tmp_path / "r"),
    ]
    assert main(log_without_bus) == 2  # a bus log needs the bus
