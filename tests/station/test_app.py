"""The station as a command: served until SIGINT, then the session ends cleanly; a bad
start is refused before anything is served."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from sprayarm.runtime.protocol import ProtocolReader
from sprayarm.station.__main__ import main

SRC = Path(__file__).resolve().parents[2] / "src"


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def test_served_until_sigint_then_the_protocol_is_closed(tmp_path: Path) -> None:
    port, out = free_port(), tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": f"{SRC}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    process = subprocess.Popen(
        [sys.executable, "-m", "sprayarm.station", "--port", str(port), "--out", str(out)],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=1.0) as answer:
                    assert answer.status == 200
                    break
            except OSError:
                assert process.poll() is None, process.communicate()[0]
                time.sleep(0.1)
        else:
            pytest.fail("the page was not served within 120 s")
        while not (out / "protocol.sqlite").exists() and time.monotonic() < deadline:
            time.sleep(0.1)  # the controller is up: its protocol is open
        time.sleep(1.0)
    finally:
        process.send_signal(signal.SIGINT)
        output, _ = process.communicate(timeout=60)
    assert process.returncode == 0, output
    assert f"http://127.0.0.1:{port}" in output and "ended after" in output
    reader = ProtocolReader(out / "protocol.sqlite")
    try:
        (session,) = reader.sessions()
    finally:
        reader.close()
    assert session.ended_t_s is not None and session.figures is not None and session.figures.ticks > 100


def test_another_address_without_a_token_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["--host", "0.0.0.0", "--out", str(tmp_path / "out")]) == 2
    assert "--token" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_a_missing_replay_file_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--replay", str(tmp_path / "none.sqlite")]) == 2
    assert "not a file" in capsys.readouterr().err
