"""A set of host parameter changes through the live controller: all or none."""

from __future__ import annotations

import pytest

from sprayarm.runtime.controller import LiveController

SET = (("max_linear_speed_m_s", "0.2 m/s"), ("max_tcp_speed_m_s", "0.3 m/s"), ("stand_off_m", "1.4 m"))


def test_a_whole_set_is_taken_at_one_tick_and_recorded_change_by_change() -> None:
    controller = LiveController()
    controller.tick()
    reply = controller.set_parameters(SET, count=3)
    assert reply.accepted
    assert controller.parameters.number("max_linear_speed_m_s") == pytest.approx(0.2)
    assert controller.parameters.number("stand_off_m") == pytest.approx(1.4)
    changes = [e for e in controller.events if e.kind == "parameter_change"]
    assert [e.data["name"] for e in changes] == [name for name, _ in SET]
    assert len({e.tick for e in changes}) == 1


@pytest.mark.parametrize(
    ("changes", "count", "why"),
    [
        (SET[:1], 3, "1 of its 3 changes"),  # cut off on its way
        ((*SET[:2], ("stand_off_m", "9 m")), 3, "stand_off"),  # the last one out of range
        ((*SET[:2], ("no_such", "1 m")), None, "no_such"),  # an unknown name
    ],
)
def test_a_set_with_one_bad_or_missing_change_is_refused_whole(
    changes: tuple[tuple[str, str], ...], count: int | None, why: str
) -> None:
    controller = LiveController()
    controller.tick()
    before = dict(controller.parameters)
    reply = controller.set_parameters(changes, count=count)
    assert not reply.accepted and "nothing taken" in reply.reason and why in reply.reason
    assert dict(controller.parameters) == before
    refused = [e for e in controller.events if e.kind == "parameter_refused"]
    assert len(refused) == 1 and not [e for e in controller.events if e.kind == "parameter_change"]


def test_a_set_is_checked_on_what_the_changes_before_it_make() -> None:
    """Each change is judged on the set the ones before it make, as one after the other
    would be: the same parameter twice takes the second value."""
    controller = LiveController()
    controller.tick()
    reply = controller.set_parameters((("stand_off_m", "1.2 m"), ("stand_off_m", "1.3 m")))
    assert reply.accepted and controller.parameters.number("stand_off_m") == pytest.approx(1.3)
