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
           h: float = 0.01, periods_in: int = 6, periods_out: int = 40, setup=None) -> dict:
    """A corner between two straight moves at speed v, turning at ``phase`` of the incoming stitch.

    The incoming move heads along +x, starting on the periodic orbit the straight move
    settles on from the coil (the GM's orbit at v, refined by Newton shooting), so that the
    stitch is steady when the path turns; it ends ``phase`` (0..1) of a period after the
    reference crossing of its ``periods_in``-th period (the section crossing farthest
    downstream, :func:`solver.gm.path._phase`). The outgoing move turns by ``turn_deg`` to
    the left (``sense`` = +1) or the right (-1) and lasts ``periods_out`` periods.

    Returns:
        the corner record of :func:`solver.studies.toolpath.laying.corner_records` (lengths
        in R_c), with both moves' patterns and settling.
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

def loop_events(theta: np.ndarray, s: np.ndarray):
    """Crossings of the tangent angle through multiples of 2 pi (loops of the trace): (s, direction +-1)."""
    lap = np.floor(theta / TWO_PI)
    idx = np.nonzero(np.diff(lap) != 0)[0]
    return s[idx + 1], np.sign(np.diff(lap)[idx])


def ramp_transitions(rate: float, v_from: float = 0.2, v_to: float = 0.7, law: CurvatureLaw | None = None,
                     h: float = 0.01, settle: float = 400.0) -> dict:
    """Where a linear ramp of the speed (dv/ds = ``rate``) changes the laid pattern.

    A straight move at ``v_from`` from the coil for an arc length ``settle`` (the translated
    coiling settles), then the speed rises linearly to ``v_to``. Translated coiling (loops all
    turning one way) gives way to alternating loops at the first loop that turns the other
    way; the alternating loops give way to meanders after their last loop (none laid
    before the ramp ends, or a whole period of the meanders... the ramp's end past it).

    Returns:
        dict: v at the two transitions (None if not seen), the ramp's length and the events.
    """
    law = law or seed_law()
    L = (v_to - v_from) / rate
    tr = integrate_path([Leg(settle, v_from, math.pi), Leg(L, v_from, math.pi, accel=rate)], law, h)
    s = tr.s
    es, ed = loop_events(tr.u[:, 2], s)
    out = {"rate": rate, "v_from": v_from, "v_to": v_to, "length": L, "v_tc_to_al": None, "v_al_to_m": None}
    ramp = es > settle
    if not np.any(ramp):
        return out
    main = ed[~ramp][-1] if np.any(~ramp) else ed[ramp][0]
    other = np.nonzero(ramp & (ed != main))[0]
    if other.size:
        out["v_tc_to_al"] = float(v_from + rate * (es[other[0]] - settle))
    last = es[-1]
    # the meanders are reached when no loop follows for the rest of the ramp (at least 2 periods of v ~ 0.6)
    if s[-1] - last > 40.0:
        out["v_al_to_m"] = float(v_from + rate * (last - settle))
    return out
