"""Start the station: the live controller, its page on a viser server, until Ctrl-C.

    run_station(host="127.0.0.1", port=8080, out=Path("station-out"), token=None, replay=None)

prints the page's address, serves until SIGINT or SIGTERM, then ends the session (the
protocol is closed with its figures) and returns 0; a bad argument raises InputError
before anything starts (a host other than loopback without a token, a protocol that
exists already).
"""

from __future__ import annotations

import signal
import threading
import time
from pathlib import Path
from types import FrameType
from typing import Any

from sprayarm.errors import InputError
from sprayarm.station.server import Station, StationConfig


def serve(config: StationConfig) -> tuple[Station, object, object]:
    """Start the station and its page; returns (station, page, viser server). The page is
    served at once, the controller comes up in the background."""
    import viser

    from sprayarm.station.page import Page

    station = Station(config)
    server = viser.ViserServer(host=config.host, port=config.port, verbose=False)
    try:
        station.start()  # first: on a first run the controller's kernels compile meanwhile
        page = Page(station, server)
        page.start()
    except BaseException:  # a Ctrl-C while the page builds its scene, or a failure
        station.stop(wait_s=2.0)
        server.stop()
        raise
    return station, page, server


def run_station(
    host: str = "127.0.0.1",
    port: int = 8080,
    out: Path | str = Path("station-out"),
    token: str | None = None,
    replay: Path | str | None = None,
    device: str | None = None,
    *,
    site: Path | str | None = None,
    machine: Any = None,
    can_log: Path | str | None = None,
    period_s: float | None = None,
) -> int:
    """The station until Ctrl-C (module docstring); replay: a protocol database whose
    newest session with telemetry is replayed instead of a live controller; device: an
    input device (io.devices) as the operator's input instead of the page's jog, tried
    here first so that a missing one is a one-line error (DeviceError) before anything
    starts. site: a site file of host parameters; machine: the backend and its bus
    (machine.MachineSettings; None: sim); can_log: a file of all bus traffic; period_s:
    the control period (default 1 ms, 2 ms on a bus)."""
    live_only = {"site": site, "machine": machine, "can_log": can_log, "period_s": period_s}
    if replay is not None:
        given = [name for name, value in live_only.items() if value is not None]
        if given:
            raise InputError(f"replay: {', '.join(given)} are for a live controller, not a replay")
        return _replay(host, port, Path(replay), token)
    from sprayarm.machine import MachineSettings
    from sprayarm.runtime.parameters import site_machine

    chosen = machine if machine is not None else MachineSettings()
    if site is not None:
        site_machine(site)  # the whole file checked here, before anything starts
    if can_log is not None and not chosen.on_a_bus:
        raise InputError("can_log: only a machine on a bus has one (machine 'canopen')")
    period = period_s if period_s is not None else (2e-3 if chosen.on_a_bus else 1e-3)
    if chosen.on_a_bus and chosen.can_bitrate_bps is not None:  # refused before the page is served
        from sprayarm.machine.canopen.backend import check_traffic
        from sprayarm.robot import load_robot

        check_traffic(load_robot().n_joints, dt=period, bitrate=chosen.can_bitrate_bps)
    if device is not None:
        from sprayarm.io.devices import open_device

        open_device(device).close()  # its library and the device are there
    config = StationConfig(
        host=host, port=port, out=Path(out), token=token, device=device, period_s=period,
        site=None if site is None else Path(site), machine=chosen,
        can_log=None if can_log is None else Path(can_log),
    )  # fmt: skip
    try:
        station, page, server = serve(config)
    except KeyboardInterrupt:
        print("sprayarm station: stopped while starting", flush=True)
        return 130
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    actual_port = server.get_port()  # type: ignore[attr-defined]
    shown = "127.0.0.1" if host in ("0.0.0.0", "::") else host
    print(
        f"sprayarm station: http://{shown}:{actual_port}  (protocol: {station.database}; Ctrl-C ends)",
        flush=True,
    )
    try:
        while not stop.wait(0.5):
            if station.error is not None:
                print(f"sprayarm station: {station.error}", flush=True)
                break
    finally:  # a second Ctrl-C while the session ends changes nothing: it ends cleanly
        page.stop()  # type: ignore[attr-defined]
        station.stop()
        server.stop()  # type: ignore[attr-defined]
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    elapsed = time.monotonic() - page.started_at  # type: ignore[attr-defined]
    print(
        f"sprayarm station: {page.frames_sent} scene updates in {elapsed:.1f} s"  # type: ignore[attr-defined]
        f" ({page.frames_sent / elapsed:.1f} per second), {page.publish_errors} failed",  # type: ignore[attr-defined]
        flush=True,
    )
    figures = station.figures
    if figures is not None:
        print(
            f"sprayarm station: ended after {figures.ticks} ticks; tick lateness p99"
            f" {figures.jitter_p99_s * 1e6:.0f} us, max {figures.jitter_max_s * 1e6:.0f} us,"
            f" {figures.overruns} overruns",
            flush=True,
        )
    return 1 if station.error is not None else 0


def _until_signal() -> None:
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        while not stop.wait(0.5):
            pass
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _replay(host: str, port: int, database: Path, token: str | None) -> int:
    """Serve the replay of the newest recorded session of `database` until Ctrl-C."""
    import viser

    from sprayarm.station.access import Access
    from sprayarm.station.replay import ReplayPage, load_recording

    Access(host=host, token=token)  # the same rule for the address as the live station
    recording = load_recording(database)
    server = viser.ViserServer(host=host, port=port, verbose=False)
    page = ReplayPage(recording, server)
    page.start()
    shown = "127.0.0.1" if host in ("0.0.0.0", "::") else host
    print(
        f"sprayarm station: replay of {database} (session {recording.session_id},"
        f" {recording.t_s[-1] - recording.t_s[0]:.1f} s) at http://{shown}:{server.get_port()}"
        "  (Ctrl-C ends)",
        flush=True,
    )
    try:
        _until_signal()
    finally:
        page.stop()
        server.stop()
    return 0
