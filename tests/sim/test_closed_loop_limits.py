"""No setpoint ever asks a joint beyond its limit (safety): paths the arm cannot follow
within its joint limits are slowed, then stopped with a fault, with both methods; a run
whose nozzle leaves its reference by more than the tolerance is not completed."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sprayarm.control.params import LIMIT_MARGIN_M, LIMIT_MARGIN_RAD
from sprayarm.hydraulics.oil import paper_coefficients
from sprayarm.robot import load_robot
from sprayarm.sim.run import TRACKING_TOLERANCE_M, run_scenario, summarise
from sprayarm.sim.scenario import LinePath, Scenario

ROBOT = load_robot()
MARGIN = np.where(ROBOT.prismatic, LIMIT_MARGIN_M, LIMIT_MARGIN_RAD)

# along the tunnel far beyond the arm's reach (it reaches to about 9.5 m)
OUT_OF_REACH = LinePath(start=(7.5, 0.0, 5.8, 0.0, 0.0), end=(13.0, 0.0, 5.8, 0.0, 0.0), speed_m_s=0.3)
# the jet turned to beta = 90 deg (along the tunnel axis): alpha and the roll coincide
JET_ALONG_AXIS = LinePath(
    start=(8.0, 1.0, 5.0, 0.0, 0.0), end=(8.3, 1.0, 5.0, 0.0, math.radians(90.0)), speed_m_s=0.3
)


@pytest.mark.parametrize("method", ["nullspace", "constrained"])
@pytest.mark.parametrize("path", [OUT_OF_REACH, JET_ALONG_AXIS], ids=["out of reach", "beta 90 deg"])
def test_setpoints_stay_within_the_joint_limits(method: str, path: LinePath) -> None:
    run = run_scenario(Scenario(name="limits", trajectory=path, method=method, seed=5))  # type: ignore[arg-type]
    lower, upper = ROBOT.lower + MARGIN, ROBOT.upper - MARGIN
    assert np.all(run.q_set >= lower - 1e-9), ROBOT.joint_names[int(np.argmin((run.q_set - lower).min(0)))]
    assert np.all(run.q_set <= upper + 1e-9), ROBOT.joint_names[int(np.argmin((upper - run.q_set).min(0)))]
    # the true joints follow the setpoints: within the margin of the limits (no hard stop hit)
    assert np.all(run.q >= ROBOT.lower - 1e-6) and np.all(run.q <= ROBOT.upper + 1e-6)
    assert run.summary["completed"] is False
    assert run.fault is not None  # stopped with a fault, never "completed" with a large error


def test_a_run_beyond_the_tracking_tolerance_is_not_completed() -> None:
    """The same completed run with one tick 0.1 m off its reference (no fault: below the
    supervisor's 0.2 m) is not completed."""
    line = LinePath(start=(7.5, 0.0, 5.8, 0.0, 0.0), end=(8.5, 0.0, 5.8, 0.0, 0.0), speed_m_s=0.3)
    run = run_scenario(Scenario(name="tolerance", trajectory=line, seed=5))
    assert run.summary["completed"] and run.figures is not None
    weights = paper_coefficients(ROBOT)
    args = (run.figures.nominal_path_duration_s, run.figures.path_length_m, 1.0, 1e-3, weights)
    assert summarise(run, *args).completed
    error = run.position_error_m.copy()
    error[len(error) // 2] = 2 * TRACKING_TOLERANCE_M
    assert not summarise(dataclasses.replace(run, position_error_m=error), *args).completed
