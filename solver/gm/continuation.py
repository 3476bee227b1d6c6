r"""Pseudo-arclength continuation of periodic orbits of the GM, with bifurcation detection.

Multiple shooting on the RK4 mesh of :mod:`solver.gm.orbits`: the mesh in the scaled time
:math:`\tau = s/T` is cut into ``m`` segments at :math:`\tau_j = j/m`, segment ``j`` starts
from its own state :math:`X_j` and the unknowns are :math:`(X_0, \dots, X_{m-1}, T, v)`:

.. math::

    \Phi_j(X_j) - X_{j+1} = 0 \ (j < m - 1), \qquad
    \Phi_{m-1}(X_{m-1}) - P X_0 - 2\pi k\,e_\theta = 0, \qquad
    f(u_{prev})\cdot(X_0 - u_{prev}) = 0,

closed by the pseudo-arclength condition :math:`t\cdot(Z - Z_{pred}) = 0` on the visible
variables :math:`Z = (X_0, T/T_s, v)`. The segments integrate the very same RK4 steps as
single shooting would (the cuts only add a node where a step straddles one), so the
discrete orbits, their multipliers (the monodromy is the product of the segment
Jacobians) and the located thresholds are those of single shooting. What changes is the
conditioning. The growth of perturbations along an unstable orbit is concentrated in
short passages (near the axis r = 0); at the far ends of the continued branches, where a
multiplier reaches 1e4 to 6e4, the largest Jacobian of a segment of 0.5 R_c is 40 to 450
and the median 1.1. Newton then converges in three to five iterations at steps of a few
hundredths, where single shooting needed five to seven and steps of a thousandth. All
segments are integrated, and the bordered Jacobian solved (by condensation, see
:func:`solver.gm.kernels.ms_newton_step`), in one compiled call per Newton iteration.
Symmetric branches (meanders, alternating loops) are continued in the half-period
formulation, in which a symmetry-breaking bifurcation is a regular point.

Predictor and step control: the predictor is of second order, from the tangent and the
curvature vector of the branch (the difference of the last two tangents over the last
step). After each point the step is scaled by :math:`(e_*/e)^{1/3}` (the square root after
the first step, whose predictor is the tangent alone), :math:`e` the distance between
predicted and corrected point (:math:`e_*` = ``predictor_error``), within
a factor 0.5 to 1.6 per step and below ``ds_max``; a corrector that needs six or more
iterations also shortens it, and a failed correction halves it.

Test functions, from the nontrivial multipliers of the monodromy :math:`M` (or of the
half-period map :math:`H = R\,\partial\Phi_{T/2}/\partial u_0`, :math:`M = H^2`, for
symmetric orbits), written with :math:`p = \operatorname{tr} - 1`, :math:`q = \det`:

=====================  ===================================  =====================================
bifurcation            general orbit (M)                    symmetric orbit (H)
=====================  ===================================  =====================================
fold                   sign change of :math:`dv/ds`          sign change of :math:`dv/ds`
period doubling        :math:`(1+\mu_1)(1+\mu_2) = 1+p+q`    (not generic: Swift & Wiesenfeld 1984)
torus (Neimark-Sacker) :math:`q - 1`, complex pair          :math:`q_H - 1`, complex pair
symmetry breaking      :math:`(1-\mu_1)(1-\mu_2)` without   :math:`(1+\eta_1)(1+\eta_2) = 1+p_H+q_H`
                       a fold (the branch meets a
                       symmetric one: its end point)
=====================  ===================================  =====================================

A sign change between two consecutive points is located by the Illinois (modified
regula falsi) iteration on the arclength along the predictor, each evaluation being a
corrected point, until :math:`|\Delta v| < 10^{-11}`.

Branch switching: at a symmetry-breaking point the asymmetric branch leaves along the
eigenvector of :math:`H` for :math:`\eta = -1`; at a period doubling the doubled branch
(period 2T, winding 2w) leaves along the eigenvector of :math:`M` for :math:`\mu = -1`.
In both cases the new branch is a pitchfork of the (doubled) general formulation, so the
predictor is that eigenvector with :math:`dv = dT = 0`.
"""
from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import KW_ONLY, dataclass, field
from typing import NamedTuple

import numpy as np

from solver.errors import SolveError
from solver.gm import kernels
from solver.gm import orbits as _orbits
from solver.gm.interrupt import check as check_interrupt
from solver.gm.interrupt import interruptible
from solver.gm.model import GM, MIRROR
from solver.gm.orbits import (
    H_SHOOT,
    Orbit,
    SegmentMesh,
    graded_mesh,
    name_orbit,
    newton_converged,
    segment_mesh,
)

log = logging.getLogger(__name__)

#: largest residual of a branch switched to at a bifurcation point, on the new branch's
#: first mesh (the parent's steps twice, cut into the new segments). The located point
#: solves the parent's equations; the cuts split a few steps, which changes the discrete
#: orbit by the RK4 error of those steps: ~1e-12 for most orbits, up to 2e-6 for
#: resonant orbits passing within 1e-2 of the axis. A start off the branch by 1e-3 in
#: its state has a residual of that order.
START_TOL = 1e-4
_NOTRAJ = np.empty((0, 3))

TYPES = ("fold", "period_doubling", "torus", "symmetry_breaking")


@dataclass
class Point:
    """A corrected point of a branch.

    ``Z`` and ``t`` are the visible unknowns (x0, y0, theta0, T/T_s, v) and the unit
    tangent in them; ``X`` and ``tx`` the same with all segment start states (multiple
    shooting), ``tx`` scaled so that its visible part is ``t``.
    """

    orbit: Orbit
    Z: np.ndarray
    t: np.ndarray
    tests: dict
    pattern: str = ""
    amplitude: float = float("nan")
    rmin: float = 0.0  # closest approach to the axis at the mesh nodes
    X: np.ndarray | None = field(default=None, repr=False)
    tx: np.ndarray | None = field(default=None, repr=False)
    r_nodes: np.ndarray | None = field(default=None, repr=False)  # r at the mesh nodes

    @property
    def v(self) -> float:
        """The belt speed v = V/U_c of the point."""
        return self.orbit.v


@dataclass
class Bifurcation:
    """A located bifurcation point."""

    type: str
    v: float
    branch: str
    T: float
    multipliers: list
    point: Point | None = field(default=None, repr=False)
    detail: str = ""

    def as_dict(self) -> dict:
        """The bifurcation as a JSON-ready dict."""
        return dict(type=self.type, v=self.v, branch=self.branch, period=self.T,
                    multipliers=[[float(np.real(m)), float(np.imag(m))] for m in self.multipliers],
                    detail=self.detail)


@dataclass
class Branch:
    """A continued branch of periodic orbits."""

    name: str
    sym: bool
    m: int
    points: list = field(default_factory=list)
    bifurcations: list = field(default_factory=list)
    origin: str = ""
    ends: list = field(default_factory=list)
    found_by: set = field(default_factory=set)

    def stable_intervals(self, slack: float = 1e-6) -> list:
        """Intervals [v_lo, v_hi] over which the branch is stable.

        A segment between consecutive points (which include the located bifurcation
        points) is stable when both ends have all nontrivial multipliers within
        1 + slack in modulus (a located point has one on the unit circle).
        """
        out = []
        cur = None
        for a, b in zip(self.points[:-1], self.points[1:]):
            ok = all(np.max(np.abs(p.orbit.multipliers)) <= 1 + slack for p in (a, b))
            ok = ok and (a.orbit.stable or b.orbit.stable)
            if ok:
                lo, hi = sorted((a.v, b.v))
                cur = [lo, hi] if cur is None else [min(cur[0], lo), max(cur[1], hi)]
            elif cur is not None:
                out.append(cur)
                cur = None
        if cur is not None:
            out.append(cur)
        return out

    def rows(self) -> list:
        """One dict per point: v, period, amplitude, multipliers, stable, pattern."""
        out = []
        for i, p in enumerate(self.points):
            mu = p.orbit.multipliers
            out.append(dict(index=i, v=p.v, period=p.orbit.T, amplitude=p.amplitude,
                            mu1_re=mu[0].real, mu1_im=mu[0].imag, mu2_re=mu[1].real,
                            mu2_im=mu[1].imag, mu_max_abs=float(np.max(np.abs(mu))),
                            stable=p.orbit.stable, pattern=p.pattern, symmetric=p.orbit.sym,
                            x0=p.orbit.u0[0], y0=p.orbit.u0[1], theta0=p.orbit.u0[2]))
        return out


def visible(X: np.ndarray) -> np.ndarray:
    """The visible unknowns (x0, y0, theta0, T/T_s, v) of a multiple-shooting vector."""
    return np.concatenate([X[:3], X[-2:]])


class _Corrected(NamedTuple):
    """A converged corrector run.

    The point, its tangent (visible part of unit norm), its monodromy, the distances to
    the axis at the mesh nodes, the residual and the Newton iterations.
    """

    X: np.ndarray
    t: np.ndarray
    M: np.ndarray
    r: np.ndarray
    residual: float
    iterations: int


@dataclass
class _Step:
    """What stays fixed during one continuation step (one corrector run)."""

    sym: bool
    k: int          # winding (general) or theta shift (symmetric)
    Ts: float       # period scale of the branch
    mesh: SegmentMesh
    uref: np.ndarray
    fref: np.ndarray


@dataclass
class Continuation:
    """Pseudo-arclength continuation of one branch (see module docstring).

    Args:
        model: the GM (its curvature law is used; v is varied).
        h: target RK4 step of the shooting mesh.
        segment_length: arclength (units R_c) of one multiple-shooting segment; a branch
            keeps the number of segments its first orbit gets.
        ds: initial step; ds_max, ds_min: bounds (scaled arclength).
        predictor_error: target distance between predicted and corrected points, which
            sets the step from the curvature of the branch.
        max_points: points per direction.
        v_range: the branch stops when v leaves this interval.
        T_max: the branch stops when the period exceeds this (approach to a homoclinic orbit).
        mu_max: the branch stops when a multiplier exceeds this in modulus (the far ends
            of the unstable branches, which seem to approach long-period orbits).
        amp_min: the branch stops when the orbit shrinks below this amplitude (v -> 1).
        locate_tol: tolerance on v for located bifurcations.
        classify: name the pattern of every point (and measure its amplitude).
    """

    model: GM
    _: KW_ONLY
    h: float = H_SHOOT
    segment_length: float = 0.5
    ds: float = 0.02
    ds_max: float = 0.08
    ds_min: float = 1e-6
    predictor_error: float = 1e-3
    max_points: int = 400
    v_range: tuple = (0.0, 1.0)
    T_max: float = 250.0
    amp_min: float = 0.02
    locate_tol: float = 1e-11
    classify: bool = True
    mu_max: float = 1e4
    ds_stall: float = 1e-4
    n_corrections: int = field(default=0, init=False)

    # -- the nonlinear system ------------------------------------------------------
    def _F(self, X, st: _Step):
        """Residual (3m + 1) and Jacobian (3m + 1, 3m + 2) at X, and the monodromy."""
        m = st.mesh.segments
        S = X[:3 * m].reshape(m, 3)
        T = X[-2] * st.Ts
        # the equations are defined for any real v: a predictor may step past v = 0 or 1
        G, Y, uT, uv = _orbits.shoot_segments(self.model, S, T, X[-1], st.sym, st.k, st.mesh)
        self.n_corrections += 1
        F = np.concatenate([G.ravel(), [st.fref @ (S[0] - st.uref)]])
        n = 3 * m
        J = np.zeros((n + 1, n + 2))
        for j in range(m):
            r = slice(3 * j, 3 * j + 3)
            J[r, r] = Y[j]
            if j < m - 1:
                J[r, 3 * j + 3:3 * j + 6] = -np.eye(3)
        J[n - 3:n, 0:3] -= MIRROR if st.sym else np.eye(3)
        J[:n, n] = (uT * st.Ts).ravel()
        J[:n, n + 1] = uv.ravel()
        J[n, 0:3] = st.fref
        M = Y[0]
        for j in range(1, m):
            M = Y[j] @ M
        return F, J, M

    @staticmethod
    def _norm(x):
        """Norm of the visible part (the arclength metric)."""
        return float(np.linalg.norm(visible(x)))

    @staticmethod
    def _dot(a, b):
        """Inner product of the visible parts."""
        return float(visible(a) @ visible(b))

    @staticmethod
    def _row(tx):
        """The pseudo-arclength row: the visible part of the tangent, zeros elsewhere."""
        r = np.zeros(tx.size)
        r[:3] = tx[:3]
        r[-2:] = tx[-2:]
        return r

    def _correct(self, Xp, tx, st: _Step, maxit=8, tol=1e-10):
        """Newton from the predictor Xp on the hyperplane through it normal to the tangent.

        Converged when the Newton step computed at an iterate is below ``tol`` (or stalls at
        the round-off floor below 1e-9) and the residual at that iterate is below
        :data:`solver.gm.orbits.RESIDUAL_TOL`; that iterate is returned, with the
        monodromy and the tangent evaluated there.

        Returns:
            a :class:`_Corrected`, or None.
        """
        row = self._row(tx)
        X = Xp.copy()
        dn = np.inf
        traj = np.empty((st.mesh.dtau.size + 1, 3))
        for it in range(1, maxit + 1):
            dn_prev = dn
            res, d, tn, M = newton_step(self.model, X, Xp, row, st, traj)
            self.n_corrections += 1
            if not (res >= 0.0 and np.all(np.isfinite(d))):
                return None
            dn = float(np.linalg.norm(d))
            # a very tight tol (location) may sit below the round-off floor of strongly
            # unstable orbits: accept a stagnating iteration that is already at 1e-9
            stalled = it >= 4 and dn < 1e-9 and dn > 0.5 * dn_prev
            if newton_converged(dn < tol or stalled, res):
                return _Corrected(X, tn / self._norm(tn), M, np.hypot(traj[:, 0], traj[:, 1]),
                                  res, it)
            X = X + d
        return None

    def _point(self, c: _Corrected, st: _Step, classify: bool | None = None) -> Point:
        v = float(c.X[-1])
        Z = visible(c.X)
        t = visible(c.t)
        orb = Orbit(v, Z[:3].copy(), float(Z[3] * st.Ts), st.sym, st.k, st.mesh.dtau, c.M.copy(),
                    np.zeros(3), np.zeros(3), True, c.iterations, c.residual)
        pt = Point(orb, Z, t, bifurcation_tests(orb, t), rmin=float(c.r.min()), X=c.X.copy(),
                   tx=c.t.copy(), r_nodes=c.r)
        if self.classify if classify is None else classify:
            self._name(pt)
        return pt

    def _name(self, pt: Point) -> None:
        try:
            pt.pattern, sig = name_orbit(self.model.with_v(min(max(pt.v, 0.0), 1.0)), pt.orbit, 400,
                                         crossings=False)
            pt.amplitude = sig.amplitude if sig is not None else 0.0
        except Exception:  # classification is cosmetic; never stop a branch for it
            pt.pattern = "unclassified"

    # -- one branch ----------------------------------------------------------------
    def _start(self, orb: Orbit, tangent0):
        """The first point: segment states integrated from the orbit, and the tangent.

        The first step uses the mesh the orbit was solved on (``orb.N``), cut into the
        branch's segments; later steps grade their own.

        A seed (no ``tangent0``) is corrected at its v on the branch's own mesh (Newton
        with v fixed), which also gives the tangent. A branch switched to at a
        bifurcation starts on the located point, where that Newton is singular (two
        branches cross): its residual on the new mesh must be below ``START_TOL``, and
        ``tangent0`` is carried through the segments by their Jacobians.

        Raises:
            SolveError: the start does not solve the equations on the continuation mesh.
        """
        model = self.model.with_v(orb.v)
        m = max(1, int(round((0.5 if orb.sym else 1.0) * orb.T / self.segment_length)))
        mesh = segment_mesh(orb.N, m)
        traj = np.empty((mesh.dtau.size + 1, 3))
        _orbits.flow(model, orb.u0, (0.5 if orb.sym else 1.0) * orb.T, mesh.dtau, traj=traj)
        S = traj[mesh.bounds[:-1]].copy()
        S[0] = orb.u0
        X0 = np.concatenate([S.ravel(), [1.0, orb.v]])
        st = _Step(orb.sym, orb.m, orb.T, mesh, orb.u0.copy(), _unit(model.rhs(orb.u0)))
        F, J, M = self._F(X0, st)
        r = np.hypot(traj[:, 0], traj[:, 1])
        if tangent0 is None:
            e_v = np.zeros(X0.size)
            e_v[-1] = 1.0
            res = self._correct(X0, e_v, st)
            if res is None:
                raise SolveError(f"the seed orbit at v={orb.v:g} does not converge on the continuation "
                                 "mesh", "start_not_converged", float(np.linalg.norm(F)), 0)
            return self._point(res, st), st
        if np.linalg.norm(F) > START_TOL:
            raise SolveError(f"the branch start at v={orb.v:g} does not solve the equations on the "
                             "continuation mesh", "start_not_converged", float(np.linalg.norm(F)), 0)
        # propagate (du0, dT/T_s, dv) through the linearised segments
        t5 = np.asarray(tangent0, float)
        t0 = np.empty(3 * m + 2)
        t0[-2:] = t5[3:]
        t0[:3] = t5[:3]
        for j in range(m - 1):
            rows = J[3 * j:3 * j + 3]
            t0[3 * j + 3:3 * j + 6] = (rows[:, 3 * j:3 * j + 3] @ t0[3 * j:3 * j + 3]
                                       + rows[:, -2:] @ t0[-2:])
        t0 /= self._norm(t0)
        return self._point(_Corrected(X0, t0, M, r, float(np.linalg.norm(F)), 0), st), st

    @interruptible
    def run(self, orb: Orbit, name: str, *, direction: int = 1, tangent0=None,
            progress: Callable[[], None] | None = None, origin: str = "",
            stop_at_branch_point: bool = True) -> Branch:
        """Continue the branch through ``orb`` in both directions (or along ``tangent0``)."""
        br = Branch(name, orb.sym, orb.m, origin=origin)
        first, st = self._start(orb, tangent0)
        halves = []
        dirs = (1, -1) if tangent0 is None else (1,)
        for sgn in dirs:
            tx = first.tx * sgn
            if tangent0 is None and abs(tx[-1]) > 1e-9 and np.sign(tx[-1]) != direction * sgn:
                tx = -tx
            t = visible(tx)
            start = Point(first.orbit, first.Z, t, bifurcation_tests(first.orbit, t),
                          first.pattern, first.amplitude, first.rmin, first.X, tx, first.r_nodes)
            pts, bifs, end = self._walk(start, st.Ts, br.name, progress, stop_at_branch_point)
            halves.append((pts, bifs))
            br.ends.append(end)
        if len(halves) == 2:
            (p1, b1), (p2, b2) = halves
            br.points = list(reversed(p2)) + [first] + p1
            br.bifurcations = b2 + b1
        else:
            p1, b1 = halves[0]
            br.points = [first] + p1
            br.bifurcations = b1
        return br

    def _walk(self, first: Point, Ts, bname, progress, stop_at_bp):
        pts, bifs = [], []
        prev = first
        sym, k = first.orbit.sym, first.orbit.m
        ds = self.ds
        end = "max_points"
        stall = 0
        kappa = None  # curvature vector of the branch, from the last two tangents
        for _ in range(self.max_points):
            check_interrupt()
            uref = prev.orbit.u0.copy()
            fref = _unit(self.model.with_v(min(max(prev.v, 0.0), 1.0)).rhs(uref))
            st = _Step(sym, k, Ts, self._mesh(prev, sym), uref, fref)
            res = None
            while ds >= self.ds_min:
                Xp = prev.X + ds * prev.tx
                if kappa is not None:
                    Xp += 0.5 * ds * ds * kappa
                res = self._correct(Xp, prev.tx, st)
                if res is not None and self._norm(res.X - prev.X) < 3 * ds:
                    break
                res = None
                ds *= 0.5
            if res is None:
                end = "step_too_small"
                break
            pt = self._point(res, st)
            # bifurcations between prev and pt
            found = self._detect(prev, pt, st, bname)
            bifs.extend(found)
            # keep the located points on the branch, in arclength order
            for b in sorted(found, key=lambda b: self._dot(prev.tx, b.point.X - prev.X)):
                pts.append(b.point)
            lo, hi = self.v_range
            if not (lo <= pt.v <= hi):
                bound = lo if pt.v < lo else hi
                edge = self._locate_v(prev, bound, st)
                if edge is not None:
                    pts.append(edge)
                end = f"v={bound:g} reached"
                break
            pts.append(pt)
            if progress:
                progress()
            if stop_at_bp and any(b.type == "symmetry_breaking" and not sym for b in found):
                end = "branch_point"
                break
            if np.max(np.abs(pt.orbit.multipliers)) > self.mu_max:
                end = "mu_max_reached"
                break
            if pt.orbit.T > self.T_max:
                end = "period_too_long"
                break
            if self.classify and pt.amplitude < self.amp_min:
                end = "amplitude_vanishes"
                break
            if len(pts) > 10 and _passes(first, prev, pt):
                end = "closed_loop"
                break
            stall = stall + 1 if ds < self.ds_stall else 0
            if stall >= 25:
                end = "stalled"
                break
            ds_done = ds
            ds = self._next_step(ds, self._norm(res.X - Xp), res.iterations, kappa is not None)
            kappa = (pt.tx - prev.tx) / ds_done
            prev = pt
        return pts, bifs, end

    def _next_step(self, ds: float, err: float, it: int, third: bool = False) -> float:
        """The next step from the predictor error of this one (module docstring)."""
        f = (self.predictor_error / max(err, 1e-300)) ** (1 / 3 if third else 0.5)
        f = min(1.6, max(0.5, f))
        if it >= 6:
            f = min(f, 0.6)
        return min(self.ds_max, ds * f)

    # -- detection and location -------------------------------------------------
    def _detect(self, a: Point, b: Point, st: _Step, bname):
        out = []
        keys = ["fold"] + (["sb", "torus_h"] if st.sym else ["pd", "torus", "bp"])
        for key in keys:
            fa, fb = a.tests.get(key), b.tests.get(key)
            if fa is None or fb is None or not (np.isfinite(fa) and np.isfinite(fb)):
                continue
            if fa == 0.0 or fa * fb > 0:
                continue
            if key in ("torus", "torus_h") and not (a.tests["complex"] and b.tests["complex"]):
                continue
            if key == "bp" and np.sign(a.t[4]) != np.sign(b.t[4]):
                continue  # a fold, reported as such
            loc = self._locate(a, b, key, st)
            if loc is None:
                continue
            typ = dict(fold="fold", pd="period_doubling", torus="torus", torus_h="torus",
                       sb="symmetry_breaking", bp="symmetry_breaking")[key]
            detail = ""
            if key == "bp":
                detail = "end of an asymmetric branch on a symmetric one"
            if key == "torus_h":
                detail = "complex pair of the half-period map on the unit circle"
            out.append(Bifurcation(typ, float(loc.v), bname, float(loc.orbit.T),
                                   list(loc.orbit.multipliers), loc, detail))
        return out

    def _locate(self, a: Point, b: Point, key, st: _Step):
        """Illinois iteration on the arclength along a's tangent for a zero of test ``key``."""
        ta = a.tx
        s_b = self._dot(ta, b.X - a.X)
        known = [(0.0, a.X, a.tx), (s_b, b.X, b.tx)]

        def ev(sig):
            r = self._correct(self._guess(known, ta, sig), ta, st, tol=1e-12)
            if r is None:
                return None, None
            p = self._point(r, st, classify=False)
            known.append((sig, p.X, p.tx))
            return p.tests[key], p

        s0, s1 = 0.0, s_b
        f0, f1 = a.tests[key], b.tests[key]
        p_best = None
        side = 0
        for _ in range(60):
            s = s1 - f1 * (s1 - s0) / (f1 - f0)
            f, p = ev(s)
            if p is None:
                return None
            p_best = p
            if abs((s1 - s0) * a.t[4]) < self.locate_tol or f == 0.0:
                break
            if f * f1 < 0:
                s0, f0 = s1, f1
                side = 0
            else:
                f0 = f0 * 0.5 if side == 1 else f0
                side = 1
            s1, f1 = s, f
            if abs(s1 - s0) * max(abs(a.t[4]), 1e-3) < self.locate_tol:
                break
        if p_best is not None and self.classify:
            self._name(p_best)
        return p_best

    def _guess(self, known, ta, sig):
        """Start for the corrector on the hyperplane at arclength ``sig`` along ``ta``.

        From the nearest point already on the branch, along its own tangent up to that
        hyperplane: an error of second order in the distance, instead of in sig.
        """
        s_p, X, tx = min(known, key=lambda q: abs(q[0] - sig))
        return X + (sig - s_p) / self._dot(ta, tx) * tx

    def _locate_v(self, a: Point, bound, st: _Step):
        """The point of the step from ``a`` where v equals ``bound`` (end of the v range)."""
        ta = a.tx
        if abs(ta[-1]) < 1e-12:
            return None
        sig = (bound - a.v) / ta[-1]
        prev = (0.0, a.v)
        known = [(0.0, a.X, a.tx)]
        for _ in range(12):
            r = self._correct(self._guess(known, ta, sig), ta, st, tol=1e-12)
            if r is None:
                return None
            X = r.X
            known.append((sig, X, r.t))
            if abs(X[-1] - bound) < 1e-13:
                break
            # secant on v(sigma)
            slope = (X[-1] - prev[1]) / (sig - prev[0]) if sig != prev[0] else ta[-1]
            prev = (sig, X[-1])
            sig += (bound - X[-1]) / slope
        return self._point(r, st)

    def _mesh(self, prev: Point, sym: bool) -> SegmentMesh:
        """The mesh for the step from ``prev``: graded only if prev passes near r = 0."""
        tau = np.concatenate([[0.0], np.cumsum(prev.orbit.N)])
        N = graded_mesh(prev.r_nodes, prev.orbit.T, sym, self.h, tau)
        return segment_mesh(N, (prev.X.size - 2) // 3)


def newton_step(model: GM, X, Xp, row, st: _Step, traj=None):
    """One multiple-shooting Newton step (:func:`solver.gm.kernels.ms_newton_step`).

    Returns:
        (residual norm at X, Newton step, tangent with row . t = 1, monodromy); the
        residual is -1 if the condensed system is singular. The states at the mesh nodes
        go into ``traj`` if it has one row per node.
    """
    d = np.empty(X.size)
    t = np.empty(X.size)
    M = np.empty((3, 3))
    res = kernels.ms_newton_step(X, Xp, row, st.Ts, st.k, st.sym, st.uref, st.fref,
                                 st.mesh.dtau, st.mesh.bounds, model.law.code, model.law.params,
                                 d, t, M, _NOTRAJ if traj is None else traj)
    return res, d, t, M


def _passes(first: Point, a: Point, b: Point) -> bool:
    """Whether the step a -> b passes through the first point of the walk (a closed loop).

    The chord a -> b must come within a tenth of its length of the first point (the
    branch deviates from the chord by about a hundredth of it at the steps used), and
    run in the same direction as the walk did at its start.
    """
    d = b.Z - a.Z
    L2 = float(d @ d)
    if L2 == 0.0:
        return False
    s = min(1.0, max(0.0, float((first.Z - a.Z) @ d) / L2))
    near = np.linalg.norm(a.Z + s * d - first.Z) < 0.1 * np.sqrt(L2)
    return bool(near and first.t @ d > 0.5 * np.sqrt(L2))


def bifurcation_tests(orb: Orbit, t) -> dict:
    """The bifurcation test functions at an orbit with tangent t (module docstring)."""
    A = orb.half_map if orb.sym else orb.monodromy
    p = np.trace(A) - 1.0
    q = np.linalg.det(A)
    disc = p * p - 4 * q
    out = dict(fold=float(t[4]), complex=bool(disc < 0))
    if orb.sym:
        out["sb"] = 1 + p + q
        out["torus_h"] = q - 1
    else:
        out["pd"] = 1 + p + q
        out["torus"] = q - 1
        out["bp"] = 1 - p + q
    return out


def _unit(x):
    return x / np.linalg.norm(x)


def eigvec_near(A: np.ndarray, target: float) -> np.ndarray:
    """The real eigenvector of A whose eigenvalue is closest to ``target``."""
    w, V = np.linalg.eig(A)
    i = int(np.argmin(np.abs(w - target)))
    e = np.real(V[:, i])
    return e / np.linalg.norm(e)


def switch_start(model: GM, bif: Bifurcation):
    """Starting orbit and predictor tangent for the branch born at a bifurcation.

    Returns:
        (orbit, tangent) in the general formulation, or None for folds and tori.
    """
    pt = bif.point
    if pt is None:
        return None
    orb = pt.orbit
    f = _unit(model.with_v(orb.v).rhs(orb.u0))
    # the new formulation integrates twice the stretch of the old one: on the old mesh run
    # twice, the located orbit solves its equations exactly (the RK4 map commutes with the
    # mirror), however large the discretisation error of orbits grazing the axis
    twice = np.concatenate([orb.N, orb.N]) / 2 if isinstance(orb.N, np.ndarray) else 2 * int(orb.N)
    if bif.type == "symmetry_breaking" and orb.sym:
        e = eigvec_near(orb.half_map, -1.0)
        M = orb.monodromy
        new = Orbit(orb.v, orb.u0.copy(), orb.T, False, 0, twice, M, np.zeros(3), np.zeros(3))
    elif bif.type == "period_doubling":
        e = eigvec_near(orb.monodromy, -1.0)
        new = Orbit(orb.v, orb.u0.copy(), 2 * orb.T, False, 2 * orb.m, twice,
                    orb.monodromy @ orb.monodromy, np.zeros(3), np.zeros(3))
    else:
        return None
    e = e - (f @ e) * f
    e = _unit(e)
    tangent = np.concatenate([e, [0.0, 0.0]])
    return new, tangent
