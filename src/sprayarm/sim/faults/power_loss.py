"""Case 23, power loss while logging: a child process records into a protocol (an event
every millisecond, a telemetry row every ten) and is killed with SIGKILL together with
the protocol writer's own process (the child's process group: a power cut ends both), the
nearest a test gets to pulling the plug; the file must pass SQLite's integrity check and
hold every event committed before the kill.

The child prints "started", then the sequence number of each event once `event()` has
returned and PRINT_AFTER_S has passed (the writer commits an event within 50 ms of its
arrival), one a line, flushed: a number printed is an event committed.

    python -m sprayarm.sim.faults.power_loss DB
"""

from __future__ import annotations

import collections
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from sprayarm.errors import SprayarmError
from sprayarm.runtime.protocol import ProtocolReader, ProtocolWriter, SessionInfo, TelemetryRow

PERIOD_S = 0.001  # one event a period
TELEMETRY_EVERY = 10  # one telemetry row every 10 events
PRINT_AFTER_S = 0.060  # an event's number is printed this long after event() returned
JOINTS = ("boom_swing", "boom_lift", "boom_tilt", "boom_extension", "nozzle_swing", "nozzle_tilt")
UNITS = ("rad", "rad", "rad", "m", "rad", "rad")


class KillTrial:
    """What one kill left: the numbers printed (committed) before it, those stored in
    the file, whether SQLite's integrity check passed and the session stayed open."""

    def __init__(self, printed: list[int], stored: set[int], intact: bool, open_session: bool) -> None:
        self.printed, self.stored, self.intact, self.open_session = printed, stored, intact, open_session

    @property
    def missing(self) -> list[int]:
        """Events printed as committed but not in the file."""
        return sorted(set(self.printed) - self.stored)


def write_until_killed(path: str) -> None:
    """The child: record into the protocol at `path` until killed (module docstring)."""
    info = SessionInfo(
        machine="sim", robot="kill test", period_s=PERIOD_S, seed=1, joint_names=JOINTS, joint_units=UNITS
    )
    writer = ProtocolWriter(path, session=info)
    q = np.zeros(len(JOINTS))
    pending: collections.deque[tuple[float, int]] = collections.deque()
    print("started", flush=True)
    start = time.monotonic()
    sequence = 0
    while True:
        sequence += 1
        t_s = time.monotonic() - start
        writer.event(t_s, "button", who="script", detail="kill test", seq=sequence)
        pending.append((time.monotonic() + PRINT_AFTER_S, sequence))
        if sequence % TELEMETRY_EVERY == 0:
            q[:] = 1e-3 * sequence
            writer.telemetry(
                TelemetryRow(
                    t_s=t_s,
                    mode="manual",
                    q=q,
                    q_set=q,
                    valve_command=np.zeros(len(JOINTS)),
                    flow_lpm=np.zeros(len(JOINTS)),
                    pump_demand_lpm=0.0,
                    tracking_error_m=0.0,
                    angle_error_rad=0.0,
                    limited_by=-1,
                )
            )
        now = time.monotonic()
        due = []
        while pending and pending[0][0] <= now:
            due.append(f"{pending.popleft()[1]}\n")
        if due:
            sys.stdout.write("".join(due))
            sys.stdout.flush()
        time.sleep(max(0.0, start + sequence * PERIOD_S - time.monotonic()))


def kill_trial(db: Path, delay_s: float, *, writer_too: bool = True) -> KillTrial:
    """Start the child on `db`, SIGKILL it `delay_s` [s] after it started (with the
    writer's process: writer_too; else the child alone, as `kill -9` of the controller),
    and read what the file holds (read-only, before anything recovers its write-ahead log;
    a writer's process left alive has ended by then)."""
    source = str(Path(__file__).resolve().parents[3])  # the sprayarm package's folder
    path = os.environ.get("PYTHONPATH", "")
    env = {**os.environ, "PYTHONPATH": source + (os.pathsep + path if path else "")}
    child = subprocess.Popen(
        [sys.executable, "-m", "sprayarm.sim.faults.power_loss", str(db)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,  # its own process group: the child and the writer's process
    )
    try:
        _started(child)
        time.sleep(delay_s)
        if writer_too:
            os.killpg(child.pid, signal.SIGKILL)
        else:
            os.kill(child.pid, signal.SIGKILL)
        out, _ = child.communicate(timeout=30)
        if not writer_too:
            _wait_for_group(child.pid)
    finally:
        if child.poll() is None:
            child.kill()
            child.communicate()
    if child.returncode != -signal.SIGKILL:
        raise SprayarmError(f"power-loss writer: ended with {child.returncode}, not by SIGKILL")
    complete = out[: out.rfind("\n") + 1]  # a line cut by the kill does not count
    printed = [int(line) for line in complete.splitlines()]
    with ProtocolReader(db) as reader:
        sessions = reader.sessions()
        stored = {int(e.data["seq"]) for e in reader.events(sessions[-1].id, "button")}
        open_session = sessions[-1].ended_t_s is None
    with sqlite3.connect(db) as plain:
        intact = plain.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
    return KillTrial(printed, stored, intact, open_session)


def _wait_for_group(group: int, timeout_s: float = 30.0) -> None:
    """Until no process of the process group is left (the writer's process ends once its
    pipe is closed and what it was handed is committed)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            os.killpg(group, 0)
        except ProcessLookupError:
            return
        time.sleep(0.01)
    raise SprayarmError(f"power-loss writer: its process group {group} still runs after {timeout_s} s")


def _started(child: subprocess.Popen[str]) -> None:
    """The child's first line is "started" (else its error output is raised)."""
    if child.stdout is None:
        raise SprayarmError("power-loss writer: no output pipe")
    first = child.stdout.readline()
    if first != "started\n":
        child.kill()
        _, err = child.communicate()
        raise SprayarmError(f"power-loss writer did not start: {first!r} {err.strip()[-500:]!r}")


if __name__ == "__main__":
    write_until_killed(sys.argv[1])
