r"""Naming the periodic orbits of the geometrical model by the patterns they lay down.

An orbit is described by four integers and a flag, all computed from one period:

* ``winding`` :math:`w`: net turns of the tangent angle :math:`\theta` per period
  (the tangent of the trace is the tangent of the thread at contact,
  :math:`\partial_s\mathbf q = \mathbf t`, so this is also the trace's turning number);
* ``symmetric``: invariance under the mirror :math:`y \to -y` combined with a half-period
  shift, :math:`u(s + T/2) = R\,u(s) + 2\pi k e_\theta` (tested exactly by the shooting
  formulation, see :mod:`solver.gm.orbits`);
* ``loops``: loops of the trace per period, i.e. full turns of its tangent, counted as the
  crossings of :math:`\theta` through multiples of :math:`2\pi` (the tangent pointing
  upstream, along :math:`+\mathbf e_x`, which a meander never does); the number of
  self-intersections of the trace, which also counts crossings between neighbouring
  coils when they overlap (small v), is reported as ``crossings``;
* ``oscillations``: transverse oscillations per period, the local maxima of
  :math:`y(s)`, i.e. the sign changes of :math:`y' = \sin\theta` from + to -.

Rules, in order:

* ``straight``: no transverse motion (amplitude below 1e-6), the fixed point
  :math:`\mathbf t = -\mathbf e_x` that exists at v = 1;
* ``steady_coiling`` (v = 0) / ``translated_coiling`` (v > 0): :math:`|w| = 1`, one loop,
  one oscillation;
* ``meanders``: symmetric, w = 0, no loop, one oscillation;
* ``alternating_loops``: symmetric, w = 0, two loops of opposite turning (one on each
  side), three oscillations (a period close to three coiling periods);
* ``W_pattern``: asymmetric, :math:`|w| = 1`, one loop, two oscillations (a loop on one side
  at every second crest of a meander);
* ``asymmetric_meanders`` / ``asymmetric_alternating_loops``: the features of meanders or
  alternating loops without the symmetry (branches born at symmetry breaking);
* ``resonant_w{|w|}_l{loops}_o{osc}`` (plus ``_sym`` when symmetric): anything else, e.g.
  loops separated by several meander wavelengths, or period-doubled orbits.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from solver.gm.jit import JIT as _JIT

PATTERNS = ("steady_coiling", "translated_coiling", "alternating_loops", "W_pattern",
            "meanders", "straight")


@dataclass(frozen=True)
class Signature:
    """The features an orbit is named by."""

    winding: int
    symmetric: bool
    loops: int
    oscillations: int
    amplitude: float
    crossings: int = 0
    rmin: float = float("nan")

    def as_dict(self) -> dict:
        """The signature as a JSON-ready dict."""
        return dict(winding=self.winding, symmetric=self.symmetric, loops=self.loops,
                    oscillations=self.oscillations, amplitude=self.amplitude,
                    crossings=self.crossings, rmin=self.rmin)


@njit(**_JIT)
def _count_intersections(px, py, i0, i1):
    """Intersections of segments i in [i0, i1) with later, non-adjacent segments j > i + 1."""
    n = px.size - 1
    count = 0
    for i in range(i0, i1):
        ax, ay, bx, by = px[i], py[i], px[i + 1], py[i + 1]
        xmin = min(ax, bx)
        xmax = max(ax, bx)
        ymin = min(ay, by)
        ymax = max(ay, by)
        for j in range(i + 2, n):
            cx, cy, dx, dy = px[j], py[j], px[j + 1], py[j + 1]
            if max(cx, dx) < xmin or min(cx, dx) > xmax or max(cy, dy) < ymin or min(cy, dy) > ymax:
                continue
            d1 = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
            d2 = (bx - ax) * (dy - ay) - (by - ay) * (dx - ax)
            d3 = (dx - cx) * (ay - cy) - (dy - cy) * (ax - cx)
            d4 = (dx - cx) * (by - cy) - (dy - cy) * (bx - cx)
            if d1 * d2 < 0.0 and d3 * d4 < 0.0:
                count += 1
    return count


@njit(**_JIT)
def _period_features(traj, n):
    """(winding, amplitude, loops, oscillations, r_min) from the samples 0..n of one period."""
    two_pi = 2.0 * math.pi
    w = round((traj[n, 2] - traj[0, 2]) / two_pi)
    ymin = traj[0, 1]
    ymax = traj[0, 1]
    rmin = math.hypot(traj[0, 0], traj[0, 1])
    loops = 0
    osc = 0
    lap = math.floor(traj[0, 2] / two_pi)
    sn = math.sin(traj[0, 2])
    for i in range(1, n + 1):
        y = traj[i, 1]
        ymin = min(ymin, y)
        ymax = max(ymax, y)
        rmin = min(rmin, math.hypot(traj[i, 0], y))
        lap_i = math.floor(traj[i, 2] / two_pi)
        if lap_i != lap:
            loops += 1
        lap = lap_i
        sn_i = math.sin(traj[i, 2])
        if sn > 0.0 and sn_i <= 0.0:
            osc += 1
        sn = sn_i
    return int(w), 0.5 * (ymax - ymin), loops, osc, rmin


def signature(s: np.ndarray, traj: np.ndarray, v: float, T: float, symmetric: bool,
              n_periods: int, crossings: bool = True) -> Signature:
    """Features of an orbit sampled over ``n_periods`` full periods from s = 0.

    The crossings need three periods (they are counted on the middle one); the other
    features come from the first period, so one is enough when ``crossings`` is False.
    """
    n = (traj.shape[0] - 1) // n_periods  # samples per period
    w, amp, loops, osc, rmin = _period_features(np.ascontiguousarray(traj[:, :3]), n)
    ncross = -1
    if crossings and amp > 1e-6:
        # trace at the final time: q = r(s) - v s e_x (+ constant)
        mid = n * (n_periods // 2)
        ncross = int(_count_intersections(traj[:, 0] - v * s, np.ascontiguousarray(traj[:, 1]),
                                          mid, mid + n))
    return Signature(w, bool(symmetric), loops, osc, float(amp), ncross, float(rmin))


def classify(sig: Signature, v: float) -> str:
    """The pattern name of an orbit (rules in the module docstring)."""
    if sig.amplitude < 1e-6:
        return "straight"
    w = abs(sig.winding)
    if w == 1 and sig.loops == 1 and sig.oscillations == 1:
        return "steady_coiling" if v < 1e-12 else "translated_coiling"
    if sig.symmetric and w == 0 and sig.loops == 0 and sig.oscillations == 1:
        return "meanders"
    if sig.symmetric and w == 0 and sig.loops == 2 and sig.oscillations == 3:
        return "alternating_loops"
    if not sig.symmetric and w == 1 and sig.loops == 1 and sig.oscillations == 2:
        return "W_pattern"
    if not sig.symmetric and w == 0 and sig.loops == 0 and sig.oscillations == 1:
        return "asymmetric_meanders"
    if not sig.symmetric and w == 0 and sig.loops == 2 and sig.oscillations == 3:
        return "asymmetric_alternating_loops"
    return f"resonant_w{w}_l{sig.loops}_o{sig.oscillations}" + ("_sym" if sig.symmetric else "")
