"""The encoder noise of a controller: the seed's draws in order, however a run is cut into
calls, with the first blocks of a seed shared by the runs of a process."""

from __future__ import annotations

import numpy as np
import pytest

from sprayarm.runtime.controller import NOISE_BLOCK, NOISE_KEPT_BLOCKS, _Noise

TICKS = (NOISE_KEPT_BLOCKS + 2) * NOISE_BLOCK


CUTS = [(5000,), (1,), (4999, 1, 7), (12_345,), (NOISE_BLOCK * NOISE_KEPT_BLOCKS - 3,)]


@pytest.mark.parametrize("cuts", CUTS)
def test_the_rows_are_the_seeds_draws_in_order(cuts: tuple[int, ...]) -> None:
    expected = np.random.default_rng(11).standard_normal((TICKS, 8))
    for _run in range(2):  # the second run takes the kept blocks
        noise = _Noise(11, 8)
        k, index = 0, 0
        while k < TICKS - 1:
            stop = min(k + cuts[index % len(cuts)], TICKS - 1)
            rows = noise.rows(k, stop)
            assert rows.flags.writeable and rows.flags.c_contiguous
            assert rows.tobytes() == expected[k:stop].tobytes()
            rows[:] = 0.0  # a run's rows are its own: the kept blocks are not touched
            k, index = stop, index + 1
    assert noise.rows(TICKS - 1, TICKS - 1).shape == (1, 8)  # at least one row


def test_a_short_run_then_a_long_one_of_a_new_seed() -> None:
    expected = np.random.default_rng(12).standard_normal((TICKS, 8))
    short = _Noise(12, 8)
    assert short.rows(0, NOISE_BLOCK + 10).tobytes() == expected[: NOISE_BLOCK + 10].tobytes()
    long = _Noise(12, 8)  # the kept blocks not all drawn yet: drawn in order, then on
    assert long.rows(0, 3).tobytes() == expected[:3].tobytes()
    assert long.rows(3, TICKS - 1).tobytes() == expected[3 : TICKS - 1].tobytes()
