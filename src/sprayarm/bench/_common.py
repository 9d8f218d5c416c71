"""The table's row type and what the benchmark rows share."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sprayarm.bench._timing import format_time
from sprayarm.robot.model import Robot

FloatArray = NDArray[np.float64]

AGREEMENT_TOLERANCE = 1e-9  # |qdot_a - qdot_b| and |T_a - T_b| entries of the cross-checks


@dataclass(frozen=True)
class Row:
    """One line of the table, as printed, with its raw figures."""

    key: str
    what: str
    median: str
    p90: str
    versus: str
    target: str
    verdict: str
    met: bool | None  # None: an anchor or a skipped row, no target
    figures: dict[str, Any] = field(default_factory=dict)


class Outcome(NamedTuple):
    """Rows of one benchmark with its cross-checks."""

    rows: list[Row]
    checks: list[str]
    passed: bool


def anchor_row(key: str, what: str, median_ns: float, p90_ns: float, **figures: Any) -> Row:
    """A row of an anchor: times, no target."""
    return Row(
        key,
        what,
        format_time(median_ns),
        format_time(p90_ns),
        "-",
        "-",
        "anchor",
        None,
        {"median_ns": median_ns, "p90_ns": p90_ns, **figures},
    )


def skipped(key: str, what: str, note: str) -> Row:
    """A row that could not be measured, with the reason."""
    return Row(key, what, "-", "-", "-", "-", f"skipped: {note}", None, {"skipped": note})


def verdict(failures: list[str]) -> str:
    """ "met", or "NOT MET: " and what failed."""
    return "met" if not failures else "NOT MET: " + "; ".join(failures)


def over_target(median_ns: float, target_ns: float) -> list[str]:
    """The failure text of a time above its target, or nothing."""
    return [f"{format_time(median_ns)} > {format_time(target_ns)}"] if median_ns > target_ns else []


def check_line(what: str, difference: float, tolerance: float = AGREEMENT_TOLERANCE) -> tuple[str, bool]:
    """A printed cross-check and whether it passed."""
    agree = difference <= tolerance
    return f"{what} = {difference:.2e} ({'agree' if agree else 'DISAGREE'} to {tolerance:g})", agree


def well_conditioned_configurations(robot: Robot, rng: np.random.Generator, count: int) -> FloatArray:
    """Random in-limit configurations (count, n) whose jet is at least 30 deg off the
    tunnel axis (|cos beta| >= 0.5), where every method is well defined."""
    found: list[FloatArray] = []
    while len(found) < count:
        q = rng.uniform(robot.lower, robot.upper)
        if abs(np.cos(robot.task(q)[4])) >= 0.5:
            found.append(q)
    return np.array(found)
