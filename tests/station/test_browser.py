"""The station's page in a real browser: Debian's chromium, headless, driven by
playwright (no browser download). Skipped only where /usr/bin/chromium is missing.

Clicks are dispatched to the buttons (`dispatch_event`): a software-rendered WebGL page
on a loaded machine draws a frame now and then, and playwright's wait for a button to
stand still between two frames can outlast any timeout. The keyboard goes through the
page's own key handlers. SPRAYARM_ARTIFACTS names a folder that gets the screenshot too.
"""

from __future__ import annotations

import os
import shutil
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

CHROMIUM = Path("/usr/bin/chromium")
pytestmark = pytest.mark.skipif(
    not CHROMIUM.exists(), reason="Debian's chromium is not at /usr/bin/chromium (apt-get install chromium)"
)
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
WAIT_MS = 60_000
#: marks the host panel's value field (the text field after the parameter's name)
MARK_VALUE_FIELD = """() => {
  const inputs = [...document.querySelectorAll('input')].filter((i) => i.type === 'text');
  const name = inputs.findIndex((i) => i.value === 'stand_off_m');
  if (name < 0 || name + 1 >= inputs.length) return false;
  inputs[name + 1].setAttribute('data-test', 'parameter-value');
  return true;
}"""


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


class Served:
    def __init__(self, station: Any, page: Any, server: Any) -> None:
        self.station, self.page, self.server = station, page, server
        self.url = f"http://127.0.0.1:{server.get_port()}/"


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    from sprayarm.station.app import serve
    from sprayarm.station.server import StationConfig

    out = tmp_path_factory.mktemp("station")
    station, page, server = serve(StationConfig(port=free_port(), out=out))
    assert station.wait_ready(300.0), station.error
    yield Served(station, page, server)
    page.stop()  # type: ignore[attr-defined]
    station.stop()
    server.stop()  # type: ignore[attr-defined]


@pytest.fixture(scope="module")
def browser(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    profile = tmp_path_factory.mktemp("chromium-profile")
    with sync_playwright() as playwright:
        context = playwright.chromium.launch_persistent_context(
            str(profile), executable_path=str(CHROMIUM), headless=True, args=ARGS,
            viewport={"width": 900, "height": 620},
        )  # fmt: skip
        context.set_default_timeout(WAIT_MS)
        yield context
        context.close()


def open_page(browser: Any, served: Served) -> Any:
    page = browser.new_page()
    page.goto(served.url)
    page.wait_for_selector("canvas", state="attached")
    page.wait_for_function("document.body.innerText.includes('tick')", polling=200)
    return page


def click(page: Any, name: str) -> None:
    page.get_by_role("button", name=name, exact=True).dispatch_event("click")


def lamp(page: Any, name: str, on: bool) -> None:
    """Wait until the page shows the lamp lit (or dark)."""
    page.wait_for_function(
        f"(document.querySelector('#lamp-{name}') || {{dataset: {{}}}}).dataset.on === '{int(on)}'",
        polling=200,
    )


def reply_text(page: Any, contains: str) -> None:
    page.wait_for_function(f"document.body.innerText.includes({contains!r})", polling=200)


def nozzle(served: Served) -> np.ndarray:
    first = served.station.frame
    while (frame := served.station.frame).k < first.k + 2:
        time.sleep(0.001)
    return np.asarray(frame.telemetry.x).copy()


def hold_key(page: Any, key: str, seconds: float) -> None:
    page.keyboard.down(key)
    time.sleep(seconds)
    page.keyboard.up(key)


def hold_key_until_moved(page: Any, key: str, served: Served, distance_m: float, timeout_s: float) -> float:
    """Hold a key until the nozzle has moved distance_m [m] (a page that draws a frame a
    second takes its keys late) or timeout_s passed; the distance moved [m]."""
    before = nozzle(served)
    page.keyboard.down(key)
    end = time.monotonic() + timeout_s
    try:
        while time.monotonic() < end:
            moved = float(np.linalg.norm(nozzle(served)[:3] - before[:3]))
            if moved >= distance_m:
                return moved
            time.sleep(0.05)
        return float(np.linalg.norm(nozzle(served)[:3] - before[:3]))
    finally:
        page.keyboard.up(key)


@pytest.fixture(scope="module")
def operator(browser: Any, served: Served) -> Any:
    page = open_page(browser, served)
    click(page, "Role operator")
    reply_text(page, "role: operator")
    return page


def test_the_page_loads_and_draws_the_scene(operator: Any, served: Served, tmp_path: Path) -> None:
    import imageio.v3 as iio

    assert operator.locator("canvas").count() >= 1
    assert operator.evaluate("window.__sprayarmKeys") == 1  # the keyboard script runs
    time.sleep(2.0)
    shot = tmp_path / "station.png"
    operator.locator("canvas").first.screenshot(path=str(shot), timeout=WAIT_MS)
    pixels = iio.imread(shot)
    assert pixels.ndim == 3 and pixels.shape[0] > 200
    assert float(pixels[..., :3].std()) > 10.0  # the tunnel and the arm, not a blank canvas
    assert served.page.frames_sent > 0
    if os.environ.get("SPRAYARM_ARTIFACTS"):
        folder = Path(os.environ["SPRAYARM_ARTIFACTS"])
        folder.mkdir(parents=True, exist_ok=True)
        shutil.copy(shot, folder / "station.png")


def test_a_mode_button_lights_its_lamp(operator: Any, served: Served) -> None:
    click(operator, "Cartesian")
    lamp(operator, "mode_cartesian", True)
    lamp(operator, "mode_manual", False)
    assert served.station.frame.unit.mode == "cartesian"


def test_a_key_jogs_the_arm(operator: Any, served: Served) -> None:
    click(operator, "Cartesian")
    click(operator, "Enable")
    lamp(operator, "enable", True)
    before = nozzle(served)
    assert hold_key_until_moved(operator, "w", served, 0.1, timeout_s=20.0) >= 0.1
    moved = nozzle(served) - before
    assert moved[0] > 0.09, moved  # W: forward along the tunnel
    time.sleep(1.0)  # the key's release reaches the server, the mode's ramp stops the arm
    still = nozzle(served)
    time.sleep(0.5)
    assert np.abs(nozzle(served)[:3] - still[:3]).max() < 5e-3


def test_the_jog_keys_leave_the_view_alone(operator: Any, served: Served) -> None:
    """viser's keyboard camera moves the view with W/A/S/D; the jog keys are the page's
    alone (station.jog.keyboard_script), so the view stays where the operator put it."""
    clients = list(served.server.get_clients().values())  # type: ignore[attr-defined]
    assert clients
    before = [np.asarray(client.camera.position, dtype=float).copy() for client in clients]
    for key in ("w", "d"):  # forward and sideways, were the camera to take them
        hold_key(operator, key, 1.0)
    time.sleep(1.0)  # a camera moved would have told the server by now
    after = [np.asarray(client.camera.position, dtype=float) for client in clients]
    for was, now in zip(before, after, strict=True):
        assert np.abs(now - was).max() < 1e-6, (was, now)


def channel_open(page: Any) -> None:
    """Wait until the page's jog channel (station.jog_channel) is open."""
    page.wait_for_function("window.__sprayarmJog && window.__sprayarmJog.readyState === 1", polling=100)


def test_a_key_moves_the_arm_through_the_page_s_jog_channel(operator: Any, served: Served) -> None:
    channel_open(operator)
    channel = served.page.channel
    messages, hold_messages = channel.messages, served.station.jog_hold_messages
    click(operator, "Cartesian")
    click(operator, "Enable")
    lamp(operator, "enable", True)
    before = nozzle(served)
    assert hold_key_until_moved(operator, "r", served, 0.05, timeout_s=20.0) >= 0.05
    assert nozzle(served)[2] - before[2] > 0.04  # R: up
    assert channel.messages > messages  # through the channel
    assert served.station.jog_hold_messages == hold_messages  # not through the buttons
    time.sleep(0.5)


def test_without_its_channel_a_key_presses_its_button(operator: Any, served: Served) -> None:
    channel_open(operator)
    operator.evaluate("window.__sprayarmJog.close()")
    operator.wait_for_function("window.__sprayarmJog === null", polling=50)
    messages, hold_messages = served.page.channel.messages, served.station.jog_hold_messages
    click(operator, "Cartesian")
    click(operator, "Enable")
    lamp(operator, "enable", True)
    before = nozzle(served)
    assert hold_key_until_moved(operator, "f", served, 0.05, timeout_s=20.0) >= 0.05
    assert nozzle(served)[2] - before[2] < -0.04  # F: down
    assert served.station.jog_hold_messages > hold_messages  # the button's hold messages
    assert served.page.channel.messages == messages
    time.sleep(0.5)


def test_estop_stops_the_arm_and_reset_does_not_restart_it(operator: Any, served: Served) -> None:
    click(operator, "Cartesian")
    click(operator, "Enable")
    lamp(operator, "enable", True)
    click(operator, "E-STOP")
    lamp(operator, "estop", True)
    time.sleep(0.5)
    stopped = nozzle(served)
    hold_key(operator, "a", 1.0)
    assert np.abs(nozzle(served)[:3] - stopped[:3]).max() < 5e-3
    click(operator, "Reset")
    lamp(operator, "estop", False)
    lamp(operator, "mode_off", True)
    hold_key(operator, "a", 1.0)
    assert np.abs(nozzle(served)[:3] - stopped[:3]).max() < 5e-3
    assert not served.station.frame.unit.motion_allowed


def test_a_viewer_cannot_move_the_arm(browser: Any, served: Served) -> None:
    viewer = open_page(browser, served)
    try:
        click(viewer, "Cartesian")
        reply_text(viewer, "role viewer may not")
        before = nozzle(served)
        hold_key(viewer, "s", 1.0)
        assert np.abs(nozzle(served)[:3] - before[:3]).max() < 5e-3
        refused = [line for line in served.station.protocol_lines(100) if line.kind == "access_refused"]
        assert any(line.who.startswith("viewer") for line in refused)
    finally:
        viewer.close()


def test_a_viewers_key_is_refused_on_the_jog_channel(browser: Any, served: Served) -> None:
    viewer = open_page(browser, served)
    try:
        channel_open(viewer)
        messages = served.page.channel.messages
        logged = sum(line.kind == "access_refused" for line in served.station.protocol_lines(500))
        before = nozzle(served)
        hold_key(viewer, "d", 1.0)
        assert np.abs(nozzle(served)[:3] - before[:3]).max() < 5e-3
        assert served.page.channel.messages > messages  # the key went through the channel
        assert "jog: role viewer may not" in viewer.evaluate("window.__sprayarmJogRefused")
        reply_text(viewer, "jog: refused")
        time.sleep(0.2)
        refused = [line for line in served.station.protocol_lines(500) if line.kind == "access_refused"]
        assert len(refused) == logged + 1  # one press, one refusal in the protocol
        assert refused[-1].who.startswith("viewer") and "jog" in refused[-1].detail
    finally:
        viewer.close()


def test_a_parameter_out_of_range_is_refused(browser: Any, served: Served) -> None:
    engineer = open_page(browser, served)
    try:
        click(engineer, "Role engineer")
        reply_text(engineer, "role: engineer")
        engineer.wait_for_function(MARK_VALUE_FIELD, polling=200)  # the panel's fields are drawn
        field = engineer.locator('[data-test="parameter-value"]')
        field.fill("9 m", force=True)
        deadline = time.monotonic() + 20.0
        while served.page._parameter_value.value != "9 m" and time.monotonic() < deadline:
            time.sleep(0.1)  # the field's value reaches the server
        click(engineer, "Apply parameter")
        reply_text(engineer, "refused")
        assert served.station.link.parameters["stand_off_m"] != pytest.approx(9.0)
        assert any(line.kind == "parameter_refused" for line in served.station.protocol_lines(100))
    finally:
        engineer.close()
