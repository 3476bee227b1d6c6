r"""Steady coiling of a viscous thread on a fixed plate: the finite-element scene.

Strong form (units :math:`\nu = g = \rho = 1`; arc length :math:`s\in[0,L]` from the nozzle;
steady in the frame rotating at :math:`\Omega e_z`; see :mod:`solver.rod.model` and the
physics notes, sections 2-3):

.. math::
    x' = d,\quad d' = \tfrac{\omega-\Omega e_z}{U}\times d,\quad
    3AU' = N\cdot d\,[-\pi\gamma a],\quad N' = Ae_z\,[+A\,\mathrm{acc}],\quad
    M' = -d\times N,\quad \omega' = \tfrac{M_\perp}{3I} + \tfrac{(M\cdot d)d}{J}.

Unknowns: 16 states plus the eigenvalue :math:`\Omega` and the free length :math:`L`, all
on :math:`\sigma = s/L\in[0,1]` (the state equations are multiplied by :math:`L`).
Boundary conditions (18; :mod:`solver.rod.conditions`):

* nozzle :math:`\sigma = 0`: :math:`x = (0,0,H)`, :math:`d = -e_z`, :math:`U = U_0`,
  :math:`\omega = 0` (the fluid leaves a fixed nozzle without rotating);
* contact :math:`\sigma = 1`: :math:`z = 0`; no slip :math:`u = Ud + \Omega e_z\times x = 0`
  (its vertical component already makes the thread horizontal); the phase condition
  :math:`y = 0`; and either **glued** :math:`\omega = 0` (the deposited thread is stuck
  to the plate and does not rotate, as in DVR: then :math:`|\kappa| = 1/R`) or
  **moment-free** :math:`M = 0` (a smooth elastica-like touchdown). Both are one compiled
  form, :math:`(1-\lambda)\omega + \lambda\hat M = 0` with :math:`\lambda\in\{0, 1\}`, so that
  :func:`other_contact` can carry a converged coil from one model to the other by
  continuation in :math:`\lambda`: the two models are compared on one state.

The default is the glued contact. Unknown scales: :math:`U = U_0\hat U`, :math:`N = Q\hat N`,
:math:`M = Q a_0\hat M` (so the Newton residual norms are O(1)).

**Which state.** Without inertia the coil is unique on the heights studied. With inertia
several coils coexist over ranges of H (Ribe 2004; folds of the ``uc_curve --inertia``
branch). :func:`solve_robust` returns a state that does not depend on the mesh: the crude
guess is solved without inertia at the target height, then the inertia factor is continued
from 0 to 1 by pseudo-arclength (through folds in the factor), and the **first arrival at
factor 1** is returned: the coil connected to the inertia-free coil of the same thread.

Outputs: :math:`\Omega_c`, :math:`R_c = |x_\perp(L)|`, :math:`U_c = R_c\Omega_c`, :math:`L`,
the radius profile :math:`a(z)`, the contact curvature, and the power balance of section 2
of the physics notes (input :math:`QH + [N\cdot u + M\cdot\omega]_0^L` against dissipation).
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np

from solver.errors import SolveError
from solver.reference import exact
from solver.rod import conditions
from solver.rod.fields import STATE as RODSTATE
from solver.rod.model import KNOWN_TERMS, Thread, check_terms
from solver.rod.problem import Discretisation, RodProblem, SolveRecord
from solver.rod.terms import state_equations

__all__ = ["Discretisation", "SolveRecord", "SteadyResult", "SteadyCoiling", "solve_robust", "solve_steady",
           "other_contact", "coiling_reference"]

log = logging.getLogger(__name__)

STATE = [*RODSTATE, "Om", "L"]
REQUIRED_TERMS = ("gravity", "stretching", "bending", "twist")


@dataclass
class SteadyResult(SolveRecord):
    """A converged (or failed) steady-coiling solution; like scipy's ``BVPResult``."""

    Omega_c: float
    R_c: float
    U_c: float
    L: float
    a_contact: float
    kappa_contact: float
    U_contact: float


class SteadyCoiling:
    """The steady-coiling rod problem, compiled once and re-solved for new parameters.

    It is a continuation problem in the fall height (:class:`solver.numerics.continuation.Continuable`:
    ``get_param``/``set_param`` act on H).

    Args:
        thread: dimensionless parameters and the physics terms to assemble.
        disc: mesh and element.
        petsc_options: extra PETSc options (e.g. from the command line).
    """

    def __init__(self, thread: Thread, disc: Discretisation | None = None, petsc_options=None):
        check_terms(thread.terms, required=REQUIRED_TERMS, allowed=KNOWN_TERMS)
        conditions.check_plate_contact(thread.contact)
        self.disc = disc or Discretisation()
        rod = self.rod = RodProblem(thread, self.disc, STATE, "rotating",
                                    extra_constants={"inertia": 1.0, "blend": _blend(thread.contact)})
        R, c = rod.R, rod.c
        R.inertia_factor = c.inertia
        rhs = state_equations(R, thread.terms)
        rhs["Om"] = 0.0 * R.Om
        rhs["L"] = 0.0 * R.L
        rod.check = self._check_physical
        rod.assemble(rhs, conditions.nozzle(c), conditions.plate(R, c, c.blend), petsc_options)
        self.bvp, self.solver = rod.bvp, rod.solver
        # the core's diagnostics, used as the scene's own (composition, no delegating copies)
        self.power_balance, self.invariant_spread, self.profiles = rod.power_balance, rod.invariant_spread, rod.profiles

    @property
    def thread(self) -> Thread:
        """The thread of the current state."""
        return self.rod.thread

    # -- parameters ---------------------------------------------------------------------------
    def set_thread(self, thread: Thread) -> None:
        """Change H, a0, U0, gamma without recompiling (terms and contact must not change)."""
        self.rod.set_thread(thread)

    def set_contact(self, contact: str) -> None:
        """Switch between the glued and the moment-free contact (one compiled form)."""
        conditions.check_plate_contact(contact)
        self.rod.thread = self.thread.with_(contact=contact)
        self.rod.c.blend.value = _blend(contact)

    def get_param(self) -> float:
        """The continued parameter: the fall height H."""
        return float(self.rod.c.H.value)

    def set_param(self, H: float) -> None:
        """Set the fall height (the nozzle's Dirichlet value)."""
        self.rod.thread = self.thread.with_(H=float(H))
        self.rod.c.H.value = float(H)

    def vector(self):
        """The live PETSc solution vector."""
        return self.rod.vector

    def accept(self, info) -> SteadyResult:
        """The result of a converged state; raises SolveError if it is not physical."""
        self.rod.require_physical(info)
        return self._result(info)

    def inertia_factor(self):
        """The inertia factor (0 to 1) as a continuation parameter."""
        c = self.rod.c

        def set_(t):
            c.inertia.value = t
        return self.rod.parameter(lambda: c.inertia.value, set_, self.accept)

    def contact_blend(self):
        """The contact blend lambda (0 glued, 1 moment-free) as a continuation parameter."""
        c = self.rod.c

        def set_(t):
            c.blend.value = t
        return self.rod.parameter(lambda: c.blend.value, set_, self.accept)

    # -- initial guess ------------------------------------------------------------------------
    def crude_guess(self, R_guess: float | None = None) -> None:
        """A stem-plus-heel guess: the exact vertical stretching thread above a quarter-turn heel.

        The heel's horizontal projection is the half circle from the axis to (R, 0) (tangent
        -e_y at the contact, as no slip needs for Omega > 0), its height ``R``; the speed
        follows the exact tension-free thread of :mod:`solver.reference.exact` along the depth.
        ``R_guess`` defaults to the gravitational-coiling scale ``(nu Q/g)^(1/4)``.
        """
        th = self.thread
        Rg = R_guess if R_guess is not None else 1.2 * th.Q**0.25
        h = min(1.5 * Rg, 0.5 * th.H)
        t = np.linspace(0.0, 1.0, 400)
        m_stem = 200
        zs = np.linspace(th.H, h, m_stem)
        xs = np.zeros((m_stem, 3))
        xs[:, 2] = zs
        alpha = np.pi * (1.0 - t**2)
        heel = np.stack([0.5 * Rg * (1 + np.cos(alpha)), 0.5 * Rg * np.sin(alpha),
                         h * (1.0 - np.sin(0.5 * np.pi * t))], axis=1)
        pts = np.vstack([xs, heel[1:]])
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        L = s[-1]
        sig = s / L
        dpts = np.gradient(pts, s, axis=0)
        dvec = dpts / np.linalg.norm(dpts, axis=1, keepdims=True)
        dvec[0] = [0, 0, -1]
        depth = np.minimum(th.H - pts[:, 2], th.H)
        U, T_over_Q, U_L = exact.stretching_thread(depth, th.U0, th.H)
        U = np.maximum(U, th.U0)
        Om = U[-1] / Rg
        Nvec = (th.Q * T_over_Q)[:, None] * dvec
        ddv = np.gradient(dvec, s, axis=0)
        wv = Om * np.array([0, 0, 1.0]) + U[:, None] * np.cross(dvec, ddv)
        table = np.column_stack([pts, dvec, U / th.U0, Nvec / th.Q, np.zeros((len(s), 3)), wv,
                                 np.full(len(s), Om), np.full(len(s), L)])
        self.bvp.set_values(sig, table)

    # -- solve ----------------------------------------------------------------------------------
    def solve(self, raise_on_failure: bool = True) -> SteadyResult:
        """Newton from the current state; returns the result with derived quantities.

        Raises:
            SolveError: SNES did not converge, or converged onto a non-physical state
                (a non-positive speed or length, a contact off the plate).
        """
        return self._result(self.rod.newton(raise_on_failure))

    def _check_physical(self) -> str:
        vals = self.bvp.values()
        i = self.bvp.index
        last = vals[-1]
        if not np.all(vals[:, i["U"]] > 0):
            return "non-positive speed"
        L, Om = last[i["L"]], last[i["Om"]]
        R_c = math.hypot(last[i["x0"]], last[i["x1"]])
        if not (L > 0 and R_c > 0 and Om > 0):
            return f"L={L:.3g}, R_c={R_c:.3g}, Omega_c={Om:.3g}"
        if L < 0.9 * self.thread.H:
            return f"L={L:.4g} shorter than the fall height"
        return ""

    def _result(self, info) -> SteadyResult:
        last = self.bvp.values()[-1]
        i = self.bvp.index
        th = self.thread
        Om, L = last[i["Om"]], last[i["L"]]
        R_c = math.hypot(last[i["x0"]], last[i["x1"]])
        U_L = last[i["U"]] * th.U0
        kappa = self.rod.contact_curvature() if info.converged else float("nan")
        return SteadyResult(Omega_c=Om, R_c=R_c, U_c=R_c * Om, L=L,
                            a_contact=math.sqrt(th.Q / (math.pi * U_L)), kappa_contact=kappa,
                            U_contact=U_L, **self.rod.record(info))

    # -- diagnostics ----------------------------------------------------------------------------


def _blend(contact: str) -> float:
    return 0.0 if contact == "glued" else 1.0


#: A thread for which the crude guess is known to converge: the homotopy's starting point.
ANCHOR = dict(H=0.8, a0=0.03, U0=0.003)


def _crude(prob: SteadyCoiling):
    """Newton from the crude guess with three coil-radius guesses; the last error if all fail."""
    last = None
    for factor in (1.2, 0.7, 2.0):
        prob.crude_guess(R_guess=factor * prob.thread.Q**0.25)
        try:
            return prob.solve(), None
        except SolveError as e:
            last = e
    return None, last


def solve_robust(prob: SteadyCoiling) -> tuple[SteadyResult, str]:
    """Solve ``prob`` (at its current thread) without a good initial guess.

    Strategy: the crude guess with three coil-radius guesses (with inertia: see the module
    docstring, the inertia-free coil continued in the inertia factor); for the moment-free
    contact, the glued coil continued in the contact blend; else a homotopy from
    :data:`ANCHOR` (same terms and contact) to the target, moving log H, log a0, log U0 and
    gamma together along a straight line, each failed step halved (down to 1/256 of the
    distance) before giving up.

    Returns:
        (result, how) with ``how`` one of ``"crude guess"``, ``"inertia homotopy"``,
        ``"contact homotopy"`` and ``"homotopy"``.

    Raises:
        SolveError: no route converged; the message names the parameter values reached.
    """
    from solver.numerics.continuation import natural_step

    target = prob.thread
    if target.has("inertia"):
        # the state must not depend on the mesh: never take a crude-guess coil with inertia
        return _inertia_homotopy(prob), "inertia homotopy"
    res, last = _crude(prob)
    if res is not None:
        return res, "crude guess"
    if target.contact != "glued":
        try:
            return _contact_homotopy(prob), "contact homotopy"
        except SolveError as e:
            last = e
    anchor = target.with_(gamma=0.0, **ANCHOR)
    prob.set_thread(anchor)
    prob.crude_guess()
    try:
        prob.solve()
    except SolveError:
        prob.set_thread(target)
        raise last from None
    lt = np.log([target.H, target.a0, target.U0])
    la = np.log([anchor.H, anchor.a0, anchor.U0])

    def set_(t):
        H, a0, U0 = np.exp(la + t * (lt - la))
        prob.set_thread(target.with_(H=float(H), a0=float(a0), U0=float(U0), gamma=t * target.gamma))

    state = {"t": 0.0}

    def set_t(t):
        state["t"] = t
        set_(t)

    h = prob.rod.parameter(lambda: state["t"], set_t, prob.accept)
    try:
        res, _ = natural_step(h, 1.0)
    except SolveError as e:
        th = prob.thread
        prob.set_thread(target)
        gam = f", gamma={target.gamma:g}" if target.gamma else ""
        gam_at = f", gamma={th.gamma:.4g}" if target.gamma else ""
        raise SolveError(f"no steady coiling found for H={target.H:g}, a0={target.a0:g}, U0={target.U0:g}{gam}: "
                         f"homotopy from the anchor stalled at H={th.H:.4g}, a0={th.a0:.4g}, U0={th.U0:.4g}{gam_at}",
                         e.reason, e.residual, e.iterations) from None
    prob.set_thread(target)
    return res, "homotopy"


def _inertia_homotopy(prob: SteadyCoiling) -> SteadyResult:
    """The inertia-free coil at the target, then the inertia factor 0 -> 1 (first arrival).

    The factor is followed by pseudo-arclength (through folds in the factor) with bounded
    steps, so the branch is followed continuously from factor 0 and the coil returned does
    not depend on the mesh (natural steps can jump between coexisting coils).
    """
    from solver.numerics.continuation import ArclengthOptions, continue_to

    factor = prob.inertia_factor()
    factor.set_param(0.0)
    res, last = _crude(prob)
    if res is None:
        factor.set_param(1.0)
        raise SolveError(f"no inertia-free coil at this height to start the inertia homotopy from ({last})",
                         last.reason, last.residual, last.iterations)
    try:
        return continue_to(factor, 1.0, ArclengthOptions(ds=0.05, ds_min=1e-6, ds_max=0.1))
    except SolveError as e:
        factor.set_param(1.0)
        raise SolveError(f"inertia homotopy: {e}", e.reason, e.residual, e.iterations) from None


def _contact_homotopy(prob: SteadyCoiling) -> SteadyResult:
    """The glued coil, continued in the contact blend up to the problem's contact model."""
    contact = prob.thread.contact
    prob.set_contact("glued")
    res, last = _crude(prob)
    if res is None:
        prob.set_contact(contact)
        raise last
    res = other_contact(prob, contact)
    return res


def other_contact(prob: SteadyCoiling, contact: str) -> SteadyResult:
    """Carry the converged coil of ``prob`` to ``contact`` by continuation in the contact blend.

    The result is the coil of the other contact model on the same branch (what a comparison
    of the two models must use: from a crude guess the other model may land on another
    coil). ``prob`` is left at ``contact``.

    Raises:
        SolveError: the continuation stalled (the blend reached is named).
    """
    from solver.numerics.continuation import ArclengthOptions, continue_to

    conditions.check_plate_contact(contact)
    start = prob.thread.contact
    lam = prob.contact_blend()
    try:
        res = continue_to(lam, _blend(contact), ArclengthOptions(ds=0.05, ds_min=1e-6, ds_max=0.2))
    except SolveError as e:
        reached = lam.get_param()
        prob.set_contact(start)
        raise SolveError(f"contact homotopy from {start} to {contact} stalled at blend {reached:.4g} "
                         f"(0 = glued, 1 = moment-free): {e}", e.reason, e.residual, e.iterations) from None
    prob.set_contact(contact)
    return res


def solve_steady(thread: Thread, disc: Discretisation | None = None, petsc_options=None
                 ) -> tuple[SteadyCoiling, SteadyResult]:
    """Build and solve one steady-coiling problem without an initial guess."""
    t0 = time.perf_counter()
    prob = SteadyCoiling(thread, disc, petsc_options)
    res, how = solve_robust(prob)
    log.debug("steady solve (%s) %.3f s", how, time.perf_counter() - t0)
    return prob, res


def coiling_reference(thread: Thread, disc: Discretisation | None = None, petsc_options=None):
    """U_c, Omega_c, R_c (a :class:`SteadyResult`) and the profiles of steady glued coiling of ``thread``."""
    prob, res = solve_steady(thread.with_(contact="glued"), disc, petsc_options)
    return res, prob.profiles()
