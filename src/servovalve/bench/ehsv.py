r"""Third-order EHSV: torque motor / first stage (2nd order) and spool with mechanical feedback.

docs/theory.md §7.2 ([std] structure, [default] values):

.. math::

    \ddot\theta = \omega_{TM}^2\,(u - x_S/x_{S,max} - \theta) - 2\zeta_{TM}\omega_{TM}\dot\theta,
    \qquad \dot x_S = \omega_{SP}\,x_{S,max}\,\theta

with the normalised command u = k_TM·i/i_max + x_bias/x_S,max (k_TM: torque-motor gain factor,
1 when healthy; x_bias: spool null bias). Static gain x_S = x_S,max·u. Spool end stops clamp
x_S at ±x_S,stop (its velocity is then zero because the position is held).

The chain is linear between its clamps, so the bench advances it with the exact zero-order-hold
discretisation z_{n+1} = Φ z_n + Γ u_n (one 3×3 matrix exponential, computed once): cheaper and
more accurate than a Runge–Kutta step, and stable at any dt.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.linalg import expm

from ..params import EHSV

__all__ = ["ehsv_matrices", "ehsv_discrete"]


def ehsv_matrices(e: EHSV) -> tuple[np.ndarray, np.ndarray]:
    """Continuous state-space (A, B) of the EHSV, state z = (θ, dθ/dt, xS), input u [-]."""
    w, z = e.w_tm, e.zeta_tm
    a = np.array([
        [0.0, 1.0, 0.0],
        [-w * w, -2.0 * z * w, -w * w / e.xs_max],
        [e.w_sp * e.xs_max, 0.0, 0.0],
    ])
    b = np.array([0.0, w * w, 0.0])
    return a, b


@functools.lru_cache(maxsize=256)
def ehsv_discrete(e: EHSV, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation (Φ, Γ) of the EHSV for step ``dt`` [s].

    Cached (batches repeat the same EHSV); the returned arrays are read-only.
    """
    a, b = ehsv_matrices(e)
    m = np.zeros((4, 4))
    m[:3, :3] = a * dt
    m[:3, 3] = b * dt
    em = expm(m)
    phi, gam = em[:3, :3].copy(), em[:3, 3].copy()
    phi.flags.writeable = False
    gam.flags.writeable = False
    return phi, gam
