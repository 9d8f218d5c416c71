"""A recorded space-mouse stream as scenario input.

The CSV holds what the control unit received: the receiver's time of each sample and the
six normalised deflections,

    time_s,vx,vy,vz,wx,wy,wz
    0.000,0,0,0,0,0,0
    0.020,0.5,0,0,0,0,0

At every control tick the newest sample is taken through the command watchdog (a sample
older than its timeout means a controlled stop, never a repeat of the last command) and
the Cartesian mode (deadband, scaling, TCP cap, vehicle or nozzle frame, roll ignored; a
sample with NaN, inf or a value outside [-1, 1] is rejected whole: hold). Integrating the
resulting task velocity from the start pose gives the path the operator commanded, which
the closed loop then follows like a programmed path, slowed by the saturation where the
arm cannot keep up.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from sprayarm.control import CartesianConfig, CartesianMode, CommandWatchdog, Frame
from sprayarm.io.streams import Stream
from sprayarm.plan.paths import MAX_ACCELERATION_M_S2, PathTable, path_table_from

FloatArray = NDArray[np.float64]


def stream_path(
    stream: Stream,
    start: FloatArray,
    *,
    frame: Frame = Frame.VEHICLE,
    config: CartesianConfig | None = None,
    timeout_s: float = 0.1,
    dt: float = 1e-3,
    max_acceleration: float = MAX_ACCELERATION_M_S2,
    max_angular_acceleration: float = 1.0,
) -> tuple[PathTable, dict[str, int]]:
    """The commanded path from `start` (5,), and counts of rejected and stale ticks.

    The task velocity is rate limited to max_acceleration [m/s^2] (position) and
    max_angular_acceleration [rad/s^2] (angles), as a controller smooths an operator's
    steps; a stale or rejected command ramps to zero at the same rate (controlled stop)."""
    mode = CartesianMode(config or CartesianConfig())
    watchdog: CommandWatchdog[FloatArray] = CommandWatchdog(timeout_s)
    end = float(stream.time_s[-1])
    ticks = max(2, math.floor((end - float(stream.time_s[0])) / dt) + 1)
    x = np.array(start, dtype=np.float64)
    points = np.empty((ticks, 5))
    counts = {"ticks": ticks, "rejected": 0, "stale": 0}
    sample = 0
    xdot = np.zeros(5)
    limit = np.array([max_acceleration] * 3 + [max_angular_acceleration] * 2) * dt
    for k in range(ticks):
        now = float(stream.time_s[0]) + k * dt
        while sample < len(stream.time_s) and stream.time_s[sample] <= now + 1e-12:
            watchdog.feed(stream.deflections[sample], float(stream.time_s[sample]))
            sample += 1
        points[k] = x
        state = watchdog.check(now)
        wanted = np.zeros(5)
        if not state.fresh or state.command is None:
            counts["stale"] += 1
        else:
            result = mode.step(state.command, x, frame=frame)
            if result.rejected:
                counts["rejected"] += 1
            else:
                wanted = np.asarray(result.xdot)
        xdot = xdot + np.clip(wanted - xdot, -limit, limit)
        x = x + dt * xdot
    description = (
        f"space-mouse stream {Path(stream.source).name}: {counts['rejected']} ticks rejected,"
        f" {counts['stale']} stale"
    )
    return path_table_from(points, (ticks - 1) * dt, description), counts
