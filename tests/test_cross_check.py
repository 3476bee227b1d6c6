"""Cross-check: the FE solver against scipy's solve_bvp on the same equations.

Two independent discretisations (dolfinx Gauss collocation of degree 3 with SNES;
solve_bvp's 4th-order Lobatto IIIA with residual control and analytic Jacobians) and
independent code for the right-hand sides must agree on Omega_c, R_c, L and a(z) to 1e-5
relative or better at three heights (issue requirement). With solve_bvp at tol 1e-8 and
the FE at 1e-9 discretisation error the measured agreement is about 1e-7.
"""
import numpy as np
import pytest

from solver.reference import bvp_reference as ref
from solver.rod.model import Thread
from solver.rod.scenes.steady import Discretisation, solve_steady

TH = Thread(H=0.8, a0=0.03, U0=0.003)


@pytest.mark.slow
@pytest.mark.parametrize("H", [0.5, 0.8, 1.2])
def test_fe_agrees_with_solve_bvp(H):
    th = TH.with_(H=H)
    prob, fe = solve_steady(th, Discretisation(n_cells=120, degree=3))
    bv = ref.solve(th, tol=1e-8)
    assert bv.converged
    for a, b, name in ((fe.Omega_c, bv.Omega, "Omega_c"), (fe.R_c, bv.R, "R_c"), (fe.L, bv.L, "L"),
                       (fe.U_c, bv.U_c, "U_c")):
        assert a == pytest.approx(b, rel=1e-5), name
    # a(z): the FE profile points (z_i, a_i) against solve_bvp's solution at the same arc
    # length, through its C1 cubic interpolant (no linear interpolation error): the pair
    # (z, a) of both solvers must agree, i.e. the same radius at the same height.
    prof = prob.profiles()
    Yb = bv.Y_at(prof["s"] / bv.L)
    a_bv = np.sqrt(th.Q / (np.pi * Yb[6]))
    assert np.max(np.abs(prof["a"] - a_bv) / a_bv) < 1e-5
    assert np.max(np.abs(prof["z"] - Yb[2])) < 1e-5 * H


@pytest.mark.slow
@pytest.mark.parametrize("change", [dict(terms=TH.terms + ("inertia",)),
                                    dict(gamma=5e-4, terms=TH.terms + ("surface_tension",)),
                                    dict(contact="moment_free")])
def test_optional_terms_and_contact_agree_with_solve_bvp(change):
    """Inertia, surface tension and the moment-free contact: the two codes implement each
    term independently (UFL forms vs numpy right-hand sides); Omega_c, R_c, L to 1e-5."""
    from solver.rod.scenes.steady import SteadyCoiling, solve_robust
    th = TH.with_(**change)
    prob = SteadyCoiling(th, Discretisation(n_cells=120, degree=3))
    fe, _ = solve_robust(prob)
    bv = ref.solve(th, tol=1e-8)
    for a, b, name in ((fe.Omega_c, bv.Omega, "Omega_c"), (fe.R_c, bv.R, "R_c"), (fe.L, bv.L, "L")):
        assert a == pytest.approx(b, rel=1e-5), name
