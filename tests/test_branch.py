"""servovalve._branch.rare: a select with branch weights, the value of the plain select."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from servovalve._branch import rare


@njit
def _clip_rare(x, lo, hi):
    x = rare(x > hi, hi, x)
    return rare(x < lo, lo, x)


@njit
def _clip_select(x, lo, hi):
    x = hi if x > hi else x
    return lo if x < lo else x


def test_rare_gives_the_selects_value_bit_for_bit_nan_included():
    xs = [-2.0, -1.0, -0.0, 0.0, 0.5, 1.0, 3.0, math.inf, -math.inf, math.nan]
    for x in xs:
        a, b = _clip_rare(x, -1.0, 1.0), _clip_select(x, -1.0, 1.0)
        assert np.float64(a).tobytes() == np.float64(b).tobytes(), x


def test_rare_carries_branch_weights_into_the_compiled_code():
    _clip_rare(0.0, -1.0, 1.0)
    ir = next(iter(_clip_rare.inspect_llvm().values()))
    assert "branch_weights" in ir
