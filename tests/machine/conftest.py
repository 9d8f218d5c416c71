"""Fixtures of the machine backends: the sc30's hydraulics, a start pose, a machine on a
fresh virtual channel (closed after the test)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from sprayarm.hydraulics import HydraulicParams
from sprayarm.machine.canopen import CanopenMachine


@pytest.fixture(scope="session")
def q0(hydraulics: HydraulicParams) -> np.ndarray:
    """Mid-range of every joint: no hard stop is reached by the tests' motions."""
    return 0.5 * (np.asarray(hydraulics.lower) + np.asarray(hydraulics.upper))


#: generous waits: the 2-core machine runs other work beside the tests
_PATIENT = {"pdo_timeout_s": 2.0, "rpdo_deadline_s": 5.0, "startup_timeout_s": 3.0, "sdo_timeout_s": 1.0}


@pytest.fixture
def make_machine(hydraulics: HydraulicParams, q0: np.ndarray) -> Iterator[Callable[..., CanopenMachine]]:
    """make_machine(**options) -> a CanopenMachine at q0 (shut down after the test); its
    simulated nodes in a thread of the test's process unless `nodes="process"` (the tests
    reach into them and listen on their virtual channel)."""
    made: list[CanopenMachine] = []

    def make(**options: Any) -> CanopenMachine:
        start = options.pop("q0", q0)
        settings: dict[str, Any] = {"dt": 0.002, "seed": 0, "nodes": "thread", **_PATIENT, **options}
        machine = CanopenMachine(hydraulics, start, **settings)
        made.append(machine)
        return machine

    yield make
    for machine in made:
        machine.shutdown()
