r"""Sweeps and bifurcation diagrams of the geometrical model (the seed's Fig. 5c).

* :func:`sweep`: quasi-static sweep of v; each value starts from the orbit found at the
  previous one (plus a 1e-6 kick, standing for noise, so that a symmetric orbit that lost
  its stability is left), settles onto the attractor and refines it.
* :func:`down_start`: where the sweep back down starts, from the last orbit of the sweep up.
* :func:`intervals`: the runs of equal pattern along a sweep, as ``[pattern, v_lo, v_hi]``.
* :func:`diagram`: all periodic branches reachable from the attractors, continued in v
  (:mod:`solver.gm.continuation`), their bifurcations located, and the branches born at
  symmetry-breaking and period-doubling points followed by branch switching.

How branches that no sweep reaches are found: the seeds of :func:`diagram` are (i) the
attractors met by coarse up and down sweeps and (ii) the attractors reached by direct
integration from a fixed multi-start set of initial states (three positions times four
tangent angles) at a few v values spread over (0, 1). Coexisting attractors whose basin a
sweep never enters (in the seed's DVR runs, the W-pattern on a decreasing belt speed)
are picked up by (ii); unstable branches are reached only by continuation, through folds
and by branch switching. A seed lying on an already continued branch is dropped.
"""
from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from solver.errors import SolveError
from solver.gm.continuation import Branch, Continuation, switch_start
from solver.gm.curvature import CurvatureLaw, seed_law
from solver.gm.interrupt import check as check_interrupt
from solver.gm.interrupt import interruptible
from solver.gm.model import GM
from solver.gm.orbits import H_SHOOT, Orbit, find_orbit, name_orbit

log = logging.getLogger(__name__)

#: the perturbed coil every search starts from (a circle of radius 1, tangent along e_psi)
START = np.array([1.0, 0.05, np.pi / 2])


@dataclass
class SweepRecord:
    """One value of a sweep."""

    v: float
    pattern: str
    orbit: Orbit | None
    signature: object = None
    s_settle: float = 0.0
    error: str = ""

    def row(self) -> dict:
        """The table row of this sweep value (NaN where there is no orbit)."""
        o = self.orbit
        if o is None:
            mu = [np.nan, np.nan]
            return dict(v=self.v, pattern=self.pattern, period=np.nan, period_over_coil=np.nan,
                        x0=np.nan, y0=np.nan, theta0=np.nan,
                        stable=self.pattern == "straight", mu1_abs=np.nan, mu2_abs=np.nan,
                        mu1_re=np.nan, mu1_im=np.nan, mu2_re=np.nan, mu2_im=np.nan,
                        symmetric=False, winding=0, amplitude=0.0, s_settle=self.s_settle)
        mu = o.multipliers
        return dict(v=self.v, pattern=self.pattern, period=o.T, period_over_coil=o.T / (2 * np.pi),
                    x0=o.u0[0], y0=o.u0[1], theta0=o.u0[2],
                    stable=o.stable, mu1_abs=abs(mu[0]), mu2_abs=abs(mu[1]),
                    mu1_re=mu[0].real, mu1_im=mu[0].imag, mu2_re=mu[1].real, mu2_im=mu[1].imag,
                    symmetric=o.sym, winding=o.winding,
                    amplitude=self.signature.amplitude if self.signature else np.nan,
                    s_settle=self.s_settle)


@interruptible
def sweep(vs: Sequence[float], law: CurvatureLaw | None = None, u_start=None, *,
          h: float = H_SHOOT, kick: float = 1e-6, s_max: float = 6000.0,
          progress: Callable[[], None] | None = None,
          on_record: Callable[[SweepRecord, np.ndarray], None] | None = None) -> list:
    """Quasi-static sweep over the values ``vs`` (in the given order).

    Args:
        s_max: longest transient (arc length) integrated at one v before giving up
            (the value is then recorded with pattern ``none``).
        on_record: called after each value with the record and the state the next value
            starts from (for resumable sweeps).
    """
    law = law or seed_law()
    u = np.array(START if u_start is None else u_start, float)
    out = []
    for v in vs:
        check_interrupt()
        model = GM(float(v), law)
        try:
            orb, st = find_orbit(model, u, h=h, s_max=s_max)
            # the records keep the amplitude, not the self-intersections of the trace
            pattern, sig = name_orbit(model, orb, crossings=False)
            rec = SweepRecord(float(v), pattern, orb, sig, st.s_settle)
            u = (orb.u0 if orb is not None else st.state).copy()
        except SolveError as e:
            rec = SweepRecord(float(v), "none", None, error=str(e))
            log.warning("sweep: %s", e)
        u[1] += kick
        out.append(rec)
        if on_record:
            on_record(rec, u.copy())
        if progress:
            progress()
    return out


def down_start(row: dict) -> np.ndarray:
    """The state a down sweep starts from: the last up orbit (its :meth:`SweepRecord.row`), kicked off the axis.

    Without an orbit there (the straight pattern at v = 1) it is the straight pattern's state.
    """
    if np.isfinite(row.get("x0", np.nan)):
        start = np.array([row["x0"], row["y0"], row["theta0"]], float)
    else:
        start = np.array([1.0, 0.0, np.pi])
    # leave the straight pattern's invariant line (y = 0, theta = pi) by a visible kick
    start[1] += 1e-2
    return start


def intervals(records: Sequence[SweepRecord]) -> list:
    """Runs of one pattern along a sweep as [pattern, v_lo, v_hi] (in sweep order)."""
    out = []
    for r in records:
        if out and out[-1][0] == r.pattern:
            out[-1][2] = r.v
        else:
            out.append([r.pattern, r.v, r.v])
    return [[p, min(a, b), max(a, b)] for p, a, b in out]


@dataclass
class Diagram:
    """A bifurcation diagram: branches and their located bifurcations."""

    branches: list = field(default_factory=list)
    seeds: list = field(default_factory=list)
    wall_time: float = 0.0
    corrections: int = 0
    #: wall time (s) of the parts: "seeds" (sweeps and multi-start integrations, with their
    #: Newton refinement) and "continuation" (all branches, location, branch switching)
    timings: dict = field(default_factory=dict)

    @property
    def bifurcations(self) -> list:
        """All located bifurcations, branch by branch."""
        out = []
        for b in self.branches:
            out.extend(b.bifurcations)
        return out


def _on_branch(orb: Orbit, br: Branch, rtol: float = 1e-3) -> bool:
    """Whether an orbit lies on a continued branch (same formulation, same period at its v).

    Between consecutive points the branch is interpolated by cubic Hermite polynomials in
    the arclength, v(s) and T(s), from the values and tangents at both ends: exact to the
    fourth order in the step, also where the branch turns at a fold (where an
    interpolation in v fails). The orbit lies on the branch when the interpolated period
    at its v agrees with its own to ``rtol`` (plus a twentieth of the period change over
    the step, for the interpolation error).
    """
    if br.sym != orb.sym or (not orb.sym and abs(br.m) != abs(orb.m)):
        return False
    return any(_on_segment(orb, a, b, rtol) for a, b in zip(br.points[:-1], br.points[1:]))


def _on_segment(orb: Orbit, a, b, rtol: float) -> bool:
    lo, hi = sorted((a.v, b.v))
    # a fold inside the step lets v(s) pass its ends a little (a tenth of the step)
    if not (lo - 0.1 * (hi - lo) - 1e-12 <= orb.v <= hi + 0.1 * (hi - lo) + 1e-12):
        return False
    dZ = b.Z - a.Z
    L = float(np.linalg.norm(dZ))
    if L == 0.0:
        return False
    # tangents oriented from a to b, scaled to the chord parameter s in [0, 1]
    ta = a.t * (L if a.t @ dZ >= 0 else -L)
    tb = b.t * (L if b.t @ dZ >= 0 else -L)
    Ts = a.orbit.T / a.Z[3]

    def cubic(f0, f1, d0, d1):
        # coefficients (highest first) of the Hermite cubic on [0, 1]
        return np.array([2 * (f0 - f1) + d0 + d1, 3 * (f1 - f0) - 2 * d0 - d1, d0, f0])

    pv = cubic(a.v, b.v, ta[4], tb[4])
    pT = cubic(a.Z[3], b.Z[3], ta[3], tb[3]) * Ts
    roots = np.roots(pv - np.array([0.0, 0.0, 0.0, orb.v]))
    tol = rtol * orb.T + 0.05 * abs(b.orbit.T - a.orbit.T)
    for x in roots:
        if abs(x.imag) < 1e-9 and -1e-9 <= x.real <= 1 + 1e-9:
            if abs(np.polyval(pT, x.real) - orb.T) < tol:
                return True
    return False


def _branch_name(br: Branch, taken: set) -> str:
    pats = [p.pattern for p in br.points if p.orbit.stable] or [p.pattern for p in br.points]
    name = max(set(pats), key=pats.count) if pats else "unnamed"
    base, i = name, 2
    while name in taken:
        name = f"{base}_{i}"
        i += 1
    return name


@interruptible
def diagram(law: CurvatureLaw | None = None, *, seed_vs=(0.15, 0.45, 0.6, 0.8),
            sweep_step: float = 0.05, h: float = H_SHOOT, max_depth: int = 1,
            progress: Callable[[], None] | None = None, cont_kw: dict | None = None,
            multistart: bool = True, resonant: bool = False) -> Diagram:
    """Continue every periodic branch found from the seeds (module docstring).

    Args:
        resonant: also continue seeds whose pattern is not one of the named ones
            (``resonant_*``: loops separated by several meander wavelengths, found near
            0.66 < v < 0.82); off by default because their long periods make them the
            costliest branches.
    """
    t0 = time.perf_counter()
    law = law or seed_law()
    model = GM(0.5, law)
    cont = Continuation(model, h=h, **(cont_kw or {}))
    dg = Diagram()
    # (i) coarse sweeps up and down, (ii) multi-start integration
    n = int(round(1.0 / sweep_step))
    vs_up = np.linspace(0.0, 1.0, n + 1)[1:-1]
    seeds = []
    # seeds need not be accurate: shorter transients than a real sweep
    for rec in sweep(vs_up, law, h=h, s_max=1500.0) + sweep(vs_up[::-1], law, h=h, s_max=1500.0):
        if rec.orbit is not None:
            seeds.append((rec.orbit, rec.pattern, "sweep"))
    if multistart:
        for v in seed_vs:
            found = []  # attractors at this v: most starts reach one already refined
            for u in _multistart_states():
                try:
                    orb, _ = find_orbit(GM(v, law), u, h=h, s_max=1500.0, known=found)
                except SolveError:
                    continue
                if orb is not None and all(orb is not o for o in found):
                    found.append(orb)
                    seeds.append((orb, name_orbit(GM(v, law), orb, crossings=False)[0], "multistart"))
    if progress:
        progress()
    t_seeds = time.perf_counter()
    # prefer seeds deep inside their stability range: sort by the largest multiplier
    seeds.sort(key=lambda s: float(np.max(np.abs(s[0].multipliers))))
    taken = set()
    queue = []
    for orb, pattern, how in seeds:
        if not resonant and pattern.startswith("resonant"):
            continue
        hit = [b for b in dg.branches if _on_branch(orb, b)]
        if hit:
            hit[0].found_by.add(how)
            continue
        try:
            br = cont.run(orb, pattern, origin=f"{how} seed at v={orb.v:.3g}")
        except SolveError as e:
            log.warning("continuation from the %s seed at v=%.3g failed: %s", how, orb.v, e)
            continue
        br.found_by = {how}
        br.name = _branch_name(br, taken)
        _rename(br)
        taken.add(br.name)
        dg.branches.append(br)
        dg.seeds.append(dict(branch=br.name, v=orb.v, period=orb.T, how=how))
        queue.extend((b, br, 1) for b in br.bifurcations)
        if progress:
            progress()
    # branch switching at symmetry-breaking and period-doubling points
    done = []
    while queue:
        bif, parent, depth = queue.pop(0)
        if depth > max_depth or bif.type not in ("symmetry_breaking", "period_doubling"):
            continue
        if bif.type == "symmetry_breaking" and not bif.point.orbit.sym:
            continue  # the end of an asymmetric branch, not a start
        if any(abs(bif.v - d) < 1e-7 for d in done):
            continue
        done.append(bif.v)
        ss = switch_start(model, bif)
        if ss is None:
            continue
        child_orb, tangent = ss
        kind = "asymmetric" if bif.type == "symmetry_breaking" else "period_doubled"
        try:
            br = cont.run(child_orb, f"{kind}_{parent.name}", tangent0=tangent,
                          origin=f"{bif.type} of {parent.name} at v={bif.v:.6f}")
        except (SolveError, np.linalg.LinAlgError) as e:
            log.warning("branch switching at v=%.6f failed: %s", bif.v, e)
            continue
        if len(br.points) < 3:
            continue
        if any(_on_branch(p.orbit, b) for b in dg.branches for p in br.points[2:4]):
            continue
        name, i = f"{kind}_{parent.name}", 2
        while name in taken:
            name, i = f"{kind}_{parent.name}_{i}", i + 1
        br.name = name
        br.found_by = {"branch switching"}
        _rename(br)
        taken.add(br.name)
        dg.branches.append(br)
        queue.extend((b, br, depth + 1) for b in br.bifurcations
                     if abs(b.v - bif.v) > 1e-6)
        if progress:
            progress()
    t1 = time.perf_counter()
    dg.wall_time = t1 - t0
    dg.timings = dict(seeds=t_seeds - t0, continuation=t1 - t_seeds)
    dg.corrections = cont.n_corrections
    return dg


def _rename(br: Branch) -> None:
    for b in br.bifurcations:
        b.branch = br.name


def _multistart_states():
    for x0 in (-1.0, 0.5, 2.0):
        for th in (0.3, 1.9, 3.5, 5.1):
            yield np.array([x0, 0.4, th])
