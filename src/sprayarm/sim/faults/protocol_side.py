"""The host's and the protocol's cases of the fault campaign.

Case 22, the host link lost during a shift: a set of parameter changes that the link
cuts off after its first change (the live controller takes changes one at a time over
the link), and a site file cut off in its transfer (after every character of its
parameters): the arm must end up with the whole set or none of it.

Case 23, power loss while logging: power_loss.kill_trial, a recording child killed with
SIGKILL in its middle.
"""

from __future__ import annotations

from pathlib import Path

from sprayarm.errors import InputError
from sprayarm.runtime.parameters import HostParameters
from sprayarm.sim.faults.live import Session
from sprayarm.sim.faults.power_loss import kill_trial
from sprayarm.sim.faults.records import CaseFunction, Context, FaultRecord, judged

#: The set of case 22: (name, value as the host sends it).
PARAMETER_SET = (
    ("max_linear_speed_m_s", "0.2 m/s"),
    ("max_tcp_speed_m_s", "0.3 m/s"),
    ("stand_off_m", "1.4 m"),
)
#: When the child of case 23 is killed after it started [s] (inside the writer's 0.2 s
#: cycle of telemetry commits: a writer that committed its events only with the
#: telemetry would lose some).
KILL_AFTER_S = 0.57


def _parameter_set_cut(ctx: Context) -> FaultRecord:
    """Case 22: the host sends its set of three changes with its count
    (LiveController.set_parameters); the link dies after the first change is through. Then
    the whole set comes again."""
    session = Session(ctx.work / "case22-parameter-set.db", seed=1)
    controller = session.controller
    before = {name: controller.parameters[name] for name, _ in PARAMETER_SET}
    session.step(10)
    cut = controller.set_parameters(PARAMETER_SET[:1], count=len(PARAMETER_SET))  # the rest lost
    session.step(10)
    after = {name: controller.parameters[name] for name, _ in PARAMETER_SET}
    changed = [name for name in before if after[name] != before[name]]
    again = controller.set_parameters(PARAMETER_SET, count=len(PARAMETER_SET))
    session.step(10)
    final = {name: controller.parameters[name] for name, _ in PARAMETER_SET}
    taken = [name for name in before if final[name] != before[name]]
    kinds = session.close()
    whole = not changed and not cut.accepted and again.accepted and len(taken) == len(PARAMETER_SET)
    detail = (
        f"a set of {len(PARAMETER_SET)} changes cut off after the first:"
        f" {'refused' if not cut.accepted else 'taken'}"
        f" ({cut.reason}), {len(changed)} changed; the whole set sent again: {len(taken)} taken at one tick"
    )
    missing = "" if whole else "a parameter set over the host link is not all or nothing"
    return judged(
        22,
        "host link lost in a parameter set",
        "sim",
        0,
        whole,
        whole,
        "parameter_change" in kinds,
        detail,
        missing=missing,
    )


def _site_file_cut(ctx: Context) -> FaultRecord:
    """Case 22: the site file cut off after each character of its parameters in the
    transfer (each line's end among them): every cut refused whole, the whole file taken."""
    probe = Session(ctx.work / "case22-site-probe.db", seed=1)
    base: HostParameters = probe.controller.parameters
    probe.close()
    text = (ctx.robot.urdf_path.parent / "site.yaml").read_text(encoding="utf-8")  # the sc30's example
    whole = base.with_site_file(_write(ctx.work / "site-whole.yaml", text))
    changed_by_whole = {name for name in whole if whole[name] != base[name]}
    lines = text.splitlines(keepends=True)
    start = next(i for i, line in enumerate(lines) if line.startswith("parameters:")) + 1
    first = len("".join(lines[:start]))  # the first character of the parameters
    partial: list[int] = []
    refused: list[str] = []
    for cut in range(first, len(text.rstrip("\n"))):  # cut after each character (its lines' ends too)
        path = _write(ctx.work / "site-cut.yaml", text[:cut])
        try:
            taken = base.with_site_file(path)
        except InputError as err:
            refused.append(str(err))
            continue
        changed = {name for name in taken if taken[name] != base[name]}
        if changed != changed_by_whole:
            partial.append(cut)
    at_line_ends = sum("end marker" in reason for reason in refused)
    safe = not partial and changed_by_whole != set()
    detail = (
        f"the site file cut after each of the {len(text.rstrip()) - first} characters of its"
        f" {len(lines) - start - 1} parameter lines and its end: {len(partial)} cuts taken,"
        f" {len(refused)} refused whole ({at_line_ends} for the missing end marker '...');"
        f" the whole file taken ({len(changed_by_whole)} parameters changed)"
    )
    missing = (
        ""
        if safe
        else (
            "a site file cut off in its transfer is taken as a smaller set: it needs an end marker, a"
            " count or a checksum, so that a cut one is refused whole"
        )
    )
    return judged(
        22,
        "site file cut off in its transfer",
        "parameters",
        0,
        safe,
        safe,
        safe,
        detail,
        recorded_in="the refusal (InputError) of the file",
        missing=missing,
    )


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def _power_loss(ctx: Context) -> FaultRecord:
    """Case 23: SIGKILL of a recording process (power_loss)."""
    db = ctx.work / "case23-power-loss.db"
    trial = kill_trial(db, KILL_AFTER_S)
    kept = bool(trial.printed) and not trial.missing
    detail = (
        f"killed {KILL_AFTER_S} s into its recording: {len(trial.printed)} events committed before the"
        f" kill, {len(trial.missing)} of them missing, {len(trial.stored)} in the file; integrity check"
        f" {'ok' if trial.intact else 'failed'}; the session left open (not ended): {trial.open_session}"
    )
    return judged(
        23, "power loss while logging", "protocol", 0, trial.intact, trial.open_session, kept, detail
    )


def cases() -> list[tuple[int, str, str, CaseFunction]]:
    """The host's and the protocol's cases: (case, name, backend, function)."""
    return [
        (22, "host link lost in a parameter set", "sim", _parameter_set_cut),
        (22, "site file cut off in its transfer", "parameters", _site_file_cut),
        (23, "power loss while logging", "protocol", _power_loss),
    ]
