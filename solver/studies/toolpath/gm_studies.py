r"""Studies of the geometrical model along tool paths: the checks the README quotes.

All in the GM's units (lengths R_c, arc length s = U_c t, speeds over U_c), from the
steady coil (:func:`solver.gm.path.coil_start`, a counter-clockwise coil):

* :func:`circle_frequency`: the frequency of the stitch laid along a circle of radius
  :math:`\rho` at speed v, against the straight line's at the same v (the belt). In the
  frame that turns with the nozzle's velocity the problem is autonomous (the substrate
  moves along :math:`+\mathbf e_x` and the frame rotates at :math:`\Omega = \pm v/\rho`), so
  the stitch is periodic there; its period is measured from the section crossings of the
  settled part (least squares over many periods, crossings located on the cubic Hermite
  interpolant), the same estimator on the line. Mirror-symmetric patterns (meanders,
  alternating loops) map :math:`\Omega \to -\Omega` onto themselves, so their frequency
  is even in :math:`\Omega` and the difference decays like :math:`\rho^{-2}`; translated
  coiling turns one way, the difference is odd and decays like :math:`\rho^{-1}`.
* :func:`corner`: one corner between two straight moves at the same speed, the turn at a
  chosen phase of the incoming stitch; :func:`corner_study` over phases and senses.
* :func:`ramp_transitions`: a straight move whose speed rises linearly; where the laid
  pattern changes (translated coiling to alternating loops: the first loop turning the other
  way; alternating loops to meanders: the last loop), against the quasi-static sweep.
"""
from __future__ import annotations

import math

import numpy as np

from solver.gm.curvature import CurvatureLaw, seed_law
from solver.gm.path import (
    Leg,
    OrbitCache,
    classify_leg,
    crossings,
    integrate_path,
    leg_derivatives,
    leg_frame,
    section_crossings,
)

TWO_PI = 2.0 * math.pi


def settled_period(tr, j: int, law: CurvatureLaw, k: int, skip: float = 0.5) -> float:
    """The period of leg j from its crossings after the fraction ``skip`` of the leg.

    Every k-th crossing is at the same phase of the stitch (k crossings a period); their
    times against their count are fitted by least squares over all k phases at once.
    """
    tau, U = leg_frame(tr, j)
    F = leg_derivatives(tr, j, tau, U, law)
    keep = tau >= skip * tau[-1]
    level = float(np.mean(U[keep, 1]))
    cr = crossings(tau, U, F, level)
    cr = cr[cr[:, 0] >= skip * tau[-1]]
    n = (cr.shape[0] // k) * k
    if n < 4 * k:
        raise ValueError("too few settled periods to measure the period")
    t = cr[-n:, 0].reshape(-1, k)
    m = np.arange(t.shape[0], dtype=float)
    # common slope (the period), one intercept per phase
    mc = m - m.mean()
    return float(np.sum(mc[:, None] * (t - t.mean(axis=0))) / (k * np.sum(mc * mc)))


def circle_frequency(v: float, rho: float, law: CurvatureLaw | None = None, h: float = 0.01,
                     periods: float = 240.0, sense: int = 1) -> dict:
    """Frequency of the stitch on a circle of radius rho against the line's, at speed v.

    Args:
        sense: +1 the path turns counter-clockwise (the coil's own sense), -1 clockwise.

    Returns:
        dict with the pattern, the line's and the circle's periods and frequencies (1/T,
        units U_c/R_c), ``df`` = f_circle - f_line and the relative ``df_rel``.
    """
    law = law or seed_law()
    cache = OrbitCache(law, h)
    line = _settle_line(v, law, h, cache)
    T0 = line["T"]
    L = periods * T0
    k = line["leg"].crossings_per_period
    tr_l = integrate_path([Leg(L, v, math.pi)], law, h)
    T_line = settled_period(tr_l, 0, law, k)
    tr_c = integrate_path([Leg(L, v, math.pi, omega=sense * v / rho)], law, h)
    lp = classify_leg(tr_c, 0, law, None)
    if not lp.settled:
        raise ValueError(f"the circle rho={rho:g} at v={v:g} did not settle: {lp.note}")
    T_c = settled_period(tr_c, 0, law, lp.crossings_per_period)
    return {"v": v, "rho": rho, "sense": sense, "pattern_line": line["pattern"], "pattern_circle": lp.pattern,
            "T_line": T_line, "T_circle": T_c, "f_line": 1.0 / T_line, "f_circle": 1.0 / T_c,
            "df": 1.0 / T_c - 1.0 / T_line, "df_rel": T_line / T_c - 1.0, "T_orbit": T0}


def _settle_line(v, law, h, cache, periods: float = 60.0):
    """The pattern and period a straight move at v settles on from the coil (GM orbit)."""
    from solver.gm.analysis import START
    from solver.gm.model import GM
    from solver.gm.orbits import find_orbit

    orb, _ = find_orbit(GM(v, law), START.copy(), h=h)
    tr = integrate_path([Leg(periods * orb.T, v, math.pi)], law, h)
    lp = classify_leg(tr, 0, law, cache)
    if not lp.settled:
        raise ValueError(f"the line at v={v:g} did not settle in {periods:g} periods")
    return {"pattern": lp.pattern, "T": lp.T, "leg": lp}


def decay_rate(rhos, dfs) -> float:
    """Least-squares slope p of log|df| against log rho (df ~ rho^-p)."""
    return float(-np.polyfit(np.log(np.asarray(rhos, float)), np.log(np.abs(np.asarray(dfs, float))), 1)[0])


# -- corners ----------------------------------------------------------------------------------------

def _unit_setup(law, h):
    """A laying setup whose SI units are the GM's: R_c = U_c = 1 (nu = g = 1), one coil at H = 1."""
    from solver.framework.units import Scales
    from solver.studies.stitch import Coil
    from solver.studies.toolpath.laying import Setup

    st = Setup(None, Scales(1.0, 1.0), 1.0, None, law=law, h=h)
    st.coils[1.0] = Coil(1.0, 1.0, 1.0, 1.0, 1.0, 0.01)
    return st


def corner(v: float, turn_deg: float, phase: float, sense: int = 1, law: CurvatureLaw | None = None,
           h: float = 0.01, periods_in: int = 6, periods_out: int = 40, setup=None, keep_trace: bool = False) -> dict:
    """A corner between two straight moves at speed v, turning at ``phase`` of the incoming stitch.

    The incoming move heads along +x, starting on the periodic orbit the straight move
    settles on from the coil (the GM's orbit at v, refined by Newton shooting), so that the
    stitch is steady when the path turns; it ends ``phase`` (0..1) of a period after the
    reference crossing of its ``periods_in``-th period (the section crossing farthest
    downstream, :func:`solver.gm.path._phase`). The outgoing move turns by ``turn_deg`` to
    the left (``sense`` = +1) or the right (-1) and lasts ``periods_out`` periods.

    Returns:
        the corner record of :func:`solver.studies.toolpath.laying.corner_records` (lengths
        in R_c), with both moves' patterns and settling (and, with ``keep_trace``, the laid
        thread ``trace`` and the corner's position ``corner_xy``).
    """
    from solver.studies.toolpath.geometry import Move, ToolPath
    from solver.studies.toolpath.laying import lay

    law = law or seed_law()
    setup = setup or _unit_setup(law, h)
    cache = setup.orbits.setdefault((law.code, tuple(law.params), h), OrbitCache(law, h))
    line = _settle_line(v, law, h, cache)
    T = line["T"]
    k = line["leg"].crossings_per_period
    orb = next(r["orbit"] for r in cache.orbits[v] if abs(r["T"] - T) < 1e-9 * T)
    u0 = np.array([-orb.u0[0], -orb.u0[1], orb.u0[2] + math.pi])     # the belt's orbit turned by pi
    # a pre-run along +x: its crossings give the reference phase
    L_pre = (periods_in + 2) * T
    tr = integrate_path([Leg(L_pre, v, math.pi)], law, h, u0=u0)
    tau, U = leg_frame(tr, 0)
    F = leg_derivatives(tr, 0, tau, U, law)
    _, cr, _ = section_crossings(tau, U, F, 1e-4)
    per = cr[(cr[:, 0] >= (periods_in - 1) * T)][:k]
    ref = float(per[int(np.argmax(per[:, 1])), 0])
    s_in = ref + (phase % 1.0) * T
    a = math.radians(turn_deg) * (1 if sense > 0 else -1)
    P1 = (v * s_in, 0.0)
    L_out = periods_out * T * v
    P2 = (P1[0] + L_out * math.cos(a), P1[1] + L_out * math.sin(a))
    path = ToolPath([Move("line", (0.0, 0.0), P1, v, 1.0), Move("line", P1, P2, v, 1.0)], "corner")
    res = lay(path, setup, u0=u0)
    c = res["corners"][0]
    c.update(v=v, phase=phase % 1.0, period=T, segments=[{k2: s[k2] for k2 in ("pattern", "settled", "settle_si",
                                                                               "width_si")} for s in res["segments"]])
    if keep_trace:
        c.update(trace=res["laid"].trace, corner_xy=P1)
    return c


def corner_study(v: float, turn_deg: float = 90.0, phases: int = 8, senses=(1, -1), law: CurvatureLaw | None = None,
                 h: float = 0.01, **kw) -> dict:
    """:func:`corner` at ``phases`` equally spaced phases and both senses; the ranges (lengths in R_c)."""
    law = law or seed_law()
    setup = _unit_setup(law, h)
    runs = [corner(v, turn_deg, i / phases, s, law, h, setup=setup, **kw) for s in senses for i in range(phases)]

    def rng(key):
        x = [r[key] for r in runs if r[key] is not None]
        return [min(x), max(x)] if x else None

    return {"v": v, "turn_deg": turn_deg, "runs": runs, "overshoot_R_c": rng("overshoot_si"),
            "outer_reach_R_c": rng("outer_reach_si"), "settle_R_c": rng("settle_si"),
            "patterns_out": sorted({r["pattern_out"] for r in runs}),
            "unsettled": sum(r["settle_si"] is None for r in runs)}


# -- speed ramps ------------------------------------------------------------------------------------

#: where the patterns of a belt that speeds up lose their stability (docs/gm.md, h = 0.01):
#: translated coiling at its torus point, alternating loops and the W-pattern at their folds
THRESHOLDS = {("translated_coiling", "alternating_loops"): 0.325342471,
              "alternating_loops": 0.555142384, "W_pattern": 0.673489488}


def loop_events(theta: np.ndarray, s: np.ndarray):
    """Crossings of the tangent angle (belt frame) through multiples of 2 pi: (s, direction +-1).

    These are the loops of the trace, as :mod:`solver.gm.patterns` counts them.
    """
    lap = np.floor(theta / TWO_PI)
    idx = np.nonzero(np.diff(lap) != 0)[0]
    return s[idx + 1], np.sign(np.diff(lap)[idx])


def label_loops(s, Theta, min_run: int = 3):
    """The patterns laid along a straight move, from its loops, as runs of at least ``min_run``.

    Between two consecutive loops the trace is translated coiling when they turn the same way
    with one oscillation between them, the W-pattern with two, alternating loops when they
    turn opposite ways; after the last loop, meanders (if at least ``min_run`` oscillations
    follow). Returns runs [pattern, s_seen, n_intervals], s_seen where the pattern is first
    seen: the loop that closes the run's first interval (the first loop turning the other way
    for alternating loops), or the last loop for the meanders.
    """
    es, ed = loop_events(Theta, s)
    sn = np.sin(Theta)
    mx = s[1:][(sn[:-1] > 0) & (sn[1:] <= 0)]
    n_osc = np.diff(np.searchsorted(mx, es, side="right")) if es.size > 1 else np.zeros(0, int)
    labs = []
    for i in range(1, es.size):
        if ed[i] != ed[i - 1]:
            labs.append("alternating_loops")
        elif n_osc[i - 1] <= 1:
            labs.append("translated_coiling")
        elif n_osc[i - 1] == 2:
            labs.append("W_pattern")
        else:
            labs.append("other")
    runs = []
    for i, lab in enumerate(labs):
        if runs and runs[-1][0] == lab:
            runs[-1][2] += 1
        else:
            runs.append([lab, float(es[i + 1]), 1])
    runs = [r for r in runs if r[2] >= min_run and r[0] != "other"]
    merged = []
    for r in runs:
        if merged and merged[-1][0] == r[0]:
            merged[-1][2] += r[2]
        else:
            merged.append(r)
    tail = int(np.sum(mx > es[-1])) if es.size else int(mx.size)
    if tail >= min_run:
        merged.append(["meanders", float(es[-1]) if es.size else float(s[0]), tail])
    return merged


def ramp_transitions(rate: float, v_from: float = 0.2, v_to: float = 0.75, law: CurvatureLaw | None = None,
                     h: float = 0.01, settle: float = 400.0, dv: float | None = None, u0=None) -> dict:
    """The pattern changes along a straight move whose speed rises from ``v_from`` to ``v_to``.

    The move first runs at ``v_from`` for an arc length ``settle`` (from the coil, or from
    ``u0``), then the speed rises at dv/ds = ``rate``: smoothly (one leg with that
    acceleration) or, with ``dv``, as a staircase of moves at constant speed, dv apart (what
    a G-code file of moves with rising feed rates does). Patterns along the way are read
    from the loops (:func:`label_loops`).

    Returns:
        dict with ``runs`` ([pattern, v at its start, intervals]), ``transitions``
        ([from, to, v]) and ``lags`` (v of each transition minus where the old pattern
        loses stability, :data:`THRESHOLDS`).
    """
    law = law or seed_law()
    L = (v_to - v_from) / rate
    legs = [Leg(settle, v_from, math.pi)]
    if dv is None:
        legs.append(Leg(L, v_from, math.pi, accel=rate))
    else:
        n = max(1, int(round((v_to - v_from) / dv)))
        legs += [Leg(dv / rate, v_from + (i + 1) * (v_to - v_from) / n, math.pi) for i in range(n)]
    tr = integrate_path(legs, law, h, u0=u0)
    s = tr.s

    def v_at(x):
        x = np.asarray(x, float) - settle
        if dv is None:
            return float(v_from + rate * max(x, 0.0))
        k = np.floor(max(x, 0.0) / (dv / rate) + 1e-12) + (1 if x > 0 else 0)
        return float(min(v_from + k * dv, v_to))

    runs = label_loops(s, tr.u[:, 2] - math.pi)
    runs = [[p, v_at(x), n] for p, x, n in runs]
    trans = [[a[0], b[0], b[1]] for a, b in zip(runs, runs[1:])]
    lags = []
    for a, b, v in trans:
        thr = THRESHOLDS.get((a, b), THRESHOLDS.get(a))
        if thr is not None:
            lags.append([a, b, v - thr])
    return {"rate": rate, "dv": dv, "v_from": v_from, "v_to": v_to, "length": L, "runs": runs,
            "transitions": trans, "lags": lags}
