"""Automatic mode: distance and normal kept from the scan, refusal without a scan, stop
at the edge of the scanned area, and the closed loop following it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sprayarm.control import ControlUnit, Mode
from sprayarm.control.automatic import AutomaticConfig, automatic_poses, wall_deviations
from sprayarm.errors import InputError
from sprayarm.plan.paths import path_table_from
from sprayarm.sim.run import run_scenario
from sprayarm.sim.scenario import ArcPath, Scenario
from sprayarm.tunnel.wall_model import WallGrid, fit_wall

RADIUS = 5.25


def bumpy_wall_model():  # type: ignore[no-untyped-def]
    """A scanned wall with 0.1 m bumps, stations 7-9 m, angles -0.6..0.6 rad."""
    rng = np.random.default_rng(4)
    x = rng.uniform(7.0, 9.0, 150_000)
    a = rng.uniform(-0.6, 0.6, 150_000)
    r = RADIUS + 0.1 * np.sin(1.5 * x) * np.cos(2.0 * a) + rng.normal(0, 0.002, len(x))
    points = np.column_stack([x, r * np.sin(a), 2.2 + r * np.cos(a)])
    return fit_wall(points, WallGrid(7.0, 9.0, 40, -0.6, 0.6, 60))


MODEL = bumpy_wall_model()


def deflections(seconds: float, along: float, around: float, dt: float = 1e-3) -> np.ndarray:
    return np.tile([along, around], (round(seconds / dt), 1))


def test_keeps_distance_and_normal_from_the_scan() -> None:
    """Pushing along the tunnel and along the profile: every commanded pose is 1.5 m from
    the measured wall along its jet and the jet is normal to it."""
    commands = np.vstack([deflections(2.0, 1.0, 0.0), deflections(2.0, 0.0, -1.0)])
    run = automatic_poses(MODEL, commands, 7.5, 0.2)
    moved = np.linalg.norm(run.poses[-1, :3] - run.poses[0, :3])
    assert moved > 0.6
    stats = wall_deviations(MODEL, run.poses[::50], 1.5)
    assert stats["distance_error_max_m"] < 2e-3
    assert stats["angle_error_max_rad"] < math.radians(0.5)


def test_refuses_without_a_scan_and_stops_at_its_edge() -> None:
    """No scan or a start outside it: refused. Pushing past the edge: the nozzle holds at
    the last known wall point."""
    with pytest.raises(InputError, match="no wall scan"):
        automatic_poses(None, deflections(1.0, 1.0, 0.0), 8.0, 0.0)
    with pytest.raises(InputError, match="outside the scanned area"):
        automatic_poses(MODEL, deflections(1.0, 1.0, 0.0), 9.5, 0.0)
    run = automatic_poses(MODEL, deflections(6.0, 1.0, 0.0), 8.0, 0.0)  # 1.8 m asked, 1 m known
    assert run.held_at_edge > 2000
    assert run.wall_coordinates[:, 0].max() <= 9.0
    unit = ControlUnit(scan_valid=lambda: False)
    unit.tick(0.0, 0.0)
    assert not unit.select_mode(Mode.AUTOMATIC, 0.0).accepted
    unit = ControlUnit(scan_valid=lambda: MODEL.covered_fraction > 0.5)
    unit.tick(0.0, 0.0)
    assert unit.select_mode(Mode.AUTOMATIC, 0.0).accepted


def test_rejected_commands_hold() -> None:
    """A NaN or out-of-range deflection row is rejected whole: the nozzle ramps to a stop
    (0.6 m/s^2) instead of going on."""
    commands = deflections(1.5, 1.0, 0.0)
    commands[600:1400] = np.nan
    commands[1450] = [2.0, 0.0]
    run = automatic_poses(MODEL, commands, 7.5, 0.0)
    assert run.rejected == 801
    stations = run.wall_coordinates[:, 0]
    assert stations[1300] - stations[1200] < 1e-9  # stopped well within the rejected span
    assert stations[599] - stations[499] > 0.02  # moving at 0.3 m/s before


def test_closed_loop_keeps_the_stand_off() -> None:
    """The automatic mode's poses through the closed loop (null-space method, hydraulics):
    the real nozzle stays within 10 mm of the 1.5 m stand-off and 1 deg of the normal."""
    commands = np.vstack([deflections(0.5, 0.0, 0.0), deflections(3.0, 0.8, 0.0), deflections(3.0, 0.0, 0.8)])
    run = automatic_poses(MODEL, commands, 7.4, -0.3, config=AutomaticConfig(max_speed_m_s=0.25))
    table = path_table_from(run.poses, (len(run.poses) - 1) * 1e-3, "automatic mode")
    placeholder = ArcPath(station_m=8.0, from_rad=0.0, to_rad=0.1, stand_off_m=1.5, speed_m_s=0.3)
    result = run_scenario(Scenario(name="automatic", trajectory=placeholder, seed=3), path=table)
    assert result.summary["completed"]
    stats = wall_deviations(MODEL, result.x[::20], 1.5)
    assert stats["samples"] > 100
    assert stats["distance_error_max_m"] < 10e-3
    assert stats["angle_error_max_rad"] < math.radians(1.0)
