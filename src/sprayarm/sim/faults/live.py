"""The harness of the controller's cases: a live controller (runtime.controller) stepped
tick by tick as a live session steps it, every event recorded in a protocol as the
session records it (runtime.protocol), the plant's truth kept per tick for the judgement.

`Session.step(ticks, axes=..., levers=...)` sends a sample every SAMPLE_EVERY ticks (a
space mouse at 50 Hz) and ticks; `still`, `moved` and `first_event` judge what happened;
`close()` ends the protocol and returns the kinds of the events it holds, read back.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm.runtime.controller import ControllerEvent, LiveController
from sprayarm.runtime.protocol import ProtocolReader, ProtocolWriter, SessionInfo

FloatArray = NDArray[np.float64]
#: The control period of the controller's cases [s] (the live default).
LIVE_DT = 1e-3
#: A sample every this many ticks (a space mouse reports at 50 to 125 Hz).
SAMPLE_EVERY = 20
#: The nozzle is held when it stays within this distance of where it was [m]: the
#: servo holding the arm on noisy encoders hunts by about 1 mm.
UNMOVED_M = 2e-3
#: Ticks over which a speed is measured.
WINDOW = 50
NEUTRAL = (0.0,) * 6
DEFLECTED = (0.8, 0.0, 0.3, 0.0, 0.0, 0.0)  # along the tunnel and up


class Session:
    """A live controller (options of LiveController) with its protocol at `path`."""

    def __init__(self, path: Path, **options: Any) -> None:
        options.setdefault("period_s", LIVE_DT)
        self.controller = controller = LiveController(**options)
        robot = controller.robot
        units = tuple("m" if p else "rad" for p in robot.prismatic)
        machine = controller.machine.name if controller.machine is not None else "sim"
        info = SessionInfo(
            machine=machine,
            robot=robot.name,
            period_s=controller.dt,
            joint_names=robot.joint_names,
            joint_units=units,
            seed=controller.seed,
        )
        self.path = path
        self.writer = ProtocolWriter(path, session=info)
        controller.add_listener(self._record)
        self._robot = robot
        self.x: list[FloatArray] = []  # the nozzle's true pose after each tick (5,)
        self.q: list[FloatArray] = []  # the plant's joints after each tick (n,)
        self.valves: list[FloatArray] = []  # the valve commands of each tick (n,)
        self.pump: list[bool] = []  # the concrete pump on during each tick
        self.truth: Any = None  # () -> the plant's joints (n,) when a machine backend runs it
        self.recorded: list[Any] = []  # the protocol's events, read back at close()

    @property
    def k(self) -> int:
        return self.controller.k

    def _record(self, event: ControllerEvent) -> None:
        if event.kind == "input":
            self.writer.input(event.t_s, event.tick, event.detail, event.data["values"])
            return
        self.writer.event(
            event.t_s,
            event.kind,
            who=event.who,
            detail=event.detail,
            old_value=event.old_value,
            new_value=event.new_value,
            tick=event.tick,
            **event.data,
        )

    def request(self, *actions: str) -> list[bool]:
        """Buttons, in order; whether each was accepted."""
        return [self.controller.request(action).accepted for action in actions]

    def step(self, ticks: int, *, axes: Any = None, levers: Any = None, every: int = SAMPLE_EVERY) -> None:
        """`ticks` ticks, a sample of `axes` (6,) or `levers` (n,) every `every` ticks."""
        controller = self.controller
        for index in range(ticks):
            if index % every == 0:
                if axes is not None:
                    controller.submit(axes)
                if levers is not None:
                    controller.submit_levers(levers)
            telemetry = controller.tick()
            logs = controller.logs
            q = self.truth() if self.truth is not None else telemetry.q.copy()
            self.q.append(q)
            self.x.append(self._robot.task(q))
            self.valves.append(telemetry.valve_command.copy())
            self.pump.append(bool(logs.arrays.pump_on[logs.row(controller.k - 1)] > 0.5))

    def speed(self, start: int, stop: int | None = None) -> float:
        """The nozzle's largest speed over the ticks start .. stop [m/s] (speeds)."""
        speeds = self.speeds(start, stop)
        return float(speeds.max()) if len(speeds) else 0.0

    def speeds(self, start: int, stop: int | None = None) -> FloatArray:
        """The nozzle's speed over start .. stop [m/s], tick by tick, each over the
        WINDOW ticks that end at it (the servo hunts on the encoders' noise)."""
        x = np.array(self.x[max(start - WINDOW, 0) : stop])
        if len(x) <= WINDOW:
            return np.zeros(0)
        travel = np.linalg.norm(x[WINDOW:, :3] - x[:-WINDOW, :3], axis=1)
        return np.asarray(travel / (WINDOW * self.controller.dt))

    def still(self, start: int, stop: int | None = None) -> bool:
        """The nozzle held over the ticks start .. stop (UNMOVED_M)."""
        return self.moved(start, stop) < UNMOVED_M

    def moved(self, start: int, stop: int | None = None) -> float:
        """How far the nozzle got from where it was at tick `start` [m]; NaN over no
        ticks (neither held nor moved)."""
        x = np.array(self.x[start:stop])
        return float(np.linalg.norm(x[:, :3] - x[0, :3], axis=1).max()) if len(x) else math.nan

    def joints_moved(self, start: int, stop: int | None = None) -> float:
        """How far any joint got from where it was at tick `start` [rad, m]; NaN over no ticks."""
        q = np.array(self.q[start:stop])
        return float(np.abs(q - q[0]).max()) if len(q) else math.nan

    def first_event(self, kinds: tuple[str, ...], since: int) -> ControllerEvent | None:
        """The first event of one of `kinds` at or after tick `since`."""
        for event in self.controller.events:
            if event.kind in kinds and event.tick >= since:
                return event
        return None

    def close(self) -> set[str]:
        """End the protocol; the kinds of the events it holds (read back; the events in
        `recorded`)."""
        self.controller.shutdown()
        self.writer.close(t_s=self.controller.now_s)
        with ProtocolReader(self.path) as reader:
            self.recorded = reader.events()
        return {event.kind for event in self.recorded}
