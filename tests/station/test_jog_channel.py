"""The page's own jog channel without a browser: a WebSocket client in place of the
page, through the access rules to the live controller (station.jog_channel)."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from conftest import fresh_frame as fresh
from sprayarm.station import Station, StationConfig
from sprayarm.station.adapter import Reply
from sprayarm.station.jog import HOLD_HZ, RELEASE_S
from sprayarm.station.jog_channel import JogChannel, _held_labels

VIEWER, OPERATOR, SECOND = 1, 2, 3


@pytest.fixture(scope="module")
def station(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Station]:
    station = Station(StationConfig(out=tmp_path_factory.mktemp("station")))
    station.start()
    assert station.wait_ready(300.0), station.error
    for client in (VIEWER, OPERATOR, SECOND):
        station.connect(client)
    assert station.login(OPERATOR, "operator").accepted
    assert station.login(SECOND, "operator").accepted
    yield station
    station.stop()


@pytest.fixture(scope="module")
def refusals() -> list[tuple[int, Reply]]:
    return []


@pytest.fixture(scope="module")
def channel(station: Station, refusals: list[tuple[int, Reply]]) -> Iterator[JogChannel]:
    channel = JogChannel(station, on_refused=lambda client, reply: refusals.append((client, reply)))
    channel.start()
    yield channel
    channel.stop()


@pytest.fixture(autouse=True)
def released(station: Station) -> Iterator[None]:
    yield
    for client in (OPERATOR, SECOND):
        station.release_motion(client)


def open_channel(channel: JogChannel, client: int) -> Any:
    socket = connect(f"ws://127.0.0.1:{channel.port}/")
    socket.send(json.dumps({"hello": channel.admit(client)}))
    assert json.loads(socket.recv(timeout=5.0)) == {"client": client}
    return socket


def hold(socket: Any, labels: list[str], seconds: float) -> list[dict[str, Any]]:
    """The page holding `labels`: the set every 1/HOLD_HZ for `seconds`; the replies."""
    replies = []
    end = time.monotonic() + seconds
    sequence = 0
    while time.monotonic() < end:
        sequence += 1
        socket.send(json.dumps({"held": labels, "n": sequence}))
        replies.append(json.loads(socket.recv(timeout=5.0)))
        time.sleep(1.0 / HOLD_HZ)
    return replies


def enable(station: Station, client: int) -> None:
    assert station.press(client, "mode_cartesian").accepted
    assert station.press(client, "press_enable").accepted


def test_held_keys_move_the_arm_and_letting_go_stops_it_at_once(
    station: Station, channel: JogChannel
) -> None:
    enable(station, OPERATOR)
    socket = open_channel(channel, OPERATOR)
    before = fresh(station).telemetry.x.copy()
    replies = hold(socket, ["+x [W]"], 1.0)
    assert all("ok" in reply for reply in replies), replies[:3]
    assert fresh(station).telemetry.x[0] - before[0] > 0.05  # forward along the tunnel
    assert np.any(fresh(station).jog)
    socket.send(json.dumps({"held": [], "n": 99}))
    assert json.loads(socket.recv(timeout=5.0)) == {"ok": 99}
    assert not np.any(fresh(station).jog)  # released at once, not after RELEASE_S
    socket.close()


def test_two_keys_add_up_and_one_let_go_leaves_the_other(station: Station, channel: JogChannel) -> None:
    enable(station, OPERATOR)
    socket = open_channel(channel, OPERATOR)
    hold(socket, ["+x [W]", "+z [R]"], 0.1)
    both = fresh(station).jog
    assert both[0] > 0 and both[2] > 0
    hold(socket, ["+z [R]"], 0.1)
    one = fresh(station).jog
    assert one[0] == 0 and one[2] > 0
    socket.close()


def test_a_closed_channel_releases_its_keys_at_once(station: Station, channel: JogChannel) -> None:
    enable(station, OPERATOR)
    socket = open_channel(channel, OPERATOR)
    hold(socket, ["-z [F]"], 0.2)
    socket.close()  # a closed tab, a lost connection
    end = time.monotonic() + RELEASE_S / 2
    while np.any(fresh(station).jog) and time.monotonic() < end:
        time.sleep(0.002)
    assert not np.any(fresh(station).jog)  # before the silent page's RELEASE_S


def test_a_silent_channel_loses_its_jog(station: Station, channel: JogChannel) -> None:
    enable(station, OPERATOR)
    socket = open_channel(channel, OPERATOR)
    hold(socket, ["-x [S]"], 0.2)
    time.sleep(RELEASE_S + 0.05)  # a page that stalls, its socket still open
    assert not np.any(fresh(station).jog)
    socket.close()


def test_a_viewers_keys_are_refused_and_logged_once(
    station: Station, channel: JogChannel, refusals: list[tuple[int, Reply]]
) -> None:
    before = sum(line.kind == "access_refused" for line in station.protocol_lines(500))
    told = len(refusals)
    socket = open_channel(channel, VIEWER)
    replies = hold(socket, ["+x [W]"], 0.5)
    assert replies and all("role viewer" in reply.get("reason", "") for reply in replies)
    assert not np.any(fresh(station).jog)
    time.sleep(0.1)  # the protocol line comes back from the engine
    after = sum(line.kind == "access_refused" for line in station.protocol_lines(500))
    assert after == before + 1  # once for the press, not once a message
    assert [client for client, _ in refusals[told:]] == [VIEWER]
    socket.close()


def test_a_second_operator_is_told_who_holds_motion(station: Station, channel: JogChannel) -> None:
    enable(station, OPERATOR)
    socket = open_channel(channel, SECOND)
    replies = hold(socket, ["+y [A]"], 0.1)
    assert f"held by operator {OPERATOR}" in replies[0]["reason"]
    assert not np.any(fresh(station).jog)
    socket.close()


def test_a_page_without_its_nonce_is_turned_away(station: Station, channel: JogChannel) -> None:
    socket = connect(f"ws://127.0.0.1:{channel.port}/")
    socket.send(json.dumps({"hello": "guessed"}))
    with pytest.raises(ConnectionClosed) as closed:
        socket.recv(timeout=5.0)
    assert closed.value.rcvd is not None and closed.value.rcvd.code == 1008
    forgotten = channel.admit(OPERATOR)
    channel.forget(OPERATOR)  # the page closed: its nonce is void
    socket = connect(f"ws://127.0.0.1:{channel.port}/")
    socket.send(json.dumps({"hello": forgotten}))
    with pytest.raises(ConnectionClosed):
        socket.recv(timeout=5.0)


def test_unknown_buttons_are_refused_without_a_jog(station: Station) -> None:
    reply = station.jog_hold(OPERATOR, frozenset({"+w [Q]"}))
    assert not reply.accepted and "+w [Q]" in reply.reason


@pytest.mark.parametrize(
    "raw", ["", "[]", "{}", '{"held": "+x [W]"}', '{"held": [1]}', '{"held": [], "n": true}', "{bad"]
)
def test_a_malformed_message_is_not_read(raw: str) -> None:
    assert _held_labels(raw) is None


def test_a_message_reads_back() -> None:
    assert _held_labels('{"held": ["+x [W]", "-z [F]"], "n": 3}') == (frozenset({"+x [W]", "-z [F]"}), 3.0)


class Recording:
    """A JogTarget that takes every set (for the channel's own logic)."""

    def __init__(self) -> None:
        self.sets: list[frozenset[str]] = []

    def jog_hold(self, client_id: int, labels: frozenset[str]) -> Reply:
        self.sets.append(labels)
        return Reply(True, "jog")

    def jog_channel_closed(self, client_id: int) -> None: ...


def test_each_accepted_change_is_told_once_not_each_repeat() -> None:
    target, changes = Recording(), []
    channel = JogChannel(target, on_changed=lambda client, labels: changes.append((client, labels)))
    channel.start()
    try:
        socket = open_channel(channel, OPERATOR)
        for sequence, labels in enumerate([["+x [W]"], ["+x [W]"], ["+x [W]", "+z [R]"], [], []]):
            socket.send(json.dumps({"held": labels, "n": sequence}))
            assert json.loads(socket.recv(timeout=5.0)) == {"ok": sequence}
        socket.close()
    finally:
        channel.stop()
    assert len(target.sets) == 5  # the target takes every message
    assert changes == [
        (OPERATOR, frozenset({"+x [W]"})),
        (OPERATOR, frozenset({"+x [W]", "+z [R]"})),
        (OPERATOR, frozenset()),
    ]
