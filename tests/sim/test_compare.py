"""The paper's comparison on a reduced suite: files, figures and the tracking rule."""

from __future__ import annotations

import json
from pathlib import Path

from sprayarm.sim.compare import Q3_CHOICES_M, compare


def test_compare_writes_both_files(tmp_path: Path) -> None:
    """One scenario at one speed: comparison.json holds each method's highest tracked
    speed, oil per metre, peak pump demand and the section reach; comparison.md says it."""
    results = compare(tmp_path, speeds=(0.3,), suite=("crown-arc",), progress=False)
    data = json.loads((tmp_path / "comparison.json").read_text(encoding="utf-8"))
    assert data["scenarios"].keys() == {"crown-arc"}
    methods = data["scenarios"]["crown-arc"]["methods"]
    assert methods.keys() == {"constrained", "nullspace", "limits"}
    for m in methods.values():
        assert m["highest_tracked_speed_m_s"] == 0.3  # 0.3 m/s on the crown is easy for all
        assert m["oil_per_metre_l"] > 0 and m["peak_pump_demand_lpm"] > 0
        assert m["runs"][0]["tracked"] is True
    assert methods["constrained"]["q3_m"] in Q3_CHOICES_M
    for reach in data["section_reach"].values():
        assert 0.0 < reach["share"] <= 1.0
    text = (tmp_path / "comparison.md").read_text(encoding="utf-8")
    assert "| crown-arc | nullspace |" in text and "share of the T10.5 section" in text
    assert results["criteria"]["max_error_m"] == 0.010
