"""Measure the station's targets on this machine: the page served after the start of a new
process, scene and telemetry updates reaching the page, keypress to the arm moving in the
page, the station process's memory, and the controller's tick lateness while a browser
is connected (from the protocol's session figures).

    python -m sprayarm.station.targets [--seconds 20] [--out DIR]

The station runs in a process of its own (`python -m sprayarm.station`), the page in
Debian's headless chromium driven by playwright (a test dependency). Every figure is
measured in this run and printed as a table (and written to DIR/targets.json). Rates and
latency are seen by the page: on a machine without a GPU the page draws with software
WebGL, which is slower than any operator's browser.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import sqlite3
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

CHROMIUM = "/usr/bin/chromium"
BROWSER_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
#: page script: count the distinct scene updates (tick numbers) the page shows for ms
_RATE = """(ms) => new Promise((resolve) => {
  const seen = new Set();
  const obs = new MutationObserver(() => {
    const e = document.querySelector('#sprayarm-pose'); if (e) seen.add(e.dataset.k);
  });
  obs.observe(document.body, {subtree: true, childList: true, attributes: true});
  setTimeout(() => { obs.disconnect(); resolve(seen.size); }, ms);
})"""
#: page script: from the keydown of `key` (its event time) to the first scene update that
#: shows the nozzle 0.5 mm away [ms]; -1 after 10 s
_LATENCY = """(key) => { window.__latency = new Promise((resolve) => {
  const pose = () => document.querySelector('#sprayarm-pose');
  const start = [pose().dataset.x, pose().dataset.y, pose().dataset.z].map(Number);
  let t0 = null;
  const obs = new MutationObserver(() => {
    const e = pose(); if (!e || t0 === null) return;
    const d = Math.hypot(e.dataset.x - start[0], e.dataset.y - start[1], e.dataset.z - start[2]);
    if (d > 0.0005) { obs.disconnect(); resolve(performance.now() - t0); }
  });
  obs.observe(document.body, {subtree: true, childList: true, attributes: true});
  const down = (e) => {
    if (e.key === key) { t0 = e.timeStamp; window.removeEventListener('keydown', down, true); }
  };
  window.addEventListener('keydown', down, true);
  setTimeout(() => { obs.disconnect(); resolve(-1); }, 10000);
}); return 0; }"""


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


def measure(seconds: float, out: Path) -> dict[str, Any]:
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
                args=BROWSER_ARGS, viewport={"width": 900, "height": 620},
            )  # fmt: skip
            context.set_default_timeout(120_000)
            page = context.new_page()
            page.goto(url)
            page.wait_for_function("document.querySelector('#sprayarm-pose') !== null", polling=100)
            figures["arm_moves_after_s"] = time.monotonic() - started  # the controller ticks
            page.get_by_role("button", name="Role operator", exact=True).dispatch_event("click")
            page.wait_for_function("document.body.innerText.includes('role: operator')", polling=100)
            for name in ("Cartesian", "Enable"):
                page.get_by_role("button", name=name, exact=True).dispatch_event("click")
            page.wait_for_function("document.querySelector('#lamp-enable').dataset.on === '1'", polling=100)
            connected = time.monotonic()
            shown = page.evaluate(_RATE, int(seconds * 1000))
            figures["scene_updates_per_s_in_page"] = shown / seconds
            latencies = []
            for trial in range(6):
                key = "w" if trial % 2 == 0 else "s"
                page.evaluate(_LATENCY, key)
                page.keyboard.down(key)
                latencies.append(float(page.evaluate("window.__latency")))
                time.sleep(0.3)
                page.keyboard.up(key)
                time.sleep(1.0)
            valid = sorted(v for v in latencies if v >= 0)
            figures["input_to_screen_ms"] = latencies
            figures["input_to_screen_median_ms"] = valid[len(valid) // 2] if valid else None
            figures["browser_connected_s"] = time.monotonic() - connected
            figures["station_peak_rss_mb"] = _peak_rss_mb(process.pid)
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
    figures["load_average"] = os.getloadavg()
    return figures


def main(argv: list[str] | None = None) -> int:
    """Measure and print the table."""
    parser = argparse.ArgumentParser(prog="python -m sprayarm.station.targets")
    parser.add_argument("--seconds", type=float, default=20.0, help="how long to count scene updates [s]")
    parser.add_argument("--out", type=Path, default=None, help="folder for the protocol and targets.json")
    args = parser.parse_args(argv)
    out = args.out if args.out is not None else Path(tempfile.mkdtemp(prefix="sprayarm-targets-"))
    out.mkdir(parents=True, exist_ok=True)
    figures = measure(args.seconds, out)
    (out / "targets.json").write_text(json.dumps(figures, indent=2) + "\n", encoding="utf-8")
    rows = [
        ("page served after the start [s]", figures.get("page_served_s"), "<= 10"),
        ("scene updates shown by the page [1/s]", figures.get("scene_updates_per_s_in_page"), ">= 30"),
        (
            "keypress to the arm moving in the page, median [ms]",
            figures.get("input_to_screen_median_ms"),
            "<= 50",
        ),
        ("station processes, peak memory [MB]", figures.get("station_peak_rss_mb"), "< 1024"),
        ("tick lateness p99 with a browser [us]", figures.get("jitter_p99_us"), ""),
        ("tick lateness max [us]", figures.get("jitter_max_us"), ""),
        ("overruns / ticks", f"{figures.get('overruns')} / {figures.get('ticks')}", ""),
        ("load average (1, 5, 15 min)", figures.get("load_average"), ""),
    ]
    for name, value, target in rows:
        shown = f"{value:.3g}" if isinstance(value, float) else str(value)
        print(f"{name:55s} {shown:>24s}  {target}")
    print(f"(all figures: {out / 'targets.json'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
