"""The scanner's cases of the fault campaign (19-21)."""

from __future__ import annotations

from sprayarm.sim.faults.records import CaseFunction


def cases() -> list[tuple[int, str, str, CaseFunction]]:
    return []
