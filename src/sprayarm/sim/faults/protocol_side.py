"""The protocol side of the fault campaign (22, 23)."""

from __future__ import annotations

from sprayarm.sim.faults.records import CaseFunction


def cases() -> list[tuple[int, str, str, CaseFunction]]:
    return []
