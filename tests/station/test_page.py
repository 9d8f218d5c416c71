"""The page's publisher without a browser, on a stub of the Station: what it sends when,
from the frames it reads (the frame rates themselves are measured by station.targets)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from sprayarm.robot import Robot, load_robot
from sprayarm.runtime.controller import Telemetry
from sprayarm.runtime.parameters import HostParameters
from sprayarm.station.adapter import UnitView
from sprayarm.station.page import JOG_WAIT_S, PLOT_SAMPLE_HZ, PLOT_WINDOW_S, Page
from sprayarm.station.server import Frame, RemoteLink, StationConfig


class StubAccess:
    needs_key = False

    def holder_text(self) -> str:
        return "nobody"


class StubStation:
    """What the page reads of a Station; `frame` is set by the test."""

    def __init__(self, robot: Robot) -> None:
        self.robot, self.frame = robot, None
        self.link = RemoteLink(self, robot, HostParameters())  # type: ignore[arg-type]
        self.access, self.jog_speed = StubAccess(), 0.5
        self.training, self.attempts, self.layer, self.scan = None, [], None, None
        self.layers = self.scans = self.protocol_count = 0
        self.status, self.started_at, self.database = "running", 0.0, None
        self.config = StationConfig()

    def connect(self, client_id: int) -> None: ...
    def disconnect(self, client_id: int) -> None: ...
    def training_step(self, frame: Frame) -> None: ...
    def protocol_lines(self, count: int) -> list[Any]:
        return []


def frame_of(robot: Robot, k: int, q: np.ndarray, t_s: float | None = None) -> Frame:
    n = robot.n_joints
    zeros = np.zeros(n)
    telemetry = Telemetry(
        t_s=k * 1e-3 if t_s is None else t_s, mode="cartesian", q=q, q_set=q, valve_command=zeros,
        flows_m3s=zeros, pump_demand_m3s=0.0, tracking_error_m=0.0, angle_error_rad=0.0, limited_by=-1,
        fault=None, x=np.r_[robot.forward(q)[:3, 3], 0.0, 0.0], x_ref=np.zeros(5),
    )  # fmt: skip
    unit = UnitView(
        "cartesian", "active", frozenset({"mode_cartesian", "enable"}), True, False, False, False, None
    )
    return Frame(k, telemetry, unit, 0.0, np.zeros(6))


@pytest.fixture(scope="module")
def robot() -> Robot:
    return load_robot()


@pytest.fixture()
def page(robot: Robot) -> Iterator[tuple[Page, StubStation]]:
    import viser

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    station = StubStation(robot)
    page = Page(station, server)  # type: ignore[arg-type]
    yield page, station
    server.stop()


def test_an_arm_at_rest_is_not_drawn_again_and_its_first_motion_is_drawn_at_once(
    page: tuple[Page, StubStation], robot: Robot
) -> None:
    page_, station = page
    q = 0.5 * (robot.lower + robot.upper)
    station.frame = frame_of(robot, 10, q)
    page_._publish_once(0.0)
    assert page_.frames_sent == 1 and page_.last_frame_k == 10
    station.frame = frame_of(robot, 20, q.copy())  # the same pose, a later tick
    page_._publish_once(0.04)
    assert page_.frames_sent == 1 and page_._resting  # nothing to draw; it watches for motion
    assert not page_._draw_first()  # still at rest
    moved = q.copy()
    moved[0] += 1e-4
    station.frame = frame_of(robot, 25, moved)
    assert page_._draw_first()  # between two periods, as soon as it moves
    assert page_.frames_sent == 2 and page_.last_frame_k == 25 and not page_._resting
    assert not page_._draw_first()  # once: the rest waits for the period


def test_the_plots_keep_their_window_at_their_own_rate(page: tuple[Page, StubStation], robot: Robot) -> None:
    page_, _ = page
    q = 0.5 * (robot.lower + robot.upper)
    for k in range(0, 3000):  # 3 s of the controller's clock, a frame every tick
        page_._remember(frame_of(robot, k, q, t_s=k * 1e-3))
    assert page_._rows == pytest.approx(3.0 * PLOT_SAMPLE_HZ, abs=1)
    assert page_._ring is not None and page_._ring.shape[0] == int(PLOT_WINDOW_S * PLOT_SAMPLE_HZ)
    times = page_._ring[: page_._rows, 0]
    assert np.all(np.diff(times) >= 1.0 / PLOT_SAMPLE_HZ - 1e-9)


def _drawn_moving(page_: Page, station: StubStation, robot: Robot) -> np.ndarray:
    """Two periods drawn, the arm moving between them (tick 10, then 20); its pose at 20."""
    q = 0.5 * (robot.lower + robot.upper)
    station.frame = frame_of(robot, 10, q)
    page_._publish_once(0.0)
    moving = q.copy()
    moving[0] += 1e-3
    station.frame = frame_of(robot, 20, moving)
    page_._publish_once(0.025)
    return moving


def test_the_first_tick_with_a_changed_jog_is_drawn_at_once_and_once(
    page: tuple[Page, StubStation], robot: Robot
) -> None:
    page_, station = page
    moving = _drawn_moving(page_, station, robot)
    assert page_.frames_sent == 2 and not page_._resting  # moving: drawn at the periods only
    moving = moving.copy()
    moving[0] += 1e-3
    station.frame = frame_of(robot, 22, moving)
    assert not page_._draw_first()  # no change of the keys: it waits for the period
    page_.jog_changed()  # the page's channel took a key
    assert not page_._draw_first()  # the controller has not taken it yet
    jogged = frame_of(robot, 23, moving)
    station.frame = jogged._replace(jog=np.r_[0.5, np.zeros(5)])
    assert page_._draw_first()  # the first tick with the key's sample, at once
    assert page_.frames_sent == 3 and page_.last_frame_k == 23
    assert 'data-jog="1"' in page_._pose.content
    station.frame = station.frame._replace(k=24)
    assert not page_._draw_first()  # once: the next waits for the period


def test_a_change_of_the_keys_no_tick_shows_is_given_up(page: tuple[Page, StubStation], robot: Robot) -> None:
    page_, station = page
    moved = _drawn_moving(page_, station, robot)
    page_.jog_changed()
    page_._jog_changed_at -= 2 * JOG_WAIT_S  # a key let go within one tick: no tick shows it
    station.frame = frame_of(robot, 21, moved)
    assert not page_._draw_first()
    assert not page_._jog_changed.is_set()  # the publisher sleeps until the next change
