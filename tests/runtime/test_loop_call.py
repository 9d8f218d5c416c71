"""runtime.loop.call: the compiled loop's overload found by the fingerprint of its
arguments' types, without Numba's typing of them; the same results as the dispatcher."""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pytest

from sprayarm.runtime import loop
from sprayarm.sim.run import run_scenario
from sprayarm.sim.scenario import load_scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


class _Pair(NamedTuple):
    a: Any
    b: Any


class _Other(NamedTuple):
    a: Any
    b: Any


def test_the_fingerprint_tells_apart_what_numba_types_apart() -> None:
    base = np.zeros((3, 4))
    readonly = base.copy()
    readonly.flags.writeable = False
    kinds = [
        base,
        readonly,
        np.asfortranarray(base),
        base[:, ::2],  # neither C nor F contiguous
        base.astype(np.float32),
        np.zeros(12),
        _Pair(base, 1.0),
        _Other(base, 1.0),
        _Pair(base, 1),
        (base, 1.0),
        True,
        1,
        1.0,
        np.float64(1.0),
    ]
    prints = [loop._fingerprint(k) for k in kinds]
    assert len(set(prints)) == len(prints)
    assert loop._fingerprint(np.ones((3, 4))) == loop._fingerprint(base)  # the values do not count
    with pytest.raises(loop._UntypedError):
        loop._fingerprint(2**64)  # beyond int64: Numba would type it otherwise
    with pytest.raises(loop._UntypedError):
        loop._fingerprint("text")


def test_a_second_run_calls_the_overload_directly(monkeypatch: pytest.MonkeyPatch) -> None:
    scenario = load_scenario(SCENARIOS / "space-mouse.yaml")
    first = run_scenario(scenario, progress=False)

    class _NoDispatch:
        def __call__(self, *args: Any) -> Any:
            raise AssertionError("the dispatcher was called for arguments of a known fingerprint")

    monkeypatch.setattr(loop, "run_loop", _NoDispatch())
    second = run_scenario(scenario, progress=False)
    assert np.array_equal(first.x, second.x) and np.array_equal(first.q, second.q)
    assert first.summary["tracking_error_max_m"] == second.summary["tracking_error_max_m"]
