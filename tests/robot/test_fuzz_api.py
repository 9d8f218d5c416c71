"""Fuzzing the array arguments of the public API (Robot, NullSpaceResolver,
ConstrainedSolver): any value either works or raises InputError; booleans and masked
entries always raise it (True is not 1.0, and a mask must not be ignored)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import sprayarm

pytestmark = pytest.mark.filterwarnings("ignore:the matrix subclass:PendingDeprecationWarning")
ROBOT = sprayarm.load_robot()
RESOLVER = sprayarm.NullSpaceResolver(ROBOT)
SOLVER = sprayarm.ConstrainedSolver(ROBOT, max_iterations=5)
FUZZ = settings(
    max_examples=200, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)

NUMBERS = st.one_of(
    st.floats(-3.0, 3.0),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-5, 5),
    st.integers(-(10**400), 10**400),
)
ENTRY = st.one_of(NUMBERS, NUMBERS, NUMBERS, st.booleans(), st.none(), st.text(max_size=3), st.just([1.0]))


def arrays(length: int) -> st.SearchStrategy[Any]:
    """Values handed in for an argument of shape (length,): mostly near-valid."""
    near = st.sampled_from([length, length, length, length - 1, length + 1, 0])
    return st.one_of(
        st.lists(st.floats(-1.0, 1.0), min_size=length, max_size=length).map(np.array),
        st.lists(st.floats(-1.0, 1.0), min_size=length, max_size=length),
        near.flatmap(lambda size: st.lists(ENTRY, min_size=size, max_size=size)),
        near.flatmap(lambda size: st.lists(ENTRY, min_size=size, max_size=size).map(tuple)),
        st.tuples(
            st.lists(st.floats(-1.0, 1.0), min_size=length, max_size=length),
            st.lists(st.booleans(), min_size=length, max_size=length),
        ).map(lambda pair: np.ma.masked_array(pair[0], mask=pair[1])),
        st.sampled_from(
            ["float64", "float32", "int64", "int8", "uint16", "bool", "complex128", "object", "U3"]
        ).map(lambda dtype: np.zeros(length, dtype=dtype)),
        st.sampled_from([(length, 1), (1, length), (), (2, length)]).map(np.zeros),
        st.builds(lambda: np.asmatrix(np.zeros(length))),
        st.just(np.zeros(2 * length)[::2]),  # not contiguous
        ENTRY,
        st.just(np.float64(0.3)),
    )


def holds_bool(value: Any) -> bool:
    if isinstance(value, (bool, np.bool_)):
        return True
    if isinstance(value, np.ndarray):
        return value.dtype == np.bool_
    if isinstance(value, (list, tuple)):
        return any(holds_bool(item) for item in value)
    return False


def has_masked_entries(value: Any) -> bool:
    return isinstance(value, np.ma.MaskedArray) and bool(np.ma.getmaskarray(value).any())


def valid_vector(value: Any, length: int) -> bool:
    """What the API must accept: real numbers (no bool), shape (length,), finite, not
    beyond 1e9, no masked entries."""
    if holds_bool(value) or has_masked_entries(value) or isinstance(value, str):
        return False
    try:
        array = np.asarray(np.ma.getdata(value) if isinstance(value, np.ma.MaskedArray) else value)
        if array.dtype.kind not in "iuf":
            return False
        array = array.astype(np.float64)
    except (TypeError, ValueError, OverflowError):
        return False
    return array.shape == (length,) and bool(np.all(np.abs(array) <= 1e9))


def outcome(call: Callable[[], Any]) -> Exception | None:
    try:
        call()
    except sprayarm.InputError as err:
        assert not isinstance(err, sprayarm.DescriptionError)
        return err
    return None


@FUZZ
@given(q=arrays(8))
def test_robot_methods(q: Any) -> None:
    """Every kinematics method of Robot: the result, or InputError for an invalid q."""
    for method in (
        "forward",
        "task",
        "task_jacobian",
        "geometric_jacobian",
        "within_limits",
        "violated_limits",
    ):
        for _ in range(2):  # cold and warm calls of the kernels
            error = outcome(lambda method=method: getattr(ROBOT, method)(q))  # type: ignore[misc]
            assert (error is None) == valid_vector(q, 8), (method, q, error)


@FUZZ
@given(qs=st.one_of(arrays(8), st.lists(arrays(8), min_size=1, max_size=3)))
def test_task_batch(qs: Any) -> None:
    error = outcome(lambda: ROBOT.task_batch(qs))
    if holds_bool(qs) or has_masked_entries(qs):
        assert error is not None


@FUZZ
@given(q=arrays(8), xdot=arrays(5), x_ref=st.one_of(st.none(), arrays(5)))
def test_nullspace_steps(q: Any, xdot: Any, x_ref: Any) -> None:
    """step and resolve: qdot, or InputError when any argument is invalid."""
    valid = valid_vector(q, 8) and valid_vector(xdot, 5) and (x_ref is None or valid_vector(x_ref, 5))
    for call in (RESOLVER.step, RESOLVER.resolve):
        error = outcome(lambda call=call: call(q, xdot, x_ref=x_ref))  # type: ignore[misc]
        assert (error is None) == valid, (q, xdot, x_ref, error)


def finite_real(value: Any, bound: float = np.inf) -> bool:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return abs(float(value)) <= bound
    except OverflowError:
        return False


@FUZZ
@given(x_target=arrays(5), q_seed=arrays(8), q3=st.one_of(st.none(), ENTRY))
def test_constrained_solves(x_target: Any, q_seed: Any, q3: Any) -> None:
    """solve: a result, or InputError for an invalid argument (a target's beta beyond
    90 deg too)."""
    valid = valid_vector(x_target, 5) and valid_vector(q_seed, 8)
    valid = valid and (q3 is None or finite_real(q3, 1e9))
    if valid:
        valid = abs(float(np.asarray(np.ma.getdata(x_target), dtype=float)[4])) <= np.pi / 2
    error = outcome(lambda: SOLVER.solve(x_target, q_seed, q3))
    assert (error is None) == valid, (x_target, q_seed, q3, error)


@FUZZ
@given(margin=ENTRY)
def test_within_limits_margin(margin: Any) -> None:
    """margin: any finite real number (not a bool); ValueError or TypeError before."""
    error = outcome(lambda: ROBOT.within_limits(np.zeros(8), margin=margin))
    assert (error is None) == finite_real(margin), (margin, error)


@pytest.mark.parametrize("margin", ["0.1", [0.1] * 8, None, True, np.nan])
def test_within_limits_margin_examples(margin: Any) -> None:
    with pytest.raises(sprayarm.InputError, match=r"^margin: "):
        ROBOT.within_limits(np.zeros(8), margin=margin)


@pytest.mark.parametrize(
    "qs",
    [
        np.zeros((2, 8), dtype=bool),
        [[0.0] * 7 + [True]],
        np.ma.masked_array(np.zeros((2, 8)), mask=np.eye(2, 8, dtype=bool)),
    ],
    ids=["bool-array", "bool-entry", "masked"],
)
def test_task_batch_refuses_booleans_and_masked_entries(qs: Any) -> None:
    with pytest.raises(sprayarm.InputError, match=r"^qs: "):
        ROBOT.task_batch(qs)
