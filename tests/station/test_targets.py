"""The targets' anchors without a browser (station.targets): what the keypress anchor's
server does with the page's jog channel messages; the times are measured by the module
itself, never asserted."""

from __future__ import annotations

import json
from collections.abc import Iterator

import pytest
from websockets.sync.client import connect

from sprayarm.station.targets import ANCHOR_STEP_M, AnchorScene, _median, anchor_step


@pytest.fixture()
def scene() -> Iterator[AnchorScene]:
    import viser

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    scene = AnchorScene(server)
    yield scene
    scene.stop()
    server.stop()


def test_w_steps_forward_s_back_and_the_other_keys_not() -> None:
    assert anchor_step(frozenset({"+x [W]"})) == 1.0
    assert anchor_step(frozenset({"-x [S]"})) == -1.0
    assert anchor_step(frozenset({"+x [W]", "-x [S]"})) == 0.0
    assert anchor_step(frozenset({"+z [R]", "-y [D]"})) == 0.0
    assert anchor_step(frozenset()) == 0.0


def test_a_held_key_moves_the_box_at_once_and_the_pose_element_says_so(scene: AnchorScene) -> None:
    scene.sway()
    start = tuple(scene.box.position)
    assert 'data-jog="0"' in scene.pose.content and 'data-x="0.00000"' in scene.pose.content
    assert scene.jog_hold(1, frozenset({"+x [W]"})).accepted
    assert scene.box.position[0] == pytest.approx(start[0] + ANCHOR_STEP_M, abs=1e-12)
    assert 'data-jog="1"' in scene.pose.content and f'data-x="{ANCHOR_STEP_M:.5f}"' in scene.pose.content
    assert scene.jog_hold(1, frozenset()).accepted  # let go: where it is, no jog
    assert 'data-jog="0"' in scene.pose.content
    assert scene.box.position[0] == pytest.approx(start[0] + ANCHOR_STEP_M, abs=1e-12)


def test_the_sway_leaves_the_pose_elements_position_alone(scene: AnchorScene) -> None:
    for _ in range(20):
        scene.sway()
    assert 'data-x="0.00000"' in scene.pose.content and 'data-k="20"' in scene.pose.content


def test_the_pages_channel_moves_the_box(scene: AnchorScene) -> None:
    scene.serve_keys()
    assert scene.channel is not None
    socket = connect(f"ws://127.0.0.1:{scene.channel.port}/")
    socket.send(json.dumps({"hello": scene.channel.admit(7)}))
    assert json.loads(socket.recv(timeout=5.0)) == {"client": 7}
    socket.send(json.dumps({"held": ["-x [S]"], "n": 1}))
    assert json.loads(socket.recv(timeout=5.0)) == {"ok": 1}
    socket.close()
    assert scene.messages == 1 and f'data-x="{-ANCHOR_STEP_M:.5f}"' in scene.pose.content


def test_the_median_leaves_out_the_trials_that_timed_out() -> None:
    assert _median([-1.0, 3.0, 1.0, 2.0]) == 2.0
    assert _median([4.0, -1.0, 1.0, 2.0, 3.0]) == 2.5
    assert _median([-1.0, -1.0]) is None
