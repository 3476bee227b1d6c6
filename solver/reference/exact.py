r"""Exact solutions used as tests and as initial guesses.

The vertical stretching thread (no bending, no inertia, no surface tension), with
:math:`\zeta` measured down from the nozzle and :math:`A U = Q`:

.. math:: 3(A U')' + A = 0 \;\Rightarrow\; (\ln U)'' = -\frac{1}{3U}, \qquad
          \Big(\frac{U'}{U}\Big)^2 = \frac{2}{3U} + K.

With a tension-free lower end at :math:`\zeta = L` (:math:`U'(L) = 0`, speed :math:`U_L`),
:math:`K = -2/(3U_L)` and

.. math:: U(\zeta) = U_L \sin^2\!\Big(\arcsin\sqrt{U_0/U_L} + \frac{\zeta}{\sqrt{6U_L}}\Big),
          \qquad L = \sqrt{6U_L}\,\Big(\frac{\pi}{2} - \arcsin\sqrt{U_0/U_L}\Big).

(Re-derived here: substitute :math:`U = U_L\sin^2\vartheta`; then
:math:`U' = \sqrt{2U/3}\sqrt{1 - U/U_L}` gives :math:`\vartheta' = 1/\sqrt{6U_L}`.) The
end speed :math:`U_L(L, U_0)` is the free-fall speed that sets the coiling speed; for
:math:`U_0 \ll U_L` it tends to :math:`2L^2/(3\pi^2)`.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq


def free_fall_length(U_L: float, U0: float) -> float:
    """Length of a tension-free vertical thread that accelerates from U0 to U_L."""
    return math.sqrt(6.0 * U_L) * (0.5 * math.pi - math.asin(math.sqrt(U0 / U_L)))


def free_fall_speed(L: float, U0: float) -> float:
    """The speed U_L at the tension-free end of a vertical thread of length L.

    Raises:
        ValueError: for L <= 0 or U0 <= 0.
    """
    if L <= 0 or U0 <= 0:
        raise ValueError(f"need L > 0 and U0 > 0, got L={L}, U0={U0}")
    # L(U_L) increases from 0 (U_L = U0) to infinity; bracket then solve.
    hi = max(2.0 * U0, 2.0 * L**2 / (3.0 * math.pi**2) + U0) * 2.0
    while free_fall_length(hi, U0) < L:
        hi *= 2.0
    return brentq(lambda u: free_fall_length(u, U0) - L, U0, hi, xtol=1e-15, rtol=1e-15, maxiter=200)


def stretching_thread(zeta, U0: float, L: float):
    """Speed and tension of the tension-free vertical thread.

    Args:
        zeta: depth below the nozzle, 0 <= zeta <= L.
        U0: exit speed.
        L: thread length (the fall height for a vertical thread).

    Returns:
        (U, T, U_L) with ``T = 3 Q U'/U`` per unit flow rate Q = 1... in units where the
        flow rate is 1: multiply ``T`` by Q for the tension.
    """
    U_L = free_fall_speed(L, U0)
    th = np.arcsin(np.sqrt(U0 / U_L)) + np.asarray(zeta) / np.sqrt(6.0 * U_L)
    U = U_L * np.sin(th) ** 2
    dU = 2.0 * U_L * np.sin(th) * np.cos(th) / np.sqrt(6.0 * U_L)
    T_per_Q = 3.0 * dU / U
    return U, T_per_Q, U_L
