"""Tests of the steady dragged thread (solver.rod.scenes.dragged, cases/dragged_thread.py)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from helpers import fitted_order, run_case

from solver.errors import SolveError
from solver.reference import exact
from solver.rod.model import Thread
from solver.rod.scenes.dragged import STATE, DraggedThread, StretchingCatenary, solve_dragged
from solver.rod.scenes.steady import Discretisation

ROOT = Path(__file__).resolve().parents[1]
TH = Thread(H=0.8, a0=0.03, U0=0.003)
STRING = TH.with_(terms=("gravity", "stretching"))
OUT_OF_PLANE = ["x1", "d1", "N1", "M0", "M2", "w0", "w2"]


@pytest.fixture(scope="module")
def reference():
    """A fine solution at V = 0.15 (P3, 320 cells)."""
    return solve_dragged(TH, 0.15, Discretisation(320, 3, 8.0, 0.15))


# -- 1. limit and exact solutions ----------------------------------------------------------------

def test_bending_off_free_fall_speed_gives_the_exact_vertical_thread():
    """No bending, V = free-fall speed: U(s) is physics notes s.4, tension-free at the belt."""
    U_ff = exact.free_fall_speed(STRING.H, STRING.U0)
    errs, hs = [], []
    for n in (5, 10, 20, 40):
        c = StretchingCatenary(STRING, U_ff, "clamped", n_cells=n, degree=2)
        c.vertical_guess()
        r = c.solve()
        pr = c.profile()
        U_exact, _, _ = exact.stretching_thread(pr["s"], STRING.U0, STRING.H)
        errs.append(np.max(np.abs(pr["U"] - U_exact)) / U_ff)
        hs.append(1.0 / n)
        assert abs(r["L"] - STRING.H) < 1e-12
        assert np.max(np.abs(pr["x"])) < 1e-8
    assert errs[-1] < 2e-6
    # nodal superconvergence of Gauss collocation: order 2k = 4
    assert fitted_order(hs[1:], errs[1:]) == pytest.approx(4.0, abs=0.5)
    # tension-free end: T(L) -> 0 with the mesh
    assert abs(r["tension_contact"]) < 1e-5 * np.max(pr["T"])


def test_bending_off_faster_belt_keeps_the_first_integral():
    """V = 2 U_ff: K = (U'/U)^2 - 2/(3U) is constant along the vertical thread, above its tension-free value."""
    U_ff = exact.free_fall_speed(STRING.H, STRING.U0)
    c = StretchingCatenary(STRING, 2 * U_ff, "clamped", n_cells=40, degree=3)
    c.vertical_guess()
    c.solve()
    pr = c.profile()
    K = (pr["T"] / (3 * STRING.Q)) ** 2 - 2.0 / (3.0 * pr["U"])
    # the two terms are ~2/(3 U0) near the nozzle and cancel: compare with that scale
    assert np.ptp(K) < 1e-5 * 2.0 / (3.0 * STRING.U0)
    assert K.mean() > -2.0 / (3.0 * U_ff) + 1.0


def test_thin_nozzle_converges_to_the_stretching_catenary():
    """With bending and a shrinking nozzle, x_c and L tend to the string's, at rate ~ a0^(2/3)."""
    V = 0.15
    cat = None
    errs = []
    a0s = [0.03, 0.015, 0.0075]
    prev = None
    for a0 in a0s:
        th = TH.with_(a0=a0)
        prob, r = solve_dragged(th, V, start=prev)
        prev = prob
        if cat is None:
            cat = StretchingCatenary(STRING.with_(a0=a0), V, "catenary")
            cat.guess_from_rod(prob)
            c = cat.solve()
        errs.append((abs(r.contact_x - c["contact_x"]), abs(r.L - c["L"])))
    ex = [e[0] for e in errs]
    assert ex[0] > ex[1] > ex[2]
    order = fitted_order(a0s, ex)
    # the heel and nozzle boundary layers are (3 I U / T)^(1/3) ~ a0^(2/3) thick
    assert 0.45 < order < 0.85, order
    assert ex[-1] / c["contact_x"] < 4e-3


# -- 2. power identity and mesh convergence -------------------------------------------------------

def test_power_identity_at_discretisation_order(reference):
    """Input power = dissipation, the defect falling at order 2k (k = 1)."""
    ref_prob, ref = reference
    assert ref.power_balance["relative_error"] < 1e-9
    errs, xs = [], []
    ns = [10, 20, 40, 80]
    for n in ns:
        _, r = solve_dragged(TH, 0.15, Discretisation(n, 1, 8.0, 0.15), start=ref_prob)
        errs.append(r.power_balance["relative_error"])
        xs.append(abs(r.contact_x - ref.contact_x))
    h = [1.0 / n for n in ns]
    assert fitted_order(h, errs) == pytest.approx(2.0, abs=0.3)
    assert fitted_order(h, xs) == pytest.approx(2.0, abs=0.3)


@pytest.mark.slow
def test_contact_position_mesh_convergence_p2(reference):
    """x_c and L converge at the nodal order 4 of P2 collocation."""
    ref_prob, ref = reference
    ns = [20, 40, 80, 160]
    ex, eL = [], []
    for n in ns:
        _, r = solve_dragged(TH, 0.15, Discretisation(n, 2, 8.0, 0.15), start=ref_prob)
        ex.append(abs(r.contact_x - ref.contact_x))
        eL.append(abs(r.L - ref.L))
    h = [1.0 / n for n in ns]
    assert fitted_order(h[1:], ex[1:]) > 3.3
    assert ex[-1] < 2e-6


# -- 3. the solution itself -------------------------------------------------------------------------

def test_contact_conditions_and_condition_count(reference):
    """17 unknowns; U(L) = V, d(L) = e_x, omega(L) = 0, z(L) = 0 come out of the solve."""
    prob, r = reference
    assert prob.bvp.n == 17 and STATE[-1] == "L"
    last = prob.bvp.values()[-1]
    i = prob.bvp.index
    assert r.U_contact == pytest.approx(0.15, rel=1e-10)
    assert abs(last[i["x2"]]) < 1e-12
    assert np.allclose([last[i["d0"]], last[i["d1"]], last[i["d2"]]], [1, 0, 0], atol=1e-10)
    assert np.max(np.abs([last[i[f"w{k}"]] for k in range(3)])) < 1e-10
    assert r.contact_x > 0 and r.L > TH.H
    assert r.tension_contact > 0          # the belt pulls at V > U_c
    assert r.heel_angle == 0.0            # forward catenary
    # the horizontal force is constant along the thread (no horizontal body force)
    pr = prob.profiles()
    assert np.ptp(pr["N_x"]) < 1e-8 * np.max(np.abs(pr["N_z"]))


def test_in_plane_solution_is_planar_to_round_off(reference):
    """Started from an out-of-plane perturbed guess, Newton returns to y = 0 exactly."""
    ref_prob, ref = reference
    prob = DraggedThread(TH, 0.15, Discretisation(40, 3, 8.0, 0.15))
    vals = ref_prob.bvp.values()
    sig = ref_prob.bvp.sigma
    i = ref_prob.bvp.index
    pert = vals.copy()
    pert[:, i["x1"]] += 1e-3 * np.sin(np.pi * sig)
    pert[:, i["w0"]] += 1e-2 * np.sin(np.pi * sig)
    prob.bvp.set_values(sig, pert)
    r = prob.solve()
    out = prob.bvp.values()
    scale = {"x1": TH.H, "d1": 1.0, "N1": 1.0, "M0": 1.0, "M2": 1.0, "w0": 1.0, "w2": 1.0}
    for nm in OUT_OF_PLANE:
        assert np.max(np.abs(out[:, prob.bvp.index[nm]])) < 1e-9 * scale[nm], nm
    assert r.y_max < 1e-9


def test_slow_belt_gives_a_backward_heel():
    """Well below the coiling speed the thread curls back before it is laid."""
    _, r = solve_dragged(TH, 0.02)
    assert r.heel_angle > 0.1
    assert r.tension_contact < 0          # compressed at the belt
    assert r.min_z > -1e-9
    assert abs(r.power_balance["relative_error"]) < 1e-6


# -- 4. failure paths --------------------------------------------------------------------------------

@pytest.mark.parametrize("V", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_belt_speed_is_rejected(V):
    with pytest.raises(ValueError, match="belt speed"):
        DraggedThread(TH, V)


def test_no_solution_found_is_reported():
    with pytest.raises(SolveError, match="no steady dragged solution"):
        solve_dragged(TH, 1e3, max_steps=3)


def _cli(*args, tmp):
    return run_case(*args, out=tmp, timeout=600)


@pytest.mark.parametrize("args, msg", [(["--V", "0"], "--V"), (["--V", "-0.1"], "--V"),
                                       (["--H", "9"], "--H"), (["--contact", "moment_free"], "glued")])
def test_cli_bad_input(tmp_path, args, msg):
    p = _cli("dragged_thread", *args, tmp=tmp_path / "r")
    assert p.returncode == 2
    assert msg in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "r").exists()


def test_cli_failed_solve_is_reported(tmp_path):
    p = _cli("dragged_thread", "--V", "0.15", "-snes_max_it", "1", tmp=tmp_path / "r")
    assert p.returncode == 2
    assert "no steady dragged solution" in p.stderr and "Traceback" not in p.stderr


@pytest.mark.slow
def test_cli_smoke(tmp_path):
    out = tmp_path / "r"
    p = _cli("dragged_thread", "--H", "0.8", "--V", "0.15", "--cells", "40", tmp=out)
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    for k in ("contact_x", "L", "U_contact", "a_contact", "heel_angle", "converged", "power_balance",
              "U_c", "V_over_U_c"):
        assert k in s
    assert s["converged"] and math.isclose(s["U_contact"], 0.15, rel_tol=1e-9)
    for f in ("profile.csv", "thread.vtu", "thread.xdmf", "shape.png", "thread.png", "radius_profile.png"):
        assert (out / f).exists(), f


def test_arclength_branch_points_are_steady_solutions():
    """Every pseudo-arclength point solves the fixed-V problem at its V (same contact, same L)."""
    from solver.rod.scenes.dragged import branch
    disc = Discretisation(20, 3, 8.0, 0.15)
    pts = branch(TH, 0.1, 0.03, disc, ds_max=0.1)
    V = np.array([p.result.V for p in pts])
    assert V[0] == pytest.approx(0.1) and V.min() <= 0.03
    fixed = DraggedThread(TH, 0.1, disc)
    for p in pts[2::4]:
        fixed.bvp.set_nodal(p.state[:, :len(STATE)])
        fixed.set_V(p.result.V)
        r = fixed.solve()
        assert r.newton_iterations <= 1
        assert abs(r.contact_x - p.result.contact_x) < 1e-9 and abs(r.L - p.result.L) < 1e-9
