"""The belt scene's contact model (solver/rod/scenes/belt/: geometry, contact, the time loop's safety).

Fast tests: the shape queries on interpolants with known answers; a touchdown ahead of the
contact (an arch) and a heel lying flat on the belt, each made on the steady coil of a 16-cell
thread and gone through by the scene's own event action and consistent restart; unphysical
states named; a run whose steps cannot be taken ends as a result (status ``failed``) with its
folder written. The whole runs through touchdowns are in tests/test_belt.py (slow).
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from solver.rod.fem import NodalInterpolant
from solver.rod.model import Thread
from solver.rod.problem import Discretisation
from solver.rod.scenes.belt.geometry import ThreadGeometry

TH1 = Thread(H=1.0, a0=0.05, U0=0.05)


def _geometry(n_cells=10, degree=3):
    """A geometry on a graded mesh with the belt scene's column layout (x, d, U, ..., L, A, Vl, Ll)."""
    names = ["x0", "x1", "x2", "d0", "d1", "d2", "U", "N0", "N1", "N2", "M0", "M1", "M2", "w0", "w1", "w2", "L",
             "A", "Vl", "Ll"]
    nodes = np.linspace(0.0, 1.0, n_cells + 1) ** 0.8
    P = NodalInterpolant(np.concatenate([nodes[:1], *[np.linspace(a, b, degree + 1)[1:]
                                                         for a, b in zip(nodes[:-1], nodes[1:])]]), degree)
    return ThreadGeometry(P.sigma, degree, {nm: j for j, nm in enumerate(names)}, area_scale=2.0), names


def test_lowest_minimum_is_exact_for_a_polynomial_of_the_element_degree():
    g, names = _geometry()
    vals = np.zeros((len(g.sigma), len(names)))
    # z = (sigma - 0.6)^2 + 0.01 - 0.5 (sigma - 0.6)^3 is a cubic: the P3 interpolant is exact,
    # its interior minimum is at sigma where z' = 0 (closed form) and the end rises again
    s = g.sigma
    vals[:, 2] = (s - 0.6) ** 2 + 0.01 - 0.5 * (s - 0.6) ** 3
    z, sig = g.lowest_minimum(vals)
    s_star = 0.6                                 # z' = 2 u - 1.5 u^2 = 0 at u = 0 (the minimum; u = 4/3 is a maximum)
    assert abs(sig - s_star) < 1e-10 and abs(z - 0.01) < 1e-12, (z, sig)
    # with the contact height h the indicator is z - h; no interior minimum: the nozzle's height
    vals[:, 2] = 1.0 - s                         # a straight fall onto the belt
    z, sig = g.lowest_minimum(vals, h=0.0)
    assert z == pytest.approx(1.0) and sig == 0.0


def test_remap_and_consistency_keep_the_collocation_and_the_unit_tangent():
    g, names = _geometry()
    i = g.i
    s = g.sigma
    vals = np.zeros((len(s), len(names)))
    # a helical descent: |d| = 1, x' = L d with L = 2
    th = 3.0 * s
    c = 0.6
    vals[:, 3], vals[:, 4], vals[:, 5] = np.sqrt(1 - c**2) * np.cos(th), np.sqrt(1 - c**2) * np.sin(th), -c
    vals[:, i["L"]] = 2.0
    vals[:, i["A"]] = 1.0
    vals[:, 2] = 2.0 * c                         # height at the nozzle: the contact ends at z = 0
    g.make_consistent(vals, h=0.0)
    assert abs(vals[-1, 2]) < 1e-14
    new = g.remap(vals, 0.7)
    assert np.max(np.abs(np.linalg.norm(new[:, g.d_cols], axis=1) - 1)) < 1e-15
    g.make_consistent(new, h=0.1)
    # the centreline is the collocation antiderivative of L d from the nozzle, ending at h
    I = g.P.collocation_integral(new[:, g.d_cols])
    L = new[0, i["L"]]
    assert np.allclose(new[:, g.x_cols], new[0, g.x_cols] + L * I, atol=1e-14)
    assert abs(new[-1, 2] - 0.1) < 1e-14
    # the tangent falls at the slope c: the end at height 0.1 needs L = (1.2 - 0.1)/c, to the
    # interpolation error of the helix's horizontal tangent (renormalised: d_z moves by it)
    assert abs(L - (2.0 * c - 0.1) / c) < 1e-5


# -- events on a real thread ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def scene():
    """A 16-cell belt scene at 0.3 U_c started from its steady coil (forms compiled once)."""
    from solver.rod.scenes import belt_io
    from solver.rod.scenes.belt import BeltOptions, BeltSimulation
    ref = belt_io.prepare(TH1, Discretisation(n_cells=16, degree=3))
    sim = BeltSimulation(TH1, ref.disc, 0.3 * ref.U_c, ref.result, BeltOptions(tol=1e-5, order=3))
    return ref, sim


def _start(ref, sim):
    sim.start_coiling(ref.problem, 0.0, ramp=1.0)
    sim.belt.set_ramp(0.0, 0.0, sim.V, 0.0)      # at the belt's speed at once (no ramp)
    return sim.nodal()


def _dip(sim, vals, sigma0: float, width: float, tilt: float) -> np.ndarray:
    """The state with the thread tilted down, then back up, about sigma0 (a dip; the tangent stays unit, consistent).

    The tangent's inclination is lowered by ``tilt`` sin(2 pi u) over the window
    u = (sigma - sigma0)/width + 1/2 in [0, 1] (down in its first half, back up in its second):
    the height dips in the middle of the window.
    """
    g, i = sim.geom, sim.i
    s = sim.bvp.sigma
    u = (s - sigma0) / width + 0.5
    dalpha = -tilt * np.sin(2 * np.pi * u) * ((u > 0) & (u < 1))
    new = vals.copy()
    alpha = np.arcsin(np.clip(new[:, i["d2"]], -1, 1))
    hor = np.hypot(new[:, i["d0"]], new[:, i["d1"]])
    k = dalpha != 0.0
    scale = np.cos(alpha[k] + dalpha[k]) / hor[k]
    new[k, i["d0"]] *= scale
    new[k, i["d1"]] *= scale
    new[k, i["d2"]] = np.sin(alpha[k] + dalpha[k])
    g.make_consistent(new, 0.0)
    return new


def _flatten(sim, vals, sigma_a: float, sigma_b: float, amount: float) -> np.ndarray:
    """The state with the tangent's inclination scaled by 1 - amount beyond sigma_b, blended in from sigma_a."""
    g, i = sim.geom, sim.i
    s = sim.bvp.sigma
    u = np.clip((s - sigma_a) / (sigma_b - sigma_a), 0.0, 1.0)
    f = amount * u**2 * (3 - 2 * u)
    new = vals.copy()
    alpha = np.arcsin(np.clip(new[:, i["d2"]], -1, 1))
    hor = np.hypot(new[:, i["d0"]], new[:, i["d1"]])
    k = f != 0.0
    scale = np.cos(alpha[k] * (1 - f[k])) / hor[k]
    new[k, i["d0"]] *= scale
    new[k, i["d1"]] *= scale
    new[k, i["d2"]] = np.sin(alpha[k] * (1 - f[k]))
    g.make_consistent(new, 0.0)
    return new


def test_an_arch_is_cut_at_its_touchdown_and_the_run_goes_on(scene):
    """A dip of the hanging thread that touches the belt ahead of the contact: a touchdown.

    The thread below the touchdown point is the arch; it is laid at once (both its ends glued
    to the belt, it no longer acts on the hanging thread), the new contact is that point and
    starts stuck. Checked: the cut at the lowest point, the length and volume given to the belt
    exactly, no point below the belt, and a consistent restart from which the run goes on.
    """
    ref, sim = scene
    vals = _start(ref, sim)
    i, g = sim.i, sim.geom
    z_low, s_low = g.lowest_minimum(vals)
    assert z_low > 0.1 * ref.R_c or s_low == 0.0          # the coil has no dip of its own
    # a dip about sigma = 0.85, just deep enough to touch (1e-4 R_c below the belt)
    lo, hi = 0.0, 1.0
    for _ in range(60):
        tilt = 0.5 * (lo + hi)
        zm, sm = g.lowest_minimum(_dip(sim, vals, 0.85, 0.2, tilt))
        lo, hi = (tilt, hi) if zm > -1e-4 * ref.R_c else (lo, tilt)
    dipped = _dip(sim, vals, 0.85, 0.2, hi)
    zm, sm = g.lowest_minimum(dipped)
    assert -2e-4 * ref.R_c < zm < 0.0 and 0.85 < sm < 0.95, (zm / ref.R_c, sm)
    assert sim.contact.indicators(dipped, None)["touch"] < 0
    L0, V0, Vl0 = dipped[0, i["L"]], g.hanging_volume(dipped), dipped[0, i["Vl"]]
    new, ev, piece = sim.contact.apply("touch", 0.0, dipped)
    assert ev.kind == "touchdown" and sim.contact.mode == "stuck"
    # the arch: from the old contact back up to the touchdown point (the cut at the minimum)
    assert abs(ev.laid_length - (L0 - new[0, i["L"]])) < 1e-14
    assert abs(new[0, i["L"]] / L0 - sm) < 1e-3          # the stretch that puts the contact on the belt is tiny
    assert abs((new[0, i["Ll"]] - dipped[0, i["Ll"]]) - ev.laid_length) < 1e-14
    assert abs(g.hanging_volume(new) + (new[0, i["Vl"]] - Vl0) * sim.Q - V0) < 1e-14 * V0
    assert piece is not None and np.all(np.diff(piece[:, 0]) != 0)
    # nothing of the new hanging thread is below the belt, and it touches nowhere else
    assert g.lowest_point(new)[0] > -1e-12 and sim.contact.indicators(new, None)["touch"] >= 0.0
    sim.events.append(ev)
    sim._restart(0.0, new, consistent="cut")
    run = sim.run(0.1 * ref.T_c)
    assert run.status != "failed" and run.retries == 0, run.reason
    # below the belt at most by the integration tolerance (10 tol R_c; measured 2.3e-6 R_c)
    assert run.max_penetration < 10 * sim.opt.tol * ref.R_c, run.max_penetration / ref.R_c


def test_a_heel_lying_flat_on_the_belt_is_rolled(scene):
    """A heel flattened onto the belt over the roll zone (the last cell): laid at once, the contact stuck there.

    The new contact keeps the slope the thread had at the roll point (a stuck contact's
    tangent is frozen; the laying mode takes it as its tangency row once it lays), so the
    state is consistent without a press; the run goes on from it.
    """
    ref, sim = scene
    vals = _start(ref, sim)
    i, g = sim.i, sim.geom
    s_roll = sim.contact.roll_sigma()
    z_roll = float(g.P(vals[:, [i["x2"]]], [s_roll])[0, 0])
    assert z_roll > sim.opt.heel_tol * ref.R_c
    # flatten the heel: lower the thread over the last cells so that the roll point is within
    # heel_tol of the belt
    lo, hi = 0.0, 1.0
    sa, sb = 1 - 3 * (1 - s_roll), s_roll
    for _ in range(60):
        amount = 0.5 * (lo + hi)
        heel = sim.contact.heel(_flatten(sim, vals, sa, sb, amount))
        lo, hi = (amount, hi) if heel > -0.5 * sim.opt.heel_tol else (lo, amount)
    flat = _flatten(sim, vals, sa, sb, hi)
    assert -sim.opt.heel_tol < sim.contact.heel(flat) < 0.0, sim.contact.heel(flat)
    L0 = flat[0, i["L"]]
    slope = float(g.P(flat[:, [i["d2"]]], [s_roll])[0, 0])
    new, ev, piece = sim.contact.apply("heel", 0.0, flat)
    assert ev.kind == "roll" and sim.contact.mode == "stuck"
    assert abs(new[0, i["L"]] / L0 - s_roll) < 1e-4
    assert abs(sim.qs.c.dz.value - new[-1, i["d2"]]) < 1e-15 and new[-1, i["d2"]] == pytest.approx(slope, abs=1e-6)
    assert ev.press < 10 * sim.opt.heel_tol * ref.R_c
    sim.events.append(ev)
    sim._restart(0.0, new, consistent="cut")
    run = sim.run(0.1 * ref.T_c)
    assert run.status != "failed" and run.retries == 0, run.reason
    assert run.max_penetration < 1e-3 * ref.R_c


def test_unphysical_states_are_named(scene):
    ref, sim = scene
    vals = _start(ref, sim)
    i = sim.i
    assert sim.unphysical(vals) == ""
    bad = vals.copy()
    bad[len(bad) // 2, i["x2"]] = -0.01 * ref.R_c
    assert "below the belt" in sim.unphysical(bad)
    bad = vals.copy()
    bad[3, i["A"]] = -1.0
    assert "section" in sim.unphysical(bad)
    bad = vals.copy()
    bad[3, i["d0"]] += 0.5
    assert "tangent" in sim.unphysical(bad)


def test_a_run_that_cannot_go_on_writes_its_folder_as_failed(tmp_path, runner, monkeypatch):
    """Every step failing after a few: the run stops as ``failed`` after its retries, the folder is written, exit 1."""
    import cases.belt as belt_case
    from solver.errors import SolveError
    from solver.numerics import timestepping

    real = timestepping.TSIntegrator.step
    calls = {"n": 0}

    def step(self):
        calls["n"] += 1
        if calls["n"] > 30:
            raise SolveError("time step failed (made to fail by the test)", "DIVERGED_TEST")
        return real(self)
    monkeypatch.setattr(timestepping.TSIntegrator, "step", step)
    rc = runner("belt", belt_case.run, "--cells", "16", "--periods", "2", "--no-plots", "--out", tmp_path / "r")
    assert rc == 1
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["status"] == "failed" and s["pattern"] == "failed" and "made to fail" in s["reason"], s["reason"]
    assert s["steps"] == 30 and s["retries"] > 0
    for f in ("contact.csv", "trace.csv", "events.csv", "checkpoint.npz"):
        assert (tmp_path / "r" / f).is_file(), f
    rows = (tmp_path / "r" / "contact.csv").read_text().splitlines()
    assert len(rows) == 31 + 1                    # the start and 30 accepted steps, and the header
