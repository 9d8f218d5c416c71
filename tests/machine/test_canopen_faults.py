"""The machine side of the fault campaign (sim.faults.machine_side): every case detected,
the plant brought to a standstill, nothing moving again without an operator, the fault in
the protocol; and the harness itself can fail (a healthy run is not a detection, a moving
plant is not safe). The whole campaign: tests/sim/test_fault_campaign.py."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

import sprayarm
from sprayarm.hydraulics import HydraulicParams
from sprayarm.machine.simulated import SimulatedMachine
from sprayarm.sim.faults import DT, MOVE, Context, EncoderCheck, machine_side

KEYS = {
    "case",
    "name",
    "backend",
    "detected_after_ticks",
    "safe_state",
    "needs_operator",
    "in_protocol",
    "passed",
}


def test_the_machine_side_passes_every_case(
    tmp_path: Path, robot: sprayarm.Robot, hydraulics: HydraulicParams, q0: np.ndarray
) -> None:
    context = Context(robot, hydraulics, q0, tmp_path)
    records = [function(context) for _, _, _, function in machine_side.cases(hydraulics.n_joints)]
    assert all(set(json.loads(json.dumps(dataclasses.asdict(r)))) >= KEYS for r in records)
    failed = [(r.case, r.name, r.backend, r.detail) for r in records if not r.passed]
    assert not failed
    by_case = {(r.case, r.name, r.backend): r for r in records}
    assert {(5, "sim"), (5, "canopen"), (6, "sim"), (6, "canopen")} <= {(c, b) for c, _, b in by_case}
    # detection: a jump at the next reading, a frozen encoder after 25 ticks of an open valve,
    # a refused start-up before the first tick
    assert by_case[(6, "encoder jump", "canopen")].detected_after_ticks == 1
    assert by_case[(5, "encoder frozen", "sim")].detected_after_ticks in (25, 26)
    assert by_case[(7, "no encoder data at start-up", "canopen")].detected_after_ticks == 0
    assert by_case[(12, "valve reports a fault", "canopen")].detail == "emcy"


def test_the_encoder_check_is_quiet_on_a_healthy_run(
    robot: sprayarm.Robot, hydraulics: HydraulicParams, q0: np.ndarray
) -> None:
    machine = SimulatedMachine(hydraulics, q0, dt=DT, seed=3)
    check = EncoderCheck(hydraulics, robot.velocity_limits, dt=DT)
    for k in range(600):
        command = np.full(hydraulics.n_joints, MOVE if (k // 150) % 2 == 0 else -MOVE)
        assert check.check(machine.read(), command) is None, k
        machine.write(command)


def test_a_case_without_a_fault_fails(tmp_path: Path, robot: sprayarm.Robot, hydraulics: HydraulicParams,
                                      q0: np.ndarray, monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    monkeypatch.setattr(machine_side, "TIMEOUT_TICKS", 50)
    context = Context(robot, hydraulics, q0, tmp_path)
    run = machine_side._run(context, SimulatedMachine(hydraulics, q0, dt=DT), "healthy")
    record = machine_side._record(5, "nothing injected", "sim", run, run.until_fault())
    assert record.detected_after_ticks is None and not record.passed


def test_a_plant_that_keeps_moving_is_not_safe(
    tmp_path: Path, robot: sprayarm.Robot, hydraulics: HydraulicParams, q0: np.ndarray
) -> None:
    context = Context(robot, hydraulics, q0, tmp_path)
    run = machine_side._run(context, SimulatedMachine(hydraulics, q0, dt=DT), "moving")
    run.step(20)
    run.stopped = "a fault the machine ignores"
    run.check = EncoderCheck(hydraulics, robot.velocity_limits, dt=DT)

    def keep_moving(count: int = 1) -> None:  # a stop that is never made
        for _ in range(count):
            run.machine.read()
            run.machine.write(np.full(hydraulics.n_joints, MOVE))

    run.step = keep_moving  # type: ignore[method-assign]
    safe, held, _ = run.finish()
    assert not safe and not held
