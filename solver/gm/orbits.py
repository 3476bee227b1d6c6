r"""Periodic orbits of the geometrical model: settling, shooting, Floquet multipliers.

Method (single shooting on a fixed RK4 mesh, :mod:`solver.gm.kernels`):

* *settle*: integrate from a given state (a perturbed coil, or the previous orbit of a
  sweep), record the upward crossings of the line :math:`y = \bar y` (the running mean of
  :math:`y`), and stop when the crossings repeat with some period ``n_cross``; the
  crossing state gives the starting guess, the return time the period and the change
  of :math:`\theta` the winding number :math:`w`.
* *refine*: Newton on :math:`G(u_0, T) = \Phi_{cT}(u_0) - P u_0 - 2\pi m\,e_\theta = 0`
  plus the phase condition :math:`f(u_{ref})\cdot(u_0 - u_{ref}) = 0`. For a general
  orbit :math:`c = 1, P = I, m = w`; for an orbit symmetric under the mirror with a
  half-period shift :math:`c = 1/2, P = R = \mathrm{diag}(1, -1, -1), m = k`. Derivatives
  come from the variational equations integrated on the same mesh, so Newton converges
  quadratically and the Jacobian is exact for the discrete map.
* *Floquet*: the monodromy is :math:`M = \partial\Phi_T/\partial u_0`, or
  :math:`M = H^2` with the half-period map :math:`H = R\,\partial\Phi_{T/2}/\partial u_0`
  for symmetric orbits. One multiplier is the trivial 1 (flow direction); the two others
  follow from :math:`\mu_1 + \mu_2 = \operatorname{tr}M - 1`,
  :math:`\mu_1\mu_2 = \det M`, which removes the trivial one exactly.

References: Seydel, *Practical Bifurcation and Stability Analysis* (3rd ed., 2010) ch. 7;
Swift & Wiesenfeld, PRL 52, 705 (1984) (symmetric orbits and the half-period map).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from solver.errors import SolveError
from solver.gm import kernels
from solver.gm.interrupt import check as check_interrupt
from solver.gm.interrupt import interruptible
from solver.gm.model import GM, MIRROR

log = logging.getLogger(__name__)

TWO_PI = 2.0 * math.pi
H_SETTLE = 0.02   #: RK4 step for transients (arc length, units R_c)
H_SHOOT = 0.01    #: target RK4 step for the shooting mesh
_NOTRAJ = np.empty((0, 3))
_NOEVENTS = np.empty((0, 4))


@dataclass
class Orbit:
    """A periodic orbit of the GM (one point of a branch).

    Attributes:
        v: belt speed ratio.
        u0: starting state (x, y, theta) on the orbit.
        T: period in arc length (units R_c).
        sym: True if the orbit is mirror-symmetric with a half-period shift.
        m: winding number w (general) or theta shift k (symmetric, u(T/2) = R u0 + 2 pi k).
        N: RK4 steps over the integrated stretch (T, or T/2 if symmetric).
        Y: d Phi / d u0 over the integrated stretch.
        uT, uv: d Phi / dT (per unit of the full period) and d Phi / dv.
        converged, iterations, residual: Newton diagnostics.
    """

    v: float
    u0: np.ndarray
    T: float
    sym: bool
    m: int
    N: int
    Y: np.ndarray = field(repr=False)
    uT: np.ndarray = field(repr=False)
    uv: np.ndarray = field(repr=False)
    converged: bool = True
    iterations: int = 0
    residual: float = 0.0
    pattern: str = ""

    # -- Floquet ---------------------------------------------------------------------
    @property
    def half_map(self) -> np.ndarray | None:
        """H = R dPhi_{T/2}/du0 for a symmetric orbit (None otherwise)."""
        return MIRROR @ self.Y if self.sym else None

    @property
    def monodromy(self) -> np.ndarray:
        """The monodromy matrix over one full period."""
        if self.sym:
            H = MIRROR @ self.Y
            return H @ H
        return self.Y

    @property
    def winding(self) -> int:
        """Net turns of the tangent per period (0 for symmetric orbits)."""
        return 0 if self.sym else self.m

    @property
    def multipliers(self) -> np.ndarray:
        """The two nontrivial Floquet multipliers (complex, by decreasing modulus)."""
        return nontrivial_eigs(self.monodromy)

    @property
    def half_multipliers(self) -> np.ndarray | None:
        """The two nontrivial eigenvalues of the half-period map (symmetric orbits)."""
        return nontrivial_eigs(self.half_map) if self.sym else None

    @property
    def all_multipliers(self) -> np.ndarray:
        """Eigenvalues of the monodromy matrix (including the trivial one)."""
        ev = np.linalg.eigvals(self.monodromy)
        return ev[np.argsort(-np.abs(ev))]

    @property
    def stable(self) -> bool:
        """Linearly (orbitally) stable: both nontrivial multipliers inside the unit circle."""
        return bool(np.max(np.abs(self.multipliers)) < 1.0)

    @property
    def X(self) -> np.ndarray:
        """Continuation unknowns (x0, y0, theta0, T, v)."""
        return np.concatenate([self.u0, [self.T, self.v]])


def nontrivial_eigs(A: np.ndarray) -> np.ndarray:
    """The two eigenvalues of a 3x3 matrix that has the eigenvalue 1, from trace and det."""
    p = np.trace(A) - 1.0
    q = np.linalg.det(A)
    disc = complex(p * p - 4.0 * q)
    sq = np.sqrt(disc)
    e = np.array([(p + sq) / 2.0, (p - sq) / 2.0])
    return e[np.argsort(-np.abs(e))]


def flow(model: GM, u0, T: float, N, v: float | None = None, traj=None) -> np.ndarray:
    """The 18-vector of :func:`solver.gm.kernels.flow_var_mesh` over [0, T].

    ``N`` is a number of uniform steps or a mesh (array of steps in tau summing to 1).
    """
    v = model.v if v is None else float(v)
    tr = _NOTRAJ if traj is None else traj
    u0 = np.asarray(u0, float)
    if isinstance(N, np.ndarray):
        return kernels.flow_var_mesh(u0, T, v, N, model.law.code, model.law.params, tr)
    return kernels.flow_var(u0, T, v, int(N), model.law.code, model.law.params, tr)


def n_steps(N) -> int:
    """Number of steps of a mesh (int or array)."""
    return int(N.size) if isinstance(N, np.ndarray) else int(N)


#: grading of the mesh near the axis: steps scaled by g(r) = sqrt((r^2 + E1^2)/(r^2 + E2^2))
MESH_E1, MESH_E2 = 1e-7, 0.1


def make_mesh(model: GM, u0, T: float, sym: bool, h: float = H_SHOOT, traj=None):
    """The shooting mesh for an orbit guess: uniform, or graded where it nears r = 0.

    The Jacobian is O(r^-1/2) at the axis, so RK4 on a uniform mesh loses its order on
    orbits that pass close to r = 0 (meanders near v = 1). The graded mesh equidistributes
    ds/g(r) (steps h g(r) in arc length): step sizes proportional to r for
    MESH_E1 << r << MESH_E2, which restores the fourth order at the cost of
    ~ (2 E2/h) log(E2/r_min) extra steps. Orbits staying farther than MESH_E2 from the axis
    get the uniform mesh (an int).

    Args:
        traj: states sampled uniformly over the integrated stretch (c T), if at hand.
    """
    c = 0.5 if sym else 1.0
    if traj is None:
        n = max(256, int(math.ceil(c * T / (0.5 * h))))
        traj = np.empty((n + 1, 3))
        kernels.integrate(np.asarray(u0, float), model.v, c * T / n, n, model.law.code,
                          model.law.params, 0.0, _NOEVENTS, traj)
    return graded_mesh(np.hypot(traj[:, 0], traj[:, 1]), T, sym, h)


def graded_mesh(r: np.ndarray, T: float, sym: bool, h: float = H_SHOOT, tau=None):
    """The mesh of :func:`make_mesh` from samples r(tau) of the distance to the axis.

    Args:
        r: distances at the nodes ``tau`` of the integrated stretch.
        tau: the nodes, increasing from 0 to 1; default: uniform.
    """
    if r.min() >= MESH_E2:
        return mesh_steps(T, sym, h)
    c = 0.5 if sym else 1.0
    n = r.size - 1
    w = np.sqrt((r * r + MESH_E2 ** 2) / (r * r + MESH_E1 ** 2))  # 1/g
    if tau is None:
        tau = np.linspace(0.0, 1.0, n + 1)
        W = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) / n)])
    else:
        W = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(tau))])
    N = max(64, int(math.ceil(W[-1] * c * T / h)))
    nodes = np.interp(np.linspace(0.0, W[-1], N + 1), W, tau)
    nodes[0], nodes[-1] = 0.0, 1.0
    return np.diff(nodes)


def shoot(model: GM, u0, T: float, sym: bool, m: int, N, traj=None, v: float | None = None):
    """Evaluate the shooting map at (u0, T) on a fixed mesh (int N or array of steps).

    ``v`` overrides the model's (the equations are defined for any real v, so that a
    continuation predictor may step past v = 0 or 1).

    Returns:
        (G, Y, uT, uv): residual G = Phi_{cT}(u0) - P u0 - 2 pi m e_theta, the Jacobian
        dPhi/du0, and the derivatives with respect to the full period T and to v.
    """
    c = 0.5 if sym else 1.0
    z = flow(model, u0, c * T, N, v=v, traj=traj)
    u1 = z[0:3]
    Y = z[3:12].reshape(3, 3)
    uT = c * z[12:15]
    uv = z[15:18]
    Pu = MIRROR @ u0 if sym else np.asarray(u0, float)
    G = u1 - Pu
    G[2] -= TWO_PI * m
    return G, Y, uT, uv


@dataclass(frozen=True)
class SegmentMesh:
    """A shooting mesh cut into segments at tau = j/m, for multiple shooting.

    Attributes:
        dtau: the RK4 steps in tau (summing to 1).
        bounds: step index at which each segment starts, and dtau.size at the end (m + 1).
    """

    dtau: np.ndarray
    bounds: np.ndarray

    @property
    def segments(self) -> int:
        """Number of segments m."""
        return self.bounds.size - 1


def segment_mesh(N, m: int) -> SegmentMesh:
    """Cut a shooting mesh (int N or array of steps) into ``m`` segments at tau = j/m.

    The cuts are fixed in tau, not in steps, so that the segment start states of one
    continuation point are a good guess for the next point, whose mesh may differ. A cut
    that falls inside a step splits it (at most m - 1 steps; a uniform N divisible by m
    is left as it is), so the discrete map differs from the uncut one only there.
    """
    if not isinstance(N, np.ndarray) and int(N) % m == 0:
        n = int(N)
        return SegmentMesh(np.full(n, 1.0 / n), np.arange(0, n + 1, n // m, dtype=np.int64))
    dt = np.asarray(N, float) if isinstance(N, np.ndarray) else np.full(int(N), 1.0 / int(N))
    nodes = np.concatenate([[0.0], np.cumsum(dt)])
    nodes[-1] = 1.0
    cuts = np.arange(1, m) / m
    near = np.abs(nodes[np.clip(np.searchsorted(nodes, cuts), 0, nodes.size - 1)] - cuts)
    keep = near > 1e-12 * max(1.0, 1.0 / dt.size)
    nodes = np.union1d(nodes, cuts[keep])
    # snap the nodes that already coincide with a cut onto it
    j = np.searchsorted(nodes, cuts - 1e-12)
    nodes[j] = cuts
    bounds = np.concatenate([[0], j, [nodes.size - 1]]).astype(np.int64)
    return SegmentMesh(np.diff(nodes), bounds)


def shoot_segments(model: GM, X: np.ndarray, T: float, v: float, sym: bool, m: int,
                   mesh: SegmentMesh, traj=None):
    """The multiple-shooting map: segment j integrated from X[j] (one compiled call).

    Returns:
        (G, Y, uT, uv): matching defects G[j] = Phi_j(X[j]) - X[j+1] and closing defect
        G[-1] = Phi(X[-1]) - P X[0] - 2 pi m e_theta, shape (segments, 3); the segment
        Jacobians dPhi_j/dX[j] (segments, 3, 3); their derivatives with respect to the
        full period T and to v (segments, 3).
    """
    c = 0.5 if sym else 1.0
    tr = _NOTRAJ if traj is None else traj
    z = kernels.flow_segments(np.ascontiguousarray(X, float), c * T, float(v), mesh.dtau,
                              mesh.bounds, model.law.code, model.law.params, tr)
    G = z[:, 0:3].copy()
    G[:-1] -= X[1:]
    G[-1] -= MIRROR @ X[0] if sym else X[0]
    G[-1, 2] -= TWO_PI * m
    return G, z[:, 3:12].reshape(-1, 3, 3), c * z[:, 12:15], z[:, 15:18]


def mesh_steps(T: float, sym: bool, h: float = H_SHOOT) -> int:
    """RK4 steps for the integrated stretch (T or T/2) at target step h."""
    return max(64, int(math.ceil((0.5 if sym else 1.0) * T / h)))


#: largest residual (closing defect of the orbit plus phase condition, in units of R_c and
#: rad) with which a Newton solution is accepted; it is evaluated at the returned point
RESIDUAL_TOL = 1e-9


def newton_converged(small_step: bool, residual: float, residual_tol: float = RESIDUAL_TOL) -> bool:
    """Convergence test shared by the GM Newton solvers (shooting and continuation).

    A small Newton step alone is not enough: a wrong or badly scaled Jacobian gives small
    steps far from a solution. The residual at the point that is returned must be small too.
    """
    return bool(small_step and residual <= residual_tol)


def refine(model: GM, u0, T: float, sym: bool, m: int, *, h: float = H_SHOOT,
           tol: float = 1e-11, maxit: int = 25, N: int | None = None) -> Orbit:
    """Newton shooting for a periodic orbit at fixed v from a guess (u0, T).

    Converged when a full Newton step is below ``tol`` (relative to max(1, T)), or the
    residual is at round-off level after three steps, *and* the residual at the new point,
    which is the one returned, is below :data:`RESIDUAL_TOL`.

    Raises:
        SolveError: Newton did not converge (with its residual and iterations).
    """
    u = np.array(u0, float)
    fixed = N is not None
    N = N if fixed else make_mesh(model, u, T, sym, h)
    P = MIRROR if sym else np.eye(3)
    uref = u.copy()
    fref = model.rhs(uref)
    fref /= np.linalg.norm(fref)
    res = np.inf
    small = False  # the last step was a converged-size step
    G, Y, uT, uv = shoot(model, u, T, sym, m, N)
    for it in range(1, maxit + 1):
        check_interrupt()
        F = np.concatenate([G, [fref @ (u - uref)]])
        res = float(np.linalg.norm(F))
        if not np.all(np.isfinite(F)):
            break
        if newton_converged(small, res):
            return Orbit(model.v, u, T, sym, m, N, Y, uT, uv, True, it - 1, res)
        A = np.zeros((4, 4))
        A[:3, :3] = Y - P
        A[:3, 3] = uT
        A[3, :3] = fref
        try:
            d = np.linalg.solve(A, -F)
        except np.linalg.LinAlgError:
            break
        # damp steps that would change the period by more than a fifth
        lam = min(1.0, 0.2 * T / max(abs(d[3]), 1e-300))
        u = u + lam * d[:3]
        T = T + lam * d[3]
        if T <= 0:
            break
        # a full Newton step below tol, or a residual at round-off level (orbits grazing
        # r = 0 have an O(r^-1/2) Jacobian that stalls the step norm); the residual at the
        # new point decides at the next pass
        small = lam == 1.0 and (np.linalg.norm(d) < tol * max(1.0, T) or (it >= 3 and res < 1e-12))
        if small and not fixed and isinstance(N, np.ndarray):
            # graded mesh: re-grade on the converged orbit once, then finish on it
            fixed = True
            small = False
            N = make_mesh(model, u, T, sym, h)
        G, Y, uT, uv = shoot(model, u, T, sym, m, N)
    raise SolveError(f"periodic orbit at v={model.v:g} not found by shooting", "newton_diverged",
                     res, it)


@dataclass
class Settled:
    """What direct integration found: a guess for refinement and its diagnostics."""

    u0: np.ndarray
    T: float
    w: int
    n_cross: int
    s_settle: float
    defect: float
    state: np.ndarray  # final state of the transient (to continue a sweep from)


def settle(model: GM, u0, *, s_chunk: float = 120.0, s_max: float = 4000.0,
           tol: float = 1e-5, max_cross: int = 12, h: float = H_SETTLE) -> Settled:
    """Integrate until the section crossings repeat (see module docstring).

    Args:
        u0: starting state.
        s_chunk: arc length per integration chunk.
        s_max: give up after this arc length.
        tol: repeat tolerance on the crossing states (x, theta mod 2 pi).
        max_cross: largest number of crossings per period looked for.

    Raises:
        SolveError: no periodic behaviour within s_max.
    """
    u = np.array(u0, float)
    ysec = 0.0
    n = int(math.ceil(s_chunk / h))
    events = np.empty((4 * max_cross + 400, 4))
    s_done = 0.0
    best = np.inf
    while s_done < s_max:
        check_interrupt()
        u, nev, sy, syy = kernels.integrate(u, model.v, h, n, model.law.code, model.law.params,
                                            ysec, events, _NOTRAJ)
        s_done += n * h
        ymean = sy / n
        yamp = math.sqrt(max(syy / n - ymean * ymean, 0.0))
        if yamp < 1e-9:
            # the x axis with theta = 0 or pi is invariant (mirror symmetry) but, for v < 1,
            # it is not an orbit that stays bounded: kick the state off it
            u[1] += 1e-3
            u[2] += 1e-3
            continue
        if nev >= 2 * max_cross + 2 or (nev >= 6 and s_done > s_chunk):
            ev = events[:nev]
            for k in range(1, min(max_cross, nev // 2 - 1) + 1):
                d1 = _cross_defect(ev[-1], ev[-1 - k])
                d2 = _cross_defect(ev[-2], ev[-2 - k])
                d = max(d1, d2)
                best = min(best, d)
                if d < tol:
                    k = _smallest_period(ev, k, 100 * tol)
                    e0, e1 = ev[-1 - k], ev[-1]
                    w = int(round((e1[3] - e0[3]) / TWO_PI))
                    ustart = e1[1:4].copy()
                    ustart[2] = wrap_angle(ustart[2])
                    ufinal = u.copy()
                    ufinal[2] = wrap_angle(ufinal[2])
                    return Settled(ustart, float(e1[0] - e0[0]), w, k, s_done, d, ufinal)
        # re-centre the section on the running mean of y
        if abs(ymean - ysec) > 0.05 * yamp:
            ysec = ymean
    raise SolveError(f"no periodic orbit reached by integration at v={model.v:g} within s={s_max:g}",
                     "not_settled", best, int(s_done / h))


def wrap_angle(a: float) -> float:
    """An angle brought into [-pi, pi)."""
    return (a + math.pi) % TWO_PI - math.pi


def _smallest_period(ev, k: int, tol: float) -> int:
    """The smallest divisor j of k for which the crossings also repeat every j."""
    for j in range(1, k):
        if k % j == 0 and all(_cross_defect(ev[-1 - i], ev[-1 - i - j]) < tol
                              for i in range(k)):
            return j
    return k


def _cross_defect(a, b) -> float:
    dth = (a[3] - b[3] + math.pi) % TWO_PI - math.pi
    return max(abs(a[1] - b[1]), abs(a[2] - b[2]), abs(dth))


def detect_symmetry(model: GM, orb: Orbit, h: float = H_SHOOT, tol: float = 1e-11):
    """Re-solve a winding-0 orbit in the mirror-symmetric formulation if it is symmetric.

    The half-period image of the start point is looked for on the sampled orbit; if some
    sample lies within 0.05 of the mirror image R u0 (mod 2 pi in theta), Newton is run on
    the symmetric equations and the result is accepted when it converges to the same period.

    Returns:
        the symmetric Orbit, or None.
    """
    if orb.winding != 0 or orb.sym:
        return None
    N = mesh_steps(orb.T, False, h)
    traj = np.empty((N + 1, 3))
    # the state alone, uniform in s: only looks for the image
    kernels.integrate(np.asarray(orb.u0, float), model.v, orb.T / N, N, model.law.code,
                      model.law.params, 0.0, _NOEVENTS, traj)
    img = MIRROR @ orb.u0
    d = traj - img
    d[:, 2] = (d[:, 2] + math.pi) % TWO_PI - math.pi
    dist = np.max(np.abs(d), axis=1)
    j = int(np.argmin(dist[N // 4: 3 * N // 4 + 1])) + N // 4
    if dist[j] > 0.05:
        return None
    k = int(round((traj[j, 2] + orb.u0[2]) / TWO_PI))
    try:
        so = refine(model, orb.u0, orb.T, True, k, h=h, tol=tol)
    except SolveError:
        return None
    # both are discretisations of the same orbit on different meshes (T vs T/2): their
    # periods agree to the RK4 error, which grows to ~1e-5 for orbits grazing r = 0
    if abs(so.T - orb.T) > 1e-4 * orb.T:
        return None
    return so


@interruptible
def find_orbit(model: GM, u_start, *, symmetric: bool | None = None, h: float = H_SHOOT,
               settle_kw: dict | None = None, tol: float = 1e-11, loose: float = 2e-3,
               s_max: float = 6000.0, known=()):
    """Settle from ``u_start`` onto an attracting orbit and refine it.

    Integration stops as soon as the section crossings repeat to ``loose``; Newton then
    refines the orbit. If Newton fails, or lands on an orbit that is not attracting (a
    transient can pass close to a saddle orbit), integration resumes with a tolerance ten
    times tighter, until ``s_max``.

    Args:
        symmetric: force (True/False) or detect (None) the symmetric formulation.
        known: attracting orbits already found at this v. A settled orbit with the same
            number of turns and the same period to 1e-5 is one of them (settled periods
            agree with refined ones to 1e-7 or better), which is returned without refining
            it again (multi-start searches, whose starts mostly reach the same attractors).

    Returns:
        (Orbit, Settled). For the straight pattern (v = 1) the Orbit is None.

    Raises:
        SolveError: no attracting orbit found.
    """
    kw = dict(settle_kw or {})
    u = np.array(u_start, float)
    if model.v >= 1.0:
        return None, _straight(model, u)
    s_used = 0.0
    stol = loose
    last = None
    while s_used < s_max:
        st = settle(model, u, tol=stol, s_max=s_max - s_used, **kw)
        s_used += st.s_settle
        u = st.state
        if st.n_cross == 0:
            return None, st
        same = [o for o in known if o.stable and abs(st.w) == abs(o.winding)
                and abs(st.T - o.T) <= 1e-5 * o.T]
        if same:
            st.s_settle = s_used
            return same[0], st
        try:
            orb = refine(model, st.u0, st.T, False, st.w, h=h, tol=tol)
        except SolveError as e:
            last = e
            stol = max(stol * 0.1, 1e-9)
            continue
        if symmetric is not False and orb.winding == 0:
            so = detect_symmetry(model, orb, h, tol)
            if so is not None:
                orb = so
            elif symmetric:
                raise SolveError(f"the orbit found at v={model.v:g} is not mirror-symmetric",
                                 "not_symmetric", 0.0, 0)
        if orb.stable or stol <= 1e-9:
            st.s_settle = s_used
            return orb, st
        last = SolveError(f"only an unstable orbit found at v={model.v:g}", "unstable",
                          float(np.max(np.abs(orb.multipliers))), orb.iterations)
        stol = max(stol * 0.1, 1e-9)
    raise last or SolveError(f"no attracting orbit found at v={model.v:g}", "not_settled")


def _straight(model: GM, u) -> Settled:
    """At v = 1: integrate until the transverse motion has decayed (the straight pattern)."""
    events = np.empty((16, 4))
    u, *_ = kernels.integrate(u, model.v, H_SETTLE, 20000, model.law.code, model.law.params,
                              0.0, events, _NOTRAJ)
    u[2] = wrap_angle(u[2])
    return Settled(u.copy(), 0.0, 0, 0, 400.0, 0.0, u.copy())


def orbit_trajectory(model: GM, orb: Orbit, n_periods: int = 1, points_per_period: int = 0):
    """Sample the orbit r(s) over n_periods full periods.

    With ``points_per_period`` the samples are uniform in s; otherwise they are the nodes of
    the orbit's own shooting mesh (repeated each period, graded near r = 0 if it is).

    Returns:
        (s, traj) with traj[:, 0:3] = (x, y, theta), theta unwrapped.
    """
    if points_per_period or not isinstance(orb.N, np.ndarray):
        N = max(points_per_period, 16) if points_per_period else orb.N * (2 if orb.sym else 1)
        n = N * n_periods
        traj = np.empty((n + 1, 3))
        # the state alone (no variational equations) on a uniform RK4 mesh
        kernels.integrate(np.asarray(orb.u0, float), model.v, orb.T / N, n, model.law.code,
                          model.law.params, 0.0, _NOEVENTS, traj)
        return np.linspace(0.0, orb.T * n_periods, n + 1), traj
    per = np.concatenate([orb.N, orb.N]) / 2 if orb.sym else orb.N
    dtau = np.tile(per, n_periods) / n_periods
    traj = np.empty((dtau.size + 1, 3))
    flow(model, orb.u0, orb.T * n_periods, dtau, traj=traj)
    s = orb.T * n_periods * np.concatenate([[0.0], np.cumsum(dtau)])
    return s, traj


def name_orbit(model: GM, orb: Orbit | None, points_per_period: int = 600,
               crossings: bool = True):
    """Classify an orbit (None = straight); returns (pattern, Signature or None).

    Args:
        crossings: also count the self-intersections of the trace (reported only; the
            name does not depend on them).
    """
    from solver.gm import patterns
    if orb is None:
        return "straight", None
    # the crossings are counted on the middle one of three periods; everything else is
    # read off the first period, which is all that is integrated without them
    n = 3 if crossings else 1
    s, traj = orbit_trajectory(model, orb, n, points_per_period)
    sig = patterns.signature(s, traj, model.v, orb.T, orb.sym, n, crossings)
    return patterns.classify(sig, model.v), sig


def flow_var_generic(f, jac, u0, T: float, N: int):
    """Reference (pure numpy) version of :func:`solver.gm.kernels.flow_var` for any system.

    Integrates u' = f(u), Y' = J(u) Y over [0, T] with N classical RK4 steps, the same
    scheme the compiled kernel uses for the GM, so that the Floquet machinery can be
    checked on systems with known multipliers (tests) and the kernel against it.

    Returns:
        (u(T), Y(T)).
    """
    u = np.array(u0, float)
    n = u.size
    Y = np.eye(n)
    h = T / N

    def g(u, Y):
        return f(u), jac(u) @ Y

    for _ in range(N):
        k1u, k1Y = g(u, Y)
        k2u, k2Y = g(u + 0.5 * h * k1u, Y + 0.5 * h * k1Y)
        k3u, k3Y = g(u + 0.5 * h * k2u, Y + 0.5 * h * k2Y)
        k4u, k4Y = g(u + h * k3u, Y + h * k3Y)
        u = u + h / 6 * (k1u + 2 * k2u + 2 * k3u + k4u)
        Y = Y + h / 6 * (k1Y + 2 * k2Y + 2 * k3Y + k4Y)
    return u, Y
