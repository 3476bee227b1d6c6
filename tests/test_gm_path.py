"""The geometrical model along a tool path (:mod:`solver.gm.path`, :mod:`solver.studies.toolpath.gm_studies`).

Units are the GM's (R_c, arc length U_c t, speeds over U_c). Laying runs use a setup whose
coil is given (R_c = U_c = 1), so no FE solve is needed here.
"""
import math
import time

import numpy as np
import pytest

from solver.gm import kernels
from solver.gm.analysis import START
from solver.gm.curvature import seed_law
from solver.gm.model import GM, trace
from solver.gm.orbits import find_orbit
from solver.gm.path import Leg, OrbitCache, classify_leg, integrate_path
from solver.studies.toolpath.builtin import build
from solver.studies.toolpath.geometry import Move, ToolPath
from solver.studies.toolpath.gm_studies import _unit_setup, circle_frequency, corner, decay_rate, ramp_transitions
from solver.studies.toolpath.laying import lay

LAW = seed_law()


def rot(a, xy):
    c, s = math.cos(a), math.sin(a)
    return np.column_stack([c * xy[:, 0] - s * xy[:, 1], s * xy[:, 0] + c * xy[:, 1]])


@pytest.mark.parametrize("v", [0.15, 0.3, 0.8])
def test_a_straight_move_is_the_belt_turned_to_its_direction(v):
    """A line heading beta at speed v is gm_orbit's belt at v turned by beta + pi (the substrate runs backwards).

    Pointwise: the nozzle-frame states, rotated back, equal a belt-frame integration from
    START with the same RK4 steps to 1e-9 (the two differ by round-off only: the substrate
    velocity is (v cos a, v sin a) instead of (v, 0); measured 1e-12). The laid thread
    equals the belt's trace q(s, t) turned by the same angle (1e-9). The leg's pattern is
    gm_orbit's, and its period equals gm_orbit's orbit to 1e-9 (both Newton-refined orbits
    of the same discrete map; measured 1e-13).
    """
    L = 60 * 2 * math.pi
    orb, _ = find_orbit(GM(v, LAW), START.copy())
    from solver.gm.orbits import name_orbit
    pattern, _ = name_orbit(GM(v, LAW), orb, crossings=False)
    for beta_deg in (0, 30, 90, 135, 200):
        alpha = math.radians(beta_deg) + math.pi
        tr = integrate_path([Leg(L, v, alpha)], LAW, 0.01)
        n = tr.u.shape[0] - 1
        ref = np.empty((n + 1, 3))
        kernels.integrate(START.copy(), v, L / n, n, LAW.code, LAW.params, 0.0, np.empty((0, 4)), ref)
        back = rot(-alpha, tr.u[:, :2])
        assert np.max(np.abs(back - ref[:, :2])) < 1e-9
        assert np.max(np.abs(tr.u[:, 2] - alpha - ref[:, 2])) < 1e-9
        # the trace: substrate frame q = P + r against the belt's q(s, t) at the last time, turned
        q_belt = trace(ref, tr.s, v)
        q_belt[:, 0] -= v * tr.s[-1]           # the belt's frame carried back to the substrate's origin
        assert np.max(np.abs(tr.trace() - rot(alpha, q_belt))) < 1e-9
        lp = classify_leg(tr, 0, LAW, OrbitCache(LAW))
        assert lp.settled and lp.pattern == pattern
        assert abs(lp.T - orb.T) < 1e-9


def test_sign_convention_thread_laid_at_u_c_behind_the_nozzle():
    """With w = -V_n/U_c the laid thread moves at U_c over the substrate and trails the nozzle.

    The thread is laid at the laying speed relative to the substrate: |dq/ds| = 1 (finite
    differences of the RK4 states, error O(h^2) ~ 1e-4 with h = 0.01; with the opposite sign
    of w it would be |t + 2w|, up to 1 + 2v). On a settled straight move heading +x the
    contact point lies behind the nozzle on average (the belt's contact lies downstream).
    """
    v = 0.45
    tr = integrate_path([Leg(400.0, v, math.pi)], LAW, 0.01)
    q = tr.trace()
    speed = np.hypot(*np.diff(q, axis=0).T) / np.diff(tr.s)
    assert np.max(np.abs(speed - 1.0)) < 2e-4
    settled = tr.s > 200
    assert np.mean(tr.u[settled, 0]) < -0.1
    # the nozzle moved v s along +x
    assert tr.nozzle[-1] == pytest.approx([v * 400.0, 0.0], abs=1e-9)


def test_circle_tends_to_the_belt_odd_for_coiling_even_for_symmetric_patterns():
    """The stitch's frequency on a circle of radius rho tends to the belt's: |df| ~ rho^-p.

    Translated coiling (v = 0.15) turns one way: df is odd in the circle's sense and p = 1;
    alternating loops (v = 0.45) are mirror-symmetric: df is even and p = 2 (measured 1.002,
    0.999 and 2.016). Tolerances: p within 0.1 of 1 and 2 (the fit over rho = 5..40 carries
    the next order, ~ 1/rho relative); the odd part of df for coiling within 2 % of df, the
    even part for loops within 1e-6 relative of df (the mirror map is exact up to round-off
    and the period estimator's 1e-9).
    """
    rhos = (5.0, 10.0, 20.0, 40.0)
    tc = {s: [circle_frequency(0.15, r, LAW, periods=120, sense=s) for r in rhos] for s in (1, -1)}
    al = {s: [circle_frequency(0.45, r, LAW, periods=120, sense=s) for r in (10.0, 20.0)] for s in (1, -1)}
    for s in (1, -1):
        assert all(r["pattern_circle"] == "translated_coiling" for r in tc[s])
        assert abs(decay_rate(rhos, [r["df"] for r in tc[s]]) - 1.0) < 0.1
    for a, b in zip(tc[1], tc[-1]):
        assert a["df"] * b["df"] < 0 and abs(a["df"] + b["df"]) < 0.02 * abs(a["df"])
    for a, b in zip(al[1], al[-1]):
        assert a["pattern_circle"] == "alternating_loops"
        assert abs(a["df"] - b["df"]) < 1e-6 * abs(a["df"])
    assert abs(decay_rate((10.0, 20.0), [r["df"] for r in al[1]]) - 2.0) < 0.1


def test_corner_left_and_right_are_mirror_images_half_a_period_apart():
    """Meanders (v = 0.9) are mirror-symmetric with a half-period shift, so a left turn at phase p
    lays the mirror image of a right turn at p + 1/2: same outer reach, overshoot and settle
    (to 1e-6 R_c: the incoming moves start on the GM's refined orbit, which repeats to 1e-9;
    measured 2e-9). And a turn does cost something: overshoot > 0 and a settling distance
    longer than one wavelength.
    """
    st = _unit_setup(LAW, 0.01)
    a = corner(0.9, 90.0, 0.125, +1, LAW, periods_out=30, setup=st)
    b = corner(0.9, 90.0, 0.625, -1, LAW, periods_out=30, setup=st)
    for k in ("outer_reach_si", "overshoot_si", "settle_si"):
        assert abs(a[k] - b[k]) < 1e-6, (k, a[k], b[k])
    assert a["sense"] == "left" and b["sense"] == "right"
    assert a["pattern_in"] == a["pattern_out"] == "meanders"
    assert a["overshoot_si"] > 0.05 and a["settle_si"] > 0.9 * a["period"]


def test_slow_staircase_ramp_lays_the_sweep_patterns():
    """Moves at speeds 0.005 apart (the gm_sweep grid), each long enough to settle, from the coil at 0.2:

    the thread lays gm_sweep's up-sweep patterns, changing at the same grid values
    (translated coiling to alternating loops at 0.325, alternating loops to meanders at
    0.555; docs/gm.md), i.e. the quasi-static limit.
    """
    r = ramp_transitions(0.005 / 200.0, v_from=0.2, v_to=0.6, law=LAW, dv=0.005)
    assert [t[:2] for t in r["transitions"]] == [["translated_coiling", "alternating_loops"],
                                                 ["alternating_loops", "meanders"]]
    assert r["transitions"][0][2] == pytest.approx(0.325, abs=1e-9)
    assert r["transitions"][1][2] == pytest.approx(0.555, abs=1e-9)


def test_smooth_ramp_delays_the_fold_less_as_it_slows():
    """A smooth ramp lags the alternating loops' fold (0.555142) less the slower it is (slow passage
    through a saddle-node), but leaves translated coiling late even when slow: about 0.005
    past its torus point (0.325342) at any rate below 1e-3 (a delayed loss of stability:
    nothing kicks the thread off the coiling that has just become unstable; the sweep's 1e-6
    kicks and a staircase's speed jumps do). Measured lags: fold 0.0114, 0.0056, 0.0006 at
    1e-3, 3e-4, 1e-5; torus 0.0078, 0.0057, 0.0052.
    """
    lags = {}
    for rate in (1e-3, 3e-4, 1e-5):
        r = ramp_transitions(rate, 0.2, 0.6, LAW)
        lags[rate] = {tuple(x[:2]): x[2] for x in r["lags"]}
    fold = [next(v for k, v in lags[r].items() if k[0] == "alternating_loops") for r in (1e-3, 3e-4, 1e-5)]
    assert fold[0] > fold[1] > fold[2] > -0.002 and fold[2] < 0.002
    torus = [lags[r][("translated_coiling", "alternating_loops")] for r in (1e-3, 3e-4, 1e-5)]
    assert all(0.003 < x < 0.012 for x in torus)


def test_100_moves_under_five_seconds():
    """A zigzag of 100 moves (90 degree corners, translated coiling at v = 0.15, 6 R_c long, about six
    periods each): integrated, named and measured by the GM in under 5 s (the compiled kernels warm:
    a first small path before the clock)."""
    st = _unit_setup(LAW, 0.01)
    lay(build("zigzag:corner=90,leg=6,speed=0.15,legs=3"), st)
    t0 = time.perf_counter()
    res = lay(build("zigzag:corner=90,leg=6,speed=0.15,legs=100"), st)
    took = time.perf_counter() - t0
    assert took < 5.0, took
    assert len(res["segments"]) == 100 and len(res["corners"]) == 99
    assert sum(s["settled"] for s in res["segments"]) >= 90


def test_short_moves_say_so_and_fast_ones_lay_straight():
    st = _unit_setup(LAW, 0.01)
    res = lay(ToolPath([Move("line", (0.0, 0.0), (3.0, 0.0), 0.45, 1.0),
                        Move("line", (3.0, 0.0), (203.0, 0.0), 1.2, 1.0)], "t"), st)
    a, b = res["segments"]
    assert a["pattern"] == "not_settled" and not a["settled"] and "too short to settle" in a["note"]
    assert a["period_si"] is None and a["width_si"] is None
    assert b["pattern"] == "straight" and b["V_over_U_c"] == pytest.approx(1.2)
    assert any("1 of 2 moves are at or above the laying speed" in w for w in res["warnings"])
    assert any("too short for the stitch to settle" in w for w in res["warnings"])
    fast = lay(ToolPath([Move("line", (0.0, 0.0), (50.0, 0.0), 1.5, 1.0)], "t"), st)
    assert any(w.startswith("every move is at or above the laying speed") for w in fast["warnings"])


def test_a_new_height_keeps_the_thread_where_it_is():
    """At a change of fall height the GM's units change (R_c, U_c), the laid thread does not jump.

    Two coils given by hand (R_c 1 and 2, U_c 1 and 1.5): the trace is continuous at the
    boundary (its last step before and first after are each at most one RK4 step of arc
    length long, 0.01 R_c of the larger coil), and the second move's V/U_c is its own.
    """
    from solver.studies.stitch import Coil
    st = _unit_setup(LAW, 0.01)
    st.coils[2.0] = Coil(2.0, 1.5, 2.0, 0.75, 1.0, 0.01)
    path = ToolPath([Move("line", (0.0, 0.0), (40.0, 0.0), 0.45, 1.0),
                     Move("line", (40.0, 0.0), (40.0, 120.0), 0.45, 2.0)], "t")
    res = lay(path, st)
    laid = res["laid"]
    assert res["segments"][1]["V_over_U_c"] == pytest.approx(0.3)
    assert res["segments"][1]["R_c_si"] == 2.0
    steps = np.hypot(*np.diff(laid.trace, axis=0).T)
    assert steps.max() < 0.03
    assert len(res["coils"]) == 2
