"""The pump monitor (control.pump.PumpMonitor) and the live controller planning with the
flow the pump gives: a supply factor below 1 reveals the pump's flow at once, the
estimate recovers while the pump keeps up, the planning limit follows it down at once
and up in steps; the live controller slows the nozzle to a weak pump (on its path) and
holds with a fault below the minimum."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sprayarm.control.pump import RAISE_STEP, RECOVER_S, PumpMonitor
from sprayarm.errors import InputError
from sprayarm.runtime.controller import LiveController

LIMIT = 160 / 60_000  # [m^3/s]
MINIMUM = 16 / 60_000
DT = 1e-3


def test_a_saturated_pump_reveals_its_flow_and_recovers_while_it_keeps_up() -> None:
    monitor = PumpMonitor(LIMIT, minimum_m3s=MINIMUM, dt=DT)
    assert monitor.report(0.5 * LIMIT, 1.0) == (LIMIT, False, False)  # keeps up: nothing learned
    state = monitor.report(0.9 * LIMIT, 0.4)  # the valves share what the pump gives
    assert state.saturated and state.available_m3s == pytest.approx(0.36 * LIMIT, rel=1e-12)
    ticks = 100
    state = monitor.report(np.full(ticks, 0.1 * LIMIT), np.ones(ticks))  # keeps up again
    recovered = 0.36 * LIMIT + ticks * LIMIT * DT / RECOVER_S
    assert not state.saturated and state.available_m3s == pytest.approx(recovered, rel=1e-12)
    state = monitor.report(np.full(10_000, 0.0), np.ones(10_000))
    assert state.available_m3s == LIMIT  # never beyond the set limit
    state = monitor.report(0.5 * LIMIT, 0.05)  # a dead pump
    assert state.low and state.available_m3s < MINIMUM


def test_reports_without_the_pump_figures_are_skipped() -> None:
    monitor = PumpMonitor(LIMIT, minimum_m3s=MINIMUM, dt=DT)
    monitor.report(LIMIT, 0.5)
    assert monitor.report(np.nan, np.nan) == (0.5 * LIMIT, True, False)


@settings(max_examples=50, deadline=None)
@given(
    demand=st.lists(st.floats(0.0, 2.0), min_size=1, max_size=50),
    supply=st.floats(0.05, 1.0),
)
def test_the_estimate_stays_within_the_limit_and_above_what_was_delivered(
    demand: list[float], supply: float
) -> None:
    monitor = PumpMonitor(LIMIT, minimum_m3s=MINIMUM, dt=DT)
    for share in demand:
        wanted = share * LIMIT
        factor = min(1.0, supply * LIMIT / wanted) if wanted > 0 else 1.0  # a pump giving supply x LIMIT
        state = monitor.report(wanted, factor)
        assert 0.0 <= state.available_m3s <= LIMIT
        assert state.available_m3s >= min(wanted * factor, LIMIT) * (1 - 1e-12)  # it gave that much


def test_the_planning_limit_falls_at_once_and_rises_in_steps() -> None:
    monitor = PumpMonitor(LIMIT, minimum_m3s=MINIMUM, dt=DT)
    monitor.report(LIMIT, 0.3)
    assert monitor.planning_limit(LIMIT) == pytest.approx(0.3 * LIMIT)
    monitor.report(0.0, 1.0)  # recovers by one tick's share
    assert monitor.planning_limit(0.3 * LIMIT) == pytest.approx(0.3 * LIMIT)  # not yet a step
    monitor.report(np.zeros(round(RAISE_STEP * RECOVER_S / DT)), np.ones(round(RAISE_STEP * RECOVER_S / DT)))
    assert monitor.planning_limit(0.3 * LIMIT) > (0.3 + RAISE_STEP) * LIMIT


def test_bad_settings_are_refused() -> None:
    with pytest.raises(InputError, match="minimum_m3s"):
        PumpMonitor(LIMIT, minimum_m3s=LIMIT, dt=DT)
    with pytest.raises(InputError, match="dt"):
        PumpMonitor(LIMIT, minimum_m3s=MINIMUM, dt=0.0)


def _pump_at(controller: LiveController, share: float) -> None:
    packed = controller.plant_params.hydraulics.copy()
    packed[1] = controller.hydraulics.pump.max_flow_m3s * share
    controller.plant_params = controller.plant_params._replace(hydraulics=packed)


def _push(controller: LiveController, ticks: int, axes: tuple[float, ...]) -> None:
    for tick in range(ticks):
        if tick % 20 == 0:
            controller.submit(axes)
        controller.tick()


def test_the_live_controller_plans_with_a_weak_pump_and_holds_on_a_dead_one() -> None:
    controller = LiveController(seed=1)
    controller.request("mode_cartesian")
    controller.request("press_enable")
    _push(controller, 100, (0.0,) * 6)
    push = (0.0, 1.0, 1.0, 0.0, 0.0, 0.0)
    _push(controller, 800, push)
    assert controller.controller.pump_limit == pytest.approx(LIMIT * 0.9)  # the set limit x cap margin
    _pump_at(controller, 0.3)
    start = controller.k
    _push(controller, 1500, push)
    limited = [e for e in controller.events if e.kind == "pump_limited" and e.tick >= start]
    assert limited and "48 L/min" in limited[0].detail
    assert controller.controller.pump_limit < 0.4 * LIMIT
    rows = [controller.logs.row(k) for k in range(start, controller.k)]
    assert controller.logs.arrays.position_error_m[rows].max() < 0.02  # slowed on its path
    assert controller.fault is None
    _pump_at(controller, 0.05)
    _push(controller, 500, push)
    faults = [e for e in controller.events if e.kind == "fault" and e.tick >= start]
    assert faults and "below the minimum" in faults[0].detail and faults[0].who == "supervisor"
    assert controller.unit_final()["fault"] is not None
