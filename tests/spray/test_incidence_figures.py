"""The figures docs/spray.md gives for the incidence factor, measured: the concrete a
flat wall tilted against the jet receives, as a share of what was sprayed (less the
4-sigma cut-off tail), with the printed (axis) and the default (ray) incidence."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sprayarm.spray import Deposition, ReboundCurve, SprayModel, flat_wall

TAIL = math.exp(-8.0)  # share of a 2D Gaussian beyond 4 sigma
# large enough for the whole cut-off cone at 60 deg (its far edge 87 deg off the normal)
WALL = flat_wall(width_m=80.0, height_m=6.0, cell_m=0.03, normal=(1.0, 0.0, 0.0))
DOCUMENTED = {  # (circling, tilt [deg]) -> excess of the axis form [%], as docs/spray.md prints it
    ("effective", 40.0): 1.2,
    ("effective", 60.0): 5.9,
    ("none", 40.0): 0.7,
    ("none", 60.0): 3.3,
}


def excess(circling: str, incidence: str, tilt_deg: float) -> float:
    """Received over sprayed (less the tail), minus 1, in %."""
    theta = math.radians(tilt_deg)
    jet = np.array([-math.cos(theta), math.sin(theta), 0.0])
    nozzle = np.array([1.5, -1.5 * math.tan(theta), 0.0])  # 1.5 m from the wall along its normal
    model = SprayModel(rebound=ReboundCurve.zero(), circling=circling, incidence=incidence)  # type: ignore[arg-type]
    received = Deposition(WALL, model).rate(nozzle, jet, flow_m3s=1.0).on_wall_m3
    return 100.0 * (received / (1.0 - TAIL) - 1.0)


@pytest.mark.parametrize(("circling", "tilt_deg"), list(DOCUMENTED))
def test_the_printed_form_gives_the_documented_excess(circling: str, tilt_deg: float) -> None:
    assert excess(circling, "axis", tilt_deg) == pytest.approx(DOCUMENTED[circling, tilt_deg], abs=0.05)


@pytest.mark.parametrize(("circling", "tilt_deg"), list(DOCUMENTED))
def test_the_ray_form_receives_the_whole_jet(circling: str, tilt_deg: float) -> None:
    assert abs(excess(circling, "ray", tilt_deg)) <= 0.005


@pytest.mark.parametrize(("circling", "documented"), [("effective", 1.6), ("none", 1.0)])
def test_dividing_by_the_distance_to_the_cell_would_lose_the_documented_share(
    circling: str, documented: float
) -> None:
    """-(s - p) . n / |s - p| instead of / l, on a square wall at 1.5 m: the ray form's
    layer times l / |s - p| per cell."""
    square = flat_wall(width_m=4.0, height_m=4.0, cell_m=0.01, normal=(1.0, 0.0, 0.0))
    nozzle = np.array([1.5, 0.0, 0.0])
    model = SprayModel(rebound=ReboundCurve.zero(), circling=circling)  # type: ignore[arg-type]
    layer = Deposition(square, model).rate(nozzle, [-1.0, 0.0, 0.0], flow_m3s=1.0).thickness_m
    shrink = 1.5 / np.linalg.norm(square.centres - nozzle, axis=1)
    lost = 100.0 * (1.0 - float((layer * shrink) @ square.areas) / float(layer @ square.areas))
    assert lost == pytest.approx(documented, abs=0.05)
