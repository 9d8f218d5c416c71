"""The comparison of the redundancy resolutions: static constraints with Newton-Raphson
(paper 3.1), the null-space method (paper 3.2) and the limits method (one QP per tick
within the joint and pump limits, sprayarm.resolve.limits), in the closed loop with the
hydraulics.

For each scenario (by default the standard suite in scenarios/: a crown arc, a vertical
side-wall stroke, a long translation along the tunnel that needs joint 3, a raster on a
wall patch; or any line, arc or raster scenario files) and each method, the scenario
runs at rising nozzle speeds. A speed counts as tracked when the run completes its path
with the nozzle within 10 mm and the jet within 1 deg of the reference and takes at most
5 % longer than at the nominal speed (the saturation slows the nozzle when an actuator
or the pump runs out). Reported: the highest speed tracked, oil per metre of path and
peak pump demand at the reference speed, and the share of a T10.5 road-tunnel section
each method reaches with the jet normal to the wall at 1.5 m.

The paper says the null-space method gives a large workspace and higher dynamics at
once; comparison.md reports what the simulation shows, whatever it is.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sprayarm.control.params import CAP_MARGIN
from sprayarm.errors import ScenarioError
from sprayarm.resolve import NullSpaceResolver, constrained_seed, solve_constrained
from sprayarm.robot import Robot, load_robot
from sprayarm.runtime.figures import M3S_TO_LPM
from sprayarm.sim.output import write_summary
from sprayarm.sim.run import RunResult, run_scenario
from sprayarm.sim.scenario import (
    AreaPath,
    AutomaticPath,
    Method,
    Scenario,
    StreamPath,
    load_scenario,
)
from sprayarm.sim.sweep import run_tasks
from sprayarm.tunnel import t_profile

SUITE = ("crown-arc", "side-wall-stroke", "tunnel-translation", "wall-raster")
SPEEDS_M_S = (0.1, 0.2, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0)
REFERENCE_SPEED_M_S = 0.3
MAX_ERROR_M = 0.010
MAX_ANGLE_RAD = math.radians(1.0)
MAX_SLOWDOWN = 1.05
FloatArray = NDArray[np.float64]
METHODS: tuple[Method, ...] = ("constrained", "nullspace", "limits")
#: the trajectories whose nozzle speed the comparison can vary
SPEED_KINDS = ("line", "arc", "raster")
#: telescope 1 values tried for the static constraints (eq. 5: set by hand before the task);
#: the comparison keeps the one that tracks the highest speed
Q3_CHOICES_M = (0.3, 0.9, 1.5)


def scenarios_dir() -> Path:
    """The shipped scenarios: inside the installed package, or the repository's."""
    here = Path(__file__).resolve().parent.parent
    for candidate in (here / "scenarios", here.parent.parent / "scenarios"):
        if (candidate / "crown-arc.yaml").is_file():
            return candidate
    raise FileNotFoundError("the shipped scenarios are missing")


def with_speed(scenario: Scenario, method: Method, speed_m_s: float) -> Scenario:
    """The scenario with another method and nozzle speed."""
    spec = scenario.trajectory
    if isinstance(spec, (StreamPath, AreaPath, AutomaticPath)):
        raise ScenarioError(f"{scenario.name}: a {spec.kind} trajectory has no nozzle speed to vary")
    trajectory = dataclasses.replace(spec, speed_m_s=speed_m_s)
    return dataclasses.replace(
        scenario, method=method, trajectory=trajectory, name=f"{scenario.name}@{speed_m_s:g}"
    )


def tracked(result: RunResult) -> bool:
    """Completed within 10 mm, 1 deg and 5 % of the nominal duration."""
    s = result.figures
    return bool(
        s is not None
        and s.completed
        and s.tracking_error_max_m <= MAX_ERROR_M
        and s.angle_error_max_rad <= MAX_ANGLE_RAD
        and s.path_duration_s <= MAX_SLOWDOWN * s.nominal_path_duration_s + 1e-9
    )


def section_wall_poses(profile_name: str, station_m: float, stand_off_m: float, points: int) -> FloatArray:
    """Nozzle poses (points, 5) along the wall of a profile (the road left out), the jet
    normal to the wall at the stand-off, ordered from the right-hand road corner over the
    crown to the left one."""
    profile = t_profile(profile_name)
    arc = np.linspace(0.0, profile.perimeter_m, 4 * points + 1)[:-1]
    wall, tangent = profile.points_at(arc)
    on_wall = wall[:, 1] > 0.05  # the road segment is not sprayed
    wall, tangent = wall[on_wall], tangent[on_wall]
    keep = np.linspace(0, len(wall) - 1, points).round().astype(int)
    wall, tangent = wall[keep], tangent[keep]
    inward = np.column_stack([tangent[:, 1], -tangent[:, 0]])  # the profile runs clockwise
    nozzle = wall + stand_off_m * inward
    jet = -inward  # (d_y, d_z) towards the wall
    alpha = np.arctan2(-jet[:, 0], jet[:, 1])
    return np.column_stack([np.full(points, station_m), nozzle[:, 0], nozzle[:, 1], alpha, np.zeros(points)])


def section_reach(
    robot: Robot, method: str, *, profile: str = "T10.5", points: int = 73, station_m: float = 8.0
) -> dict[str, Any]:
    """Share of a road-tunnel section (T10.5 by default, sprayarm.tunnel.t_profile) that
    the method reaches with the jet normal to the wall at 1.5 m, within the joint limits,
    8 m ahead of the base.

    "constrained": each wall point solved by Newton-Raphson with eqs. (3)-(5), q3 at one
    of 0, 0.6, 1.2, 1.85 m, seeded from the neighbouring solution. "nullspace" and
    "limits": the nozzle follows the section from the crown to each side with the method
    (task feedback on; the limits method within the joint caps and limits) until a joint
    leaves its limits or the nozzle cannot reach the next point.
    """
    on_wall = section_wall_poses(profile, station_m, 1.5, points)
    above_road = on_wall[:, 2] > 0.3  # the nozzle must stay above the road
    reached = np.zeros(points, dtype=bool)
    crown = int(np.argmax(on_wall[:, 2]))
    if method == "constrained":
        for q3 in (0.0, 0.6, 1.2, 1.85):
            for side in (range(crown, points), range(crown, -1, -1)):
                seed = constrained_seed(robot, q3)
                for k in side:
                    result = solve_constrained(robot, on_wall[k], seed, q3=q3)
                    if result.converged and not result.violated_limits and above_road[k]:
                        reached[k] = True
                        seed = result.q
    else:
        step = _reach_step(robot, method)
        start = solve_constrained(robot, on_wall[crown], constrained_seed(robot, 0.6), q3=0.6)
        for side in (range(crown, points), range(crown, -1, -1)):
            q = start.q.copy()
            for k in side:
                target = on_wall[k]
                for _ in range(100):  # the task feedback pulls the nozzle to the next point
                    q = q + 0.02 * step(q, target)
                error = np.linalg.norm(robot.task(q)[:3] - target[:3])
                if robot.violated_limits(q) or error > 1e-3 or not above_road[k]:
                    break
                reached[k] = True
    share = float(reached[above_road].mean())
    return {
        "profile": profile,
        "share": share,
        "nozzle_yz_m": on_wall[above_road][:, 1:3].round(3).tolist(),
        "reached": reached[above_road].tolist(),
    }


def _reach_step(robot: Robot, method: str) -> Callable[[FloatArray, FloatArray], FloatArray]:
    """qdot towards a target pose at rest (no path velocity) by the method."""
    resolver = NullSpaceResolver(robot)
    if method != "limits":
        return lambda q, target: resolver.step(q, np.zeros(5), x_ref=target)
    from sprayarm.control.params import CAP_MARGIN, setpoint_limits
    from sprayarm.hydraulics import load_hydraulics
    from sprayarm.hydraulics import reference as hyd
    from sprayarm.resolve.limits import TickInput, limits_packed, solve_tick

    hydraulics = load_hydraulics(robot)
    packed = limits_packed(resolver.packed)
    limits = setpoint_limits(robot)
    caps = robot.velocity_limits * CAP_MARGIN
    pump = hydraulics.pump.max_flow_m3s * CAP_MARGIN
    n = robot.n_joints

    def step(q: FloatArray, target: FloatArray) -> FloatArray:
        d_extend = hyd.flow_for_velocity(hydraulics, q, np.ones(n))[0]
        d_retract = hyd.flow_for_velocity(hydraulics, q, -np.ones(n))[0]
        tick = TickInput(
            q,
            target,
            np.zeros(5),
            False,
            -caps,
            caps,
            d_extend,
            d_retract,
            pump,
            limits["lower"],
            limits["upper"],
        )
        return solve_tick(packed, tick).qdot

    return step


def suite_scenarios(suite: tuple[str, ...] = SUITE) -> list[Scenario]:
    """The shipped scenarios of the standard suite (scenarios/NAME.yaml)."""
    folder = scenarios_dir()
    return [load_scenario(folder / f"{name}.yaml") for name in suite]


def scenario_files(paths: tuple[Path, ...]) -> list[Scenario]:
    """Scenario files for the comparison, read and checked before any run: each must be a
    line, arc or raster (a nozzle speed to vary), the names unique. Raises ScenarioError
    naming the file."""
    scenarios: list[Scenario] = []
    for path in paths:
        scenario = load_scenario(path)
        if scenario.trajectory.kind not in SPEED_KINDS:
            raise ScenarioError(
                f"{path}: trajectory: kind {scenario.trajectory.kind!r} has no nozzle speed to vary;"
                f" compare takes {', '.join(SPEED_KINDS)}"
            )
        if any(other.name == scenario.name for other in scenarios):
            raise ScenarioError(f"{path}: name: {scenario.name!r} is the name of another scenario file too")
        scenarios.append(scenario)
    return scenarios


def compare(
    out_dir: Path,
    *,
    speeds: tuple[float, ...] = SPEEDS_M_S,
    suite: tuple[str, ...] = SUITE,
    scenarios: list[Scenario] | None = None,
    methods: tuple[Method, ...] = METHODS,
    progress: bool | None = None,
    client: Any = None,
) -> dict[str, Any]:
    """Run the comparison and write comparison.json and comparison.md into out_dir
    (created). scenarios: these (scenario_files) instead of the suite; methods: a subset
    of METHODS; progress: a progress bar on stderr (None: when stderr is a terminal);
    client: a distributed.Client whose workers run the runs as tasks (None: one after the
    other here; the figures are the same)."""
    for method in methods:
        if method not in METHODS:
            raise ScenarioError(f"methods: {method!r} is not valid; valid: {', '.join(METHODS)}")
    robot = load_robot()
    chosen = scenarios if scenarios is not None else suite_scenarios(suite)
    candidates_per_scenario = sum(len(Q3_CHOICES_M) if m == "constrained" else 1 for m in methods)
    bar = _ProgressBar(
        len(chosen) * candidates_per_scenario * len(speeds) + len(methods),
        sys.stderr.isatty() if progress is None else progress,
    )
    results: dict[str, Any] = {"speeds_m_s": list(speeds), "scenarios": {}, "criteria": _criteria()}
    plan: list[tuple[str, Method, float]] = []  # (scenario name, method, q3) of each candidate
    runs: list[tuple[str, Scenario]] = []
    for base in chosen:
        for method in methods:
            for q3 in Q3_CHOICES_M if method == "constrained" else (base.q3_start_m,):
                plan.append((base.name, method, q3))
                start = dataclasses.replace(base, q3_start_m=q3)
                for speed in speeds:
                    label = f"{base.name} {method} q3 {q3:.2f} m {speed:g} m/s"
                    runs.append((label, with_speed(start, method, speed)))
    figures = iter(_execute(runs, robot, bar, client))
    for base in chosen:
        entry: dict[str, Any] = {"description": base.description, "methods": {}}
        for method in methods:
            candidates = [
                _method_figures([next(figures) for _ in speeds], q3)
                for name, m, q3 in plan
                if name == base.name and m == method
            ]
            entry["methods"][method] = max(
                candidates,
                key=lambda c: (c["highest_tracked_speed_m_s"] or 0.0, -(c["oil_per_metre_l"] or 0.0)),
            )
        results["scenarios"][base.name] = entry
    results["section_reach"] = {}
    for method in methods:
        results["section_reach"][method] = section_reach(robot, method)
        bar.step(f"section reach, {method}")
    bar.close()
    results["pump_supply_lpm"] = _pump_supply_lpm(robot)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_summary(results, out_dir / "comparison.json")
    (out_dir / "comparison.md").write_text(format_markdown(results), encoding="utf-8")
    return results


def _pump_supply_lpm(robot: Robot) -> float:
    from sprayarm.hydraulics import load_hydraulics

    return float(load_hydraulics(robot).pump.max_flow_m3s * M3S_TO_LPM)


class _ProgressBar:
    """A carriage-return bar on stderr, like the progress line of a long run
    (sim.run): `compare: [#####...............]  37/130 runs, crown-arc nullspace q3 0.60 m 0.5 m/s`."""

    WIDTH = 20

    def __init__(self, total: int, show: bool) -> None:
        self.total, self.show, self.done, self.shown = max(total, 1), show, 0, 0

    def step(self, label: str) -> None:
        self.done += 1
        if not self.show:
            return
        filled = self.WIDTH * min(self.done, self.total) // self.total
        bar = "#" * filled + "." * (self.WIDTH - filled)
        line = f"compare: [{bar}] {self.done:3d}/{self.total} runs, {label}"
        line = line[: shutil.get_terminal_size().columns - 1]  # a wrapped line defeats the \r
        print(f"\r{line:<{self.shown}}", end="", file=sys.stderr, flush=True)
        self.shown = len(line)

    def close(self) -> None:
        if self.show and self.done:
            print(file=sys.stderr, flush=True)


def run_figures(scenario: Scenario, robot: Robot | None = None) -> dict[str, Any]:
    """One run of the comparison (a scenario at one speed and method): its figures as
    comparison.json keeps them. A pure function of the scenario, so that it runs the same
    in this process or as a Dask task."""
    speed = scenario.trajectory.speed_m_s  # type: ignore[union-attr]
    try:
        result = run_scenario(scenario, robot=robot, progress=False)
    except ScenarioError as err:  # e.g. this q3 puts the start pose out of reach
        return {"speed_m_s": speed, "tracked": False, "error": str(err)}
    s = result.summary  # the serialised figures (result.figures)
    keys = ("completed", "fault", "tracking_error_max_m", "angle_error_max_rad", "path_duration_s",
            "nominal_path_duration_s", "oil_per_metre_l", "peak_pump_demand_lpm", "saturation_time_s",
            "solver_failures")  # fmt: skip
    return {"speed_m_s": speed, "tracked": tracked(result), **{key: s[key] for key in keys}}


def _method_figures(runs: list[dict[str, Any]], q3_m: float) -> dict[str, Any]:
    """The figures of one method (at one q3) from its runs at every speed."""
    best = max((r["speed_m_s"] for r in runs if r["tracked"]), default=None)
    reference = next((r for r in runs if r["speed_m_s"] == REFERENCE_SPEED_M_S), runs[0])
    return {
        "highest_tracked_speed_m_s": best,
        "q3_m": q3_m,
        "oil_per_metre_l": reference.get("oil_per_metre_l"),
        "peak_pump_demand_lpm": reference.get("peak_pump_demand_lpm"),
        "reference_speed_m_s": reference["speed_m_s"],
        "runs": runs,
    }


def _execute(
    runs: list[tuple[str, Scenario]], robot: Robot, bar: _ProgressBar, client: Any
) -> list[dict[str, Any]]:
    """run_figures of every (label, scenario), in order: here one after the other (with
    this robot), or as tasks of a Dask client (each loads its own); the bar steps as they
    finish."""
    arguments = [(scenario, robot) if client is None else (scenario,) for _, scenario in runs]
    return run_tasks(client, run_figures, arguments, lambda index, _: bar.step(runs[index][0]))


def _criteria() -> dict[str, Any]:
    return {
        "max_error_m": MAX_ERROR_M,
        "max_angle_rad": MAX_ANGLE_RAD,
        "max_slowdown": MAX_SLOWDOWN,
        "reference_speed_m_s": REFERENCE_SPEED_M_S,
    }


def _speed(value: float | None) -> str:
    return "none" if value is None else f"{value:g} m/s"


def _figure(entry: dict[str, Any], method: str, key: str) -> Any:
    return entry["methods"][method][key] if method in entry["methods"] else None


def _peak_demand_lpm(entry: dict[str, Any], method: str) -> float | None:
    """The highest pump demand of any run of the method on the scenario [L/min]."""
    runs = entry["methods"][method]["runs"]
    peaks = [r["peak_pump_demand_lpm"] for r in runs if r.get("peak_pump_demand_lpm") is not None]
    return max(peaks, default=None)


def format_markdown(results: dict[str, Any]) -> str:
    """comparison.md: one table per figure, then what it shows."""
    first: dict[str, Any] = next(iter(results["scenarios"].values()), {"methods": {}})
    methods = list(first["methods"])
    lines = [
        "# Redundancy resolutions compared: static constraints (paper 3.1), null space (paper 3.2), limits",
        "",
        "Closed loop with the hydraulic plant of the sc30 description. A speed is tracked when",
        "the run completes with the nozzle within 10 mm and the jet within 1 deg of the path and",
        "takes at most 5 % longer than nominal. Oil and pump demand at "
        f"{results['criteria']['reference_speed_m_s']:g} m/s. Speeds tried: "
        + ", ".join(f"{v:g}" for v in results["speeds_m_s"])
        + " m/s.",
        "",
        "| scenario | method | q3 [m] | highest speed tracked | oil per metre [L/m]"
        " | peak pump demand [L/min] |",
        "|---|---|---|---|---|---|",
    ]
    for name, entry in results["scenarios"].items():
        for method, m in entry["methods"].items():
            oil, pump = m["oil_per_metre_l"], m["peak_pump_demand_lpm"]
            lines.append(
                f"| {name} | {method} | {m['q3_m']:.2f} | {_speed(m['highest_tracked_speed_m_s'])} |"
                f" {'-' if oil is None else f'{oil:.2f}'} | {'-' if pump is None else f'{pump:.0f}'} |"
            )
    lines += ["", "| method | share of the T10.5 section reached |", "|---|---|"]
    for method, reach in results["section_reach"].items():
        lines.append(f"| {method} | {reach['share'] * 100:.0f} % |")
    lines += ["", "## What the simulation shows", ""]
    if {"constrained", "nullspace"} <= set(methods):
        lines += _paper_findings(results)
    paper = [m for m in ("constrained", "nullspace") if m in methods]
    if "limits" in methods and paper:
        lines += _limits_findings(results, paper)
    reach = results["section_reach"]
    lines.append(
        "- Workspace: "
        + ", ".join(f"{method} reaches {r['share'] * 100:.0f} %" for method, r in reach.items())
        + " of the section (the static constraints with q3 chosen from 0, 0.6, 1.2, 1.85 m)."
    )
    lines.append("")
    return "\n".join(lines)


def _paper_findings(results: dict[str, Any]) -> list[str]:
    scenarios = results["scenarios"]

    def best(entry: dict[str, Any], method: str) -> float:
        return float(_figure(entry, method, "highest_tracked_speed_m_s") or 0.0)

    faster = [name for name, e in scenarios.items() if best(e, "nullspace") > best(e, "constrained")]
    slower = [name for name, e in scenarios.items() if best(e, "nullspace") < best(e, "constrained")]
    thirstier = [
        name
        for name, e in scenarios.items()
        if None
        not in (_figure(e, "nullspace", "oil_per_metre_l"), _figure(e, "constrained", "oil_per_metre_l"))
        and _figure(e, "nullspace", "oil_per_metre_l") > _figure(e, "constrained", "oil_per_metre_l")
    ]
    count = len(scenarios)
    return [
        f"- Dynamics: the null-space method tracks a higher nozzle speed in {len(faster)} of {count}"
        f" scenarios ({', '.join(faster) or 'none'}), the static constraints in {len(slower)}"
        f" ({', '.join(slower) or 'none'}); the others are even.",
        f"- Oil: at the reference speed the null-space method uses more oil per metre in {len(thirstier)}"
        f" of the scenarios both complete ({', '.join(thirstier) or 'none'}).",
    ]


def _limits_findings(results: dict[str, Any], paper: list[str]) -> list[str]:
    """The limits method against the better of the paper's methods on each scenario."""
    scenarios = results["scenarios"]
    supply = results.get("pump_supply_lpm")
    slower, thirstier, over = [], [], []
    for name, entry in scenarios.items():
        speeds = [float(_figure(entry, m, "highest_tracked_speed_m_s") or 0.0) for m in paper]
        if float(_figure(entry, "limits", "highest_tracked_speed_m_s") or 0.0) < max(speeds):
            slower.append(name)
        oils = [o for o in (_figure(entry, m, "oil_per_metre_l") for m in paper) if o is not None]
        oil = _figure(entry, "limits", "oil_per_metre_l")
        if oils and (oil is None or oil > min(oils)):
            thirstier.append(name)
        peak = _peak_demand_lpm(entry, "limits")
        if supply is not None and peak is not None and peak > supply:
            over.append(name)
    count = len(scenarios)
    against = " and ".join(paper)
    lines = [
        f"- Limits, speed: tracks at least the higher speed of {against} in {count - len(slower)} of"
        f" {count} scenarios" + (f" (not in: {', '.join(slower)})." if slower else "."),
        f"- Limits, oil: at the reference speed at most the lower oil per metre of {against} (where"
        f" one completes) in {count - len(thirstier)} of {count}"
        + (f" (not in: {', '.join(thirstier)})." if thirstier else "."),
    ]
    if supply is not None:
        # the resolution of each method may use CAP_MARGIN of the supply (control.params)
        share = supply * CAP_MARGIN * 0.99
        saturating = [
            name
            for name, entry in scenarios.items()
            if any((peak := _peak_demand_lpm(entry, m)) is not None and peak >= share for m in paper)
        ]
        within = [name for name in saturating if name not in over]
        lines.append(
            f"- Pump: {' or '.join(paper)} reach the share of the supply the resolution may use"
            f" ({supply * CAP_MARGIN:.0f} of {supply:.0f} L/min) at some speed in {len(saturating)}"
            f" of {count}"
            f" scenarios ({', '.join(saturating) or 'none'}); there the limits method's peak demand over"
            f" all speeds stays within the supply in {len(within)} of {len(saturating)}"
            + (f" (not in: {', '.join(over)})." if over else ".")
        )
    return lines
