"""The `canopen` backend over the virtual bus: the same trajectory as the `sim` backend one
period later, start-up checks that refuse a bad node before any valve is enabled, and
the faults the backend detects by itself."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any

import can
import numpy as np
import pytest

from sprayarm.errors import InputError
from sprayarm.hydraulics import HydraulicParams
from sprayarm.machine import backend
from sprayarm.machine.canopen import CanopenMachine, NodeFaults, ValveState, profiles
from sprayarm.machine.simulated import SimulatedMachine

#: generous waits: the 2-core machine runs other work beside the tests
PATIENT = {"pdo_timeout_s": 2.0, "rpdo_deadline_s": 5.0, "startup_timeout_s": 3.0, "sdo_timeout_s": 1.0}
TICKS = 300
DT = 0.002


def commands(n: int, ticks: int = TICKS, *, quantised: bool = True) -> np.ndarray:
    """A fixed valve command sequence (ticks, n): steps and ramps of every valve, through
    the deadband; on the valves' 1/16384 grid when `quantised` (what the bus carries)."""
    t = np.arange(ticks)[:, None] * DT
    sequence = 0.8 * np.sin(2 * np.pi * t / (0.2 + 0.05 * np.arange(n))) * (t < 0.45) + 0.3 * (t >= 0.45)
    sequence[:, ::2] *= -1.0
    if quantised:
        sequence = np.round(sequence * 0x4000) / 0x4000
    return sequence


def run_both(
    hydraulics: HydraulicParams, q0: np.ndarray, sequence: np.ndarray, **options: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, CanopenMachine]:
    """The reads and true joints of SimulatedMachine and CanopenMachine for `sequence`."""
    sim = SimulatedMachine(hydraulics, q0, dt=DT, seed=7)
    bus = CanopenMachine(hydraulics, q0, dt=DT, seed=7, nodes="thread", **PATIENT, **options)
    assert bus.nodes_sim is not None
    bus.nodes_sim.record_truth = True
    sim_reads, bus_reads, sim_true = [], [], []
    try:
        for command in sequence:
            sim_reads.append(sim.read())
            bus_reads.append(bus.read())
            sim.write(command)
            bus.write(command)
            sim_true.append(sim.state.q.copy())
        bus.read()  # the TPDOs of the last SYNC: the nodes have served it
        bus_true = np.array(bus.nodes_sim.true_q)
    finally:
        bus.shutdown()
    return np.array(sim_reads), np.array(bus_reads), np.array(sim_true), bus_true, bus


def test_the_registry_names_the_backend() -> None:
    assert backend("canopen") is CanopenMachine
    with pytest.raises(InputError, match="machine backend 'ethercat' is not known; valid: canopen, sim"):
        backend("ethercat")


def test_the_bus_gives_the_sim_trajectory_one_period_later(
    hydraulics: HydraulicParams, q0: np.ndarray
) -> None:
    sequence = commands(hydraulics.n_joints)
    sim_reads, bus_reads, sim_true, bus_true, machine = run_both(hydraulics, q0, sequence)
    # the plant behind the bus at the SYNC of each write (the start-up SYNC is not recorded):
    # a command is taken at the SYNC after it (synchronous RPDOs) and acts for the period
    # up to the next one: exactly the sim plant one tick later, bit for bit
    assert bus_true.shape == (TICKS, hydraulics.n_joints)
    np.testing.assert_array_equal(bus_true[0], q0)
    np.testing.assert_array_equal(bus_true[1:], sim_true[:-1])
    # the encoders: noise draws differ by one tick (one draw per SYNC as sim draws per read),
    # whole counts on the bus: within 5 counts (measured: 3.5 counts at most)
    steps = np.asarray(hydraulics.encoder_step)
    difference = np.abs(bus_reads[1:] - sim_reads[:-1]) / steps
    assert np.isfinite(bus_reads).all()
    assert difference.max() <= 5.0
    # the delay is one period: the lag with the smallest difference
    motion = np.abs(sim_reads[-1] - sim_reads[0]) / steps  # counts
    assert (motion > 10).sum() >= 7  # the main boom lift barely starts in 0.6 s
    errors = [np.abs(bus_reads[lag:] - sim_reads[: TICKS - lag]).mean() for lag in range(4)]
    assert int(np.argmin(errors)) == 1
    figures = machine.figures()
    assert figures.syncs == TICKS + 3 and figures.rpdos_sent == 8 * (TICKS + 2)  # with 2 at shutdown
    assert figures.pdo_timeouts == 0 and figures.bus_errors == 0 and figures.faults == 0


def test_without_encoder_noise_the_reads_agree_exactly(hydraulics: HydraulicParams, q0: np.ndarray) -> None:
    quiet = dataclasses.replace(hydraulics, encoder_noise_sigma=np.zeros(hydraulics.n_joints))
    sim_reads, bus_reads, *_ = run_both(quiet, q0, commands(quiet.n_joints, 120))
    np.testing.assert_allclose(bus_reads[1:], sim_reads[:-1], rtol=0, atol=1e-12)


def test_the_pump_figures_come_over_the_bus(hydraulics: HydraulicParams, q0: np.ndarray) -> None:
    """The pump controller's pressure and flow (CiA 404, REAL32) give the pump's figures
    as the `sim` backend reports them, one period later (the bus's delay) and within the
    REAL32's precision: while the pump keeps up and while the valves share its flow, and
    after the pump weakens (the master not told)."""
    sequence = np.full((160, hydraulics.n_joints), 0.875)  # every valve wide open (on the bus grid)
    sim = SimulatedMachine(hydraulics, q0, dt=DT, seed=7)
    bus = CanopenMachine(hydraulics, q0, dt=DT, seed=7, **PATIENT)
    assert bus.nodes_sim is not None
    weak = 0.3 * hydraulics.pump.max_flow_m3s
    sim_out, bus_out = [], []
    try:
        for tick, command in enumerate(sequence):
            if tick == 100:
                bus.nodes_sim.set_pump_flow(weak)  # from the SYNC of this write on
                packed = sim.params.hydraulics.copy()
                packed[1] = weak
                sim.params = sim.params._replace(hydraulics=packed)
            sim.read()
            bus.read()
            sim_out.append(sim.write(command))
            bus_out.append(bus.write(command))
    finally:
        bus.shutdown()
    sim_figures, bus_figures = np.array(sim_out), np.array(bus_out)  # (ticks, 2): demand, supply
    assert np.isfinite(bus_figures).all()
    # bus_out[k] is what the controller reported at the read before write k: the period
    # the plant behind the bus ran up to that SYNC, sim's period k - 2, or the one before
    # when the pump controller's TPDO (the last of a SYNC, not waited for) came after the
    # read (but at the switch: the nodes' thread serves the SYNC of write 99 before or
    # after the pump weakens)
    same = np.r_[3:100, 105 : len(sequence)]
    lag2 = np.isclose(bus_figures[same], sim_figures[same - 2], rtol=2e-6, atol=0).all(axis=1)
    lag3 = np.isclose(bus_figures[same], sim_figures[same - 3], rtol=2e-6, atol=0).all(axis=1)
    assert (lag2 | lag3).all(), np.flatnonzero(~(lag2 | lag3))
    assert bus_figures[:10, 1].min() == 1.0  # the spools still opening: the pump keeps up
    assert 0.5 < bus_figures[99, 1] < 1.0  # every valve open: the valves share the pump's flow
    delivered = bus_figures[-1, 0] * bus_figures[-1, 1]  # what the pump gives [m^3/s]
    assert delivered == pytest.approx(weak, rel=1e-5)


def test_commands_off_the_valve_grid_stay_close(hydraulics: HydraulicParams, q0: np.ndarray) -> None:
    """The bus carries the set-point in 1/16384 steps; the trajectory then differs from the
    unquantised sim run by at most 1e-5 [rad, m] in 0.6 s (measured 3e-7)."""
    sequence = commands(hydraulics.n_joints, quantised=False)
    _, _, sim_true, bus_true, _ = run_both(hydraulics, q0, sequence)
    assert np.abs(bus_true[1:] - sim_true[:-1]).max() <= 1e-5


# -- start-up: bad nodes, refused before any valve is enabled ------------------------------


class Listen:
    """Every frame on a virtual channel, from a plain python-can bus."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.frames: list[can.Message] = []
        self.notifier = can.Notifier(self.bus, [self.frames.append])

    def close(self) -> list[can.Message]:
        time.sleep(0.05)
        self.notifier.stop()
        self.bus.shutdown()
        return self.frames


def refused(
    make: Callable[..., CanopenMachine], channel: str, message: str, **options: Any
) -> list[can.Message]:
    listen = Listen(channel)
    try:
        with pytest.raises(InputError, match=message):
            make(channel=channel, **options)
    finally:
        frames = listen.close()
    enabling = [f for f in frames if 0x210 <= f.arbitration_id <= 0x217]  # an RPDO to a valve
    started = [f for f in frames if f.arbitration_id == 0 and f.data[0] == 0x01]  # NMT start
    assert not enabling and not started
    return frames


def test_a_wrong_device_type_is_refused(make_machine: Callable[..., CanopenMachine]) -> None:
    frames = refused(
        make_machine,
        "wrong-type",
        r"node 0x12 \(valve telescope_1\): object 0x1000 \(device type\) is 0x00000192; expected 0x00000198",
        node_faults=NodeFaults(device_type={0x12: 0x192}),
    )
    assert any(f.arbitration_id == 0x612 and f.data[:4] == bytes([0x40, 0x00, 0x10, 0x00]) for f in frames)


def test_a_rotary_encoder_on_a_telescope_is_refused(make_machine: Callable[..., CanopenMachine]) -> None:
    refused(
        make_machine,
        "wrong-encoder",
        r"node 0x22 \(encoder telescope_1\): object 0x1000 \(device type\) is 0x00020196; "
        r"expected 0x00070196",
        node_faults=NodeFaults(device_type={0x22: profiles.ROTARY_ENCODER_DEVICE_TYPE}),
    )


def test_a_silent_node_is_refused(make_machine: Callable[..., CanopenMachine]) -> None:
    refused(
        make_machine,
        "silent",
        r"node 0x23 \(encoder knuckle_lift\) does not answer: "
        r"SDO upload of object 0x1000 sub 0 \(device type\)",
        node_faults=NodeFaults(silent=frozenset({0x23})),
        sdo_timeout_s=0.5,
    )


def test_a_node_without_a_first_heartbeat_is_refused(make_machine: Callable[..., CanopenMachine]) -> None:
    refused(
        make_machine,
        "no-heartbeat",
        r"node 0x15 \(valve telescope_2\) never sent its first heartbeat "
        r"\(object 0x1017, producer time 50 ms\)",
        node_faults=NodeFaults(no_heartbeat=frozenset({0x15})),
        startup_timeout_s=0.3,
    )


def test_bad_options_are_refused(make_machine: Callable[..., CanopenMachine], tmp_path: Any) -> None:
    with pytest.raises(
        InputError, match=r"can_interface: 'carrier-pigeon' is not a python-can interface; valid: .*virtual"
    ):
        make_machine(interface="carrier-pigeon")
    with pytest.raises(InputError, match=r"can_channel: none given; the 'socketcan' interface needs one"):
        make_machine(interface="socketcan")
    with pytest.raises(InputError, match=r"can_log: '.*bus\.pcap': the extension is not valid; valid: \.asc"):
        make_machine(can_log=tmp_path / "bus.pcap")
    with pytest.raises(InputError, match=r"missing\.eds: cannot read the EDS file"):
        make_machine(valve_eds=tmp_path / "missing.eds")
    with pytest.raises(InputError, match=r"q0"):
        make_machine(q0=np.zeros(3))


def test_a_write_checks_its_command(make_machine: Callable[..., CanopenMachine]) -> None:
    machine = make_machine()
    with pytest.raises(InputError, match="command"):
        machine.write(np.full(8, np.nan))
    with pytest.raises(InputError, match=r"expected values in \[-1, 1\]"):
        machine.write(np.full(8, 1.5))


def test_shutdown_closes_every_valve_and_is_idempotent(make_machine: Callable[..., CanopenMachine]) -> None:
    machine = make_machine()
    for _ in range(20):
        machine.read()
        machine.write(np.full(8, 0.5))
    assert machine.valve_states() == [ValveState.ACTIVE] * 8
    nodes = machine.nodes_sim
    assert nodes is not None
    machine.shutdown()
    assert [nodes.valve_state(j) for j in range(8)] == [ValveState.DISABLED] * 8
    machine.shutdown()
    assert machine.write(np.full(8, 0.5)) is not None  # after shutdown: nothing is sent
    assert machine.figures().syncs == 23


# -- faults the backend detects ----------------------------------------------------------------


def tick(machine: CanopenMachine, command: float, count: int, pause_s: float = 0.0) -> np.ndarray:
    q = machine.read()
    for _ in range(count):
        q = machine.read()
        machine.write(np.full(machine.n, command))
        if pause_s:
            time.sleep(pause_s)
    return q


def test_an_rpdo_deadline_puts_the_valve_in_its_safe_state(
    make_machine: Callable[..., CanopenMachine],
) -> None:
    machine = make_machine(rpdo_deadline_s=0.05)
    nodes = machine.nodes_sim
    assert nodes is not None
    tick(machine, 0.6, 30)
    nodes.drop_rpdos(2)  # the valve of telescope_1 no longer hears the controller
    start = time.monotonic()
    while time.monotonic() - start < 0.5 and nodes.valve_state(2) is not ValveState.FAULT_HOLD:
        tick(machine, 0.6, 1, pause_s=0.002)
    assert nodes.valve_state(2) is ValveState.FAULT_HOLD
    q = tick(machine, 0.6, 5)
    assert any(f.kind == "emcy" and "rpdo_timeout" in f.detail and f.node_id == 0x12 for f in machine.faults)
    assert machine.fault is not None
    # the backend holds every valve from its fault on; the spools centre and the arm stops
    q_stopped = tick(machine, 0.6, 150)
    q_later = tick(machine, 0.6, 50)
    steps = np.asarray(machine.hydraulics.encoder_step)
    assert (np.abs(q_later - q_stopped) <= 10 * steps).all()  # 50 ticks later: within the noise
    assert np.abs(q_stopped - q).max() > 0  # it moved while the spools closed
    # every valve holds (a valve the busy machine starved of RPDOs too would be in FAULT_HOLD)
    assert set(machine.valve_states()) <= {ValveState.HOLD, ValveState.FAULT_HOLD}
    assert nodes.valve_state(2) is ValveState.FAULT_HOLD


def test_an_emergency_becomes_a_fault_that_needs_an_operator(
    make_machine: Callable[..., CanopenMachine],
) -> None:
    machine = make_machine()
    nodes = machine.nodes_sim
    assert nodes is not None
    tick(machine, 0.5, 20)
    nodes.valve_fault(4)  # outer_boom_swing: a device fault
    tick(machine, 0.5, 5)
    emcy = [f for f in machine.faults if f.kind == "emcy"]
    assert emcy and emcy[0].node == "valve outer_boom_swing" and "0x5000 (device_hardware)" in emcy[0].detail
    assert machine.emergencies[0].name == "device_hardware"
    assert machine.fault == "emcy"
    assert nodes.valve_state(4) is ValveState.FAULT_HOLD
    tick(machine, 0.5, 50)
    assert nodes.valve_state(4) is ValveState.FAULT_HOLD  # no automatic reset
    assert machine.reset_faults()
    tick(machine, 0.5, 5)
    assert nodes.valve_state(4) is ValveState.FAULT_HOLD  # its cause is still there
    nodes.clear_valve_fault(4)
    assert machine.reset_faults()
    tick(machine, 0.5, 5)
    assert machine.valve_states() == [ValveState.ACTIVE] * 8


def test_a_lost_heartbeat_is_a_fault(make_machine: Callable[..., CanopenMachine]) -> None:
    machine = make_machine(heartbeat_s=0.02, heartbeat_timeout_s=0.06)
    nodes = machine.nodes_sim
    assert nodes is not None
    tick(machine, 0.2, 10)
    assert machine.fault is None
    nodes.stop_heartbeat(0x21)
    start = time.monotonic()
    while machine.fault is None and time.monotonic() - start < 1.0:
        tick(machine, 0.2, 1, pause_s=0.005)
    assert machine.fault == "heartbeat_lost"
    assert machine.faults[0].node == "encoder main_boom_lift" and machine.faults[0].node_id == 0x21
    assert not machine.reset_faults()  # the cause is still there
    tick(machine, 0.2, 5)
    assert machine.valve_states() == [ValveState.HOLD] * 8


def test_a_node_that_falls_silent_reads_nan(make_machine: Callable[..., CanopenMachine]) -> None:
    machine = make_machine(pdo_timeout_s=0.01)
    nodes = machine.nodes_sim
    assert nodes is not None
    tick(machine, 0.2, 10)
    nodes.mute(0x25)  # encoder of telescope_2
    for missed in (1, 2, 3):
        machine.write(np.zeros(8))
        q = machine.read()
        assert np.isnan(q[5]) and np.isfinite(np.delete(q, 5)).all()  # never a stale value
        assert machine.figures().pdo_timeouts == missed
        assert machine.fault == (None if missed < 3 else "pdo_timeout")  # the third miss in a row
    assert machine.faults[0].node == "encoder telescope_2" and "3 SYNCs in a row" in machine.faults[0].detail


def test_an_encoder_alarm_is_a_fault(make_machine: Callable[..., CanopenMachine]) -> None:
    machine = make_machine()
    nodes = machine.nodes_sim
    assert nodes is not None
    tick(machine, 0.2, 10)
    nodes.encoder_alarm(7)
    tick(machine, 0.2, 5)
    kinds = {(f.kind, f.node) for f in machine.faults}
    assert ("encoder_alarm", "encoder nozzle_tilt") in kinds
    assert ("emcy", "encoder nozzle_tilt") in kinds


def servo_error(machine: Any, q0: np.ndarray, span: np.ndarray, dt: float, ticks: int) -> float:
    """RMS joint tracking error of a P servo on a slow sine (relative to its amplitude)."""
    errors = []
    for k in range(ticks):
        reference = q0 + span * np.sin(2 * np.pi * k * dt / 6.0)
        error = (reference - machine.read()) / span
        errors.append(error)
        machine.write(np.clip(8.0 * error, -1.0, 1.0))
    machine.shutdown()
    settled = np.array(errors)[int(0.5 / dt) :]
    return float(np.sqrt((settled**2).mean()))


def test_a_joint_servo_tracks_as_well_over_the_bus(hydraulics: HydraulicParams, q0: np.ndarray) -> None:
    """The one period of delay costs a closed loop little: at 5 ms the RMS tracking error
    of a joint servo is 1.003x the sim backend's (measured; 1.001x at 2 ms, 1.010x at 10 ms)."""
    dt, ticks = 0.005, 800
    span = 0.02 * (np.asarray(hydraulics.upper) - np.asarray(hydraulics.lower))
    sim = servo_error(SimulatedMachine(hydraulics, q0, dt=dt, seed=1), q0, span, dt, ticks)
    bus = servo_error(CanopenMachine(hydraulics, q0, dt=dt, seed=1, **PATIENT), q0, span, dt, ticks)
    assert 0.02 < sim < 0.04  # the servo tracks (error 2.7 % of the amplitude)
    assert bus / sim <= 1.05
