r"""The geometrical model along a tool path: a nozzle moving over a fixed substrate.

Convention (checked in the tests). The seed's belt moves at :math:`+V\mathbf e_x` under a
fixed nozzle and the GM reads :math:`\mathbf r' = \mathbf t + v\,\mathbf e_x`: the contact
point moves with the thread's laying velocity plus the substrate's velocity *seen from the
nozzle*. A nozzle that moves with velocity :math:`\mathbf V_n(t)` over a fixed substrate
sees the substrate move at :math:`-\mathbf V_n(t)`, so in the nozzle frame (lengths in
:math:`R_c`, arc length :math:`s = U_c t`)

.. math::

    x' = \cos\theta + w_x(s), \qquad y' = \sin\theta + w_y(s), \qquad
    \theta' = \kappa\big(r, \theta - \operatorname{atan2}(y, x)\big),
    \qquad \mathbf w = -\mathbf V_n/U_c .

The curvature law depends on :math:`\phi = \theta - \psi` and :math:`r` only, both
invariant under rotations, so the model is isotropic: if :math:`(\mathbf r, \theta)(s)`
solves the belt problem at :math:`\mathbf w = v\mathbf e_x`, then
:math:`(R_\alpha\mathbf r, \theta + \alpha)(s)` solves it at
:math:`\mathbf w = v(\cos\alpha, \sin\alpha)`. A straight move along the direction
:math:`\beta` at speed :math:`V` is therefore the belt at :math:`v = V/U_c` rotated by
:math:`\alpha = \beta + \pi` (the substrate runs against the nozzle): a move along
:math:`+\mathbf e_x` is the belt turned half a turn.

The trace. A point of thread laid at time :math:`s` stays where it was laid on the
substrate (no slip), at :math:`\mathbf q(s) = \mathbf P(s) + \mathbf r(s)` in the
substrate frame, where :math:`\mathbf P(s) = \mathbf P_0 - \int_0^s \mathbf w\,ds'` is the
nozzle's position (the tool path). For the belt (:math:`\mathbf w = v\mathbf e_x`,
:math:`\mathbf P = -v s\,\mathbf e_x`) this is the seed's
:math:`\mathbf q(s, t) = \mathbf r(s) + v(t - s)\mathbf e_x` shifted by :math:`-v t\,\mathbf e_x`.

A path is a list of *legs* (one per G-code move, :class:`Leg`): an arc length, a speed
:math:`v_0 + a\,\tau` and a direction of the substrate's velocity
:math:`\alpha_0 + \omega\tau` (:math:`\tau` the arc length since the leg's start): a line
has :math:`\omega = 0`, an arc of radius :math:`\rho` has :math:`\omega = \pm v/\rho`; a ramp
(the speed changing along a line) has :math:`a \neq 0`. Corners are jumps of the direction
between legs, speed changes jumps of :math:`v_0`. A leg laid at another fall height has
other :math:`R_c, U_c`: its ``scale`` = :math:`R_c^{\rm old}/R_c^{\rm new}` rescales the
state at its start (the contact point's offset in metres is continuous).

Integration: classical RK4 with a fixed step per leg (the largest step not above ``h``
that divides the leg), every leg in one compiled call (:func:`path_flow`), the substrate
velocity evaluated at each stage's own time (arcs rotate continuously within a step).

Per leg (:func:`classify_leg`): the settled part, its pattern, period, width and the
distance it took to settle, in the leg's own frame (rotated so that the substrate moves
along :math:`+\mathbf e_x`, co-rotating on arcs), named with :mod:`solver.gm.patterns` as
``gm_orbit`` names orbits.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from solver.errors import SolveError
from solver.gm import kernels
from solver.gm.curvature import CurvatureLaw, seed_law
from solver.gm.jit import JIT as _JIT
from solver.gm.kernels import _curv, _turn

TWO_PI = 2.0 * math.pi

#: the settled part starts where the envelope of the lateral offset stays within this
#: fraction of the steady width (plus :data:`SETTLE_FLOOR` R_c, for patterns without width)
SETTLE_FRACTION = 0.05
SETTLE_FLOOR = 1e-3
#: on an arc, a stitch of winding 0 is named as a symmetric one when the largest distance
#: between its state half a period later and the mirror image of its state now is below
#: (ARC_SYMMETRY + ARC_SYMMETRY_OMEGA |omega|) times its width: the rotation of the frame
#: breaks the mirror symmetry, by about 2.6 |omega| width for alternating loops at v = 0.45
#: and 3.0 |omega| width for meanders at v = 0.8 (rho = 5 to 40 R_c), while the asymmetric
#: stitches have defects of the order of their width
ARC_SYMMETRY = 0.05
ARC_SYMMETRY_OMEGA = 5.0


# -- the compiled integrator ----------------------------------------------------------------------

@njit(**_JIT)
def _rhs_w(u, c, s, wx, wy, code, kp, f):
    """f(u) for the substrate velocity (wx, wy), with c, s = cos, sin of u[2]."""
    k = _curv(code, kp, u[0], u[1], u[2], c, s)[0]
    f[0] = c + wx
    f[1] = s + wy
    f[2] = k


@njit(**_JIT)
def _w_at(v0, acc, a0, om, ca0, sa0, tau):
    """Substrate velocity of a leg at its arc length tau (lines: cos, sin of a0 given, exact)."""
    v = v0 + acc * tau
    if om == 0.0:
        return v * ca0, v * sa0
    a = a0 + om * tau
    return v * math.cos(a), v * math.sin(a)


@njit(**_JIT)
def path_flow(u0, n, hs, v0, acc, a0, om, scale, code, kp, traj):
    """Integrate the GM along legs j = 0..m-1 (n[j] RK4 steps of size hs[j]).

    At the start of leg j the position is multiplied by scale[j] (a new height's units).
    traj has sum(n) + 1 rows: row 0 is u0 (in leg 0's units), then one row per step, each
    in the units of the leg that step belongs to. Returns the final state.
    """
    u = u0.copy()
    k1, k2, k3, k4, w = np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3)    # RK4 stages, stage state
    traj[0, 0] = u[0]
    traj[0, 1] = u[1]
    traj[0, 2] = u[2]
    row = 0
    for j in range(n.size):
        u[0] *= scale[j]
        u[1] *= scale[j]
        h = hs[j]
        ca0 = math.cos(a0[j])
        sa0 = math.sin(a0[j])
        for i in range(n[j]):
            tau = i * h
            wx1, wy1 = _w_at(v0[j], acc[j], a0[j], om[j], ca0, sa0, tau)
            wx2, wy2 = _w_at(v0[j], acc[j], a0[j], om[j], ca0, sa0, tau + 0.5 * h)
            wx4, wy4 = _w_at(v0[j], acc[j], a0[j], om[j], ca0, sa0, tau + h)
            th = u[2]
            c = math.cos(th)
            s = math.sin(th)
            _rhs_w(u, c, s, wx1, wy1, code, kp, k1)
            for q in range(3):
                w[q] = u[q] + 0.5 * h * k1[q]
            c2, s2 = _turn(c, s, th, 0.5 * h * k1[2])
            _rhs_w(w, c2, s2, wx2, wy2, code, kp, k2)
            for q in range(3):
                w[q] = u[q] + 0.5 * h * k2[q]
            c2, s2 = _turn(c, s, th, 0.5 * h * k2[2])
            _rhs_w(w, c2, s2, wx2, wy2, code, kp, k3)
            for q in range(3):
                w[q] = u[q] + h * k3[q]
            c2, s2 = _turn(c, s, th, h * k3[2])
            _rhs_w(w, c2, s2, wx4, wy4, code, kp, k4)
            for q in range(3):
                u[q] += h / 6.0 * (k1[q] + 2.0 * k2[q] + 2.0 * k3[q] + k4[q])
            row += 1
            traj[row, 0] = u[0]
            traj[row, 1] = u[1]
            traj[row, 2] = u[2]
    return u


@njit(**_JIT)
def path_rhs(traj, tau, v0, acc, a0, om, code, kp, out):
    """The right-hand side at stored states (row i at arc length tau[i] of one leg)."""
    ca0 = math.cos(a0)
    sa0 = math.sin(a0)
    f = np.empty(3)
    for i in range(traj.shape[0]):
        wx, wy = _w_at(v0, acc, a0, om, ca0, sa0, tau[i])
        _rhs_w(traj[i], math.cos(traj[i, 2]), math.sin(traj[i, 2]), wx, wy, code, kp, f)
        out[i, 0] = f[0]
        out[i, 1] = f[1]
        out[i, 2] = f[2]


# -- legs and trajectories ------------------------------------------------------------------------

@dataclass(frozen=True)
class Leg:
    """One stretch of a path in the GM's units (lengths R_c, arc length s = U_c t).

    Attributes:
        length: arc length of the leg (duration times U_c, units R_c).
        v: speed over U_c at the leg's start (v0).
        alpha: direction of the substrate's velocity in the nozzle frame at the start
            (the nozzle's heading plus pi), rad.
        omega: its rate of turn d alpha/ds (0 on lines; +-v/rho on arcs: + counter-clockwise).
        accel: d v/ds (0 but on ramps).
        scale: R_c of the previous leg over this leg's (1 at the same height).
    """

    length: float
    v: float
    alpha: float
    omega: float = 0.0
    accel: float = 0.0
    scale: float = 1.0

    @property
    def rho(self) -> float:
        """Radius of curvature of the tool path (inf on lines), units R_c."""
        return math.inf if self.omega == 0.0 else abs(self.v / self.omega)

    def v_end(self) -> float:
        """Speed over U_c at the leg's end."""
        return self.v + self.accel * self.length

    def alpha_at(self, tau):
        """Direction of the substrate's velocity at arc length tau of the leg."""
        return self.alpha + self.omega * np.asarray(tau, float)

    def heading_at(self, tau):
        """The nozzle's heading (direction of its velocity over the substrate)."""
        return self.alpha_at(tau) + math.pi


@dataclass
class PathTrajectory:
    """The GM integrated along legs.

    Attributes:
        legs: the legs.
        s: arc length at each row (from the path's start, summed over legs in each leg's units).
        u: (n, 3) states (x, y, theta) in the nozzle frame, each row in its leg's units.
        leg: leg index of each row (row 0, the start, belongs to leg 0; the last row of a
            leg is its end state, the first row of the next leg is after its first step).
        bounds: row index at which each leg starts (the row before its first step) and
            the last row (m + 1 entries).
        nozzle: (n, 2) the nozzle's position P(s) on the substrate, each row in its leg's
            units like ``u`` (at a change of height the whole path so far is rescaled; the
            SI layer computes it from the moves' geometry instead).
        h: the RK4 step asked for.
    """

    legs: list
    s: np.ndarray
    u: np.ndarray
    leg: np.ndarray
    bounds: np.ndarray
    nozzle: np.ndarray
    h: float

    def rows(self, j: int) -> slice:
        """Rows of leg j, from its start state (the previous leg's end) to its end state."""
        return slice(int(self.bounds[j]), int(self.bounds[j + 1]) + 1)

    def tau(self, j: int) -> np.ndarray:
        """Arc length since the start of leg j at its rows."""
        r = self.rows(j)
        return self.s[r] - self.s[r.start]

    def trace(self) -> np.ndarray:
        """The laid thread on the substrate, q = P + r (rows; same-height paths only)."""
        return self.nozzle + self.u[:, :2]


def coil_start(alpha: float = 0.0, perturbation: float = 0.05, sense: int = 1) -> np.ndarray:
    """The steady coil (v = 0 circle r = 1) at the path's start, as ``gm_orbit`` starts.

    In the frame of the first leg (substrate velocity along ``alpha``) this is
    :data:`solver.gm.analysis.START` = (1, perturbation, pi/2) for ``sense`` = +1 (a
    counter-clockwise coil), rotated by ``alpha``; ``sense`` = -1 is its mirror image.
    """
    x, y, th = 1.0, sense * perturbation, sense * math.pi / 2
    ca, sa = math.cos(alpha), math.sin(alpha)
    return np.array([ca * x - sa * y, sa * x + ca * y, th + alpha])


def steps_of(length: float, h: float) -> int:
    """RK4 steps for a leg: the fewest steps of at most h (at least one)."""
    return max(1, int(math.ceil(length / h - 1e-9)))


def integrate_path(legs, law: CurvatureLaw | None = None, h: float = 0.01, u0=None) -> PathTrajectory:
    """Integrate the GM along ``legs`` from ``u0`` (default: the coil of :func:`coil_start`).

    Args:
        legs: a sequence of :class:`Leg`.
        law: the curvature law (default: the seed's).
        h: largest RK4 step (arc length, R_c).
        u0: start state (x, y, theta) in leg 0's units.
    """
    law = law or seed_law()
    legs = list(legs)
    if not legs:
        raise ValueError("a path needs at least one leg")
    u0 = coil_start(legs[0].alpha) if u0 is None else np.asarray(u0, float)
    n = np.array([steps_of(g.length, h) for g in legs], dtype=np.int64)
    hs = np.array([g.length / k for g, k in zip(legs, n)])
    cols = [np.array([getattr(g, a) for g in legs], float) for a in ("v", "accel", "alpha", "omega", "scale")]
    traj = np.empty((int(n.sum()) + 1, 3))
    path_flow(np.ascontiguousarray(u0, float), n, hs, *cols, law.code, law.params, traj)
    bounds = np.concatenate([[0], np.cumsum(n)]).astype(np.int64)
    leg = np.zeros(traj.shape[0], dtype=np.int64)
    s = np.zeros(traj.shape[0])
    nozzle = np.zeros((traj.shape[0], 2))
    s0, P = 0.0, np.zeros(2)
    for j, g in enumerate(legs):
        r = slice(int(bounds[j]) + 1, int(bounds[j + 1]) + 1)
        tau = hs[j] * np.arange(1, n[j] + 1)
        leg[r] = j
        s[r] = s0 + tau
        P = P * g.scale
        nozzle[r] = P + leg_displacement(g, tau)
        s0 += g.length
        P = nozzle[r.stop - 1].copy()
    return PathTrajectory(legs, s, traj, leg, bounds, nozzle, h)


def leg_displacement(g: Leg, tau) -> np.ndarray:
    """The nozzle's displacement -int_0^tau w ds over the leg (rows (dx, dy)), exact."""
    tau = np.asarray(tau, float)
    if g.omega == 0.0:
        d = g.v * tau + 0.5 * g.accel * tau * tau
        return -np.column_stack([d * math.cos(g.alpha), d * math.sin(g.alpha)])
    if g.accel != 0.0:
        raise ValueError("a leg turns at constant speed only (an arc with a ramp is not a path element)")
    a = g.alpha + g.omega * tau
    k = g.v / g.omega
    return -k * np.column_stack([np.sin(a) - math.sin(g.alpha), -(np.cos(a) - math.cos(g.alpha))])


# -- the leg's own frame ----------------------------------------------------------------------------

def leg_frame(tr: PathTrajectory, j: int):
    """States of leg j in its own frame: rotated by -alpha(tau) (co-rotating on arcs).

    In that frame the substrate moves along +e_x at speed v, as the seed's belt.

    Returns:
        (tau, U) with U[:, 0:3] = (X, Y, Theta), Theta unwrapped as integrated.
    """
    g = tr.legs[j]
    r = tr.rows(j)
    tau = tr.tau(j)
    u = tr.u[r].copy()
    if j > 0:
        # the first row is the previous leg's end: in this leg's units
        u[0, :2] *= g.scale
    a = g.alpha_at(tau)
    ca, sa = np.cos(a), np.sin(a)
    U = np.empty_like(u)
    U[:, 0] = ca * u[:, 0] + sa * u[:, 1]
    U[:, 1] = -sa * u[:, 0] + ca * u[:, 1]
    U[:, 2] = u[:, 2] - a
    return tau, U


def lateral_offset(g: Leg, U: np.ndarray) -> np.ndarray:
    """Signed distance of the laid thread from the tool path, to the left of the nozzle's heading.

    In the leg frame the nozzle heads along -e_x, so its left is -e_y; on an arc the
    distance is taken from the path's circle, whose centre lies at rho on the side the
    path turns to (left for omega > 0).
    """
    if g.omega == 0.0:
        return -U[:, 1]
    rho = g.rho
    sig = 1.0 if g.omega > 0 else -1.0
    # centre in the leg frame: at distance rho on the nozzle's left (-e_y) when turning left
    cy = -sig * rho
    d = np.hypot(U[:, 0], U[:, 1] - cy)
    return sig * (rho - d)


# -- settling, period and pattern of a leg --------------------------------------------------------

@dataclass
class StitchShape:
    """A laid stitch: its pattern, whether it settled, its period and its widths (the model's units).

    ``width`` is the full lateral extent, ``edge_left`` and ``edge_right`` the largest
    distances of the laid thread from the path on the nozzle's left and right.
    """

    pattern: str
    settled: bool
    T: float | None = None
    width: float | None = None
    edge_left: float | None = None
    edge_right: float | None = None


@dataclass
class LegPattern(StitchShape):
    """What a leg lays, in the leg's units (R_c, arc length).

    Attributes:
        pattern: the name (:mod:`solver.gm.patterns`), or ``not_settled``.
        settled: the leg reached a periodic state at least one period before its end.
        T: period in arc length (None unless settled).
        width: extent of the laid thread across the path (max minus min lateral offset).
        edge_left, edge_right: largest distance of the steady laid thread from the path on
            the nozzle's left and right.
        s_settle: arc length from the leg's start until the envelope of the lateral offset
            stays within the settling tolerance of the steady one (None if it never does).
        method: ``gm_orbit`` (the GM's own periodic orbit, refined by Newton shooting:
            lines at constant speed) or ``trajectory`` (the leg's last period: arcs).
        heading_for: for a leg that did not settle, the pattern it was approaching, if known.
        note: why a leg is not settled, or other remarks.
        signature: the pattern's features (dict), None if not settled.
    """

    s_settle: float | None = None
    method: str = ""
    heading_for: str | None = None
    note: str = ""
    signature: dict | None = None
    symmetric: bool | None = None
    phase_end: float | None = None
    crossings_per_period: int | None = None


@dataclass
class OrbitCache:
    """Refined belt orbits by v, shared by the legs of a path (and between paths)."""

    law: CurvatureLaw
    h: float = 0.01
    orbits: dict = field(default_factory=dict)

    def near(self, v: float, u: np.ndarray, T: float, tol: float = 0.05):
        """A cached orbit at v of period ~T passing within tol of the state u (leg frame)."""
        for rec in self.orbits.get(v, []):
            if abs(rec["T"] - T) > 1e-3 * rec["T"]:
                continue
            d = rec["samples"] - u
            d[:, 2] = (d[:, 2] + math.pi) % TWO_PI - math.pi
            if float(np.min(np.max(np.abs(d), axis=1))) < tol:
                return rec
        return None

    def refine(self, v: float, u: np.ndarray, T: float, w: int):
        """The belt orbit at v through (or near) u: Newton shooting from (u, T, w), cached.

        Raises:
            SolveError: Newton failed, or the orbit found does not attract.
        """
        from solver.gm.model import GM
        from solver.gm.orbits import detect_symmetry, name_orbit, orbit_trajectory, refine

        model = GM(v, self.law)
        orb = refine(model, u, T, False, w, h=self.h)
        orb = _minimal(model, orb, self.h)
        if orb.winding == 0:
            so = detect_symmetry(model, orb, self.h)
            if so is not None:
                orb = so
        pattern, sig = name_orbit(model, orb, crossings=False)
        _, one = orbit_trajectory(model, orb, 1, points_per_period=4000)
        rec = dict(orbit=orb, pattern=pattern, signature=sig.as_dict(), T=float(orb.T), stable=orb.stable,
                   width=_peak(one[:-1, 1]) + _peak(-one[:-1, 1]), edge_left=_peak(-one[:-1, 1]),
                   edge_right=_peak(one[:-1, 1]), samples=_wrap(one[:-1]), lateral=-one[:-1, 1])
        self.orbits.setdefault(v, []).append(rec)
        return rec


def _minimal(model, orb, h: float):
    """The orbit traversed once: if it closes after T/j already (the guess spanned j periods), refined there.

    A slowly settling stitch whose transient turns by about 1/j of a turn per period can
    repeat its section crossings every j periods to the tolerance before it repeats them
    every period; Newton then converges to the orbit run j times.
    """
    from solver.gm.orbits import _NOEVENTS, refine

    for j in range(2, 7):
        if orb.m % j:
            continue
        n = max(64, int(math.ceil(orb.T / j / h)))
        out = np.empty((n + 1, 3))
        kernels.integrate(np.asarray(orb.u0, float), model.v, orb.T / j / n, n, model.law.code, model.law.params,
                          0.0, _NOEVENTS, out)
        d = out[-1] - orb.u0
        d[2] -= TWO_PI * orb.m / j
        if np.max(np.abs(d)) < 1e-5:
            return _minimal(model, refine(model, orb.u0, orb.T / j, False, orb.m // j, h=h), h)
    return orb


def _wrap(u):
    u = np.array(u, float)
    u[:, 2] = (u[:, 2] + math.pi) % TWO_PI - math.pi
    return u


def _peak(z: np.ndarray) -> float:
    """The maximum of a periodic sampled signal, refined by the parabola through its neighbours."""
    i = int(np.argmax(z))
    a, b, c = z[i - 1], z[i], z[(i + 1) % z.size]
    den = a - 2 * b + c
    return float(b if den == 0 else b - 0.125 * (c - a) ** 2 / den)


def crossings(tau, U, F, level: float):
    """Upward crossings of Y = level located on the cubic Hermite interpolant of each step.

    Args:
        tau: arc lengths of the rows.
        U: states in the leg frame (X, Y, Theta).
        F: their derivatives d/dtau in the leg frame.
        level: the section.

    Returns:
        (n, 3) rows (tau, X, Theta) at the crossings (X and Theta linearly interpolated).
    """
    y = U[:, 1] - level
    idx = np.nonzero((y[:-1] < 0.0) & (y[1:] >= 0.0))[0]
    out = np.empty((idx.size, 3))
    for k, i in enumerate(idx):
        h = tau[i + 1] - tau[i]
        y0, y1, d0, d1 = y[i], y[i + 1], h * F[i, 1], h * F[i + 1, 1]
        t = y0 / (y0 - y1)
        for _ in range(8):
            t2, t3 = t * t, t * t * t
            g = (2 * t3 - 3 * t2 + 1) * y0 + (t3 - 2 * t2 + t) * d0 + (-2 * t3 + 3 * t2) * y1 + (t3 - t2) * d1
            dg = (6 * t2 - 6 * t) * (y0 - y1) + (3 * t2 - 4 * t + 1) * d0 + (3 * t2 - 2 * t) * d1
            if dg == 0.0:
                break
            dt = g / dg
            t = min(max(t - dt, 0.0), 1.0)
            if abs(dt) < 1e-15:
                break
        out[k, 0] = tau[i] + t * h
        out[k, 1] = U[i, 0] + t * (U[i + 1, 0] - U[i, 0])
        out[k, 2] = U[i, 2] + t * (U[i + 1, 2] - U[i, 2])
    return out


def leg_derivatives(tr: PathTrajectory, j: int, tau, U, law: CurvatureLaw) -> np.ndarray:
    """d(X, Y, Theta)/dtau of leg j in its own frame, from the model's right-hand side."""
    g = tr.legs[j]
    r = tr.rows(j)
    u = tr.u[r].copy()
    if j > 0:
        u[0, :2] *= g.scale
    f = np.empty_like(u)
    path_rhs(np.ascontiguousarray(u), np.ascontiguousarray(tau), g.v, g.accel, g.alpha, g.omega,
             law.code, law.params, f)
    a = g.alpha_at(tau)
    ca, sa = np.cos(a), np.sin(a)
    F = np.empty_like(f)
    # rotating frame: X' = R(-a) r' - omega J^T ... written out: d/dtau of (R(-a) r)
    F[:, 0] = ca * f[:, 0] + sa * f[:, 1] + g.omega * U[:, 1]
    F[:, 1] = -sa * f[:, 0] + ca * f[:, 1] - g.omega * U[:, 0]
    F[:, 2] = f[:, 2] - g.omega
    return F


def section_crossings(tau, U, F, tol: float):
    """Upward crossings of the leg's mean lateral position, and the crossings per period.

    The mean is first taken over the second half of the leg; once the crossings repeat
    (every k, giving a period T), it is taken again over the last whole periods (as many as
    fit in half the leg), so that the section does not depend on where the leg ends, and
    the crossings are located again.

    Returns:
        (level, crossings (n, 3) as :func:`crossings`, k or None).
    """
    half = tau >= 0.5 * tau[-1]
    level = float(np.mean(U[half, 1])) if np.any(half) else 0.0
    cr = crossings(tau, U, F, level)
    k = periodic_tail(cr, tol)
    if k is None:
        return level, cr, None
    T = float(cr[-1, 0] - cr[-1 - k, 0])
    m = int(0.5 * (tau[-1] - tau[0]) // T)
    if m >= 1:
        sel = tau >= tau[-1] - m * T
        y, t = U[sel, 1], tau[sel]
        level = float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)) / (t[-1] - t[0]))
        cr = crossings(tau, U, F, level)
        k = periodic_tail(cr, tol)
    return level, cr, k


def periodic_tail(cr: np.ndarray, tol: float = 1e-3, max_cross: int = 12):
    """The smallest number k of crossings after which the last crossings repeat (or None).

    The last crossing is compared with the k-th before it and the one before the last with
    the (k+1)-th before that, in (X, Theta mod 2 pi), as :func:`solver.gm.orbits.settle` does.
    """
    n = cr.shape[0]
    for k in range(1, max_cross + 1):
        if n < k + 2:
            return None
        ok = True
        for a in (n - 1, n - 2):
            b = a - k
            dth = (cr[a, 2] - cr[b, 2] + math.pi) % TWO_PI - math.pi
            if max(abs(cr[a, 1] - cr[b, 1]), abs(dth)) > tol:
                ok = False
                break
        if ok:
            return k
    return None


def envelope_settle(tau, lat, T: float, lo: float, hi: float, fraction: float = SETTLE_FRACTION,
                    floor: float = SETTLE_FLOOR) -> float | None:
    """Where the envelope of ``lat`` over a sliding window of one period settles.

    The envelope at tau is (min, max) of lat over [tau, tau + T]. It is settled from the
    first window start after which every window has its min within tol of ``lo`` and its
    max within tol of ``hi`` (tol = fraction (hi - lo) + floor).

    Returns:
        that tau (from the leg's start), or None when the last full window is not settled.
    """
    n = tau.size
    if n < 2 or tau[-1] - tau[0] < T:
        return None
    tol = fraction * (hi - lo) + floor
    hstep = tau[1] - tau[0]
    m = max(1, int(round(T / hstep)))
    if m >= n:
        return None
    from scipy.ndimage import maximum_filter1d, minimum_filter1d
    # the window [j, j + m] is scipy's centred window of size m + 1 at j + (m + 1) // 2 (O(n) whatever m)
    c = (m + 1) // 2
    wmax = maximum_filter1d(lat, m + 1, mode="nearest")[c:c + n - m]
    wmin = minimum_filter1d(lat, m + 1, mode="nearest")[c:c + n - m]
    bad = (np.abs(wmax - hi) > tol) | (np.abs(wmin - lo) > tol)
    if bad[-1]:
        return None
    last_bad = np.nonzero(bad)[0]
    i = 0 if last_bad.size == 0 else int(last_bad[-1]) + 1
    return float(tau[i] - tau[0])


def classify_leg(tr: PathTrajectory, j: int, law: CurvatureLaw, cache: OrbitCache | None = None,
                 fraction: float = SETTLE_FRACTION, tol_orbit: float = 2e-2,
                 tol_trajectory: float = 5e-3) -> LegPattern:
    """What leg j lays once settled: pattern, period, width, edges, settling distance.

    Lines at constant speed: the leg's last crossings give a guess that Newton shooting
    refines into the belt's periodic orbit at v (cached), whose pattern, period and width
    are the GM's own (those of ``gm_orbit``). Other legs (arcs, ramps): the leg's last
    period, named from its features; on arcs the rotation breaks the mirror symmetry by
    O(v/rho), so a leg of winding 0 counts as symmetric when its half-period mirror defect
    is below (:data:`ARC_SYMMETRY` + :data:`ARC_SYMMETRY_OMEGA` |omega|) times its width.
    A leg is settled when the envelope of its lateral offset has stayed within ``fraction``
    of the steady one for at least one full period before its end. The steady one is the
    refined orbit's (lines: the leg's last crossings need only repeat to ``tol_orbit`` to
    give Newton its guess) or the leg's last period (which must then repeat to
    ``tol_trajectory``).
    """
    from solver.gm import patterns

    g = tr.legs[j]
    tau, U = leg_frame(tr, j)
    if g.v_end() >= 1.0 or g.v >= 1.0:
        return LegPattern("straight", True, None, 0.0, 0.0, 0.0, None, "v>=1",
                          note="V >= U_c: the GM has no periodic orbit; the thread is dragged straight behind "
                               "the nozzle")
    F = leg_derivatives(tr, j, tau, U, law)
    by_orbit = g.omega == 0.0 and g.accel == 0.0 and cache is not None
    level, cr, k = section_crossings(tau, U, F, tol_orbit if by_orbit else tol_trajectory)
    lat = lateral_offset(g, U)
    if k is None:
        return LegPattern("not_settled", False, note=_short_note(tau[-1], cr))
    T_est = float(cr[-1, 0] - cr[-1 - k, 0])
    wnd = int(round((cr[-1, 2] - cr[-1 - k, 2]) / TWO_PI))
    if by_orbit:
        # theta taken into [-pi, pi): the state is the same, and the shooting residual
        # u(T) - u0 - 2 pi w keeps its digits (an angle grown to 1e5 rad along a path would
        # leave Newton a round-off floor of 1e-11 in it)
        u_c = _wrap(np.array([[cr[-1, 1], level, cr[-1, 2]]]))[0]
        rec = cache.near(g.v, u_c, T_est)
        if rec is None:
            try:
                rec = cache.refine(g.v, u_c, T_est, wnd)
            except SolveError as e:
                return LegPattern("not_settled", False, note=f"no periodic orbit found from the leg's end: {e}")
        lo, hi = -rec["edge_right"], rec["edge_left"]
        ss = envelope_settle(tau, lat, rec["T"], lo, hi, fraction)
        if ss is None or tau[-1] - ss < rec["T"]:
            return LegPattern("not_settled", False, heading_for=rec["pattern"],
                              note=f"too short to settle: {_len(tau[-1])} laid, heading for {rec['pattern']}")
        return LegPattern(rec["pattern"], True, rec["T"], rec["width"], rec["edge_left"], rec["edge_right"], ss,
                          "gm_orbit", signature=rec["signature"], symmetric=bool(rec["orbit"].sym),
                          phase_end=_phase(tau[-1], cr, rec["T"], k), crossings_per_period=k)
    # the leg's own last period
    T = T_est
    i1 = tau.size - 1
    i0 = int(np.searchsorted(tau, tau[-1] - T))
    one = np.ascontiguousarray(U[i0:i1 + 1])
    lat1 = lat[i0:i1 + 1]
    lo, hi = float(lat1.min()), float(lat1.max())
    ss = envelope_settle(tau, lat, T, lo, hi, fraction)
    if ss is None or tau[-1] - ss < T:
        return LegPattern("not_settled", False, note=f"too short to settle: {_len(tau[-1])} laid")
    wid = hi - lo
    w_, amp, loops, osc, rmin = patterns._period_features(one, one.shape[0] - 1)
    sym = w_ == 0 and _mirror_defect(tau, U, T) < (ARC_SYMMETRY + ARC_SYMMETRY_OMEGA * abs(g.omega)) * max(wid, 1e-3)
    sig = patterns.Signature(int(w_), bool(sym), int(loops), int(osc), float(amp), 0, float(rmin))
    name = patterns.classify(sig, g.v)
    return LegPattern(name, True, T, wid, hi, -lo, ss, "trajectory", signature=sig.as_dict(), symmetric=bool(sym),
                      phase_end=_phase(tau[-1], cr, T, k), crossings_per_period=k)


def _phase(tau_end: float, cr, T: float, k: int) -> float:
    """Fraction of the period elapsed at the leg's end, from the period's reference crossing.

    The reference is, of the last k upward crossings of the mean lateral position (one
    period's worth), the one farthest downstream (largest X): a point of the orbit that does
    not depend on where the leg ends.
    """
    last = cr[-k:]
    i = int(np.argmax(last[:, 1]))
    ph = float(((tau_end - last[i, 0]) / T) % 1.0)
    return 0.0 if ph > 1.0 - 1e-9 else ph


def _mirror_defect(tau, U, T: float) -> float:
    """Largest distance between the state half a period later and the mirror image (X, -Y) of the state now."""
    i1 = tau.size - 1
    i0 = int(np.searchsorted(tau, tau[-1] - T))
    ih = int(np.searchsorted(tau, tau[-1] - 0.5 * T))
    n = min(i1 - ih, ih - i0)
    a = U[i0:i0 + n]
    b = U[ih:ih + n]
    return float(max(np.max(np.abs(b[:, 0] - a[:, 0])), np.max(np.abs(b[:, 1] + a[:, 1]))))


def _len(x: float) -> str:
    return f"{x:.4g} R_c of thread"


def _short_note(length: float, cr) -> str:
    if cr.shape[0] < 3:
        return f"too short to settle: {_len(length)} laid, fewer than three oscillations"
    return f"too short to settle: {_len(length)} laid, the oscillations do not repeat yet"
