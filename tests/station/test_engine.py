"""The engine's shared frame: what the controller process writes the page reads back."""

from __future__ import annotations

import numpy as np
import pytest

from sprayarm.runtime.controller import Telemetry
from sprayarm.station.adapter import UnitView
from sprayarm.station.engine import FrameLayout, telemetry_of, unit_of


def test_a_frame_reads_back_as_written() -> None:
    n = 8
    rng = np.random.default_rng(11)
    layout = FrameLayout(n)
    buffer = np.zeros(layout.size)
    assert layout.read(buffer) is None  # before the first tick
    telemetry = Telemetry(
        t_s=1.234, mode="cartesian", q=rng.normal(size=n), q_set=rng.normal(size=n),
        valve_command=rng.uniform(-1, 1, n), flows_m3s=rng.uniform(0, 1e-3, n), pump_demand_m3s=2e-3,
        tracking_error_m=0.004, angle_error_rad=0.01, limited_by=3, fault="following error",
        x=rng.normal(size=5), x_ref=rng.normal(size=5),
    )  # fmt: skip
    unit = UnitView(
        mode="cartesian", state="fault", lamps=frozenset({"mode_cartesian", "fault", "pump"}),
        motion_allowed=False, pump_on=True, measuring=False, estop_latched=False, fault="following error",
    )  # fmt: skip
    axes = np.array([0.5, 0, 0, 0, -0.5, 0])
    layout.write(buffer, 42, telemetry, unit, 3e-6, axes)
    copy = layout.read(buffer)
    assert copy is not None and int(copy[0]) % 2 == 0 and int(copy[1]) == 42
    assert unit_of(copy, "following error") == unit
    back = telemetry_of(copy, layout, unit.mode, unit.fault)
    for name in ("q", "q_set", "valve_command", "flows_m3s", "x", "x_ref"):
        np.testing.assert_array_equal(getattr(back, name), getattr(telemetry, name))
    assert (back.t_s, back.limited_by, back.fault) == (1.234, 3, "following error")
    np.testing.assert_array_equal(copy[layout.jog], axes)


def test_a_frame_being_written_is_not_read() -> None:
    layout = FrameLayout(8)
    buffer = np.zeros(layout.size)
    buffer[0] = 3.0  # odd: the writer is in the middle of a frame
    assert layout.read(buffer) is None


def test_the_helpers_of_the_controller_process_run_just_below_the_tick() -> None:
    """lift_helpers: every other thread of the process SCHED_FIFO at the priority given,
    the caller left alone, each thread tried once (skipped where not permitted)."""
    import os
    import threading

    from sprayarm.station.engine import HELPERS_PRIORITY, lift_helpers

    done = threading.Event()
    helper = threading.Thread(target=done.wait, daemon=True)
    helper.start()
    try:
        try:
            os.sched_setscheduler(helper.native_id, os.SCHED_OTHER, os.sched_param(0))
            os.sched_setscheduler(helper.native_id, os.SCHED_FIFO, os.sched_param(1))
        except (OSError, AttributeError):
            pytest.skip("SCHED_FIFO is not permitted here")
        os.sched_setscheduler(helper.native_id, os.SCHED_OTHER, os.sched_param(0))
        before = os.sched_getscheduler(0)
        lifted = lift_helpers(HELPERS_PRIORITY, set())
        assert helper.native_id in lifted and threading.get_native_id() not in lifted
        assert os.sched_getscheduler(helper.native_id) == os.SCHED_FIFO
        assert os.sched_getparam(helper.native_id).sched_priority == HELPERS_PRIORITY
        assert os.sched_getscheduler(0) == before
        os.sched_setscheduler(helper.native_id, os.SCHED_OTHER, os.sched_param(0))
        assert lift_helpers(HELPERS_PRIORITY, lifted) == lifted  # tried once only
        assert os.sched_getscheduler(helper.native_id) == os.SCHED_OTHER
    finally:
        done.set()
        helper.join()
