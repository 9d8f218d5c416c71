"""The live modes inside the tick (control.mode_kernels) against their plain-Python
references: the Cartesian map of control.modes.CartesianMode, the receiver-clock
watchdog of control.watchdog.CommandWatchdog with its neutral rule, and the automatic
mode of control.automatic.automatic_poses."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sprayarm.control import CartesianConfig, CartesianMode, CommandWatchdog, Frame
from sprayarm.control.automatic import AutomaticConfig, automatic_poses
from sprayarm.control.mode_kernels import (
    COUNT_HELD,
    COUNT_REJECTED,
    COUNT_STALE,
    NOZZLE_FRAME,
    VEHICLE_FRAME,
    InputStream,
    automatic_params,
    automatic_tick,
    cartesian_params,
    cartesian_tick,
    cartesian_xdot,
    mode_state,
    wall_pose,
    watchdog,
)
from sprayarm.tunnel.wall_model import WallGrid, fit_wall

START = np.array([7.5, 0.0, 5.8, 0.0, 0.0])
DT = 1e-3
unit = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(
    deflection=st.lists(unit, min_size=6, max_size=6),
    alpha=st.floats(-3.0, 3.0),
    beta=st.floats(-1.56, 1.56),
    nozzle=st.booleans(),
)
def test_cartesian_map_matches_the_cartesian_mode(
    deflection: list[float], alpha: float, beta: float, nozzle: bool
) -> None:
    """Deadband, scaling, frame, TCP cap, singular slow-down and roll: the compiled map
    gives the task velocity of CartesianMode.step to 1e-12."""
    config = CartesianConfig(max_linear_speed=0.25, max_angular_speed=0.35, max_tcp_speed=0.3, deadband=0.07)
    params = cartesian_params(
        max_linear_speed=0.25, max_angular_speed=0.35, max_tcp_speed=0.3, deadbands=np.full(6, 0.07),
        frame=NOZZLE_FRAME if nozzle else VEHICLE_FRAME,
    )  # fmt: skip
    pose = np.array([7.0, 0.0, 5.0, alpha, beta])
    expected = CartesianMode(config).step(deflection, pose, frame=Frame.NOZZLE if nozzle else Frame.VEHICLE)
    got = np.empty(5)
    cartesian_xdot(params, np.array(deflection), alpha, beta, got)
    np.testing.assert_allclose(got, expected.xdot, rtol=0, atol=1e-12)


def stream_of(times: np.ndarray, samples: np.ndarray, timeout: float = 0.1) -> InputStream:
    return InputStream(
        np.asarray(times, dtype=float), np.asarray(samples, dtype=float), timeout, float(times[0])
    )


@settings(max_examples=60, deadline=None)
@given(
    gaps=st.lists(st.sampled_from([20, 20, 20, 50, 300]), min_size=5, max_size=60),
    values=st.lists(st.sampled_from([0.0, 0.01, 0.6, -1.0, math.nan, 1.5]), min_size=60, max_size=60),
)
def test_watchdog_matches_the_command_watchdog(gaps: list[int], values: list[float]) -> None:
    """On the receiver's clock, with the neutral rule: every tick the compiled watchdog
    gives the command the library's CommandWatchdog gives (fed only accepted samples,
    as its contract asks), rejected samples as no command. Samples arrive on ticks
    (gaps in ticks), so that both clocks read the same numbers."""
    times = np.cumsum([0, *gaps]) * DT
    samples = np.zeros((len(times), 6))
    samples[:, 0] = values[: len(times)]
    stream = stream_of(times, samples)
    bands = np.full(6, 0.05)
    state = mode_state(START)
    reference: CommandWatchdog[np.ndarray] = CommandWatchdog(
        0.1, is_neutral=lambda c: bool((np.abs(c) <= 0.05).all())
    )
    fed = 0
    newest_ok = True
    for k in range(round((times[-1] + 0.3) / DT)):
        now = k * DT
        while fed < len(times) and times[fed] <= now + 1e-12:
            newest_ok = bool((np.abs(samples[fed]) <= 1.0).all())
            if newest_ok:
                reference.feed(samples[fed], times[fed])
            fed += 1
        status = watchdog(stream, now, bands, state)
        expected = reference.check(now)
        if not newest_ok and fed and now - times[fed - 1] <= 0.1:
            assert status == -1
            continue
        if expected.fresh:
            assert status == 1
            np.testing.assert_array_equal(state.command[:6], expected.command)
        else:
            assert status == 0
            assert not state.command.any()


def test_a_stream_lost_while_deflected_resumes_only_after_neutral() -> None:
    """Deflected, silent for 1 s, back deflected: no motion until a neutral sample."""
    times = np.r_[np.arange(0.0, 1.0, 0.02), np.arange(2.0, 3.0, 0.02), np.arange(3.0, 4.0, 0.02)]
    samples = np.zeros((len(times), 6))
    samples[:, 0] = 1.0
    samples[(times >= 2.0) & (times < 3.0), 0] = 1.0  # back deflected after the gap
    samples[(times >= 3.0) & (times < 3.1), 0] = 0.0  # neutral: motion allowed again
    samples[times >= 3.1, 0] = 1.0
    samples[0, 0] = 0.0  # neutral first: the stream starts armed
    stream = stream_of(times, samples)
    params = cartesian_params(max_linear_speed=0.2)
    state = mode_state(START)
    x = []
    for k in range(round(4.0 / DT)):
        cartesian_tick(params, stream, k * DT, DT, state, DT)
        x.append(state.x_cmd[0])
    x = np.array(x)
    after_gap = (np.arange(len(x)) * DT >= 2.0) & (np.arange(len(x)) * DT < 3.0)
    assert np.ptp(x[after_gap]) < 1e-12  # still deflected after the loss: holds
    assert x[-1] - x[round(3.05 / DT)] > 0.1  # after the neutral sample it moves again
    assert state.counts[COUNT_STALE] > 1000


def test_rejected_samples_ramp_the_command_down_and_are_counted() -> None:
    """0.2 s of corrupt samples: no command (the velocity ramps down); longer than the
    timeout, so the stream was lost: it moves again after a neutral sample."""
    times = np.arange(0.0, 2.0, 0.02)
    samples = np.zeros((len(times), 6))
    samples[1:, 0] = 0.5
    samples[50:60, 0] = np.nan  # 0.2 s of corrupt samples
    samples[60, 0] = 0.0  # the operator lets go: neutral
    stream = stream_of(times, samples)
    params = cartesian_params()
    state = mode_state(START)
    speed = []
    for k in range(round(2.0 / DT)):
        cartesian_tick(params, stream, k * DT, DT, state, DT)
        speed.append(state.xdot[0])
    steady = 0.3 * (0.5 - 0.05) / (1 - 0.05)
    assert speed[990] == pytest.approx(steady, rel=1e-9)
    assert speed[1190] < steady - 0.1
    assert speed[1700] == pytest.approx(steady, rel=1e-9)
    assert state.counts[COUNT_REJECTED] == 200


def test_only_what_the_arm_followed_is_taken() -> None:
    """An arm that follows a fraction of each tick's step: the command moves that
    fraction of its step and its velocity falls to what the arm achieved, so the command
    never runs ahead of the arm (a released stick stops it within the ramp)."""
    times = np.arange(0.0, 1.0, 0.02)
    samples = np.zeros((len(times), 6))
    samples[1:, 0] = 1.0
    stream = stream_of(times, samples)
    params = cartesian_params(max_linear_speed=0.2)
    state = mode_state(START)
    rng = np.random.default_rng(1)
    for k in range(1000):
        fraction = rng.uniform(0.0, 1.0)
        before = state.x_cmd.copy()
        cartesian_tick(params, stream, k * DT, DT, state, fraction * DT)
        step = state.table_x[1] - state.table_x[0]  # this tick's commanded step
        np.testing.assert_allclose(state.x_cmd - before, fraction * step, atol=1e-15)
        np.testing.assert_allclose(state.xdot, fraction * step / DT, rtol=1e-9, atol=1e-15)


def wall_model():  # type: ignore[no-untyped-def]
    """A measured cylinder of radius 5 m about (y 0, z 1.2), stations 7-9 m, angles -0.6..0.6."""
    rng = np.random.default_rng(3)
    stations = rng.uniform(7.0, 9.0, 40_000)
    angles = rng.uniform(-0.6, 0.6, 40_000)
    points = np.column_stack([stations, 5.0 * np.sin(angles), 1.2 + 5.0 * np.cos(angles)])
    grid = WallGrid(7.0, 9.0, 20, -0.6, 0.6, 24, centre_y_m=0.0, centre_z_m=1.2)
    return fit_wall(points, grid)


def test_automatic_mode_matches_automatic_poses() -> None:
    """With an arm that follows every step, the compiled automatic mode commands the poses
    of control.automatic.automatic_poses (wall point, stand-off, jet against the normal,
    the hold at the scan's edge) to 1e-9."""
    model = wall_model()
    times = np.arange(0.0, 4.0, 0.02)
    samples = np.zeros((len(times), 6))
    samples[1:, 0] = 1.0  # along the tunnel: reaches the scan's edge at 9 m
    samples[1:, 1] = -0.4
    config = AutomaticConfig(stand_off_m=1.5, max_speed_m_s=0.5, deadband=0.05)
    ticks = round(4.0 / DT)
    reference = automatic_poses(
        model, np.repeat(samples[:, :2], 20, axis=0)[:ticks], 8.0, 0.1, dt=DT, config=config
    )
    params = automatic_params(model, stand_off_m=1.5, max_speed_m_s=0.5, deadband=0.05)
    start = np.empty(5)
    assert wall_pose(params, 8.0, 0.1, start)
    state = mode_state(start, (8.0, 0.1))
    stream = stream_of(times, samples)
    poses = []
    for k in range(ticks):
        poses.append(state.x_cmd.copy())
        automatic_tick(params, stream, k * DT + 1e-9, DT, np.full(6, 0.05), state, DT)
    np.testing.assert_allclose(np.array(poses), reference.poses, atol=1e-9)
    assert state.counts[COUNT_HELD] > 0
