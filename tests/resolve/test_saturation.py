"""Path-keeping saturation: the largest task-velocity scale within joint caps and pump."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import sprayarm
from sprayarm.resolve.saturation import scale_task_velocity

N = 8


def flow(qdot: np.ndarray, d_extend: np.ndarray, d_retract: np.ndarray) -> float:
    return float(np.sum(np.where(qdot > 0, d_extend * qdot, -d_retract * qdot)))


def feasible(qdot, cap, d_extend, d_retract, pump) -> bool:
    return bool(
        (np.abs(qdot) <= cap * (1 + 1e-9)).all() and flow(qdot, d_extend, d_retract) <= pump * (1 + 1e-9)
    )


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), pump=st.floats(1e-4, 1e-2), internal=st.floats(0.0, 2.0))
def test_scaled_velocity_is_feasible_and_maximal(seed: int, pump: float, internal: float) -> None:
    """mu (a + sigma b) respects every cap and the pump; a larger sigma would not."""
    rng = np.random.default_rng(seed)
    cap = rng.uniform(0.1, 0.6, N)
    a = rng.normal(size=N) * cap * internal * 0.5
    b = rng.normal(size=N) * cap * 3
    d_extend = rng.uniform(1e-4, 8e-3, N)
    d_retract = d_extend * rng.uniform(0.4, 1.0, N)
    result = scale_task_velocity(a, b, cap, d_extend=d_extend, d_retract=d_retract, pump_m3s=pump)
    assert 0.0 <= result.sigma <= 1.0 and 0.0 < result.mu <= 1.0
    qdot = result.mu * (a + result.sigma * b)
    assert feasible(qdot, cap, d_extend, d_retract, pump)
    if result.mu == 1.0 and result.sigma < 1.0:
        bigger = a + min(1.0, result.sigma + 1e-6) * b
        assert not feasible(bigger, cap, d_extend, d_retract, pump)
    if result.mu < 1.0:
        assert result.sigma == 0.0


def test_no_limit_no_scaling() -> None:
    """Velocities within every cap and an unlimited pump: sigma = mu = 1."""
    result = scale_task_velocity(np.zeros(N), np.full(N, 0.1), np.full(N, 1.0))
    assert result == (1.0, 1.0, -1)


def test_slowest_joint_sets_the_scale() -> None:
    """Joint 3 asked for twice its cap: the path speed halves and joint 3 is named."""
    b = np.full(N, 0.1)
    b[2] = 0.5
    cap = np.full(N, 1.0)
    cap[2] = 0.25
    result = scale_task_velocity(np.zeros(N), b, cap)
    assert result.sigma == pytest.approx(0.5)
    assert result.limited_by == 2


def test_pump_sets_the_scale() -> None:
    """A demand of twice the pump's flow halves the path speed (flow is linear here)."""
    d = np.full(N, 1e-3)
    b = np.full(N, 0.2)
    demand = flow(b, d, d)
    result = scale_task_velocity(np.zeros(N), b, np.full(N, 1.0), d_extend=d, pump_m3s=demand / 2)
    assert result.sigma == pytest.approx(0.5, abs=1e-9)
    assert result.limited_by == N


def test_internal_motion_too_fast_scales_everything() -> None:
    """When the internal motion alone exceeds a cap, sigma = 0 and mu scales it in."""
    a = np.zeros(N)
    a[0] = 0.3
    result = scale_task_velocity(a, np.ones(N), np.full(N, 0.15))
    assert result.sigma == 0.0
    assert result.mu == pytest.approx(0.5)


def test_bad_input_raises() -> None:
    """NaN, non-positive caps or pump raise InputError naming the argument."""
    with pytest.raises(sprayarm.InputError, match="b"):
        scale_task_velocity(np.zeros(N), np.full(N, np.nan), np.ones(N))
    with pytest.raises(sprayarm.InputError, match="cap"):
        scale_task_velocity(np.zeros(N), np.ones(N), np.zeros(N))
    with pytest.raises(sprayarm.InputError, match="pump"):
        scale_task_velocity(np.zeros(N), np.ones(N), np.ones(N), pump_m3s=0.0)
