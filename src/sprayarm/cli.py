"""The `sprayarm` command.

Every command that writes a folder (`run`, `layer`, `compare`) checks its options, the
output folder and the packages its writers need before any work, and writes through
`sim.outdir.output_folder`: the folder appears whole when the command completes, the
previous one stays as it was until then. Exit codes: EXIT_CODES.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sprayarm import __version__, _warmup

if TYPE_CHECKING:
    from sprayarm.machine import MachineSettings
    from sprayarm.sim.outdir import OutputFolder
    from sprayarm.sim.scenario import Scenario

DONE, INTERNAL_ERROR, BAD_INPUT, REFUSED, STOPPED = 0, 1, 2, 3, 4
_MEANING = {
    DONE: "done",
    INTERNAL_ERROR: "internal error (with a traceback), or the files could not be written",
    BAD_INPUT: "bad input or options: a one-line message on stderr, nothing is written",
    REFUSED: "refused: an area partly beyond the arm's reach, or its plan (the scan and summary.json"
    " are written)",
    STOPPED: "stopped by the supervisor before the end of the path (the files of the run so far are written)",
}
_OUT_KEPT = "--out is left as it was unless the exit code is 0, 3 or 4."


def exit_codes(*codes: int) -> str:
    """The epilog of a command's help: its exit codes."""
    lines = ["exit codes:", *(f"  {code}  {_MEANING[code]}" for code in codes or tuple(_MEANING))]
    return "\n".join(lines)


EXIT_CODES = exit_codes()


def _parser() -> argparse.ArgumentParser:
    formatter = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(
        prog="sprayarm",
        description="control and simulation of shotcrete spraying arms",
        epilog=f"{EXIT_CODES}\n{_OUT_KEPT}",
        formatter_class=formatter,
    )
    parser.add_argument("--version", action="version", version=f"sprayarm {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    def command(name: str, text: str, epilog: str, **options: Any) -> argparse.ArgumentParser:
        return sub.add_parser(
            name, help=text, description=text, epilog=epilog, formatter_class=formatter, **options
        )

    demo = command(
        "demo",
        "demo: the operator station in the browser (http://127.0.0.1:8080): the live controller with the"
        " simulated machine, until Ctrl-C; with --headless a live session on the wall clock with a scripted"
        " operator or an input device, its protocol in SQLite",
        exit_codes(DONE, INTERNAL_ERROR, BAD_INPUT),
    )
    demo.add_argument("--headless", action="store_true", help="a live session without a station")
    demo.add_argument(
        "--kinematics", action="store_true", help="the kinematics demo: a path along a wall, no hydraulics"
    )
    demo.add_argument("--host", default="127.0.0.1", help="the station's address (default 127.0.0.1)")
    demo.add_argument("--port", type=int, default=8080, help="the station's port (default 8080)")
    demo.add_argument("--token", help="the access key; needed to bind any address but 127.0.0.1")
    demo.add_argument(
        "--replay", type=Path, help="a protocol database: the station replays its newest session"
    )
    demo.add_argument(
        "--duration", type=float, default=None,
        help="[s] of the live session (default: the built-in operator's session, 27 s)",
    )  # fmt: skip
    demo.add_argument(
        "--out", type=Path, help="folder for protocol.sqlite and summary.json (with --headless)"
    )
    demo.add_argument(
        "--input", type=Path, help="a recorded stream (CSV) as the operator (default: built in)"
    )
    demo.add_argument(
        "--device",
        help="an input device as the operator: spacemouse, gamepad, keyboard (in the station the jog pad is"
        " then off; spacemouse needs pip install 'sprayarm[devices]')",
    )
    demo.add_argument("--site", type=Path, help="a site file of host parameters (docs/parameters.md)")
    demo.add_argument(
        "--machine",
        choices=("sim", "canopen"),
        help="the machine backend: sim (the plant in process) or canopen (a CAN bus: the virtual one with"
        " simulated nodes, or the site file's machine: section); default: the site file's, else sim",
    )
    demo.add_argument("--can-log", type=Path, help="record the bus traffic (.asc, .blf, .log; canopen)")
    demo.add_argument(
        "--rate",
        type=float,
        help="[Hz] the control rate (default 1000 with sim, 500 on a bus)",
    )
    replay = command(
        "replay",
        "replay a recorded session through the controller and compare it with its telemetry",
        exit_codes(DONE, INTERNAL_ERROR, BAD_INPUT)
        + "\n  3  the replay differs from the recording (summary.json says where)",
    )
    replay.add_argument("database", type=Path, help="a protocol database (protocol.sqlite)")
    replay.add_argument("--out", type=Path, required=True, help="folder for summary.json")
    replay.add_argument("--session", type=int, help="the session's id (default: the newest)")
    # the suite parses its own options and prints its own help (--quick, --json PATH)
    bench = "benchmark suite: kernels against the anchors, one table (--quick, --json PATH)"
    command("bench", bench, "", add_help=False)
    run = command("run", "run a scenario file in the closed loop", f"{EXIT_CODES}\n{_OUT_KEPT}")
    run.add_argument("scenario", type=Path, help="a scenario YAML file (see scenarios/)")
    run.add_argument(
        "--machine",
        choices=("sim", "canopen"),
        help="the machine backend: sim (the plant in process) or canopen (a CAN bus: the virtual one with"
        " simulated nodes, or the --params file's machine: section); default: that file's, else sim",
    )
    run.add_argument("--can-log", type=Path, help="record the bus traffic (.asc, .blf, .log; canopen)")
    run.add_argument(
        "--params",
        type=Path,
        metavar="FILE",
        help="a site file of host parameters for the run, e.g. tune's params.yaml (docs/parameters.md)",
    )
    run.add_argument(
        "--out",
        type=Path,
        required=True,
        help="folder for timeseries, summary.json, report.html (replaced whole when the run completes)",
    )
    run.add_argument(
        "--format",
        choices=("csv", "parquet"),
        default="csv",
        help="time-series format (parquet needs pyarrow: pip install 'sprayarm[parquet]')",
    )
    written = (
        exit_codes(DONE, INTERNAL_ERROR, BAD_INPUT) + "\n--out is left as it was unless the exit code is 0."
    )
    faults = command(
        "faults",
        "the fault campaign of safety.md (the 24 cases) through the controller, the machine backends, the"
        " scanner and the protocol: the safe state, how fast, the protocol",
        exit_codes(DONE, INTERNAL_ERROR, BAD_INPUT)
        + f"\n  {STOPPED}  a case did not pass: faults.md and faults.json are written and say which"
        " and what is missing",
    )
    faults.add_argument("--out", type=Path, required=True, help="folder for faults.md and faults.json")
    layer = command(
        "layer",
        "the layer between two scans of the wall (LAS, PLY or CSV), before and after spraying",
        written,
    )
    layer.add_argument("before", type=Path, help="the scan before spraying")
    layer.add_argument("after", type=Path, help="the scan after spraying")
    layer.add_argument("--stations", required=True, metavar="FROM..TO", help="e.g. '7 m..9 m'")
    layer.add_argument(
        "--angles",
        required=True,
        metavar="FROM..TO",
        help="from the crown towards +y, e.g. '40 deg..80 deg' (negative: --angles='-30 deg..30 deg')",
    )
    layer.add_argument("--target", required=True, help="the nominal layer, e.g. '100 mm'")
    where = layer.add_mutually_exclusive_group(required=True)
    where.add_argument(
        "--profile", help="the tunnel profile (T8.5 ... T14.0): its pole is the axis of the cells"
    )
    where.add_argument(
        "--axis", nargs=2, metavar=("Y", "Z"), help="the axis of the cells, e.g. '0 m' '2.89 m'"
    )
    layer.add_argument("--cell", default="0.1 m", help="cell size along the wall (default 0.1 m)")
    layer.add_argument(
        "--margin",
        default="0 m",
        help="cells also this far around the area (default 0 m); for an area run's own scans its scan"
        " margin (plan.overlap_m + 0.1 m in its summary.json) reproduces the run's layer",
    )
    layer.add_argument(
        "--out", type=Path, required=True, help="folder for summary.json, thickness.* (replaced whole)"
    )
    compare = command(
        "compare", "the redundancy resolutions compared at rising speeds (comparison.md)", written
    )
    compare.add_argument(
        "--out",
        type=Path,
        required=True,
        help="folder for comparison.md and comparison.json (replaced whole)",
    )
    compare.add_argument("--quick", action="store_true", help="three speeds instead of eight")
    compare.add_argument(
        "--scenarios",
        type=Path,
        nargs="+",
        metavar="FILE",
        help="line, arc or raster scenario files instead of the standard suite",
    )
    compare.add_argument(
        "--methods",
        nargs="+",
        metavar="M",
        choices=("constrained", "nullspace", "limits"),
        help="the methods to compare: constrained, nullspace, limits (default: all three)",
    )
    compare.add_argument(
        "--workers",
        type=int,
        default=1,
        metavar="N",
        help="run the runs as Dask tasks on a LocalCluster of N worker processes (default 1: here)",
    )
    compare.add_argument(
        "--scheduler", metavar="ADDRESS", help="run them on an existing Dask cluster, e.g. tcp://host:8786"
    )
    tune = command(
        "tune",
        "tune a method's host parameters (W, k, the gains) with Optuna on training scenarios and report"
        " them on held-out ones against the defaults (docs/tuning.md)",
        exit_codes(DONE, INTERNAL_ERROR, BAD_INPUT) + "\n--out must be a new or empty folder.",
    )
    tune.add_argument("--method", required=True, help="the method to tune: constrained, nullspace, limits")
    tune.add_argument("--trials", type=int, required=True, metavar="N", help="the number of trials")
    tune.add_argument(
        "--out",
        type=Path,
        required=True,
        metavar="DIR",
        help="a new or empty folder for params.yaml, tune.json, report.html and the study's journal",
    )
    tune.add_argument(
        "--scenarios",
        type=Path,
        nargs="+",
        metavar="FILE",
        help="line, arc or raster scenario files to train on (default: crown-arc, tunnel-translation)",
    )
    tune.add_argument(
        "--held-out",
        type=Path,
        nargs="+",
        metavar="FILE",
        help="scenario files to report on (default: side-wall-stroke, wall-raster without --scenarios,"
        " none with it)",
    )
    tune.add_argument("--seed", type=int, default=0, metavar="S", help="the sampler's seed (default 0)")
    tune.add_argument(
        "--workers",
        type=int,
        default=1,
        metavar="N",
        help="run the trials as Dask tasks on a LocalCluster of N worker processes (default 1: here)",
    )
    tune.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run them on an existing Dask cluster whose workers see DIR at the same path",
    )
    protocol = command("protocol", "export the protocol of a live controller (SQLite) as files", written)
    protocol.add_argument("db", type=Path, help="the protocol database")
    protocol.add_argument("--export", choices=("csv", "json"), required=True, help="one file per table")
    protocol.add_argument(
        "--out", type=Path, required=True, help="folder for sessions, events, telemetry (replaced whole)"
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `sprayarm` console command; returns the exit code."""
    parser = _parser()
    args, extra = parser.parse_known_args(argv)
    # the CANopen library logs what the bus backend reports itself (an SDO that timed out
    # and was aborted, a node that never answered): as that backend's error or fault, with
    # the node and the object, and in the bus counts; its own lines would only repeat them
    logging.getLogger("canopen").setLevel(logging.CRITICAL)
    if args.command == "bench":  # the suite parses its own options (--quick, --json, --help)
        from sprayarm.bench import main as bench

        return bench(extra)
    if extra:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    if args.command == "demo":
        if args.headless:
            return _headless(args)
        if args.kinematics:
            from sprayarm.sim.demo import main as demo

            return demo()
        return _station(args)
    if args.command == "replay":
        return _replay(args)
    if args.command == "faults":
        return _guarded("faults", args.out, lambda: _faults(args.out))
    if args.command == "run":
        return _guarded(
            "run",
            args.out,
            lambda: _run(args.scenario, args.out, args.format, args.machine, args.can_log, args.params),
        )
    if args.command == "layer":
        return _guarded("layer", args.out, lambda: _layer(args))
    if args.command == "compare":
        return _guarded(
            "compare",
            args.out,
            lambda: _compare(
                args.out,
                quick=args.quick,
                scenarios=args.scenarios,
                methods=args.methods,
                workers=args.workers,
                scheduler=args.scheduler,
            ),
        )
    if args.command == "protocol":
        return _guarded("protocol", args.out, lambda: _protocol(args))
    if args.command == "tune":
        return _guarded("tune", args.out, lambda: _tune(args))
    return BAD_INPUT  # pragma: no cover


@dataclass
class _Outcome:
    """What a command prints once its folder is in place, and its exit code."""

    code: int = DONE
    out: list[str] = field(default_factory=list)  # lines for stdout
    err: list[str] = field(default_factory=list)  # lines for stderr


def _guarded(command: str, out: Path, body: Callable[[], _Outcome]) -> int:
    """Run a command's body: bad input (SprayarmError) is one line on stderr and exit 2,
    a file that cannot be written one line and exit 1; then its lines and its code."""
    from sprayarm.errors import SprayarmError

    try:
        outcome = body()
    except SprayarmError as err:
        _warmup.finish()
        print(f"sprayarm {command}: {err}", file=sys.stderr)
        return BAD_INPUT
    except OSError as err:
        _warmup.finish()
        print(f"sprayarm {command}: {err}; {out} is left as it was", file=sys.stderr)
        return INTERNAL_ERROR
    _warmup.finish()  # the first run's compile line ended before the results
    for line in outcome.out:
        print(line)
    for line in outcome.err:
        print(line, file=sys.stderr)
    return outcome.code


def _files(folder: OutputFolder, files: dict[str, Path]) -> list[str]:
    return [f"  {kind}: {path}" for kind, path in folder.final_paths(files).items()]


def stopped_message(summary: dict[str, Any]) -> str:
    """'stopped: <fault> at t = ... s (...)' for a run the loop ended before its path did."""
    fault = summary.get("fault") or (summary.get("unit_final") or {}).get("fault") or "by the control unit"
    return (
        f"stopped: {fault} at t = {summary['duration_s']:.2f} s (the loop stopped after"
        f" {summary['path_duration_s']:.1f} s of the {summary['nominal_path_duration_s']:.1f} s path)"
    )


def _machine(name: str | None, site: Path | None) -> MachineSettings:
    """The machine of a command: --machine over the site file's `machine:` section."""
    from sprayarm.machine import settings
    from sprayarm.runtime.parameters import site_machine

    return settings(name, site_machine(site) if site is not None else None)


def _rate(rate: float) -> float:
    """--rate checked [Hz]."""
    from sprayarm.errors import InputError

    if not (math.isfinite(rate) and 10.0 <= rate <= 10_000.0):
        raise InputError(f"--rate: {rate!r} Hz is not valid; expected 10 to 10000 Hz")
    return rate


def _run(
    scenario_path: Path,
    out: Path,
    fmt: str,
    machine: str | None = None,
    can_log: Path | None = None,
    params: Path | None = None,
) -> _Outcome:
    """`sprayarm run`: a programmed path, or an area or automatic run (_run_area)."""
    from sprayarm.errors import InputError
    from sprayarm.sim.budget import check_budget
    from sprayarm.sim.outdir import output_folder
    from sprayarm.sim.output import check_writers, write_run
    from sprayarm.sim.scenario import AreaPath, AutomaticPath, load_scenario

    scenario = load_scenario(scenario_path)
    check_budget(scenario)  # refused before any work when too large
    area = isinstance(scenario.trajectory, AreaPath | AutomaticPath)
    check_writers(fmt=fmt, point_clouds=area)
    chosen = _machine(machine, params)
    if (chosen.on_a_bus or can_log is not None) and area:
        raise InputError(
            "a machine on a bus (--machine canopen, or the site file's machine:) runs programmed and"
            " space-mouse scenarios, not area runs (yet)"
        )
    if can_log is not None and not chosen.on_a_bus:
        raise InputError("--can-log: only a machine on a bus has one (--machine canopen)")
    parameters = None
    if params is not None:
        if area:
            raise InputError("--params: programmed and space-mouse scenarios take it, not area runs (yet)")
        from sprayarm.sim.params_file import run_parameters

        scenario, parameters = run_parameters(scenario, params)  # checked before any work
    with output_folder(out) as folder:
        if area:
            return _run_area(scenario, folder, fmt)
        from sprayarm.sim.run import run_scenario

        result = run_scenario(scenario, machine=chosen, can_log=can_log, parameters=parameters)
        if params is not None and parameters is not None:
            from dataclasses import replace

            from sprayarm.sim.params_file import summary_entries

            result = replace(result, summary={**result.summary, **summary_entries(params, parameters)})
        files = write_run(result, folder.staging, fmt=fmt)
    s = result.figures
    if s is None:  # pragma: no cover - run_scenario always figures its run
        raise RuntimeError("the run has no figures")
    outcome = _Outcome()
    outcome.out.append(
        f"{scenario.name}: {s.method}, {s.duration_s:.1f} s,"
        f" max error {s.tracking_error_max_m * 1e3:.2f} mm,"
        f" oil {s.oil_l:.1f} L, peak pump {s.peak_pump_demand_lpm:.0f} L/min,"
        f" {first_run_factor(s.duration_s, s.realtime_factor)}"
    )
    outcome.out += _files(folder, files)
    if s.fault is not None:
        outcome.err.append(f"sprayarm run: {scenario.name}: {stopped_message(result.summary)}")
        outcome.code = STOPPED
    return outcome


def first_run_factor(simulated_s: float, factor: float | None, what: str = "") -> str:
    """'Nx real time' (of the loop, or `what`). When this process compiled kernels, that
    figure would hide them (or count some of them): the factor of the whole command so far
    (since `import sprayarm`) instead, with its seconds of compiling."""
    compiled = _warmup.compiled()
    if not compiled.kernels:
        return f"{factor or 0.0:.0f}x real time{what}"
    import time

    wall = time.perf_counter() - _warmup.STARTED
    return (
        f"{simulated_s / wall:.1f}x real time in this first run ({compiled.seconds:.0f} s of its {wall:.0f} s"
        " compiling kernels, cached for the next runs)"
    )


def partial_layer(layer: dict[str, Any], summary: dict[str, Any]) -> str:
    """A note for a layer far below its target (an automatic run that sprayed a strip of
    the area): the figures are over the whole area, also where no concrete went, and a
    cell without concrete measures about 0 mm within the scans' noise, some below 0."""
    target = summary.get("target_thickness_mm") or 0.0
    if not (target > 0 and layer["mean_mm"] < 0.5 * target):
        return ""
    return (
        f" (the mean is {100 * layer['mean_mm'] / target:.0f} % of the target: the run sprayed part of"
        " the area, whose unsprayed cells measure about 0 mm within the scans' noise)"
    )


def _headless(args: argparse.Namespace) -> int:
    """`sprayarm demo --headless`: a live session on the wall clock (runtime.session)."""
    from sprayarm.errors import SprayarmError
    from sprayarm.runtime.session import BUILT_IN_DURATION_S, Script, run_headless

    if args.out is None:
        print(
            "sprayarm demo --headless: --out DIR is needed (protocol.sqlite, summary.json)", file=sys.stderr
        )
        return BAD_INPUT
    from sprayarm.errors import InputError

    device = None
    try:
        if args.input is not None and args.device is not None:
            raise InputError("--input and --device: give one operator, not both")
        script = Script.from_file(args.input) if args.input is not None else None
        if args.device is not None:
            from sprayarm.io.devices import open_device

            device = open_device(args.device)
        chosen = _machine(args.machine, args.site)
        rate = _rate(args.rate if args.rate is not None else (500.0 if chosen.on_a_bus else 1000.0))
        duration = args.duration if args.duration is not None else BUILT_IN_DURATION_S
        summary = run_headless(
            duration, args.out, script=script, site_file=args.site, device=device, machine=chosen,
            can_log=args.can_log, period_s=1.0 / rate,
        )  # fmt: skip
    except SprayarmError as err:
        _warmup.finish()
        print(f"sprayarm demo --headless: {err}", file=sys.stderr)
        return BAD_INPUT
    finally:
        if device is not None:
            device.close()
    _warmup.finish()
    print(
        f"live session: {summary['ticks']} ticks at {1 / summary['period_s']:.0f} Hz"
        f" in {summary['wall_s']:.1f} s,"
        f" jitter p99 {summary['jitter_p99_s'] * 1e6:.0f} us, max {summary['jitter_max_s'] * 1e6:.0f} us,"
        f" {summary['overruns']} overruns; protocol {summary['protocol']}"
    )
    for scan in summary["scans"]:
        if scan.get("completed"):
            print(
                f"  measuring run: {scan['scans']} scans, {scan['valid_measurements']} measurements,"
                f" the wall model covers {100 * scan['coverage']:.0f} % of the area"
            )
    spray = summary.get("spray")
    if spray and spray["sprayed_m3"] > 0.0:
        litres = {key: 1000.0 * spray[key] for key in ("sprayed_m3", "on_wall_m3", "rebound_m3")}
        print(
            f"  sprayed {litres['sprayed_m3']:.1f} L of concrete: {litres['on_wall_m3']:.1f} L on the rock,"
            f" {litres['rebound_m3']:.1f} L rebound; the thickest cell {spray['max_thickness_mm']:.1f} mm"
        )
    return DONE


def _station(args: argparse.Namespace) -> int:
    """`sprayarm demo`: the operator station in the browser until Ctrl-C (sprayarm.station)."""
    import datetime

    from sprayarm.errors import SprayarmError
    from sprayarm.station.app import run_station

    out = args.out
    if out is None:
        stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
        out = Path("runs") / f"station-{stamp}"
    try:
        machine = args.machine if args.replay is not None else _machine(args.machine, args.site)
        period_s = None if args.rate is None else 1.0 / _rate(args.rate)
        return run_station(
            args.host, args.port, out, args.token, args.replay, device=args.device, site=args.site,
            machine=machine, can_log=args.can_log, period_s=period_s,
        )  # fmt: skip
    except SprayarmError as err:
        print(f"sprayarm demo: {err}", file=sys.stderr)
        return BAD_INPUT


def _replay(args: argparse.Namespace) -> int:
    """`sprayarm replay DB --out DIR` (runtime.replay)."""
    from sprayarm.errors import SprayarmError
    from sprayarm.runtime.replay import replay

    try:
        summary = replay(args.database, args.out, session_id=args.session)
    except SprayarmError as err:
        _warmup.finish()
        print(f"sprayarm replay: {err}", file=sys.stderr)
        return BAD_INPUT
    _warmup.finish()
    print(
        f"replay of session {summary['session']}: {summary['ticks']} ticks, {summary['rows_compared']} of"
        f" {summary['recorded_rows']} telemetry rows compared, max deviation {summary['max_deviation']:.3g}"
        f" ({'reproduced' if summary['reproduced'] else 'DIFFERS'}); {args.out / 'summary.json'}"
    )
    return DONE if summary["reproduced"] else REFUSED


def _span(text: str, option: str) -> tuple[str, str]:
    """'FROM..TO' as its two quantities."""
    parts = text.split("..")
    if len(parts) != 2 or not all(part.strip() for part in parts):
        from sprayarm.errors import UnitError

        raise UnitError(f"{option} {text!r}: expected FROM..TO, e.g. '7 m..9 m'")
    return parts[0].strip(), parts[1].strip()


def _layer(args: argparse.Namespace) -> _Outcome:
    """`sprayarm layer`: fit both scans, measure the layer, write the files."""
    import numpy as np

    from sprayarm.errors import UnitError
    from sprayarm.sim.layer_files import measure_files, read_points
    from sprayarm.sim.outdir import output_folder
    from sprayarm.sim.output import check_writers, write_layer_files
    from sprayarm.spray.layer import Selection, layer_grid
    from sprayarm.units import parse_quantity

    quantity = parse_quantity
    stations, angles = _span(args.stations, "--stations"), _span(args.angles, "--angles")
    area = Selection(
        quantity(stations[0], "length"),
        quantity(stations[1], "length"),
        quantity(angles[0], "angle"),
        quantity(angles[1], "angle"),
    )
    target = quantity(args.target, "thickness")
    cell, margin = quantity(args.cell, "length"), quantity(args.margin, "length")
    if not (0.02 <= cell <= 1.0):
        raise UnitError(f"--cell {args.cell!r}: valid 0.02 m to 1 m")
    axis = None if args.axis is None else (quantity(args.axis[0], "length"), quantity(args.axis[1], "length"))
    check_writers(point_clouds=True)
    with output_folder(args.out) as folder:
        middle = 0.5 * (area.from_rad + area.to_rad)
        if axis is None:
            from sprayarm.tunnel import SMOOTH, RockWall, t_profile

            wall = RockWall(t_profile(args.profile), roughness=SMOOTH)
            axis = (float(wall.pole[0]), float(wall.pole[1]))
            radius = float(wall.design_radius(np.array([middle]))[0])
        else:
            _, points = read_points(args.before)
            near = (points[:, 0] >= area.station_from_m) & (points[:, 0] <= area.station_to_m)
            radii = np.hypot(points[near, 1] - axis[0], points[near, 2] - axis[1])
            radius = float(np.median(radii)) if len(radii) else math.nan
        grid = layer_grid(
            area, cell_m=cell, margin_m=margin, centre_y_m=axis[0], centre_z_m=axis[1], radius_m=radius
        )
        measured = measure_files(args.before, args.after, area, grid, target_m=target)
        files = write_layer_files(measured, folder.staging)
    s, figures = measured.summary, measured.figures.layer
    line = (
        f"layer {figures.mean_mm:.1f} mm mean (min {figures.min_mm:.1f} mm, p10"
        f" {figures.p10_mm:.1f} mm, target {target * 1e3:.0f} mm),"
        f" {100 * figures.within_15pct:.1f} % of the area within +-15 %,"
        f" no data {figures.no_data_area_m2:.2f} m2"
    )
    warnings = [f"sprayarm layer: warning: {w}" for w in s.get("warnings", [])]
    return _Outcome(out=[line, *_files(folder, files)], err=warnings)


def _compare(
    out: Path,
    *,
    quick: bool,
    scenarios: list[Path] | None = None,
    methods: list[str] | None = None,
    workers: int = 1,
    scheduler: str | None = None,
) -> _Outcome:
    """`sprayarm compare`: the methods on the suite (or the scenario files), comparison.md
    and .json, the runs here or as Dask tasks. The files are read and checked before any run."""
    from sprayarm.sim.compare import METHODS, SPEEDS_M_S, compare, scenario_files
    from sprayarm.sim.outdir import output_folder
    from sprayarm.sim.sweep import dask_client

    chosen = scenario_files(tuple(scenarios)) if scenarios else None
    picked = tuple(m for m in METHODS if methods is None or m in methods)
    speeds = (0.1, 0.3, 1.0) if quick else SPEEDS_M_S
    with dask_client(workers=workers, scheduler=scheduler) as client, output_folder(out) as folder:
        results = compare(folder.staging, speeds=speeds, scenarios=chosen, methods=picked, client=client)
    count = len(results["scenarios"])
    return _Outcome(out=[f"wrote {folder.path / 'comparison.md'} and comparison.json ({count} scenarios)"])


def _tune(args: argparse.Namespace) -> _Outcome:
    """`sprayarm tune`: every option, scenario file and DIR checked before the cluster
    starts and any trial runs (sim.tune)."""
    from sprayarm.sim.compare import scenario_files
    from sprayarm.sim.sweep import dask_client
    from sprayarm.sim.tune import check_inputs, check_out_dir, tune

    check_inputs(args.method, args.trials, args.seed)
    training = scenario_files(tuple(args.scenarios)) if args.scenarios else None
    held_out = scenario_files(tuple(args.held_out)) if args.held_out else None
    check_out_dir(args.out, create=False)  # created once the cluster is up
    with dask_client(workers=args.workers, scheduler=args.scheduler) as client:
        r = tune(
            args.out, method=args.method, trials=args.trials, training=training, held_out=held_out,
            seed=args.seed, client=client,
        )  # fmt: skip
    line = (
        f"tuned {r['method']}: {len(r['trials'])} trials, best trial {r['best_trial']}; objective on the"
        f" training runs {r['training_objective_tuned']:.4g} (defaults {r['training_objective_default']:.4g})"
    )
    if r["held_out_objective_tuned"] is not None:
        line += (
            f", held out {r['held_out_objective_tuned']:.4g} (defaults {r['held_out_objective_default']:.4g})"
        )
    files = [f"  params: {args.out / 'params.yaml'}", f"  tune: {args.out / 'tune.json'}",
             f"  report: {args.out / 'report.html'}"]  # fmt: skip
    return _Outcome(out=[line, *files])


def _faults(out: Path) -> _Outcome:
    """`sprayarm faults`: the fault campaign (sim.faults), faults.md and faults.json."""
    from sprayarm.sim.faults import run_campaign
    from sprayarm.sim.outdir import output_folder

    with output_folder(out) as folder:
        records = run_campaign(folder.staging)
    passed = sum(1 for r in records if r.passed)
    outcome = _Outcome(out=[f"{passed} of {len(records)} fault cases passed; {folder.path / 'faults.md'}"])
    if passed != len(records):
        outcome.code = STOPPED
    return outcome


def _protocol(args: argparse.Namespace) -> _Outcome:
    """`sprayarm protocol`: the sessions, events and telemetry of a protocol as CSV or JSON."""
    from sprayarm.runtime.protocol import ProtocolReader, export
    from sprayarm.sim.outdir import output_folder

    with ProtocolReader(args.db) as reader, output_folder(args.out) as folder:
        files = export(reader, folder.staging, fmt=args.export)
    return _Outcome(out=[f"{args.db}: exported as {args.export}", *_files(folder, files)])


def _run_area(scenario: Scenario, folder: OutputFolder, fmt: str) -> _Outcome:
    """Scan, plan or guide, spray, rescan. Exit 0 when done, 3 when the plan was refused
    (the scan and the summary are written), 4 when the loop stopped early (the layer of
    what was sprayed is written)."""
    from sprayarm.sim.area_run import run_area_spray
    from sprayarm.sim.automatic_run import run_automatic
    from sprayarm.sim.output import write_area_run

    if sys.stderr.isatty():  # the spray itself shows sim.run's progress line when it is long
        print(
            f"{scenario.name}: scanning, planning, spraying, scanning again ...", file=sys.stderr, flush=True
        )
    area_run = run_area_spray(scenario) if scenario.trajectory.kind == "area" else run_automatic(scenario)
    files = write_area_run(area_run, folder.staging, fmt=fmt)
    s = area_run.summary or {}
    outcome = _Outcome(code={"refused": REFUSED, "stopped": STOPPED}.get(area_run.status, DONE))
    if area_run.status == "refused":
        outcome.err.append(f"sprayarm run: {scenario.name}: refused: {'; '.join(area_run.reasons)}")
    if area_run.status == "stopped":
        outcome.err.append(
            f"sprayarm run: {scenario.name}: {stopped_message(s)}; the layer reported is what was sprayed"
            " until then"
        )
    if area_run.automatic is not None:
        a, rock = area_run.automatic, area_run.automatic["nozzle_vs_rock"]
        outcome.out.append(
            f"{scenario.name}: automatic mode, {s['duration_s']:.1f} s, {a['wall_travel_m']:.2f} m along the"
            f" wall, held at the scan's edge {a['held_at_edge_ticks']} ticks, {a['stale_ticks']} stale;"
            f" nozzle to the rock: distance error max {1e3 * rock['distance_error_max_m']:.0f} mm,"
            f" angle max {math.degrees(rock['angle_error_max_rad']):.1f} deg"
        )
    if "layer" in s:
        layer = s["layer"]
        outcome.out.append(
            f"{scenario.name}: {s['duration_s']:.1f} s sprayed, layer {layer['mean_mm']:.1f} mm mean"
            f" (p10 {layer['p10_mm']:.1f} mm, target {s['target_thickness_mm']:.0f} mm),"
            f" {100 * layer['within_15pct']:.1f} % of the area within +-15 %{partial_layer(layer, s)},"
            f" rebound {100 * s['rebound_fraction']:.1f} %, {s['concrete_sprayed_m3']:.3f} m3 sprayed,"
            f" {first_run_factor(s['duration_s'], s['realtime_factor_end_to_end'], ' end to end')}"
        )
    outcome.out += _files(folder, files)
    return outcome


if __name__ == "__main__":
    sys.exit(main())
