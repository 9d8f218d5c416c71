"""The jog pad and its keys."""

from __future__ import annotations

import numpy as np

from sprayarm.station.jog import (
    HOLD_HZ,
    JOG_BUTTONS,
    RELEASE_S,
    channel_script,
    deflection,
    keyboard_script,
    keys_markdown,
)


def test_every_axis_has_two_buttons_and_every_key_one() -> None:
    assert sorted((b.axis, b.sign) for b in JOG_BUTTONS) == sorted(
        (a, s) for a in range(6) for s in (1.0, -1.0)
    )
    keys = [b.key for b in JOG_BUTTONS]
    assert len(set(keys)) == len(keys) == 12


def test_held_buttons_add_up_and_opposites_cancel() -> None:
    labels = {b.label: b for b in JOG_BUTTONS}
    plus_x, minus_x = (
        next(name for name, b in labels.items() if b.axis == 0 and b.sign == s) for s in (1.0, -1.0)
    )
    plus_z = next(name for name, b in labels.items() if b.axis == 2 and b.sign == 1.0)
    np.testing.assert_array_equal(deflection({plus_x, plus_z}, 0.5), [0.5, 0, 0.5, 0, 0, 0])
    np.testing.assert_array_equal(deflection({plus_x, minus_x}, 1.0), np.zeros(6))
    np.testing.assert_array_equal(deflection(set(), 1.0), np.zeros(6))
    assert np.all(np.abs(deflection(set(labels), 3.0)) <= 1.0)  # speed clipped to [0, 1]


def test_a_stalled_page_loses_its_jog_within_a_quarter_second() -> None:
    assert 3.0 / HOLD_HZ < RELEASE_S <= 0.25


def test_the_keyboard_script_knows_every_key_and_the_table_lists_them() -> None:
    script, table = keyboard_script(), keys_markdown()
    for button in JOG_BUTTONS:
        assert f"&quot;{button.key.lower()}&quot;: &quot;{button.label}&quot;" in script
        assert f"| {button.key} |" in table
    assert 'onerror="' in script and "<script" not in script


def test_the_channel_script_names_its_port_and_nonce_inside_its_attribute() -> None:
    html = channel_script(40123, 'a"b<c')
    assert ":40123/" in html
    assert '"' not in html.split('onerror="', 1)[1].rstrip('">')  # the attribute stays whole
    assert "&quot;a\\&quot;b&lt;c&quot;" in html  # the nonce as a JSON string, escaped for the attribute
