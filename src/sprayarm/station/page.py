"""The station's page, drawn by viser: the scene (tunnel, road, vehicle, the arm, the jet),
the control unit with its lamps, the jog pad and keys, the access panel of each page,
the host parameters, live plots and the protocol with its export.

Every button sends a request to the Station, which judges it (station.access) and hands
it to the controller; the reply shows on the page that asked. A publisher thread draws
the newest Frame at SCENE_HZ (latest value wins: a slow page skips states, it never
queues them), the plots at PLOT_HZ and the protocol table when it grows. A scene update
moves the arm's link frames (a transform each, no geometry) and the pose element
#sprayarm-pose in one atomic block, sent at once (server.flush()), so the page applies
them in the same animation frame. Two updates are drawn at once instead of at the next
period (a keypress shows sooner): when the arm was at rest at the last update, its first
motion (the publisher looks every POLL_S), and when a page's jog channel took a change
of the keys held, the first tick with the new jog sample (the publisher looks every
POLL_S from the change on, for JOG_WAIT_S at most). The control panel is docked
beside the scene: a software WebGL renderer pays for every pixel of the scene, and
those under a floating panel were drawn for nothing.
"""

from __future__ import annotations

import html
import io
import tempfile
import threading
import time
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import viser
import viser.uplot

from sprayarm.errors import InputError
from sprayarm.io.pointcloud import PointCloud, write_las, write_ply
from sprayarm.runtime.figures import M3S_TO_LPM
from sprayarm.runtime.protocol import ProtocolReader, export
from sprayarm.station import jog
from sprayarm.station.adapter import MODE_BUTTONS, Reply
from sprayarm.station.jog_channel import JogChannel
from sprayarm.station.server import Frame, Station
from sprayarm.station.training import EXERCISES, SprayRun
from sprayarm.station.view import TunnelView
from sprayarm.tunnel import WallMesh

#: Scene and control-unit updates per second to every page, at most: more than the 30 a
#: second a page should show, so that a page that draws 30 frames a second has a new
#: pose in every one (it draws the newest, never a backlog).
SCENE_HZ = 40.0
#: Joint changes below this [rad, m] leave the drawn arm as it is.
STILL = 1e-6
#: While the drawn arm is at rest, the publisher looks for its first motion this often [s].
POLL_S = 0.002
#: After a change of the keys held, the publisher looks this long for the first tick with
#: it [s] (the controller takes it within a few ticks; a change it never shows, such as
#: a key let go within a tick, ends the look).
JOG_WAIT_S = 0.05
#: Plot updates per second (each carries PLOT_WINDOW_S of history sampled at PLOT_SAMPLE_HZ).
PLOT_HZ = 2.0
PLOT_WINDOW_S = 20.0
PLOT_SAMPLE_HZ = 10.0
#: Protocol lines in the page's table.
TABLE_LINES = 12
_LAMPS = (
    ("mode_off", "OFF"),
    ("mode_manual", "MANUAL"),
    ("mode_cartesian", "CARTESIAN"),
    ("mode_automatic", "AUTOMATIC"),
    ("mode_programmed", "PROGRAMMED"),
    ("enable", "ENABLE"),
    ("pump", "PUMP"),
    ("measuring", "MEASURING"),
    ("estop", "E-STOP"),
    ("fault", "FAULT"),
)
_LAMP_COLOURS = {"estop": "#d62828", "fault": "#d62828", "pump": "#1c7ed6"}


def lamps_html(lamps: frozenset[str], fault: str | None) -> str:
    """The lamp row: one span per lamp, id lamp-NAME, data-on 1 or 0 (the fault's name
    in the fault lamp)."""
    spans = []
    for name, text in _LAMPS:
        on = name in lamps or (name == "fault" and fault is not None)
        colour = _LAMP_COLOURS.get(name, "#2f9e44") if on else "#dee2e6"
        label = f"FAULT: {html.escape(fault)}" if name == "fault" and fault is not None else text
        spans.append(
            f'<span id="lamp-{name}" data-on="{int(on)}" style="display:inline-block;margin:2px;'
            f"padding:2px 6px;border-radius:4px;font:11px sans-serif;background:{colour};"
            f'color:{"#fff" if on else "#868e96"}">{label}</span>'
        )
    return '<div id="sprayarm-lamps">' + "".join(spans) + "</div>"


class Page:
    """The page of one Station on one viser server (module docstring). `start()` starts
    the publisher; `stop()` ends it."""

    def __init__(self, station: Station, server: viser.ViserServer) -> None:
        self.station, self.server = station, server
        machine = station.config.machine
        self._machine = machine.describe() if machine is not None else "sim (the simulated plant)"
        self._replies: dict[int, viser.GuiMarkdownHandle] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.frames_sent = 0  # scene updates drawn (for the rate figures)
        self.started_at = time.monotonic()
        self.last_frame_k = -1
        self.publish_errors = 0  # updates that raised (retried by the next one)
        self.last_publish_error: str | None = None
        self._lamps_shown = ""
        self._last_status = self._last_plot = 0.0
        self._table_count = -1
        self._scans_shown = 0  # the measuring runs the scene shows (Station.scans)
        self._layers_shown = 0  # the layer the scene shows (Station.layers)
        self._drawn: Frame | None = None  # the frame the scene shows
        self._training_text = ""
        self._ring: np.ndarray | None = None  # the plots' history: t, flow, error, limiting, q (n)
        self._rows = 0
        self._resting = False  # the last period found the arm where it is drawn
        self._shown_jog: np.ndarray | None = None  # the jog sample of the drawn tick (6,)
        self._jog_changed = threading.Event()  # a page's keys changed, not drawn yet
        self._jog_changed_at = 0.0  # when [monotonic s]
        self.channel: JogChannel | None = None  # the pages' jog channel, once started
        # the panel first: on a first run the tunnel's wall waits for its compiled kernels,
        # and a page that connects meanwhile shows the panel and its status
        self._build_gui()
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)
        self.view = TunnelView(server)

    # -- scene ------------------------------------------------------------------------

    def _build_arm(self) -> None:
        """The arm and the plots, once the controller (and its robot) is there."""
        link = self.station.link
        if link is None or self.view.arm is not None:
            return
        self.view.add_arm(link.robot)
        with self._plots_tab:
            self._build_plots(self.server.gui, link.robot.joint_names)

    def _draw(self, frame: Frame) -> None:
        with self.server.atomic():
            self.view.draw(frame.telemetry.q, spraying=frame.unit.pump_on)
            x = frame.telemetry.x
            jogging = int(bool(np.any(frame.jog)))  # 1 from the first tick given a jog sample on
            self._pose.content = (
                f'<span id="sprayarm-pose" data-k="{frame.k}" data-x="{x[0]:.5f}" data-y="{x[1]:.5f}"'
                f' data-z="{x[2]:.5f}" data-jog="{jogging}"></span>'
            )
        self.server.flush()  # now, not at the end of viser's window (up to 1/60 s)
        self.frames_sent += 1
        self.last_frame_k = frame.k
        if self._shown_jog is None or not np.array_equal(frame.jog, self._shown_jog):
            self._jog_changed.clear()  # the newest change of the keys is drawn
        self._shown_jog = frame.jog

    # -- gui --------------------------------------------------------------------------

    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.configure_theme(control_width="large")
        gui.main_panel.dock_right()  # beside the scene, not over it (module docstring)
        self._status = gui.add_markdown(
            "**sprayarm station**: starting: building the tunnel's scene (on a first run its kernels"
            " compile first)",
            order=0,
        )
        self._lamps = gui.add_html(lamps_html(frozenset(), None), order=1)
        self._pose = gui.add_html("", order=1.5)  # the nozzle's position with each scene update
        gui.add_html(jog.keyboard_script(), order=2)
        with gui.add_folder("Jog", order=2.5):  # always mounted: the keys hold its buttons
            speed = gui.add_slider(
                "Jog speed", min=0.05, max=1.0, step=0.05, initial_value=self.station.jog_speed
            )

            @speed.on_update
            def _(_: Any) -> None:
                self.station.jog_speed = float(speed.value)

            for pad in jog.JOG_BUTTONS:
                self._on_jog(gui.add_button(pad.label), pad.label)
            with gui.add_folder("Keys", expand_by_default=False):
                gui.add_markdown(
                    "Keys hold the jog buttons while the page has the focus:\n\n" + jog.keys_markdown()
                )
        with gui.add_folder("Control unit", order=2.2):
            self._mode_buttons: dict[str, viser.GuiButtonHandle] = {}
            for mode in MODE_BUTTONS:
                button = gui.add_button(mode.capitalize(), hint=f"select the {mode} mode")
                self._on_press(button, f"mode_{mode}")
                self._mode_buttons[mode] = button
            self._on_press(gui.add_button("Mode off"), "mode_off")
            self._on_press(gui.add_button("Enable", hint="press the enabling device"), "press_enable")
            self._on_press(gui.add_button("Release enable"), "release_enable")
            self._on_press(gui.add_button("Pump on", color="blue"), "pump_on")
            self._on_press(gui.add_button("Pump off"), "pump_off")
            self._on_press(gui.add_button("Start measuring"), "start_measuring")
            self._on_press(gui.add_button("E-STOP", color="red"), "emergency_stop")
            self._on_press(
                gui.add_button("Reset", hint="clears an e-stop or a fault; restarts nothing"), "reset"
            )
        with gui.add_folder("Training", order=2.8, expand_by_default=False):
            names = list(EXERCISES)
            self._exercise = gui.add_dropdown("Exercise", names, initial_value=names[0])
            start = gui.add_button("Start exercise")
            self._training = gui.add_markdown("no attempt yet")

            @start.on_click
            def _(event: viser.GuiEvent[Any]) -> None:
                if event.client_id is not None:
                    reply = self.station.start_training(event.client_id, str(self._exercise.value))
                    self._reply(event.client_id, reply, "training")

        with gui.add_folder("Host parameters", order=3):
            self._build_parameters(gui)
        self._plots_tab = gui.add_folder("Plots", order=4, expand_by_default=False)  # once the robot is known
        with gui.add_folder("Protocol", order=5, expand_by_default=False):
            self._table = gui.add_markdown("no events yet")
            for fmt in ("csv", "json"):
                self._on_export(gui.add_button(f"Export {fmt.upper()}"), fmt)
            for fmt in LAYER_FORMATS:
                self._on_layer_export(gui.add_button(f"Export layer {fmt.upper()}"), fmt)

    def _build_parameters(self, gui: viser.GuiApi) -> None:
        self._parameter_table = gui.add_markdown("the parameters show once the controller runs")
        names = [spec for spec in _parameter_names()]
        self._parameter_name = gui.add_dropdown("Parameter", names, initial_value=names[0])
        self._parameter_value = gui.add_text(
            "Value", "1.5 m", hint='a number and its unit: "1.8 m", "0.2 m/s"'
        )
        apply = gui.add_button("Apply parameter")

        @apply.on_click
        def _(event: viser.GuiEvent[Any]) -> None:
            if event.client_id is None:
                return
            reply = self.station.set_parameter(
                event.client_id, str(self._parameter_name.value), str(self._parameter_value.value)
            )
            self._reply(event.client_id, reply, "parameter")
            self._refresh_parameters()

    def _build_plots(self, gui: viser.GuiApi, joint_names: tuple[str, ...]) -> None:
        empty = np.zeros(1)
        names = [(f"q{i + 1} {name}", _PALETTE[i % len(_PALETTE)]) for i, name in enumerate(joint_names)]
        self._plot_joints = gui.add_uplot(
            data=(empty, *[empty for _ in names]),
            series=(
                viser.uplot.Series(label="t [s]"), *[viser.uplot.Series(label=n, stroke=c) for n, c in names]
            ),
            title="joint positions [rad, m]", aspect=1.6,
        )  # fmt: skip
        self._plot_flows = gui.add_uplot(
            data=(empty, empty, empty),
            series=(
                viser.uplot.Series(label="t [s]"),
                viser.uplot.Series(label="arm flow [L/min]", stroke="#1c7ed6"),
                viser.uplot.Series(label="pump limit [L/min]", stroke="#d62828"),
            ),
            title="flows against the pump limit", aspect=1.6,
        )  # fmt: skip
        self._plot_error = gui.add_uplot(
            data=(empty, empty),
            series=(
                viser.uplot.Series(label="t [s]"), viser.uplot.Series(label="error [mm]", stroke="#2f9e44")
            ),
            title="tracking error", aspect=1.6,
        )  # fmt: skip
        self._limiting = gui.add_markdown("limiting: -")

    def _on_press(self, button: viser.GuiButtonHandle, action: str) -> None:
        @button.on_click
        def _(event: viser.GuiEvent[Any]) -> None:
            if event.client_id is not None:
                self._reply(event.client_id, self.station.press(event.client_id, action), action)

    def _on_jog(self, button: viser.GuiButtonHandle, label: str) -> None:
        @button.on_hold(callback_hz=jog.HOLD_HZ)
        def _(event: viser.GuiEvent[Any]) -> None:
            if event.client_id is None:
                return
            reply = self.station.jog(event.client_id, label)
            if not reply.accepted:
                self._reply(event.client_id, reply, "jog")

        @button.on_click  # letting the button go clicks it
        def _(event: viser.GuiEvent[Any]) -> None:
            if event.client_id is not None:
                self.station.jog_release(event.client_id, label)

    def _on_export(self, button: viser.GuiButtonHandle, fmt: str) -> None:
        @button.on_click
        def _(event: viser.GuiEvent[Any]) -> None:
            if event.client is None:
                return
            data = export_zip(self.station.database, fmt)
            event.client.send_file_download(f"protocol-{fmt}.zip", data)
            self._reply(event.client.client_id, Reply(True, f"protocol exported as {fmt.upper()}"), "export")

    def _on_layer_export(self, button: viser.GuiButtonHandle, fmt: str) -> None:
        @button.on_click
        def _(event: viser.GuiEvent[Any]) -> None:
            if event.client is None:
                return
            layer = self.station.layer
            if layer is None:
                self._reply(event.client.client_id, Reply(False, "nothing sprayed yet"), "export")
                return
            data = layer_file(self.view.wall.mesh, layer.faces, layer.thickness_m, fmt)
            event.client.send_file_download(f"layer.{fmt}", data)
            done = Reply(True, f"layer of {len(layer.faces)} cells exported as {fmt.upper()}")
            self._reply(event.client.client_id, done, "export")

    def _reply(self, client_id: int, reply: Reply, what: str) -> None:
        handle = self._replies.get(client_id)
        if handle is not None:
            mark = "accepted" if reply.accepted else "**refused**"
            handle.content = f"{what}: {mark}: {html.escape(reply.reason)}"

    # -- each page's own panel ----------------------------------------------------------

    def _on_connect(self, client: viser.ClientHandle) -> None:
        station = self.station
        station.connect(client.client_id)
        gui = client.gui
        if self.channel is not None:  # this page's own jog channel, its nonce for it alone
            nonce = self.channel.admit(client.client_id)
            gui.add_html(jog.channel_script(self.channel.port, nonce), order=-2)
        with gui.add_folder("Access", order=-1):
            role = gui.add_markdown(f"role: **viewer** ({client.client_id})")
            key = gui.add_text("Access key", "", visible=station.access.needs_key)
            reply = gui.add_markdown("", order=None)
            self._replies[client.client_id] = reply
            for name in ("viewer", "operator", "engineer"):
                button = gui.add_button(f"Role {name}")

                def login(_: viser.GuiEvent[Any], name: str = name) -> None:
                    answer = station.login(client.client_id, name, str(key.value))
                    if answer.accepted:
                        role.content = f"role: **{name}** ({client.client_id})"
                    reply.content = ("" if answer.accepted else "**refused**: ") + html.escape(answer.reason)

                button.on_click(login)
            release = gui.add_button("Release motion")

            @release.on_click
            def _(_: viser.GuiEvent[Any]) -> None:
                answer = station.release_motion(client.client_id)
                reply.content = html.escape(answer.reason)

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        self._replies.pop(client.client_id, None)
        if self.channel is not None:
            self.channel.forget(client.client_id)
        self.station.disconnect(client.client_id)

    # -- the publisher ------------------------------------------------------------------

    def start(self) -> None:
        """Start drawing, and the pages' jog channel (StationConfig.jog_port)."""
        port = self.station.config.jog_port
        if self.channel is None and port is not None:
            channel = JogChannel(
                self.station, host=self.station.config.host, port=port,
                on_refused=lambda client_id, reply: self._reply(client_id, reply, "jog"),
                on_changed=lambda client_id, labels: self.jog_changed(),
            )  # fmt: skip
            channel.start()
            self.channel = channel
        if self._thread is None:
            self.started_at = time.monotonic()
            self._thread = threading.Thread(target=self._publish, name="sprayarm-page", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """Stop drawing and close the jog channel (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        if self.channel is not None:
            self.channel.stop()

    def jog_changed(self) -> None:
        """A page's keys held changed (its jog channel took it): the first tick with the
        new jog sample is drawn at once (module docstring)."""
        self._jog_changed_at = time.monotonic()
        self._jog_changed.set()

    def _publish(self) -> None:
        period = 1.0 / SCENE_HZ
        next_at = time.monotonic()
        while not self._stop.is_set():
            next_at += period
            try:
                self._publish_once(time.monotonic())
                next_at = self._watch(next_at, period)
            except Exception as err:  # a failed update is retried by the next one
                self.publish_errors += 1
                self.last_publish_error = repr(err)
            delay = next_at - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            else:
                next_at = time.monotonic()

    def _moved(self, frame: Frame) -> bool:
        """The frame shows the arm other than the scene does (or the pump changed)."""
        drawn = self._drawn
        return (
            drawn is None
            or drawn.unit.pump_on != frame.unit.pump_on
            or not np.allclose(drawn.telemetry.q, frame.telemetry.q, rtol=0.0, atol=STILL)
        )

    def _watch(self, next_at: float, period: float) -> float:
        """Until POLL_S before next_at [monotonic s]: while the arm rests or the keys
        changed, look every POLL_S for a frame to draw at once (_draw_first), else sleep
        until the keys change. The time of the next period, a period after a frame drawn
        here."""
        while not self._stop.is_set():
            left = next_at - POLL_S - time.monotonic()
            if left <= 0:
                break
            if not self._resting and not self._jog_changed.is_set():
                self._jog_changed.wait(left)
                continue
            self._stop.wait(min(POLL_S, left))
            if self._draw_first():
                next_at = time.monotonic() + period
        return next_at

    def _draw_first(self) -> bool:
        """Draw the newest frame if it is the first with a changed jog sample after
        jog_changed (for JOG_WAIT_S), or the arm moved since the drawn frame while at
        rest; True when drawn."""
        frame = self.station.frame
        if frame is None or self.view.arm is None or frame.k == self.last_frame_k:
            return False
        if self._jog_changed.is_set():
            if self._shown_jog is None or not np.array_equal(frame.jog, self._shown_jog):
                self._draw(frame)
                self._drawn, self._resting = frame, False
                return True
            if time.monotonic() - self._jog_changed_at > JOG_WAIT_S:
                self._jog_changed.clear()  # a change no tick shows
        if not self._resting or not self._moved(frame):
            return False
        self._draw(frame)
        self._drawn, self._resting = frame, False
        return True

    def _publish_once(self, now: float) -> None:
        frame = self.station.frame
        if frame is None:
            self._status.content = self._starting_text()
            return
        if self.view.arm is None:
            self._build_arm()
            self._refresh_parameters()
        if frame.k != self.last_frame_k:
            self._remember(frame)
            self._resting = not self._moved(frame)
            if not self._resting:
                self._draw(frame)  # an arm at rest is not drawn again
                self._drawn = frame
        lamps = lamps_html(frame.unit.lamps, frame.unit.fault)
        if lamps != self._lamps_shown:
            self._lamps_shown = lamps
            self._lamps.content = lamps
            for mode, button in self._mode_buttons.items():
                button.color = "green" if f"mode_{mode}" in frame.unit.lamps else None
        self.station.training_step(frame)
        if now - self._last_status >= 0.25:
            self._last_status = now
            self._status.content = self._status_text(frame)
            self._show_training(frame)
        if now - self._last_plot >= 1.0 / PLOT_HZ:
            self._last_plot = now
            self._plot()
        layer = self.station.layer
        if layer is not None and self.station.layers != self._layers_shown:
            self._layers_shown = self.station.layers
            with self.server.atomic():
                self.view.show_layer(layer.faces, layer.thickness_m, layer.target_m)
        scan = self.station.scan
        if scan is not None and self.station.scans != self._scans_shown:
            self._scans_shown = self.station.scans
            with self.server.atomic():
                self.view.show_scan(scan.points, scan.vertices, scan.faces)
        if self.station.protocol_count != self._table_count:
            self._table_count = self.station.protocol_count
            self._table.content = self._table_text()

    def _show_training(self, frame: Frame) -> None:
        run = self.station.training
        self.view.show_target(None if run is None else run.target_m)
        lines = []
        if isinstance(run, SprayRun):
            coverage, over = run.figures(self.station.layer_cells())
            elapsed = frame.telemetry.t_s - run.start_s
            lines.append(
                f"**{run.exercise.name}** by {html.escape(run.who)}: {100 * coverage:.0f} % of the patch"
                f" within +-15 % of {run.target_layer_m * 1e3:.0f} mm, {100 * over:.0f} % above,"
                f" {elapsed:.0f} of {run.exercise.time_limit_s:.0f} s\n"
            )
        elif run is not None:
            distance = float(np.linalg.norm(frame.telemetry.x[:3] - run.target_m))
            elapsed = frame.telemetry.t_s - run.start_s
            lines.append(
                f"**{run.exercise.name}** by {html.escape(run.who)}: {distance * 1e3:.0f} mm to the target,"
                f" {elapsed:.0f} of {run.exercise.time_limit_s:.0f} s\n"
            )
        if self.station.attempts:
            lines.append("| exercise | who | result | points | time [s] |\n|---|---|---|---|---|")
            lines += [
                f"| {a.exercise} | {html.escape(a.who)} | {html.escape(a.reason)} | {a.points:.0f}"
                f" | {a.time_s:.1f} |"
                for a in reversed(self.station.attempts[-10:])
            ]
        text = "\n".join(lines) or "no attempt yet"
        if text != self._training_text:
            self._training.content = self._training_text = text

    def _starting_text(self) -> str:
        waited = time.monotonic() - self.station.started_at
        return f"**sprayarm station**: {html.escape(self.station.status)} ({waited:.0f} s)"

    def _status_text(self, frame: Frame) -> str:
        unit, telemetry = frame.unit, frame.telemetry
        x = telemetry.x
        return (
            f"**sprayarm station** t = {telemetry.t_s:.1f} s, mode **{unit.mode}** ({unit.state}),"
            f" motion held by **{html.escape(self.station.access.holder_text())}**  \n"
            f"nozzle x {x[0]:.3f} m, y {x[1]:.3f} m, z {x[2]:.3f} m;"
            f" tick {frame.k} (late by {frame.lateness_s * 1e6:.0f} us); machine {html.escape(self._machine)}"
        )

    def _remember(self, frame: Frame) -> None:
        """One row of the plots' history (a ring of PLOT_WINDOW_S at PLOT_SAMPLE_HZ of the
        controller's clock)."""
        telemetry = frame.telemetry
        n = telemetry.q.shape[0]
        if self._ring is None or self._ring.shape[1] != 4 + n:
            self._ring, self._rows = np.full((int(PLOT_WINDOW_S * PLOT_SAMPLE_HZ), 4 + n), np.nan), 0
        size = self._ring.shape[0]
        if self._rows and telemetry.t_s < self._ring[(self._rows - 1) % size, 0] + 1.0 / PLOT_SAMPLE_HZ:
            return
        row = self._ring[self._rows % size]
        row[0], row[1] = telemetry.t_s, float(np.sum(np.abs(telemetry.flows_m3s))) * M3S_TO_LPM
        row[2], row[3], row[4:] = telemetry.tracking_error_m * 1e3, telemetry.limited_by, telemetry.q
        self._rows += 1

    def _plot(self) -> None:
        ring = self._ring
        link = self.station.link
        if ring is None or link is None or not self._rows:
            return
        size = ring.shape[0]
        rows = ring[: self._rows] if self._rows <= size else np.roll(ring, -(self._rows % size), axis=0)
        t = rows[:, 0]
        limit_lpm = float(link.parameters["pump_limit_m3s"]) * M3S_TO_LPM  # type: ignore[arg-type]
        self._plot_joints.data = (t, *rows[:, 4:].T)
        self._plot_flows.data = (t, rows[:, 1], np.full_like(t, limit_lpm))
        self._plot_error.data = (t, rows[:, 2])
        limited = int(rows[-1, 3]) if np.isfinite(rows[-1, 3]) else -1
        names = link.robot.joint_names
        text = "none" if limited < 0 else ("the pump" if limited >= len(names) else names[limited])
        self._limiting.content = f"limiting: **{text}**"

    def _table_text(self) -> str:
        lines = self.station.protocol_lines(TABLE_LINES)
        rows = [
            f"| {line.t_s:.3f} | {line.kind} | {html.escape(line.who)} | {html.escape(line.detail)[:90]} |"
            for line in reversed(lines)
        ]
        head = f"{self.station.protocol_count} events, newest first\n\n"
        return head + "| t [s] | kind | who | detail |\n|---|---|---|---|\n" + "\n".join(rows)

    def _refresh_parameters(self) -> None:
        link = self.station.link
        if link is None:
            return
        rows = [
            f"| {r.name} | {r.value} | {r.unit or '-'} | {html.escape(r.range)} | {r.role} |"
            for r in link.parameter_rows()
        ]
        head = "| parameter | value | unit | range | role |\n|---|---|---|---|---|\n"
        self._parameter_table.content = head + "\n".join(rows)


#: The layer's file formats of the export buttons (sprayarm.io.pointcloud).
LAYER_FORMATS = ("las", "ply")


def layer_file(mesh: WallMesh, faces: Any, thickness_m: Any, fmt: str) -> bytes:
    """The sprayed layer as a point-cloud file: a point at the centre of every sprayed
    triangle of the wall mesh with its thickness (LAS 1.4 with its coordinate system in
    WKT, or PLY: sprayarm.io.pointcloud)."""
    if fmt not in LAYER_FORMATS:
        raise InputError(f"format {fmt!r} is not valid; expected one of {', '.join(LAYER_FORMATS)}")
    corners = mesh.vertices[mesh.faces[np.asarray(faces, dtype=np.int64)]]
    cloud = PointCloud(corners.mean(axis=1), thickness_m=np.asarray(thickness_m, dtype=np.float64))
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"layer.{fmt}"
        (write_las if fmt == "las" else write_ply)(path, cloud)
        return path.read_bytes()


def export_zip(database: Path, fmt: str) -> bytes:
    """The protocol's tables (runtime.protocol.export) as one zip file."""
    with tempfile.TemporaryDirectory() as folder:
        reader = ProtocolReader(database)
        try:
            paths = export(reader, folder, fmt=fmt)
        finally:
            reader.close()
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
            for path in paths.values():
                archive.write(path, Path(path).name)
    return buffer.getvalue()


def _parameter_names() -> list[str]:
    from sprayarm.runtime.parameters import PARAMETERS

    return list(PARAMETERS)


_PALETTE = ("#e03131", "#f08c00", "#2f9e44", "#1c7ed6", "#7048e8", "#c2255c", "#0c8599", "#5c940d")
