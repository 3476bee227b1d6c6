r"""Steady coiling of a viscous thread on a fixed plate: the finite-element model.

Strong form (units :math:`\nu = g = \rho = 1`; arc length :math:`s\in[0,L]` from the nozzle;
steady in the frame rotating at :math:`\Omega e_z`; see :mod:`solver.rod.model` and the
physics notes, sections 2-3):

.. math::
    x' = d,\quad d' = \tfrac{\omega-\Omega e_z}{U}\times d,\quad
    3AU' = N\cdot d\,[-\pi\gamma a],\quad N' = Ae_z\,[+A\,\mathrm{acc}],\quad
    M' = -d\times N,\quad \omega' = \tfrac{M_\perp}{3I} + \tfrac{(M\cdot d)d}{J}.

Unknowns: 16 states plus the eigenvalue :math:`\Omega` and the free length :math:`L`, all
on :math:`\sigma = s/L\in[0,1]` (the state equations are multiplied by :math:`L`).
Boundary conditions (18):

* nozzle :math:`\sigma = 0`: :math:`x = (0,0,H)`, :math:`d = -e_z`, :math:`U = U_0`,
  :math:`\omega = 0` (the fluid leaves a fixed nozzle without rotating);
* contact :math:`\sigma = 1`: :math:`z = 0`; no slip :math:`u = Ud + \Omega e_z\times x = 0`
  (its vertical component already makes the thread horizontal); the phase condition
  :math:`y = 0`; and either **glued** :math:`\omega = 0` (the deposited thread is stuck
  to the plate and does not rotate, as in DVR: then :math:`|\kappa| = 1/R`) or
  **moment-free** :math:`M = 0` (a smooth elastica-like touchdown).

The default is the glued contact. Unknown scales: :math:`U = U_0\hat U`, :math:`N = Q\hat N`,
:math:`M = Q a_0\hat M` (so the Newton residual norms are O(1)).

Outputs: :math:`\Omega_c`, :math:`R_c = |x_\perp(L)|`, :math:`U_c = R_c\Omega_c`, :math:`L`,
the radius profile :math:`a(z)`, the contact curvature, and the power balance of section 2
of the physics notes (input :math:`QH + [N\cdot u + M\cdot\omega]_0^L` against dissipation).
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from meshes.interval import graded_nodes
from solver.errors import SolveError
from solver.rod import exact
from solver.rod.fem import FirstOrderBVP
from solver.rod.model import KNOWN_TERMS, Thread, check_terms
from solver.rod.terms import collect, nozzle_conditions, rod_equations

log = logging.getLogger(__name__)

STATE = ["x0", "x1", "x2", "d0", "d1", "d2", "U", "N0", "N1", "N2", "M0", "M1", "M2",
         "w0", "w1", "w2", "Om", "L"]
REQUIRED_TERMS = ("gravity", "stretching", "bending", "twist")


@dataclass
class Discretisation:
    """Mesh and element of a rod solve.

    Attributes:
        n_cells: number of cells on sigma in [0, 1].
        degree: Lagrange degree k (nodal order 2k).
        beta: mesh refinement factor at the contact (0 = none).
        delta: width of the refined zone as a fraction of the length.
        beta0: mesh refinement factor at the nozzle, where the thread accelerates (0 = none).
        delta0: width of the refined zone at the nozzle.
    """

    n_cells: int = 80
    degree: int = 3
    beta: float = 8.0
    delta: float = 0.15
    beta0: float = 4.0
    delta0: float = 0.1


@dataclass(kw_only=True)
class SolveRecord:
    """How a rod solve went, shared by every scene's result (keyword-only fields)."""

    converged: bool
    reason: str
    newton_iterations: int
    residual: float
    wall_time_s: float
    ndofs: int
    power_balance: dict = field(default_factory=dict)
    invariant_spread: float = float("nan")

    def summary(self) -> dict:
        """The scalars as a dict."""
        return dict(self.__dict__)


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

    Args:
        thread: dimensionless parameters and the physics terms to assemble.
        disc: mesh and element.
        petsc_options: extra PETSc options (e.g. from the command line).
    """

    def __init__(self, thread: Thread, disc: Discretisation | None = None, petsc_options=None):
        check_terms(thread.terms, required=REQUIRED_TERMS, allowed=KNOWN_TERMS)
        if thread.contact not in ("glued", "moment_free"):
            raise ValueError(f"contact must be 'glued' or 'moment_free', got {thread.contact!r}")
        self.thread = thread
        self.disc = disc or Discretisation()
        d = self.disc
        self.bvp = FirstOrderBVP(graded_nodes(d.n_cells, d.beta, d.delta, d.beta0, d.delta0), d.degree, STATE)
        self._build(petsc_options)

    # -- the weak form ------------------------------------------------------------------------
    def _build(self, petsc_options):
        import ufl

        b, th = self.bvp, self.thread
        c = SimpleNamespace(H=b.constant(th.H), U0=b.constant(th.U0), a0=b.constant(th.a0),
                            gamma=b.constant(th.gamma))
        self.c = c
        Q = math.pi * c.a0**2 * c.U0
        Nsc, Msc = Q, Q * c.a0
        vec = ufl.as_vector
        x = vec([b["x0"], b["x1"], b["x2"]])
        d = vec([b["d0"], b["d1"], b["d2"]])
        U = c.U0 * b["U"]
        N = Nsc * vec([b["N0"], b["N1"], b["N2"]])
        M = Msc * vec([b["M0"], b["M1"], b["M2"]])
        w = vec([b["w0"], b["w1"], b["w2"]])
        Om, L = b["Om"], b["L"]
        ez = ufl.as_vector([0.0, 0.0, 1.0])
        A = Q / U
        R = SimpleNamespace(x=x, d=d, U=U, N=N, M=M, w=w, Om=Om, ez=ez, A=A,
                            a=ufl.sqrt(A / math.pi), I=A**2 / (4 * math.pi), J=A**2 / (2 * math.pi),
                            gamma=c.gamma, pi=math.pi)
        c.inertia = R.inertia_factor = b.constant(1.0)
        rhs = rod_equations(R, th.terms, ufl.cross((w - Om * ez) / U, d), L, (c.U0, Nsc, Msc))
        rhs["Om"] = 0.0 * Om
        rhs["L"] = 0.0 * L
        dirichlet = nozzle_conditions(c.H)
        u = U * d + Om * ufl.cross(ez, x)
        contact = {"N0": u[0] / c.U0, "N1": u[1] / c.U0, "N2": u[2] / c.U0, "Om": x[1], "L": x[2]}
        rot = w if th.contact == "glued" else vec([b["M0"], b["M1"], b["M2"]])
        for i in range(3):
            contact[f"M{i}"] = rot[i]
        b.residual(rhs, dirichlet, contact)
        self.R, self.u_lab, self.Q_expr = R, u, Q
        self.solver = b.compile(options=None, global_options=petsc_options)

    # -- parameters ---------------------------------------------------------------------------
    def set_thread(self, thread: Thread) -> None:
        """Change H, a0, U0, gamma without recompiling (terms and contact must not change)."""
        if thread.terms != self.thread.terms or thread.contact != self.thread.contact:
            raise ValueError("terms and contact model are compiled in; build a new SteadyCoiling")
        self.thread = thread
        for k in ("H", "U0", "a0", "gamma"):
            getattr(self.c, k).value = getattr(thread, k)

    # -- continuation adapter (solver.continuation.Continuable), parameter H -----------------
    def get_param(self) -> float:
        """The continued parameter: the fall height H."""
        return float(self.c.H.value)

    def set_param(self, H: float) -> None:
        """Set the fall height (the nozzle's Dirichlet value)."""
        self.thread = self.thread.with_(H=float(H))
        self.c.H.value = float(H)

    def vector(self):
        """The live PETSc solution vector."""
        from solver.fem_compat import petsc_vec
        return petsc_vec(self.bvp.u)

    def accept(self, info) -> SteadyResult:
        """Result of a converged state; raises SolveError if it is not physical."""
        res = self._result(info)
        bad = self._check_physical(res)
        if bad:
            raise SolveError(f"non-physical state ({bad})", "NONPHYSICAL", info.residual, info.iterations)
        return res

    # -- initial guess ------------------------------------------------------------------------
    def crude_guess(self, R_guess: float | None = None) -> None:
        """A stem-plus-heel guess: the exact vertical stretching thread above a quarter-turn heel.

        The heel's horizontal projection is the half circle from the axis to (R, 0) (tangent
        -e_y at the contact, as no slip needs for Omega > 0), its height ``R``; the speed
        follows the exact tension-free thread of :mod:`solver.rod.exact` along the depth.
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
        info = self.solver.solve(raise_on_failure=raise_on_failure)
        res = self._result(info)
        if info.converged:
            bad = self._check_physical(res)
            if bad:
                if raise_on_failure:
                    raise SolveError(f"Newton converged to a non-physical state ({bad})",
                                     info.reason, info.residual, info.iterations)
                res.converged = False
        return res

    def _check_physical(self, r: SteadyResult) -> str:
        U = self.bvp.component("U")
        if not np.all(U > 0):
            return "non-positive speed"
        if not (r.L > 0 and r.R_c > 0 and r.Omega_c > 0):
            return f"L={r.L:.3g}, R_c={r.R_c:.3g}, Omega_c={r.Omega_c:.3g}"
        if r.L < 0.9 * self.thread.H:
            return f"L={r.L:.4g} shorter than the fall height"
        return ""

    def _result(self, info) -> SteadyResult:
        vals = self.bvp.values()
        last = vals[-1]
        i = self.bvp.index
        th = self.thread
        Om, L = last[i["Om"]], last[i["L"]]
        R_c = math.hypot(last[i["x0"]], last[i["x1"]])
        U_L = last[i["U"]] * th.U0
        kappa = self.bvp.at_contact(self._diagnostics()["kappa"]) if info.converged else float("nan")
        pb = self.power_balance() if info.converged else {}
        return SteadyResult(Omega_c=Om, R_c=R_c, U_c=R_c * Om, L=L,
                            a_contact=math.sqrt(th.Q / (math.pi * U_L)), kappa_contact=kappa,
                            U_contact=U_L, converged=info.converged, reason=info.reason,
                            newton_iterations=info.iterations, residual=info.residual,
                            wall_time_s=info.wall_time_s, ndofs=self.bvp.ndofs, power_balance=pb,
                            invariant_spread=self.invariant_spread() if info.converged else float("nan"))

    # -- diagnostics ----------------------------------------------------------------------------
    def _diagnostics(self) -> dict:
        """UFL expressions of the diagnostics, built once so their compiled forms are reused."""
        if getattr(self, "_diag", None) is not None:
            return self._diag
        import ufl
        R, b = self.R, self.bvp
        L = b["L"]
        dU = R.U.dx(0) / L
        dw = R.w.dx(0) / L
        wd = ufl.dot(dw, R.d)
        wperp = dw - wd * R.d
        diss = 3 * R.A * dU**2 + 3 * R.I * ufl.dot(wperp, wperp) + R.J * wd**2
        if self.thread.has("surface_tension"):
            diss = diss + math.pi * R.gamma * R.a * dU
        f = -R.A * R.ez
        if self.thread.has("inertia"):
            f = f - collect(R, ("inertia",), "force")
        self._diag = {"dissipation": diss * L, "body": ufl.dot(f, self.u_lab) * L,
                      "flux": ufl.dot(R.N, self.u_lab) + ufl.dot(R.M, R.w),
                      "invariant": ufl.dot(R.M + ufl.cross(R.x, R.N), R.ez),
                      "kappa": _norm(R.dd)}
        return self._diag

    def power_balance(self) -> dict:
        r"""Power identity: :math:`\int (f - A\,\mathrm{acc})\cdot u\,ds + [N\cdot u + M\cdot\omega]_0^L = D`.

        The strain rates are the finite-element derivatives of :math:`U` and :math:`\omega`
        (not the constitutive law), so the identity holds only to discretisation error.
        """
        dg, b = self._diagnostics(), self.bvp
        D = b.integrate(dg["dissipation"])
        P_body = b.integrate(dg["body"])
        _, ends = b.evaluate({"flux": dg["flux"]}, 2)
        P_ends = float(ends["flux"][-1] - ends["flux"][0])
        inp = P_body + P_ends
        return {"input": inp, "dissipation": D, "body_force": P_body, "boundary": P_ends,
                "relative_error": abs(inp - D) / abs(D)}

    def invariant_spread(self) -> float:
        """Relative spread of (M + x x N).e_z along the thread (0 for the exact solution)."""
        _, v = self.bvp.evaluate({"e": self._diagnostics()["invariant"]})
        scale = float(np.max(np.abs(v["e"]))) + 1e-300
        return float(np.ptp(v["e"]) / scale)

    def profiles(self, points_per_cell: int | None = None) -> dict:
        """Profiles along the thread: s, x, y, z, a, U, tension, moment, curvature, ..."""
        import ufl
        R, b = self.R, self.bvp
        sig, v = b.evaluate({"x": R.x, "U": R.U, "N": R.N, "M": R.M, "w": R.w, "d": R.d,
                             "kappa": _norm(R.dd), "tension": ufl.dot(R.N, R.d),
                             "twist_moment": ufl.dot(R.M, R.d), "L": b["L"]}, points_per_cell)
        L = v["L"][0]
        a = np.sqrt(self.thread.Q / (math.pi * v["U"]))
        return {"s": sig * L, "x": v["x"][:, 0], "y": v["x"][:, 1], "z": v["x"][:, 2], "a": a,
                "U": v["U"], "tension": v["tension"], "N_x": v["N"][:, 0], "N_y": v["N"][:, 1],
                "N_z": v["N"][:, 2], "M_x": v["M"][:, 0], "M_y": v["M"][:, 1], "M_z": v["M"][:, 2],
                "twist_moment": v["twist_moment"], "curvature": v["kappa"],
                "omega_x": v["w"][:, 0], "omega_y": v["w"][:, 1], "omega_z": v["w"][:, 2]}


def _norm(v):
    import ufl
    return ufl.sqrt(ufl.dot(v, v))


#: A thread for which the crude guess is known to converge: the homotopy's starting point.
ANCHOR = dict(H=0.8, a0=0.03, U0=0.003)


def solve_robust(prob: SteadyCoiling) -> tuple[SteadyResult, str]:
    """Solve ``prob`` (at its current thread) without a good initial guess.

    Strategy: the crude guess with three coil-radius guesses; if all fail, a homotopy from
    :data:`ANCHOR` (same terms and contact) to the target, moving log H, log a0, log U0
    and gamma together along a straight line, each failed step halved (down to 1/256 of
    the distance) before giving up.

    Returns:
        (result, how) with ``how`` = ``"crude guess"`` or ``"homotopy"``.

    Raises:
        SolveError: no route converged; the message names the parameter value reached.
    """
    from solver.continuation import natural_step

    target = prob.thread
    last = None
    for factor in (1.2, 0.7, 2.0):
        prob.crude_guess(R_guess=factor * target.Q**0.25)
        try:
            return prob.solve(), "crude guess"
        except SolveError as e:
            last = e
    if target.has("inertia"):
        # Inertia: solve without it at the target height, then switch it on gradually
        # (the factor multiplying the inertia term goes 0 -> 1). This avoids continuing in
        # H through the folds of the inertial curve; with several coexisting states it
        # lands on the one connected to the inertia-free coil.
        try:
            return _inertia_homotopy(prob), "inertia homotopy"
        except SolveError as e:
            last = e
            prob.c.inertia.value = 1.0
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

    class _Homotopy:
        solver = prob.solver

        def __init__(self):
            self.t = 0.0

        def get_param(self):
            return self.t

        def set_param(self, t):
            self.t = t
            H, a0, U0 = np.exp(la + t * (lt - la))
            prob.set_thread(target.with_(H=float(H), a0=float(a0), U0=float(U0), gamma=t * target.gamma))

        def vector(self):
            return prob.vector()

        def accept(self, info):
            return prob.accept(info)

    h = _Homotopy()
    try:
        res, _ = natural_step(h, 1.0)
    except SolveError as e:
        th = prob.thread
        prob.set_thread(target)
        raise SolveError(f"no steady coiling found for H={target.H:g}, a0={target.a0:g}, U0={target.U0:g}: "
                         f"homotopy from the anchor stalled at H={th.H:.4g}, a0={th.a0:.4g}, U0={th.U0:.4g}",
                         e.reason, e.residual, e.iterations) from None
    prob.set_thread(target)
    return res, "homotopy"


def _inertia_homotopy(prob: SteadyCoiling) -> SteadyResult:
    """Continue the inertia factor from 0 to 1 at fixed parameters (step halving)."""
    from solver.continuation import natural_step

    prob.c.inertia.value = 0.0
    for factor in (1.2, 0.7, 2.0):
        prob.crude_guess(R_guess=factor * prob.thread.Q**0.25)
        try:
            prob.solve()
            break
        except SolveError:
            continue
    else:
        raise SolveError("no inertia-free coil to start the inertia homotopy from", "DIVERGED_HOMOTOPY")

    class _Factor:
        solver = prob.solver

        def get_param(self):
            return float(prob.c.inertia.value)

        def set_param(self, t):
            prob.c.inertia.value = t

        def vector(self):
            return prob.vector()

        def accept(self, info):
            return prob.accept(info)

    res, _ = natural_step(_Factor(), 1.0, min_fraction=1.0 / 1024)
    return res


def solve_steady(thread: Thread, disc: Discretisation | None = None, petsc_options=None
                 ) -> tuple[SteadyCoiling, SteadyResult]:
    """Build and solve one steady-coiling problem without an initial guess."""
    t0 = time.perf_counter()
    prob = SteadyCoiling(thread, disc, petsc_options)
    res, how = solve_robust(prob)
    log.debug("steady solve (%s) %.3f s", how, time.perf_counter() - t0)
    return prob, res
