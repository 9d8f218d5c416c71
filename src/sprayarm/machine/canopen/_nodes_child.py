"""The simulated nodes' own process (nodes_process.NodesProcess starts it):
`python -m sprayarm.machine.canopen._nodes_child BUS_FD CONTROL_FD PLANT_FD`.

BUS_FD is this process's end of the pipe bus (pipe_bus.PipeBus), CONTROL_FD a stream
socket carrying pickled requests and replies (multiprocessing.connection framing),
PLANT_FD a shared memory file (memfd) of 4 x n float64 that holds the plant's state (q,
qdot, spool, flows: kernels.PlantState) in place, so that the controller reads the truth
behind the encoders without a message.

The control channel, in order: the configuration (a dict, below) -> ("ready", None) or
("error", text); then requests ("start",), ("call", method, args), ("stop",), each
answered ("ok", result) or ("error", text). At ("stop",) or at the end of the control
channel (the controller's process ended or was killed: the kernel closes its ends) the
nodes stop, the bus log is written to its end and the process exits. SIGINT is ignored:
a Ctrl-C in a terminal reaches the whole process group, and the controller, not this
process, ends the session (it shuts the valves first).

The bus log (`can_log`): every frame this end sends and receives is appended to the pipe
bus's tap and written by can.Logger from the nodes' thread after each SYNC's answers
(while the controller computes its tick), so that no thread of its own competes with
the nodes for this process's interpreter.
"""

from __future__ import annotations

import contextlib
import mmap
import signal
import socket
import sys
from collections import deque
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import can
import numpy as np

from sprayarm.errors import InputError
from sprayarm.machine.canopen.nodes import SimulatedNodes
from sprayarm.machine.canopen.pipe_bus import PipeBus
from sprayarm.machine.kernels import PlantState

#: the SimulatedNodes methods the controller's process may call (fault injection, states)
CALLS = frozenset(
    {
        "stop_heartbeat", "mute", "drop_rpdos", "valve_fault", "clear_valve_fault", "freeze_encoder",
        "jump_encoder", "restore_encoder", "stick_joint", "free_joint", "set_pump_flow", "encoder_alarm",
        "valve_state",
    }
)  # fmt: skip


class _Log:
    """can.Logger fed from the pipe bus's tap."""

    def __init__(self, path: Path) -> None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self.logger = can.Logger(str(path))
        except (OSError, ValueError) as err:
            raise InputError(f"can_log: {str(path)!r}: cannot write it: {err}") from err
        self.tap: deque[can.Message] = deque()
        self.frames = 0

    def flush(self, _sync: int = 0) -> None:
        tap, logger = self.tap, self.logger
        while tap:
            logger(tap.popleft())
            self.frames += 1

    def close(self) -> None:
        self.flush()
        self.logger.stop()


def _plant_in(memory: mmap.mmap, plant: PlantState) -> PlantState:
    """The plant's arrays moved into the shared memory (4 x n float64), values kept."""
    rows = np.frombuffer(memory, dtype=np.float64).reshape(4, -1)
    for row, values in zip(rows, plant, strict=True):
        row[:] = values
    return PlantState(rows[0], rows[1], rows[2], rows[3])


def _build(config: dict[str, Any], bus_fd: int, plant_fd: int) -> tuple[SimulatedNodes, _Log | None]:
    log = _Log(Path(config["can_log"])) if config.get("can_log") is not None else None
    # the nodes never wait for room (a frame the master cannot take is a send error, as a
    # node's full transmit queue): a waiting nodes' thread would stop serving the master's frames
    tap = log.tap if log is not None else None
    bus = PipeBus(socket.socket(fileno=bus_fd), channel="nodes", send_timeout_s=0.0, tap=tap)
    try:
        nodes = SimulatedNodes(
            config["hydraulics"], config["q0"], dt=config["dt"], substeps=config["substeps"],
            seed=config["seed"], valve_eds=config["valve_eds"], encoder_eds=config["encoder_eds"],
            pump_eds=config["pump_eds"], faults=config["faults"],
            realtime_priority=config["realtime_priority"], bus=bus,
        )  # fmt: skip
    except BaseException:
        bus.shutdown()
        if log is not None:
            log.close()
        raise
    size = 4 * nodes.n * 8
    memory = mmap.mmap(plant_fd, size)
    nodes.plant = _plant_in(memory, nodes.plant)
    if log is not None:
        nodes.add_sync_callback(log.flush)
    return nodes, log


def _serve(control: Connection, nodes: SimulatedNodes) -> bool:
    """Answer the controller's requests until ("stop",) (True) or the end of the channel
    (False: the controller's process is gone)."""
    while True:
        try:
            request = control.recv()
        except (EOFError, OSError):
            return False
        kind = request[0]
        if kind == "stop":
            return True
        try:
            if kind == "start":
                nodes.start()
                result: Any = None
            elif kind == "call" and request[1] in CALLS:
                result = getattr(nodes, request[1])(*request[2])
            else:
                raise InputError(
                    f"request {request!r} is not valid; valid: start, stop, call of {sorted(CALLS)}"
                )
        except (InputError, IndexError, ValueError) as err:
            control.send(("error", f"{type(err).__name__}: {err}"))
            continue
        control.send(("ok", result))


def main(argv: list[str]) -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    bus_fd, control_fd, plant_fd = (int(value) for value in argv)
    control = Connection(control_fd)
    try:
        config = control.recv()
        nodes, log = _build(config, bus_fd, plant_fd)
    except InputError as err:
        control.send(("error", str(err)))
        return 2
    except BaseException as err:  # a defect: said to the controller, then the exit status
        control.send(("error", f"{type(err).__name__}: {err}"))
        return 1
    control.send(("ready", None))
    stopping = False
    try:
        stopping = _serve(control, nodes)
    finally:
        nodes.wait_closed(1.0)  # the master's last frames are served once it closed its end
        nodes.stop()
        if log is not None:
            log.close()
    if stopping:
        with contextlib.suppress(OSError):
            control.send(("ok", {"syncs": nodes.sync_count, "send_errors": nodes.send_errors}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
