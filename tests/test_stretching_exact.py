"""The FE discretisation on the exact vertical stretching thread (physics notes, section 4).

Gauss-Legendre collocation (P_k tested by derivatives, k-point Gauss rule) converges at
order 2k at the mesh nodes and k+1 in the maximum norm over the cell interiors. Both are
fitted over five meshes.
"""
import numpy as np
import pytest

from meshes.interval import graded_nodes
from solver.reference import exact
from solver.rod.scenes.stretching import StretchingThread

H, U0, A0 = 0.8, 0.003, 0.03


def _solve(n, k, end="free", V=None):
    th = StretchingThread(H, U0, A0, graded_nodes(n), degree=k, end=end, V=V)
    th.guess(exact.free_fall_speed(H, U0) if V is None else V)
    th.solve()
    return th


def _nodal_error(th):
    zeta, U = th.speed()
    Ue, _, _ = exact.stretching_thread(zeta, U0, H)
    vertices = np.isin(np.round(th.bvp.sigma, 12), np.round(th.bvp.nodes, 12))
    return np.max(np.abs(U - Ue)[vertices]) / np.max(Ue), np.max(np.abs(U - Ue)) / np.max(Ue)


def test_fine_mesh_error_below_1e8():
    """Fine mesh (P3, 64 cells): speed error at most 1e-8 relative everywhere (measured 1.3e-9)."""
    th = _solve(64, 3)
    e_nodes, e_all = _nodal_error(th)
    assert e_all < 1e-8, e_all
    U_L = exact.free_fall_speed(H, U0)
    assert abs(th.speed()[1][-1] - U_L) / U_L < 1e-10


@pytest.mark.parametrize("k", [1, 2, 3])
def test_convergence_orders(k):
    """Fitted orders: 2k at the nodes, at least k+1 at all Lagrange points.

    The thread accelerates twenty-fold near the nozzle, so the coarsest meshes are
    pre-asymptotic: the fit uses 8 to 128 cells (16 to 128 for P3, whose error reaches
    1e-12 at 128 cells). Tolerance 0.3 on the slope (measured: 2.00, 3.96, 5.9).
    """
    ns = [8, 16, 32, 64, 128] if k < 3 else [16, 32, 64, 128]
    en, ea = zip(*(_nodal_error(_solve(n, k)) for n in ns))
    h = 1.0 / np.array(ns)
    # Drop meshes whose nodal error is at round-off (1e-13) from the nodal fit.
    ok = np.array(en) > 1e-13
    slope_nodes = np.polyfit(np.log(h[ok]), np.log(np.array(en)[ok]), 1)[0]
    slope_all = np.polyfit(np.log(h), np.log(ea), 1)[0]
    assert ok.sum() >= 4
    assert slope_nodes == pytest.approx(2 * k, abs=0.3), (en, slope_nodes)
    assert slope_all > k + 1 - 0.3, (ea, slope_all)


def test_pulled_end_matches_free_fall_when_V_is_the_free_fall_speed():
    """U(L) = V with V = U_L gives back the tension-free solution (tension at the end -> 0)."""
    U_L = exact.free_fall_speed(H, U0)
    th = _solve(32, 3, end="speed", V=U_L)
    T_end = th.bvp.component("T")[-1] * th.Q
    T_top = th.bvp.component("T")[0] * th.Q
    assert abs(T_end) < 1e-9 * T_top


def test_unknown_term_is_an_error():
    with pytest.raises(ValueError, match="unknown physics term"):
        StretchingThread(H, U0, A0, graded_nodes(4), terms=("gravity", "stretching", "magic"))
    with pytest.raises(ValueError, match="not supported"):
        StretchingThread(H, U0, A0, graded_nodes(4), terms=("gravity", "stretching", "bending"))
