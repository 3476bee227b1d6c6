r"""Pseudo-arclength continuation of periodic orbits of the GM, with bifurcation detection.

Unknowns :math:`X = (u_0, T, v)`; equations (see :mod:`solver.gm.orbits`):

.. math::

    G(u_0, T, v) = \Phi_{cT}(u_0; v) - P u_0 - 2\pi m\,e_\theta = 0, \qquad
    f(u_{prev})\cdot(u_0 - u_{prev}) = 0,

closed by the pseudo-arclength condition :math:`t\cdot(Z - Z_{pred}) = 0` in the scaled
variables :math:`Z = (u_0, T/T_s, v)`. The tangent :math:`t` spans the null space of the
4x5 Jacobian (exact for the discrete map: variational equations on the same mesh).
Symmetric branches (meanders, alternating loops) are continued in the half-period
formulation, in which a symmetry-breaking bifurcation is a regular point.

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
from dataclasses import dataclass, field

import numpy as np

from solver.gm.model import GM, MIRROR
from solver.gm.orbits import H_SHOOT, MESH_E2, Orbit, flow, make_mesh, mesh_steps, name_orbit

log = logging.getLogger(__name__)

TYPES = ("fold", "period_doubling", "torus", "symmetry_breaking")


@dataclass
class Point:
    """A corrected point of a branch."""

    orbit: Orbit
    Z: np.ndarray
    t: np.ndarray
    tests: dict
    pattern: str = ""
    amplitude: float = float("nan")
    rmin: float = 0.0  # closest approach to the axis (0 = unknown: use a graded mesh)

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


class Continuation:
    """Pseudo-arclength continuation of one branch (see module docstring).

    Args:
        model: the GM (its curvature law is used; v is varied).
        h: target RK4 step of the shooting mesh.
        ds: initial step; ds_max, ds_min: bounds (scaled arclength).
        max_points: points per direction.
        v_range: the branch stops when v leaves this interval.
        T_max: the branch stops when the period exceeds this (approach to a homoclinic orbit).
        mu_max: the branch stops when a multiplier exceeds this in modulus (single shooting
            loses its accuracy as cond(M - I) grows).
        amp_min: the branch stops when the orbit shrinks below this amplitude (v -> 1).
        locate_tol: tolerance on v for located bifurcations.
    """

    def __init__(self, model: GM, *, h: float = H_SHOOT, ds: float = 0.02,
                 ds_max: float = 0.08, ds_min: float = 1e-6, max_points: int = 400,
                 v_range=(0.0, 1.0), T_max: float = 250.0, amp_min: float = 0.02,
                 locate_tol: float = 1e-11, classify: bool = True, mu_max: float = 1e4):
        self.model = model
        self.h = h
        self.ds0 = ds
        self.ds_max = ds_max
        self.ds_min = ds_min
        self.max_points = max_points
        self.v_range = v_range
        self.T_max = T_max
        self.amp_min = amp_min
        self.locate_tol = locate_tol
        self.classify = classify
        self.mu_max = mu_max
        self.ds_stall = 1e-4
        self.n_corrections = 0

    # -- the nonlinear system ------------------------------------------------------
    def _F(self, Z, sym, m, Ts, N, uref, fref):
        u0 = Z[:3]
        T = Z[3] * Ts
        v = Z[4]
        # the equations are defined for any real v: a predictor may step past v = 0 or 1
        G, Y, uT, uv = _shoot_any_v(self.model, u0, T, v, sym, m, N)
        F = np.concatenate([G, [fref @ (u0 - uref)]])
        P = MIRROR if sym else np.eye(3)
        J = np.zeros((4, 5))
        J[:3, :3] = Y - P
        J[:3, 3] = uT * Ts
        J[:3, 4] = uv
        J[3, :3] = fref
        return F, J, Y

    def _correct(self, Zp, t, sym, m, Ts, N, uref, fref, maxit=8, tol=1e-10):
        Z = Zp.copy()
        d = np.full(5, np.inf)
        for it in range(1, maxit + 1):
            d_prev = d
            F, J, Y = self._F(Z, sym, m, Ts, N, uref, fref)
            self.n_corrections += 1
            if not np.all(np.isfinite(F)):
                return None
            A = np.vstack([J, t])
            rhs = -np.concatenate([F, [t @ (Z - Zp)]])
            try:
                d = np.linalg.solve(A, rhs)
            except np.linalg.LinAlgError:
                return None
            Z = Z + d
            # a very tight tol (location) may sit below the round-off floor of strongly
            # unstable orbits: accept a stagnating iteration that is already at 1e-9
            stalled = it >= 4 and np.linalg.norm(d) < 1e-9 and np.linalg.norm(d) > 0.5 * np.linalg.norm(d_prev)
            if (np.linalg.norm(d) < tol or stalled) and np.linalg.norm(F) < 1e-6:
                # converged (quadratically: the residual at the new Z is O(|d|^2)); the
                # Jacobian of the last iterate differs from the one at Z by O(|d|) < tol,
                # so it serves for the tangent and the multipliers without another shot.
                # tangent: null vector of J, oriented like the previous one
                tn = np.linalg.solve(np.vstack([J, t]), np.concatenate([np.zeros(4), [1.0]]))
                tn /= np.linalg.norm(tn)
                return Z, tn, Y, it
        return None

    def _make_point(self, Z, t, Y, sym, m, Ts, N) -> Point:
        v = float(Z[4])
        orb = Orbit(v, Z[:3].copy(), float(Z[3] * Ts), sym, m, N, Y.copy(), np.zeros(3),
                    np.zeros(3))
        tests = bifurcation_tests(orb, t)
        pt = Point(orb, Z.copy(), t.copy(), tests)
        if self.classify:
            try:
                pt.pattern, sig = name_orbit(self.model.with_v(min(max(v, 0.0), 1.0)), orb, 400,
                                             crossings=False)
                pt.amplitude = sig.amplitude if sig is not None else 0.0
                pt.rmin = sig.rmin if sig is not None else 0.0
            except Exception:  # classification is cosmetic; never stop a branch for it
                pt.pattern = "unclassified"
        return pt

    # -- one branch ----------------------------------------------------------------
    def run(self, orb: Orbit, name: str, *, direction: int = 1, tangent0=None,
            progress: Callable[[], None] | None = None, origin: str = "",
            stop_at_branch_point: bool = True) -> Branch:
        """Continue the branch through ``orb`` in both directions (or along ``tangent0``)."""
        br = Branch(name, orb.sym, orb.m, origin=origin)
        Ts = orb.T
        Z0 = np.concatenate([orb.u0, [orb.T / Ts, orb.v]])
        N = make_mesh(self.model.with_v(orb.v), orb.u0, orb.T, orb.sym, self.h)
        uref = orb.u0.copy()
        fref = _unit(self.model.with_v(orb.v).rhs(uref))
        F, J, Y = self._F(Z0, orb.sym, orb.m, Ts, N, uref, fref)
        if tangent0 is None:
            t0 = _null(J)
        else:
            t0 = np.asarray(tangent0, float)
            t0 = t0 / np.linalg.norm(t0)
        first = self._make_point(Z0, t0, Y, orb.sym, orb.m, Ts, N)
        halves = []
        dirs = (1, -1) if tangent0 is None else (1,)
        for sgn in dirs:
            t = t0 * sgn
            if tangent0 is None and abs(t[4]) > 1e-9 and np.sign(t[4]) != direction * sgn:
                t = -t
            start = Point(first.orbit, first.Z, t, bifurcation_tests(first.orbit, t),
                          first.pattern, first.amplitude, first.rmin)
            pts, bifs, end = self._walk(start, t, orb.sym, orb.m, Ts, br.name, progress,
                                        stop_at_branch_point)
            halves.append((pts, bifs, end))
            br.ends.append(end)
        if len(halves) == 2:
            (p1, b1, _), (p2, b2, _) = halves
            br.points = list(reversed(p2)) + [first] + p1
            br.bifurcations = b2 + b1
        else:
            p1, b1, _ = halves[0]
            br.points = [first] + p1
            br.bifurcations = b1
        return br

    def _walk(self, first: Point, t, sym, m, Ts, bname, progress, stop_at_bp):
        pts, bifs = [], []
        prev = first
        prev_t = t.copy()
        ds = self.ds0
        end = "max_points"
        stall = 0
        for _ in range(self.max_points):
            uref = prev.orbit.u0.copy()
            fref = _unit(self.model.with_v(min(max(prev.v, 0.0), 1.0)).rhs(uref))
            N = self._mesh(prev, sym)
            res = None
            while ds >= self.ds_min:
                Zp = prev.Z + ds * prev_t
                res = self._correct(Zp, prev_t, sym, m, Ts, N, uref, fref)
                if res is not None and np.linalg.norm(res[0] - prev.Z) < 3 * ds:
                    break
                res = None
                ds *= 0.5
            if res is None:
                end = "step_too_small"
                break
            Z, tn, Y, it = res
            pt = self._make_point(Z, tn, Y, sym, m, Ts, N)
            # bifurcations between prev and pt
            found = self._detect(prev, pt, prev_t, sym, m, Ts, N, uref, fref, ds, bname)
            bifs.extend(found)
            # keep the located points on the branch, in arclength order
            for b in sorted(found, key=lambda b: float(prev_t @ (b.point.Z - prev.Z))):
                pts.append(b.point)
            v = pt.v
            lo, hi = self.v_range
            if not (lo <= v <= hi):
                bound = lo if v < lo else hi
                edge = self._locate_v(prev, pt, prev_t, bound, sym, m, Ts, N, uref, fref)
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
                end = "too_unstable_for_single_shooting"
                break
            if pt.orbit.T > self.T_max:
                end = "period_too_long"
                break
            if self.classify and pt.amplitude < self.amp_min:
                end = "amplitude_vanishes"
                break
            if len(pts) > 10 and np.linalg.norm(pt.Z - first.Z) < 0.5 * ds:
                end = "closed_loop"
                break
            stall = stall + 1 if ds < self.ds_stall else 0
            if stall >= 25:
                end = "stalled"
                break
            prev, prev_t = pt, tn
            ds = min(self.ds_max, ds * 1.4) if it <= 3 else (ds * 0.6 if it >= 6 else ds)
        return pts, bifs, end

    # -- detection and location -------------------------------------------------
    def _detect(self, a: Point, b: Point, ta, sym, m, Ts, N, uref, fref, ds, bname):
        out = []
        keys = ["fold"] + (["sb", "torus_h"] if sym else ["pd", "torus", "bp"])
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
            loc = self._locate(a, b, ta, key, sym, m, Ts, N, uref, fref)
            if loc is None:
                continue
            typ = dict(fold="fold", pd="period_doubling", torus="torus", torus_h="torus",
                       sb="symmetry_breaking", bp="symmetry_breaking")[key]
            mult = loc.orbit.multipliers
            detail = ""
            if key == "bp":
                detail = "end of an asymmetric branch on a symmetric one"
            if key == "torus_h":
                detail = "complex pair of the half-period map on the unit circle"
            out.append(Bifurcation(typ, float(loc.v), bname, float(loc.orbit.T), list(mult), loc,
                                   detail))
        return out

    def _locate(self, a: Point, b: Point, ta, key, sym, m, Ts, N, uref, fref):
        def ev(sig):
            Zp = a.Z + sig * ta
            r = self._correct(Zp, ta, sym, m, Ts, N, uref, fref, tol=1e-12)
            if r is None:
                return None, None
            Z, tn, Y, _ = r
            p = self._make_point_fast(Z, tn, Y, sym, m, Ts, N)
            return p.tests[key], p

        # arclength along the predictor direction of b
        s_b = float(ta @ (b.Z - a.Z))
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
            if abs((s1 - s0) * ta[4]) < self.locate_tol or f == 0.0:
                break
            if f * f1 < 0:
                s0, f0 = s1, f1
                side = 0
            else:
                f0 = f0 * 0.5 if side == 1 else f0
                side = 1
            s1, f1 = s, f
            if abs(s1 - s0) * max(abs(ta[4]), 1e-3) < self.locate_tol:
                break
        if p_best is not None and self.classify:
            p_best.pattern, sig = name_orbit(self.model.with_v(min(max(p_best.v, 0), 1)), p_best.orbit, 400,
                                             crossings=False)
            p_best.amplitude = sig.amplitude if sig is not None else 0.0
        return p_best

    def _locate_v(self, a: Point, b: Point, ta, bound, sym, m, Ts, N, uref, fref):
        """The point of the step a -> b where v equals ``bound`` (end of the v range)."""
        if abs(ta[4]) < 1e-12:
            return None
        sig = (bound - a.v) / ta[4]
        prev = (0.0, a.v)
        for _ in range(12):
            Zp = a.Z + sig * ta
            r = self._correct(Zp, ta, sym, m, Ts, N, uref, fref, tol=1e-12)
            if r is None:
                return None
            Z, tn, Y, _ = r
            if abs(Z[4] - bound) < 1e-13:
                break
            # secant on v(sigma)
            slope = (Z[4] - prev[1]) / (sig - prev[0]) if sig != prev[0] else ta[4]
            prev = (sig, Z[4])
            sig += (bound - Z[4]) / slope
        Z = Z.copy()
        p = self._make_point(Z, tn, Y, sym, m, Ts, N)
        return p

    def _mesh(self, prev: Point, sym: bool):
        """The mesh for the step from ``prev``: graded only if prev passes near r = 0."""
        if prev.rmin > 2 * MESH_E2:
            return mesh_steps(prev.orbit.T, sym, self.h)
        return make_mesh(self.model.with_v(min(max(prev.v, 0.0), 1.0)), prev.orbit.u0,
                         prev.orbit.T, sym, self.h)

    def _make_point_fast(self, Z, t, Y, sym, m, Ts, N) -> Point:
        orb = Orbit(float(Z[4]), Z[:3].copy(), float(Z[3] * Ts), sym, m, N, Y.copy(),
                    np.zeros(3), np.zeros(3))
        return Point(orb, Z.copy(), t.copy(), bifurcation_tests(orb, t))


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


def _null(J):
    _, _, vt = np.linalg.svd(J)
    return vt[-1]


def _shoot_any_v(model: GM, u0, T, v, sym, m, N):
    """Shooting map at any real v (the equations are defined for v outside [0, 1] too)."""
    from solver.gm.orbits import TWO_PI
    c = 0.5 if sym else 1.0
    z = flow(model, u0, c * T, N, v=v)
    u1 = z[0:3]
    Y = z[3:12].reshape(3, 3)
    Pu = MIRROR @ u0 if sym else np.asarray(u0, float)
    G = u1 - Pu
    G[2] -= TWO_PI * m
    return G, Y, c * z[12:15], z[15:18]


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
    if bif.type == "symmetry_breaking" and orb.sym:
        e = eigvec_near(orb.half_map, -1.0)
        M = orb.monodromy
        new = Orbit(orb.v, orb.u0.copy(), orb.T, False, 0, mesh_steps(orb.T, False), M,
                    np.zeros(3), np.zeros(3))
    elif bif.type == "period_doubling":
        e = eigvec_near(orb.monodromy, -1.0)
        new = Orbit(orb.v, orb.u0.copy(), 2 * orb.T, False, 2 * orb.m,
                    mesh_steps(2 * orb.T, False), orb.monodromy @ orb.monodromy,
                    np.zeros(3), np.zeros(3))
    else:
        return None
    e = e - (f @ e) * f
    e = _unit(e)
    tangent = np.concatenate([e, [0.0, 0.0]])
    return new, tangent
