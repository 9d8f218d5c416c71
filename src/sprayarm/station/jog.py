"""The on-screen jog pad and the keyboard: one button per axis and direction, the keys
that hold them, and the deflection (6,) the held buttons make together.

    key   button   axis (Cartesian mode, vehicle frame)
    W/S   +x / -x  along the tunnel, forward / back
    A/D   +y / -y  left / right
    R/F   +z / -z  up / down
    J/L   +rx/-rx  jet turns about x (roll of the nozzle head)
    I/K   +ry/-ry  jet tilts about y
    U/O   +rz/-rz  jet turns about z

A key held in the page goes through the page's jog channel (station.jog_channel: its
own WebSocket, the set of keys held at each change and HOLD_HZ while one is held) or,
while that is closed, holds its button (the page's keyboard script presses the button
the way a pointer does), so keys and pad are one input: the button's hold messages
(HOLD_HZ, fewer from a page that draws slowly) reach the server, which submits the sum of
the buttons held (each deflected by the jog speed, in [0, 1]) to the controller, a fresh
sample every 10 ms while one is held. Letting a button go clicks it, which releases it
at once; a button whose hold messages stop for RELEASE_S counts as released too: a
closed tab, a lost connection, a page that stalls. Without samples the controller's
watchdog stops the arm whatever the station does.
"""

from __future__ import annotations

import json
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Hold messages per second of a held jog button.
HOLD_HZ = 30.0
#: A button without a hold message for this long is released [s]: a page that stalls for
#: longer loses its jog.
RELEASE_S = 0.25


class JogButton(NamedTuple):
    """One button of the jog pad: its label, the key that holds it, axis 0-5, sign."""

    label: str
    key: str
    axis: int
    sign: float


JOG_BUTTONS: tuple[JogButton, ...] = tuple(
    JogButton(f"{'+' if sign > 0 else '-'}{axis_name} [{key}]", key, axis, sign)
    for axis, axis_name, keys in (
        (0, "x", "WS"),
        (1, "y", "AD"),
        (2, "z", "RF"),
        (3, "rx", "JL"),
        (4, "ry", "IK"),
        (5, "rz", "UO"),
    )
    for key, sign in zip(keys, (1.0, -1.0), strict=True)
)


def deflection(held: set[str] | frozenset[str], speed: float) -> FloatArray:
    """The six deflections (6,) in [-1, 1] of the buttons held (by label) at speed in
    [0, 1]: opposite buttons cancel."""
    axes = np.zeros(6)
    for button in JOG_BUTTONS:
        if button.label in held:
            axes[button.axis] += button.sign
    return np.clip(axes, -1.0, 1.0) * float(np.clip(speed, 0.0, 1.0))


def keyboard_script() -> str:
    """HTML whose script makes the page's keys hold the jog buttons (installed once per
    page; keys typed into a text field are left alone; leaving the page releases all).
    The jog keys are the page's alone: taken before the page's other handlers see them
    (window, capture phase), so that viser's keyboard camera (W/A/S/D move the view) does
    not move the view with the arm, nor draws a frame for it before the key's message
    is answered.
    With the page's jog channel open (channel_script) a key goes through it: the set of
    keys held is sent at each change and every 1/HOLD_HZ while one is held; without it
    the key presses its button the way a pointer does. window.__sprayarmLastKey and
    __sprayarmSent are the page's times [ms] of the newest keydown and of its message."""
    keys = {button.key.lower(): button.label for button in JOG_BUTTONS}
    code = (
        "(function(){if(window.__sprayarmKeys)return;window.__sprayarmKeys=1;"
        f"var map={json.dumps(keys)};var down={{}};var buttons={{}};var timer=null;var n=0;"
        "function btn(l){var c=buttons[l];if(c&&c.isConnected)return c;"
        "var b=document.querySelectorAll('button');"
        "for(var i=0;i<b.length;i++){if(b[i].textContent.trim()===l){buttons[l]=b[i];return b[i];}}"
        "return null;}"
        "function fire(l,kind){var b=btn(l);if(!b)return;"
        "b.dispatchEvent(new PointerEvent(kind,{bubbles:true,button:0,pointerId:77,isPrimary:true}));}"
        "function typing(e){var t=e.target;return t&&(t.tagName==='INPUT'||t.tagName==='TEXTAREA');}"
        "function channel(){var c=window.__sprayarmJog;return c&&c.readyState===1?c:null;}"
        "function held(){return Object.keys(down).filter(function(l){return down[l]==='c';});}"
        "function send(){var c=channel();if(!c)return;"
        "c.send(JSON.stringify({held:held(),n:++n}));window.__sprayarmSent=performance.now();}"
        "function keep(){if(timer!==null)return;timer=setInterval(function(){"
        "if(!held().length){clearInterval(timer);timer=null;return;}send();},"
        f"{1000.0 / HOLD_HZ:.1f});}}"
        "window.addEventListener('keydown',function(e){var l=map[e.key.toLowerCase()];"
        "if(!l||typing(e))return;e.stopPropagation();"
        "if(e.repeat||down[l])return;window.__sprayarmLastKey=performance.now();"
        "if(channel()){down[l]='c';send();keep();}else{down[l]='b';fire(l,'pointerdown');}},true);"
        "function up(l){var via=down[l];delete down[l];if(via==='c'){send();return;}"
        "fire(l,'pointerup');var b=btn(l);if(b)b.click();}"
        "window.addEventListener('keyup',function(e){var l=map[e.key.toLowerCase()];"
        "if(!l)return;if(!typing(e))e.stopPropagation();if(down[l])up(l);},true);"
        "window.addEventListener('blur',function(){for(var l in down){up(l);}});"
        "})()"
    )
    return f'<img src="data:," alt="" style="display:none" onerror="{_attribute(code)}">'


def channel_script(port: int, nonce: str) -> str:
    """HTML whose script opens this page's jog channel (station.jog_channel) on `port`
    of the page's host with its nonce; window.__sprayarmJog is the open channel
    (null while closed: the keys then press the buttons), __sprayarmJogRefused the
    newest refusal."""
    code = (
        "(function(){var old=window.__sprayarmJog;if(old)old.close();window.__sprayarmJog=null;"
        "var proto=location.protocol==='https:'?'wss://':'ws://';"
        f"var s=new WebSocket(proto+location.hostname+':{int(port)}/');"
        f"s.onopen=function(){{s.send(JSON.stringify({{hello:{json.dumps(nonce)}}}));}};"
        "s.onmessage=function(e){var m=JSON.parse(e.data);"
        "if(m.client!==undefined){window.__sprayarmJog=s;}"
        "else if(m.refused!==undefined){window.__sprayarmJogRefused=m.reason;}};"
        "s.onclose=function(){if(window.__sprayarmJog===s)window.__sprayarmJog=null;};"
        "})()"
    )
    return f'<img src="data:," alt="" style="display:none" onerror="{_attribute(code)}">'


def _attribute(text: str) -> str:
    return text.replace("&", "&amp;").replace('"', "&quot;").replace("<", "&lt;").replace(">", "&gt;")


def keys_markdown() -> str:
    """The key table for the page."""
    rows = [f"| {b.key} | {b.label.split(' ')[0]} |" for b in JOG_BUTTONS]
    return "| key | jog |\n|---|---|\n" + "\n".join(rows)
