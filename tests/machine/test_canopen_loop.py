"""The paced loop over the bus: its table for both backends and its figures (counts only;
tests assert no wall-clock figure)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from sprayarm.errors import InputError
from sprayarm.machine.canopen import CanopenMachine
from sprayarm.sim import bus_loop as loop


def test_the_command_line_prints_a_row_per_backend(capsys: pytest.CaptureFixture[str]) -> None:
    assert loop.main(["--rate", "200", "--seconds", "0.2"]) == 0
    rows = capsys.readouterr().out.splitlines()
    assert rows[0].split()[:4] == ["machine", "ticks", "p50", "us"]
    assert [row.split()[0] for row in rows[1:]] == ["sim", "canopen"]
    assert all(row.split()[1] == "40" for row in rows[1:])  # ticks


def test_a_paced_run_counts_the_bus(make_machine: Callable[..., CanopenMachine]) -> None:
    machine = make_machine(dt=0.005)
    result = loop.paced_run(machine, period_s=0.005, ticks=50, realtime_priority=None)
    assert result.machine == "canopen" and result.pacing.ticks == 50
    assert result.bus.syncs == 51 and result.bus.rpdos_sent == 8 * 50
    # SYNCs, RPDOs, NMT pre-operational and start, 3 expedited SDO requests to each of 16
    # nodes and 2 to the pump controller (device type, heartbeat time)
    assert result.bus.frames_sent == 51 + 8 * 50 + 2 + 3 * 16 + 2
    assert result.nan_reads == 0 and result.fault is None


def test_commands_and_bad_ticks() -> None:
    commands = loop.sinusoid_commands(8, 1000, 0.002)
    assert commands.shape == (1000, 8) and np.abs(commands).max() <= 0.4
    with pytest.raises(InputError, match="ticks"):
        loop.paced_run(object(), period_s=0.002, ticks=0)
