"""settle_on_constraints: the compiled settling loop against its Python loop, and what it
is for (constraints at zero, the nozzle held)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import sprayarm
from sprayarm.errors import InputError
from sprayarm.resolve import constrained_seed, settle_on_constraints, solve_constrained
from sprayarm.resolve.settle import settle_on_constraints_reference
from sprayarm.sim.scenario import load_scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
PROGRAMMED = ("crown-arc", "side-wall-stroke", "tunnel-translation", "wall-raster")
AGREEMENT = 1e-12  # |q_compiled - q_python| entries [rad] or [m]


@pytest.fixture(scope="module")
def sc30() -> sprayarm.Robot:
    return sprayarm.load_robot()


def start_pose(robot: sprayarm.Robot, name: str) -> tuple[np.ndarray, np.ndarray]:
    """The start pose of a shipped scenario (paper 3.1 from the home pose) and its x_ref."""
    scenario = load_scenario(SCENARIOS / f"{name}.yaml")
    x_start = scenario.path_table().x[0]
    q3 = scenario.q3_start_m
    result = solve_constrained(robot, x_start, constrained_seed(robot, q3), q3=q3)
    assert result.converged
    return np.asarray(result.q), x_start


@pytest.mark.parametrize("name", PROGRAMMED)
def test_compiled_equals_the_python_loop_on_the_shipped_start_poses(sc30: sprayarm.Robot, name: str) -> None:
    q0, x_ref = start_pose(sc30, name)
    resolver = sprayarm.NullSpaceResolver(sc30)
    ours = settle_on_constraints(resolver, q0, x_ref)
    python = settle_on_constraints_reference(resolver, q0, x_ref)
    assert np.max(np.abs(ours - python)) <= AGREEMENT
    assert not np.array_equal(ours, q0)  # it moved


def test_compiled_equals_the_python_loop_with_other_options(sc30: sprayarm.Robot) -> None:
    rng = np.random.default_rng(20261218)
    resolver = sprayarm.NullSpaceResolver(sc30, constraint_motion="exact")
    q0, x_ref = start_pose(sc30, "crown-arc")
    for _ in range(5):
        q = q0 + rng.normal(0.0, 0.05, sc30.n_joints)
        steps, dt = int(rng.integers(1, 800)), float(rng.uniform(0.001, 0.02))
        gain = float(rng.uniform(0.5, 4.0))
        ours = settle_on_constraints(resolver, q, x_ref, steps=steps, dt=dt, gain=gain)
        python = settle_on_constraints_reference(resolver, q, x_ref, steps=steps, dt=dt, gain=gain)
        assert np.max(np.abs(ours - python)) <= AGREEMENT


def test_the_constraints_reach_zero_and_the_nozzle_stays(sc30: sprayarm.Robot) -> None:
    """After 30 s at 2 1/s the constraints are down by e^-60; the nozzle held by feedback."""
    resolver = sprayarm.NullSpaceResolver(sc30)
    q0, x_ref = start_pose(sc30, "side-wall-stroke")
    before = np.abs(resolver.constraint_residuals(q0)).max()
    q = settle_on_constraints(resolver, q0, x_ref)
    assert before > 1e-3
    assert np.abs(resolver.constraint_residuals(q)).max() <= 1e-9
    assert np.max(np.abs(sc30.task(q) - x_ref)) <= 1e-9


def test_zero_steps_return_a_copy(sc30: sprayarm.Robot) -> None:
    resolver = sprayarm.NullSpaceResolver(sc30)
    q0, x_ref = start_pose(sc30, "crown-arc")
    q = settle_on_constraints(resolver, q0, x_ref, steps=0)
    assert np.array_equal(q, q0) and q is not q0


def test_the_input_is_not_changed(sc30: sprayarm.Robot) -> None:
    resolver = sprayarm.NullSpaceResolver(sc30)
    q0, x_ref = start_pose(sc30, "crown-arc")
    kept = q0.copy()
    settle_on_constraints(resolver, q0, x_ref, steps=10)
    assert np.array_equal(q0, kept)


@pytest.mark.parametrize(
    ("options", "named"),
    [
        ({"q": np.zeros(7)}, "q"),
        ({"q": [np.nan] * 8}, "q"),
        ({"x_ref": np.zeros(4)}, "x_ref"),
        ({"steps": -1}, "steps"),
        ({"steps": 1.5}, "steps"),
        ({"dt": -0.01}, "dt"),
        ({"gain": -2.0}, "gain"),
        ({"resolver": "nullspace"}, "resolver"),
    ],
)
def test_bad_input_names_the_argument(sc30: sprayarm.Robot, options: dict[str, object], named: str) -> None:
    q0, x_ref = start_pose(sc30, "crown-arc")
    arguments: dict[str, object] = {"resolver": sprayarm.NullSpaceResolver(sc30), "q": q0, "x_ref": x_ref}
    arguments.update(options)
    resolver, q, x = arguments.pop("resolver"), arguments.pop("q"), arguments.pop("x_ref")
    with pytest.raises(InputError, match=named):
        settle_on_constraints(resolver, q, x, **arguments)  # type: ignore[arg-type]


@pytest.mark.parametrize("name", PROGRAMMED)
def test_the_early_stop_at_a_fixed_point_changes_no_bit(sc30: sprayarm.Robot, name: str) -> None:
    """The kernel stops when a step leaves q unchanged to the bit: the result equals the
    Python loop's over all 3,000 steps exactly, and more steps change nothing."""
    q0, x_ref = start_pose(sc30, name)
    resolver = sprayarm.NullSpaceResolver(sc30)
    ours = settle_on_constraints(resolver, q0, x_ref)
    assert np.array_equal(ours, settle_on_constraints_reference(resolver, q0, x_ref))
    assert np.array_equal(ours, settle_on_constraints(resolver, q0, x_ref, steps=100_000))
