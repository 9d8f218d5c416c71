"""The station's access rules as a state machine: roles, the key, the one motion hold."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sprayarm.errors import InputError
from sprayarm.station.access import ROLES, Access, is_loopback
from sprayarm.station.adapter import ACTIONS


def test_loopback_addresses() -> None:
    assert all(is_loopback(h) for h in ("127.0.0.1", "127.1.2.3", "::1", "localhost"))
    assert not any(is_loopback(h) for h in ("0.0.0.0", "192.168.1.4", "::", "example.org"))


def test_any_other_address_needs_a_key() -> None:
    with pytest.raises(InputError, match="--token"):
        Access(host="0.0.0.0", token=None)
    with pytest.raises(InputError, match="8 characters"):
        Access(host="0.0.0.0", token="short")
    assert Access(host="0.0.0.0", token="long enough").needs_key


def test_with_a_key_the_control_roles_need_it() -> None:
    access = Access(host="10.0.0.2", token="the-right-key")
    access.connect(1)
    assert not access.login(1, "operator", "wrong").allowed
    assert access.role(1) == "viewer"
    assert access.login(1, "viewer").allowed  # watching needs no key
    assert access.login(1, "engineer", "the-right-key").allowed
    assert access.role(1) == "engineer"


def test_a_viewer_may_only_watch_and_stop() -> None:
    access = Access(host="127.0.0.1", token=None)
    access.connect(1)
    allowed = {action for action in ACTIONS if access.check(1, action).allowed}
    assert allowed == {"emergency_stop"}
    assert not access.check(1, "jog").allowed
    assert not access.check(1, "parameter").allowed
    assert access.holder is None


def test_parameters_need_an_engineer() -> None:
    access = Access(host="127.0.0.1", token=None)
    access.connect(1)
    access.login(1, "operator")
    assert not access.check(1, "parameter").allowed
    access.login(1, "engineer")
    assert access.check(1, "parameter").allowed


def test_one_operator_holds_motion_until_released_or_gone() -> None:
    access = Access(host="127.0.0.1", token=None)
    for client in (1, 2):
        access.connect(client)
        access.login(client, "operator")
    assert access.check(1, "mode_cartesian").allowed and access.holder == 1
    verdict = access.check(2, "jog")
    assert not verdict.allowed and "operator 1" in verdict.reason
    assert access.check(2, "pump_off").allowed  # stopping needs no hold
    assert access.disconnect(1)
    assert access.check(2, "jog").allowed and access.holder == 2
    access.login(2, "viewer")  # a viewer holds nothing
    assert access.holder is None


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.integers(1, 3),
            st.sampled_from(
                ["login_viewer", "login_operator", "login_engineer", "release", "disconnect", *ACTIONS, "jog"]
            ),
        ),
        max_size=40,
    )
)
def test_motion_is_never_allowed_to_two_clients_or_to_a_viewer(steps: list[tuple[int, str]]) -> None:
    """Whatever the pages do: an allowed motion request comes from the one holder, who is
    an operator or engineer; a viewer is allowed only the e-stop."""
    access = Access(host="127.0.0.1", token=None)
    for client in (1, 2, 3):
        access.connect(client)
    for client, step in steps:
        if step.startswith("login_"):
            access.login(client, step.removeprefix("login_"))
        elif step == "release":
            access.release(client)
        elif step == "disconnect":
            access.disconnect(client)
            access.connect(client)
        else:
            role = access.role(client)
            verdict = access.check(client, step)
            if role == "viewer":
                assert verdict.allowed == (step == "emergency_stop")
            elif verdict.allowed and step in ("jog", "mode_cartesian", "press_enable", "pump_on", "reset"):
                assert access.holder == client and role in ROLES[1:]
        if access.holder is not None:
            assert access.role(access.holder) != "viewer"
