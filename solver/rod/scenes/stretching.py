r"""The vertical stretching thread (no bending): the exactly solvable limit of the rod.

Depth :math:`\zeta = L\sigma` below the nozzle, tension :math:`T = N\cdot d`:

.. math:: U' = \frac{T - \pi\gamma a}{3A}, \qquad T' = -A, \qquad A = Q/U,

with :math:`U(0) = U_0` and at the lower end either a tension-free end :math:`T(L) = 0`
(the free-fall thread of :mod:`solver.reference.exact`) or a prescribed end speed
:math:`U(L) = V` (a belt pulling the thread). Terms: ``gravity``, ``stretching`` (required),
``surface_tension`` (optional). Same discretisation as the full rod
(:class:`solver.rod.fem.FirstOrderBVP`), so it tests the method on an exact solution.
"""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from solver.rod.fem import FirstOrderBVP
from solver.rod.model import check_terms


class StretchingThread:
    """FE model of the vertical stretching thread.

    Args:
        L: thread length (fall height).
        U0: exit speed.
        a0: nozzle radius.
        nodes: mesh nodes on [0, 1].
        degree: element degree.
        end: ``"free"`` (T(L) = 0) or ``"speed"`` (U(L) = V).
        V: end speed for ``end="speed"``.
        terms: physics terms (gravity and stretching required).
        gamma: surface tension.
    """

    def __init__(self, L, U0, a0, nodes, degree=2, end="free", V=None, terms=("gravity", "stretching"),
                 gamma=0.0, petsc_options=None):
        check_terms(terms, required=("gravity", "stretching"),
                    allowed=("gravity", "stretching", "surface_tension"))
        if end not in ("free", "speed"):
            raise ValueError(f"end must be 'free' or 'speed', got {end!r}")
        self.L, self.U0, self.a0, self.end = L, U0, a0, end
        self.Q = math.pi * a0**2 * U0
        b = self.bvp = FirstOrderBVP(nodes, degree, ["U", "T"])
        U = U0 * b["U"]
        T = self.Q * b["T"]
        A = self.Q / U
        st = math.pi * gamma * (A / math.pi) ** 0.5 if "surface_tension" in terms else 0.0
        rhs = {"U": L * (T - st) / (3 * A) / U0, "T": -L * A / self.Q}
        contact = {"T": b["T"]} if end == "free" else {"T": b["U"] - V / U0}
        b.residual(rhs, {"U": 1.0}, contact)
        self.fields = SimpleNamespace(U=U, T=T)
        b.compile(global_options=petsc_options)

    def guess(self, U_end: float) -> None:
        """Linear speed from U0 to ``U_end``, tension from the weight below."""
        s = np.linspace(0, 1, 50)
        U = self.U0 + (U_end - self.U0) * s
        T = (self.L * (1 - s)) * self.Q / np.sqrt(self.U0 * U_end)
        self.bvp.set_values(s, np.column_stack([U / self.U0, T / self.Q]))

    def solve(self):
        """Newton; returns the SNES info."""
        return self.bvp.solver.solve()

    def speed(self) -> tuple[np.ndarray, np.ndarray]:
        """Nodal (zeta, U)."""
        return self.bvp.sigma * self.L, self.bvp.component("U") * self.U0
