"""`python -m sprayarm.sim.faults OUT`: the campaign, one line a record; exit 1 when a case fails."""

from __future__ import annotations

import sys

from sprayarm.sim.faults.campaign import run_campaign

results = run_campaign(sys.argv[1] if len(sys.argv) > 1 else "faults")
print("\n".join(f"{r.case:>2} {r.name:<44} {r.backend:<10} {r.passed}  {r.detail}" for r in results))
raise SystemExit(0 if all(r.passed for r in results) else 1)
