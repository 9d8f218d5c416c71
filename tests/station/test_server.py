"""The station's server side without a browser: the requests of pages with their roles,
through the access rules to the live controller paced in its thread, and the protocol."""

from __future__ import annotations

import contextlib
import sqlite3
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from conftest import fresh_frame as fresh
from sprayarm.errors import InputError
from sprayarm.station import Station, StationConfig
from sprayarm.station.jog import HOLD_HZ, RELEASE_S

VIEWER, OPERATOR, SECOND, ENGINEER = 1, 2, 3, 4


@pytest.fixture(scope="module")
def station(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Station]:
    out = tmp_path_factory.mktemp("station")
    station = Station(StationConfig(out=out))
    station.start()
    assert station.wait_ready(300.0), station.error
    for client in (VIEWER, OPERATOR, SECOND, ENGINEER):
        station.connect(client)
    assert station.login(OPERATOR, "operator").accepted
    assert station.login(SECOND, "operator").accepted
    assert station.login(ENGINEER, "engineer").accepted
    yield station
    station.stop()


@pytest.fixture(autouse=True)
def released(station: Station) -> Iterator[None]:
    """Each test starts with motion free and leaves it free."""
    yield
    for client in (OPERATOR, SECOND, ENGINEER):
        station.release_motion(client)


def hold(station: Station, client: int, label: str, seconds: float, rate_hz: float = HOLD_HZ) -> None:
    """Hold a jog button: its hold messages at rate_hz for `seconds`."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        station.jog(client, label)
        time.sleep(1.0 / rate_hz)


def nozzle(station: Station) -> np.ndarray:
    return fresh(station).telemetry.x.copy()


@contextlib.contextmanager
def operated(config: StationConfig) -> Iterator[Station]:
    """A station of its own, started, with OPERATOR logged in; stopped at the end."""
    station = Station(config)
    station.start()
    try:
        assert station.wait_ready(300.0), station.error
        station.connect(OPERATOR)
        assert station.login(OPERATOR, "operator").accepted
        yield station
    finally:
        station.stop()


def settle(station: Station, seconds: float = 0.5) -> None:
    time.sleep(seconds)


def test_a_viewer_cannot_move_the_arm_and_the_refusal_is_logged(station: Station) -> None:
    before = nozzle(station)
    for action in ("mode_cartesian", "press_enable", "pump_on", "reset"):
        reply = station.press(VIEWER, action)
        assert not reply.accepted and "role viewer" in reply.reason
    assert not station.jog(VIEWER, "+x [W]").accepted
    assert not station.set_parameter(VIEWER, "stand_off_m", "1.2 m").accepted
    settle(station, 0.3)
    assert np.abs(nozzle(station)[:3] - before[:3]).max() < 5e-3  # encoder noise only
    refused = [line for line in station.protocol_lines(50) if line.kind == "access_refused"]
    assert any("mode_cartesian" in line.detail and line.who == f"viewer {VIEWER}" for line in refused)


def test_a_mode_button_lights_its_lamp_only_in_that_mode(station: Station) -> None:
    assert station.press(OPERATOR, "mode_cartesian").accepted
    frame = fresh(station)
    assert frame.unit.mode == "cartesian"
    assert "mode_cartesian" in frame.unit.lamps
    assert not {"mode_manual", "mode_automatic", "mode_off"} & frame.unit.lamps


def test_a_jog_moves_the_arm_and_a_released_button_stops_it(station: Station) -> None:
    assert station.press(OPERATOR, "mode_cartesian").accepted
    assert station.press(OPERATOR, "press_enable").accepted
    before = nozzle(station)
    hold(station, OPERATOR, "+x [W]", 1.0)
    moved = nozzle(station) - before
    assert moved[0] > 0.05, moved  # along the tunnel, forward
    settle(station, RELEASE_S + 0.5)  # released, and the mode's stop ramp
    still = nozzle(station)
    settle(station, 0.3)
    assert np.abs(nozzle(station)[:3] - still[:3]).max() < 5e-3


def test_a_slow_page_jogs_smoothly_and_letting_go_stops_at_once(station: Station) -> None:
    assert station.press(OPERATOR, "mode_cartesian").accepted
    assert station.press(OPERATOR, "press_enable").accepted
    before = nozzle(station)
    hold(station, OPERATOR, "+z [R]", 1.5, rate_hz=6.0)  # a page drawing 6 frames a second
    moved = nozzle(station) - before
    assert moved[2] > 0.12, moved  # 0.5 of 0.3 m/s for 1.5 s, less the ramps
    station.jog_release(OPERATOR, "+z [R]")
    frame = fresh(station)
    assert not np.any(frame.jog)  # released at once, not after RELEASE_S
    hold(station, OPERATOR, "-z [F]", 0.3)
    time.sleep(RELEASE_S + 0.05)  # a page that stalls: its jog is gone
    assert not np.any(fresh(station).jog)


def test_a_page_silent_for_a_while_jogs_again_with_the_same_button(station: Station) -> None:
    assert station.press(OPERATOR, "mode_cartesian").accepted
    assert station.press(OPERATOR, "press_enable").accepted
    hold(station, OPERATOR, "-x [S]", 0.3)
    time.sleep(RELEASE_S + 0.3)  # silent: released by the engine, still held on the page
    assert not np.any(fresh(station).jog)
    before = nozzle(station)
    hold(station, OPERATOR, "-x [S]", 0.8)
    assert nozzle(station)[0] - before[0] < -0.03  # moving back again
    station.jog_release(OPERATOR, "-x [S]")


def test_a_second_operator_is_told_who_holds_motion(station: Station) -> None:
    assert station.press(OPERATOR, "mode_cartesian").accepted  # holds motion
    reply = station.press(SECOND, "press_enable")
    assert not reply.accepted and f"held by operator {OPERATOR}" in reply.reason
    assert not station.jog(SECOND, "+y [A]").accepted
    assert station.press(SECOND, "pump_off").accepted  # stopping needs no hold
    assert station.release_motion(OPERATOR).accepted
    assert station.press(SECOND, "mode_cartesian").accepted
    assert station.release_motion(SECOND).accepted


def test_estop_stops_the_arm_and_reset_does_not_restart_it(station: Station) -> None:
    assert station.press(OPERATOR, "mode_cartesian").accepted
    assert station.press(OPERATOR, "press_enable").accepted
    hold(station, OPERATOR, "-y [D]", 0.4)
    assert station.press(VIEWER, "emergency_stop").accepted  # any page may stop the arm
    frame = fresh(station)
    assert frame.unit.estop_latched and "estop" in frame.unit.lamps
    settle(station, 0.3)  # the valves' own stopping
    stopped = nozzle(station)
    hold(station, OPERATOR, "-y [D]", 0.4)  # jogging on: no motion
    assert np.abs(nozzle(station)[:3] - stopped[:3]).max() < 5e-3
    assert station.press(OPERATOR, "reset").accepted
    after_reset = nozzle(station)
    hold(station, OPERATOR, "-y [D]", 0.4)  # still nothing: mode OFF, enable disarmed
    frame = fresh(station)
    assert frame.unit.mode == "off" and not frame.unit.motion_allowed
    assert np.abs(nozzle(station)[:3] - after_reset[:3]).max() < 5e-3


def test_parameters_go_through_the_checks_and_need_an_engineer(station: Station) -> None:
    reply = station.set_parameter(ENGINEER, "stand_off_m", "9 m")
    assert not reply.accepted and "stand_off_m" in reply.reason and "3" in reply.reason
    reply = station.set_parameter(OPERATOR, "stand_off_m", "1.2 m")
    assert not reply.accepted and "needs engineer" in reply.reason
    assert station.set_parameter(ENGINEER, "stand_off_m", "1.8 m").accepted
    assert station.link is not None and station.link.parameters["stand_off_m"] == pytest.approx(1.8)
    wanted = {"parameter_refused", "parameter_change"}
    deadline = time.monotonic() + 10.0  # the events come by the pipe after the replies
    while not wanted <= {line.kind for line in station.protocol_lines(100)} and time.monotonic() < deadline:
        time.sleep(0.01)
    assert wanted <= {line.kind for line in station.protocol_lines(100)}


def test_a_closed_page_releases_motion_and_its_jog(station: Station) -> None:
    page = 9
    station.connect(page)
    assert station.login(page, "operator").accepted
    assert station.press(page, "mode_cartesian").accepted
    assert station.press(page, "press_enable").accepted
    hold(station, page, "+z [R]", 0.3)
    station.disconnect(page)
    settle(station, 0.6)
    frame = fresh(station)
    assert not frame.unit.motion_allowed  # the enable went with the page
    assert station.access.holder is None
    assert any(line.kind == "input_lost" for line in station.protocol_lines(100))


def test_a_training_attempt_is_scored_and_logged(station: Station) -> None:
    assert not station.start_training(VIEWER, "forward").accepted
    assert not station.start_training(OPERATOR, "no such exercise").accepted
    assert station.start_training(OPERATOR, "forward").accepted
    run = station.training
    assert run is not None
    frame = fresh(station)
    for step in range(150):  # the nozzle on the target for 1.5 s (frames as the page sees them)
        telemetry = replace(frame.telemetry, t_s=run.start_s + 0.01 * step, x=np.r_[run.target_m, 0.0, 0.0])
        score = station.training_step(frame._replace(telemetry=telemetry))
        if score is not None:
            break
    assert score is not None and score.completed and score.points > 0
    assert station.training is None and station.attempts[-1] is score
    logged = [line for line in station.protocol_lines(100) if line.kind == "training"]
    assert logged and "forward: reached" in logged[-1].detail


def test_a_measuring_run_shows_its_points_and_wall_model_and_allows_the_automatic_mode(
    station: Station,
) -> None:
    """Start measuring at the control unit: the scan program runs in the engine, the
    points and the model's mesh reach the scene, and the automatic mode is accepted."""
    for name, value in (("scan_length_m", "0.3 m"), ("scan_width_rad", "10 deg")):
        assert station.set_parameter(ENGINEER, name, value).accepted
    for action in ("reset", "mode_cartesian"):
        station.press(OPERATOR, action)
    settle(station, 0.5)
    assert not station.press(OPERATOR, "mode_automatic").accepted  # no scan yet
    settle(station, 0.3)
    assert station.press(OPERATOR, "start_measuring").accepted
    assert station.press(OPERATOR, "press_enable").accepted
    deadline = time.monotonic() + 60.0
    while station.scans == 0 and time.monotonic() < deadline:
        time.sleep(0.1)
    assert station.scans == 1 and station.scan is not None
    points, vertices, faces = station.scan
    assert len(points) > 1000 and len(faces) > 0 and faces.max() < len(vertices)
    kinds = [line.kind for line in station.protocol_lines(200)]
    assert "scan_started" in kinds and "scan" in kinds
    station.press(OPERATOR, "release_enable")
    settle(station, 0.5)
    assert station.press(OPERATOR, "mode_automatic").accepted
    settle(station, 1.0)
    assert fresh(station).unit.mode == "automatic"
    station.press(OPERATOR, "mode_cartesian")
    settle(station, 0.5)


def test_spraying_grows_the_layer_in_the_scene(station: Station) -> None:
    """With the pump on and the nozzle moving, the engine places the concrete on the
    rock and the layer reaches the scene, coloured for the host's target."""
    for action in ("reset", "mode_cartesian"):
        station.press(OPERATOR, action)
    settle(station, 0.5)
    before = station.layers
    for action in ("press_enable", "pump_on"):
        assert station.press(OPERATOR, action).accepted
    hold(station, OPERATOR, "+x [W]", 1.5)
    station.press(OPERATOR, "pump_off")
    deadline = time.monotonic() + 10.0
    while station.layers == before and time.monotonic() < deadline:
        time.sleep(0.05)
    layer = station.layer
    assert station.layers > before and layer is not None
    assert len(layer.faces) > 10 and (layer.thickness_m > 0).all() and layer.target_m == pytest.approx(0.1)
    station.press(OPERATOR, "release_enable")
    settle(station, 0.3)


def test_a_spraying_attempt_is_judged_on_the_layer_and_logged(station: Station) -> None:
    from sprayarm.station.training import SprayRun

    for action in ("reset", "mode_cartesian"):
        station.press(OPERATOR, action)
    settle(station, 0.5)
    assert station.start_training(OPERATOR, "spray a patch").accepted
    run = station.training
    assert isinstance(run, SprayRun) and run.cells.sum() > 5
    for action in ("press_enable", "pump_on"):
        assert station.press(OPERATOR, action).accepted
    settle(station, 2.0)  # the nozzle at rest: no concrete flows (it flows while the nozzle moves)
    hold(station, OPERATOR, "+y [A]", 1.0)
    station.press(OPERATOR, "pump_off")
    settle(station, 1.0)
    coverage, _ = run.figures(station.layer_cells())
    assert 0.0 <= coverage < 0.9  # a second of spraying covers no patch to 100 mm
    frame = fresh(station)  # the time limit passes: the attempt ends with what it covered
    late = replace(frame.telemetry, t_s=run.start_s + run.exercise.time_limit_s + 1.0)
    score = station.training_step(frame._replace(telemetry=late))
    assert score is not None and not score.completed and score.reason == "time limit"
    assert score.coverage == pytest.approx(coverage)
    logged = [line for line in station.protocol_lines(100) if line.kind == "training"]
    assert logged and "spray a patch: time limit" in logged[-1].detail
    station.press(OPERATOR, "release_enable")
    settle(station, 0.3)


def test_the_protocol_database_holds_the_requests(station: Station) -> None:
    time.sleep(0.5)  # events are committed within 50 ms of their arrival
    db = sqlite3.connect(station.database)
    try:
        kinds = {row[0] for row in db.execute("SELECT kind FROM events")}
        rows = db.execute("SELECT count(*) FROM telemetry").fetchone()[0]
    finally:
        db.close()
    assert {"access_refused", "button", "mode_change", "estop", "login", "training"} <= kinds
    db = sqlite3.connect(station.database)
    try:
        (data,) = db.execute("SELECT data FROM events WHERE kind = 'training'").fetchone()
    finally:
        db.close()
    assert '"points"' in data and '"completed": true' in data
    assert rows > 50


def test_a_host_reachable_from_other_machines_needs_a_token(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="--token"):
        Station(StationConfig(host="0.0.0.0", out=tmp_path / "a"))
    Station(StationConfig(host="0.0.0.0", out=tmp_path / "b", token="a-long-key"))  # accepted


def test_an_existing_protocol_is_not_overwritten(tmp_path: Path) -> None:
    (tmp_path / "protocol.sqlite").write_bytes(b"")
    with pytest.raises(InputError, match="exists"):
        Station(StationConfig(out=tmp_path))


def test_an_input_device_drives_the_station_and_turns_the_jog_pad_off(tmp_path: Path) -> None:
    """A recorded stream as the station's device (`sprayarm demo --device`): its
    deflection moves the arm in the Cartesian mode, the page's jog is refused."""
    stream = tmp_path / "push.csv"
    rows = ["time_s,vx,vy,vz,wx,wy,wz"] + [
        f"{0.02 * k:.2f},{0.0 if k < 150 else 0.6},0,0,0,0,0"
        for k in range(400)  # 3 s at rest, then along x
    ]
    stream.write_text("\n".join(rows) + "\n", encoding="utf-8")
    config = StationConfig(out=tmp_path / "out", device="recorded", device_options=(("source", str(stream)),))
    with operated(config) as station:
        reply = station.jog(OPERATOR, "+x [W]")
        assert not reply.accepted and "recorded" in reply.reason
        for action in ("mode_cartesian", "press_enable"):
            assert station.press(OPERATOR, action).accepted
        before = nozzle(station)
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and nozzle(station)[0] - before[0] < 0.05:
            time.sleep(0.1)
        assert nozzle(station)[0] - before[0] >= 0.05  # the device's push along x


def test_a_missing_device_is_one_line_before_the_station_starts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from sprayarm.cli import main

    assert main(["demo", "--device", "no such device", "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no such device" in err and "valid:" in err
    assert not (tmp_path / "a" / "protocol.sqlite").exists()


def test_the_page_waits_with_the_compiles_the_controller_reports(tmp_path: Path) -> None:
    """A first run: the engine reports the kernels compiled so far and the one under way;
    the status the page shows while it starts says so."""
    from sprayarm.robot import load_robot

    station = Station(StationConfig(out=tmp_path / "out"))
    assert station._take(("compiling", 3, 41.6, "runtime.loop.run_loop"), load_robot())
    assert station.status == (
        "starting: compiling kernels (first run only): 3 done in 42 s, now runtime.loop.run_loop"
    )
    assert station._take(("compiling", 4, 50.0, ""), load_robot())
    assert station.status.endswith("4 done in 50 s")


def test_the_station_drives_the_arm_over_the_can_bus(tmp_path: Path) -> None:
    """`sprayarm demo --machine canopen`: the station's controller on the virtual CAN bus
    (its nodes in their own process, the bus log written), a jog moves the arm, and the
    protocol says which machine it was; stopping closes the bus."""
    from sprayarm.machine import MachineSettings

    log = tmp_path / "bus.blf"
    config = StationConfig(
        out=tmp_path / "out", period_s=0.002, machine=MachineSettings("canopen"), can_log=log
    )
    with operated(config) as station:
        for action in ("mode_cartesian", "press_enable"):
            assert station.press(OPERATOR, action).accepted
        before = nozzle(station)
        hold(station, OPERATOR, "+x [W]", 1.0)
        assert nozzle(station)[0] - before[0] > 0.05
    db = sqlite3.connect(station.database)
    try:
        machine, period = db.execute("SELECT machine, period_s FROM sessions").fetchone()
    finally:
        db.close()
    assert (machine, period) == ("canopen", 0.002)
    import can

    from sprayarm.machine.canopen.nodes import encoder_node_ids, valve_node_ids

    with can.LogReader(str(log)) as reader:
        ids = {frame.arbitration_id for frame in reader}
    n = station.robot.n_joints
    assert 0x080 in ids  # the SYNC
    assert {0x200 + node for node in valve_node_ids(n)} <= ids  # every valve's RPDO1
    assert {0x180 + node for node in encoder_node_ids(n)} <= ids  # every encoder's TPDO1


def test_a_station_on_a_bus_that_cannot_carry_its_loop_says_so(tmp_path: Path) -> None:
    from sprayarm.machine import MachineSettings

    config = StationConfig(
        out=tmp_path / "out", period_s=0.002, machine=MachineSettings("canopen", can_bitrate_bps=500_000)
    )
    station = Station(config)
    station.start()
    try:
        assert not station.wait_ready(300.0)
        assert station.error is not None and "does not fit the bus" in station.error
    finally:
        station.stop()
