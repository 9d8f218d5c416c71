"""The headless demo runs and follows its wall path."""

from __future__ import annotations

import numpy as np

from sprayarm.cli import main
from sprayarm.sim.demo import WallPath, format_summary, run_demo


def test_demo_follows_the_wall_path() -> None:
    """A shortened, fast demo path (1 m/s) at 1 kHz: the nozzle stays within 0.5 mm of
    the path (explicit Euler lag) and the jet within 0.01 deg; the summary names every
    joint."""
    path = WallPath(arc_from_rad=-0.5, arc_to_rad=0.5, stroke_m=0.5, speed_m_s=1.0)
    summary = run_demo(path=path)
    assert summary.tracking_error_max_m < 5e-4
    assert np.degrees(summary.angle_error_max_rad) < 0.01
    assert summary.path_length_m > 4.0  # 3.75 m of arc and 0.5 m of stroke
    text = format_summary(summary)
    for name in summary.joint_names:
        assert name in text


def test_cli_demo_prints_a_summary(capsys: object) -> None:
    """`sprayarm demo --kinematics` exits 0 and prints the tracking error."""
    assert main(["demo", "--kinematics"]) == 0
    out = capsys.readouterr().out  # type: ignore[attr-defined]
    assert "tracking error" in out
    assert "kinematics only: the joint setpoints are taken as the joint positions (no hydraulics" in out
