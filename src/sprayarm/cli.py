"""The `sprayarm` command."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sprayarm", description="control and simulation of shotcrete spraying arms"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("demo", help="headless demo: follow a path along a tunnel wall (null-space method)")
    sub.add_parser(
        "bench", help="benchmark suite: kernels against the anchors, one table (--quick, --json PATH)"
    )
    run = sub.add_parser("run", help="run a scenario file in the closed loop")
    run.add_argument("scenario", type=Path, help="a scenario YAML file (see scenarios/)")
    run.add_argument(
        "--out", type=Path, required=True, help="folder for timeseries, summary.json, report.html"
    )
    run.add_argument("--format", choices=("csv", "parquet"), default="csv", help="time-series format")
    layer = sub.add_parser(
        "layer", help="the layer between two scans of the wall (LAS, PLY or CSV), before and after spraying"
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
    layer.add_argument("--margin", default="0 m", help="cells also this far around the area (default 0 m)")
    layer.add_argument("--out", type=Path, required=True, help="folder for summary.json, thickness.*")
    compare = sub.add_parser("compare", help="the paper's comparison of both methods at rising speeds")
    compare.add_argument(
        "--out", type=Path, required=True, help="folder for comparison.md and comparison.json"
    )
    compare.add_argument("--quick", action="store_true", help="three speeds instead of eight")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `sprayarm` console command."""
    parser = _parser()
    args, extra = parser.parse_known_args(argv)
    if args.command == "bench":  # the suite parses its own options (--quick, --json)
        from sprayarm.bench import main as bench

        return bench(extra)
    if extra:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    if args.command == "demo":
        from sprayarm.sim.demo import main as demo

        return demo()
    if args.command == "run":
        return _run(args.scenario, args.out, args.format)
    if args.command == "layer":
        return _layer(args)
    if args.command == "compare":
        from sprayarm.sim.compare import SPEEDS_M_S, compare

        results = compare(args.out, speeds=(0.1, 0.3, 1.0) if args.quick else SPEEDS_M_S)
        print(
            f"wrote {args.out / 'comparison.md'} and comparison.json ({len(results['scenarios'])} scenarios)"
        )
        return 0
    return 2  # pragma: no cover


def _run(scenario_path: Path, out: Path, fmt: str) -> int:
    from sprayarm.errors import SprayarmError
    from sprayarm.sim.scenario import AreaPath, AutomaticPath, load_scenario

    try:
        scenario = load_scenario(scenario_path)
        if isinstance(scenario.trajectory, AreaPath | AutomaticPath):
            return _run_area(scenario, out, fmt)
        from sprayarm.sim.run import run_scenario

        result = run_scenario(scenario)
    except SprayarmError as err:
        print(f"sprayarm run: {err}", file=sys.stderr)
        return 2
    from sprayarm.sim.output import write_run

    files = write_run(result, out, fmt=fmt)
    s = result.summary
    print(
        f"{scenario.name}: {s['method']}, {s['duration_s']:.1f} s,"
        f" max error {s['tracking_error_max_m'] * 1e3:.2f} mm,"
        f" oil {s['oil_l']:.1f} L, peak pump {s['peak_pump_demand_lpm']:.0f} L/min,"
        f" {s['realtime_factor']:.0f}x real time"
    )
    for kind, path in files.items():
        print(f"  {kind}: {path}")
    return 0


def _span(text: str, option: str) -> tuple[str, str]:
    """'FROM..TO' as its two quantities."""
    parts = text.split("..")
    if len(parts) != 2 or not all(part.strip() for part in parts):
        from sprayarm.errors import UnitError

        raise UnitError(f"{option} {text!r}: expected FROM..TO, e.g. '7 m..9 m'")
    return parts[0].strip(), parts[1].strip()


def _layer(args: argparse.Namespace) -> int:
    """`sprayarm layer`: fit both scans, measure the layer, write the files."""
    import numpy as np

    from sprayarm.errors import SprayarmError, UnitError
    from sprayarm.sim.layer_files import measure_files, read_points
    from sprayarm.sim.output import write_layer_files
    from sprayarm.spray.layer import Selection, layer_grid
    from sprayarm.units import parse_quantity

    try:
        try:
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
            axis = (
                None
                if args.axis is None
                else (quantity(args.axis[0], "length"), quantity(args.axis[1], "length"))
            )
        except UnitError as err:
            print(f"sprayarm layer: {err}", file=sys.stderr)
            return 2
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
    except SprayarmError as err:
        print(f"sprayarm layer: {err}", file=sys.stderr)
        return 2
    files = write_layer_files(measured, args.out)
    s = measured.summary
    print(
        f"layer {s['thickness_mean_mm']:.1f} mm mean (min {s['thickness_min_mm']:.1f} mm, p10"
        f" {s['thickness_p10_mm']:.1f} mm, target {s['target_thickness_mm']:.0f} mm),"
        f" {100 * s['area_within_15pct']:.1f} % of the area within 15 %,"
        f" no data {s['no_data_area_m2']:.2f} m2"
    )
    for kind, path in files.items():
        print(f"  {kind}: {path}")
    return 0


def _run_area(scenario: Any, out: Path, fmt: str) -> int:
    """Scan, plan or guide, spray, rescan. Exit 0 when done, 3 when the plan was refused
    (the scan and the summary are written), 4 when the loop stopped early (the layer of
    what was sprayed is written)."""
    from sprayarm.sim.area_run import run_area_spray
    from sprayarm.sim.automatic_run import run_automatic
    from sprayarm.sim.output import write_area_run

    area_run = run_area_spray(scenario) if scenario.trajectory.kind == "area" else run_automatic(scenario)
    files = write_area_run(area_run, out, fmt=fmt)
    s = area_run.summary or {}
    if area_run.status == "refused":
        print(f"sprayarm run: {scenario.name}: refused: {'; '.join(area_run.reasons)}", file=sys.stderr)
    if area_run.status == "stopped":
        print(
            f"sprayarm run: {scenario.name}: stopped after {s['duration_s']:.1f} s ({s.get('fault')});"
            " the layer reported is what was sprayed until then",
            file=sys.stderr,
        )
    if area_run.automatic is not None:
        a, rock = area_run.automatic, area_run.automatic["nozzle_vs_rock"]
        print(
            f"{scenario.name}: automatic mode, {s['duration_s']:.1f} s, {a['wall_travel_m']:.2f} m along the"
            f" wall, held at the scan's edge {a['held_at_edge_ticks']} ticks, {a['stale_ticks']} stale;"
            f" nozzle to the rock: distance error max {1e3 * rock['distance_error_max_m']:.0f} mm,"
            f" angle max {math.degrees(rock['angle_error_max_rad']):.1f} deg"
        )
    if "thickness_mean_mm" in s:
        print(
            f"{scenario.name}: {s['duration_s']:.1f} s sprayed, layer {s['thickness_mean_mm']:.1f} mm mean"
            f" (p10 {s['thickness_p10_mm']:.1f} mm, target {s['target_thickness_mm']:.0f} mm),"
            f" {100 * s['area_within_15pct']:.1f} % of the area within 15 %,"
            f" rebound {100 * s['rebound_fraction']:.1f} %, {s['concrete_sprayed_m3']:.3f} m3 sprayed,"
            f" {s['realtime_factor_end_to_end']:.0f}x real time end to end"
        )
    for kind, path in files.items():
        print(f"  {kind}: {path}")
    return {"refused": 3, "stopped": 4}.get(area_run.status, 0)


if __name__ == "__main__":
    sys.exit(main())
