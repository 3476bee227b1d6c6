"""``path --model rod``: the substrate's motion under the nozzle, the analysis of a move's records, the rod itself.

Fast: the motion (:mod:`solver.studies.toolpath.rod_motion`) against its definitions and
against ``belt``'s own ramp; the move analysis (:mod:`solver.studies.toolpath.rod_segments`)
on geometrical-model trajectories, whose pattern and period are known from the GM's
Newton-refined orbits. Slow: the rod along a straight line against ``belt`` at three
headings (24 P3 cells, translated coiling), within the time-stepping error measured by
halving the tolerance.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from solver.studies.toolpath.builtin import build
from solver.studies.toolpath.geometry import Move, ToolPath
from solver.studies.toolpath.rod_motion import PathMotion, smoothstep, smoothstep_integral

# -- the motion ------------------------------------------------------------------------------------------------


def _zigzag_with_feed_change():
    """Three moves: a corner of 90 degrees, then a feed change along a straight line (rod units)."""
    return ToolPath([Move("line", (0.0, 0.0), (3.0, 0.0), 0.1), Move("line", (3.0, 0.0), (3.0, 4.0), 0.1),
                     Move("line", (3.0, 4.0), (3.0, 6.0), 0.05)])


def test_smoothstep_and_its_integral():
    x = np.linspace(0, 1, 2001)
    S, F = smoothstep(x), smoothstep_integral(x)
    assert S[0] == 0 and S[-1] == 1 and F[-1] == pytest.approx(0.5, abs=1e-15)
    # symmetric: S(x) + S(1 - x) = 1 (what keeps a blend on the path after its window)
    assert np.max(np.abs(S + S[::-1] - 1)) < 1e-14
    # F' = S (the trapezoid rule's error, h^2/12 max|S''| = 2.5e-7 h... measured well below)
    assert np.max(np.abs(np.gradient(F, x)[1:-1] - S[1:-1])) < 1e-6


def test_blends_are_smooth_and_bring_the_nozzle_back_onto_the_path():
    """Velocity = d(position)/dt, continuous with its first two derivatives; back on the path after each blend.

    Central differences of the position at step 1e-4 agree with the velocity to their own
    error, O(dt^2 |a'|) < 1e-7 here. The velocity's jumps are blended: the largest change
    over a step of 1e-4 is the acceleration's 15 |dv| / (8 tau) times the step, not |dv|.
    The blend cuts the corner by exactly 5 |dv| tau / 64 at the corner's time.
    """
    tp = _zigzag_with_feed_change()
    m = PathMotion(tp, 1.0, 1.0, ramp=4.0, blend=0.5)
    assert [j.after for j in m.junctions] == [0, 1, 2]
    assert [j.tau for j in m.junctions] == [4.0, 0.5, 0.5]
    t = np.linspace(1e-3, m.t_end - 1e-3, 40001)
    dt = 1e-4
    P = m.nozzle_positions(np.concatenate([t - dt, t + dt]))
    V = np.array([m.nozzle_velocity(x) for x in t])
    fd = (P[t.size:] - P[:t.size]) / (2 * dt)
    assert np.max(np.abs(fd - V)) < 1e-7
    step = np.abs(np.diff(V, axis=0)).max()
    assert step < 1.1 * 15 / 8 * 0.1 * math.sqrt(2) / 0.5 * (t[1] - t[0])
    for j in m.junctions:
        for edge in (j.t - 0.5 * j.tau, j.t + 0.5 * j.tau):
            # the acceleration is continuous at the blend's edges (S'(0) = S'(1) = 0)
            a_in = (m.nozzle_velocity(edge) - m.nozzle_velocity(edge - 1e-6)) / 1e-6
            a_out = (m.nozzle_velocity(edge + 1e-6) - m.nozzle_velocity(edge)) / 1e-6
            assert np.max(np.abs(a_in - a_out)) < 1e-4
        after = j.t + 0.5 * j.tau + 1e-9
        assert np.max(np.abs(m.nozzle_position(after) - m.nominal_position(after))) < 1e-12
        if j.after > 0:
            cut = np.hypot(*(m.nozzle_position(j.t) - m.nominal_position(j.t)))
            assert cut == pytest.approx(5 / 64 * np.hypot(*j.dv) * j.tau, rel=1e-12)
    assert np.allclose(m.nozzle_position(m.t_end), tp.moves[-1].end, atol=1e-12)
    # the substrate moves against the nozzle
    assert m.velocity(10.0) == pytest.approx(tuple(-m.nozzle_velocity(10.0)))
    assert m.displacement(10.0) == pytest.approx(tuple(-(m.nozzle_position(10.0) - np.zeros(2))))


def test_a_line_heading_180_degrees_moves_the_substrate_as_belt_does():
    """The belt's ramp (BeltSpeed: a smoothstep from rest over the ramp) is the motion's start to round-off."""
    from solver.rod.scenes.belt import BeltSpeed

    V, ramp = 0.3, 2.5
    m = PathMotion(ToolPath([Move("line", (0.0, 0.0), (-30.0, 0.0), V)]), 1.0, 1.0, ramp=ramp, blend=0.1)
    b = BeltSpeed(V)
    b.set_ramp(0.0, ramp, 0.0, 0.0)
    for t in np.linspace(0.0, 40.0, 401):
        vx, vy = m.velocity(t)
        X, Y = m.displacement(t)
        assert vx == pytest.approx(b.speed(t), abs=1e-14) and abs(vy) < 1e-15
        assert X == pytest.approx(b.position(t), abs=1e-12) and abs(Y) < 1e-14
    assert m.ramp_end == ramp and m.t_off == 0.5 * ramp


def test_jumps_blends_shortened_and_breakpoints():
    """Jump mode: the earlier move's velocity up to and at the corner, the later one's after it; short moves
    shorten the blends to half the shorter move; the integration stops at every move boundary and blend edge."""
    tp = _zigzag_with_feed_change()
    m = PathMotion(tp, 1.0, 1.0, ramp=4.0, blend=0.5, mode="jump")
    tc = m.starts[1]
    assert m.jumps() == [tc, m.starts[2]]
    assert np.allclose(m.nozzle_velocity(tc), [0.1, 0.0]) and np.allclose(m.nozzle_velocity(tc + 1e-12), [0, 0.1])
    assert np.allclose(m.nozzle_position(tc), (3.0, 0.0))
    short = ToolPath([Move("line", (0.0, 0.0), (1.0, 0.0), 0.1), Move("line", (1.0, 0.0), (1.0, 0.1), 0.1),
                      Move("line", (1.0, 0.1), (2.0, 0.1), 0.1)])
    ms = PathMotion(short, 1.0, 1.0, ramp=30.0, blend=5.0)
    assert ms.ramp == 10.0 and [j.tau for j in ms.junctions[1:]] == [0.5, 0.5]
    bp = ms.breakpoints()
    assert set(np.round(ms.starts[1:], 12)) <= set(np.round(bp, 12)) and bp[-1] == ms.t_end
    assert np.all(np.diff(bp) > 0)
    # a move's window leaves its blends out
    a, b = ms.window(1)
    assert a == pytest.approx(ms.starts[1] + 0.25) and b == pytest.approx(ms.starts[2] - 0.25)


def test_circle_turns_the_substrate_continuously():
    """On an arc the velocity turns at the nozzle's rate; no junction where it joins a full turn."""
    tp = build("circle:radius=5,speed=0.5,turns=2")
    m = PathMotion(tp, 1.0, 1.0, ramp=2.0, blend=0.3)
    assert len(m.junctions) == 1
    t = m.t_off + 5.0
    v = m.nozzle_velocity(t)
    assert np.hypot(*v) == pytest.approx(0.5, rel=1e-12)
    assert np.hypot(*(m.nozzle_position(t) - np.asarray(tp.moves[0].center))) == pytest.approx(5.0, rel=1e-12)


# -- the move analysis on GM trajectories ----------------------------------------------------------------------

@pytest.mark.parametrize("v,pattern", [(0.15, "translated_coiling"), (0.45, "alternating_loops"), (0.8, "meanders")])
@pytest.mark.parametrize("heading", [0.0, 0.7])
def test_move_analysis_names_the_gm_orbits(v, pattern, heading):
    """The rod's analysis of records, fed a GM trajectory (units R_c = U_c = 1, T_c = 2 pi), finds the GM's orbit.

    Its pattern is the GM's (the belt's classifier rules on the same resampled orbit); its
    period agrees with the Newton-refined orbit's to 1e-6 (the crossings on cubic splines of
    steps of 0.01: their error is far below; what is left is the trajectory's own approach to
    the orbit), its width to 1e-4 R_c (the extremes on a grid of 400 points per T_c, whose
    sampling error is (2 pi / 400)^2 / 8 = 3e-5 times the curvature of the offset).
    """
    from solver.gm.curvature import seed_law
    from solver.gm.path import Leg, OrbitCache, classify_leg, integrate_path
    from solver.studies.toolpath.rod_segments import analyse_move, move_records

    law = seed_law()
    alpha = heading + math.pi
    tr = integrate_path([Leg(80 * 2 * math.pi * (1 + 2 * (v > 0.5)), v, alpha)], law, 0.01)
    gm = classify_leg(tr, 0, law, OrbitCache(law, 0.01))
    assert gm.pattern == pattern
    c = {"t": tr.s, "x": tr.u[:, 0], "y": tr.u[:, 1], "theta": tr.u[:, 2]}
    m = move_records(c, [], 0.0, float(tr.s[-1]), lambda t: np.full(np.shape(t), alpha), v)
    mp = analyse_move(m, 1.0, 1.0, 2 * math.pi)
    assert mp.settled and mp.pattern == pattern, mp
    assert mp.T == pytest.approx(gm.T, rel=1e-6)
    assert mp.width == pytest.approx(gm.width, abs=1e-4)


# -- the rod ---------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def coil24():
    from solver.rod.model import Thread
    from solver.rod.problem import Discretisation
    from solver.rod.scenes import belt_io
    return belt_io.prepare(Thread(H=1.0, a0=0.05, U0=0.05), Discretisation(n_cells=24, degree=3))


@pytest.mark.slow
def test_a_straight_path_is_the_belt_turned_to_its_heading(coil24):
    """One straight move at 0.15 U_c heading 0, 30 and 135 degrees against ``belt`` at that speed (24 P3 cells).

    The rod is isotropic in the plane: the path's run is the belt's turned by alpha = heading
    + pi, up to the time steps (TS's error norm is not rotation-invariant, so the steps
    differ). The time-stepping error is measured by the belt at tol/2: the same estimator on
    its records moves the period by dT, the width by dw and the trace by dq. The error E of
    a run at tol is about dT / (1 - 2^(-3/4)) = 2.45 dT (BDF3 with error per step: E ~
    tol^(3/4)), and two runs at tol differ by at most about 2 E: the bound asserted is 5 dT
    (and 5 dw, 5 dq). Measured at 20 periods, 24 cells: the path's differences are 1/75,
    1/26 and 1/5 of dT, dw, dq; at 40 cells up to 1/2, 1.3 and 1/3. The pattern is the belt
    detector's (the ``belt`` case's result) and so is its period, to 2 dT plus the transient
    the two windows see differently (the detector measures its 3 periods once the section
    returns to 1e-3; the records' estimator the settled part's second half; measured 4e-5).
    The cost: the same TS steps per coiling period as the belt's, within 10 % (wall times
    on this shared machine are reported by bench/bench_rod_path.py).
    """
    import dataclasses

    from solver.studies.toolpath.rod_laying import RodOptions
    from solver.studies.toolpath.rod_studies import belt_detected, belt_records, line_against_belt, trace_difference

    ref = coil24
    opt = RodOptions(tol=1e-5)
    v = 0.15
    r = line_against_belt(ref, v, (0.0, 30.0, 135.0), 12.0, opt)
    b = r["belt"]
    mb = b["move"]
    half = belt_records(ref, v * ref.U_c, b["sim"].t, dataclasses.replace(opt, tol=opt.tol / 2))
    mh = half["move"]
    dT, dw = abs(mh.T / mb.T - 1), abs(mh.width - mb.width)
    dq = trace_difference(b["t"], b["trace"], half["t"], half["trace"]) / ref.R_c
    assert mb.pattern == mh.pattern == "translated_coiling"
    assert 0 < dT < 1e-3 and 0 < dq < 0.1, (dT, dw, dq)
    for p in r["paths"]:
        m = p["move"]
        assert p["status"] == "ok" and m.settled and m.pattern == mb.pattern, p
        assert p["dT_rel"] <= 5 * dT, (p["heading_deg"], p["dT_rel"], dT)
        assert p["dwidth_R_c"] <= 5 * dw, (p["heading_deg"], p["dwidth_R_c"], dw)
        assert p["trace_R_c"] <= 5 * dq, (p["heading_deg"], p["trace_R_c"], dq)
        assert p["steps"] <= 1.1 * b["sim"].integ.stats.steps, (p["steps"], b["sim"].integ.stats.steps)
        # what a path laid rotated back differs from the belt's far less than the trace's own size
        assert p["trace_R_c"] < 0.05
    det = belt_detected(ref, v * ref.U_c, opt, periods=30.0)
    assert det["status"] == "ok" and det["pattern"] == mb.pattern
    assert abs(mb.T / det["period"] - 1) <= 2 * dT + 1e-4, (mb.T, det["period"], dT)
