"""Replay of a recorded protocol: the recording read back, the replay's clock, the scene
drawn at the replay's time (on a viser server, without a browser)."""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from sprayarm.errors import InputError
from sprayarm.robot import load_robot
from sprayarm.runtime.protocol import ProtocolWriter, SessionInfo, TelemetryRow
from sprayarm.station.replay import ReplayClock, ReplayPage, load_recording
from sprayarm.station.scene import ArmModel

ROWS = 100  # at 10 ms: 0.99 s


@pytest.fixture(scope="module")
def database(tmp_path_factory: pytest.TempPathFactory) -> Path:
    robot = load_robot()
    path = tmp_path_factory.mktemp("replay") / "protocol.sqlite"
    units = tuple("m" if p else "rad" for p in robot.prismatic)
    info = SessionInfo(
        machine="sim", robot=robot.name, period_s=1e-3, joint_names=robot.joint_names, joint_units=units
    )
    start, end = (
        robot.lower + 0.3 * (robot.upper - robot.lower),
        robot.lower + 0.6 * (robot.upper - robot.lower),
    )
    n = robot.n_joints
    with ProtocolWriter(path, session=info) as writer:
        writer.event(0.2, "pump_on", who="control unit", detail="by the operator")
        writer.event(0.5, "pump_off", who="control unit", detail="by the operator")
        for i in range(ROWS):
            q = start + (end - start) * i / (ROWS - 1)
            zeros = np.zeros(n)
            writer.telemetry(TelemetryRow(i * 0.01, "cartesian", q, q, zeros, zeros, 0.0, 0.0, 0.0, -1))
        writer.close(t_s=1.0)
    return path


def test_the_recording_reads_back(database: Path) -> None:
    recording = load_recording(database)
    assert recording.t_s.shape == (ROWS,) and recording.q.shape == (ROWS, load_robot().n_joints)
    np.testing.assert_allclose(np.diff(recording.t_s), 0.01, atol=1e-12)
    assert recording.pump_on == ((0.2, 0.5),)
    assert recording.pump_at(0.3) and not recording.pump_at(0.6) and not recording.pump_at(0.1)
    assert recording.index(0.355) == 35 and recording.index(-1.0) == 0 and recording.index(9.0) == ROWS - 1


def test_no_file_and_no_telemetry_are_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="not a file"):
        load_recording(tmp_path / "missing.sqlite")
    robot = load_robot()
    empty = tmp_path / "empty.sqlite"
    info = SessionInfo(
        machine="sim", robot="sc30", period_s=1e-3, joint_names=robot.joint_names,
        joint_units=tuple("m" if p else "rad" for p in robot.prismatic),
    )  # fmt: skip
    ProtocolWriter(empty, session=info).close(t_s=0.0)
    with pytest.raises(InputError, match="no session with telemetry"):
        load_recording(empty)


def test_the_clock_plays_pauses_seeks_and_stops_at_the_end() -> None:
    clock = ReplayClock(0.0, 2.0)
    clock.advance(1.0)
    assert clock.t_s == 0.0  # paused at the start
    clock.play()
    clock.speed = 2.0
    clock.advance(0.5)
    assert clock.t_s == pytest.approx(1.0)
    clock.pause()
    clock.advance(0.5)
    assert clock.t_s == pytest.approx(1.0)
    clock.seek(-3.0)
    assert clock.t_s == 0.0
    clock.play()
    clock.advance(5.0)
    assert clock.t_s == 2.0 and not clock.playing  # paused at the end
    clock.play()
    assert clock.t_s == 0.0  # from the start again


@pytest.fixture(scope="module")
def server() -> Iterator[object]:
    import viser

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    served = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
    yield served
    served.stop()


def test_the_page_draws_the_recorded_arm_at_the_replay_time(database: Path, server: object) -> None:
    recording = load_recording(database)
    page = ReplayPage(recording, server)  # type: ignore[arg-type]
    page.clock.seek(0.305)
    page.show()
    assert page.shown_index == 30
    arm = ArmModel(load_robot())
    tip = arm.link_poses(recording.q[30])[arm.tip_link]
    drawn = page.view._link_frames[arm.tip_link]
    np.testing.assert_allclose(drawn.position, tip[:3, 3], atol=1e-9)
    assert 'lamp-pump" data-on="1"' in page._lamps.content  # the pump ran at 0.305 s
    page.start()
    page.clock.seek(0.0)
    page.clock.play()
    time.sleep(0.5)
    page.stop()
    assert 0.2 < page.clock.t_s < 1.0 and page.shown_index > 0
