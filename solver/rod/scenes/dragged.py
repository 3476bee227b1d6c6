r"""A viscous thread dragged by a moving belt: the steady lab-frame problem (FE model).

Strong form (units :math:`\nu = g = \rho = 1`; arc length :math:`s\in[0,L]` from the nozzle;
steady in the **lab** frame; physics notes, sections 2 and 5). The lab velocity and the
angular velocity of the sections are :math:`u = U d` and
:math:`\omega = U\,(d\times d') + w\,d`, so

.. math::
    x' = d,\quad d' = \tfrac{\omega}{U}\times d,\quad
    3AU' = N\cdot d\,[-\pi\gamma a],\quad N' = Ae_z\,[+A\,\mathrm{acc}],\quad
    M' = -d\times N,\quad \omega' = \tfrac{M_\perp}{3I} + \tfrac{(M\cdot d)d}{J},

with :math:`A = Q/U`, :math:`I = A^2/(4\pi)`, :math:`J = 2I` and, only with the
``inertia`` term, :math:`\mathrm{acc} = UU'd + U^2d'` (the rotating-frame terms of
:mod:`solver.rod.scenes.steady` with :math:`\Omega = 0`).

Unknowns: the 16 states :math:`(x, d, U, N, M, \omega)` and the free length :math:`L`, on
:math:`\sigma = s/L\in[0,1]`. Conditions (17):

* nozzle :math:`\sigma = 0` (10, strong): :math:`x = (0,0,H)`, :math:`d = -e_z`,
  :math:`U = U_0`, :math:`\omega = 0`;
* belt :math:`\sigma = 1` (7, weak rows): :math:`z = 0` (carried by the :math:`L` row);
  no slip :math:`U d - V e_x = 0` (3, carried by the :math:`N` rows) which gives
  :math:`d = e_x` and :math:`U(L) = V`, so neither is imposed again; glued
  :math:`\omega = 0` (3, carried by the :math:`M` rows). With :math:`\omega(L)=0` the
  thread meets the belt with zero curvature (:math:`\omega_\perp = U\kappa_\perp`).

There is no eigenvalue and no phase condition: the contact position :math:`x_c = x(L)` is
an output. The branch in :math:`V` (:func:`branch`) is followed by the package's
pseudo-arclength engine (:mod:`solver.numerics.continuation`) in :math:`\ln V`; the speeds
where a quantity changes sign along it are :func:`branch_crossings`.

The scene composes the rod core (:class:`solver.rod.problem.RodProblem`, lab frame, the
belt contact of :mod:`solver.rod.conditions`); the discretisation is Gauss collocation of
nodal order 2k; the diagnostics (power balance, the invariant
:math:`(M + x\times N)\cdot e_z`, constant along the thread because gravity is vertical,
and the profiles) are the core's.

Bending-free limit (:class:`StretchingCatenary`): a string, planar, :math:`N = T d`,
:math:`d = (\cos\theta, 0, \sin\theta)`:

.. math:: x' = \cos\theta,\ z' = \sin\theta,\ U' = \tfrac{TU}{3Q},\ T' = A\sin\theta,\
          T\theta' = A\cos\theta,

with :math:`x(0) = 0`, :math:`z(0) = H`, :math:`U(0) = U_0`, :math:`z(L) = 0`,
:math:`U(L) = V`, and one angle condition: ``clamped`` :math:`\theta(0) = -\pi/2` (then
:math:`T\cos\theta` = 0 everywhere and the thread is vertical: the exact solutions of
physics notes section 4), or ``catenary`` :math:`\theta(L) = 0`: the outer solution of the
rod with bending when the nozzle is thin and the belt pulls (:math:`T(L) > 0`). Counting the
bending boundary-layer modes (the layer equation is third order,
:math:`3IU\theta''' \simeq T(\theta - \theta_{out})`) shows why: with tension, the heel
absorbs one of its two conditions (:math:`d = e_x`, :math:`\kappa = 0`) and passes
:math:`\theta_{out}(L) = 0` to the outer string; the nozzle layer absorbs both of its own.
This is the stretching catenary of Chiu-Webster & Lister (JFM 569, 2006).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from solver.errors import SolveError
from solver.reference import exact
from solver.rod import conditions
from solver.rod.fem import FirstOrderBVP
from solver.rod.fields import STATE as RODSTATE
from solver.rod.model import KNOWN_TERMS, Thread, check_terms
from solver.rod.problem import Discretisation, RodProblem, SolveRecord
from solver.rod.terms import state_equations

log = logging.getLogger(__name__)

STATE = [*RODSTATE, "L"]
REQUIRED_TERMS = ("gravity", "stretching", "bending", "twist")
ALLOWED_TERMS = tuple(KNOWN_TERMS)


def dragged_disc() -> Discretisation:
    """Default mesh for the dragged thread (that of steady coiling: refined at both ends)."""
    return Discretisation()


@dataclass
class DraggedResult(SolveRecord):
    """A steady dragged-thread solution with its contact and heel scalars.

    Attributes:
        V: belt speed.
        contact_x: downstream position of the contact, x(L) (the nozzle is at x = 0).
        L: length of the hanging thread.
        U_contact: fluid speed at the contact (equals V when converged).
        a_contact: thread radius at the contact.
        tension_contact: axial force N.d at the contact (> 0: the belt pulls).
        N_x: horizontal force, constant along the thread (the belt's drag on it).
        heel_angle: largest backward lean of the tangent from the downward vertical, in
            radians (0 when the thread never leans back, as on a forward catenary).
        heel_length: horizontal distance from the rearmost point of the thread to the
            contact, x_c - min x (equal to x_c for a forward catenary).
        heel_height: height of the point of largest curvature below H/2 (the heel's bend).
        kappa_max: that curvature, and ``theta_mid`` the inclination atan2(d_z,
            d_x) of the tangent at mid-height z = H/2 (the stem's tilt).
        y_max: largest |y| (0 for the in-plane solution).
        min_z: lowest point of the thread (negative if it dips through the belt).
    """

    V: float
    contact_x: float
    L: float
    U_contact: float
    a_contact: float
    tension_contact: float
    N_x: float
    heel_angle: float
    heel_length: float
    heel_height: float
    kappa_max: float
    theta_mid: float
    y_max: float
    min_z: float


class DraggedThread:
    r"""The steady thread on a belt moving at ``V e_x``, compiled once.

    It is a continuation problem in :math:`\ln V` (:class:`solver.numerics.continuation.Continuable`).

    Args:
        thread: dimensionless thread (its ``contact`` must be ``"glued"``).
        V: belt speed (> 0).
        disc: mesh and element (default :func:`dragged_disc`).
        petsc_options: extra PETSc options.
    """

    def __init__(self, thread: Thread, V: float, disc: Discretisation | None = None, petsc_options=None):
        check_terms(thread.terms, required=REQUIRED_TERMS, allowed=ALLOWED_TERMS)
        if thread.contact != "glued":
            raise ValueError("the dragged thread models a glued belt contact (no slip, no "
                             f"rotation); contact={thread.contact!r} is not supported")
        check_belt_speed(V)
        self.disc = disc or dragged_disc()
        rod = self.rod = RodProblem(thread, self.disc, STATE, "lab", extra_constants={"V": float(V)})
        R, c = rod.R, rod.c
        rhs = state_equations(R, thread.terms)
        rhs["L"] = 0.0 * R.L
        rod.check = self._check_physical
        rod.assemble(rhs, conditions.nozzle(c), conditions.belt(R, c, c.V), petsc_options)
        self.bvp, self.solver, self.c = rod.bvp, rod.solver, c
        # the core's diagnostics, used as the scene's own (composition, no delegating copies)
        self.power_balance, self.invariant_spread, self.profiles = rod.power_balance, rod.invariant_spread, rod.profiles

    @property
    def thread(self) -> Thread:
        """The thread."""
        return self.rod.thread

    # -- parameters ---------------------------------------------------------------------------
    @property
    def V(self) -> float:
        """Belt speed of the current state."""
        return float(self.c.V.value)

    def set_V(self, V: float) -> None:
        """Change the belt speed (no recompilation)."""
        check_belt_speed(V)
        self.c.V.value = float(V)

    def set_thread(self, thread: Thread) -> None:
        """Change H, a0, U0, gamma without recompiling."""
        self.rod.set_thread(thread)

    def get_param(self) -> float:
        """The continued parameter: ln V."""
        return math.log(self.V)

    def set_param(self, lnV: float) -> None:
        """Set ln V."""
        self.set_V(math.exp(lnV))

    def vector(self):
        """The live PETSc solution vector."""
        return self.rod.vector

    def accept(self, info) -> DraggedResult:
        """The result of a converged state; raises SolveError if it is not physical."""
        self.rod.require_physical(info)
        return self._result(info)

    # -- initial guess ------------------------------------------------------------------------
    def crude_guess(self, heel: float | None = None) -> None:
        """A vertical stem and a quarter-circle heel of radius ``heel`` ending along e_x.

        The speed is the exact tension-free vertical profile (physics notes s.4) along the
        depth, blended at the end to the belt speed; N is its tension along the tangent,
        omega = U d x d' and M = 0.
        """
        th = self.thread
        V = self.V
        h = heel if heel is not None else 0.08 * th.H
        ms, mh = 200, 200
        stem = np.zeros((ms, 3))
        stem[:, 2] = np.linspace(th.H, h, ms)
        phi = np.linspace(0.0, 0.5 * np.pi, mh)[1:]
        arc = np.stack([h * (1 - np.cos(phi)), np.zeros_like(phi), h * (1 - np.sin(phi))], axis=1)
        pts = np.vstack([stem, arc])
        dv = np.vstack([np.tile([0.0, 0.0, -1.0], (ms, 1)),
                        np.stack([np.sin(phi), np.zeros_like(phi), -np.cos(phi)], axis=1)])
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        L = s[-1]
        sig = s / L
        depth = np.clip(th.H - pts[:, 2], 0.0, th.H)
        U, T_per_Q, U_L = exact.stretching_thread(depth, th.U0, th.H)
        U = np.maximum(U, th.U0) * (V / U_L) ** (sig**4)
        curv = np.concatenate([np.zeros(ms), np.full(mh - 1, 1.0 / h)])
        # d x d' for the planar heel turning toward +x is along -e_y.
        wv = np.zeros((len(s), 3))
        wv[:, 1] = -U * curv
        wv[-1, 1] = 0.0
        Nvec = (T_per_Q)[:, None] * dv
        cols = [pts, dv, U / th.U0, Nvec, np.zeros((len(s), 3)), wv, np.full(len(s), L)]
        self.bvp.set_values(sig, np.column_stack(cols))

    # -- solve ----------------------------------------------------------------------------------
    def solve(self, raise_on_failure: bool = True) -> DraggedResult:
        """Newton from the current state.

        Raises:
            SolveError: SNES did not converge, or converged to a non-physical state.
        """
        return self._result(self.rod.newton(raise_on_failure))

    def solve_from_scratch(self, V: float, max_steps: int = 200) -> DraggedResult:
        """Solve at V from the crude guess.

        Crude guess at the free-fall speed of a vertical thread of length H, Newton, then
        natural continuation in V to ``V`` (see :func:`solve_dragged`).
        """
        check_belt_speed(V)
        self.set_V(exact.free_fall_speed(self.thread.H, self.thread.U0))
        _first_solve(self)
        return self.continue_to(V, max_steps)

    def continue_to(self, V: float, max_steps: int = 200) -> DraggedResult:
        """Natural continuation in ln V from the current (converged) state to ``V``.

        Steps of at most 0.25 in ln V, halved on failure (down to 1/4096 of the distance).
        """
        from solver.numerics.continuation import natural_step

        check_belt_speed(V)
        if V == self.V:
            return self.solve()
        V0 = self.V
        try:
            res, _ = natural_step(self, math.log(V), min_fraction=1.0 / 4096, max_step=0.25)
        except SolveError as e:
            raise SolveError(f"no steady dragged solution found: continuation in V stalled at V={self.V:.5g} "
                             f"on the way from {V0:.5g} to {V:.5g} ({e})", e.reason, e.residual,
                             e.iterations) from None
        return res

    def _check_physical(self) -> str:
        vals = self.bvp.values()
        i = self.bvp.index
        if not np.all(vals[:, i["U"]] > 0):
            return "non-positive speed"
        L = vals[-1, i["L"]]
        if not L > 0.9 * self.thread.H:
            return f"L={L:.4g} shorter than the fall height"
        return ""

    def _result(self, info) -> DraggedResult:
        th = self.thread
        i = self.bvp.index
        last = self.bvp.values()[-1]
        L = float(last[i["L"]])
        U_L = float(last[i["U"]]) * th.U0
        nan = float("nan")
        g = self.geometry() if info.converged else {}
        return DraggedResult(
            V=self.V, contact_x=float(last[i["x0"]]), L=L, U_contact=U_L,
            a_contact=math.sqrt(th.Q / (math.pi * abs(U_L))) if U_L != 0 else nan,
            tension_contact=g.get("tension_contact", nan), N_x=g.get("N_x", nan),
            heel_angle=g.get("heel_angle", nan), heel_length=g.get("heel_length", nan),
            heel_height=g.get("heel_height", nan), kappa_max=g.get("kappa_max", nan),
            theta_mid=g.get("theta_mid", nan), y_max=g.get("y_max", nan),
            min_z=g.get("min_z", nan), **self.rod.record(info))

    # -- diagnostics ----------------------------------------------------------------------------
    def geometry(self, points_per_cell: int = 8) -> dict:
        """Heel measures from the shape (see :class:`DraggedResult`)."""
        p = self.profiles(points_per_cell)
        d = np.stack([np.gradient(p["x"], p["s"]), np.gradient(p["y"], p["s"]),
                      np.gradient(p["z"], p["s"])], axis=1)
        lean = np.arctan2(-d[:, 0], -d[:, 2])
        # the heel's bend: the largest curvature in the lower half (the nozzle has its own layer)
        low = np.where(p["z"] <= 0.5 * self.thread.H, p["curvature"], -np.inf)
        k = int(np.argmax(low))
        theta = np.arctan2(d[:, 2], d[:, 0])
        zs = p["z"]
        j = int(np.argmin(np.abs(zs - 0.5 * self.thread.H)))
        return {"tension_contact": float(p["tension"][-1]), "N_x": float(np.mean(p["N_x"])),
                "heel_angle": float(max(0.0, lean.max())),
                "heel_length": float(p["x"][-1] - p["x"].min()),
                "heel_height": float(zs[k]), "kappa_max": float(p["curvature"][k]),
                "theta_mid": float(theta[j]), "y_max": float(np.max(np.abs(p["y"]))),
                "min_z": float(zs.min())}


    def state(self) -> np.ndarray:
        """Nodal values (a copy), for restarts."""
        return self.bvp.values()


def check_belt_speed(V: float) -> None:
    """Raise ``ValueError`` unless 0 < V < inf."""
    if not (isinstance(V, (int, float)) and math.isfinite(V) and V > 0):
        raise ValueError(f"the belt speed V must be positive and finite, got {V!r}")


# -- solving from scratch, and continuation in V ---------------------------------------------------

def solve_dragged(thread: Thread, V: float, disc: Discretisation | None = None,
                  petsc_options=None, start: DraggedThread | None = None,
                  max_steps: int = 200) -> tuple[DraggedThread, DraggedResult]:
    """Solve the dragged thread at belt speed ``V``.

    Without ``start``, Newton starts from :meth:`DraggedThread.crude_guess` at the
    free-fall speed of a vertical thread of length H, then a natural-parameter continuation
    in V (steps halved on failure) reaches the requested speed. With ``start`` (a converged
    problem, any mesh), the continuation starts from its state.

    Raises:
        SolveError: no steady solution found (with the speed where the continuation stopped).
    """
    check_belt_speed(V)
    prob = DraggedThread(thread, V, disc, petsc_options)
    if start is not None:
        prob.bvp.set_values(start.bvp.sigma, start.bvp.values()[:, :len(STATE)])
        prob.set_V(start.V)
        return prob, prob.continue_to(V, max_steps)
    return prob, prob.solve_from_scratch(V, max_steps)


def _first_solve(prob: DraggedThread) -> DraggedResult:
    """Newton from the crude guess, trying a few heel sizes."""
    H = prob.thread.H
    last = None
    for h in (0.08, 0.05, 0.12, 0.03, 0.2):
        prob.crude_guess(heel=h * H)
        try:
            return prob.solve()
        except SolveError as e:
            last = e
    raise SolveError(f"no steady dragged solution found from the crude guess at V={prob.V:.4g} "
                     f"(H={H:g}): {last}", last.reason, last.residual, last.iterations)


@dataclass
class BranchPoint:
    """One point of a continuation branch."""

    V: float
    result: DraggedResult
    state: np.ndarray


def branch(thread: Thread, V_start: float, V_stop: float, disc: Discretisation | None = None,
           petsc_options=None, ds0: float = 0.05, ds_max: float = 0.2, max_points: int = 400,
           progress=None) -> list[BranchPoint]:
    r"""Pseudo-arclength continuation of the steady dragged thread in :math:`\ln V`.

    The package's engine (:class:`solver.numerics.continuation.Arclength`: bordering, secant
    predictor, steps adapted to the corrector's iteration count) passes folds in V and stops
    when V leaves :math:`[V_{stop}, V_{start}]`; every point carries its state. The
    arclength is measured on :math:`\ln V` and the unknowns (weight 1/4 on the state, whose
    entries are O(1)-scaled).

    Returns:
        the branch points, in order from ``V_start``.
    """
    from solver.numerics.continuation import Arclength, ArclengthOptions

    prob, r0 = solve_dragged(thread, V_start, disc, petsc_options)
    pts = [BranchPoint(V_start, r0, prob.state())]
    lo, hi = min(V_start, V_stop), max(V_start, V_stop)
    arc = Arclength(prob, ArclengthOptions(ds=ds0, ds_min=1e-5, ds_max=ds_max, state_weight=0.25))
    arc.initial_tangent(-1.0 if V_stop < V_start else 1.0)

    def record(lnV, r):
        pts.append(BranchPoint(r.V, r, prob.state()))
        if progress is not None:
            progress(r)

    try:
        arc.run(max_points - 1, stop=lambda lnV: not (lo * (1 - 1e-9) <= math.exp(lnV) <= hi * (1 + 1e-9)),
                callback=record)
    except SolveError as e:
        log.warning("pseudo-arclength continuation stopped at V=%.5g (%s)", pts[-1].V, e)
    finally:
        arc.destroy()
    return pts


def locate_crossing(prob: DraggedThread, f, V_a: float, V_b: float, xtol: float = 1e-10) -> float:
    """The belt speed between ``V_a`` and ``V_b`` where ``f(result)`` changes sign (Brent).

    Each evaluation is a solve at fixed V, continued from the previous one; ``prob`` must
    hold a converged state near the bracket.
    """
    from scipy.optimize import brentq

    def g(V):
        return f(prob.continue_to(V))

    return float(brentq(g, V_a, V_b, xtol=xtol * max(V_a, V_b), rtol=1e-12))


def branch_crossings(prob: DraggedThread, pts: list[BranchPoint], f) -> list[float]:
    """The belt speeds where ``f(result)`` changes sign along a branch, located by Brent.

    Each sign change between two branch points is refined by solves at fixed V started from
    the nearer point (:func:`locate_crossing`), so the speeds do not depend on where the
    continuation put its points. ``prob`` is a :class:`DraggedThread` on the branch's mesh.
    """
    vals = np.array([f(b.result) for b in pts])
    out = []
    nv = len(prob.bvp.names)
    for k in np.nonzero(np.sign(vals[:-1]) * np.sign(vals[1:]) < 0)[0]:
        prob.bvp.set_nodal(pts[k].state[:, :nv])
        prob.set_V(pts[k].V)
        prob.solve()
        out.append(locate_crossing(prob, f, pts[k].V, pts[k + 1].V))
    return out


# -- the bending-free limit -------------------------------------------------------------------------

CATENARY_STATE = ["x", "z", "th", "U", "T", "L"]


class StretchingCatenary:
    """The bending-free dragged thread (a viscous string) in the x-z plane.

    Args:
        thread: the thread (only H, U0, a0 and gamma = 0 matter; the string depends on Q
            only through the scales).
        V: belt speed.
        angle: ``"clamped"`` (theta(0) = -pi/2: vertical) or ``"catenary"`` (theta(L) = 0).
        n_cells, degree: the mesh (uniform).
    """

    def __init__(self, thread: Thread, V: float, angle: str = "catenary", n_cells: int = 80,
                 degree: int = 3, petsc_options=None):
        import ufl

        check_belt_speed(V)
        if angle not in ("clamped", "catenary"):
            raise ValueError(f"angle must be 'clamped' or 'catenary', got {angle!r}")
        self.thread, self.angle = thread, angle
        b = self.bvp = FirstOrderBVP(np.linspace(0.0, 1.0, n_cells + 1), degree, CATENARY_STATE)
        c = self.c = SimpleNamespace(H=b.constant(thread.H), U0=b.constant(thread.U0),
                                     V=b.constant(V))
        th, L = b["th"], b["L"]
        U = c.U0 * b["U"]
        T = b["T"]                       # T / Q
        rhs = {"x": L * ufl.cos(th), "z": L * ufl.sin(th), "U": L * T * b["U"] / 3.0,
               "T": L * ufl.sin(th) / U, "th": L * ufl.cos(th) / (U * T), "L": 0.0 * L}
        dirichlet = {"x": 0.0, "z": c.H, "U": 1.0}
        contact = {"T": b["U"] - c.V / c.U0, "L": b["z"]}
        if angle == "clamped":
            dirichlet["th"] = -0.5 * math.pi
        else:
            contact["th"] = th
        b.residual(rhs, dirichlet, contact)
        self.solver = b.compile(options=None, global_options=petsc_options)

    def vertical_guess(self) -> None:
        """The exact tension-free vertical thread of length H as the starting state."""
        th = self.thread
        s = np.linspace(0.0, th.H, 400)
        U, T_per_Q, _ = exact.stretching_thread(s, th.U0, th.H)
        tab = np.column_stack([np.zeros_like(s), th.H - s, np.full_like(s, -0.5 * math.pi),
                               U / th.U0, np.maximum(T_per_Q, 1e-3 * T_per_Q.max()),
                               np.full_like(s, th.H)])
        self.bvp.set_values(s / th.H, tab)

    def guess_from_rod(self, rod: DraggedThread) -> None:
        """Start from a rod solution (its shape, speed and axial force)."""
        p = rod.profiles()
        s = p["s"]
        th = np.unwrap(np.arctan2(np.gradient(p["z"], s), np.gradient(p["x"], s)))
        tab = np.column_stack([p["x"], p["z"], th, p["U"] / self.thread.U0,
                               p["tension"] / self.thread.Q, np.full_like(s, s[-1])])
        self.bvp.set_values(s / s[-1], tab)

    def solve(self) -> dict:
        """Newton; returns the contact scalars (raises :class:`SolveError` on failure)."""
        info = self.solver.solve()
        i = self.bvp.index
        last = self.bvp.values()[-1]
        return {"contact_x": float(last[i["x"]]), "L": float(last[i["L"]]),
                "U_contact": float(last[i["U"]] * self.thread.U0),
                "tension_contact": float(last[i["T"]] * self.thread.Q),
                "theta_nozzle": float(self.bvp.values()[0, i["th"]]),
                "newton_iterations": info.iterations, "converged": info.converged}

    def profile(self) -> dict:
        """Nodal profiles s, x, z, theta, U, T (T is the tension N.d)."""
        v = self.bvp.values()
        i = self.bvp.index
        L = v[0, i["L"]]
        return {"s": self.bvp.sigma * L, "x": v[:, i["x"]], "z": v[:, i["z"]],
                "theta": v[:, i["th"]], "U": v[:, i["U"]] * self.thread.U0,
                "T": v[:, i["T"]] * self.thread.Q}

