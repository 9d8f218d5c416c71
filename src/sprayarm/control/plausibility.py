"""Encoder plausibility: the supervisor's check of the encoder readings of a machine on a
bus (safety.md: "frozen value while the valve is open, jumps faster than the joint can
move"; issue 11: "disagreement with the commanded motion"), tick by tick, before the
readings enter the controller step.

Each reading is judged against the valve commands that the previous tick wrote and the
motion they ask for: the hydraulic plant's model (the valve's deadband and spool lag,
the cylinder's or motor's displacement, the hard stops: hydraulics.kernels) advanced one
period from the last reading, scaled by the pump's supply factor the machine reports
(its flow shared among the valves; without a report, the nominal pump's sharing of the
model's demand). Five findings, in the order they are reported:

- `jump`: a reading moved farther than the joint can in the ticks since its last reading:
  more than twice its speed limit [rad/s, m/s] over that time plus JUMP_COUNTS encoder
  steps (the quantisation and the noise);
- `frozen`: a reading exactly unchanged for at least `frozen_s` while its valve is open
  beyond its deadband by OPEN_MARGIN, and the valve asked for more than FROZEN_COUNTS
  encoder steps of motion since the reading last changed (a dead encoder repeats its
  last word; a slow joint on a noise-free encoder changes its count as often as its valve
  asks for one: it never waits for noise);
- `reversed`: the valve commanded open beyond its deadband by OPEN_MARGIN the same way for
  `settle_s` (the spool has followed the command: several of its time constants), and the
  reading moved the other way by more than REVERSE_COUNTS steps over the last `frozen_s`
  (a swapped sign, an encoder on another joint);
- `stuck`: over the last `stuck_s` the valve asked for at least STUCK_COUNTS steps of
  motion the way its valve is open (beyond its deadband by OPEN_MARGIN, the same way all
  that time and SPOOL_SETTLE spool time constants before), and the reading moved less
  than STUCK_SHARE of it that way (a jammed joint on a live encoder). A pump that
  cannot keep up slows every joint alike: its supply factor is in the expected motion;
  when the machine reports no pump figures, a slow joint is stuck only while another
  joint moves at least FOLLOW_SHARE of what its valve asks (without them, a weak pump
  on a noise-free encoder can also look frozen). A joint on its end stop (within STOP_COUNTS) is
  asked for no motion towards it; a valve inside its deadband asks for none, a small opening for
  less than STUCK_COUNTS over the window;
- `unread`: a reading that is not finite is no reading: its joint is skipped (the ticks
  without one widen its next jump bound), and reported only when nothing else is wrong,
  so that the caller can apply its own patience to missing data.

The check is one compiled call a reading (control._plausibility_kernel, about a
microsecond), compiled or loaded from the cache on the first EncoderCheck: the live
controller runs it on the external (bus) path only, where the compiled tick cannot see
the readings before they arrive.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sprayarm.errors import InputError
from sprayarm.hydraulics import HydraulicParams, pack_hydraulics

FloatArray = NDArray[np.float64]

#: Encoder steps a reading may move beyond its speed's bound (quantisation, noise).
JUMP_COUNTS = 8.0
#: A valve counts as open beyond its deadband plus this (the spool's overlap, known no
#: better than this): the frozen, reversed and stuck checks judge open valves only.
OPEN_MARGIN = 0.05
#: Encoder steps a reading must move against its valve's command to disagree with it.
REVERSE_COUNTS = 8.0
#: Encoder steps of motion the valve must have asked for since a reading last changed
#: before an unchanged reading is frozen.
FROZEN_COUNTS = 4.0
#: Encoder steps of motion the valve must ask for over the stuck window to judge it.
STUCK_COUNTS = 6.0
#: A joint that moves less than this share of what its valve asked for is stuck.
STUCK_SHARE = 0.25
#: A joint that moves at least this share of what its valve asked for follows it (without
#: the pump's figures a stuck joint needs another joint that follows its valve).
FOLLOW_SHARE = 0.75
#: A reading within this many encoder steps of a hard stop is on it: the valve asks for
#: no motion towards it (the model would ask a noisy reading short of it to get there).
STOP_COUNTS = 4.0
#: How long a reading must stay unchanged at least [s] (25 ticks at 2 ms).
FROZEN_S = 0.05
#: How long a valve must have been commanded one way before its joint must follow [s]
#: (twice the sc30's spool time constant of 0.05 s plus the frozen window).
SETTLE_S = 0.15
#: The window of the stuck check [s] (50 ticks at 2 ms, 100 at 1 kHz).
STUCK_S = 0.1
#: Spool time constants a valve must have been open one way before the stuck window: the
#: spool has left the other way (the model's lag and the valve's differ a little, and
#: the motion of a spool still closing would count against the joint).
SPOOL_SETTLE = 3.0
#: The kinds of findings, in the order they are checked.
KINDS = ("jump", "frozen", "reversed", "stuck", "unread")
#: The pump flow the check's model plans with [m^3/s]: unlimited (the machine's supply
#: factor, or the nominal pump's sharing, scales the motion afterwards).
UNLIMITED_PUMP_M3S = 1e30


class EncoderFinding(NamedTuple):
    """What the check found in one reading: kind (KINDS), the joints (indices), a text."""

    kind: str
    joints: tuple[int, ...]
    detail: str


_TEXTS = {
    "jump": "encoder jump on {}: faster than it can move",
    "frozen": "encoder frozen on {} while the valve is open",
    "reversed": "encoder of {} moves against the valve's command",
    "stuck": "{} moves less than its valve asks (stuck)",
    "unread": "no encoder data for {}",
}


class EncoderCheck:
    """Plausibility of the encoder readings (n,) of one machine (module docstring).

    hydraulics: the machine's valves, actuators, stops, pump and encoders; speed_limits
    (n,) [rad/s, m/s]; dt: the period between two readings [s]; frozen_s, settle_s,
    stuck_s [s]; names: the joints' names for the findings' texts (default: their
    indices). `check(q, command, supply)` judges a reading q (n,) [rad, m] against the
    valve commands (n,) in [-1, 1] applied since the reading before and the pump's supply
    factor of that period (1: enough oil; NaN: not reported); it returns an
    EncoderFinding, or None when the reading is plausible. `restart()` forgets the
    history (after the machine was held, or when the readings start again)."""

    def __init__(
        self,
        hydraulics: HydraulicParams,
        speed_limits: Any,
        *,
        dt: float,
        frozen_s: float = FROZEN_S,
        settle_s: float = SETTLE_S,
        stuck_s: float = STUCK_S,
        names: tuple[str, ...] | None = None,
    ) -> None:
        n = hydraulics.n_joints
        speeds = np.asarray(speed_limits, dtype=np.float64)
        if speeds.shape != (n,) or not (np.isfinite(speeds).all() and (speeds > 0).all()):
            raise InputError(f"speed_limits: {speeds.tolist()} is not valid; expected {n} positive speeds")
        for label, value in (
            ("dt", dt),
            ("frozen_s", frozen_s),
            ("settle_s", settle_s),
            ("stuck_s", stuck_s),
        ):
            if not (np.isfinite(value) and value > 0):
                raise InputError(f"{label}: {value!r} is not valid; expected a positive time [s]")
        from sprayarm.control import _plausibility_kernel as kernel  # compiled on first use

        self._kernel = kernel
        steps = np.asarray(hydraulics.encoder_step, dtype=np.float64)
        self.n = n
        self.names = names if names is not None else tuple(str(i) for i in range(n))
        self.frozen_ticks = max(round(float(frozen_s) / float(dt)), 1)
        self.settle_ticks = max(round(float(settle_s) / float(dt)), self.frozen_ticks)
        self.stuck_ticks = max(round(float(stuck_s) / float(dt)), 1)
        params = np.zeros((kernel.PARAM_ROWS, n))
        params[kernel.P_SPEED_STEP] = 2.0 * speeds * float(dt)  # per tick [rad, m]
        params[kernel.P_SLACK] = JUMP_COUNTS * steps
        params[kernel.P_REVERSE] = REVERSE_COUNTS * steps
        params[kernel.P_OPEN] = np.asarray(hydraulics.deadband, dtype=np.float64) + OPEN_MARGIN
        params[kernel.P_FROZEN_MIN] = FROZEN_COUNTS * steps
        params[kernel.P_STUCK_MIN] = STUCK_COUNTS * steps
        params[kernel.P_NEAR_LOWER] = np.asarray(hydraulics.lower, dtype=np.float64) + STOP_COUNTS * steps
        params[kernel.P_NEAR_UPPER] = np.asarray(hydraulics.upper, dtype=np.float64) - STOP_COUNTS * steps
        params.setflags(write=False)
        self._params = params
        settings = np.zeros(kernel.SETTINGS)
        settings[kernel.S_DT] = float(dt)
        settings[kernel.S_PUMP] = hydraulics.pump.max_flow_m3s
        settings[kernel.S_FROZEN_TICKS] = self.frozen_ticks
        settings[kernel.S_SETTLE_TICKS] = self.settle_ticks
        settings[kernel.S_STUCK_TICKS] = self.stuck_ticks
        settings[kernel.S_STUCK_SHARE] = STUCK_SHARE
        settings[kernel.S_FOLLOW] = FOLLOW_SHARE
        tau = float(np.max(hydraulics.spool_time_constant_s))
        settings[kernel.S_SPOOL_TICKS] = round(SPOOL_SETTLE * tau / float(dt))
        settings.setflags(write=False)
        self._settings = settings
        packed = pack_hydraulics(hydraulics).copy()
        packed[1] = UNLIMITED_PUMP_M3S  # hydraulics.kernels' layout: the pump's flow limit
        packed.setflags(write=False)
        self._packed = packed
        self._length = max(self.frozen_ticks, self.stuck_ticks) + 1
        self._out = np.zeros(n, dtype=np.int64)
        self.restart()

    @property
    def max_step(self) -> FloatArray:
        """The largest plausible move (n,) from one reading to the next [rad, m]."""
        kernel = self._kernel
        return np.asarray(self._params[kernel.P_SPEED_STEP] + self._params[kernel.P_SLACK])

    def restart(self) -> None:
        """Forget every reading and command (the next reading is a first one)."""
        kernel = self._kernel
        self._state = np.zeros((kernel.STATE_ROWS, self.n))
        self._state[kernel.LAST] = np.nan  # the last finite reading of each joint
        self._ring = np.full((kernel.RING_ROWS, self._length, self.n), np.nan)
        self._counters = np.zeros(1, dtype=np.int64)

    def expected_since_change(self) -> FloatArray:
        """The motion (n,) [rad, m] the valves asked for since each reading last changed."""
        return np.asarray(self._state[self._kernel.SINCE].copy())

    def check(self, q: Any, command: Any, supply: float = math.nan) -> EncoderFinding | None:
        """The finding of the reading q (n,) after the commands (n,) and the pump's supply
        factor of their period (NaN: not reported), or None."""
        code = self._kernel.check_reading(
            np.asarray(q, dtype=np.float64), np.asarray(command, dtype=np.float64), float(supply),
            self._settings, self._params, self._packed, self._state, self._ring, self._counters, self._out,
        )  # fmt: skip
        if not code:
            return None
        kind = KINDS[code - 1]
        joints = tuple(int(i) for i in np.flatnonzero(self._out))
        text = "joints " + ", ".join(self.names[i] for i in joints)
        return EncoderFinding(kind, joints, _TEXTS[kind].format(text))
