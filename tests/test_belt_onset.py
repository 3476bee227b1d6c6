"""The road into meanders in the belt scene: growth at the leading eigenvalue, then meanders at omega_c.

Issue "A belt run that never falls over", item 7. Below the onset V_c of
:mod:`solver.rod.scenes.onset` the belt scene (PETSc TS BDF, the area mass form with the laid
counters) is started from the steady dragged thread with the generic tilt. Checked against
the eigen-solver of the flux form (:class:`~solver.rod.scenes.stability.MeanderStability`), on
the same mesh (24 P3 cells, H = 1, a0 = U0 = 0.05; there V_c = 0.13227263 = 0.96550 U_c and
omega_c = 1.443109):

* the lateral position of the contact grows as the leading out-of-plane pair says, to 2 %
  in rate and frequency (measured 0.06 % and 0.007 % at tol 1e-8). There is no drift: the
  contact stays on the dragged thread's line while the amplitude is small. At 0.97 V_c the
  rate is 0.163 (1/6 of the frequency; dRe(lambda)/dV = -42.7 at V_c), so in 12 T_c a
  perturbation grows by e^7.7 and the contact is in the saturated meander, 0.4-0.6 R_c
  from the line: what the previous round took for a sideways drift.
* the rate measured is the BDF image of the eigenvalue at the steps taken: while the
  perturbation is far below tol R_c the error control hardly limits the step, TS runs at
  its cap (T_c/10) at the default tol 1e-5, and BDF3's image there is 0.182 + 1.356i
  (+11 % in the rate; measured +9.4 %, -2.0 % in the frequency). The fit needs a tight
  tol: 1e-8 (steps about T_c/55, errors 0.06 % and 0.007 %; 1e-7: 0.6 %; 1e-6: 2.5 %).
* the perturbation saturates into periodic meanders (the scene's classifier) whose
  frequency tends to omega_c as V -> V_c: 1 - omega/omega_c = 0.33 (1 - V/V_c), with the
  lateral half-range 2.2 R_c sqrt(1 - V/V_c) (a supercritical Hopf bifurcation; measured
  at 0.9, 0.95, 0.97, 0.99, 0.995 V_c, bench/bench_belt_onset.py).

A motion still growing is not called straight, however small it is yet (the straight
test compares the contact's lateral range over the last coiling period with the one
before).
"""
from __future__ import annotations

import numpy as np
import pytest

from solver.numerics.eigen import growth_rate
from solver.rod.model import Thread
from solver.rod.problem import Discretisation
from solver.rod.scenes import belt_io
from solver.rod.scenes.belt import BeltOptions

TH1 = Thread(H=1.0, a0=0.05, U0=0.05)
CELLS = 24


@pytest.fixture(scope="module")
def onset24():
    """(coil reference, stability problem, V_c, omega_c) of TH1 on 24 P3 cells."""
    from solver.rod.scenes.onset import onset
    from solver.rod.scenes.stability import MeanderStability

    disc = Discretisation(n_cells=CELLS, degree=3)
    ref = belt_io.prepare(TH1, disc)
    stab = MeanderStability(TH1, disc)
    o = onset(stab, 1.0 * ref.U_c, 0.93 * ref.U_c, points=3, tol=1e-10)
    assert o.found
    return ref, stab, o.V_c, o.omega_c


def _contact(sim) -> dict:
    """The contact series as arrays."""
    return {k: np.asarray(v) for k, v in sim.recorder.contact.items()}


def _leading(stab, V) -> complex:
    stab.steady_solve(V)
    return stab.spectrum().leading("out", oscillatory=True)


def test_growth_rate_of_a_known_series():
    # exp(lambda t) cos(omega t + phi) on unevenly spaced samples: the fit recovers lambda to
    # the spline's resampling error (h^4 on 400 points over 8 periods: below 1e-6)
    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(0.0, 25.0, 3000))
    lam = complex(0.07, 2.0)
    y = np.exp(lam.real * t) * np.cos(lam.imag * t + 0.4)
    got = growth_rate(t, y, 0.0, 25.0)
    assert abs(got - lam) < 1e-6, got


def _meanders(ref, V, periods=60.0):
    """A run from the dragged thread at V to its measured pattern: (pattern, omega, lateral half-range)."""
    sim, run = belt_io.run_belt(ref, V, options=BeltOptions(tol=1e-6, order=3), start="dragged",
                                perturbation=1e-3, t_max=periods * ref.T_c)
    c = _contact(sim)
    last = c["t"] >= c["t"][-1] - run.period if np.isfinite(run.period) else c["t"] >= c["t"][-1] - ref.T_c
    return run, 2 * np.pi / run.period, 0.5 * float(np.ptp(c["y"][last])) / ref.R_c


@pytest.mark.slow
def test_below_the_onset_the_dragged_thread_grows_at_the_leading_eigenvalue(onset24):
    """0.97 V_c: the contact's lateral position grows at the leading pair's rate and frequency (2 %), no drift."""
    ref, stab, V_c, _ = onset24
    V = 0.97 * V_c
    lam = _leading(stab, V)
    assert lam.real > 0.1 * lam.imag > 0, lam
    sim, run = belt_io.run_belt(ref, V, options=BeltOptions(tol=1e-8, order=3), start="dragged",
                                perturbation=1e-3, t_max=9 * ref.T_c)
    assert run.pattern != "straight", run.reason
    c = _contact(sim)
    t, x, y = c["t"], c["x"] / ref.R_c, c["y"] / ref.R_c
    # the linear regime: after the faster modes have gone (rates <= -0.9, 2 T_c), until the
    # contact is 1e-2 R_c off the line (the meander saturates at 0.38 R_c)
    t0 = 2 * ref.T_c
    off = np.nonzero((t > t0) & (np.abs(y) > 1e-2))[0]
    assert off.size, np.max(np.abs(y))
    t1 = t[off[0]]
    assert t1 > 6 * ref.T_c, t1 / ref.T_c
    fit = growth_rate(t, y, t0, t1)
    assert abs(fit.real / lam.real - 1) < 0.02, (fit, lam)
    assert abs(fit.imag / lam.imag - 1) < 0.02, (fit, lam)
    # no drift while linear: the lateral motion has no mean, the in-plane position does not move
    sel = (t >= t0) & (t <= t1)
    assert abs(np.mean(y[sel])) < 0.05 * np.ptp(y[sel]), (np.mean(y[sel]), np.ptp(y[sel]))
    assert np.ptp(x[t <= t1]) < 1e-3, np.ptp(x[t <= t1])


@pytest.mark.slow
def test_below_the_onset_the_thread_saturates_into_meanders_at_omega_c(onset24):
    """0.95 and 0.99 V_c: periodic meanders; omega -> omega_c linearly and the amplitude as sqrt(V_c - V).

    Measured (24 cells, tol 1e-6): omega/omega_c = 0.98351, 0.99675 and half-ranges 0.4950,
    0.2229 R_c, i.e. (1 - omega/omega_c)/(1 - V/V_c) = 0.330, 0.325 and
    amplitude/sqrt(1 - V/V_c) = 2.214, 2.229 R_c. The saturated frequency lies between the
    linear one (Im lambda, which tends to omega_c with slope 1) and omega_c.
    """
    ref, stab, V_c, omega_c = onset24
    out = {}
    for f in (0.95, 0.99):
        run, omega, amp = _meanders(ref, f * V_c)
        assert run.pattern == "meanders" and run.periodic, (f, run.pattern, run.reason)
        lam = _leading(stab, f * V_c)
        assert lam.imag < omega < omega_c, (f, lam, omega, omega_c)
        out[f] = ((1 - omega / omega_c) / (1 - f), amp / np.sqrt(1 - f))
    for f, (slope, a) in out.items():
        assert 0.30 < slope < 0.36, (f, slope)
        assert 2.0 < a < 2.45, (f, a)
    # the same law at both speeds: the frequency and the amplitude of a supercritical Hopf
    assert abs(out[0.99][0] / out[0.95][0] - 1) < 0.05, out
    assert abs(out[0.99][1] / out[0.95][1] - 1) < 0.03, out


@pytest.mark.slow
def test_a_gentle_kick_below_the_onset_is_not_called_straight(onset24):
    """0.97 V_c, a 1e-5 R_c kick: the contact moves 1.6e-5 R_c at 3 T_c, growing by 1.9 per period: not straight."""
    ref, _, V_c, _ = onset24
    sim, run = belt_io.run_belt(ref, 0.97 * V_c, options=BeltOptions(tol=1e-6, order=3), start="dragged",
                                perturbation=1e-5, t_max=8 * ref.T_c)
    assert run.pattern != "straight", run.reason
    c = _contact(sim)
    t, y = c["t"], c["y"]
    assert np.ptp(y[t >= t[-1] - ref.T_c]) > 10 * np.ptp(y[(t >= ref.T_c) & (t <= 2 * ref.T_c)])
