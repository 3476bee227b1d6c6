"""Tests of the solve_bvp reference solver for steady coiling (solver.reference.bvp_reference).

Layers: hand-written Jacobians against central differences; exact relations every steady
coil must satisfy (no-slip speed, contact curvature, the axial-moment invariant, the power
identity); convergence in the tolerance; both contact models; restarts and continuation;
failure paths.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from solver.errors import SolveError
from solver.reference import bvp_reference as br
from solver.rod.model import Thread

DEFAULT = br.REFERENCE_THREAD
ALL_TERMS = ("gravity", "stretching", "bending", "twist", "inertia", "surface_tension")


@pytest.fixture(scope="module")
def glued():
    return br.solve(DEFAULT, tol=1e-8)


@pytest.fixture(scope="module")
def moment_free():
    return br.solve(DEFAULT.with_(contact="moment_free"), tol=1e-8)


# --------------------------------------------------------------------------- Jacobians

def _fd_columns(f, z, steps):
    """Central differences of f with respect to each entry of z (step steps[i])."""
    cols = []
    for i, h in enumerate(steps):
        e = np.zeros_like(z)
        e[i] = h
        cols.append((f(z + e) - f(z - e)) / (2.0 * h))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize("terms", [DEFAULT.terms, ALL_TERMS], ids=["default", "all_terms"])
def test_rhs_jac_matches_finite_differences(terms):
    thread = DEFAULT.with_(terms=terms, gamma=0.02 if "surface_tension" in terms else 0.0)
    sigma = np.linspace(0.0, 1.0, 7)
    Y, p = br.crude_guess(thread, sigma)
    rng = np.random.default_rng(1)
    Y = Y * (1.0 + 0.1 * rng.standard_normal(Y.shape))   # off any special configuration
    J, Jp = br.rhs_jac(sigma, Y, p, thread)
    scale = np.maximum(np.abs(Y).max(axis=1), 1e-12)
    for k in range(sigma.size):
        def f(y, k=k):
            return br.rhs(sigma[k], y, p, thread)
        Jfd = _fd_columns(f, Y[:, k], 1e-6 * scale)
        Jpfd = _fd_columns(lambda q, k=k: br.rhs(sigma[k], Y[:, k], q, thread), p, 1e-6 * np.abs(p))
        # error of each entry relative to the size of its row (rows differ by ~1e12)
        row = np.abs(J[:, :, k] * scale).max(axis=1, keepdims=True)
        assert np.all(np.abs((J[:, :, k] - Jfd) * scale) <= 1e-7 * row), k
        rowp = np.abs(Jp[:, :, k] * np.abs(p)).max(axis=1, keepdims=True)
        assert np.all(np.abs((Jp[:, :, k] - Jpfd) * np.abs(p)) <= 1e-7 * rowp + 1e-300), k


@pytest.mark.parametrize("contact", ["glued", "moment_free"])
def test_bc_jac_matches_finite_differences(contact):
    thread = DEFAULT.with_(contact=contact)
    rng = np.random.default_rng(2)
    ya, yb, p = rng.standard_normal(16), rng.standard_normal(16), np.array([1.7, 1.1])
    Ja, Jb, Jp = br.bc_jac(ya, yb, p, thread)
    h = np.full(16, 1e-6)
    # the residuals are at most quadratic: central differences are exact up to round-off
    assert np.allclose(Ja, _fd_columns(lambda y: br.bc(y, yb, p, thread), ya, h), rtol=0, atol=1e-9)
    assert np.allclose(Jb, _fd_columns(lambda y: br.bc(ya, y, p, thread), yb, h), rtol=0, atol=1e-9)
    assert np.allclose(Jp, _fd_columns(lambda q: br.bc(ya, yb, q, thread), p, h[:2]), rtol=0, atol=1e-9)


# --------------------------------------------------------------------------- exact relations

def test_free_fall_speed_inverts_the_length_formula():
    for L, U0 in [(0.5, 0.005), (1.0, 0.005), (1.4, 0.01), (2.0, 1e-9)]:
        UL = br.free_fall_speed(L, U0)
        back = math.sqrt(6 * UL) * (math.pi / 2 - math.asin(math.sqrt(U0 / UL)))
        assert back == pytest.approx(L, rel=1e-12)
    # U0 -> 0: the free-fall speed 2 L^2/(3 pi^2) of physics notes section 4
    assert br.free_fall_speed(2.0, 1e-12) == pytest.approx(8 / (3 * math.pi**2), rel=1e-5)


def test_crude_guess_meets_the_kinematic_boundary_conditions():
    sigma = br.default_mesh(101)
    Y, p = br.crude_guess(DEFAULT, sigma)
    r = br.bc(Y[:, 0], Y[:, -1], p, DEFAULT)
    ref = np.concatenate(([DEFAULT.H] * 3, [1] * 3, [DEFAULT.U0], [p[0]] * 3, [DEFAULT.H],
                          [DEFAULT.U0] * 3, [p[0]] * 3, [DEFAULT.H]))
    assert np.all(np.abs(r[:14]) <= 1e-6 * ref[:14])      # nozzle, z = 0, no-slip
    assert np.abs(r[17]) <= 1e-12                          # phase
    assert np.all(np.abs(r[14:17]) <= 0.1 * p[0])          # omega(L): only roughly
    assert np.allclose(np.linalg.norm(Y[br.ID], axis=0), 1.0, atol=1e-6)


@pytest.mark.parametrize("which", ["glued", "moment_free"])
def test_contact_speed_is_coil_speed_and_invariant_is_constant(which, request):
    res = request.getfixturevalue(which)
    assert res.converged
    Y = res.Y
    assert Y[br.IU, -1] == pytest.approx(res.Omega * res.R, rel=1e-9)
    assert abs(Y[2, -1]) < 1e-12 and abs(Y[1, -1]) < 1e-12
    assert abs(Y[5, -1]) < 1e-9                            # horizontal at contact (not imposed)
    assert np.allclose(np.linalg.norm(Y[br.ID], axis=0), 1.0, atol=1e-8)
    inv = res.axial_moment_invariant
    assert np.ptp(inv) <= 1e-8 * np.abs(inv).max()


def test_glued_contact_has_the_coil_curvature(glued, moment_free):
    assert glued.curvature[-1] * glued.R == pytest.approx(1.0, rel=1e-7)
    assert np.abs(glued.Y[br.IW, -1]).max() < 1e-10 * glued.Omega
    # moment-free: M = 0 and the curvature is not forced to 1/R
    assert np.abs(moment_free.Y[br.IM, -1]).max() < 1e-10 * np.abs(moment_free.Y[br.IM]).max()
    assert abs(moment_free.curvature[-1] * moment_free.R - 1.0) > 0.1


def _simpson(res, g):
    """Integral over s of g(Y, F) with Simpson's rule per mesh interval (midpoints from sol)."""
    sm = 0.5 * (res.sigma[1:] + res.sigma[:-1])
    vals = []
    for sg in (res.sigma, sm):
        Y = res.Y_at(sg)
        vals.append(g(Y, br.rhs(sg, Y, res.p, res.thread) / res.L))
    h = np.diff(res.sigma) * res.L
    return float(np.sum(h / 6.0 * (vals[0][:-1] + 4.0 * vals[1] + vals[0][1:])))


def test_power_identity(glued):
    """Gravity's power + boundary power = dissipation (physics notes section 2)."""
    res, Q = glued, DEFAULT.Q

    def dissipation(Y, F):
        U, d, dw = Y[br.IU], Y[br.ID], F[br.IW]
        A = Q / U
        I = A**2 / (4 * math.pi)
        dwd = np.einsum("im,im->m", dw, d)
        perp2 = np.einsum("im,im->m", dw, dw) - dwd**2
        return 3 * A * F[br.IU] ** 2 + 3 * I * perp2 + 2 * I * dwd**2

    D = _simpson(res, dissipation)
    gravity = Q * DEFAULT.H                          # int -A e_z . (U d) ds = Q (z(0) - z(L))
    y0 = res.Y[:, 0]
    boundary = -np.dot(y0[br.IN], y0[br.IU] * y0[br.ID])   # u(L) = omega(L) = omega(0) = 0
    assert gravity + boundary == pytest.approx(D, rel=1e-9)   # bending is 6% of D here


# --------------------------------------------------------------------------- convergence

def test_omega_converges_with_tolerance(glued):
    errs = []
    for tol in (1e-3, 1e-5, 1e-7):
        res = br.solve(DEFAULT, guess=glued, nodes=31, tol=tol)   # rebuilt from a coarse mesh
        errs.append([abs(getattr(res, k) / getattr(glued, k) - 1) for k in ("Omega", "R", "L")])
    errs = np.array(errs)
    assert np.all(errs[1] < errs[0]) and np.all(errs[2] < errs[1])
    assert errs[2].max() < 1e-8      # the FE cross-check needs 1e-5


def test_both_contact_models_at_the_default(glued, moment_free, capsys):
    for res in (glued, moment_free):
        assert res.converged
        assert 0 < res.R < 0.1 and res.R > 2 * res.a_c        # a coil, not a buckled stem
    with capsys.disabled():
        for res in (glued, moment_free):
            print(f"\n{res.thread.contact:12s} U_c={res.U_c:.8f} Omega_c={res.Omega:.8f} R_c={res.R:.8f}")
    # physics notes section 3: Omega_c, R_c differ strongly, U_c by a few per cent
    assert abs(moment_free.U_c / glued.U_c - 1) < 0.1
    assert moment_free.Omega / glued.Omega > 1.5


# --------------------------------------------------------------------------- restarts, continuation

@pytest.mark.parametrize("H", [0.5, 0.8, 1.4])
def test_crude_guess_converges_directly_at_the_seed_heights(H):
    """The recipe the FE side reuses: no continuation needed for glued coils at 0.5..1.4."""
    res = br.solve(DEFAULT.with_(H=H), tol=1e-4, continuation=False)
    assert res.converged and "continuation" not in res.message


def test_continue_in_H_restarts_on_a_coarse_mesh(glued):
    sols = br.continue_in_H(DEFAULT, [1.1, 1.2, 1.3], start=glued, nodes=51, tol=1e-6)
    assert all(s.converged for s in sols)
    Om = [glued.Omega] + [s.Omega for s in sols]
    assert np.all(np.diff(Om) > 0)                      # Omega grows with H (viscous/gravitational)
    assert [s.thread.H for s in sols] == [1.1, 1.2, 1.3]
    assert all(s.Y[2, 0] == pytest.approx(s.thread.H) for s in sols)


@pytest.mark.slow
def test_short_thick_thread_is_reached_by_continuation_in_H():
    # a case where Newton from the crude guess fails (R_c < a(L): beyond the slender model,
    # but a fair test of the machinery)
    thread = Thread(H=0.2, a0=0.05, U0=0.002)
    with pytest.raises(SolveError):
        br.solve(thread, continuation=False)
    res = br.solve(thread, tol=1e-6)
    assert res.converged and "continuation in H" in res.message
    assert res.Y[br.IU, -1] == pytest.approx(res.Omega * res.R, rel=1e-8)


@pytest.mark.slow
def test_moment_free_is_reached_by_the_contact_homotopy():
    thread = DEFAULT.with_(H=0.8, contact="moment_free")
    with pytest.raises(SolveError):
        br.solve(thread, continuation=False)
    res = br.solve(thread, tol=1e-6)
    assert res.converged and "homotopy glued -> moment-free" in res.message
    assert np.abs(res.Y[br.IM, -1]).max() < 1e-8 * np.abs(res.Y[br.IM]).max()


def test_scaled_problem_jacobians_including_the_contact_blend(glued):
    pb = br._Scaled(DEFAULT, glued.Y, glued.p, blend=0.3)
    Z = glued.Y[:, ::400] / pb.S[:, None]
    q = glued.p / pb.Sp
    J, _ = pb.fun_jac(None, Z, q)
    k = 1
    Jfd = _fd_columns(lambda z: pb.fun(None, z[:, None], q)[:, 0], Z[:, k], np.full(16, 1e-7))
    assert np.allclose(J[:, :, k], Jfd, rtol=1e-5, atol=1e-5 * np.abs(J[:, :, k]).max())
    za, zb = Z[:, 0], Z[:, -1]
    Ja, Jb, Jp = pb.bc_jac(za, zb, q)
    h = np.full(16, 1e-6)
    assert np.allclose(Jb, _fd_columns(lambda z: pb.bc(za, z, q), zb, h), atol=1e-8)
    assert np.allclose(Jp, _fd_columns(lambda z: pb.bc(za, zb, z), q, h[:2]), atol=1e-8)


# --------------------------------------------------------------------------- failure paths

def test_bad_input_raises():
    with pytest.raises(ValueError, match="contact"):
        br.solve(DEFAULT.with_(contact="sticky"))
    with pytest.raises(ValueError, match="twist"):
        br.solve(DEFAULT.with_(terms=("gravity", "stretching", "bending")))
    with pytest.raises(ValueError, match="surface_tension"):
        br.solve(DEFAULT.with_(gamma=0.1))
    with pytest.raises(ValueError):
        br.free_fall_speed(-1.0, 0.005)
