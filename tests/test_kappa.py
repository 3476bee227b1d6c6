"""solver.studies.kappa: the curvature of a sampled curve, the fit of the seed's b and its uncertainty, the table.

Synthetic contact histories are translated-coiling orbits of the geometrical model (their
curvature is the law itself), sampled on non-uniform meshes (tests/kappa_synthetic.py).
"""
from __future__ import annotations

import math

import kappa_synthetic as ks
import numpy as np
import pytest
from helpers import fitted_order

from solver.gm.curvature import seed_law
from solver.studies.kappa import (
    TABLE_EXPONENTS,
    collapse,
    fit_b,
    fit_runs,
    samples_of,
    seed_form,
    table_law,
    trace_curvature,
)

B_TRUE = 0.715


# ---------------------------------------------------------------------------------------
# curvature of a sampled curve


def _uneven(n: int, rng=None) -> np.ndarray:
    """Parameters in [0, 1] with steps alternating 1 : 2.5 (the worst case for a 3-point circle)."""
    steps = np.where(np.arange(n) % 2 == 0, 1.0, 2.5)
    if rng is not None:
        steps *= rng.uniform(0.5, 1.5, n)
    return np.concatenate([[0.0], np.cumsum(steps)]) / steps.sum()


@pytest.mark.parametrize("sense", [1, -1])
def test_curvature_is_exact_on_circles(sense):
    """Any spacing, any centre: kappa = +-1/R to round-off (the three-point circle is the circle)."""
    rng = np.random.default_rng(3)
    for R, n in ((0.01, 20), (1.0, 200), (40.0, 1000)):
        u = 1.7 * np.pi * _uneven(n, rng)
        x, y = 3.0 + R * np.cos(sense * u), -2.0 + R * np.sin(sense * u)
        k = trace_curvature(x, y)
        assert np.max(np.abs(k * R - sense)) < 1e-9


def _ellipse(n):
    u = 1.8 * np.pi * _uneven(n)
    A, B = 2.0, 0.7
    return A * np.cos(u), B * np.sin(u), A * B / (A**2 * np.sin(u) ** 2 + B**2 * np.cos(u) ** 2) ** 1.5


def _clothoid(n):
    from scipy.special import fresnel
    s = 0.2 + 1.0 * _uneven(n)       # (C(s), S(s)) has arc length s and curvature pi s
    S, C = fresnel(s)
    return C, S, np.pi * s


@pytest.mark.parametrize("curve", [_ellipse, _clothoid])
def test_curvature_converges_at_second_order_on_uneven_samples(curve):
    """Ellipse and clothoid, steps alternating 1 : 2.5: second order (the plain three-point circle: first)."""
    ns = (100, 200, 400, 800)
    err = []
    for n in ns:
        x, y, kex = curve(n)
        err.append(np.max(np.abs(trace_curvature(x, y) - kex)))
    order = fitted_order(1.0 / np.array(ns), err)
    assert order > 1.85, (order, err)
    assert err[-1] < 1e-3 * np.max(np.abs(curve(ns[-1])[2])), err


def test_curvature_merges_repeated_points_and_refuses_bad_input():
    u = np.linspace(0, 2, 50)
    x, y = np.cos(u), np.sin(u)
    k = trace_curvature(np.repeat(x, 2), np.repeat(y, 2))
    assert k.size == 100 and np.max(np.abs(k - 1)) < 1e-9
    with pytest.raises(ValueError, match="three"):
        trace_curvature([0, 1], [0, 1])
    with pytest.raises(ValueError, match="finite"):
        trace_curvature([0, 1, np.nan], [0, 1, 2])
    with pytest.raises(ValueError, match="turns back"):
        trace_curvature([0, 1, 0], [0, 0, 0])


# ---------------------------------------------------------------------------------------
# the seed's law in b


def test_seed_form_is_the_gm_law_and_its_b_derivative():
    rng = np.random.default_rng(0)
    r, phi = rng.uniform(0, 2.5, 200), rng.uniform(-np.pi, np.pi, 200)
    for b in (0.2, 0.715, 0.95):
        k, dk, scale = seed_form(r, phi, b)
        assert np.max(np.abs(k - seed_law(b)(r, phi))) < 1e-13
        assert np.max(np.abs(k - scale * np.sin(phi))) < 1e-13
        db = 1e-6
        fd = (seed_form(r, phi, b + db)[0] - seed_form(r, phi, b - db)[0]) / (2 * db)
        assert np.max(np.abs(dk - fd)) < 1e-7 * max(1.0, np.max(np.abs(dk)))


# ---------------------------------------------------------------------------------------
# the fit of b


@pytest.fixture(scope="module")
def orbs():
    return ks.orbits(B_TRUE)


def _runs(orbs, rng, sigma=0.0, tau=0.0, periods=6, steps=300, b=B_TRUE, kappa=None, dtau=None, vs=ks.VS):
    out = []
    for v, orb in zip(vs, orbs):
        h = ks.history(orb, b, periods, steps, 0.6, rng, dtau=dtau)
        k = h["kappa"] if kappa is None else kappa(h["r"], h["phi"])
        if sigma > 0:
            k = k + ks.noise(h["s"] * ks.R_C / ks.U_C, sigma, tau, rng)
        out.append(ks.belt_run(v, h, k))
    return out


def test_exact_data_give_b_to_round_off(orbs):
    rng = np.random.default_rng(1)
    f = fit_b(samples_of(_runs(orbs, rng)))
    assert abs(f.b - B_TRUE) < 1e-12 and f.rms < 1e-12 and abs(f.newton_step) < 1e-13
    assert f.runs == 4 and f.blocks == 4 * 6


# 10 trials per row; white (tau = 0) or correlated noise (OU, tau = 0.15 period: each period
# of 300 samples holds about 7 independent stretches, so counting samples overstates the
# information about 7x in the variance)
NOISE = [(0.02, 0.0), (0.1, 0.0), (0.02, 0.3), (0.1, 0.3)]


@pytest.mark.parametrize("sigma,tau", NOISE)
def test_fit_recovers_b_within_its_reported_uncertainty(orbs, sigma, tau):
    """|b - b_true| < 3 sigma in at least 9 of 10 trials, and sigma neither far too small nor far too large."""
    z, z_iid = [], []
    for seed in range(10):
        f = fit_b(samples_of(_runs(orbs, np.random.default_rng(100 + seed), sigma, tau)))
        z.append((f.b - B_TRUE) / f.uncertainty)
        z_iid.append((f.b - B_TRUE) / f.uncertainty_iid)
    z, z_iid = np.array(z), np.array(z_iid)
    assert np.sum(np.abs(z) < 3) >= 9, z
    # RMS of the normalised errors: 1 for an exact uncertainty; over 10 trials it lies in
    # [0.5, 1.5] with 98 % probability; the bounds allow the max of two estimates (> 1 in
    # expectation, so z a bit below 1) and the slight correlation across block boundaries
    rms = math.sqrt(np.mean(z**2))
    assert 0.3 < rms < 2.0, z
    if tau > 0:
        # what counting every sample as independent would claim: far too confident
        assert math.sqrt(np.mean(z_iid**2)) > 3.0, z_iid


def test_systematic_differences_between_runs_enter_the_uncertainty(orbs):
    """Noise-free runs of four different b: the periods of a run repeat, the runs do not."""
    bs = (0.67, 0.70, 0.73, 0.76)
    runs = []
    for bj, v in zip(bs, ks.VS):
        (orb,) = ks.orbits(bj, ks.VS[: ks.VS.index(v) + 1])[-1:]
        h = ks.history(orb, bj, 6, 300, 0.6, np.random.default_rng(2))
        runs.append(ks.belt_run(v, h))
    fit = fit_runs(runs)
    f = fit.fit
    assert np.allclose(fit.b_per_run, bs, atol=1e-9)
    # periodic residuals: the 6 period blocks of a run contribute alike, so clustering by
    # period alone understates the error by sqrt(6) (times the K/(K - 1) factors, 4 and 24
    # clusters); the reported uncertainty is the run estimate
    ratio = math.sqrt(6 * (4 / 3) / (24 / 23))
    assert f.uncertainty_runs == pytest.approx(ratio * f.uncertainty_blocks, rel=0.02)
    assert f.uncertainty == f.uncertainty_runs
    # the fitted b lies among the runs' b, within about its standard error of their mean
    assert min(bs) < f.b < max(bs) and abs(f.b - np.mean(bs)) < 3 * f.uncertainty


def test_time_step_weights_make_the_fit_independent_of_the_sampling(orbs):
    """A law off the seed's form, sampled uniformly or 8x denser on half of every period: same b."""
    def other(r, phi):
        return seed_law(0.7)(r, phi) + 0.1 * r**1.5 * np.sin(2 * phi)

    periods, steps = 6, 300
    uniform = np.ones(periods * steps)
    # the dense mesh holds as much arc length per half-period: 8x the points in the first half
    dense = np.concatenate([np.full(8 * (steps // 2), 1.0 / 8) if p % 2 == 0 else np.ones(steps // 2)
                            for p in range(2 * periods)])
    fa = fit_b(samples_of(_runs(orbs, np.random.default_rng(5), kappa=other, dtau=uniform)))
    sb = samples_of(_runs(orbs, np.random.default_rng(5), kappa=other, dtau=dense))
    fb = fit_b(sb)
    assert abs(fa.b - fb.b) < 2e-5, (fa.b, fb.b)
    # without the weights (every sample alike) the dense halves dominate
    sb.weight = np.full(sb.size, 1.0 / sb.size)
    assert abs(fit_b(sb).b - fa.b) > 1e-3


def test_collapse_and_refusals(orbs):
    sm = samples_of(_runs(orbs, np.random.default_rng(1)))
    y, used, rms = collapse(sm, B_TRUE)
    assert used.all() and rms < 1e-12 and np.allclose(y, np.sin(sm.phi), atol=1e-12)
    assert collapse(sm, 0.5)[2] > 1e-3
    sm.phi = np.full(sm.size, np.pi / 2)
    sm.kappa = np.sqrt(sm.r) * (1 + 0.0 * sm.r)
    with pytest.raises(ValueError, match="does not depend on b|end of"):
        fit_b(sm)


# ---------------------------------------------------------------------------------------
# the tabulated law


def test_table_of_the_seed_law_is_the_seed_law_to_its_interpolation_error(orbs, tmp_path):
    """The table of exact data, written and read back as gm_orbit --kappa-table reads it."""
    from solver.framework.results import write_columns
    from solver.gm.cli import LawParams, law_from
    sm = samples_of(_runs(orbs, np.random.default_rng(1)))
    tab = table_law(sm)
    # the projection onto the reader's basis (r^p, p = 1/2..7/2; sin n phi, n <= 12)
    assert tab.projection_max < 3e-4 and tab.rms < 1e-4
    rr, pp = np.meshgrid(np.linspace(0.01, 3.0, 120), np.linspace(-np.pi, np.pi, 181))
    assert np.max(np.abs(tab.law(rr, pp) - seed_law(B_TRUE)(rr, pp))) < 3e-4
    assert np.max(np.abs(tab.correction)) < 1e-6
    write_columns(tmp_path / "k.csv", dict(r=tab.r, phi=tab.phi, kappa=tab.kappa))
    back = law_from(LawParams(kappa_table=str(tmp_path / "k.csv")))
    # the CSV (12 digits) is exactly in the reader's span: it refits to the same law
    assert np.max(np.abs(back(rr, pp) - tab.law(rr, pp))) < 1e-9


def test_table_recovers_a_correction_where_the_data_are(orbs):
    """Data = seed law + 0.05 r^(3/2) sin 2 phi: the table finds it inside the sampled box."""
    def law(r, phi):
        return seed_law(B_TRUE)(r, phi) + 0.05 * r**1.5 * np.sin(2 * phi)

    sm = samples_of(_runs(orbs, np.random.default_rng(1), kappa=law))
    f = fit_b(sm)
    tab = table_law(sm, modes=4)
    # fitted together with the correction, b' is nearly the true b (the ridge and the near
    # collinearity of d(kappa)/db with r^(3/2) sin 2 phi bias them slightly) and the table's
    # residual is far below the plain fit's
    assert abs(tab.b - B_TRUE) < 2e-3 and abs(tab.correction[1, 1] - 0.05) < 2e-3
    assert tab.rms < 0.01 * f.rms
    lo, hi = tab.trusted["r"], tab.trusted["phi"]
    inside = (tab.r >= lo[0]) & (tab.r <= lo[1]) & (tab.phi >= hi[0]) & (tab.phi <= hi[1])
    err = np.abs(tab.kappa - law(tab.r, tab.phi))[inside]
    assert err.max() < 0.1 * 0.05 * lo[1] ** 1.5, err.max()
    assert len(TABLE_EXPONENTS) == tab.correction.shape[0] and tab.correction.shape[1] == 4
    with pytest.raises(ValueError, match="modes"):
        table_law(sm, modes=13)


def test_a_stuck_contact_and_the_instants_after_events_are_left_out_of_the_fit(orbs, tmp_path):
    # exact synthetic runs, then samples that are not the laying contact's law get a wrong
    # curvature: a stretch marked stuck (laying = 0) and the instants just after an event;
    # the fit must not see them (b to round-off, as on the clean data)
    from solver.framework.results import read_csv, write_columns
    from solver.studies.kappa import EVENT_GAP, fit_folders
    paths = ks.make_runs(tmp_path / "runs", b=B_TRUE, orbs=orbs, periods=4, steps=200)
    T_c = 2 * math.pi * ks.R_C / ks.U_C
    for p in paths:
        c = read_csv(p / "contact.csv")
        t = np.asarray(c["t"], float)
        n = t.size
        laying = np.ones(n)
        stuck = slice(n // 3, n // 3 + 40)
        laying[stuck] = 0.0
        t_ev = float(t[2 * n // 3])
        after = (t >= t_ev) & (t < t_ev + EVENT_GAP * T_c)
        assert after.sum() >= 2
        kap = np.asarray(c["kappa"], float).copy()
        kap[stuck] = 40.0
        kap[after] = -40.0
        write_columns(p / "contact.csv", {**{k: np.asarray(v, float) for k, v in c.items()}, "kappa": kap,
                                          "laying": laying})
        (p / "events.csv").write_text("kind,t,s,L_before,laid_length,laid_volume,hanging_volume_change,press\n"
                                      f"touchdown,{t_ev!r},1,1,0,0,0,0\n")
    fit = fit_folders(paths)
    assert abs(fit.fit.b - B_TRUE) < 1e-10 and fit.fit.rms < 1e-9, (fit.fit.b, fit.fit.rms)
