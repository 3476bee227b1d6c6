"""Tests of the meander stability (solver.rod.scenes.stability, cases/meander_onset.py)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from helpers import fitted_order, run_case

from solver.errors import SolveError
from solver.numerics.eigen import assemble_pencil, dense_spectrum, solve_pencil, sub_pencil
from solver.rod.fem import FirstOrderBVP
from solver.rod.model import Thread
from solver.rod.problem import Discretisation
from solver.rod.scenes.meander_run import QuasiStaticStepper
from solver.rod.scenes.onset import backward_euler_image, fit_rate, onset
from solver.rod.scenes.stability import MeanderStability

ROOT = Path(__file__).resolve().parents[1]
TH = Thread(H=0.8, a0=0.03, U0=0.003)
U_C = 0.05254126219814521        # steady coiling at H = 0.8 (glued contact, P3, 80 cells)


def known_spectrum_problem(n_cells: int = 40, degree: int = 3, beta: float = 3.0):
    r"""Coupled heat equations :math:`u_t = u'' - \beta v`, :math:`v_t = v'' + \beta u` on [0, 1].

    Dirichlet conditions at both ends (at :math:`\sigma = 1` as contact rows, like the rod's),
    written as the first-order system :math:`u' = p`, :math:`p' = u_t + \beta v`,
    :math:`v' = r`, :math:`r' = v_t - \beta u`. Spectrum:
    :math:`\lambda = -(m\pi)^2 \pm i\beta`, m = 1, 2, ...

    Returns:
        (A, B) PETSc matrices.
    """
    from dolfinx import fem

    b = FirstOrderBVP(np.linspace(0.0, 1.0, n_cells + 1), degree, ["u", "p", "v", "r"])
    ut = fem.Function(b.V)
    t = {nm: ut[i] for nm, i in b.index.items()}
    rhs = {"u": b["p"], "p": t["u"] + beta * b["v"], "v": b["r"], "r": t["v"] - beta * b["u"]}
    F = b.residual(rhs, {"u": 0.0, "v": 0.0}, {"p": b["u"], "r": b["v"]})
    return assemble_pencil(F, b.u, ut, b.bcs)


@pytest.fixture(scope="module")
def stab40():
    st = MeanderStability(TH, Discretisation(40, 3, 8.0, 0.15), nev=30)
    st.steady_solve(0.05)
    return st


# -- the eigen-solver on a known spectrum ----------------------------------------------------------

def test_known_spectrum_complex_pairs():
    """u_t = u'' - 3v, v_t = v'' + 3u, Dirichlet: lambda = -(m pi)^2 +- 3i, through the FE + SLEPc path."""
    exact = np.array([-(m * np.pi) ** 2 for m in (1, 2, 3, 4)])
    errs = []
    for n in (10, 20, 40):
        A, B = known_spectrum_problem(n, 3, 3.0)
        ep = solve_pencil(A, B, nev=10)
        lam = ep.values
        up = np.sort(lam[lam.imag > 0].real)[::-1][:4]
        assert np.allclose(lam[lam.imag > 0].imag, 3.0, atol=1e-9)
        errs.append(np.max(np.abs(up - exact) / np.abs(exact)))
    assert errs[-1] < 1e-7
    assert errs[0] > errs[1] > errs[2]
    # SLEPc against dense QZ on the same pencil
    dense = dense_spectrum(A, B)
    near = dense[np.argsort(np.abs(dense))][:8]
    for lam in near:
        assert np.min(np.abs(ep.values - lam)) < 1e-8 * abs(lam)


def test_failed_eigen_solve_is_reported():
    A, B = known_spectrum_problem(20, 2, 3.0)
    with pytest.raises(SolveError, match="eigen-solve"):
        solve_pencil(A, B, nev=30, tol=1e-15, max_it=1)


# -- the dragged thread -----------------------------------------------------------------------------

def test_slepc_matches_dense_qz_on_the_meander_pencil():
    st = MeanderStability(TH, Discretisation(20, 3, 8.0, 0.15), nev=12)
    st.steady_solve(0.06)
    A, B = st.pencil()
    As, Bs = sub_pencil(A, B, st.rows["out"])
    ep = solve_pencil(As, Bs, nev=12)
    dense = dense_spectrum(As, Bs)
    for lam in ep.values[:8]:
        assert np.min(np.abs(dense - lam)) < 1e-7 * (1 + abs(lam))
    # nothing the dense solver sees to the right of SLEPc's leading eigenvalue
    assert dense.real.max() <= ep.values[0].real + 1e-8


def test_no_spurious_unstable_eigenvalue_and_short_backward_euler_steps_are_stable():
    """The whole finite spectrum (dense QZ) at 0.97 V_c: the growing meander pair only; backward Euler with short steps.

    With the vertical no slip as the contact row (instead of the tangency, see
    solver/rod/quasistatic.py) the in-plane family had one spurious real eigenvalue growing
    with the mesh (+80 here, 12 P3 cells, H = 1, a0 = U0 = 0.05), which shift-and-invert
    about 0 does not see and backward-Euler steps shorter than 2/lambda amplify (dt = 0.008:
    2.8 per step; Newton failed). Measured now: in-plane at most -0.2627, out-of-plane the
    pair 0.1632 +- 1.3999i.
    """
    st = MeanderStability(Thread(H=1.0, a0=0.05, U0=0.05), Discretisation(n_cells=12, degree=3), nev=12)
    st.steady_solve(0.1283)
    A, B = st.pencil()
    lam = {}
    for fam in ("in", "out"):
        As, Bs = sub_pencil(A, B, st.rows[fam])
        lam[fam] = dense_spectrum(As, Bs)
    assert lam["in"].real.max() < -0.2, lam["in"][:3]
    assert 0.1 < lam["out"][0].real < 0.25 and lam["out"][2].real < -0.5, lam["out"][:3]
    ts = QuasiStaticStepper(st, 0.008)
    ts.perturb(1e-6)
    ts.run(40)
    q = st.bvp.values()[:, st.bvp.index["q"]]
    assert np.max(np.abs(q)) < 1e-8, np.max(np.abs(q))
    st.bvp.u.x.array[:] = ts.steady


def test_symmetry_split_and_out_of_plane_onset_mode(stab40):
    """The pencil is block diagonal in the two families; the onset-type mode is purely out of plane."""
    assert stab40.coupling() == 0.0
    err, n = stab40.split_check()
    # The worst pairs are an ill-conditioned cluster near Re = -0.5, fixed by round-off only to
    # about 1e-6 (measured 5.6e-7 on dolfinx 0.5.2, 1.1e-6 on 0.9, the same cluster 9e-7 apart
    # between them); a coupling between the families would move eigenvalues by far more.
    assert n >= 20 and err < 1e-5
    sp = stab40.spectrum(vectors=True)
    lead = sp.leading("out", oscillatory=True)
    assert lead.real > 0 and abs(lead.imag) > 1.0           # at V = 0.05 < V_c: a growing meander
    full = stab40.full_spectrum(60)
    j = int(np.argmin(np.abs(full.values - lead)))
    assert abs(full.values[j] - lead) < 1e-6 * abs(lead)
    assert stab40.family_weight(full.vectors[j]) > 1 - 1e-12
    # and the steady state itself is planar
    y = stab40.bvp.component("x1")
    assert np.max(np.abs(y)) < 1e-12


def test_in_plane_transport_modes_have_the_residence_time_period(stab40):
    """The least damped in-plane pair is radius perturbations carried from nozzle to belt:
    its frequency is close to 2 pi / T_res, T_res = int ds / U (tests the mass and time terms of B)."""
    pr = stab40.steady.profiles()
    from scipy.integrate import trapezoid
    T_res = trapezoid(1.0 / pr["U"], pr["s"])
    sp = stab40.spectrum()
    lam = sp.inp[sp.inp.imag > 0]
    least = lam[np.argmax(lam.real)]
    assert least.real < 0
    assert abs(least.imag) * T_res / (2 * np.pi) == pytest.approx(1.0, abs=0.1)


def test_leading_eigenvalues_are_mesh_converged():
    ref = MeanderStability(TH, Discretisation(160, 3, 8.0, 0.15), nev=12)
    ref.steady_solve(0.05)
    lam_ref = ref.spectrum().leading("out", oscillatory=True)
    errs, ns = [], [10, 20, 40]
    for n in ns:
        st = MeanderStability(TH, Discretisation(n, 3, 8.0, 0.15), nev=12)
        st.steady_solve(0.05)
        errs.append(abs(st.spectrum().leading("out", oscillatory=True) - lam_ref) / abs(lam_ref))
    assert errs[-1] < 3e-6
    assert fitted_order([1 / n for n in ns], errs) > 3.5


@pytest.mark.slow
def test_onset_speed_mesh_convergence_and_value():
    """V_c converges at about the nodal order (P2: 4); regression on V_c/U_c at H = 0.8."""
    Vc = {}
    for n, k in ((40, 2), (80, 2), (160, 2), (160, 3)):
        st = MeanderStability(TH, Discretisation(n, k, 8.0, 0.15), nev=24)
        o = onset(st, 2 * U_C, 0.5 * U_C, points=8, tol=1e-11)
        assert o.found
        Vc[(n, k)] = o.V_c
    ref = Vc[(160, 3)]
    e = [abs(Vc[(n, 2)] - ref) for n in (40, 80, 160)]
    assert fitted_order([1 / 40, 1 / 80, 1 / 160], e) > 3.3
    # measured here (P3, 160 cells): V_c/U_c = 0.98136; the seed claims V_c = U_c
    assert ref / U_C == pytest.approx(0.98136, abs=2e-5)


def test_time_stepping_confirms_the_unstable_meander():
    """Backward Euler on the nonlinear quasi-static residual: a generic small out-of-plane
    perturbation at V = 0.05 < V_c grows at the backward-Euler image of the SLEPc eigenvalue."""
    st = MeanderStability(TH, Discretisation(20, 3, 8.0, 0.15), nev=24)
    st.steady_solve(0.05)
    lam = st.spectrum().leading("out", oscillatory=True)
    dt = 0.06
    ts = QuasiStaticStepper(st, dt)
    ts.perturb(1e-6)
    t, y = ts.run(240)
    n = len(t) // 2
    fit = fit_rate(t[n:], y[n:])
    assert fit.real > 0.2
    assert abs(fit - backward_euler_image(lam, dt)) < 1e-3 * abs(lam)
    # the in-plane fields respond only at second order in the amplitude (y -> -y symmetry)
    i = st.bvp.index["x0"]
    dev = np.max(np.abs(st.bvp.values()[:, i] - st.bvp.to_nodal(ts.steady)[:, i]))
    assert dev < 100 * np.max(np.abs(y)) ** 2


# -- the case ------------------------------------------------------------------------------------------

def _cli(*args, tmp):
    return run_case(*args, out=tmp, timeout=600)


@pytest.mark.parametrize("args, msg", [(["--V-hi-over-Uc", "0.3"], "--V-hi-over-Uc"),
                                       (["--inertia"], "quasi-static"), (["--H", "0"], "--H")])
def test_cli_bad_input(tmp_path, args, msg):
    p = _cli("meander_onset", *args, tmp=tmp_path / "r")
    assert p.returncode == 2 and msg in p.stderr and "Traceback" not in p.stderr


def test_cli_no_onset_in_range_is_an_error(tmp_path):
    p = _cli("meander_onset", "--cells", "20", "--V-hi-over-Uc", "3", "--V-lo-over-Uc", "1.5",
             "--scan-points", "3", "--no-plots", tmp=tmp_path / "r")
    assert p.returncode == 2 and "no onset found" in p.stderr


@pytest.mark.slow
def test_cli_smoke(tmp_path):
    out = tmp_path / "r"
    p = _cli("meander_onset", "--cells", "20", "--no-progress", tmp=out)
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    for k in ("V_c", "U_c", "V_c_over_U_c", "omega_c", "omega_over_Omega_c"):
        assert k in s
    assert s["mode_out_of_plane_fraction_in_full_pencil"] > 1 - 1e-10
    assert abs(s["lambda_c"][0]) < 1e-6
    for f in ("scan.csv", "spectrum.csv", "mode.csv", "growth.png", "spectrum.png", "mode.png"):
        assert (out / f).exists(), f
