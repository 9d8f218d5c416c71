"""What the command prints about its figures: a layer far below its target says why."""

from __future__ import annotations

from sprayarm.cli import partial_layer


def test_a_layer_far_below_its_target_says_it_is_partial() -> None:
    summary = {"target_thickness_mm": 100.0}
    note = partial_layer({"mean_mm": 6.8}, summary)
    assert note.startswith(" (the mean is 7 % of the target: the run sprayed part of the area")
    assert "about 0 mm within the scans' noise" in note


def test_a_layer_near_its_target_gets_no_note() -> None:
    assert partial_layer({"mean_mm": 99.3}, {"target_thickness_mm": 100.0}) == ""
    assert partial_layer({"mean_mm": 50.0}, {"target_thickness_mm": 100.0}) == ""
    assert partial_layer({"mean_mm": float("nan")}, {"target_thickness_mm": 100.0}) == ""
    assert partial_layer({"mean_mm": 1.0}, {}) == ""
