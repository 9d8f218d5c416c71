"""The headless demo runs and follows its wall path."""

from __future__ import annotations

import numpy as np

from sprayarm.cli import main
from sprayarm.sim.demo import WallPath, format_summary, run_demo


def test_demo_follows_the_wall_path() -> None:
    """A shortened demo path (nozzle at about 2 m/s) at 200 Hz: the nozzle stays within 1 mm
    of the path (explicit Euler lag) and
    the jet within 0.01 deg; the summary names every joint."""
    path = WallPath(arc_duration_s=4.0, stroke_duration_s=2.0)
    summary = run_demo(control_rate_hz=200.0, path=path)
    assert summary.tracking_error_max_m < 1e-3
    assert np.degrees(summary.angle_error_max_rad) < 0.01
    assert summary.path_length_m > 3.0
    text = format_summary(summary)
    for name in summary.joint_names:
        assert name in text


def test_cli_demo_prints_a_summary(capsys: object) -> None:
    """`sprayarm demo` exits 0 and prints the tracking error."""
    assert main(["demo"]) == 0
    out = capsys.readouterr().out  # type: ignore[attr-defined]
    assert "tracking error" in out
