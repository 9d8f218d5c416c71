"""The whole campaign: every fault-injection case that the campaign runs, faults.json and
faults.md."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from sprayarm.hydraulics import load_hydraulics
from sprayarm.robot import Robot, load_robot
from sprayarm.sim.faults import controller_side, machine_side, protocol_side, scan_side, session_side
from sprayarm.sim.faults.records import CaseFunction, Context, FaultRecord

HEADER = ("case", "name", "backend", "detected after ticks", "safe state", "needs operator", "in protocol")


def cases(n: int) -> list[tuple[int, str, str, CaseFunction]]:
    """The campaign in the order of the cases' numbers: (case, name, backend, function)."""
    every = [
        *machine_side.cases(n),
        *session_side.cases(),
        *controller_side.cases(),
        *scan_side.cases(),
        *protocol_side.cases(),
    ]
    return sorted(every, key=lambda item: item[0])


def run_campaign(out: str | Path, *, robot: Robot | None = None) -> list[FaultRecord]:
    """Run every case; write faults.json (the records) and faults.md (a table) into `out`."""
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    arm = robot if robot is not None else load_robot()
    hydraulics = load_hydraulics(arm)
    q0 = 0.5 * (np.asarray(hydraulics.lower) + np.asarray(hydraulics.upper))
    work = out_dir / "protocols"
    work.mkdir(exist_ok=True)
    context = Context(arm, hydraulics, q0, work)
    records = [function(context) for _, _, _, function in cases(hydraulics.n_joints)]
    (out_dir / "faults.json").write_text(json.dumps([asdict(r) for r in records], indent=2) + "\n")
    (out_dir / "faults.md").write_text(table(records))
    return records


def table(records: list[FaultRecord]) -> str:
    """faults.md: one row a record, the count of passed cases, the details below."""
    lines = ["| " + " | ".join((*HEADER, "passed")) + " |", "|---" * (len(HEADER) + 1) + "|"]
    for r in records:
        ticks = "-" if r.detected_after_ticks is None else str(r.detected_after_ticks)
        flags = (r.safe_state, r.needs_operator, r.in_protocol, r.passed)
        lines.append(
            f"| {r.case} | {r.name} | {r.backend} | {ticks} | " + " | ".join(map(_yes, flags)) + " |"
        )
    passed = sum(r.passed for r in records)
    numbers = sorted({r.case for r in records})
    notes = [f"- case {r.case}, {r.name} ({r.backend}; {r.recorded_in}): {r.detail}" for r in records]
    return (
        "# Fault campaign\n\n"
        + f"{passed} of {len(records)} records passed; cases {', '.join(map(str, numbers))}.\n\n"
        + "\n".join(lines)
        + "\n\n## Details\n\n"
        + "\n".join(notes)
        + "\n"
    )


def _yes(value: bool) -> str:
    return "yes" if value else "no"
