"""Continuation, bifurcation location, sweeps and the seed's pattern order (Fig. 5c)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from solver.gm.analysis import START, diagram, intervals, sweep
from solver.gm.continuation import Continuation
from solver.gm.model import GM
from solver.gm.orbits import find_orbit


def _continue_to(v_from, v_to, start=START, h=0.01):
    orb, _ = find_orbit(GM(v_from), start, h=h)
    lo, hi = sorted((v_from, v_to))
    cont = Continuation(GM(v_from), h=h, v_range=(lo - 1e-3 if v_to > v_from else v_to,
                                                  v_to if v_to > v_from else hi + 1e-3))
    br = cont.run(orb, "b")
    end = min(br.points, key=lambda p: abs(p.v - v_to))
    return orb, end


@pytest.mark.parametrize("v_from,v_to", [(0.1, 0.25), (0.8, 0.9)])
def test_continuation_retraces_direct_integration(v_from, v_to):
    orb, end = _continue_to(v_from, v_to)
    assert end.v == pytest.approx(v_to, abs=1e-12)
    direct, _ = find_orbit(GM(v_to), orb.u0)
    # the same discrete equations solved two ways: agreement to the Newton tolerances
    assert end.orbit.T == pytest.approx(direct.T, rel=1e-9)
    np.testing.assert_allclose(np.sort_complex(end.orbit.multipliers),
                               np.sort_complex(direct.multipliers), atol=1e-7)
    assert end.orbit.sym == direct.sym


def _w_fold(h):
    # a W-pattern orbit from a multi-start state (see solver.gm.analysis)
    orb, _ = find_orbit(GM(0.66), [-1.0, 0.4, 0.3], h=h)
    assert not orb.sym and abs(orb.winding) == 1
    cont = Continuation(GM(0.66), h=h, v_range=(0.64, 0.7), classify=False)
    br = cont.run(orb, "W")
    folds = [b for b in br.bifurcations if b.type == "fold"]
    assert len(folds) == 1
    return folds[0]


def test_fold_converges_with_the_mesh():
    f = {h: _w_fold(h) for h in (0.02, 0.01, 0.005)}
    d1 = abs(f[0.02].v - f[0.01].v)
    d2 = abs(f[0.01].v - f[0.005].v)
    # RK4: the located threshold converges at fourth order (ratio 16; allow 8)
    assert d2 < d1 / 8, (d1, d2)
    assert d2 < 1e-6
    # at the located fold a nontrivial multiplier is 1 and the branch turns (dv/ds = 0)
    fold = f[0.005]
    assert np.min(np.abs(np.array(fold.multipliers) - 1.0)) < 1e-6
    assert abs(fold.point.t[4]) < 1e-6
    # the seed's draft: W-pattern stable up to v = 0.673
    assert fold.v == pytest.approx(0.673, abs=1e-3)


@pytest.fixture(scope="module")
def dg():
    return diagram()


def _branch(dg, name):
    (b,) = [b for b in dg.branches if b.name == name]
    return b


@pytest.mark.slow
def test_diagram_finds_the_seven_main_branches(dg):
    names = {b.name for b in dg.branches}
    for n in ("translated_coiling", "alternating_loops", "W_pattern", "meanders",
              "asymmetric_alternating_loops", "asymmetric_meanders", "period_doubled_W_pattern"):
        assert n in names
    types = {b.type for b in dg.bifurcations}
    assert types == {"fold", "period_doubling", "torus", "symmetry_breaking"}


@pytest.mark.slow
def test_located_points_satisfy_their_defining_conditions(dg):
    for b in dg.bifurcations:
        mu = np.array(b.multipliers)
        orb = b.point.orbit
        if b.type == "period_doubling":
            assert np.min(np.abs(mu + 1)) < 1e-6
        elif b.type == "fold":
            assert np.min(np.abs(mu - 1)) < 1e-5
        elif b.type == "torus":
            assert np.all(np.abs(np.abs(mu) - 1) < 1e-6) and abs(mu[0].imag) > 1e-3
        elif b.type == "symmetry_breaking" and orb.sym:
            # eigenvalue -1 of the half-period map = +1 of the monodromy
            assert np.min(np.abs(np.array(orb.half_multipliers) + 1)) < 1e-6


@pytest.mark.slow
def test_stability_domains_match_the_seed(dg):
    W = _branch(dg, "W_pattern").stable_intervals()
    M = _branch(dg, "meanders").stable_intervals()
    A = _branch(dg, "alternating_loops").stable_intervals()
    C = _branch(dg, "translated_coiling").stable_intervals()
    assert len(W) == 1 and len(M) == 1 and len(A) == 1 and len(C) == 1
    (w0, w1), (m0, m1), (a0, a1), (c0, c1) = W[0], M[0], A[0], C[0]
    # seed draft: "W-pattern and meanders both stable in 0.554 < v < 0.673" (3 digits)
    assert w0 == pytest.approx(0.554, abs=1e-3) and w1 == pytest.approx(0.673, abs=1e-3)
    # W stable only inside the meanders' range
    assert m0 < w0 < w1 < m1
    # meanders destabilise (decreasing v) where alternating loops are stable, below the
    # W range: the W-pattern is skipped on a decreasing belt speed
    assert a0 < m0 < a1 and m0 < w0
    # coiling from v = 0; its domain overlaps the alternating loops' one (hysteresis)
    assert c0 == pytest.approx(0.0, abs=1e-12) and a0 < c1
    assert m1 > 0.99


@pytest.fixture(scope="module")
def sweeps():
    vs = np.linspace(0, 1, 101)
    up = sweep(vs)
    last = up[-1].orbit.u0 if up[-1].orbit is not None else np.array([1.0, 0.0, math.pi])
    down = sweep(vs[::-1], u_start=last + np.array([0.0, 1e-2, 0.0]))
    return intervals(up), intervals(down[::-1])


@pytest.mark.slow
def test_sweep_pattern_order_and_hysteresis(sweeps):
    up, down = sweeps
    order = [p for p, _, _ in up]
    assert order[0] == "steady_coiling" and order[-1] == "straight"
    main = [p for p in order if p in ("translated_coiling", "alternating_loops", "meanders")]
    assert main == ["translated_coiling", "alternating_loops", "meanders"]
    assert up[-1][1] == 1.0  # straight only at v = 1
    assert "W_pattern" not in [p for p, _, _ in down]
    # hysteresis: coiling -> loops on the way up above loops -> coiling on the way down
    end_up = {p: (a, b) for p, a, b in up}
    end_dn = {p: (a, b) for p, a, b in down}
    assert end_up["translated_coiling"][1] > end_dn["translated_coiling"][1]
    assert end_up["meanders"][0] > end_dn["meanders"][0]
    assert up != down


def test_multistart_states_reach_the_w_pattern_without_any_sweep():
    # the W-pattern is never met by the fine two-way sweep; integrations from the fixed
    # multi-start set at v = 0.6 reach it (and meanders): that is how diagram() seeds it
    from solver.gm.analysis import _multistart_states
    from solver.gm.orbits import name_orbit
    found = set()
    for u in _multistart_states():
        orb, _ = find_orbit(GM(0.6), u)
        found.add(name_orbit(GM(0.6), orb)[0])
    assert {"W_pattern", "meanders"} <= found


@pytest.mark.slow
def test_w_branch_found_by_multistart(dg):
    assert "multistart" in _branch(dg, "W_pattern").found_by


#: the thresholds of gm_bifurcation before the multiple-shooting continuation (single
#: shooting, commit 7fa0149), full digits: branch, type, v
THRESHOLDS_7FA0149 = """
W_pattern period_doubling 0.5540188626460759 | W_pattern fold 0.6734894877927573
alternating_loops symmetry_breaking 0.2886557081392794 | alternating_loops fold 0.5551423844619254
asymmetric_meanders period_doubling 0.5221171704666395 | asymmetric_meanders torus 0.5351912295181744
asymmetric_meanders fold 0.5396266150573279 | meanders symmetry_breaking 0.5242267859029823
period_doubled_W_pattern period_doubling 0.5569009097105252
period_doubled_W_pattern fold 0.5569046908776919
translated_coiling torus 0.3253424712254628 | translated_coiling fold 0.3325651270736058
"""


@pytest.mark.slow
def test_thresholds_unchanged_since_single_shooting(dg):
    # the same RK4 discretisation (h = 0.01), solved by another method and another walk
    # along the branches: the located points may move by the difference of the meshes
    # they are located on (uniform meshes cut at the segments, graded meshes regraded on
    # other points), a fraction of the discretisation error (~2e-10, h = 0.01 against
    # h = 0.005); 1e-9 is the tolerance asked for
    ref = {(b, t): float(v) for b, t, v in
           (item.split() for item in THRESHOLDS_7FA0149.replace("\n", "|").split("|") if item.strip())}
    assert len(ref) == 12
    got = {}
    for b in dg.bifurcations:
        got.setdefault((b.branch, b.type), []).append(b.v)
    assert set(got) == set(ref)
    for key, v in ref.items():
        assert len(got[key]) == 1, key
        assert got[key][0] == pytest.approx(v, abs=1e-9), key
