"""Tuning of a resolution method's host parameters with Optuna, its trials as Dask tasks
(`sprayarm tune`, docs/tuning.md).

The search space (`search_space`): the host parameters that act on the method, each
log-uniform from a quarter of its default to four times it (within its valid range):
the oil weights W (paper eq. 14) and null-space gains k (eq. 16) and the task feedback
gain of the null-space method, the task feedback gain of the limits method, and the
joint servos' gain of every method. Every trial's set is a HostParameters, checked.

The objective of a run (`score_run`) is a weighted sum of its figures, each over a
scale (OBJECTIVE_TERMS); a run that faults, does not complete or cannot start scores
PENALTY. The objective of a parameter set (`evaluate`) is the mean over its runs: each
training scenario at each of TUNE_SPEEDS_M_S. The study minimises it; its first trial
is the description's defaults (the values the paper picked by hand), so the best trial
is never worse than them on the training runs. The held-out scenarios then score the
defaults and the best set, which is what tune.json and report.html report.

The study lives in DIR/study.journal (Optuna's JournalStorage with its file backend,
which parallel workers may share); each trial is one task (`run_trial`: ask, run,
tell), here one after the other or on Dask (sim.sweep). The same parameters give the
same objective either way.
"""

from __future__ import annotations

import dataclasses
import math
import os
import shutil
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sprayarm.control.params import CAP_MARGIN
from sprayarm.errors import InputError, ScenarioError
from sprayarm.robot import Robot, load_robot
from sprayarm.runtime.parameters import HostParameters
from sprayarm.sim.compare import (
    MAX_ANGLE_RAD,
    MAX_ERROR_M,
    MAX_SLOWDOWN,
    METHODS,
    suite_scenarios,
    with_speed,
)
from sprayarm.sim.params_file import robot_parameters, with_parameters
from sprayarm.sim.run import RunResult, run_scenario
from sprayarm.sim.scenario import Method, Scenario

#: the default split of the comparison's suite (sim.compare.SUITE)
TRAINING = ("crown-arc", "tunnel-translation")
HELD_OUT = ("side-wall-stroke", "wall-raster")
#: the nozzle speeds of each scenario's runs: the comparison's reference speed and a
#: speed where actuators and the pump begin to saturate [m/s]
TUNE_SPEEDS_M_S = (0.3, 0.75)
#: the objective of a run that faults, does not complete or cannot start
PENALTY = 100.0
#: a joint closer to a limit than this share of its range adds to the objective
LIMIT_MARGIN_SHARE = 0.05
#: the terms of a run's objective: name -> (weight, scale, what it is)
OBJECTIVE_TERMS: Mapping[str, tuple[float, float, str]] = {
    "tracking": (1.0, MAX_ERROR_M, "largest nozzle position error [m] over 10 mm"),
    "angle": (1.0, MAX_ANGLE_RAD, "largest jet angle error [rad] over 1 deg"),
    "time": (1.0, MAX_SLOWDOWN - 1.0, "slowdown (path duration / nominal - 1) over 0.05"),
    "oil": (1.0, 1.0, "oil through the valves per metre of path [L/m] over 1 L/m"),
    "pump": (
        1.0,
        1.0 - CAP_MARGIN,
        "peak pump demand beyond 90 % of the supply (share of the supply) over 0.1, plus the share of"
        " the path time the pump was starved",
    ),
    "margin": (
        1.0,
        LIMIT_MARGIN_SHARE,
        "how far the joint nearest its limit came inside 5 % of its range (share of its range) over 0.05",
    ),
}
#: the parameters searched for each method (the others do not act on it)
TUNED: Mapping[str, tuple[str, ...]] = {
    "nullspace": ("oil_weights", "nullspace_gains_per_s", "task_feedback_gain_per_s", "servo_gain_per_s"),
    "limits": ("task_feedback_gain_per_s", "servo_gain_per_s"),
    "constrained": ("servo_gain_per_s",),
}
#: each searched value lies in [default / SEARCH_FACTOR, default * SEARCH_FACTOR]
SEARCH_FACTOR = 4.0
STUDY_NAME = "sprayarm-tune"
JOURNAL = "study.journal"


@dataclass(frozen=True)
class Dimension:
    """One searched value: its Optuna name ("oil_weights[2]"), the host parameter and the
    entry of a vector (None for a number), the log-uniform range [SI] and the default."""

    name: str
    parameter: str
    index: int | None
    low: float
    high: float
    default: float


def search_space(method: str, base: HostParameters) -> tuple[Dimension, ...]:
    """The dimensions searched for the method around the defaults of `base` (module
    docstring); a parameter whose default is 0 is not searched (no log range holds it)."""
    if method not in TUNED:
        raise InputError(f"method: {method!r} is not valid; valid: {', '.join(METHODS)}")
    space = []
    for name in TUNED[method]:
        spec = base.spec(name)
        value = base[name]
        entries = [(i, v) for i, v in enumerate(value)] if isinstance(value, tuple) else [(None, value)]
        for index, entry in entries:
            default = float(entry)
            if default <= 0.0:
                continue
            low = max(spec.low, default / SEARCH_FACTOR)
            high = min(spec.high, default * SEARCH_FACTOR)
            label = name if index is None else f"{name}[{index}]"
            space.append(Dimension(label, name, index, low, high, default))
    return tuple(space)


def parameters_of(
    base: HostParameters, space: Sequence[Dimension], values: Mapping[str, float]
) -> HostParameters:
    """`base` with the values of a trial (Optuna name -> SI value), checked by HostParameters."""
    changed: dict[str, Any] = {}
    for dim in space:
        if dim.index is None:
            changed[dim.parameter] = float(values[dim.name])
        else:
            entries = list(changed.get(dim.parameter, base[dim.parameter]))
            entries[dim.index] = float(values[dim.name])
            changed[dim.parameter] = tuple(entries)
    return HostParameters({**base, **changed}, specs=base.specs)


def limit_margin(robot: Robot, q: np.ndarray) -> float:
    """The smallest distance of any joint to its nearer limit over the run, as a share of
    its range (negative beyond a limit); q (T, n). 1 for a run without rows."""
    span = robot.upper - robot.lower
    bounded = np.isfinite(span) & (span > 0)
    if not len(q) or not bounded.any():
        return 1.0
    distance = np.minimum(q[:, bounded] - robot.lower[bounded], robot.upper[bounded] - q[:, bounded])
    return float((distance / span[bounded]).min())


def score_run(result: RunResult, robot: Robot) -> tuple[float, dict[str, float]]:
    """The objective of a run and its terms, each weighted (OBJECTIVE_TERMS); PENALTY for
    a run that faulted or did not complete."""
    s = result.figures
    if s is None or not s.completed or s.fault is not None:
        return PENALTY, {}
    path_time = max(s.path_duration_s, 1e-9)
    raw = {
        "tracking": s.tracking_error_max_m,
        "angle": s.angle_error_max_rad,
        "time": max(0.0, s.path_duration_s / s.nominal_path_duration_s - 1.0),
        "oil": s.oil_per_metre_l or 0.0,
        "pump": max(0.0, s.peak_pump_demand_lpm / s.pump_limit_lpm - CAP_MARGIN)
        + s.pump_starved_time_s / path_time * (1.0 - CAP_MARGIN),
        "margin": max(0.0, LIMIT_MARGIN_SHARE - limit_margin(robot, result.q)),
    }
    terms = {name: OBJECTIVE_TERMS[name][0] * value / OBJECTIVE_TERMS[name][1] for name, value in raw.items()}
    return float(sum(terms.values())), terms


@dataclass(frozen=True)
class RunScore:
    """The objective of one run: the scenario at a speed, its weighted terms, the figures
    it came from (None when the run could not start: error says why)."""

    scenario: str
    speed_m_s: float
    objective: float
    terms: dict[str, float]
    figures: dict[str, Any] | None
    error: str | None = None


@dataclass(frozen=True)
class Evaluation:
    """The objective of a parameter set (the mean over its runs) and each run's score."""

    objective: float
    runs: tuple[RunScore, ...]


_FIGURES = ("completed", "fault", "tracking_error_max_m", "angle_error_max_rad", "path_duration_s",
            "nominal_path_duration_s", "oil_per_metre_l", "peak_pump_demand_lpm", "pump_starved_time_s",
            "saturation_time_s")  # fmt: skip


def evaluate(
    scenarios: Sequence[Scenario], method: Method, speeds: Sequence[float], parameters: HostParameters
) -> Evaluation:
    """Every scenario at every speed with the method and the host parameters (the servo
    gain theirs, not the scenario's): the mean objective. A pure function of its
    arguments, so that it gives the same here and as a Dask task."""
    robots: dict[Any, Robot] = {}
    runs = []
    for base in scenarios:
        robot = robots.setdefault(base.robot, load_robot(base.robot))
        for speed in speeds:
            scenario = with_parameters(with_speed(base, method, speed), parameters, frozenset({"servo_gain"}))
            try:
                result = run_scenario(scenario, robot=robot, progress=False, parameters=parameters)
            except ScenarioError as err:  # e.g. the start pose out of reach
                runs.append(RunScore(base.name, speed, PENALTY, {}, None, str(err)))
                continue
            objective, terms = score_run(result, robot)
            figures = {key: result.summary[key] for key in _FIGURES}
            figures["limit_margin_share"] = limit_margin(robot, result.q)
            runs.append(RunScore(base.name, speed, objective, terms, figures))
    mean = float(np.mean([run.objective for run in runs])) if runs else PENALTY
    return Evaluation(mean, tuple(runs))


@dataclass(frozen=True)
class TuneProblem:
    """What a trial needs, sent to each task: the method, the training scenarios and
    speeds, the base parameters, the search space, the journal's path, the seed."""

    method: Method
    training: tuple[Scenario, ...]
    speeds: tuple[float, ...]
    base: HostParameters
    space: tuple[Dimension, ...]
    journal: str
    seed: int


@dataclass(frozen=True)
class TrialRecord:
    """A finished trial: its number in the study, objective, values (Optuna name -> SI)
    and runs."""

    number: int
    objective: float
    values: dict[str, float]
    evaluation: Evaluation


def _optuna() -> Any:
    try:
        import optuna
    except ImportError as err:  # pragma: no cover - the extra is missing
        raise InputError("sprayarm tune needs Optuna: pip install 'sprayarm[tune]'") from err
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def journal_storage(path: str) -> Any:
    """Optuna's JournalStorage on its file backend at `path`, shared by parallel workers."""
    optuna = _optuna()
    return optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(path))


def run_trial(problem: TuneProblem, index: int) -> TrialRecord:
    """One trial as a task: load the study from the journal, ask for a parameter set
    (TPE, seeded with seed + index), run the training runs, tell the objective."""
    optuna = _optuna()
    sampler = optuna.samplers.TPESampler(seed=problem.seed + index, n_startup_trials=_startup(problem))
    study = optuna.load_study(
        study_name=STUDY_NAME, storage=journal_storage(problem.journal), sampler=sampler
    )
    distributions = {
        d.name: optuna.distributions.FloatDistribution(d.low, d.high, log=True) for d in problem.space
    }
    trial = study.ask(distributions)
    try:
        values = {name: float(value) for name, value in trial.params.items()}
        evaluation = evaluate(
            problem.training,
            problem.method,
            problem.speeds,
            parameters_of(problem.base, problem.space, values),
        )
    except BaseException:
        study.tell(trial, state=optuna.trial.TrialState.FAIL)
        raise
    study.tell(trial, evaluation.objective)
    return TrialRecord(trial.number, evaluation.objective, values, evaluation)


def _startup(problem: TuneProblem) -> int:
    """Random trials before TPE models the history: one per dimension, 2 to 10."""
    return max(2, min(10, len(problem.space)))


def check_out_dir(out: Path, *, create: bool = True) -> Path:
    """DIR of `sprayarm tune`: new or empty (the study's journal is written into it as
    the trials run), not a link or a file, and creatable; created when `create`. Raises
    InputError before any work (without `create` nothing is written)."""
    out = Path(out)
    if out.is_symlink():
        raise InputError(f"--out {out}: is a symbolic link; give a new or empty folder")
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: is a file; give a new or empty folder")
    if out.is_dir() and any(out.iterdir()):
        raise InputError(f"--out {out}: exists and is not empty; tune writes into a new or empty folder")
    ancestor = out.absolute()
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir() or not os.access(ancestor, os.W_OK | os.X_OK):
        problem = "is not a folder" if not ancestor.is_dir() else "is not writable"
        raise InputError(f"--out {out}: cannot be created: {ancestor} {problem}")
    if create:
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise InputError(f"--out {out}: cannot be created: {err.strerror or err}") from None
    return out


class _Progress:
    """`tune: [#####...............]  3/12 trials, best 1.234` on stderr, on a terminal."""

    WIDTH = 20

    def __init__(self, total: int, show: bool) -> None:
        self.total, self.show, self.done, self.shown = total, show, 0, 0
        self.best = math.inf

    def step(self, _index: int, record: TrialRecord) -> None:
        self.done += 1
        self.best = min(self.best, record.objective)
        if not self.show:
            return
        filled = self.WIDTH * self.done // self.total
        bar = "#" * filled + "." * (self.WIDTH - filled)
        line = f"tune: [{bar}] {self.done:3d}/{self.total} trials, best {self.best:.4g}"
        line = line[: shutil.get_terminal_size().columns - 1]
        print(f"\r{line:<{self.shown}}", end="", file=sys.stderr, flush=True)
        self.shown = len(line)

    def close(self) -> None:
        if self.show and self.done:
            print(file=sys.stderr, flush=True)


def check_inputs(method: object, trials: object, seed: object) -> None:
    """The method (one of METHODS), the number of trials (a whole number >= 1) and the
    seed (a whole number >= 0); InputError naming the option otherwise."""
    if method not in METHODS:
        raise InputError(f"--method: {method!r} is not valid; valid: {', '.join(METHODS)}")
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise InputError(f"--trials: {trials!r} is not valid; expected a whole number >= 1")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(f"--seed: {seed!r} is not valid; expected a whole number >= 0")


def tune(
    out_dir: Path,
    *,
    method: str,
    trials: int,
    training: Sequence[Scenario] | None = None,
    held_out: Sequence[Scenario] | None = None,
    speeds: Sequence[float] = TUNE_SPEEDS_M_S,
    seed: int = 0,
    client: Any = None,
    progress: bool | None = None,
) -> dict[str, Any]:
    """Tune the method's parameters (module docstring) on the training scenarios (default:
    TRAINING of the suite; held_out default: HELD_OUT when training is the default, none
    otherwise) with `trials` trials, here or as tasks of a Dask client; write
    params.yaml, tune.json, report.html and the journal into out_dir (new or empty,
    check_out_dir). Returns what tune.json holds."""
    from sprayarm.sim.tune_report import write_outputs

    check_inputs(method, trials, seed)
    if training is None:
        training = suite_scenarios(TRAINING)
        if held_out is None:
            held_out = suite_scenarios(HELD_OUT)
    held_out = tuple(held_out or ())
    if not training:
        raise InputError("--scenarios: no training scenario given")
    robots = {scenario.robot for scenario in (*training, *held_out)}
    if len(robots) != 1:
        raise ScenarioError("the scenarios are of different robots; tune takes one robot's scenarios")
    base = robot_parameters(load_robot(next(iter(robots))))
    base = HostParameters({**base, "method": method}, specs=base.specs)
    out_dir = check_out_dir(out_dir)
    chosen = next(m for m in METHODS if m == method)  # as a Method
    problem = TuneProblem(
        chosen, tuple(training), tuple(float(v) for v in speeds), base, search_space(method, base),
        str((out_dir / JOURNAL).resolve()), seed,
    )  # fmt: skip
    optuna = _optuna()
    study = optuna.create_study(
        study_name=STUDY_NAME, storage=journal_storage(problem.journal), direction="minimize"
    )
    study.enqueue_trial({d.name: d.default for d in problem.space})  # the first trial: the defaults
    bar = _Progress(trials, sys.stderr.isatty() if progress is None else progress)
    from sprayarm.sim.sweep import run_tasks

    try:
        records = run_tasks(client, run_trial, [(problem, index) for index in range(trials)], bar.step)
    finally:
        bar.close()
    records.sort(key=lambda r: r.number)
    best = min(records, key=lambda r: (r.objective, r.number))
    tuned = parameters_of(base, problem.space, best.values)
    default_held, tuned_held = run_tasks(
        client, evaluate, [(held_out, problem.method, problem.speeds, p) for p in (base, tuned)]
    ) if held_out else (None, None)  # fmt: skip
    results = _results(problem, records, best, tuned, held_out, default_held, tuned_held)
    write_outputs(out_dir, results, study, tuned, problem)
    return results


def _results(
    problem: TuneProblem,
    records: list[TrialRecord],
    best: TrialRecord,
    tuned: HostParameters,
    held_out: Sequence[Scenario],
    default_held: Evaluation | None,
    tuned_held: Evaluation | None,
) -> dict[str, Any]:
    """tune.json: the trials, the best set, the held-out figures, the definitions."""
    first = next(r for r in records if r.number == min(r.number for r in records))

    def evaluation(e: Evaluation | None) -> Any:
        return (
            None if e is None else {"objective": e.objective, "runs": [dataclasses.asdict(r) for r in e.runs]}
        )

    return {
        "method": problem.method,
        "seed": problem.seed,
        "trials": [
            {
                "number": r.number,
                "objective": r.objective,
                "values": r.values,
                **(evaluation(r.evaluation) or {}),
            }
            for r in records
        ],
        "best_trial": best.number,
        "best_params": {name: _plain(tuned[name]) for name in TUNED[problem.method]},
        "default_params": {name: _plain(problem.base[name]) for name in TUNED[problem.method]},
        "training_objective_default": first.objective,
        "training_objective_tuned": best.objective,
        "held_out_objective_default": None if default_held is None else default_held.objective,
        "held_out_objective_tuned": None if tuned_held is None else tuned_held.objective,
        "held_out": {"default": evaluation(default_held), "tuned": evaluation(tuned_held)},
        "split": {
            "training": [s.name for s in problem.training],
            "held_out": [s.name for s in held_out],
            "speeds_m_s": list(problem.speeds),
        },
        "objective": {
            "definition": "mean over the runs (each scenario at each speed) of"
            " sum_i weight_i * figure_i / scale_i;"
            f" a run that faults, does not complete or cannot start scores {PENALTY:g}",
            "terms": {
                name: {"weight": w, "scale": s, "figure": text}
                for name, (w, s, text) in OBJECTIVE_TERMS.items()
            },
            "penalty": PENALTY,
        },
        "search_space": [
            {"name": d.name, "low": d.low, "high": d.high, "default": d.default, "log": True}
            for d in problem.space
        ],
        "storage": JOURNAL,
    }


def _plain(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value
