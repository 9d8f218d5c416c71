"""The simulated nodes in a process of their own, on a pipe bus to the controller's master.

In the controller's process the nodes' thread (the plant step and every frame's Python:
about 0.3 ms a tick at 500 Hz) and a bus recorder shared the interpreter lock with the
tick: the tick woke on time and then waited about 1 ms for the lock. `NodesProcess` runs
`SimulatedNodes` (and the bus log) in a child process (_nodes_child) and hands the master
its end of the pipe bus (`bus`, pipe_bus.PipeBus):

    controller's process                          nodes' process
    CanopenMachine (master) -- PipeBus ======= PipeBus -- SimulatedNodes (+ can.Logger)
      LiveController reads `plant` <-- shared memory (memfd) <-- the plant's state in place
      fault injection, stop  -- control socket (pickled requests) -->

The pair of sockets and the shared memory belong to the two processes alone (no
address, port or name): two sessions on one machine never meet. The child exits when
asked (`stop`) or when the controller's process ends however it ends (its control
socket closes): a killed controller leaves no nodes process behind. The child ignores
SIGINT (the controller ends the session and shuts the valves). The same surface as
SimulatedNodes for the controller and the fault campaign's injections (`stop_heartbeat`,
`mute`, `drop_rpdos`, `valve_fault`, `clear_valve_fault`, `freeze_encoder`,
`jump_encoder`, `restore_encoder`, `encoder_alarm`, `stick_joint`, `free_joint`,
`set_pump_flow`, `valve_state`), each a round trip to the child that returns once done;
not its internals (`valves`, `encoders`, `true_q`, sync callbacks): those need the
nodes in the master's process (CanopenMachine(nodes="thread")).
"""

from __future__ import annotations

import contextlib
import mmap
import os
import socket
import subprocess
import sys
import time
import weakref
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np

from sprayarm.errors import InputError, SprayarmError
from sprayarm.hydraulics import HydraulicParams
from sprayarm.machine.canopen import profiles
from sprayarm.machine.canopen.nodes import NodeFaults, checked_start
from sprayarm.machine.canopen.pipe_bus import PipeBus, socket_pair
from sprayarm.machine.canopen.profiles import ValveState
from sprayarm.machine.kernels import PlantState

#: the child's module (run with -m; not imported here: the package imports this module)
CHILD_MODULE = "sprayarm.machine.canopen._nodes_child"
#: how long the child may take to start: imports and the plant's compiled step (a first
#: run on a fresh machine compiles it) [s]
READY_TIMEOUT_S = 300.0
#: how long a request may take, and the child to exit after a stop [s]
REQUEST_TIMEOUT_S = 10.0


class NodesProcessError(SprayarmError):
    """The nodes' process failed (it died, or did not answer in time)."""


class NodesProcess:
    """SimulatedNodes in a child process (module docstring); the arguments as
    SimulatedNodes' (hydraulics, q0 (n,), dt [s], substeps, seed, the EDS files, faults at
    start-up, realtime_priority of the nodes' thread) and can_log: a file recording the
    bus in the child (can.Logger's formats by extension). Bad input raises InputError
    before the child's nodes are on the bus. `bus` is the master's end of the pipe bus,
    `plant` the plant's state (PlantState of read-only views on the shared memory)."""

    def __init__(
        self,
        hydraulics: HydraulicParams,
        q0: Any,
        *,
        dt: float,
        substeps: int = 4,
        seed: int = 0,
        valve_eds: str | Path | None = None,
        encoder_eds: str | Path | None = None,
        pump_eds: str | Path | None = None,
        faults: NodeFaults | None = None,
        realtime_priority: int | None = None,
        can_log: str | Path | None = None,
    ) -> None:
        self.n = hydraulics.n_joints
        q_start = checked_start(q0, self.n, dt)
        self.closed = False
        master_end, nodes_end = socket_pair()
        control, child_control = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        plant_fd = os.memfd_create("sprayarm-plant")
        try:
            size = 4 * self.n * 8
            os.ftruncate(plant_fd, size)
            self._memory = mmap.mmap(plant_fd, size)
            fds = (nodes_end.fileno(), child_control.fileno(), plant_fd)
            self.process = subprocess.Popen(
                [sys.executable, "-m", CHILD_MODULE, *(str(fd) for fd in fds)],
                pass_fds=fds, stdin=subprocess.DEVNULL, env=_child_environment(),
            )  # fmt: skip
        except BaseException:
            for item in (master_end, control):
                item.close()
            raise
        finally:
            nodes_end.close()
            child_control.close()
            os.close(plant_fd)
        self._control = Connection(control.detach())
        self.bus = PipeBus(master_end, channel=f"nodes-{self.process.pid}")
        self._finalizer = weakref.finalize(self, _abandon, self.process, self._control, self.bus)
        rows = np.frombuffer(self._memory, dtype=np.float64).reshape(4, self.n)
        rows.flags.writeable = False
        self.plant = PlantState(rows[0], rows[1], rows[2], rows[3])
        config = {
            "hydraulics": hydraulics, "q0": q_start, "dt": float(dt), "substeps": int(substeps),
            "seed": seed, "valve_eds": valve_eds, "encoder_eds": encoder_eds, "pump_eds": pump_eds,
            "faults": faults, "realtime_priority": realtime_priority,
            "can_log": None if can_log is None else str(can_log),
        }  # fmt: skip
        try:
            self._control.send(config)
            self._reply("start-up", READY_TIMEOUT_S)
        except BaseException:
            self.stop()
            raise

    @property
    def pid(self) -> int:
        """The child's process id."""
        return self.process.pid

    def _reply(self, what: str, timeout_s: float) -> Any:
        """The child's answer to the last request: its result; InputError for the child's
        refusal, NodesProcessError when it died or did not answer within timeout_s."""
        end = time.monotonic() + timeout_s
        while not self._control.poll(min(0.1, max(end - time.monotonic(), 0.0))):
            if self.process.poll() is not None:
                raise NodesProcessError(
                    f"the nodes' process ended (exit {self.process.returncode}) in {what}"
                )
            if time.monotonic() > end:
                raise NodesProcessError(f"the nodes' process did not answer {what} within {timeout_s:g} s")
        try:
            status, result = self._control.recv()
        except (EOFError, OSError) as err:
            raise NodesProcessError(f"the nodes' process ended in {what}") from err
        if status == "error":
            raise InputError(str(result))
        return result

    def _call(self, method: str, *args: Any) -> Any:
        if self.closed:
            raise NodesProcessError(f"{method}: the nodes' process is stopped")
        try:
            self._control.send(("call", method, args))
        except OSError as err:
            raise NodesProcessError(f"{method}: the nodes' process is gone") from err
        return self._reply(method, REQUEST_TIMEOUT_S)

    def start(self) -> None:
        """Boot every node (boot-up message, PRE-OPERATIONAL, heartbeats) and serve the bus."""
        self._control.send(("start",))
        self._reply("start", REQUEST_TIMEOUT_S)

    def stop(self) -> None:
        """Stop the nodes, close the bus log and end the child (idempotent). The master
        closes its end of the bus first, so that the child serves its last frames."""
        if self.closed:
            return
        self.closed = True
        self._finalizer.detach()
        self.bus.shutdown()
        with contextlib.suppress(OSError, SprayarmError):
            self._control.send(("stop",))
            self._reply("stop", REQUEST_TIMEOUT_S)
        _end(self.process, self._control)
        with contextlib.suppress(BufferError):
            self._memory.close()  # the plant views keep it open while someone holds them

    # -- fault injection (SimulatedNodes' methods, in the child) -----------------------------

    def stop_heartbeat(self, node_id: int) -> None:
        self._call("stop_heartbeat", node_id)

    def mute(self, node_id: int) -> None:
        self._call("mute", node_id)

    def drop_rpdos(self, joint: int) -> None:
        self._call("drop_rpdos", joint)

    def valve_fault(self, joint: int, code: int = profiles.EMCY_DEVICE_HARDWARE) -> None:
        self._call("valve_fault", joint, code)

    def clear_valve_fault(self, joint: int, code: int = profiles.EMCY_DEVICE_HARDWARE) -> None:
        self._call("clear_valve_fault", joint, code)

    def freeze_encoder(self, joint: int) -> None:
        self._call("freeze_encoder", joint)

    def jump_encoder(self, joint: int, counts: int) -> None:
        self._call("jump_encoder", joint, counts)

    def restore_encoder(self, joint: int) -> None:
        self._call("restore_encoder", joint)

    def encoder_alarm(self, joint: int) -> None:
        self._call("encoder_alarm", joint)

    def stick_joint(self, joint: int) -> None:
        self._call("stick_joint", joint)

    def free_joint(self, joint: int) -> None:
        self._call("free_joint", joint)

    def set_pump_flow(self, max_flow_m3s: float) -> None:
        self._call("set_pump_flow", max_flow_m3s)

    def valve_state(self, joint: int) -> ValveState:
        state: ValveState = self._call("valve_state", joint)
        return state


def _child_environment() -> dict[str, str]:
    """The environment with this sprayarm first on the child's path (a source tree run
    without installing it imports the same package); on a first run the child compiles
    what it needs itself, without a compiling process of its own beside it
    (sprayarm._parallel_compile)."""
    env = dict(os.environ, SPRAYARM_PARALLEL_COMPILE="0")
    root = str(Path(__file__).resolve().parents[3])  # .../src: the folder of the package
    env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [env.get("PYTHONPATH")])])
    return env


def _end(process: subprocess.Popen[bytes], control: Connection) -> None:
    """Wait for the child to exit (killed when it does not), close the control socket."""
    control.close()
    try:
        process.wait(timeout=REQUEST_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


def _abandon(process: subprocess.Popen[bytes], control: Connection, bus: PipeBus) -> None:
    """A handle dropped without stop(): close the ends (the child sees them close and exits)."""
    bus.shutdown()
    with contextlib.suppress(OSError):
        control.close()
    with contextlib.suppress(subprocess.TimeoutExpired):
        process.wait(timeout=2.0)
