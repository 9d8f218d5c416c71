"""Record into a protocol until killed: an event every 1 ms, a telemetry row every 10 ms.
Prints "started", then the sequence number of each event once `event()` has returned
and 60 ms have passed (the writer commits an event within 50 ms of its arrival), one a
line, flushed. test_protocol.py kills it with SIGKILL and checks that each number
printed is in the file.

    python kill_writer.py DB
"""

from __future__ import annotations

import collections
import sys
import time

import numpy as np

from sprayarm.runtime.protocol import ProtocolWriter, SessionInfo, TelemetryRow

PERIOD_S = 0.001  # one event a period
TELEMETRY_EVERY = 10  # one telemetry row every 10 events
PRINT_AFTER_S = 0.060  # an event's number is printed this long after event() returned

JOINTS = ("boom_swing", "boom_lift", "boom_tilt", "boom_extension", "nozzle_swing", "nozzle_tilt")
UNITS = ("rad", "rad", "rad", "m", "rad", "rad")


def main(path: str) -> None:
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
            row = TelemetryRow(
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
            writer.telemetry(row)
        now = time.monotonic()
        due = []
        while pending and pending[0][0] <= now:
            due.append(f"{pending.popleft()[1]}\n")
        if due:
            sys.stdout.write("".join(due))
            sys.stdout.flush()
        time.sleep(max(0.0, start + sequence * PERIOD_S - time.monotonic()))


if __name__ == "__main__":
    main(sys.argv[1])
