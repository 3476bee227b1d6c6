"""The geometrical model's side of the stitch predictor: sweeps on a grid of v, orbits at one v.

:class:`GMTable` holds the quasi-static sweeps of the GM up and down a uniform grid of
v = V/U_c in [0, 1] and the attractors that neither sweep meets; from it a single setting
gets its exact orbit (:meth:`GMTable.orbit_at`), and a map its patterns, periods and widths
by lookup (:meth:`GMTable.lookup`). A :class:`Stitch` is one attracting orbit in the GM's
units (lengths R_c, arc length U_c t); :func:`stitch_si` turns periods and widths into SI.
The chain these serve is described in :mod:`solver.studies.stitch`.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from solver.errors import SolveError
from solver.framework.units import Scales

if TYPE_CHECKING:
    from solver.studies.stitch import Coil

#: Belt speeds V/U_c where attractors that neither sweep meets are looked for (GMTable).
SEED_V = (0.15, 0.45, 0.6, 0.8)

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


def branch_of(pattern: str) -> str:
    """The branch a pattern belongs to (the v = 0 circle ends the translated-coiling branch)."""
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
            here = {branch_of(self._cols[k][0][i]) for k in ("up", "down")}
            for st in self.attractors_at(float(self.v[i])):
                if branch_of(st.pattern) in here or st.pattern.startswith("resonant") or any(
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
        br = np.array([branch_of(p) for p in pats], dtype=object)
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
        differ = np.array([branch_of(a) != branch_of(b) for a, b in zip(up, dn)])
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
        br = [branch_of(p) for p in self._cols[which][0]]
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

