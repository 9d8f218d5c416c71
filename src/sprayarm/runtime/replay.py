"""Replay a recorded session (`sprayarm replay DB --out DIR`): its operator's buttons,
parameter changes and input samples fed back through the controller at the ticks they
arrived, on the session's seed and host parameters, and every recorded telemetry row
compared with the replayed one.

With the simulated machine a session is deterministic (the encoders' noise comes from
the seed, the input is judged on the controller's clock), so the replay reproduces its
telemetry; `max_deviation` is the largest difference of any recorded telemetry value
(joints, setpoints, valve commands, flows, pump demand, errors, the limiting joint).
A session killed in its middle replays up to its last recorded row.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from sprayarm.errors import InputError
from sprayarm.hydraulics import load_hydraulics
from sprayarm.robot import load_robot
from sprayarm.runtime.controller import LiveController
from sprayarm.runtime.measuring import CHECK_SITE, Site
from sprayarm.runtime.parameters import HostParameters
from sprayarm.runtime.protocol import ProtocolReader, Session, TelemetryRecord
from sprayarm.runtime.session import TELEMETRY_EVERY, apply_action, telemetry_row

#: The recorded events that are the operator's (fed back); the others are the outcome.
REPLAYED_KINDS = ("button", "parameter_change", "parameter_refused", "overrun")
_COMPARED: tuple[str, ...] = ("q", "q_set", "valve_command", "flow_lpm", "pump_demand_lpm")
_COMPARED += ("tracking_error_m", "angle_error_rad", "limited_by")


def _session(reader: ProtocolReader, session_id: int | None) -> Session:
    sessions = reader.sessions()
    if not sessions:
        raise InputError(f"{reader.path}: holds no session")
    if session_id is None:
        return sessions[-1]
    for session in sessions:
        if session.id == session_id:
            return session
    raise InputError(f"{reader.path}: no session {session_id}; valid: {[s.id for s in sessions]}")


def replay(database: str | Path, out: str | Path, *, session_id: int | None = None) -> dict[str, Any]:
    """Replay one session (default: the newest) of the protocol `database`; write
    out/summary.json (out is created) and return the summary."""
    with ProtocolReader(database) as reader:
        session = _session(reader, session_id)
        if session.machine != "sim" or session.seed is None:
            raise InputError(
                f"{database}: session {session.id} ran on machine {session.machine!r}"
                f" (seed {session.seed!r}); only a session of the simulated machine with its seed replays"
            )
        events = [e for e in reader.events(session.id) if e.kind in REPLAYED_KINDS and e.who != "unit"]
        inputs = reader.inputs(session.id)
        recorded = reader.telemetry(session.id)
    robot = load_robot()
    if robot.name != session.robot:
        raise InputError(
            f"{database}: session {session.id} ran the robot {session.robot!r}; replays run {robot.name!r}"
        )
    base = HostParameters.from_description(robot, load_hydraulics(robot))
    try:
        parameters = HostParameters(session.parameters, specs=base.specs)
    except InputError as err:
        raise InputError(f"{database}: session {session.id} parameters: {err}") from None
    dt = float(session.period_s)
    site = Site.check_tunnel(robot, seed=int(session.seed)) if session.site == CHECK_SITE else None
    controller = LiveController(
        robot=robot, period_s=dt, seed=int(session.seed), parameters=parameters, site=site
    )
    by_tick = {round(row.t_s / dt): row for row in recorded}
    last = max(by_tick, default=-1)
    ticks = last + 1
    actions = sorted(
        ((int(e.data.get("tick", round(e.t_s / dt))), e.id, e) for e in events), key=lambda a: a[:2]
    )
    samples = sorted(((int(i.tick), i.id, i) for i in inputs), key=lambda a: a[:2])
    a = s = 0
    worst, worst_field, worst_t = 0.0, "", math.nan
    compared = mode_mismatches = fault_mismatches = 0
    for k in range(ticks):
        while a < len(actions) and actions[a][0] <= k:
            event = actions[a][2]
            if event.kind == "button":
                apply_action(controller, "request", event.data.get("action", ""), who=event.who)
            elif event.kind == "overrun":  # a stall of the recorded loop acted on the arm
                if event.data.get("stall"):  # the stall's own deadlines, not those gathered before it
                    controller.report_overrun(int(event.data.get("late", event.data["missed"])))
            else:
                name = event.data.get("name", "")
                controller.set_parameter(name, event.data.get("value"), who=event.who,
                                         role=str(event.data.get("role", "engineer")))  # fmt: skip
            a += 1
        while s < len(samples) and samples[s][0] <= k:
            sample = samples[s][2]
            if sample.device == "levers":
                controller.submit_levers(sample.values)
            else:
                controller.submit(sample.values)
            s += 1
        telemetry = controller.tick()
        if controller.k % TELEMETRY_EVERY != 1 or k not in by_tick:
            continue
        mine, theirs = telemetry_row(telemetry), by_tick[k]
        compared += 1
        mode_mismatches += mine.mode != theirs.mode
        fault_mismatches += mine.fault != theirs.fault
        deviation, name = _deviation(mine, theirs)
        if deviation > worst or math.isnan(deviation):
            worst, worst_field, worst_t = deviation, name, theirs.t_s
    summary = {
        "database": str(database),
        "session": session.id,
        "ticks": ticks,
        "recorded_rows": len(recorded),
        "rows_compared": compared,
        "max_deviation": worst,
        "max_deviation_field": worst_field,
        "max_deviation_t_s": worst_t,
        "mode_mismatches": mode_mismatches,
        "fault_mismatches": fault_mismatches,
        "actions_replayed": len(actions),
        "samples_replayed": len(samples),
        "reproduced": bool(
            compared == len(recorded) and worst <= 1e-9 and not mode_mismatches and not fault_mismatches
        ),
    }
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    clean = {
        key: (None if isinstance(v, float) and not math.isfinite(v) else v) for key, v in summary.items()
    }
    (folder / "summary.json").write_text(json.dumps(clean, indent=2) + "\n", encoding="utf-8")
    return summary


def _deviation(mine: Any, theirs: TelemetryRecord) -> tuple[float, str]:
    """The largest difference of the compared fields, and its field."""
    worst, field = 0.0, ""
    for name in _COMPARED:
        a = np.asarray(getattr(mine, name), dtype=np.float64)
        b = np.asarray(getattr(theirs, name), dtype=np.float64)
        if a.shape != b.shape:
            return math.inf, name
        both_nan = np.isnan(a) & np.isnan(b)
        difference = np.where(both_nan, 0.0, np.abs(a - b))
        value = float(np.max(difference)) if difference.size else 0.0
        if math.isnan(value) or value > worst:
            worst, field = value, name
            if math.isnan(value):
                return math.inf, name
    return worst, field
