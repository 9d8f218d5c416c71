"""Measure the station's targets on this machine: the page served after the start of a new
process, scene and telemetry updates reaching the page, keypress to the arm moving in the
page, the station process's memory, and the controller's tick lateness while a browser
is connected (from the protocol's session figures).

    python -m sprayarm.station.targets [--seconds 20] [--out DIR] [--graphics software|swiftshader]

The station runs in a process of its own (`python -m sprayarm.station`), the page in
Debian's headless chromium driven by playwright (a test dependency). Every figure is
measured in this run and printed as a table (and written to DIR/targets.json). Rates and
latency are seen by the page: on a machine without a GPU the page draws with software
WebGL, which is slower than any operator's browser.

The page's rate is counted two ways, SETTLE_S after the enable (the page's start is not
counted), for `seconds` each with the arm at rest (the enable held) and for `seconds`
while keys jog it to and fro: the distinct tick numbers its pose
element (#sprayarm-pose) shows, and the frames the page draws (an animation frame with
WebGL draw calls, counted by a script installed before the page loads) that show a new
tick number; the second is the rate the operator sees. Beside them, measured in the same
run: the websocket frames and bytes the page receives per second; the anchor, the frames
the same browser draws of an empty viser scene that moves a box at 60 Hz (the software
renderer with nothing to draw); and the controller's own response, the time from a jog
sample to the nozzle 0.5 mm away in a LiveController stepped without pacing, which is
part of every keypress-to-screen figure and none of the station's doing.

The keypress anchor (AnchorScene) is the shortest path a page on this machine takes from
a key to a drawn frame: the same empty scene with the station's keyboard script and a
jog channel of the station's kind (station.jog_channel: the path the station's keys
take, so that the two differ only by what is behind the channel), whose server moves the
box at once on each message. Its keypresses are timed as the station's, with the box
still moving at 60 Hz (a page that draws all the time, as the station's does) and with
it at rest (viser then draws only on demand): to the handler, to the page applying the
box's move (its "acted" and "moved" are one update) and to the next animation frame.

A keypress (LATENCY_TRIALS of them, W and S in turn, each from rest) is timed from the
keydown's event time, when the browser took the key, in the page's clock (_LATENCY): to
its handler in the page (the browser's input delay: the page's main thread may be busy
with a frame), to the first scene update from a tick that had the key's jog sample (the
station's path: page, channel, controller process, publisher, the page applying it;
the arm has not moved visibly yet), to the first update that shows the nozzle 0.5 mm
away (the target's figure: that path and the controller's own response), and to the
animation frame after that update (the frame that drew it done).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import socket
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path
from typing import Any

from sprayarm.station.adapter import Reply

CHROMIUM = "/usr/bin/chromium"
BROWSER_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
#: The browser's graphics paths (--graphics): "software", Chromium without its GPU
#: process's GL (WebGL in SwiftShader, composited in software: every frame is read back
#: on the page's main thread, which meanwhile takes no key and applies no message), the
#: figures of before; "swiftshader", the GPU path an operator's browser takes, WebGL and
#: compositing both in the GPU process, on SwiftShader for want of a GPU (chrome://gpu:
#: "Compositing: Hardware accelerated").
GRAPHICS = {
    "software": ["--disable-gpu"],
    "swiftshader": ["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist"],
}
#: init script: count WebGL draw calls and the animation frames that draw, and of those
#: the frames whose pose element shows a new tick number
_DRAWN = """(() => {
  window.__draws = 0; window.__frames = 0; window.__poseFrames = 0;
  for (const C of [window.WebGLRenderingContext, window.WebGL2RenderingContext]) {
    if (!C) continue;
    for (const f of ['drawElements', 'drawArrays', 'drawElementsInstanced', 'drawArraysInstanced',
                     'drawRangeElements']) {
      const original = C.prototype[f]; if (!original) continue;
      C.prototype[f] = function (...a) { window.__draws++; return original.apply(this, a); };
    }
  }
  let draws = 0, k = null;
  const loop = () => {
    if (window.__draws !== draws) {
      draws = window.__draws; window.__frames++;
      const e = document.querySelector('#sprayarm-pose'); const now = e ? e.dataset.k : null;
      if (now !== k) { k = now; window.__poseFrames++; }
    }
    requestAnimationFrame(loop);
  };
  requestAnimationFrame(loop);
})();"""
#: page script: for ms, the distinct tick numbers the pose element shows, the frames drawn
#: and those with a new pose; with jog, keys W and S held in turn (1.5 s, 0.3 s apart)
_COUNT = """([ms, jog]) => new Promise((resolve) => {
  const seen = new Set();
  const obs = new MutationObserver(() => {
    const e = document.querySelector('#sprayarm-pose'); if (e) seen.add(e.dataset.k);
  });
  obs.observe(document.body, {subtree: true, childList: true, attributes: true});
  const frames = window.__frames, poses = window.__poseFrames, end = performance.now() + ms;
  const key = (type, k) => window.dispatchEvent(new KeyboardEvent(type, {key: k}));
  let i = 0;
  const step = () => {
    if (performance.now() > end - 1800) return;
    const k = 'ws'[i++ % 2]; key('keydown', k);
    setTimeout(() => { key('keyup', k); setTimeout(step, 300); }, 1500);
  };
  if (jog) step();
  setTimeout(() => {
    obs.disconnect();
    resolve({ticks: seen.size, frames: window.__frames - frames, poseFrames: window.__poseFrames - poses});
  }, ms);
})"""
#: page script: the times [ms] from the keydown of `key` (its event time, when the browser
#: took the key) to: its handler running in the page ("handled"); the first scene update
#: from a tick that had the key's jog sample ("acted", the pose element's data-jog; -1
#: where the page does not say); the first scene update that shows the nozzle 0.5 mm
#: away ("moved", the figure of the target); the animation frame after that one, which
#: begins once the frame that drew it is done ("drawn"); all -1 after 10 s
_LATENCY = """(key) => { window.__latency = new Promise((resolve) => {
  const pose = () => document.querySelector('#sprayarm-pose');
  const start = [pose().dataset.x, pose().dataset.y, pose().dataset.z].map(Number);
  const times = {handled: -1, acted: -1, moved: -1, drawn: -1};
  let t0 = null;
  const obs = new MutationObserver(() => {
    const e = pose(); if (!e || t0 === null) return;
    const now = performance.now();
    if (times.acted < 0 && e.dataset.jog === '1') times.acted = now - t0;
    const d = Math.hypot(e.dataset.x - start[0], e.dataset.y - start[1], e.dataset.z - start[2]);
    if (d > 0.0005) {
      obs.disconnect(); times.moved = now - t0;
      requestAnimationFrame(() => { times.drawn = performance.now() - t0; resolve(times); });
    }
  });
  obs.observe(document.body, {subtree: true, childList: true, attributes: true});
  const down = (e) => {
    if (e.key === key) {
      t0 = e.timeStamp; times.handled = performance.now() - t0;
      window.removeEventListener('keydown', down, true);
    }
  };
  window.addEventListener('keydown', down, true);
  setTimeout(() => { obs.disconnect(); resolve(times); }, 10000);
}); return 0; }"""


#: Keypresses timed (the medians of these are the figures).
LATENCY_TRIALS = 8


def _median(values: list[float]) -> float | None:
    """The median of the valid (>= 0) values, None without one."""
    valid = sorted(value for value in values if value >= 0)
    if not valid:
        return None
    middle = len(valid) // 2
    return valid[middle] if len(valid) % 2 else 0.5 * (valid[middle - 1] + valid[middle])


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def _peak_rss_mb(pid: int) -> float:
    """The peak resident memory [MB] of a process and its children (the controller's
    process), summed: an upper bound of the station's use at any one time."""
    pids = [pid]
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:  # its parent
            pids.append(int(stat.parent.name))
    total = 0.0
    for each in pids:
        try:
            lines = Path(f"/proc/{each}/status").read_text().splitlines()
        except OSError:
            continue
        total += sum(int(line.split()[1]) for line in lines if line.startswith("VmHWM:")) / 1024.0
    return total


class _Received:
    """The websocket frames a page receives: (monotonic time [s], bytes)."""

    def __init__(self, page: Any) -> None:
        self.frames: list[tuple[float, int]] = []
        page.on("websocket", lambda ws: ws.on("framereceived", self._add))

    def _add(self, payload: Any) -> None:
        self.frames.append((time.monotonic(), len(payload)))

    def rate(self, start: float, end: float) -> tuple[float, float]:
        """Frames per second and kB per second received between start and end [s]."""
        sizes = [size for t, size in self.frames if start <= t < end]
        return len(sizes) / (end - start), sum(sizes) / 1024.0 / (end - start)


def _count(page: Any, seconds: float, *, jog: bool) -> dict[str, float]:
    """The page's rates for `seconds` (_COUNT), per second."""
    counts = page.evaluate(_COUNT, [int(seconds * 1000), jog])
    return {name: float(value) / seconds for name, value in counts.items()}


#: Seconds between the enable and the first count: the page's own start is not counted.
SETTLE_S = 3.0
#: The anchor's updates per second: more than a page draws, so that it counts the renderer.
ANCHOR_HZ = 60.0


class AnchorScene:
    """The anchors' empty viser scene: a box, the pose element #sprayarm-pose, the
    station's keyboard script (station.jog) and, once `serve_keys()` started it, a jog
    channel of the station's kind (station.jog_channel) whose messages move the box at
    once. `sway()` moves the box as the frames anchor does (the pose element's tick
    number, not its position); a message with W or S held moves it ANCHOR_STEP_M along
    x (S back) and shows that, and the key, in the pose element, flushed at once: the
    shortest path from a key to the scene, with no controller and no publisher's clock.
    `stop()` ends it (idempotent)."""

    def __init__(self, server: Any) -> None:
        from sprayarm.station import jog

        self.server = server
        self.box = server.scene.add_box("/box", color=(200, 60, 60), dimensions=(0.5, 0.5, 0.5))
        self.pose = server.gui.add_html("")
        server.gui.add_html(jog.keyboard_script())
        self.channel: Any = None
        self.k = 0  # updates shown
        self.sway_m = 0.0  # the frames anchor's motion [m]
        self.x_m = 0.0  # the keys' motion along x [m]
        self.jogging = False  # the newest message held a key
        self.messages = 0  # the channel's messages taken
        self._lock = threading.Lock()

    def serve_keys(self) -> None:
        """Start the jog channel; each page connected from now on opens it."""
        from sprayarm.station import jog
        from sprayarm.station.jog_channel import JogChannel

        channel = JogChannel(self, host="127.0.0.1", port=0)
        channel.start()
        self.channel = channel

        def connected(client: Any) -> None:  # this page's own nonce, as the station's pages
            client.gui.add_html(jog.channel_script(channel.port, channel.admit(client.client_id)))

        self.server.on_client_connect(connected)

    def sway(self) -> None:
        """One step of the frames anchor's motion (sent with viser's own window)."""
        with self._lock:
            self.k += 1
            self.sway_m = math.sin(self.k / 10.0)
            self._show()

    def jog_hold(self, client_id: int, labels: frozenset[str]) -> Reply:
        """A message of the page's jog channel: the box moved at once (class docstring)."""
        with self._lock:
            self.messages += 1
            self.k += 1
            self.x_m += ANCHOR_STEP_M * anchor_step(labels)
            self.jogging = bool(labels)
            self._show()
        self.server.flush()  # now, not at the end of viser's window
        return Reply(True, "moved")

    def jog_channel_closed(self, client_id: int) -> None:
        with self._lock:
            self.jogging = False

    def _show(self) -> None:
        with self.server.atomic():
            self.box.position = (2.0 + self.sway_m + self.x_m, 0.0, 1.0)
            self.pose.content = (
                f'<span id="sprayarm-pose" data-k="{self.k}" data-x="{self.x_m:.5f}" data-y="0"'
                f' data-z="0" data-jog="{int(self.jogging)}"></span>'
            )

    def stop(self) -> None:
        if self.channel is not None:
            self.channel.stop()
            self.channel = None


#: The box's step along x for each message of a held W or S [m]: far above the 0.5 mm a
#: keypress trial waits for, so that the first message shows.
ANCHOR_STEP_M = 0.01


def anchor_step(labels: frozenset[str]) -> float:
    """The keypress anchor's step along x for the jog buttons held: +1 for W (+x), -1
    for S (-x), their sum; the other keys do not move the box."""
    from sprayarm.station import jog

    return sum(button.sign for button in jog.JOG_BUTTONS if button.axis == 0 and button.label in labels)


def _anchor(context: Any, seconds: float) -> dict[str, Any]:
    """The anchors of the page, on an empty viser scene (AnchorScene) in the same
    browser: the frames a second with a new pose it draws while the box moves ANCHOR_HZ
    times a second (the renderer with next to nothing to draw); then LATENCY_TRIALS
    keypresses through the jog channel with the box still moving ("busy", a page that
    draws all the time, as the station's does) and as many with the box at rest ("still":
    the shortest path a page on this machine takes from a key to a drawn frame)."""
    import viser

    server = viser.ViserServer(host="127.0.0.1", port=_free_port(), verbose=False)
    scene = AnchorScene(server)
    scene.serve_keys()
    stop = threading.Event()

    def publish() -> None:
        while not stop.wait(1.0 / ANCHOR_HZ):
            scene.sway()

    thread = threading.Thread(target=publish, daemon=True)
    thread.start()
    page = context.new_page()
    figures: dict[str, Any] = {}
    try:
        page.goto(f"http://127.0.0.1:{server.get_port()}/")
        page.wait_for_function("document.querySelector('#sprayarm-pose') !== null", polling=100)
        page.wait_for_function(_CHANNEL_OPEN, polling=100)
        time.sleep(1.0)
        figures["anchor_empty_scene_frames_per_s"] = _count(page, seconds, jog=False)["poseFrames"]
        figures.update(_trials(page, "anchor_busy_key"))
        stop.set()
        thread.join()
        time.sleep(1.0)  # the page's last frames of the motion are drawn
        figures.update(_trials(page, "anchor_key"))
        figures["anchor_channel_messages"] = scene.messages
        return figures
    finally:
        page.close()
        stop.set()
        thread.join()
        scene.stop()
        server.stop()


#: page script: the page's jog channel is open
_CHANNEL_OPEN = "!!(window.__sprayarmJog && window.__sprayarmJog.readyState === 1)"


def _trials(page: Any, prefix: str) -> dict[str, Any]:
    """LATENCY_TRIALS keypresses (W and S in turn, each held 0.3 s, 1 s apart) timed by
    _LATENCY: each figure's times and median [ms] under prefix_NAME_ms and
    prefix_NAME_median_ms."""
    trials: list[dict[str, float]] = []
    for trial in range(LATENCY_TRIALS):
        key = "w" if trial % 2 == 0 else "s"
        page.evaluate(_LATENCY, key)
        page.keyboard.down(key)
        times = page.evaluate("window.__latency")
        trials.append({name: float(value) for name, value in times.items()})
        time.sleep(0.3)
        page.keyboard.up(key)
        time.sleep(1.0)
    figures: dict[str, Any] = {}
    for name in ("handled", "acted", "moved", "drawn"):
        values = [each[name] for each in trials]
        figures[f"{prefix}_{name}_ms"] = values
        figures[f"{prefix}_{name}_median_ms"] = _median(values)
    return figures


def controller_response_s(*, speed: float = 0.5, distance_m: float = 5e-4) -> float:
    """From the first jog sample of deflection `speed` along x to the nozzle distance_m
    away [s], in a LiveController of the station's robot and tunnel in the Cartesian
    mode, stepped without pacing (its own dynamics: the mode's ramp, the valves)."""
    import numpy as np

    from sprayarm.runtime.controller import LiveController

    period_s = 1e-3
    controller = LiveController(period_s=period_s, seed=0)
    controller.warm()
    for action in ("mode_cartesian", "press_enable"):
        controller.request(action, who="targets")
    rest = np.zeros(6)
    for _ in range(300):
        controller.submit(rest)
        telemetry = controller.tick()
    start = telemetry.x[:3].copy()
    axes = rest.copy()
    axes[0] = speed
    for ticks in range(1, 2001):
        controller.submit(axes)
        if float(np.linalg.norm(controller.tick().x[:3] - start)) > distance_m:
            return ticks * period_s
    return math.nan


def measure(seconds: float, out: Path, *, graphics: str = "software") -> dict[str, Any]:
    """Start a station, drive its page, stop it; the figures (module docstring)."""
    from playwright.sync_api import sync_playwright

    port = _free_port()
    folder = out / "station"
    env = dict(os.environ)
    started = time.monotonic()
    process = subprocess.Popen(
        [sys.executable, "-m", "sprayarm.station", "--port", str(port), "--out", str(folder)],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    url = f"http://127.0.0.1:{port}/"
    figures: dict[str, Any] = {}
    try:
        while True:
            try:
                with urllib.request.urlopen(url, timeout=1.0) as answer:
                    if answer.status == 200:
                        break
            except OSError:
                if process.poll() is not None:
                    raise RuntimeError("the station ended before serving its page") from None
                time.sleep(0.05)
        figures["page_served_s"] = time.monotonic() - started
        with sync_playwright() as playwright:
            context = playwright.chromium.launch_persistent_context(
                tempfile.mkdtemp(prefix="sprayarm-chromium-"), executable_path=CHROMIUM, headless=True,
                args=BROWSER_ARGS + GRAPHICS[graphics], viewport={"width": 900, "height": 620},
            )  # fmt: skip
            context.set_default_timeout(120_000)
            context.add_init_script(_DRAWN)
            page = context.new_page()
            received = _Received(page)
            page.goto(url)
            page.wait_for_function("document.querySelector('#sprayarm-pose') !== null", polling=100)
            figures["arm_moves_after_s"] = time.monotonic() - started  # the controller ticks
            page.get_by_role("button", name="Role operator", exact=True).dispatch_event("click")
            page.wait_for_function("document.body.innerText.includes('role: operator')", polling=100)
            for name in ("Cartesian", "Enable"):
                page.get_by_role("button", name=name, exact=True).dispatch_event("click")
            page.wait_for_function("document.querySelector('#lamp-enable').dataset.on === '1'", polling=100)
            connected = time.monotonic()
            time.sleep(SETTLE_S)  # the page's start (the scene's upload, its first frames) is over
            for phase, jog in (("rest", False), ("jog", True)):
                began = time.monotonic()
                rates = _count(page, seconds, jog=jog)
                frames_s, kb_s = received.rate(began, time.monotonic())
                figures[f"{phase}_pose_ticks_per_s"] = rates["ticks"]
                figures[f"{phase}_frames_drawn_per_s"] = rates["frames"]
                figures[f"{phase}_pose_frames_per_s"] = rates["poseFrames"]
                figures[f"{phase}_websocket_frames_per_s"] = frames_s
                figures[f"{phase}_websocket_kb_per_s"] = kb_s
                time.sleep(1.0)  # the last key's release reaches the arm
            figures["scene_updates_per_s_in_page"] = figures["rest_pose_ticks_per_s"]  # as before
            figures["jog_channel_open"] = bool(page.evaluate(_CHANNEL_OPEN))
            figures.update(_trials(page, "key"))
            figures["input_to_screen_ms"] = figures["key_moved_ms"]  # the names of before
            figures["input_to_screen_median_ms"] = figures["key_moved_median_ms"]
            figures["browser_connected_s"] = time.monotonic() - connected
            figures["station_peak_rss_mb"] = _peak_rss_mb(process.pid)
            page.close()  # the anchor draws alone, beside the running controller
            figures.update(_anchor(context, seconds))
            context.close()
    finally:
        process.send_signal(signal.SIGINT)
        try:
            output, _ = process.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()
            output, _ = process.communicate()
    figures["station_output"] = output.strip().splitlines()[-2:]
    database = sqlite3.connect(folder / "protocol.sqlite")
    try:
        row = database.execute(
            "SELECT ticks, overruns, jitter_p50_s, jitter_p99_s, jitter_max_s FROM session_figures"
        ).fetchone()
    finally:
        database.close()
    if row is not None:
        ticks, overruns, p50, p99, worst = row
        figures.update(ticks=ticks, overruns=overruns, jitter_p50_us=p50 * 1e6, jitter_p99_us=p99 * 1e6)
        figures["jitter_max_us"] = worst * 1e6
    figures["controller_response_ms"] = controller_response_s() * 1e3
    figures["load_average"] = os.getloadavg()
    return figures


def main(argv: list[str] | None = None) -> int:
    """Measure and print the table."""
    parser = argparse.ArgumentParser(prog="python -m sprayarm.station.targets")
    parser.add_argument("--seconds", type=float, default=20.0, help="how long to count scene updates [s]")
    parser.add_argument(
        "--graphics", choices=sorted(GRAPHICS), default="software",
        help="the browser's graphics path (GRAPHICS; default software, as before)",
    )  # fmt: skip
    parser.add_argument("--out", type=Path, default=None, help="folder for the protocol and targets.json")
    args = parser.parse_args(argv)
    out = args.out if args.out is not None else Path(tempfile.mkdtemp(prefix="sprayarm-targets-"))
    out.mkdir(parents=True, exist_ok=True)
    figures = measure(args.seconds, out, graphics=args.graphics)
    figures["graphics"] = args.graphics
    (out / "targets.json").write_text(json.dumps(figures, indent=2) + "\n", encoding="utf-8")
    rows = [
        ("page served after the start [s]", figures.get("page_served_s"), "<= 10"),
        (
            "arm at rest: tick numbers the pose element shows [1/s]",
            figures.get("rest_pose_ticks_per_s"),
            ">= 30",
        ),
        ("arm at rest: frames drawn with a new pose [1/s]", figures.get("rest_pose_frames_per_s"), ">= 30"),
        ("arm at rest: frames drawn [1/s]", figures.get("rest_frames_drawn_per_s"), ""),
        ("jogging: tick numbers the pose element shows [1/s]", figures.get("jog_pose_ticks_per_s"), ">= 30"),
        ("jogging: frames drawn with a new pose [1/s]", figures.get("jog_pose_frames_per_s"), ">= 30"),
        ("jogging: websocket frames received [1/s]", figures.get("jog_websocket_frames_per_s"), ""),
        ("jogging: websocket data received [kB/s]", figures.get("jog_websocket_kb_per_s"), ""),
        ("anchor: frames drawn of an empty scene [1/s]", figures.get("anchor_empty_scene_frames_per_s"), ""),
        ("keypress to its handler in the page, median [ms]", figures.get("key_handled_median_ms"), ""),
        (
            "keypress to the first update from a tick with its jog [ms]",
            figures.get("key_acted_median_ms"),
            "",
        ),
        (
            "keypress to the nozzle 0.5 mm away in the page, median [ms]",
            figures.get("key_moved_median_ms"),
            "<= 50",
        ),
        ("  and to the next animation frame, median [ms]", figures.get("key_drawn_median_ms"), ""),
        ("the page's jog channel open", figures.get("jog_channel_open"), ""),
        (
            "anchor, box at rest: keypress to its handler [ms]",
            figures.get("anchor_key_handled_median_ms"),
            "",
        ),
        ("  to the page applying the box's move [ms]", figures.get("anchor_key_moved_median_ms"), ""),
        ("  and to the next animation frame [ms]", figures.get("anchor_key_drawn_median_ms"), ""),
        (
            "anchor, box moving: keypress to its handler [ms]",
            figures.get("anchor_busy_key_handled_median_ms"),
            "",
        ),
        ("  to the page applying the box's move [ms]", figures.get("anchor_busy_key_moved_median_ms"), ""),
        ("  and to the next animation frame [ms]", figures.get("anchor_busy_key_drawn_median_ms"), ""),
        ("anchor: the controller's own response to 0.5 mm [ms]", figures.get("controller_response_ms"), ""),
        ("station processes, peak memory [MB]", figures.get("station_peak_rss_mb"), "< 1024"),
        ("tick lateness p99 with a browser [us]", figures.get("jitter_p99_us"), ""),
        ("tick lateness max [us]", figures.get("jitter_max_us"), ""),
        ("overruns / ticks", f"{figures.get('overruns')} / {figures.get('ticks')}", ""),
        ("load average (1, 5, 15 min)", figures.get("load_average"), ""),
    ]
    for name, value, target in rows:
        shown = f"{value:.3g}" if isinstance(value, float) else str(value)
        print(f"{name:56s} {shown:>24s}  {target}")
    print(f"(all figures: {out / 'targets.json'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
