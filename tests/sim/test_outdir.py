"""Output folders written whole or not at all (sim.outdir): a run killed while it writes,
a rerun into an old folder, a refused run, two runs into one folder, planted links."""

from __future__ import annotations

import hashlib
import json
import os
import select
import shutil
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

import sprayarm
from sprayarm.cli import main
from sprayarm.errors import InputError
from sprayarm.sim.compare import scenarios_dir
from sprayarm.sim.outdir import MANIFEST, output_folder

SHORT = scenarios_dir() / "side-wall-stroke.yaml"  # about 10 s simulated
AREA = scenarios_dir() / "auto-spray-t10.5.yaml"

#: `sprayarm run` in a subprocess that hangs, printing "hanging", at one point of its writing:
#: "summary" (the time series written, summary.json half written) or "rename" (the new folder
#: complete, the previous one moved aside, the new one not yet renamed into place).
HANGING_RUN = """
import os, sys, time
import sprayarm.sim.output as output

where = sys.argv[1]

def hang():
    print("hanging", flush=True)
    time.sleep(600)

def half_summary(summary, path):
    path.write_text('{"scenario": {"name": "side-wall', encoding="utf-8")
    hang()

renames = []
real_rename = os.rename

def rename_then_hang(source, target):
    real_rename(source, target)
    renames.append(target)
    if len(renames) == 1:
        hang()

if where == "summary":
    output.write_summary = half_summary
else:  # the first rename of the run moves the previous folder aside
    os.rename = rename_then_hang
from sprayarm.cli import main
sys.exit(main(sys.argv[2:]))
"""


@pytest.fixture(scope="module")
def previous(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The folder of a complete run of the short scenario (with Parquet time series)."""
    out = tmp_path_factory.mktemp("previous") / "out"
    assert main(["run", str(SHORT), "--out", str(out), "--format", "parquet"]) == 0
    return out


def _copy(previous: Path, tmp_path: Path) -> Path:
    out = tmp_path / "out"
    shutil.copytree(previous, out)
    return out


def _contents(folder: Path) -> dict[str, str]:
    """Every entry of the folder with a hash of its bytes (links not followed)."""
    result = {}
    for entry in sorted(os.scandir(folder), key=lambda e: e.name):
        if entry.is_symlink():
            result[entry.name] = "link to " + os.readlink(entry.path)
        else:
            result[entry.name] = hashlib.sha256(Path(entry.path).read_bytes()).hexdigest()
    return result


@pytest.fixture
def hanging(tmp_path: Path) -> Iterator[list[subprocess.Popen[str]]]:
    """Start HANGING_RUN processes; kills whatever is left at the end of the test."""
    started: list[subprocess.Popen[str]] = []
    yield started
    for process in started:
        if process.poll() is None:
            process.kill()
        process.wait(timeout=30)


def _hang(
    started: list[subprocess.Popen[str]], tmp_path: Path, where: str, out: Path
) -> subprocess.Popen[str]:
    """A `sprayarm run` into `out` that hangs at `where`, once it got there."""
    script = tmp_path / "hanging_run.py"
    script.write_text(HANGING_RUN, encoding="utf-8")
    source = str(Path(sprayarm.__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([source, os.environ.get("PYTHONPATH", "")])}
    process = subprocess.Popen(
        [sys.executable, str(script), where, "run", str(SHORT), "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    started.append(process)
    assert process.stdout is not None
    ready, _, _ = select.select([process.stdout], [], [], 180.0)
    line = process.stdout.readline() if ready else ""
    if line.strip() != "hanging":
        process.kill()
        pytest.fail(f"the run did not reach {where}: {line!r} {process.communicate()[1]}")
    return process


@pytest.mark.parametrize("where", ["summary", "rename"])
def test_a_run_killed_while_it_writes_leaves_the_previous_folder_whole(
    previous: Path, tmp_path: Path, hanging: list[subprocess.Popen[str]], where: str
) -> None:
    """SIGKILL while summary.json is half written, or between moving the previous folder
    aside and renaming the new one in: the previous folder is whole (in place, or put back
    by the next command into the folder), and nothing is half written in it."""
    out = _copy(previous, tmp_path)
    before = _contents(out)
    process = _hang(hanging, tmp_path, where, out)
    os.kill(process.pid, signal.SIGKILL)
    process.wait(timeout=30)
    if where == "summary":
        assert _contents(out) == before
        assert json.loads((out / "summary.json").read_text(encoding="utf-8"))["completed"]
    else:
        assert not out.exists()  # moved aside, beside it
        assert sum(name.startswith(".out.old-") for name in os.listdir(tmp_path)) == 1
    assert any(name.startswith(".out.new-") for name in os.listdir(tmp_path))  # the killed run's
    with pytest.raises(RuntimeError), output_folder(out):  # the next command, failing
        raise RuntimeError("failed")
    assert _contents(out) == before
    assert sorted(os.listdir(tmp_path)) == ["hanging_run.py", "out"]


def test_a_rerun_leaves_no_file_of_the_previous_run(previous: Path, tmp_path: Path) -> None:
    """A rerun with CSV into a folder of a Parquet run that also holds the scans of an
    area run (as the same folder did after an area run): only this run's files remain."""
    out = _copy(previous, tmp_path)
    (out / "scan_before.las").write_bytes(b"LASF from another run")
    assert main(["run", str(SHORT), "--out", str(out)]) == 0
    assert sorted(os.listdir(out)) == [MANIFEST, "report.html", "summary.json", "timeseries.csv"]
    assert json.loads((out / MANIFEST).read_text(encoding="utf-8"))["files"] == [
        "report.html",
        "summary.json",
        "timeseries.csv",
    ]


def test_a_refused_run_leaves_no_file_of_the_previous_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A refused plan (a layer too thin for the arm's speed) into the folder of a sprayed
    area run: exit 3 and the folder holds the scan and the refused summary only."""
    out = tmp_path / "out"
    out.mkdir()
    for name in ("thickness.las", "thickness.ply", "thickness.csv", "report.html", "timeseries.csv"):
        (out / name).write_text("from the previous run", encoding="utf-8")
    (out / "summary.json").write_text('{"status": "sprayed"}', encoding="utf-8")
    scenario = tmp_path / "thin.yaml"
    scenario.write_text(
        AREA.read_text(encoding="utf-8").replace("thickness: 100 mm", "thickness: 5 mm"), encoding="utf-8"
    )
    assert main(["run", str(scenario), "--out", str(out)]) == 3
    assert "refused" in capsys.readouterr().err
    assert sorted(os.listdir(out)) == [MANIFEST, "scan_before.las", "summary.json"]
    assert json.loads((out / "summary.json").read_text(encoding="utf-8"))["status"] == "refused"


def test_a_second_run_into_a_folder_in_use_is_refused(
    previous: Path,
    tmp_path: Path,
    hanging: list[subprocess.Popen[str]],
    capsys: pytest.CaptureFixture[str],
) -> None:
    """While one run writes into `out`, a second exits 2 naming the first's pid; once the
    first is gone (killed: its lock goes with it) the folder can be written again."""
    out = _copy(previous, tmp_path)
    before = _contents(out)
    first = _hang(hanging, tmp_path, "summary", out)
    assert main(["run", str(SHORT), "--out", str(out)]) == 2
    assert f"{out} is in use by another sprayarm run (pid {first.pid})" in capsys.readouterr().err
    assert _contents(out) == before
    first.kill()
    first.wait(timeout=30)
    assert main(["run", str(SHORT), "--out", str(out)]) == 0
    assert sorted(os.listdir(tmp_path)) == ["hanging_run.py", "out"]


def test_links_in_the_previous_folder_are_never_followed(previous: Path, tmp_path: Path) -> None:
    """summary.json and timeseries.csv planted as links to files outside: the rerun
    replaces the links with its own files and leaves the files they pointed to alone."""
    out = _copy(previous, tmp_path)
    outside = tmp_path / "outside"
    outside.mkdir()
    for name in ("summary.json", "timeseries.csv", MANIFEST):
        (outside / name).write_text("precious", encoding="utf-8")
        (out / name).unlink(missing_ok=True)
        (out / name).symlink_to(outside / name)
    assert main(["run", str(SHORT), "--out", str(out)]) == 0
    for name in ("summary.json", "timeseries.csv", MANIFEST):
        assert (outside / name).read_text(encoding="utf-8") == "precious"
        assert not (out / name).is_symlink()
    assert json.loads((out / "summary.json").read_text(encoding="utf-8"))["completed"]


def test_a_linked_folder_inside_is_removed_not_emptied(tmp_path: Path) -> None:
    """A link to a folder outside, planted under a name sprayarm writes: the link is
    removed with the previous folder, the folder it points to and its files stay."""
    out = tmp_path / "out"
    with output_folder(out) as folder:
        (folder.staging / "summary.json").write_text("{}", encoding="utf-8")
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "keep.txt").write_text("precious", encoding="utf-8")
    (out / "report.html").symlink_to(outside, target_is_directory=True)
    with output_folder(out) as folder:  # a link is not a folder: replaced (the link removed)
        (folder.staging / "summary.json").write_text("{}", encoding="utf-8")
    assert (outside / "keep.txt").read_text(encoding="utf-8") == "precious"
    assert sorted(os.listdir(out)) == [MANIFEST, "summary.json"]


def test_the_folder_appears_only_when_the_block_completes(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with output_folder(out) as folder:
        (folder.staging / "summary.json").write_text("{}", encoding="utf-8")
        assert not out.exists()
        assert folder.staging.parent == tmp_path and folder.staging.name.startswith(".out.new-")
        assert (tmp_path / ".out.lock").read_text(encoding="ascii").strip() == str(os.getpid())
        assert folder.final(folder.staging / "summary.json") == out / "summary.json"
    assert sorted(os.listdir(tmp_path)) == ["out"]
    assert sorted(os.listdir(out)) == [MANIFEST, "summary.json"]
    with pytest.raises(KeyboardInterrupt), output_folder(out) as folder:
        (folder.staging / "summary.json").write_text('{"new": ', encoding="utf-8")
        raise KeyboardInterrupt
    assert (out / "summary.json").read_text(encoding="utf-8") == "{}"
    assert sorted(os.listdir(tmp_path)) == ["out"]


def test_a_file_added_during_the_run_is_kept(tmp_path: Path) -> None:
    """A file of someone else's that appears in `out` while the run works: the run does not
    replace the folder (it would delete the file) and says so."""
    out = tmp_path / "out"
    out.mkdir()
    with pytest.raises(InputError, match=r"notes\.txt appeared in it during the run"), output_folder(out):
        (out / "notes.txt").write_text("mine", encoding="utf-8")
    assert os.listdir(out) == ["notes.txt"]
    assert sorted(os.listdir(tmp_path)) == ["out"]


def test_a_folder_that_holds_the_current_folder_is_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "out" / "inner").mkdir(parents=True)
    monkeypatch.chdir(tmp_path / "out" / "inner")
    with pytest.raises(InputError, match="the current folder or one holding it"), output_folder(".."):
        pass
    with pytest.raises(InputError, match="the current folder"), output_folder("."):
        pass
