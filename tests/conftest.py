"""Shared fixtures: bench runs of the default scenario are computed once per session."""

from __future__ import annotations

import functools

import numpy as np
import pytest


@functools.cache
def _run(model: str, dt: float | None = None, fsj: float | None = None,
         fdj: float | None = None):
    from servovalve.bench import default_scenario, simulate

    sc = default_scenario()
    if fsj is not None:
        sc = sc.updated(jack={"fsj": fsj, "fdj": fdj})
    return simulate(model, sc, dt=dt)


@pytest.fixture(scope="session")
def paper_run():
    """``paper_run(model, dt=None, fsj=None, fdj=None)`` -> cached Result of the paper scenario."""
    return _run


def window(res, t0: float, t1: float) -> slice:
    """Index slice of recorded samples with t0 <= t < t1."""
    i0, i1 = np.searchsorted(res.t, [t0, t1])
    return slice(int(i0), int(i1))
