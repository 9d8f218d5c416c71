"""`sprayarm tune` and `sprayarm run --params FILE` on the command line: bad input is one
line and exit 2 before any work; a tune writes its files; a run takes a params file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from sprayarm.cli import main

LINE = """format: sprayarm-scenario/1
name: short-stroke
method: nullspace
control_rate: 1000 Hz
seed: 4
trajectory:
  kind: line
  from: {x: 8 m, y: -3.2 m, z: 2.0 m, alpha: 90 deg, beta: 0 deg}
  to: {x: 8.3 m, y: -3.2 m, z: 2.6 m, alpha: 90 deg, beta: 0 deg}
  speed: 0.5 m/s
"""


@pytest.fixture
def line(tmp_path: Path) -> str:
    path = tmp_path / "short-stroke.yaml"
    path.write_text(LINE, encoding="utf-8")
    return str(path)


def _error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err  # one line
    return err


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (["--method", "fastest", "--trials", "2"], "--method: 'fastest' is not valid; valid: constrained"),
        (["--method", "limits", "--trials", "0"], "--trials: 0 is not valid; expected a whole number >= 1"),
        (["--method", "limits", "--trials", "2", "--seed", "-1"], "--seed: -1 is not valid"),
        (["--method", "limits", "--trials", "2", "--scenarios", "missing.yaml"], "does not exist"),
        (["--method", "limits", "--trials", "2", "--held-out", "missing.yaml"], "does not exist"),
    ],
)
def test_bad_tune_options_are_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], options: list[str], message: str
) -> None:
    out = tmp_path / "out"
    assert main(["tune", *options, "--out", str(out)]) == 2
    err = _error(capsys)
    assert err.startswith("sprayarm tune: ") and message in err
    assert not out.exists()


def test_tune_refuses_a_folder_it_cannot_use(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], line: str
) -> None:
    """An existing non-empty DIR (left as it was) or one that cannot be created: exit 2."""
    full = tmp_path / "full"
    full.mkdir()
    (full / "notes.txt").write_text("mine", encoding="utf-8")
    base = ["tune", "--method", "limits", "--trials", "1", "--scenarios", line]
    assert main([*base, "--out", str(full)]) == 2
    assert "exists and is not empty" in _error(capsys)
    assert [p.name for p in full.iterdir()] == ["notes.txt"]
    assert main([*base, "--out", str(full / "notes.txt" / "below")]) == 2
    assert "cannot be created" in _error(capsys)
    assert main([*base, "--workers", "0", "--out", str(tmp_path / "new")]) == 2
    assert "workers: 0 is not valid" in _error(capsys)
    assert not (tmp_path / "new").exists()


def test_tune_writes_its_files(tmp_path: Path, capsys: pytest.CaptureFixture[str], line: str) -> None:
    """Two trials of the limits method on one short scenario, held out on itself."""
    out = tmp_path / "tuned"
    code = main(["tune", "--method", "limits", "--trials", "2", "--scenarios", line, "--held-out", line,
                 "--seed", "1", "--out", str(out)])  # fmt: skip
    assert code == 0
    text = capsys.readouterr().out
    assert text.startswith("tuned limits: 2 trials, best trial ") and "held out" in text
    assert sorted(p.name for p in out.iterdir()) == [
        "params.yaml",
        "report.html",
        "study.journal",
        "tune.json",
    ]
    data = json.loads((out / "tune.json").read_text(encoding="utf-8"))
    assert len(data["trials"]) == 2 and data["seed"] == 1
    assert data["best_params"].keys() == {"task_feedback_gain_per_s", "servo_gain_per_s"}
    assert data["split"] == {
        "training": ["short-stroke"],
        "held_out": ["short-stroke"],
        "speeds_m_s": [0.3, 0.75],
    }
    assert "servo_gain:" in (out / "params.yaml").read_text(encoding="utf-8")


def test_run_takes_a_params_file(tmp_path: Path, capsys: pytest.CaptureFixture[str], line: str) -> None:
    """--params with other oil weights changes the run; with the defaults it is the run
    without the option; a bad file is one line, exit 2, and --out is not written."""

    def summary(*options: str) -> dict[str, Any]:
        out = tmp_path / f"run{len(list(tmp_path.iterdir()))}"
        assert main(["run", line, "--out", str(out), *options]) == 0
        capsys.readouterr()
        data: dict[str, Any] = json.loads((out / "summary.json").read_text(encoding="utf-8"))
        return data

    other = tmp_path / "other.yaml"
    other.write_text(
        "format: sprayarm-site/2\nparameters:\n  oil_weights: [37, 78, 10, 39, 25, 25, 12, 9]\n...\n",
        encoding="utf-8",
    )
    same = tmp_path / "same.yaml"
    same.write_text(
        'format: sprayarm-site/2\nparameters:\n  nullspace_gains: ["1 1/s", "1 1/s", "1 1/s"]\n'
        '  servo_gain: "8 1/s"\n...\n',
        encoding="utf-8",
    )
    default = summary()
    changed = summary("--params", str(other))
    assert changed["oil_l"] != default["oil_l"]
    assert changed["params_file"] == str(other) and "params_file" not in default
    assert changed["host_parameters"]["oil_weights"] == "(37, 78, 10, 39, 25, 25, 12, 9)"
    assert changed["host_parameters"]["servo_gain"] == "8 1/s"
    same_run = summary("--params", str(same))
    assert same_run["oil_l"] == default["oil_l"]
    assert same_run["tracking_error_max_m"] == default["tracking_error_max_m"]
    bad = tmp_path / "bad.yaml"
    bad.write_text("format: sprayarm-site/2\nparameters:\n  oil_weights: [1, 2]\n...\n", encoding="utf-8")
    out = tmp_path / "bad-run"
    assert main(["run", line, "--out", str(out), "--params", str(bad)]) == 2
    err = _error(capsys)
    assert err.startswith("sprayarm run: ") and "bad.yaml" in err and "oil_weights" in err
    assert main(["run", line, "--out", str(out), "--params", str(tmp_path / "none.yaml")]) == 2
    assert "the site file does not exist" in _error(capsys)
    assert not out.exists()
