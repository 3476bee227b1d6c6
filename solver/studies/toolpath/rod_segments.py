r"""What the rod laid along one move, from its records: the move's pattern, period, width and settling.

The belt scene records the contact point in the nozzle frame at every step (``t, x, y,
theta``, ...). Along a move the substrate runs against the nozzle, in the direction
:math:`\alpha(t)` = the nozzle's heading + pi (turning with it on an arc); rotated by
:math:`-\alpha(t)` the records are those of a belt moving along :math:`+\mathbf e_x` at the
move's speed (the model is isotropic in the plane), and they are analysed as the belt's
:class:`~solver.rod.scenes.belt.observers.PatternDetector` analyses its own, but afterwards:

* *section*: upward crossings of the lateral position Y through its mean (over the move's
  second half, then over the last whole periods), located on a cubic spline of the
  records (split at the contact's jumps, the events);
* *periodic*: the section state (X/R_c, Theta) of the last two crossings returns after k
  crossings within ``return_tol`` times min(1, w) (w the lateral range in R_c), the
  smallest such k (:func:`solver.gm.path.periodic_tail`), reduced as the belt's detector
  reduces it to a divisor whose returns are within 5 tolerances; the period is averaged
  over the settled part's second half (least squares over the k phases);
* *settled*: from where the envelope of the lateral offset (the signed distance from the
  tool path, positive on the nozzle's left) over a sliding window of one period stays
  within 5 % of the steady width (+ 1e-3 R_c) of the last period's
  (:func:`solver.gm.path.envelope_settle`, the GM's definition), at least one period
  before the move ends;
* *name*: the geometrical model's classifier (:mod:`solver.gm.patterns`) on the last (up
  to three) settled periods resampled at 400 points a period, lengths in R_c, arc length
  U_c t, the mirror symmetry (X, Y, Theta)(t + T/2) = (X, -Y, -Theta) tested to 20
  ``return_tol`` (the belt's rule; on arcs widened by the GM's allowance for the turning
  frame, 5 |omega| times the width, omega = d alpha/ds);
* *straight*: a contact that has stopped moving across the path: its lateral range over the
  move's last coiling period below :data:`STRAIGHT_TOL` R_c.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from solver.gm.path import SETTLE_FLOOR, SETTLE_FRACTION, StitchShape, envelope_settle, periodic_tail

#: lateral range over a coiling period (R_c) below which a move's thread is straight
STRAIGHT_TOL = 1e-3
#: points per period of the resampled orbit that is named (the belt detector's)
POINTS_PER_PERIOD = 400
#: points per coiling period of the uniform grid of the settling envelope
GRID_PER_T_C = 400
#: the GM's allowance for the turning frame in the mirror-symmetry test on arcs
ARC_SYMMETRY_OMEGA = 5.0


@dataclass
class MoveRecords:
    """One move's records in its own frame (rod units).

    Attributes:
        t: times (from the move's start to its end).
        X, Y, Theta: the contact point and the tangent's angle, rotated by -alpha(t).
        cuts: times at which the contact jumped (events), where splines are split.
        v: speed over U_c; omega: d alpha/ds in the GM's units (R_c, s = U_c t); rho: the
            arc's radius over R_c (inf on lines).
    """

    t: np.ndarray
    X: np.ndarray
    Y: np.ndarray
    Theta: np.ndarray
    cuts: np.ndarray
    v: float
    omega: float = 0.0
    rho: float = math.inf


@dataclass
class MovePattern(StitchShape):
    """What the rod laid along a move (rod units; widths in R_c).

    ``settle`` is the time from the move's start; ``signature`` the classifier's features;
    ``t_ref`` the time of the last period's reference crossing (``phase_end``'s origin).
    """

    settle: float | None = None
    phase_end: float | None = None
    periods: int = 0
    symmetric: bool | None = None
    signature: dict = field(default_factory=dict)
    heading_for: str | None = None
    note: str = ""
    t_ref: float | None = None


def move_records(c: dict, event_times, t0: float, t1: float, alpha, v: float, omega: float = 0.0,
                 rho: float = math.inf) -> MoveRecords:
    """The contact records ``c`` (arrays t, x, y, theta; nozzle frame) between t0 and t1 in the move's frame.

    ``alpha`` maps times to the direction of the substrate's velocity there.
    """
    t = np.asarray(c["t"], float)
    sel = (t >= t0 - 1e-12) & (t <= t1 + 1e-12)
    tt = t[sel]
    a = np.asarray(alpha(tt), float)
    x, y = np.asarray(c["x"], float)[sel], np.asarray(c["y"], float)[sel]
    ca, sa = np.cos(a), np.sin(a)
    th = np.unwrap(np.asarray(c["theta"], float))[sel]
    ev = np.asarray([e for e in event_times if t0 < e < t1], float)
    return MoveRecords(tt, ca * x + sa * y, -sa * x + ca * y, th - a, ev, v, omega, rho)


def _runs(m: MoveRecords):
    """Index ranges of the records between the contact's jumps (at least 4 points each)."""
    cut = np.searchsorted(m.t, m.cuts, side="right")
    edges = np.unique(np.concatenate([[0], cut, [m.t.size]]))
    return [(a, b) for a, b in zip(edges[:-1], edges[1:]) if b - a >= 4]


def splines_of(m: MoveRecords) -> list:
    """Cubic splines of (X, Y, Theta) in time, one per run between the contact's jumps: (t_first, t_last, spline)."""
    from scipy.interpolate import CubicSpline
    out = []
    for a, b in _runs(m):
        t = m.t[a:b]
        keep = np.concatenate([[True], np.diff(t) > 0])
        out.append((t[keep][0], t[keep][-1], CubicSpline(t[keep], np.column_stack([m.X, m.Y, m.Theta])[a:b][keep])))
    return out


def sample(m: MoveRecords, tt: np.ndarray, splines=None) -> np.ndarray:
    """(X, Y, Theta) at the times tt: the cubic spline of the run each lies in (linear where none)."""
    out = np.column_stack([np.interp(tt, m.t, m.X), np.interp(tt, m.t, m.Y), np.interp(tt, m.t, m.Theta)])
    for a, b, sp in splines if splines is not None else splines_of(m):
        s = (tt >= a) & (tt <= b)
        out[s] = sp(tt[s])
    return out


def crossings(m: MoveRecords, level: float, splines) -> np.ndarray:
    """Upward crossings of Y = level: rows (t, X, Theta), located on the splines."""
    from scipy.optimize import brentq
    rows = []
    for a, b, sp in splines:
        i0, i1 = np.searchsorted(m.t, [a, b])
        t = m.t[i0:i1 + 1]
        y = sp(t)[:, 1] - level
        for i in np.nonzero((y[:-1] < 0.0) & (y[1:] >= 0.0))[0]:
            tc = brentq(lambda s, sp=sp: float(sp(s)[1]) - level, t[i], t[i + 1], xtol=1e-14 * max(1.0, abs(t[i])))
            u = sp(tc)
            rows.append((tc, u[0], u[2]))
    return np.array(sorted(rows)).reshape(-1, 3)


def lateral_offset(m: MoveRecords, U: np.ndarray) -> np.ndarray:
    """The signed distance from the tool path (R_c units in, R_c units out), positive on the nozzle's left.

    In the move's frame the nozzle heads along -e_x, so its left is -e_y; on an arc the
    distance is from the path's circle, whose centre lies at rho on the side it turns to.
    """
    if not math.isfinite(m.rho):
        return -U[:, 1]
    sig = 1.0 if m.omega > 0 else -1.0
    return sig * (m.rho - np.hypot(U[:, 0], U[:, 1] + sig * m.rho))


def mirror_error(traj: np.ndarray, n: int) -> float:
    """The largest distance between the orbit half a period later and its mirror image (the belt detector's test)."""
    m_len = min(n + 1, len(traj) - n // 2)
    half, base = traj[n // 2: n // 2 + m_len], traj[:m_len]
    dth = (half[:, 2] + base[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return float(max(np.max(np.abs(half[:, 0] - base[:, 0])), np.max(np.abs(half[:, 1] + base[:, 1])),
                     np.max(np.abs(dth))))


def name_orbit(m: MoveRecords, t_end: float, T: float, n_per: int, R_c: float, U_c: float,
               return_tol: float = 1e-3, width: float = 0.0, splines=None) -> tuple[str, dict]:
    """The classifier's name of the last ``n_per`` periods before ``t_end`` and its signature.

    As :meth:`~solver.rod.scenes.belt.observers.PatternDetector.classify` names a belt's
    orbit: resampled by linear interpolation of the records (``splines`` None) at
    :data:`POINTS_PER_PERIOD` a period, the mirror symmetry to 20 ``return_tol`` (plus the
    turning frame's allowance on arcs, ``width`` in R_c).
    """
    from solver.gm import patterns

    n = POINTS_PER_PERIOD
    tt = t_end - T * n_per + np.linspace(0.0, n_per * T, n_per * n + 1)
    U = sample(m, tt, splines if splines is not None else [])
    traj = np.column_stack([U[:, 0] / R_c, U[:, 1] / R_c, U[:, 2]])
    err = mirror_error(traj, n)
    symmetric = bool(err < 20 * return_tol + ARC_SYMMETRY_OMEGA * abs(m.omega) * width)
    s = (tt - tt[0]) * U_c / R_c
    sig = patterns.signature(s, traj, m.v, T * U_c / R_c, symmetric, n_per, crossings=n_per >= 3)
    d = sig.as_dict()
    d["symmetry_error"] = err
    return patterns.classify(sig, m.v), d


def _return(c: np.ndarray, a: int, j: int) -> float:
    """The distance in (X/R_c, Theta mod 2 pi) between crossing a and the j-th before it (inf if none)."""
    b = a - j
    if b < 0:
        return math.inf
    dth = (c[a, 2] - c[b, 2] + math.pi) % (2 * math.pi) - math.pi
    return max(abs(c[a, 1] - c[b, 1]), abs(dth))


def analyse_move(m: MoveRecords, R_c: float, U_c: float, T_c: float, return_tol: float = 2e-2,
                 name_tol: float = 1e-3, t_phase: float | None = None) -> MovePattern:
    """The pattern the rod laid along a move once settled (module docstring), or ``not_settled``.

    ``phase_end`` is the stitch's phase at ``t_phase`` (default: the records' end; the move's
    end when the records stop short of it, before a blend), from the period's reference
    crossing: of the last period's upward crossings, the one farthest downstream (largest X).
    """
    if m.t.size < 8 or m.t[-1] - m.t[0] < T_c:
        return MovePattern("not_settled", False, note="too short to settle: less than a coiling period")
    t0, t1 = float(m.t[0]), float(m.t[-1])
    splines = splines_of(m)
    grid = np.linspace(t0, t1, max(64, int(GRID_PER_T_C * (t1 - t0) / T_c) + 1))
    Ug = sample(m, grid, splines)
    lat = lateral_offset(m, Ug / np.array([R_c, R_c, 1.0]))
    last = grid >= t1 - T_c
    if float(np.ptp(lat[last])) < STRAIGHT_TOL:
        mean = float(np.mean(lat[last]))
        ss = envelope_settle(grid - t0, lat, T_c, mean, mean, 0.0, STRAIGHT_TOL)
        if ss is not None and t1 - t0 - ss >= T_c:
            return MovePattern("straight", True, None, 0.0, max(mean, 0.0), max(-mean, 0.0), ss)
    half = m.t >= 0.5 * (t0 + t1)
    level = float(np.mean(m.Y[half]))
    cr = crossings(m, level, splines)

    def tail(cr):
        if cr.shape[0] < 3:
            return None
        w = float(np.ptp(lat[grid >= cr[max(0, cr.shape[0] - 13), 0]]))
        tol = return_tol * min(1.0, w)
        c = np.column_stack([cr[:, 0], cr[:, 1] / R_c, cr[:, 2]])
        k = periodic_tail(c, tol)
        # the smallest period, as the belt's detector takes it: a divisor of k whose returns over
        # the last k crossings are within 5 tolerances (a transient that makes alternate coils
        # differ returns after 2 crossings first)
        for j in range(1, k or 1):
            if k % j == 0 and all(_return(c, c.shape[0] - 1 - i, j) < 5 * tol for i in range(k)):
                return j
        return k

    k = tail(cr)
    if k is None:
        return MovePattern("not_settled", False, note=f"too short to settle: {cr.shape[0]} section crossings "
                                                       "that do not repeat yet")
    T = float(cr[-1, 0] - cr[-1 - k, 0])
    whole = int(0.5 * (t1 - t0) // T)
    if whole >= 1:
        sel = grid >= t1 - whole * T
        y, g = Ug[sel, 1], grid[sel]
        level = float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(g)) / (g[-1] - g[0]))
        cr = crossings(m, level, splines)
        k = tail(cr) or k
        T = float(cr[-1, 0] - cr[-1 - k, 0])
    one = grid >= t1 - T
    lo, hi = float(lat[one].min()), float(lat[one].max())
    ss = envelope_settle(grid - t0, lat, T, lo, hi, SETTLE_FRACTION, SETTLE_FLOOR)
    if ss is None or t1 - t0 - ss < T:
        name, _ = name_orbit(m, t1, T, 1, R_c, U_c, name_tol, hi - lo)
        return MovePattern("not_settled", False, heading_for=name,
                           note=f"too short to settle: heading for {name}")
    # the period over the settled periods of the second half of the settled part (crossing times k
    # apart, least squares over the k phases): the first settled ones still carry the transient
    n = int(np.sum(cr[:, 0] >= t0 + ss + 0.5 * (t1 - t0 - ss))) // k
    if n >= 1:
        tc = cr[cr.shape[0] - n * k:, 0].reshape(n, k) if n * k <= cr.shape[0] else cr[-k:, 0].reshape(1, k)
        if tc.shape[0] >= 2:
            j = np.arange(tc.shape[0], dtype=float) - 0.5 * (tc.shape[0] - 1)
            T = float(np.sum(j[:, None] * (tc - tc.mean(axis=0))) / (k * np.sum(j * j)))
    n_per = int(max(1, min(3, (t1 - t0 - ss) // T)))
    name, sig = name_orbit(m, t1, T, n_per, R_c, U_c, name_tol, hi - lo)
    ref = cr[-k:]
    i = int(np.argmax(ref[:, 1]))
    ph = float((((t1 if t_phase is None else t_phase) - ref[i, 0]) / T) % 1.0)
    return MovePattern(name, True, T, hi - lo, hi, -lo, ss, 0.0 if ph > 1 - 1e-9 else ph, n_per,
                       sig.get("symmetric"), sig, t_ref=float(ref[i, 0]))


def dense_trace(tr: dict, dt_max: float) -> dict:
    """The recorded trace with the contact's track refined to steps of at most ``dt_max`` (cubic splines).

    The scene records the laid thread at its time steps (about 0.02 T_c apart, 0.1 R_c of
    thread): too coarse for the largest distance of a laid curve from the path. Between the
    pieces laid at once by events (rows ``event`` = 1, kept as they are) the track is a
    smooth curve of the time it was laid; it is interpolated by a cubic spline in each such
    run (runs of fewer than 4 rows are kept as they are).

    Args:
        tr: arrays ``t_laid``, ``x``, ``y``, ``a``, ``event`` (time order).
    """
    from scipy.interpolate import CubicSpline

    t, ev = np.asarray(tr["t_laid"], float), np.asarray(tr["event"], float)
    keys = ("x", "y", "a")
    out = {k: [] for k in ("t_laid", *keys, "event")}
    brk = np.nonzero(np.diff(np.concatenate([[1.0], ev, [1.0]])) != 0)[0]
    for a, b in zip(brk[:-1], brk[1:]):
        seg = slice(a, b)
        tt = t[seg]
        if ev[a] == 0 and b - a >= 4 and np.all(np.diff(tt) > 0):
            n = np.maximum(1, np.ceil(np.diff(tt) / dt_max).astype(int))
            fine = np.concatenate([tt[i] + (tt[i + 1] - tt[i]) * np.arange(n[i]) / n[i] for i in range(tt.size - 1)]
                                  + [tt[-1:]])
            sp = CubicSpline(tt, np.column_stack([np.asarray(tr[k], float)[seg] for k in keys]))
            vals = sp(fine)
            out["t_laid"].append(fine)
            for j, k in enumerate(keys):
                out[k].append(vals[:, j])
            out["event"].append(np.zeros(fine.size))
        else:
            out["t_laid"].append(tt)
            for k in keys:
                out[k].append(np.asarray(tr[k], float)[seg])
            out["event"].append(ev[seg])
    return {k: np.concatenate(v) if v else np.zeros(0) for k, v in out.items()}
