"""The inverse question of the stitch predictor: the belt speed that lays a pattern with a wavelength.

On the GM's up sweep (:class:`solver.studies.stitch_table.GMTable`) the wavelength v T(v)
of a pattern is bracketed on the grid and refined on exact orbits (:func:`design_speeds`);
each solution is ranked by its margin to the nearest change of pattern
(:func:`clean_windows`). :func:`wavelength_range` says which wavelengths a pattern can have.
"""
from __future__ import annotations

import logging
import math

import numpy as np

from solver.errors import SolveError
from solver.studies.stitch import FE_ONSET, Coil
from solver.studies.stitch_table import GMTable, branch_of

log = logging.getLogger(__name__)


def clean_windows(table: GMTable, pattern: str) -> list[tuple[float, float]]:
    """The v ranges where ``pattern`` is the only attracting pattern the GM table knows of.

    Grid values where the up sweep lays ``pattern``, the down sweep the same, and no branch
    of :attr:`GMTable.others` exists; each run stands for the range half-way to its
    neighbours (:meth:`GMTable.edges`). Ranges are cut at the FE rod's onset of meandering,
    V_c/U_c = FE_ONSET[0], where the GM's meanders outlive the rod's.
    """
    up, dn = (np.array([branch_of(x) for x in table.grid(k)[0]], dtype=object) for k in ("up", "down"))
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
        if st is None or branch_of(st.pattern) != pattern or st.T is None:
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
