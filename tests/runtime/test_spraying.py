"""The layer a live session sprays (runtime.spraying through runtime.controller): all the
concrete that flowed is accounted for, it lands where the jet meets the rock, and the
host's concrete flow sets how much."""

from __future__ import annotations

import numpy as np
import pytest

from sprayarm.robot import load_robot
from sprayarm.robot.jet import jets_of
from sprayarm.runtime.controller import LiveController
from sprayarm.runtime.measuring import Site

ROBOT = load_robot()


@pytest.fixture(scope="module")
def site() -> Site:
    return Site.check_tunnel(ROBOT, seed=0)


def _spray(site: Site, flow: str, seconds: float) -> tuple[LiveController, float]:
    """The Cartesian mode along the tunnel with the pump on for `seconds`: the controller
    and the time concrete flowed [s] (from its spray_pass events)."""
    controller = LiveController(robot=ROBOT, site=site)
    assert controller.set_parameter("concrete_flow_m3s", flow).accepted
    for action in ("mode_cartesian", "press_enable"):
        controller.request(action)
    controller.submit(np.zeros(6))
    for _ in range(20):
        controller.tick()
    controller.request("pump_on")
    for k in range(round(seconds / controller.dt)):
        if k % 20 == 0:
            controller.submit(np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0]))
        controller.tick()
    controller.request("pump_off")
    for _ in range(50):
        controller.tick()
    passes = [e for e in controller.events if e.kind == "spray_pass"]
    assert [e.detail for e in passes] == ["start", "end"]
    return controller, passes[1].t_s - passes[0].t_s


def test_every_drop_that_flowed_is_on_the_wall_rebound_or_overspray(site: Site) -> None:
    controller, flowing_s = _spray(site, "10 m3/h", 2.0)
    assert controller.spray is not None
    result = controller.spray.result()
    assert flowing_s > 1.5  # the nozzle moved (concrete flows only then)
    assert result.sprayed_m3 == pytest.approx(flowing_s * 10.0 / 3600.0, rel=1e-9)
    assert abs(result.balance_m3) < 1e-12 and result.on_wall_m3 > 0.5 * result.sprayed_m3
    # the layer is where the jet meets the rock
    x = controller.last.x
    hit = site.wall.cast(x[None, :3], jets_of(x[None, :])).points[0]
    centres = controller.spray.deposition.cells.centres
    thickest = centres[int(np.argmax(controller.spray.thickness_m))]
    assert np.linalg.norm(thickest[1:] - hit[1:]) < 0.5  # across the tunnel; along it the nozzle moved
    far = np.linalg.norm(centres - hit, axis=1) > 4.0
    assert controller.spray.thickness_m[far].max() == 0.0
    figures = controller.spray.figures()
    assert figures["max_thickness_mm"] == pytest.approx(1000.0 * controller.spray.thickness_m.max())


def test_the_hosts_concrete_flow_sets_the_concrete(site: Site) -> None:
    low, low_s = _spray(site, "5 m3/h", 1.0)
    high, high_s = _spray(site, "20 m3/h", 1.0)
    assert low.spray is not None and high.spray is not None
    assert low_s == pytest.approx(high_s)  # the same motion
    assert high.spray.result().sprayed_m3 == pytest.approx(4.0 * low.spray.result().sprayed_m3, rel=1e-9)


def test_without_a_site_nothing_is_sprayed_on_a_wall() -> None:
    assert LiveController(robot=ROBOT).spray is None
