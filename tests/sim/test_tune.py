"""The tuning of a method's host parameters (sim.tune): the search space, the objective,
trials on Dask against the same parameters run here, the files it writes; and the host
parameters of a batch run from a site file (sim.params_file)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from sprayarm.errors import InputError
from sprayarm.robot import load_robot
from sprayarm.runtime.controller import LiveController
from sprayarm.runtime.parameters import HostParameters
from sprayarm.sim.compare import scenario_files
from sprayarm.sim.params_file import robot_parameters, run_parameters
from sprayarm.sim.run import run_scenario
from sprayarm.sim.scenario import Scenario
from sprayarm.sim.tune import (
    PENALTY,
    TUNED,
    check_out_dir,
    evaluate,
    journal_storage,
    limit_margin,
    parameters_of,
    score_run,
    search_space,
    tune,
)

LINE = """format: sprayarm-scenario/1
name: {name}
description: a short stroke, not one of the shipped scenarios
method: nullspace
control_rate: 1000 Hz
seed: 4
trajectory:
  kind: line
  from: {{x: 8 m, y: -3.2 m, z: 2.0 m, alpha: 90 deg, beta: 0 deg}}
  to: {{x: {to_x} m, y: -3.2 m, z: 2.6 m, alpha: 90 deg, beta: 0 deg}}
  speed: 0.3 m/s
"""
SPEEDS = (0.5,)


def _line(folder: Path, name: str = "short-stroke", to_x: float = 8.3) -> Scenario:
    path = folder / f"{name}.yaml"
    path.write_text(LINE.format(name=name, to_x=to_x), encoding="utf-8")
    return scenario_files((path,))[0]


@pytest.fixture(scope="module")
def base() -> HostParameters:
    return robot_parameters(load_robot())


def test_the_search_space_is_bounded_around_the_defaults(base: HostParameters) -> None:
    """Each method searches the parameters that act on it, each value log-uniform within
    a factor of 4 of its default and inside its valid range."""
    sizes = {"nullspace": 8 + 3 + 2, "limits": 2, "constrained": 1}
    for method, size in sizes.items():
        space = search_space(method, base)
        assert len(space) == size
        assert {d.parameter for d in space} == set(TUNED[method])
        for d in space:
            spec = base.spec(d.parameter)
            assert spec.low <= d.low < d.default < d.high <= spec.high
            assert d.high / d.low == pytest.approx(16.0)
    with pytest.raises(InputError, match="method: 'fastest' is not valid"):
        search_space("fastest", base)


def test_a_trial_set_goes_through_the_parameter_checks(base: HostParameters) -> None:
    """parameters_of: the values land in their entries; one outside its range is refused
    by HostParameters with its name."""
    space = search_space("nullspace", base)
    values = {d.name: d.default for d in space} | {"oil_weights[2]": 50.0, "servo_gain_per_s": 10.0}
    tuned = parameters_of(base, space, values)
    assert tuned.vector("oil_weights")[2] == 50.0 and tuned.vector("oil_weights")[1] == 78.0
    assert tuned.number("servo_gain_per_s") == 10.0
    with pytest.raises(InputError, match="servo_gain_per_s"):
        parameters_of(base, space, values | {"servo_gain_per_s": 60.0})


def test_limit_margin_is_the_nearest_limit_as_a_share_of_the_range() -> None:
    robot = load_robot()
    middle = 0.5 * (robot.lower + robot.upper)
    assert limit_margin(robot, middle[None, :]) == pytest.approx(0.5)
    near = middle.copy()
    near[3] = robot.lower[3] + 0.02 * (robot.upper[3] - robot.lower[3])
    assert limit_margin(robot, np.vstack([middle, near])) == pytest.approx(0.02)
    near[3] = robot.lower[3] - 0.1 * (robot.upper[3] - robot.lower[3])
    assert limit_margin(robot, near[None, :]) == pytest.approx(-0.1)


def test_a_failed_run_scores_the_penalty(tmp_path: Path, base: HostParameters) -> None:
    """A run that did not complete scores PENALTY, and so does a scenario whose start
    is out of reach (the error kept); a completed run scores its terms' sum."""
    robot = load_robot()
    scenario = _line(tmp_path)
    result = run_scenario(scenario, robot=robot, progress=False)
    objective, terms = score_run(result, robot)
    assert 0 < objective < PENALTY and objective == pytest.approx(sum(terms.values()))
    assert terms["tracking"] == pytest.approx(result.summary["tracking_error_max_m"] / 0.010)
    assert result.figures is not None
    stopped = dataclasses.replace(result, figures=dataclasses.replace(result.figures, completed=False))
    assert score_run(stopped, robot) == (PENALTY, {})
    far = _line(tmp_path, "far")
    start = (30.0, -3.2, 2.0, np.pi / 2, 0.0)  # far beyond the arm's reach
    far = dataclasses.replace(far, trajectory=dataclasses.replace(far.trajectory, start=start))  # type: ignore[type-var]
    evaluation = evaluate((far,), "nullspace", SPEEDS, base)
    assert evaluation.objective == PENALTY and evaluation.runs[0].error


def test_trials_on_dask_score_as_the_same_parameters_here(tmp_path: Path, base: HostParameters) -> None:
    """Three trials as Dask tasks (a LocalCluster of 2 workers in this process): each
    trial's objective equals its parameters evaluated here; the journal holds the same
    trials; the first is the defaults; params.yaml is the best set as a site file that
    HostParameters reads; tune.json and report.html are written (plotly inlined)."""
    import optuna

    from sprayarm.sim.sweep import dask_client

    scenario = _line(tmp_path)
    out = tmp_path / "tune"
    with dask_client(workers=2, processes=False) as client:
        assert client is not None
        results = tune(out, method="nullspace", trials=3, training=(scenario,), held_out=(scenario,),
                       speeds=SPEEDS, seed=3, client=client, progress=False)  # fmt: skip
    space = search_space("nullspace", base)
    assert [t["number"] for t in results["trials"]] == [0, 1, 2]
    for trial in results["trials"]:
        here = evaluate((scenario,), "nullspace", SPEEDS, parameters_of(base, space, trial["values"]))
        assert here.objective == trial["objective"]
    assert results["trials"][0]["values"] == {d.name: d.default for d in space}
    study = optuna.load_study(study_name="sprayarm-tune", storage=journal_storage(str(out / "study.journal")))
    assert sorted((t.number, t.value) for t in study.trials) == [
        (t["number"], t["objective"]) for t in results["trials"]
    ]
    best = min(results["trials"], key=lambda t: t["objective"])
    assert results["best_trial"] == best["number"]
    assert results["training_objective_tuned"] <= results["training_objective_default"]
    assert results["held_out_objective_default"] == results["training_objective_default"]  # same runs
    assert results["held_out_objective_tuned"] == results["training_objective_tuned"]
    tuned = parameters_of(base, space, best["values"])
    loaded = base.with_site_file(out / "params.yaml")
    for name in TUNED["nullspace"]:
        assert loaded[name] == tuned[name]
    assert loaded.choice("method") == "nullspace"
    controller = LiveController(parameters=loaded)  # as sprayarm demo --site takes it
    assert controller.parameters.vector("oil_weights") == tuned.vector("oil_weights")
    data = json.loads((out / "tune.json").read_text(encoding="utf-8"))
    for key in ("trials", "best_params", "held_out_objective_default", "held_out_objective_tuned",
                "objective", "split", "seed", "search_space"):  # fmt: skip
        assert key in data
    assert data["best_params"]["oil_weights"] == list(tuned.vector("oil_weights"))
    page = (out / "report.html").read_text(encoding="utf-8")
    assert 'id="history"' in page and 'id="importances"' in page
    assert "<script src=" not in page  # the library inlined, nothing fetched


def test_a_serial_tune_repeats_with_its_seed(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Two serial tunes with one seed: the same trials; the progress line only when asked
    (on a terminal by default; pytest's stderr is none)."""
    scenario = _line(tmp_path)
    options = {"method": "limits", "trials": 3, "training": (scenario,), "speeds": SPEEDS, "seed": 5}
    first = tune(tmp_path / "a", **options)  # type: ignore[arg-type]
    assert "tune: [" not in capsys.readouterr().err
    second = tune(tmp_path / "b", progress=True, **options)  # type: ignore[arg-type]
    assert "3/3 trials" in capsys.readouterr().err
    assert first["trials"] == second["trials"]
    assert first["held_out_objective_tuned"] is None and first["split"]["held_out"] == []
    assert len({json.dumps(t["values"], sort_keys=True) for t in first["trials"]}) == 3


def test_the_out_dir_is_new_or_empty(tmp_path: Path) -> None:
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "notes.txt").write_text("mine", encoding="utf-8")
    with pytest.raises(InputError, match="exists and is not empty"):
        check_out_dir(tmp_path / "full")
    (tmp_path / "file").write_text("x", encoding="utf-8")
    with pytest.raises(InputError, match="is a file"):
        check_out_dir(tmp_path / "file")
    with pytest.raises(InputError, match="cannot be created"):
        check_out_dir(tmp_path / "file" / "below")
    (tmp_path / "empty").mkdir()
    assert check_out_dir(tmp_path / "empty") == tmp_path / "empty"
    assert (tmp_path / "full" / "notes.txt").read_text(encoding="utf-8") == "mine"


def _site(path: Path, body: str) -> Path:
    path.write_text("format: sprayarm-site/2\nparameters:\n" + body + "...\n", encoding="utf-8")
    return path


def test_a_params_file_changes_the_run_where_it_changes_w_or_k(tmp_path: Path) -> None:
    """run_parameters: a file with other oil weights, or other null-space gains, changes
    the run; a file that sets the defaults (W, k, gains, method) gives the default run."""
    scenario = _line(tmp_path)
    default = run_scenario(scenario, progress=False)
    weights = "  oil_weights: [37, 78, 10, 39, 25, 25, 12, 9]\n"
    gains = '  nullspace_gains: ["3 1/s", "0.5 1/s", "2 1/s"]\n'
    same = (
        "  method: nullspace\n  oil_weights: [37, 78, 100, 39, 25, 25, 12, 9]\n"
        '  nullspace_gains: ["1 1/s", "1 1/s", "1 1/s"]\n  task_feedback_gain: "5 1/s"\n'
        '  servo_gain: "8 1/s"\n'
    )
    for name, body in (("weights", weights), ("gains", gains)):
        changed, parameters = run_parameters(scenario, _site(tmp_path / f"{name}.yaml", body))
        run = run_scenario(changed, progress=False, parameters=parameters)
        rows = min(len(run.q), len(default.q))
        assert np.abs(run.q[:rows] - default.q[:rows]).max() > 1e-5, name
        assert run.summary["oil_l"] != default.summary["oil_l"], name
    changed, parameters = run_parameters(scenario, _site(tmp_path / "same.yaml", same))
    run = run_scenario(changed, progress=False, parameters=parameters)
    assert np.array_equal(run.q, default.q) and run.summary["oil_l"] == default.summary["oil_l"]


def test_a_params_file_sets_the_method_and_servo_gain_of_the_run(tmp_path: Path) -> None:
    """The file's method and servo gain replace the scenario's; a file without them keeps
    the scenario's; a value out of range names the file, the line and the key."""
    scenario = _line(tmp_path)
    both = _site(tmp_path / "s.yaml", '  servo_gain: "12 1/s"\n  method: limits\n')
    changed, _ = run_parameters(scenario, both)
    assert (changed.servo_gain, changed.method) == (12.0, "limits")
    weights = _site(tmp_path / "w.yaml", "  oil_weights: [1, 1, 1, 1, 1, 1, 1, 1]\n")
    unchanged, _ = run_parameters(scenario, weights)
    assert unchanged == scenario
    with pytest.raises(InputError, match=r"bad.yaml: line 3: parameters.servo_gain \(servo_gain_per_s\)"):
        run_parameters(scenario, _site(tmp_path / "bad.yaml", '  servo_gain: "80 1/s"\n'))


def test_run_tasks_keeps_the_order_here_and_on_dask() -> None:
    """sweep.run_tasks: the results in the order of the arguments, done(index, result)
    once per task, here and on a LocalCluster of 2 workers in this process."""
    from sprayarm.sim.sweep import dask_client, run_tasks

    arguments = [(value,) for value in (3.0, -1.0, 2.5, 0.0)]
    for workers in (1, 2):
        calls: list[tuple[int, float]] = []

        def done(index: int, result: float, calls: list[tuple[int, float]] = calls) -> None:
            calls.append((index, result))

        with dask_client(workers=workers, processes=False) as client:
            results = run_tasks(client, abs, arguments, done)
        assert results == [3.0, 1.0, 2.5, 0.0] and sorted(calls) == list(enumerate(results))
