r"""From a nozzle and a belt in SI units to the stitch it lays: prediction and design (issue 12).

The chain, for a Newtonian fluid of kinematic viscosity :math:`\nu` under gravity :math:`g`,
fed at the flow rate :math:`Q` from a nozzle of radius :math:`a_0` at the height :math:`H^*`
above a belt moving at :math:`V^*`:

1. SI to dimensionless (physics notes, section 1; :mod:`solver.framework.units`): lengths in
   :math:`\ell = (\nu^2/g)^{1/3}`, times in :math:`\tau = (\nu/g^2)^{1/3}`,
   :math:`H = H^*/\ell`, :math:`V = V^*\tau/\ell`.
2. Steady coiling on a fixed plate, by the FE rod (:mod:`solver.rod.scenes.steady`; quasi-static,
   glued contact): :math:`U_c, R_c, \Omega_c` at one height, or :math:`U_c(H)` over a grid of
   heights by natural continuation (:func:`coil_curve`).
3. The geometrical model (seed eqs. 4-6, :mod:`solver.gm`) at :math:`v = V/U_c`. Its lengths
   are in :math:`R_c` and its arc length is :math:`s = U_c t`. The orbit a belt reaches when
   it *speeds up* is the up-sweep's: a quasi-static sweep on a grid of v
   (:class:`GMTable`), whose last orbit at or below v is carried to v itself
   (:meth:`GMTable.orbit_at`). The down sweep and a multi-start search give the other
   attracting orbits at v (hysteresis, coexisting patterns).
4. Back to SI: an orbit of period :math:`T` (arc length, units :math:`R_c`) and lateral extent
   :math:`w` (:math:`\max y - \min y`, units :math:`R_c`) lays a stitch of period
   :math:`T R_c/U_c\,\tau`, wavelength :math:`V^*\times` period :math:`= v T R_c\,\ell` and
   width :math:`w R_c\,\ell` (:func:`stitch_si`). At :math:`v = 0` the coil is laid in place
   (wavelength 0, width :math:`2R_c`); for :math:`v \ge 1` the thread is dragged straight
   (no period, width 0): the GM has the straight pattern at :math:`v = 1` only.

Thin ice: each prediction carries the criteria below, their values and a warning when one
is crossed (:func:`thin_ice`). The thresholds come from the FE comparisons tabulated at
the end of this docstring.

* Inertia (the seed's model and the GM are quasi-static). Criterion: the ratio of the
  inertial force to the viscous bending force in the coil, per unit volume
  :math:`(U_c^2/R_c) / (\nu a_c^2 U_c/R_c^4) = U_c R_c^3/(\nu a_c^2)` (viscous against
  inertial coiling). It orders the measured changes better than the
  Froude number :math:`U_c^2/(g R_c)` does. Above 5e-3 the inertial coil's :math:`R_c`
  differs by a few %. ``stitch`` also solves the coil with inertia at that one height and
  reports the change of :math:`U_c, R_c, \Omega_c` and the stitch predicted with the
  inertial scales; more than 2 % is a warning (a stitch's wavelength scales with
  :math:`R_c`).
* Surface tension (the GM's curvature law was fitted without it). Criterion: the inverse
  capillary number at the contact, :math:`\gamma/(\rho\nu U_c)`; above 1e-3 the coil
  changes by a few %. With :math:`\gamma` given, the FE includes the term and ``stitch``
  reports the change against the same thread without it; without :math:`\gamma`, the
  surface tension at which the criterion reaches 1e-3 is reported.
* Nozzle too close: below some height no steady coil exists. Going down in H the FE coil
  shrinks until its branch folds back, and just before the fold its radius falls below
  the thread's: a coil with :math:`R_c < a_c` counts as none (:func:`coil_exists`).
  ``stitch`` then stops with an error (exit 2 naming ``--H-si``); ``stitch_map`` marks
  those heights ``no_coil``. A coil only a few thread radii wide, :math:`R_c/a_c < 2`, is a
  warning: the slender-thread description of both the FE and the GM is rough there.
* The geometrical model alone: its curvature law was fitted at :math:`H = 0.6`,
  :math:`0 < V/U_c < 0.4` (translated coiling, seed Fig. 4); every prediction says where it
  stands from there. Near :math:`v = 1` the FE rod's onset of meandering lies at
  :math:`V_c/U_c = 0.968..0.990` (``meander_onset``, 0.5 <= H <= 1.4), not at the GM's 1.
* Several attracting patterns: past the alternating loops' fold (v = 0.555) both the
  W-pattern and the meanders attract, and which one a speeding-up belt reaches depends on
  how it speeds up (the up sweep lands on the meanders with steps of 0.005 in v, on the
  W-pattern with steps of 0.01). Every coexisting pattern is listed with a warning.

FE comparisons behind the thresholds (P3, 60 cells, glued contact; dimensionless H, a0,
U0; relative change of the coil when the term is switched on):

=====  ======  =======  =================  ===========  ===========
H      a0      U0       U_c R_c^3/a_c^2    dU_c         dR_c
=====  ======  =======  =================  ===========  ===========
0.014  2.3e-4  5.5e-4   6.8e-5             0.00 %       +0.02 %
0.3    0.05    0.05     2.2e-3             +0.02 %      +0.43 %
0.2    0.01    0.01     2.7e-3             +0.05 %      +0.97 %
0.5    0.03    0.003    7.0e-3             +0.27 %      +3.7 %
0.5    0.05    0.05     1.6e-2             +0.01 %      +4.0 %
0.8    0.03    0.003    4.2e-2             +0.77 %      +33 %
1.0    0.05    0.05     9.4e-2             -0.32 %      +47 %
1.2    0.03    0.003    0.21               -3.7 %       +35 %
=====  ======  =======  =================  ===========  ===========

Surface tension (same threads; gamma in units rho nu^(4/3) g^(1/3)): gamma/U_c =
7.3e-4, 1.2e-3, 1.6e-3, 1.9e-3 changed U_c by -0.7, -2.7, -0.7, -4.9 %; 4.6e-3, 7.3e-3,
7.6e-3, 1.2e-2, 1.6e-2 by -4.7, -7.1, -6.2, -25, -7.0 %; 1.9e-2 to 0.16 by -41 to -61 %.
R_c changes less (below a tenth of the U_c change at the small ratios).
"""
from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from solver.errors import SolveError
from solver.framework.units import Scales

log = logging.getLogger(__name__)

#: Patterns a design can ask for: those with a wavelength on the belt.
DESIGN_PATTERNS = ("translated_coiling", "alternating_loops", "W_pattern", "meanders")

#: Thin-ice thresholds (module docstring).
INERTIA_RATIO_WARN = 5e-3
CAPILLARY_RATIO_WARN = 1e-3
FE_CHANGE_WARN = 0.02
SLENDER_WARN = 2.0
#: Belt speeds V/U_c where attractors that neither sweep meets are looked for (GMTable).
SEED_V = (0.15, 0.45, 0.6, 0.8)
#: Where the seed fitted the GM's curvature law (seed Fig. 4).
GM_FIT_H = 0.6
GM_FIT_V = (0.0, 0.4)
#: The FE rod's onset of meandering, V_c/U_c over 0.5 <= H <= 1.4 (``meander_onset``, README).
FE_ONSET = (0.968, 0.990)


@dataclass(frozen=True)
class Coil:
    """A steady coil in the units of the physics notes (nu = g = 1).

    Attributes:
        H: fall height.
        U_c, R_c, Omega_c: laying speed, coil radius and angular frequency (U_c = R_c Omega_c).
        L: length of the hanging thread.
        a_contact: thread radius at the contact.
    """

    H: float
    U_c: float
    R_c: float
    Omega_c: float
    L: float
    a_contact: float

    @classmethod
    def of(cls, H: float, res) -> Coil:
        """The coil of a :class:`~solver.rod.scenes.steady.SteadyResult` at height ``H``."""
        return cls(float(H), res.U_c, res.R_c, res.Omega_c, res.L, res.a_contact)

    def si(self, sc: Scales) -> dict:
        """The coil in SI units."""
        return dict(H_si=self.H * sc.length, U_c_si=self.U_c * sc.speed, R_c_si=self.R_c * sc.length,
                    Omega_c_si=self.Omega_c / sc.time, coil_period_si=2 * math.pi / self.Omega_c * sc.time,
                    L_si=self.L * sc.length, a_contact_si=self.a_contact * sc.length)


@dataclass
class Stitch:
    """One attracting orbit of the GM at v, in the GM's units (lengths R_c, arc length U_c t).

    Attributes:
        pattern: its name (:mod:`solver.gm.patterns`).
        v: V/U_c.
        T: full period in arc length (None for the straight pattern).
        width: lateral extent of the trace, max y - min y.
        reached_by: how a belt gets there ("speeding up", "slowing down", "another start").
        multipliers_abs: moduli of its two nontrivial Floquet multipliers.
        orbit: the refined orbit (None for the straight pattern).
    """

    pattern: str
    v: float
    T: float | None
    width: float
    reached_by: str
    multipliers_abs: list = field(default_factory=list)
    orbit: object = field(default=None, repr=False)

    @property
    def wavelength(self) -> float | None:
        """Wavelength on the belt, v T (units R_c); None for the straight pattern."""
        return None if self.T is None else self.v * self.T

    def key(self) -> tuple:
        """What tells two orbits apart: pattern and period (mirror images share both)."""
        return (self.pattern, None if self.T is None else round(math.log(self.T), 4))

    def si(self, coil: Coil, sc: Scales) -> dict:
        """Period, wavelength and width in SI units (None where undefined)."""
        d = stitch_si(coil.R_c, coil.U_c, sc, self.v, np.nan if self.T is None else self.T, self.width)
        return {"pattern": self.pattern, "reached_by": self.reached_by,
                **{k: (None if not np.isfinite(x) else float(x)) for k, x in d.items()}}


def stitch_si(R_c, U_c, sc: Scales, v, T, width) -> dict:
    """SI period [s], wavelength [m] and width [m] of GM orbits (arrays, broadcast, or numbers).

    Args:
        R_c, U_c: the coil radius and laying speed that set the GM's scales (dimensionless).
        sc: the SI scales.
        v: V/U_c.
        T: period in arc length, units R_c (NaN where there is none).
        width: lateral extent, units R_c.
    """
    v, T, width = (np.asarray(x, float) for x in (v, T, width))
    R, U = np.asarray(R_c, float), np.asarray(U_c, float)
    return dict(period_si=T * R / U * sc.time, wavelength_si=v * T * R * sc.length,
                width_si=width * R * sc.length)


def _branch(pattern: str) -> str:
    # the v = 0 circle is the end of the translated-coiling branch
    return "translated_coiling" if pattern == "steady_coiling" else pattern


def _multistart_states():
    # a fixed set of starts, spread in position and tangent angle, for attractors no sweep meets
    for x0 in (-1.2, 0.4, 1.5):
        for th in (0.0, 1.6, 3.2, 4.8):
            yield np.array([x0, -0.3, th])


class GMTable:
    """Quasi-static sweeps of the GM up and down a uniform grid of v in [0, 1].

    The up sweep starts from the perturbed coil at v = 0 (:func:`solver.gm.analysis.sweep`),
    the down sweep from v = 1, kicked off the straight line, so both follow what a belt
    whose speed changes slowly lays. Grid values of T and width are stored for lookups.

    Args:
        law: the GM's curvature law.
        points: grid values in [0, 1] (201: step 0.005).
        h: RK4 step of the shooting mesh.
        progress: called after each orbit (progress bars).
    """

    def __init__(self, law, points: int = 201, h: float | None = None,
                 progress: Callable[[], None] | None = None):
        from solver.gm.analysis import intervals, sweep
        from solver.gm.orbits import H_SHOOT

        self.law = law
        self.h = H_SHOOT if h is None else h
        self.v = np.linspace(0.0, 1.0, int(points))
        self.up = sweep(self.v, law, h=self.h, progress=progress)
        last = next((r.orbit for r in reversed(self.up) if r.orbit is not None), None)
        start = np.array([1.0, 0.0, math.pi]) if self.up[-1].orbit is None or last is None else last.u0.copy()
        start[1] += 1e-2  # off the straight pattern's invariant line y = 0
        self.down = sweep(self.v[::-1], law, start, h=self.h, progress=progress)[::-1]
        self.intervals = {"up": intervals(self.up), "down": intervals(self.down)}
        self._cols = {k: self._columns(recs) for k, recs in (("up", self.up), ("down", self.down))}
        self.others = self._other_branches()

    def _other_branches(self) -> list[dict]:
        """Attractors neither sweep meets, followed along the grid while they keep their pattern.

        Seeds: the multi-start attractors at :data:`SEED_V` (grid values nearest). Each one
        that is not the up or down sweep's pattern there is followed up and down the grid,
        one quasi-static step at a time, until it changes pattern or is lost. This finds
        the W-pattern, which coexists with the meanders but which neither sweep of a fine
        grid reaches (the seed's DVR met it on an increasing belt speed, in competition
        with the meanders).

        Returns:
            One dict per branch: pattern, grid indices (increasing), T and width there.
        """
        out = []
        for v0 in SEED_V:
            i = int(np.argmin(np.abs(self.v - v0)))
            here = {_branch(self._cols[k][0][i]) for k in ("up", "down")}
            for st in self.attractors_at(float(self.v[i])):
                if _branch(st.pattern) in here or st.pattern.startswith("resonant") or any(
                        b["pattern"] == st.pattern and i in b["index"] for b in out):
                    continue
                pts = {i: (st.T, st.width)}
                for step in (1, -1):
                    pts.update(self._follow(st, i, step))
                idx = sorted(pts)
                out.append({"pattern": st.pattern, "index": idx, "T": np.array([pts[j][0] for j in idx]),
                            "width": np.array([pts[j][1] for j in idx])})
        return out

    def _follow(self, st: Stitch, i: int, step: int) -> dict:
        """Grid index -> (T, width) of the branch of ``st`` followed from index ``i`` by ``step``."""
        from solver.gm.model import GM
        from solver.gm.orbits import find_orbit, name_orbit

        out, u = {}, st.orbit.u0.copy()
        j = i + step
        while 0 < j < self.v.size - 1:
            model = GM(float(self.v[j]), self.law)
            u[1] += 1e-6
            try:
                orb, _ = find_orbit(model, u, h=self.h, s_max=1500.0)
            except SolveError:
                break
            if orb is None:
                break
            name, sig = name_orbit(model, orb, crossings=False)
            if name != st.pattern:
                break
            out[j] = (orb.T, 2 * sig.amplitude)
            u = orb.u0.copy()
            j += step
        return out

    def other_at(self, vq) -> np.ndarray:
        """Per v, the pattern of a branch of :attr:`others` that exists there ('' if none)."""
        vq = np.asarray(vq, float)
        out = np.full(vq.shape, "", dtype=object)
        for b in self.others:
            lo, hi = self.edges((b["index"][0], b["index"][-1]))
            out[(vq > lo) & (vq < hi) & (out == "")] = b["pattern"]
        return out

    def other_windows(self) -> list[dict]:
        """The v range of each branch of :attr:`others` (grid edges, as :meth:`edges`)."""
        return [{"pattern": b["pattern"], "v": list(self.edges((b["index"][0], b["index"][-1])))}
                for b in self.others]

    @staticmethod
    def _columns(recs):
        pats = np.array([r.pattern for r in recs], dtype=object)
        T = np.array([r.orbit.T if r.orbit is not None else np.nan for r in recs])
        W = np.array([2 * r.signature.amplitude if r.signature is not None else
                      (0.0 if r.pattern == "straight" else np.nan) for r in recs])
        return pats, T, W

    def grid(self, which: str = "up") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(patterns, T, width) at the grid values of one sweep."""
        return self._cols[which]

    # -- lookups on the grid (maps) --------------------------------------------------------
    def lookup(self, vq, which: str = "up"):
        """Pattern, period T and width at arbitrary v, from the grid of one sweep.

        Inside a run of one pattern T and width are interpolated linearly; between two grid
        values of different patterns the nearer one decides the pattern, whose T and width
        are extrapolated from its run. v = 0 is steady coiling; v >= 1 is straight
        (T = NaN, width 0). The boundaries are thus resolved to half the grid step.

        Returns:
            (patterns (object array), T, width), each of the shape of ``vq``.
        """
        vq = np.asarray(vq, float)
        pats, T, W = self._cols[which]
        br = np.array([_branch(p) for p in pats], dtype=object)
        v = self.v
        n = v.size
        out_p = np.empty(vq.shape, dtype=object)
        out_T = np.full(vq.shape, np.nan)
        out_W = np.full(vq.shape, np.nan)
        for idx, q in np.ndenumerate(vq):
            if q >= 1.0:
                out_p[idx], out_W[idx] = "straight", 0.0
                continue
            if q <= 0.0:
                out_p[idx], out_T[idx], out_W[idx] = pats[0], T[0], W[0]
                continue
            i = min(int(np.searchsorted(v, q, side="right")) - 1, n - 2)
            j = i + 1
            if j == n - 1 and pats[j] == "straight":
                k, m = i, i - 1   # v -> 1: the last orbits below 1, extrapolated
            elif br[i] == br[j]:
                k, m = i, j
            else:
                k = i if q - v[i] <= v[j] - q else j
                m = k - 1 if k == i else k + 1
            out_p[idx] = br[k]
            if 0 <= m < n and br[m] == br[k] and pats[m] != "straight":
                w = (q - v[k]) / (v[m] - v[k])
                out_T[idx] = T[k] + w * (T[m] - T[k])
                out_W[idx] = max(W[k] + w * (W[m] - W[k]), 0.0)
            else:
                out_T[idx], out_W[idx] = T[k], W[k]
        return out_p, out_T, out_W

    def hysteresis(self, q: float) -> dict | None:
        """The window of v around ``q`` where the up and down sweeps lay different patterns.

        Resolved to the grid step: the run of grid values at which the two sweeps differ
        that contains ``q`` or is next to it, extended half-way to the neighbouring values
        (:meth:`edges`); None where they agree.
        """
        pu, _, _ = self.lookup(np.array([q]), "up")
        pd, _, _ = self.lookup(np.array([q]), "down")
        if pu[0] == pd[0]:
            return None
        up = self._cols["up"][0]
        dn = self._cols["down"][0]
        differ = np.array([_branch(a) != _branch(b) for a, b in zip(up, dn)])
        i = int(np.argmin(np.abs(self.v - q)))
        if not differ[i]:
            return {"v": [float(q), float(q)], "up": str(pu[0]), "down": str(pd[0])}
        lo = hi = i
        while lo > 0 and differ[lo - 1]:
            lo -= 1
        while hi < self.v.size - 1 and differ[hi + 1]:
            hi += 1
        return {"v": list(self.edges((lo, hi))), "up": str(pu[0]), "down": str(pd[0])}

    def runs(self, pattern: str, which: str = "up") -> list[tuple[int, int]]:
        """Index ranges (first, last) of the grid runs where a sweep lays ``pattern``."""
        br = [_branch(p) for p in self._cols[which][0]]
        out, i = [], 0
        while i < len(br):
            if br[i] == pattern:
                j = i
                while j + 1 < len(br) and br[j + 1] == pattern:
                    j += 1
                out.append((i, j))
                i = j + 1
            else:
                i += 1
        return out

    def edges(self, run: tuple[int, int]) -> tuple[float, float]:
        """The v range a run stands for: half-way to the neighbouring grid values."""
        i, j = run
        lo = 0.0 if i == 0 else 0.5 * (self.v[i - 1] + self.v[i])
        hi = 1.0 if j == self.v.size - 1 else 0.5 * (self.v[j] + self.v[j + 1])
        return float(lo), float(hi)

    # -- exact orbits at one v (a single setting) -------------------------------------------
    def orbit_at(self, q: float, which: str = "up") -> Stitch | None:
        """The attracting orbit at ``q`` reached along one sweep.

        The sweep's last grid orbit on the way (at or below ``q`` going up, at or above it
        going down) is carried to ``q`` by settling and Newton shooting, as one more step
        of that quasi-static sweep. None where that sweep has no orbit on the way.

        Raises:
            SolveError: no attracting orbit found from there.
        """
        from solver.gm.model import GM
        from solver.gm.orbits import find_orbit

        if q >= 1.0:
            return Stitch("straight", float(q), None, 0.0, "speeding up" if which == "up" else "slowing down")
        recs = self.up if which == "up" else self.down
        way = [r for r in recs if (r.v <= q if which == "up" else r.v >= q) and r.orbit is not None]
        if not way:
            return None
        ref = way[-1] if which == "up" else way[0]
        start = ref.orbit.u0.copy()
        if ref.v != q:
            start[1] += 1e-6  # the sweep's kick, standing for noise
        model = GM(float(q), self.law)
        orb, _ = find_orbit(model, start, h=self.h)
        return describe(model, orb, "speeding up" if which == "up" else "slowing down")

    def attractors_at(self, q: float) -> list[Stitch]:
        """Attracting orbits at ``q`` reached from a fixed set of twelve starting states."""
        from solver.gm.model import GM
        from solver.gm.orbits import find_orbit

        if q >= 1.0:
            return []
        model = GM(float(q), self.law)
        found, out = [], []
        for u in _multistart_states():
            try:
                orb, _ = find_orbit(model, u, h=self.h, s_max=1500.0, known=found)
            except SolveError:
                continue
            if orb is not None and all(orb is not o for o in found):
                found.append(orb)
                out.append(describe(model, orb, "another start (a disturbance)"))
        return out


def describe(model, orb, reached_by: str) -> Stitch:
    """The :class:`Stitch` of a refined orbit of ``model`` (None: the straight pattern)."""
    from solver.gm.orbits import name_orbit, orbit_trajectory

    if orb is None:
        return Stitch("straight", model.v, None, 0.0, reached_by)
    pattern, _ = name_orbit(model, orb, crossings=False)
    _, traj = orbit_trajectory(model, orb, 1, points_per_period=4000)
    width = extent(traj[:-1, 1])
    return Stitch(pattern, model.v, float(orb.T), width, reached_by,
                  [float(abs(m)) for m in orb.multipliers], orb)


def extent(y: np.ndarray) -> float:
    """The range (max minus min) of a smooth periodic signal sampled uniformly over one period.

    Each extremum is refined by the parabola through the sample and its two neighbours, so
    the error is O(h^3) in the step instead of the O(h^2) of the samples themselves.
    """
    def peak(z):
        i = int(np.argmax(z))
        a, b, c = z[i - 1], z[i], z[(i + 1) % z.size]
        den = a - 2 * b + c
        return b if den == 0 else b - 0.125 * (c - a) ** 2 / den

    return float(peak(y) + peak(-y))


def trace_of(table: GMTable, st: Stitch, periods: int):
    """The orbit (one period) and the deposited trace (``periods`` periods) of a stitch, units R_c.

    Returns:
        (orbit (s, x, y), trace (s, qx, qy)); the trace ends at the current contact point.
    """
    from solver.gm.model import GM, trace
    from solver.gm.orbits import orbit_trajectory

    if st.orbit is None:
        # the straight pattern: the contact sits on the x axis, the trace is the line y = 0
        s = np.linspace(0.0, 4.0, 2)
        x = np.zeros(2)
        q = np.column_stack([-s[::-1], x])
        return (s, x, x), (s, q[:, 0], q[:, 1])
    model = GM(st.v, table.law)
    s1, t1 = orbit_trajectory(model, st.orbit, 1, points_per_period=800)
    s, traj = orbit_trajectory(model, st.orbit, periods, points_per_period=800)
    q = trace(traj, s, st.v)
    return (s1, t1[:, 0], t1[:, 1]), (s, q[:, 0], q[:, 1])


# -- the coil, one height or a grid of heights ---------------------------------------------------

def solve_coil(thread, disc, petsc_options=None) -> tuple[object, Coil]:
    """Build and solve the steady coil of ``thread`` (no initial guess needed).

    Returns:
        (the SteadyCoiling problem, its :class:`Coil`).

    Raises:
        SolveError: no steady coil found (the message says so and names H).
    """
    from solver.rod.scenes.steady import SteadyCoiling, solve_robust

    prob = SteadyCoiling(thread, disc, petsc_options)
    res, _ = solve_robust(prob)
    coil = Coil.of(thread.H, res)
    if not coil_exists(coil):
        raise SolveError(f"no coil at H = {thread.H:.4g}: the steady solution's coil radius R_c = {coil.R_c:.3g} is "
                         f"smaller than the thread's radius a_c = {coil.a_contact:.3g} there (the nozzle is too close "
                         "to the belt for a coil)", "coil_narrower_than_thread")
    return prob, coil


def coil_exists(coil: Coil) -> bool:
    """A coil at least as wide as the thread it is made of (R_c >= a_c).

    Going down in height, the FE coil shrinks until its branch folds back; just before the
    fold its radius falls below the thread's (measured: R_c/a_c = 0.66-0.70 at the last
    heights before the fold, for two nozzles). Such a "coil" would be narrower than the
    thread itself: the thread piles up instead, so these heights count as having no coil.
    """
    return coil.R_c >= coil.a_contact


@dataclass
class CoilCurve:
    """Coils over a grid of heights; None where no coil was found.

    Attributes:
        H: the heights (increasing).
        coils: a :class:`Coil` or None per height.
        failure: why the continuation stopped (empty if every height has a coil).
        newton_iterations: total over the curve.
    """

    H: np.ndarray
    coils: list
    failure: str = ""
    newton_iterations: int = 0

    def column(self, name: str) -> np.ndarray:
        """One field of the coils as an array (NaN where there is none)."""
        return np.array([getattr(c, name) if c is not None else np.nan for c in self.coils])


def coil_curve(thread, disc, heights: Sequence[float], petsc_options=None,
               progress: Callable[[], None] | None = None) -> CoilCurve:
    """U_c(H), R_c(H), ... over increasing ``heights`` by natural continuation, from the top down.

    The top height is solved without an initial guess, then each lower one starts from the
    secant prediction of the two above (:func:`solver.numerics.continuation.natural_step`). Going
    down, the coil shrinks until the branch folds back (no coil below): the first height
    whose coil is narrower than the thread (:func:`coil_exists`) or whose step fails even
    when halved twice ends the curve, and it and all lower heights get None.

    Raises:
        SolveError: no coil even at the top height.
    """
    from solver.numerics.continuation import natural_step

    H = np.asarray(heights, float)
    coils: list = [None] * H.size
    prob, top = solve_coil(thread.with_(H=float(H[-1])), disc, petsc_options)
    coils[-1] = top
    if progress:
        progress()
    prev, failure, its = None, "", 0
    for k in range(H.size - 2, -1, -1):
        here = (prob.get_param(), prob.vector().copy())
        try:
            # a failed step near the fold costs two 50-iteration Newton solves: give up early
            r, n = natural_step(prob, float(H[k]), previous=prev, min_fraction=0.25)
        except SolveError as e:
            here[1].destroy()
            failure = f"no coil found below H = {H[k + 1]:.6g} (continuation down to {H[k]:.6g}: {e})"
            break
        its += n
        if prev is not None:
            prev[1].destroy()
        prev = here
        c = Coil.of(H[k], r)
        if not coil_exists(c):
            failure = (f"no coil below H = {H[k + 1]:.6g}: at H = {H[k]:.6g} the coil would be narrower than the "
                       f"thread (R_c/a_c = {c.R_c / c.a_contact:.3g})")
            break
        coils[k] = c
        if progress:
            progress()
    if prev is not None:
        prev[1].destroy()
    return CoilCurve(H, coils, failure, its)


def compare_terms(thread, disc, base: Coil, petsc_options=None, *, add=(), drop=()) -> dict:
    """The same coil solved with physics terms added or dropped: the relative changes.

    Returns:
        U_c, R_c, Omega_c of the other coil and their relative changes, or ``error``.
    """
    terms = tuple(t for t in thread.terms if t not in drop) + tuple(add)
    other = thread.with_(terms=terms, gamma=0.0 if "surface_tension" in drop else thread.gamma)
    try:
        _, c = solve_coil(other, disc, petsc_options)
    except SolveError as e:
        return {"terms": list(terms), "error": str(e)}
    rel = {k: (getattr(c, k) - getattr(base, k)) / getattr(base, k) for k in ("U_c", "R_c", "Omega_c")}
    return {"terms": list(terms), "coil": c, "U_c": c.U_c, "R_c": c.R_c, "Omega_c": c.Omega_c,
            "relative_change": rel, "largest_relative_change": max(abs(x) for x in rel.values())}


# -- groups and thin ice ---------------------------------------------------------------------------

def groups(thread, sc: Scales, gamma_si: float, rho: float) -> dict:
    """The dimensionless groups of the physics notes, section 1 (Pi3 only with gamma)."""
    Q_si = thread.Q * sc.flow_rate
    d = 2 * thread.a0 * sc.length
    out = {"H": thread.H, "a0": thread.a0, "U0": thread.U0, "Q": thread.Q, "gamma": thread.gamma,
           "Pi1": (sc.nu**5 / (sc.g * Q_si**3)) ** 0.2, "Pi2": (sc.nu * Q_si / (sc.g * d**4)) ** 0.25}
    if gamma_si > 0:
        out["Pi3"] = gamma_si * d**2 / (rho * sc.nu * Q_si)
    return out


def inertia_ratio(coil) -> float:
    """U_c R_c^3/(nu a_c^2): inertial over viscous bending force in the coil (arrays allowed)."""
    return np.asarray(coil.U_c) * np.asarray(coil.R_c) ** 3 / np.asarray(coil.a_contact) ** 2


def thin_ice(coil: Coil, v: float, sc: Scales, *, gamma: float = 0.0, rho: float = 1000.0,
             inertia_fe: dict | None = None, capillary_fe: dict | None = None) -> tuple[dict, list]:
    """The thin-ice criteria of one setting and the warnings they raise (module docstring).

    Args:
        coil: the (inertia-free) coil.
        v: V/U_c.
        sc: SI scales.
        gamma: dimensionless surface tension of the thread (0: not given).
        rho: density (SI), for the surface tension.
        inertia_fe: :func:`compare_terms` with inertia added (None: not computed).
        capillary_fe: :func:`compare_terms` with surface tension dropped (None: not computed).

    Returns:
        (criteria dict, list of warning lines).
    """
    warns = []
    I_V = float(inertia_ratio(coil))
    inertia = {"criterion": "U_c R_c^3/(nu a_c^2): inertial over viscous bending force in the coil",
               "inertia_to_viscous": I_V, "inertia_to_gravity": coil.U_c**2 / coil.R_c,
               "threshold": INERTIA_RATIO_WARN, "fe_threshold": FE_CHANGE_WARN}
    big_fe = False
    if inertia_fe is not None:
        inertia["fe_with_inertia"] = {k: v_ for k, v_ in inertia_fe.items() if k != "coil"}
        big_fe = inertia_fe.get("largest_relative_change", 0.0) > FE_CHANGE_WARN
        if "error" in inertia_fe:
            warns.append(f"inertia check: the coil with inertia was not found ({inertia_fe['error']})")
    inertia["significant"] = bool(I_V > INERTIA_RATIO_WARN or big_fe)
    if inertia["significant"]:
        msg = (f"inertia not negligible: U_c R_c^3/(nu a_c^2) = {I_V:.3g} (threshold {INERTIA_RATIO_WARN:g})")
        if inertia_fe is not None and "relative_change" in inertia_fe:
            rc = inertia_fe["relative_change"]
            msg += (f"; with inertia the FE coil changes by U_c {100 * rc['U_c']:+.1f} %, R_c {100 * rc['R_c']:+.1f} %,"
                    f" Omega_c {100 * rc['Omega_c']:+.1f} %")
        warns.append(msg + " (the GM and the seed's model are quasi-static)")
    cap = {"criterion": "gamma/(rho nu U_c): inverse capillary number at the contact",
           "threshold": CAPILLARY_RATIO_WARN, "given": gamma > 0}
    mu_U = rho * sc.nu * coil.U_c * sc.speed
    if gamma > 0:
        ratio = gamma / coil.U_c
        cap["capillary_to_viscous"] = ratio
        big_fe = False
        if capillary_fe is not None:
            cap["fe_without_surface_tension"] = {k: v_ for k, v_ in capillary_fe.items() if k != "coil"}
            big_fe = capillary_fe.get("largest_relative_change", 0.0) > FE_CHANGE_WARN
        cap["significant"] = bool(ratio > CAPILLARY_RATIO_WARN or big_fe)
        if cap["significant"]:
            msg = f"surface tension matters: gamma/(rho nu U_c) = {ratio:.3g} (threshold {CAPILLARY_RATIO_WARN:g})"
            if capillary_fe is not None and "relative_change" in capillary_fe:
                rc = capillary_fe["relative_change"]
                msg += (f"; the FE coil includes it (without it: U_c {100 * rc['U_c']:+.1f} %,"
                        f" R_c {100 * rc['R_c']:+.1f} %)")
            warns.append(msg + ", but the GM's curvature law was fitted without it")
    else:
        g_crit = CAPILLARY_RATIO_WARN * mu_U
        cap["gamma_si_at_threshold"] = g_crit
        cap["rho_assumed_kg_m3"] = rho
        cap["significant"] = None
        warns.append(f"surface tension not given, left out: it changes the coil by a few % once gamma exceeds "
                     f"about {g_crit:.2g} N/m (gamma/(rho nu U_c) = {CAPILLARY_RATIO_WARN:g}, rho = {rho:g} kg/m^3;"
                     " most liquids: 0.02-0.07 N/m); give --gamma-si")
    slender = coil.R_c / coil.a_contact
    nozzle = {"criterion": "R_c/a_c: coil radius over thread radius at the contact", "R_c_over_a_c": slender,
              "threshold": SLENDER_WARN, "coil_exists": True}
    if slender < SLENDER_WARN:
        warns.append(f"the coil is only {slender:.3g} thread radii wide (R_c/a_c < {SLENDER_WARN:g}): the nozzle is "
                     "close to the belt for a slender coil; FE and GM are rough here"
                     + (" (the coil is narrower than the thread)" if slender < 1 else ""))
    inside_v = GM_FIT_V[0] <= v <= GM_FIT_V[1]
    gm = {"fit": {"H": GM_FIT_H, "V_over_U_c": list(GM_FIT_V)}, "H": coil.H, "V_over_U_c": v,
          "fe_onset_of_meandering_V_over_U_c": list(FE_ONSET)}
    where = (f"H = {coil.H:.3g} (fit: {GM_FIT_H:g}), V/U_c = {v:.3g} ({'inside' if inside_v else 'outside'} the fit's "
             f"{GM_FIT_V[0]:g}..{GM_FIT_V[1]:g})")
    warns.append("the pattern, period and width come from the geometrical model alone (no belt simulation), whose "
                 f"curvature law was fitted at H = {GM_FIT_H:g}, {GM_FIT_V[0]:g} < V/U_c < {GM_FIT_V[1]:g}: "
                 f"here {where}")
    if 0.95 <= v <= 1.05:
        warns.append(f"near the onset of meandering: the GM lays straight from V/U_c = 1, the FE rod already from "
                     f"V_c/U_c = {FE_ONSET[0]:g}..{FE_ONSET[1]:g} (meander_onset, 0.5 <= H <= 1.4)")
    return {"inertia": inertia, "surface_tension": cap, "nozzle_height": nozzle, "geometrical_model": gm}, warns


# -- a forward prediction ----------------------------------------------------------------------------

@dataclass
class Prediction:
    """The stitch at one setting: the primary pattern and the others that coexist there.

    Attributes:
        coil: the coil that sets the scales.
        V: dimensionless belt speed.
        primary: the pattern reached by a belt that speeds up to V.
        coexisting: the other attracting patterns at V (slowing down, other starts).
        hysteresis: the up/down window around V (:meth:`GMTable.hysteresis`), or None.
        windows: the v ranges of the attractors neither sweep meets (:meth:`GMTable.other_windows`).
    """

    coil: Coil
    V: float
    primary: Stitch
    coexisting: list
    hysteresis: dict | None
    windows: list = field(default_factory=list)

    @property
    def v(self) -> float:
        """V/U_c."""
        return self.V / self.coil.U_c


def predict(table: GMTable, coil: Coil, V: float, multistart: bool = True) -> Prediction:
    """The stitch laid at belt speed ``V`` under ``coil`` (module docstring, steps 3-4).

    Raises:
        SolveError: the GM found no attracting orbit along the up sweep.
    """
    v = V / coil.U_c
    primary = table.orbit_at(v, "up")
    if primary is None:
        raise SolveError(f"the GM's up sweep has no orbit below V/U_c = {v:g}", "no_orbit")
    others = []
    if v < 1.0:
        cands = []
        try:
            d = table.orbit_at(v, "down")
            if d is not None:
                cands.append(d)
        except SolveError as e:
            log.warning("no orbit at v=%g along the down sweep: %s", v, e)
        if multistart:
            cands += table.attractors_at(v)
        seen = {primary.key()}
        for c in cands:
            stable = not c.multipliers_abs or max(c.multipliers_abs) < 1.0
            if c.key() not in seen and stable:
                seen.add(c.key())
                others.append(c)
    return Prediction(coil, V, primary, others, table.hysteresis(v), table.other_windows())


def report(pred: Prediction, sc: Scales) -> dict:
    """The prediction as JSON-ready numbers, SI and dimensionless (the summary's core keys)."""
    c, p = pred.coil, pred.primary
    si = p.si(c, sc)
    hyst = None
    if pred.hysteresis is not None:
        h = pred.hysteresis
        hyst = {**h, "V_si": [x * c.U_c * sc.speed for x in h["v"]]}
    return {
        "pattern": p.pattern,
        "U_c_si": c.U_c * sc.speed,
        "V_si": pred.V * sc.speed,
        "V_over_U_c": pred.v,
        "period_si": si["period_si"],
        "wavelength_si": si["wavelength_si"],
        "width_si": si["width_si"],
        "frequency_si": None if si["period_si"] in (None, 0.0) else 1.0 / si["period_si"],
        "coexisting_patterns": [o.si(c, sc) for o in pred.coexisting],
        "hysteresis": hyst,
        "other_branches": [{**w, "V_si": [x * c.U_c * sc.speed for x in w["v"]]} for w in pred.windows],
        "Omega_c": c.Omega_c, "R_c": c.R_c, "U_c": c.U_c, "V": pred.V,
        "coil_si": c.si(sc),
        "gm": {"v": pred.v, "period_R_c": p.T, "wavelength_R_c": p.wavelength, "width_R_c": p.width,
               "period_over_coil": None if p.T is None else p.T / (2 * math.pi),
               "multipliers_abs": p.multipliers_abs, "reached_by": p.reached_by,
               "coexisting": [{"pattern": o.pattern, "period_R_c": o.T, "width_R_c": o.width,
                               "reached_by": o.reached_by} for o in pred.coexisting]},
    }


# -- the inverse question ----------------------------------------------------------------------------

def clean_windows(table: GMTable, pattern: str) -> list[tuple[float, float]]:
    """The v ranges where ``pattern`` is the only attracting pattern the GM table knows of.

    Grid values where the up sweep lays ``pattern``, the down sweep the same, and no branch
    of :attr:`GMTable.others` exists; each run stands for the range half-way to its
    neighbours (:meth:`GMTable.edges`). Ranges are cut at the FE rod's onset of meandering,
    V_c/U_c = FE_ONSET[0], where the GM's meanders outlive the rod's.
    """
    up, dn = (np.array([_branch(x) for x in table.grid(k)[0]], dtype=object) for k in ("up", "down"))
    ok = (up == pattern) & (dn == pattern) & (table.other_at(table.v) == "")
    out, i = [], 0
    while i < ok.size:
        if ok[i]:
            j = i
            while j + 1 < ok.size and ok[j + 1]:
                j += 1
            lo, hi = table.edges((i, j))
            hi = min(hi, FE_ONSET[0])
            if hi > lo:
                out.append((lo, hi))
            i = j + 1
        else:
            i += 1
    return out


def design_speeds(table: GMTable, coil: Coil, pattern: str, wavelength: float,
                  v_range: tuple[float, float] = (0.0, 1.0)) -> list[dict]:
    """Belt speeds at which a belt brought up to speed lays ``pattern`` with ``wavelength``.

    On each run of ``pattern`` along the up sweep, the grid values of v T(v) - wavelength/R_c
    bracket the roots, which Brent's method refines on exact orbits
    (:meth:`GMTable.orbit_at`, the same orbits a forward prediction uses).

    The margin of a solution is its distance in v to the nearest end of the window where
    ``pattern`` is the only attracting one (:func:`clean_windows`): how far the belt speed
    may drift before another pattern can appear. A solution outside every such window
    (inside a hysteresis or coexistence range, or past the FE onset of meandering) gets
    minus its distance to the nearest window, so clean solutions rank first.

    Args:
        table: the GM sweeps.
        coil: the coil at the height considered.
        pattern: one of :data:`DESIGN_PATTERNS`.
        wavelength: the wanted wavelength, dimensionless (units (nu^2/g)^(1/3)).
        v_range: admissible V/U_c.

    Returns:
        One dict per solution, best first: v, margin_v, window_v (the clean window it lies in
        or is nearest to; None if the pattern has none), clean (inside a clean window).
    """
    from scipy.optimize import brentq

    target = wavelength / coil.R_c
    _, T, _ = table.grid("up")
    v = table.v
    wins = clean_windows(table, pattern)

    def F(q):
        st = table.orbit_at(q, "up")
        if st is None or _branch(st.pattern) != pattern or st.T is None:
            raise SolveError(f"no {pattern} orbit at v={q:g}", "wrong_pattern")
        return q * st.T - target

    roots = []
    for i0, i1 in table.runs(pattern, "up"):
        f = v[i0:i1 + 1] * T[i0:i1 + 1] - target
        for k in range(f.size - 1):
            a, b = v[i0 + k], v[i0 + k + 1]
            if not (np.isfinite(f[k]) and np.isfinite(f[k + 1])) or f[k] * f[k + 1] > 0:
                continue
            try:
                q = float(a) if f[k] == 0.0 else float(brentq(F, a, b, xtol=1e-12, rtol=1e-12))
            except (SolveError, ValueError) as e:
                log.warning("design: root in [%g, %g] not refined: %s", a, b, e)
                continue
            if v_range[0] <= q <= v_range[1] and not any(abs(q - r) < 1e-9 for r in roots):
                roots.append(q)
    out = []
    for q in roots:
        inside = [w for w in wins if w[0] <= q <= w[1]]
        if inside:
            w = inside[0]
            out.append({"v": q, "margin_v": min(q - w[0], w[1] - q), "window_v": list(w), "clean": True})
        elif wins:
            w = min(wins, key=lambda w: min(abs(q - w[0]), abs(q - w[1])))
            out.append({"v": q, "margin_v": -min(abs(q - w[0]), abs(q - w[1])), "window_v": list(w),
                        "clean": False})
        else:
            out.append({"v": q, "margin_v": -math.inf, "window_v": None, "clean": False})
    return sorted(out, key=lambda d: -d["margin_v"])


def wavelength_range(table: GMTable, pattern: str, coexisting: bool = False) -> tuple[float, float] | None:
    """Smallest and largest v T (units R_c) of ``pattern`` on the grid (None: never laid).

    Args:
        coexisting: on the branches neither sweep meets (:attr:`GMTable.others`) instead of
            the up sweep.
    """
    if coexisting:
        vals = [table.v[j] * T for b in table.others if b["pattern"] == pattern for j, T in zip(b["index"], b["T"])]
    else:
        _, T, _ = table.grid("up")
        vals = [table.v[i] * T[i] for r in table.runs(pattern, "up") for i in range(r[0], r[1] + 1)
                if np.isfinite(T[i]) and table.v[i] > 0]
    return (float(min(vals)), float(max(vals))) if vals else None
