"""Row 4: import and first step in a fresh process, against `import numpy`."""

from __future__ import annotations

import sys

from sprayarm.bench._common import Outcome, Row, anchor_row, verdict
from sprayarm.bench._timing import format_time, time_process

STARTUP_TARGET_NS = 1e9
STARTUP_CODE = (
    "import sprayarm, numpy as np; r = sprayarm.load_robot(); "
    "sprayarm.NullSpaceResolver(r).step(np.zeros(8) + 0.1, np.zeros(5))"
)


def bench_startup(*, runs: int) -> Outcome:
    """A fresh process: import + load + first step, compile cache warm (the first of
    the runs, untimed, warms it)."""
    ours = time_process([sys.executable, "-c", STARTUP_CODE], runs=runs)
    numpy_only = time_process([sys.executable, "-c", "import numpy"], runs=runs)
    failures = [] if ours.median_ns <= STARTUP_TARGET_NS else [f"{format_time(ours.median_ns)} > 1 s"]
    extra = ours.median_ns - numpy_only.median_ns
    row = Row(
        "4",
        "new process: import sprayarm, load_robot, first NullSpaceResolver step (cache warm)",
        format_time(ours.median_ns),
        format_time(ours.p90_ns),
        f"{ours.median_ns / numpy_only.median_ns:.1f}x import numpy (+{format_time(extra)})",
        "<= 1 s",
        verdict(failures),
        not failures,
        {"median_ns": ours.median_ns, "p90_ns": ours.p90_ns, "runs": runs},
    )
    anchor = anchor_row(
        "4a", 'anchor: new process, python -c "import numpy"', numpy_only.median_ns, numpy_only.p90_ns
    )
    return Outcome([row, anchor], [], True)
