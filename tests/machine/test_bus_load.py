"""The loop's bus load: the longest a frame takes (`bus.frame_bits`) against frames stuffed
bit by bit, the traffic of a SYNC cycle against the frames on the bus, and a period whose
traffic does not fit the bit rate refused before the bus is opened."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sprayarm.errors import InputError
from sprayarm.hydraulics import HydraulicParams
from sprayarm.machine.canopen import CanopenMachine
from sprayarm.machine.canopen.bus import frame_bits

UNSTUFFED_TAIL = 1 + 1 + 1 + 7 + 3  # CRC delimiter, ACK slot and delimiter, end of frame, interframe space


def _crc15(bits: list[int]) -> list[int]:
    """CAN's CRC-15 (polynomial 0x4599) of a bit sequence, most significant bit first."""
    crc = 0
    for bit in bits:
        feedback = bit ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if feedback:
            crc ^= 0x4599
    return [(crc >> (14 - k)) & 1 for k in range(15)]


def _stuffed_length(cob_id: int, data: bytes) -> int:
    """The bits a classic data frame with an 11-bit identifier takes on the wire: the
    frame from its start bit to its CRC with a stuff bit after each 5 equal bits (the stuff
    bit counting in the next run), then its fixed-form tail."""
    fields = [0] + [(cob_id >> (10 - k)) & 1 for k in range(11)] + [0, 0, 0]  # SOF, id, RTR, IDE, r0
    fields += [(len(data) >> (3 - k)) & 1 for k in range(4)]
    fields += [(byte >> (7 - k)) & 1 for byte in data for k in range(8)]
    fields += _crc15(fields)
    stuffed, run, last = 0, 0, None
    for bit in fields:
        run = run + 1 if bit == last else 1
        last = bit
        if run == 5:  # a stuff bit of the other level follows and starts a new run
            stuffed += 1
            last, run = 1 - bit, 1
    return len(fields) + stuffed + UNSTUFFED_TAIL


def test_frame_bits_of_the_sync_one_and_eight_bytes_and_the_bounds() -> None:
    assert [frame_bits(n) for n in (0, 1, 8)] == [55, 65, 135]
    for bad in (-1, 9, 1.0, True):
        with pytest.raises(InputError, match="data_bytes"):
            frame_bits(bad)  # type: ignore[arg-type]


@settings(max_examples=400, deadline=None)
@given(st.integers(0, 0x7FF), st.binary(min_size=0, max_size=8))
def test_no_frame_takes_longer_than_frame_bits(cob_id: int, data: bytes) -> None:
    length = _stuffed_length(cob_id, data)
    assert 47 + 8 * len(data) <= length <= frame_bits(len(data))


def test_a_period_whose_traffic_does_not_fit_is_refused_before_the_bus_opens(
    hydraulics: HydraulicParams, q0: np.ndarray
) -> None:
    channel = "sprayarm-load-refused"
    with can.Bus(interface="virtual", channel=channel) as listener:
        with pytest.raises(InputError) as refused:
            CanopenMachine(hydraulics, q0, dt=0.002, bitrate=1_000_000, channel=channel, nodes="thread")
        assert listener.recv(timeout=0.2) is None  # not a frame: no node started, no valve enabled
    text = str(refused.value)
    assert "does not fit the bus" in text and "2790 bit times" in text and "1000 kbit/s" in text
    assert "at least 2.85 ms" in text


@pytest.mark.parametrize("bitrate", [0, 5_000, 2_000_000, 1.0e6, True])
def test_a_bit_rate_outside_classic_can_is_refused(
    hydraulics: HydraulicParams, q0: np.ndarray, bitrate: Any
) -> None:
    with pytest.raises(InputError, match="bitrate"):
        CanopenMachine(hydraulics, q0, dt=0.004, bitrate=bitrate, nodes="thread")


def test_the_cycle_bits_are_those_of_the_frames_on_the_bus(
    make_machine: Callable[..., CanopenMachine],
) -> None:
    machine = make_machine(dt=0.004, bitrate=1_000_000)
    with can.Bus(interface="virtual", channel=machine.channel) as listener:
        for _ in range(6):
            machine.read()
            machine.write(np.zeros(machine.n))
        machine.read()  # the answers to the last SYNC are in
        frames = []
        while (frame := listener.recv(timeout=0.0)) is not None:  # what is queued, no more
            frames.append(frame)
    syncs = [k for k, frame in enumerate(frames) if frame.arbitration_id == 0x080]
    assert len(syncs) >= 3
    cycle = frames[syncs[1] : syncs[2]]  # a SYNC, the TPDOs answering it, the RPDOs of the next write
    pdos = [f for f in cycle if f.arbitration_id == 0x080 or 0x180 <= f.arbitration_id < 0x580]
    figures = machine.figures()
    assert sum(frame_bits(len(f.data)) for f in pdos) == figures.cycle_bits
    heartbeats = 17 * frame_bits(1) / machine.heartbeat_s
    assert figures.bus_load == pytest.approx((figures.cycle_bits / 0.004 + heartbeats) / 1e6)
    assert figures.bitrate_bps == 1_000_000
