"""The bus log of a paced run, read back with python-can's LogReader in each format and
decoded here from the frames alone (COB-IDs and byte layouts of CiA 301/408/406, not the
backend's code): heartbeats of every node, SYNC at the loop period, start-up checks before
NMT start, one RPDO per valve and SYNC with the commanded set-points, TPDOs of every node,
the pump controller's pressure and flow (CiA 404 process values, two REAL32)."""

from __future__ import annotations

import struct
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path

import can
import numpy as np
import pytest

from sprayarm.machine.canopen import CanopenMachine
from sprayarm.sim.bus_loop import paced_run, sinusoid_commands

PERIOD_S = 0.005
TICKS = 120
VALVES = range(0x10, 0x18)
ENCODERS = range(0x20, 0x28)
PUMP = 0x30


@pytest.mark.parametrize("nodes", ["process", "thread"])
@pytest.mark.parametrize("suffix", [".asc", ".blf", ".log"])
def test_the_bus_log_reads_back_and_decodes(
    make_machine: Callable[..., CanopenMachine], tmp_path: Path, suffix: str, nodes: str
) -> None:
    """The nodes in their own process record the bus from their end of the pipe; in a
    thread of this process a recorder's handle on the virtual channel does."""
    path = tmp_path / f"bus{suffix}"
    machine = make_machine(dt=PERIOD_S, can_log=path, nodes=nodes)
    result = paced_run(machine, period_s=PERIOD_S, ticks=TICKS, realtime_priority=None)
    machine.shutdown()
    figures = machine.figures()
    frames = [m for m in can.LogReader(path) if not m.is_error_frame]
    ids = [m.arbitration_id for m in frames]
    assert len(frames) >= figures.frames_sent  # the master's frames and the nodes' answers

    # start-up: the device type (SDO upload of 0x1000) of every node before NMT start
    start = next(i for i, m in enumerate(frames) if m.arbitration_id == 0 and m.data[0] == 0x01)
    for node in (*VALVES, *ENCODERS, PUMP):
        asked = [m for m in frames[:start] if m.arbitration_id == 0x600 + node and m.data[0] == 0x40]
        assert any(struct.unpack_from("<HB", m.data, 1) == (0x1000, 0) for m in asked), hex(node)
    assert not any(0x210 <= i <= 0x217 for i in ids[:start])  # no valve command before NMT start

    # heartbeats of every node in OPERATIONAL, every 50 ms
    beats: dict[int, list[float]] = defaultdict(list)
    for m in frames[start:]:
        if 0x700 < m.arbitration_id < 0x780 and m.data[0] == 0x05:
            beats[m.arbitration_id - 0x700].append(m.timestamp)
    assert set(beats) == {*VALVES, *ENCODERS, PUMP}
    for node, times in beats.items():
        assert len(times) >= 3, hex(node)
        assert 0.035 <= float(np.median(np.diff(times))) <= 0.075, hex(node)

    # SYNC (no data) once per tick at the loop period, plus one at start-up and two at shutdown
    syncs = [i for i, m in enumerate(frames) if m.arbitration_id == 0x080]
    assert len(syncs) == figures.syncs == TICKS + 3
    assert all(frames[i].dlc == 0 for i in syncs)
    # on the pacer's grid: the span is the ticks' deadlines apart (a tick that overran skips
    # whole periods), up to two ticks' lateness and work; most intervals are one period
    times = np.array([frames[i].timestamp for i in syncs[1 : TICKS + 1]])
    periods = TICKS - 1 + result.pacing.missed_deadlines
    assert abs((times[-1] - times[0]) - periods * PERIOD_S) <= 2 * (result.pacing.jitter_max_s + PERIOD_S)
    assert float(np.median(np.round(np.diff(times) / PERIOD_S))) == 1.0

    # between two SYNCs one RPDO to every valve: control word ACTIVE and the set-point sent
    commands = sinusoid_commands(8, TICKS, PERIOD_S)
    for tick in range(TICKS):
        window = frames[syncs[tick] + 1 : syncs[tick + 1]]
        rpdos = {
            m.arbitration_id - 0x200: struct.unpack("<Hh", m.data)
            for m in window
            if 0x210 <= m.arbitration_id <= 0x217
        }
        assert sorted(rpdos) == list(VALVES), tick
        for joint, node in enumerate(VALVES):
            control_word, setpoint = rpdos[node]
            assert control_word == 0x0007  # DISABLED | HOLD | ACTIVE bits
            assert setpoint == round(commands[tick, joint] * 0x4000)
    closing = [struct.unpack("<Hh", m.data) for m in frames[syncs[TICKS] :] if m.arbitration_id == 0x210]
    assert closing == [(0x0003, 0), (0x0001, 0)]  # HOLD, then DISABLED, spool centred

    # every node answers every SYNC with its TPDO1: encoders 8 bytes, valves 4
    for node in ENCODERS:
        answers = [m for m in frames if m.arbitration_id == 0x180 + node]
        assert len(answers) >= len(syncs) - 1 and all(m.dlc == 8 for m in answers)
    for node in VALVES:
        answers = [m for m in frames if m.arbitration_id == 0x180 + node]
        assert len(answers) >= len(syncs) - 1 and all(m.dlc == 4 for m in answers)
        states = {struct.unpack("<Hh", m.data)[0] & 0x0F for m in answers}
        assert 0b1111 in states and states <= {0b1000, 0b1111, 0b1011, 0b1001}  # INIT, ACTIVE, HOLD, DISABLED
    pump = [struct.unpack("<ff", m.data) for m in frames if m.arbitration_id == 0x180 + PUMP]
    assert len(pump) >= len(syncs) - 1 and all(m.dlc == 8 for m in frames if m.arbitration_id == 0x1B0)
    pressures, flows = np.array(pump).T
    assert pressures.max() == pytest.approx(200.0) and (pressures > 0).all()  # the sc30's pump: 200 bar
    assert flows.max() > 1.0 and (flows >= 0).all() and flows.max() <= 160.0 * (1 + 1e-6)  # L/min
    assert result.pacing.ticks == TICKS and result.nan_reads == 0
