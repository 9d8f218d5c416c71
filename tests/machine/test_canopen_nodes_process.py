"""The simulated nodes in a process of their own (machine.canopen.nodes_process) on the
pipe bus (machine.canopen.pipe_bus): start and stop, no orphan when the controller is
killed, two sessions that never hear each other, bad input refused before any valve is
enabled, a nodes' process that dies, fault injection over the control socket."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path

import can
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from sprayarm.errors import InputError
from sprayarm.hydraulics import HydraulicParams
from sprayarm.machine.canopen import CanopenMachine, NodeFaults, ValveState
from sprayarm.machine.canopen.nodes_process import NodesProcess
from sprayarm.machine.canopen.pipe_bus import (
    BATCH_FRAMES,
    FRAME,
    PeerClosed,
    PipeBus,
    decode,
    encode,
    socket_pair,
)

VALVE_RPDOS = range(0x210, 0x218)


def _gone(pid: int, within_s: float) -> bool:
    """The process `pid` ended within within_s [s] (gone, or a zombie nobody reaps)."""
    end = time.monotonic() + within_s
    while True:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except (FileNotFoundError, ProcessLookupError):
            return True
        if state in ("Z", "X"):
            return True
        if time.monotonic() >= end:
            return False
        time.sleep(0.05)


def _ticks(machine: CanopenMachine, command: float, count: int) -> np.ndarray:
    q = machine.read()
    for _ in range(count):
        machine.write(np.full(machine.n, command))
        q = machine.read()
    return q


# -- the pipe bus ---------------------------------------------------------------------------------


@given(
    identifier=st.integers(0, 0x1FFFFFFF),
    data=st.binary(max_size=8),
    extended=st.booleans(),
    remote=st.booleans(),
)
def test_a_frame_crosses_the_pipe_unchanged(
    identifier: int, data: bytes, extended: bool, remote: bool
) -> None:
    identifier = identifier if extended else identifier & 0x7FF
    sent = can.Message(
        arbitration_id=identifier, data=data, is_extended_id=extended, is_remote_frame=remote, check=False
    )
    got = decode(encode(sent, 12.5), "x")
    assert (got.arbitration_id, bytes(got.data), got.dlc) == (identifier, bytes(sent.data), sent.dlc)
    flags = (got.is_extended_id, got.is_remote_frame, got.timestamp, got.is_rx)
    assert flags == (extended, remote, 12.5, True)


def test_the_pipe_bus_says_when_its_peer_closed_or_stalls() -> None:
    ours, theirs = socket_pair()
    bus = PipeBus(ours, send_timeout_s=0.01)
    peer = PipeBus(theirs)
    with pytest.raises(can.CanOperationError, match="full"):  # the peer never reads
        for _ in range(100_000):
            bus.send(can.Message(arbitration_id=0x80, is_extended_id=False))
    assert peer.recv(timeout=0.0) is not None and bus.recv(timeout=0.01) is None
    peer.shutdown()
    with pytest.raises(PeerClosed):
        bus.recv(timeout=0.1)
    bus.shutdown()
    bus.shutdown()  # idempotent


def test_a_peer_that_closes_with_our_frames_unread_still_delivers_its_last_frames() -> None:
    """Linux reports ECONNRESET once before the frames still queued (the master closing
    with the nodes' last answers unread): its last SYNC must still be served and logged."""
    ours, theirs = socket_pair()
    bus, peer = PipeBus(ours), PipeBus(theirs)
    bus.send(can.Message(arbitration_id=0x700 + 0x10, data=[5], is_extended_id=False))  # never read
    for k in range(3):
        peer.send(can.Message(arbitration_id=0x80, data=[k], is_extended_id=False))
    peer.shutdown()
    got = [bus.recv(timeout=0.1) for _ in range(3)]
    assert [(m.arbitration_id, m.data[0]) for m in got if m is not None] == [(0x80, 0), (0x80, 1), (0x80, 2)]
    with pytest.raises(PeerClosed):
        bus.recv(timeout=0.1)
    bus.shutdown()


@given(batches=st.lists(st.integers(0, 2 * BATCH_FRAMES + 1), min_size=1, max_size=5))
def test_frames_sent_together_arrive_one_by_one_in_order(batches: list[int]) -> None:
    """send_many's frames, between single sends, arrive as if each were sent alone: all
    of them, in order, and the tap of either end sees the same frames."""
    ours, theirs = socket_pair()
    sent_tap: deque[can.Message] = deque()
    received_tap: deque[can.Message] = deque()
    bus, peer = PipeBus(ours, tap=sent_tap), PipeBus(theirs, tap=received_tap)
    expected = []
    k = 0
    for size in batches:
        batch = [
            can.Message(arbitration_id=0x180 + i % 64, data=[(k + i) & 0xFF, i & 0xFF], is_extended_id=False)
            for i in range(size)
        ]
        bus.send_many(batch)
        bus.send(can.Message(arbitration_id=0x80, data=[], is_extended_id=False))  # a SYNC alone
        expected += [(m.arbitration_id, bytes(m.data)) for m in batch] + [(0x80, b"")]
        k += size
    got = []
    while (message := peer.recv(timeout=0.0)) is not None:
        got.append((message.arbitration_id, bytes(message.data)))
    assert got == expected

    def seen(tap: deque[can.Message]) -> list[tuple[int, bytes, bool]]:
        return [(m.arbitration_id, bytes(m.data), m.is_rx) for m in tap]

    assert seen(sent_tap) == [(i, d, False) for i, d in expected]
    assert seen(received_tap) == [(i, d, True) for i, d in expected]
    bus.shutdown()
    peer.shutdown()


def test_a_batch_is_one_datagram_and_a_torn_one_is_refused() -> None:
    ours, theirs = socket_pair()
    bus = PipeBus(ours)
    bus.send_many([can.Message(arbitration_id=0x200 + i, is_extended_id=False) for i in range(9)])
    assert len(theirs.recv(1 << 16)) == 9 * FRAME.size  # the RPDOs and their SYNC: one system call
    peer = PipeBus(theirs)
    ours_raw = socket.socket(fileno=os.dup(bus.fileno()))
    ours_raw.send(encode(can.Message(arbitration_id=0x80, is_extended_id=False), 1.0) + b"\0" * 5)
    torn = f"{FRAME.size + 5} bytes; expected a multiple of {FRAME.size}"
    with pytest.raises(can.CanOperationError, match=torn):
        peer.recv(timeout=0.1)
    ours_raw.close()
    bus.shutdown()
    peer.shutdown()


def test_frames_of_a_batch_still_queued_are_delivered_before_the_peer_closed() -> None:
    ours, theirs = socket_pair()
    bus, peer = PipeBus(ours), PipeBus(theirs)
    peer.send_many([can.Message(arbitration_id=0x190 + i, is_extended_id=False) for i in range(4)])
    peer.shutdown()
    got = [bus.recv(timeout=0.1) for _ in range(4)]
    assert [m.arbitration_id for m in got if m is not None] == [0x190, 0x191, 0x192, 0x193]
    with pytest.raises(PeerClosed):
        bus.recv(timeout=0.1)
    bus.shutdown()


# -- the nodes' process ---------------------------------------------------------------------------


def test_the_nodes_process_starts_serves_and_stops(make_machine: Callable[..., CanopenMachine]) -> None:
    machine = make_machine(nodes="process")
    nodes = machine.nodes_sim
    assert isinstance(nodes, NodesProcess) and nodes.process.poll() is None
    start = machine.read()
    q = _ticks(machine, 0.5, 50)
    assert (q > start).all()  # every joint moved with its valve
    # the truth in shared memory: the plant behind the encoders (quantised, noisy)
    steps = np.asarray(machine.hydraulics.encoder_step)
    assert np.abs(q - nodes.plant.q).max() <= float((6 * steps).max())
    assert not nodes.plant.q.flags.writeable
    assert machine.figures().pdo_timeouts == 0 and machine.figures().faults == 0
    machine.shutdown()
    assert nodes.process.returncode == 0  # it ended on the stop, not killed
    machine.shutdown()  # idempotent
    nodes.stop()


def test_faults_are_injected_over_the_control_socket(make_machine: Callable[..., CanopenMachine]) -> None:
    machine = make_machine(nodes="process")
    nodes = machine.nodes_sim
    assert isinstance(nodes, NodesProcess)
    _ticks(machine, 0.5, 5)
    nodes.freeze_encoder(2)  # answered once done: the next SYNC's TPDO holds the frozen word
    before, truth = _ticks(machine, 0.5, 1), nodes.plant.q[2]
    after = _ticks(machine, 0.5, 20)
    assert after[2] == before[2] and nodes.plant.q[2] > truth + 1e-3  # the joint moves on
    assert nodes.valve_state(0) is ValveState.ACTIVE
    nodes.valve_fault(4)
    _ticks(machine, 0.5, 3)
    assert machine.fault in ("emcy", "valve_fault") and nodes.valve_state(4).is_fault
    with pytest.raises(InputError, match="IndexError"):
        nodes.stick_joint(99)


def test_sigint_does_not_end_the_nodes(make_machine: Callable[..., CanopenMachine]) -> None:
    """A Ctrl-C reaches the whole process group; the controller ends the session."""
    machine = make_machine(nodes="process")
    assert isinstance(machine.nodes_sim, NodesProcess)
    os.kill(machine.nodes_sim.pid, signal.SIGINT)
    time.sleep(0.2)
    assert machine.nodes_sim.process.poll() is None
    _ticks(machine, 0.2, 20)
    assert machine.figures().faults == 0


def test_two_sessions_never_hear_each_other(make_machine: Callable[..., CanopenMachine]) -> None:
    up, down = make_machine(nodes="process"), make_machine(nodes="process")
    q_up, q_down = up.read(), down.read()
    for _ in range(100):
        up.write(np.full(8, 0.5))
        down.write(np.full(8, -0.5))
        q_up_new, q_down_new = up.read(), down.read()
    assert (q_up_new > q_up).all() and (q_down_new < q_down).all()
    for machine in (up, down):
        counts = machine.figures()
        # each master receives its own 17 nodes' answers to its own SYNCs, nothing more
        assert counts.tpdos_received <= 17 * counts.syncs and counts.pdo_timeouts == 0
        assert counts.faults == 0


def test_a_killed_controller_leaves_no_nodes_process(tmp_path: Path) -> None:
    script = textwrap.dedent(
        """
        import sys, time
        import numpy as np
        from sprayarm.hydraulics import load_hydraulics
        from sprayarm.machine.canopen import CanopenMachine
        from sprayarm.robot import load_robot
        hydraulics = load_hydraulics(load_robot())
        q0 = 0.5 * (np.asarray(hydraulics.lower) + np.asarray(hydraulics.upper))
        machine = CanopenMachine(hydraulics, q0, dt=0.002, startup_timeout_s=3.0, sdo_timeout_s=1.0)
        print(machine.nodes_sim.pid, flush=True)
        while True:
            machine.read(); machine.write(np.full(8, 0.1)); time.sleep(0.002)
        """
    )
    controller = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert controller.stdout is not None
        nodes_pid = int(controller.stdout.readline())
        assert not _gone(nodes_pid, 0.3)  # serving
        controller.kill()
        controller.wait()
        assert _gone(nodes_pid, 5.0)
    finally:
        controller.kill()
        controller.wait()


def test_a_nodes_process_that_dies_is_a_bus_fault(make_machine: Callable[..., CanopenMachine]) -> None:
    machine = make_machine(nodes="process", pdo_timeout_s=0.01, heartbeat_s=0.02)
    assert isinstance(machine.nodes_sim, NodesProcess)
    _ticks(machine, 0.2, 5)
    machine.nodes_sim.process.kill()
    machine.nodes_sim.process.wait()
    q = _ticks(machine, 0.2, 5)
    time.sleep(0.1)
    q = machine.read()
    assert np.isnan(q).all()  # never a stale value
    kinds = {fault.kind for fault in machine.faults}
    assert "bus_error" in kinds and "heartbeat_lost" in kinds
    machine.shutdown()


def test_bad_input_is_refused_before_any_valve_is_enabled(
    make_machine: Callable[..., CanopenMachine], hydraulics: HydraulicParams, tmp_path: Path
) -> None:
    log = tmp_path / "refused.asc"
    with pytest.raises(InputError, match=r"node 0x12 \(valve telescope_1\): object 0x1000 \(device type\)"):
        make_machine(nodes="process", can_log=log, node_faults=NodeFaults(device_type={0x12: 0x192}))
    frames = list(can.LogReader(log))  # the nodes' process recorded what it saw, and ended
    assert any(f.arbitration_id == 0x612 for f in frames)  # the device type was asked
    assert not any(f.arbitration_id in VALVE_RPDOS for f in frames)
    assert not any(f.arbitration_id == 0 and f.data[0] == 0x01 for f in frames)  # no NMT start
    with pytest.raises(InputError, match="never sent its first heartbeat"):
        make_machine(nodes="process", node_faults=NodeFaults(no_heartbeat=frozenset({0x25})))
    (tmp_path / "a-folder.blf").mkdir()
    with pytest.raises(InputError, match="can_log"):
        make_machine(nodes="process", can_log=tmp_path / "a-folder.blf")
    with pytest.raises(InputError, match="nodes"):
        make_machine(nodes="elsewhere")
    with pytest.raises(InputError, match="q0"):
        NodesProcess(hydraulics, [np.nan] * 8, dt=0.002)
    assert _live_children() == []  # every refused machine ended its nodes' process


def _live_children() -> list[int]:
    """This process's children that have not ended (zombies left to their parent aside)."""
    pids = []
    for task in Path("/proc/self/task").iterdir():
        pids += [int(pid) for pid in (task / "children").read_text().split()]
    return [pid for pid in pids if not _gone(pid, 0.0)]
