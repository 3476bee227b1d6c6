r"""Consistent restarts of the belt scene's integrator after a change of the state or of the contact's rows.

A cut changes the state (the contact's reaction, the moments and the rates jump); a switch
from stuck to laying changes the rows. The integrator then restarts from a damped Newton
solve (backtracking line search) of one backward-Euler step, whose result must be physical;
BDF takes over from its end at order 1 (see docs/belt.md, "Consistent restarts").
"""
from __future__ import annotations

import logging

import numpy as np

log = logging.getLogger("solver.rod.scenes.belt.simulation")


class ConsistentRestart:
    """The restarts of one :class:`~.simulation.BeltSimulation` (its damped Newton solver compiled once)."""

    def __init__(self, sim):
        self.sim = sim
        self._init = None

    def _init_solver(self):
        """The damped Newton solve of a backward-Euler step F(y, (y - y0)/h) = 0 (compiled once)."""
        sim = self.sim
        if self._init is None:
            import ufl
            from dolfinx import fem

            from solver.numerics.snes import SNESSolver
            b = sim.bvp
            u_old = fem.Function(b.V)
            h = b.constant(1e-4)
            F = ufl.replace(sim.qs.F, {sim.rod.ut: (b.u - u_old) / h})
            J = ufl.derivative(F, b.u, ufl.TrialFunction(b.V))
            s = SNESSolver(fem.form(F), fem.form(J), b.u, b.bcs,
                           {"snes_linesearch_type": "bt", "snes_max_it": 15}, None)
            self._init = (u_old, h, s)
        return self._init

    #: the backward-Euler steps (in T_c) tried, in order, to start consistently after a change
    #: of the state (a cut: the algebraic unknowns jump) or of the rows (an unstick: the
    #: discrete laying mode's hidden constraint holds only to the discretisation error at the
    #: switch, and a step much shorter than 1e-3 T_c cannot absorb the difference)
    CONSISTENT_STEPS = {"cut": (1e-4, 1e-3, 1e-2), "unstick": (1e-3, 3e-3), "retry": (1e-4, 1e-3, 1e-5)}

    def restart(self, t: float, vals: np.ndarray, dt: float | None = None, consistent: str | None = "cut",
                 fallback: bool = True) -> bool:
        """Continue from the nodal state ``vals`` at t (BDF restarts at order 1); False when no start is found.

        With ``consistent`` (a key of :attr:`CONSISTENT_STEPS`), the algebraic unknowns are
        first made consistent with the state's shape and contact by a damped Newton solve of
        one backward-Euler step (the first of the listed lengths that converges to a physical
        state); the run then continues from the end of that step. Without, TS starts from the
        state itself. When no listed step works, TS starts from the state itself
        (``fallback``) or nothing is changed and False is returned.
        """
        sim = self.sim
        b = sim.bvp
        b.set_nodal(vals)
        sim.t = t
        h_used = 0.0
        if consistent:
            u_old, h, s = self._init_solver()
            y0 = b.u.x.array.copy()
            for frac in self.CONSISTENT_STEPS[consistent]:
                hh = frac * sim.T_c
                u_old.x.array[:] = y0
                b.u.x.array[:] = y0
                h.value = hh
                sim._at_time(t + hh)
                info = s.solve(raise_on_failure=False)
                why = sim.unphysical(sim.nodal()) if info.converged else ""
                if info.converged and not why:
                    h_used = hh
                    break
                log.debug("t=%.6g consistent start with h = %.2g T_c failed: %s, residual %.3g %s", t, frac,
                          info.reason, info.residual, why)
            else:
                b.u.x.array[:] = y0
                if not fallback:
                    return False
        sim.t = t + h_used
        sim.integ.restart(sim.t, b.u.x.array.copy(), dt or max(min(3.0 * h_used, 1e-2 * sim.T_c), 1e-4 * sim.T_c))
        self.newton_scales()
        return True

    def newton_scales(self) -> None:
        """Newton's weights for the algebraic fields: their largest modulus in the current state."""
        sim = self.sim
        vals = sim.nodal()
        size = np.max(np.abs(vals), axis=0) + 1e-12
        sim.integ.newton_scales(np.tile(size, vals.shape[0]))
