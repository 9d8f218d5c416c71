"""The compiled tick of the encoder plausibility (control.plausibility.EncoderCheck): one
call a reading, no allocation. Imported by EncoderCheck on its first use only (the check
runs on a machine backend's readings, so a run on the compiled plant never loads it).

`check_reading(q, command, supply, settings, params, packed, state, ring, counters, out)`
judges the reading q (n,) after the valve commands (n,) of the period before it and
returns a finding code (NONE, JUMP, FROZEN, REVERSED, STUCK, UNREAD), its joints marked
1 in out (n,). The expected motion of every joint over that period is the hydraulic
plant's model (hydraulics.kernels.plant_advance_inline, one sub-step, the pump unlimited
in `packed`) advanced from the last reading with the commands, its spool kept in
`state`; it is then scaled by the pump's supply factor `supply` (NaN: not reported, the
nominal pump's flow sharing of the model's demand instead). Layouts: the module's
constants (settings S_*, params P_* rows, state rows, ring (RING_ROWS, length, n)).
"""

from __future__ import annotations

import math

import numba as nb

from sprayarm.hydraulics.kernels import plant_advance_inline

# settings (1D)
S_DT, S_PUMP, S_FROZEN_TICKS, S_SETTLE_TICKS, S_STUCK_TICKS, S_STUCK_SHARE = 0, 1, 2, 3, 4, 5
S_SPOOL_TICKS, S_FOLLOW = 6, 7
SETTINGS = 8
# params rows (n,) each
P_SPEED_STEP, P_SLACK, P_REVERSE, P_OPEN, P_FROZEN_MIN, P_STUCK_MIN = 0, 1, 2, 3, 4, 5
P_NEAR_LOWER, P_NEAR_UPPER = 6, 7  # within these of its stops a joint is on them
PARAM_ROWS = 8
# state rows (n,) each
LAST, MISSED, SAME, OPEN_TICKS, DIRECTION, SINCE, SPOOL, CUMULATIVE = range(8)
MODEL_Q, MODEL_QDOT, MODEL_FLOWS = 8, 9, 10  # the model's scratch
STATE_ROWS = 11
# ring rows: the readings and the cumulative expected motion of the last ticks
RING_Q, RING_EXPECTED = 0, 1
RING_ROWS = 2
# finding codes (the order in which they are reported)
NONE, JUMP, FROZEN, REVERSED, STUCK, UNREAD = 0, 1, 2, 3, 4, 5

RO1 = nb.types.Array(nb.float64, 1, "C", readonly=True)
RO2 = nb.types.Array(nb.float64, 2, "C", readonly=True)
F2 = nb.float64[:, ::1]
F3 = nb.float64[:, :, ::1]
I1 = nb.int64[::1]


@nb.njit(nb.int64(RO1, RO1, nb.float64, RO1, RO2, RO1, F2, F3, I1, I1), cache=True, error_model="numpy")
def check_reading(q, command, supply, settings, params, packed, state, ring, counters, out):  # type: ignore[no-untyped-def]
    """See the module docstring. counters[0]: the readings so far (the ring's slot)."""
    n = q.shape[0]
    length = ring.shape[1]
    slot = counters[0]
    frozen_ticks = settings[S_FROZEN_TICKS]
    stuck_ticks = int(settings[S_STUCK_TICKS])
    # the model: every joint from its last reading with the commands of the period
    model_q = state[MODEL_Q]
    for i in range(n):
        last = state[LAST, i]
        model_q[i] = last if math.isfinite(last) else 0.0
    demand, _ = plant_advance_inline(
        model_q, state[MODEL_QDOT], state[SPOOL], command, settings[S_DT], 1, packed, state[MODEL_FLOWS]
    )
    share = supply
    if not math.isfinite(share):  # the machine does not report its pump: the nominal pump's sharing
        share = 1.0
        if demand > settings[S_PUMP]:
            share = settings[S_PUMP] / demand
    now = slot % length
    old_frozen = (slot - int(frozen_ticks)) % length
    old_stuck = (slot - stuck_ticks) % length
    jumped = frozen = reversed_ = stuck = unread = 0
    followers = 0  # joints whose valve asks for enough motion over the stuck window, and that follow it
    for i in range(n):
        out[i] = 0
        last = state[LAST, i]
        expected = 0.0
        if math.isfinite(last):
            expected = (model_q[i] - last) * share
            if (expected > 0.0 and last >= params[P_NEAR_UPPER, i]) or (
                expected < 0.0 and last <= params[P_NEAR_LOWER, i]
            ):
                expected = 0.0  # on its stop (a noisy reading just short of it asks for nothing)
        cumulative = state[CUMULATIVE, i] + expected
        state[CUMULATIVE, i] = cumulative
        value = q[i]
        read = math.isfinite(value)
        known = read and math.isfinite(last)
        command_i = command[i]
        direction = 0.0
        if command_i > params[P_OPEN, i]:
            direction = 1.0
        elif command_i < -params[P_OPEN, i]:
            direction = -1.0
        if direction != 0.0 and direction == state[DIRECTION, i]:
            state[OPEN_TICKS, i] += 1.0
        else:
            state[OPEN_TICKS, i] = 1.0 if direction != 0.0 else 0.0
        state[DIRECTION, i] = direction
        if known:
            bound = params[P_SPEED_STEP, i] * (state[MISSED, i] + 1.0) + params[P_SLACK, i]
            if abs(value - last) > bound:
                out[i] |= 1 << JUMP
                jumped += 1
            if value == last and direction != 0.0:
                state[SAME, i] += 1.0
                state[SINCE, i] += abs(expected)
            else:
                state[SAME, i] = 0.0
                state[SINCE, i] = 0.0
        elif read:
            state[SAME, i] = 0.0
            state[SINCE, i] = 0.0
        if state[SAME, i] >= frozen_ticks and state[SINCE, i] >= params[P_FROZEN_MIN, i]:
            out[i] |= 1 << FROZEN
            frozen += 1
        ring[RING_Q, now, i] = value
        ring[RING_EXPECTED, now, i] = cumulative
        if read and slot >= frozen_ticks:
            before = ring[RING_Q, old_frozen, i]
            settled = state[OPEN_TICKS, i] >= settings[S_SETTLE_TICKS]
            if math.isfinite(before) and settled and (value - before) * direction < -params[P_REVERSE, i]:
                out[i] |= 1 << REVERSED
                reversed_ += 1
        if read and slot >= stuck_ticks:
            before = ring[RING_Q, old_stuck, i]
            asked = cumulative - ring[RING_EXPECTED, old_stuck, i]
            # open one way over the whole window and the spool's settling before it
            open_along = state[OPEN_TICKS, i] > stuck_ticks + settings[S_SPOOL_TICKS]
            if math.isfinite(before) and open_along and asked * direction >= params[P_STUCK_MIN, i]:
                along = (value - before) * direction
                if along < settings[S_STUCK_SHARE] * abs(asked):
                    out[i] |= 1 << STUCK
                    stuck += 1
                elif along >= settings[S_FOLLOW] * abs(asked):
                    followers += 1
        if read:
            state[LAST, i] = value
            state[MISSED, i] = 0.0
        else:
            state[MISSED, i] += 1.0
            out[i] |= 1 << UNREAD
            unread += 1
    counters[0] = slot + 1
    if stuck and not math.isfinite(supply) and followers == 0:
        stuck = 0  # no pump figures, and no other joint moves as asked: the pump may be weak
    for code, count in (
        (JUMP, jumped),
        (FROZEN, frozen),
        (REVERSED, reversed_),
        (STUCK, stuck),
        (UNREAD, unread),
    ):
        if count:
            for i in range(n):
                out[i] = 1 if out[i] & (1 << code) else 0
            return code
    return NONE
