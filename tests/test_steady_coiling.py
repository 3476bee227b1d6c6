"""Steady coiling (FE rod): identities, convergence, limits, hard cases and failure paths.

Default thread: H = 0.8, a0 = 0.03, U0 = 0.003 (units nu = g = rho = 1).
"""
import math

import numpy as np
import pytest

from solver.errors import SolveError
from solver.reference.exact import free_fall_speed
from solver.rod.model import Thread
from solver.rod.scenes.steady import Discretisation, SteadyCoiling, solve_robust, solve_steady

TH = Thread(H=0.8, a0=0.03, U0=0.003)


@pytest.fixture(scope="module")
def default():
    return solve_steady(TH, Discretisation(n_cells=80, degree=3))


def test_contact_identities(default):
    """Glued contact: |kappa(L)| R_c = 1 and U(L) = Omega_c R_c; (M + x x N).e_z is constant.

    These hold exactly for the discrete solution at the contact node (they are imposed
    through the contact rows), so the tolerance is round-off (1e-9).
    """
    prob, r = default
    assert r.converged
    assert r.kappa_contact * r.R_c == pytest.approx(1.0, abs=1e-9)
    assert r.U_contact == pytest.approx(r.Omega_c * r.R_c, rel=1e-9)
    assert r.invariant_spread < 1e-9
    # the thread reaches the plate horizontally
    d = prob.bvp.values()[-1, 3:6]
    assert abs(d[2]) < 1e-10 and abs(np.linalg.norm(d) - 1) < 1e-10


def test_power_identity_converges_at_order_2k():
    """Relative error of input power vs dissipation -> 0 at order 2k = 4 for P2 (fit 3.6..4.8).

    Measured: 1.3e-4, 6.5e-6, 3.8e-7, 2.3e-8 for 20..160 cells (slope 4.15).
    """
    ns = [20, 40, 80, 160]
    errs = []
    for n in ns:
        _, r = solve_steady(TH, Discretisation(n_cells=n, degree=2))
        errs.append(r.power_balance["relative_error"])
    slope = -np.polyfit(np.log(ns), np.log(errs), 1)[0]
    assert 3.6 < slope < 4.8, (errs, slope)
    assert errs[-1] < 1e-7


def test_omega_mesh_convergence_order():
    """Omega_c converges at the nodal order 2k = 4 for P2 (against a P3 fine reference)."""
    _, ref = solve_steady(TH, Discretisation(n_cells=160, degree=3))
    ns = [20, 40, 80, 160]
    errs = []
    for n in ns:
        _, r = solve_steady(TH, Discretisation(n_cells=n, degree=2))
        errs.append(abs(r.Omega_c - ref.Omega_c) / ref.Omega_c)
    slope = -np.polyfit(np.log(ns[1:]), np.log(errs[1:]), 1)[0]
    assert 3.5 < slope < 5.0, (errs, slope)


def test_default_values_are_mesh_converged(default):
    """P3/80 cells against P3/160: Omega_c, R_c, L agree to 1e-8 (measured 3e-9)."""
    _, r = default
    _, fine = solve_steady(TH, Discretisation(n_cells=160, degree=3))
    for key in ("Omega_c", "R_c", "L", "U_c"):
        assert getattr(r, key) == pytest.approx(getattr(fine, key), rel=1e-8), key


def test_small_nozzle_tends_to_free_fall():
    """As a0 shrinks (bending negligible), U_c -> the free-fall speed of the same height.

    Measured U_c/U_ff: 0.889, 0.926, 0.950, 0.966 for a0 = 0.03/2^j: the deficit falls by a
    factor of about 1.5 per halving (about a0^0.57, the bending boundary layer thinning).
    """
    U_ff = free_fall_speed(TH.H, TH.U0)
    ratios = []
    for j in range(4):
        _, r = solve_steady(TH.with_(a0=0.03 / 2**j))
        ratios.append(r.U_c / U_ff)
    deficit = 1 - np.array(ratios)
    assert np.all(deficit > 0)
    assert np.all(deficit[1:] / deficit[:-1] < 0.8), ratios
    assert deficit[-1] < 0.04


def test_contact_models_differ_as_documented(default):
    """Moment-free contact: U_c within a few per cent of glued, Omega_c and R_c very different."""
    prob, r = default
    other = SteadyCoiling(TH.with_(contact="moment_free"), Discretisation(80, 3))
    r2, _ = solve_robust(other)
    assert abs(r2.U_c - r.U_c) / r.U_c < 0.05
    assert r2.Omega_c / r.Omega_c > 1.5
    M_end = other.bvp.values()[-1, 10:13]
    assert np.max(np.abs(M_end)) < 1e-10


@pytest.mark.slow
@pytest.mark.parametrize("change", [dict(H=0.3), dict(H=2.0), dict(a0=0.003),
                                    dict(H=2.0, terms=TH.terms + ("inertia",)),
                                    dict(H=1.1, terms=TH.terms + ("inertia",)),
                                    dict(H=1.4, terms=TH.terms + ("inertia",))])
def test_hard_cases_converge_or_fail_clearly(change):
    """Hard cases: short and tall threads, a nozzle ten times smaller (thin heel), inertia
    (H = 1.4 is past the folds of the inertial curve: reached by the inertia homotopy).

    Each must converge to a state that passes the identities, or raise SolveError: never
    a silent wrong answer.
    """
    th = TH.with_(**change)
    prob = SteadyCoiling(th, Discretisation(n_cells=120, degree=3))
    try:
        r, _ = solve_robust(prob)
    except SolveError as e:
        assert e.reason
        pytest.fail(f"hard case {change} did not converge: {e}")
    assert r.kappa_contact * r.R_c == pytest.approx(1.0, abs=1e-8)
    assert r.power_balance["relative_error"] < 1e-5
    assert r.L > th.H and r.R_c < th.H


def test_diverged_newton_reports_reason_and_keeps_state():
    """A solve capped at one Newton iteration raises SolveError with SNES's reason and residual,
    and restores the state it started from."""
    prob = SteadyCoiling(TH, Discretisation(20, 2), petsc_options={"snes_max_it": 1})
    prob.crude_guess()
    before = prob.bvp.values()
    with pytest.raises(SolveError) as err:
        prob.solve()
    assert "DIVERGED_MAX_IT" in err.value.reason
    assert math.isfinite(err.value.residual) and err.value.residual > 0
    np.testing.assert_array_equal(prob.bvp.values(), before)


def test_terms_are_checked():
    with pytest.raises(ValueError, match="needs the physics term 'bending'"):
        SteadyCoiling(TH.with_(terms=("gravity", "stretching", "twist")))
    with pytest.raises(ValueError, match="unknown physics term"):
        SteadyCoiling(TH.with_(terms=TH.terms + ("electrostatics",)))


def test_continuation_halves_steps_then_gives_up():
    """natural_step halves a failing step and reports where it stalled."""
    from solver.numerics.continuation import natural_step
    conv, _ = solve_steady(TH, Discretisation(20, 2))
    # two Newton iterations per step at most: the far target needs many halvings
    prob = SteadyCoiling(TH, Discretisation(20, 2), petsc_options={"snes_max_it": 2})
    prob.bvp.set_nodal(conv.bvp.values())
    H0 = prob.get_param()
    with pytest.raises(SolveError, match="stalled"):
        natural_step(prob, 3.0, min_fraction=1 / 8)
    assert prob.get_param() == pytest.approx(H0, abs=0.3 * (3.0 - H0))


# -- nothing silent (issue 7): false convergence, coexisting states, the contact comparison ---------

def test_small_newton_step_with_large_residual_is_not_convergence():
    """SNES may stop on a tiny relative step (stol) with the residual still large: that is a
    failure. With a vanishing exit speed (U0 = 1e-12) Newton stalls that way; the solve must
    raise with the residual it really has, and restore the state."""
    prob = SteadyCoiling(TH.with_(U0=1e-12), Discretisation(40, 3))
    prob.crude_guess()
    before = prob.bvp.values()
    with pytest.raises(SolveError) as err:
        prob.solve()
    assert err.value.residual > prob.solver.accept_atol or "DIVERGED" in err.value.reason
    np.testing.assert_array_equal(prob.bvp.values(), before)


def test_every_accepted_solve_has_a_small_residual(default):
    """The acceptance threshold is what it says: the residual of the returned state is below it."""
    prob, r = default
    assert r.converged and r.residual <= prob.solver.accept_atol
    assert prob.solver.residual_norm() <= prob.solver.accept_atol


def test_arclength_corrector_requires_a_small_residual():
    """A corrector step whose Newton update is small but whose residual is not is refused."""
    from solver.numerics.continuation import Arclength, ArclengthOptions
    prob, _ = solve_steady(TH, Discretisation(20, 2))
    arc = Arclength(prob, ArclengthOptions(ds=0.02))
    arc.initial_tangent(1.0)
    prob.solver.accept_atol = 0.0          # no residual is small enough now
    with pytest.raises(SolveError):
        arc.step(0.02)
    assert prob.get_param() == pytest.approx(TH.H)   # the start is restored


@pytest.mark.slow
def test_inertial_coil_does_not_depend_on_the_mesh_and_lies_on_the_uc_curve_branch():
    """H = 3 with inertia: several coils coexist. The returned one (inertia homotopy by
    pseudo-arclength from the inertia-free coil) is the same on 40 and 80 cells (to their discretisation error;
    the coexisting coils differ by 35 %), and it is the
    coil of the uc_curve --inertia branch continued from H = 0.5 (through its four folds).
    The moment-free contact compared on that same coil differs by a few per cent in U_c
    (measured +2.40 %; across coexisting coils it differed by +38 %)."""
    from solver.numerics.continuation import Arclength, ArclengthOptions
    th = TH.with_(H=3.0, terms=TH.terms + ("inertia",))
    res = {}
    for n in (40, 80):
        prob = SteadyCoiling(th, Discretisation(n, 3))
        res[n], how = solve_robust(prob)
        assert how == "inertia homotopy"
    assert res[40].U_c == pytest.approx(res[80].U_c, rel=1e-4)     # discretisation error 4e-5 on 40 cells
    from solver.rod.scenes.steady import other_contact
    mf = other_contact(prob, "moment_free")
    assert 0.0 < (mf.U_c - res[80].U_c) / res[80].U_c < 0.05
    # the branch in H from H = 0.5 (unique coil there), pseudo-arclength to H = 3
    branch = SteadyCoiling(th.with_(H=0.5), Discretisation(40, 3))
    solve_robust(branch)
    arc = Arclength(branch, ArclengthOptions(ds=0.06, ds_max=0.25, ds_min=1e-6, state_weight=0.25))
    arc.initial_tangent(1.0)
    pts = []
    arc.run(2000, stop=lambda H: H >= 3.0, callback=lambda H, r: pts.append((H, r.U_c)))
    H = np.array([p[0] for p in pts])
    assert np.sum(np.diff(np.sign(np.diff(H))) != 0) >= 4        # the four folds were passed
    k = int(np.argmax(H >= 3.0))
    U_branch = np.interp(3.0, H[k - 1:k + 1], [pts[k - 1][1], pts[k][1]])
    assert res[40].U_c == pytest.approx(U_branch, rel=2e-3)        # linear interpolation error


@pytest.mark.slow
def test_contact_comparison_is_on_one_coil_and_finds_the_moment_free_state_at_H_03():
    """At H = 0.3 the moment-free coil is not reached from the crude guess; continued from the
    glued coil in the contact blend it is, and it agrees with the independent solve_bvp
    reference (U_c = 0.010014 there)."""
    from solver.reference import bvp_reference as ref
    from solver.rod.scenes.steady import other_contact
    th = TH.with_(H=0.3)
    prob, glued = solve_steady(th, Discretisation(80, 3))
    mf = other_contact(prob, "moment_free")
    assert prob.thread.contact == "moment_free"
    assert np.max(np.abs(prob.bvp.values()[-1, 10:13])) < 1e-10          # M(L) = 0
    bv = ref.solve(th.with_(contact="moment_free"), tol=1e-8)
    assert mf.U_c == pytest.approx(bv.R * bv.Omega, rel=1e-5)
    assert mf.U_c == pytest.approx(0.010014, rel=1e-4)
    # and back: the glued coil again
    back = other_contact(prob, "glued")
    assert back.U_c == pytest.approx(glued.U_c, rel=1e-10)


def test_bad_petsc_option_is_a_parameter_error():
    from solver.errors import ParameterError
    with pytest.raises(ParameterError, match="snes_type bogus"):
        SteadyCoiling(TH, Discretisation(10, 2), petsc_options={"snes_type": "bogus"})
