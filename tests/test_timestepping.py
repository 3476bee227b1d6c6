"""Tests of the time integrator (solver/numerics/timestepping.py) and its linear solvers.

* The linear solvers (solver/numerics/linsolve.py, solver/numerics/condensed.py) on a real
  belt Newton matrix: each solution against PETSc's LU on dolfinx's pattern, to round-off.
* The zero-copy reader of AIJ/BAIJ values, and the compressed pattern that grows when a new
  nonzero appears.
* TSIntegrator on a DAE with a known solution (an oscillator and an algebraic product): the
  global error falls at BDF's order against the steps, the algebraic unknown and the dense
  output follow, and every linear solver takes the same steps.
"""
from __future__ import annotations

import numpy as np
import pytest
import ufl
from dolfinx import fem
from petsc4py import PETSc

from meshes.interval import interval_mesh
from solver.numerics import fem_compat as fc
from solver.numerics import linsolve, timestepping
from solver.numerics.condensed import CondensedLU, IntervalLayout
from solver.numerics.timestepping import TSIntegrator

# -- linear solvers on a belt Newton matrix --------------------------------------------------------------

@pytest.fixture(scope="module")
def belt_matrix():
    """The Newton matrix (BAIJ) of a belt run after a few steps: 12 P3 cells, 20 fields (740 unknowns)."""
    from solver.rod.model import Thread
    from solver.rod.problem import Discretisation
    from solver.rod.scenes import belt_io
    from solver.rod.scenes.belt import BeltSimulation
    ref = belt_io.prepare(Thread(H=1.0, a0=0.05, U0=0.05), Discretisation(n_cells=12, degree=3))
    sim = BeltSimulation(ref.thread, ref.disc, 0.9 * ref.U_c, ref.result)
    sim.start_coiling(ref.problem, 1e-3, ramp=1.0)
    for _ in range(12):
        sim.integ.step()
    # BAIJ with the python sparse LU (the default on PETSc 3.18), AIJ with PETSc's LU elsewhere
    assert sim.integ.stats.jacobians >= 1
    assert sim.integ.A.getType() == ("seqbaij" if timestepping.default_linear_solver() == "sparse" else "seqaij")
    yield sim
    sim.integ.destroy()


def _baij(sim):
    """The belt Newton matrix as BAIJ (the integrator's own, or a converted copy)."""
    A = sim.integ.A
    return A if A.getType() == "seqbaij" else _copy_as(A, "baij")


def _copy_as(M, mat_type):
    """A converted copy (petsc4py's ``convert`` without ``out`` converts in place)."""
    out = PETSc.Mat()
    M.convert(mat_type, out)
    return out


def _solve_with(ctx, M, b):
    pc = linsolve.python_pc(ctx, M)
    x = b.duplicate()
    pc.apply(b, x)
    out = x.getArray().copy()
    pc.destroy()
    x.destroy()
    return out


#: the python sparse LU is validated on PETSc 3.18 only (timestepping.SPARSE_LU_PETSC): on 3.22
#: (Debian 13) its factors were wrong in CI, so the integrator does not use it there by default
SPARSE_VALIDATED = timestepping.default_linear_solver() == "sparse"
needs_sparse = pytest.mark.skipif(not SPARSE_VALIDATED, reason="the python sparse LU is validated on PETSc 3.18 only "
                                  "(wrong factors on 3.22; the integrator's default there is PETSc's LU)")


@needs_sparse
def test_linear_solvers_equal_petsc_lu_to_round_off_on_a_belt_jacobian(belt_matrix):
    Ab = _baij(belt_matrix)
    Aa = _copy_as(Ab, "aij")
    dense = _copy_as(Aa, "dense").getDenseArray().copy()
    n = dense.shape[0]
    b = Aa.createVecLeft()
    b.setArray(np.random.default_rng(3).standard_normal(n))
    rhs = b.getArray().copy()
    x_lu = _solve_with(linsolve.SparseLU(compress=False), Aa, b)        # pc_type lu on dolfinx's pattern
    cond = np.linalg.cond(dense)
    eps = np.finfo(float).eps
    lay = IntervalLayout.from_space(belt_matrix.bvp.V)
    cases = [("sparse (qmd)", linsolve.SparseLU(), Ab), ("sparse (rcm)", linsolve.SparseLU("rcm"), Ab),
             ("condensed", linsolve.CondensedPC(lay), Ab), ("condensed from aij", linsolve.CondensedPC(lay), Aa)]
    for name, ctx, M in cases:
        x = _solve_with(ctx, M, b)
        # backward error: a stable direct solve leaves a residual of a few ulps of |A||x|
        # (measured 1e-16 to 1e-15 for all four)
        backward = np.linalg.norm(dense @ x - rhs) / (np.linalg.norm(dense, np.inf) * np.linalg.norm(x, np.inf))
        assert backward < 1e-13, (name, backward)
        # two stable solves differ by at most about cond(A) eps (here 8e7 eps = 2e-8); measured
        # 4e-12 to 1e-11: a wrong block (a sign, a transposed block, a lost entry) gives O(1)
        diff = np.linalg.norm(x - x_lu) / np.linalg.norm(x_lu)
        assert diff < min(cond * eps, 1e-9), (name, diff, cond)
    # the Jacobian is ill-conditioned enough for round-off to show: the comparison means something
    assert cond > 1e5


def test_the_condensed_layout_is_the_cell_structure(belt_matrix):
    V = belt_matrix.bvp.V
    lay = IntervalLayout.from_space(V)
    assert lay.n_cells == 12 and lay.interior.shape == (12, 2) and lay.bs == 20
    assert lay.n == V.dofmap.index_map.size_local * 20
    x = V.tabulate_dof_coordinates()[:, 0]
    assert np.all(np.diff(x[lay.vertices]) > 0)
    inner = x[lay.interior]
    assert np.all((inner > x[lay.vertices[:-1], None]) & (inner < x[lay.vertices[1:], None]))
    # a coupling beyond a cell's nodes (a global unknown) is refused, not solved wrongly
    rd = linsolve.MatrixReader(_baij(belt_matrix))
    ip, ix = rd.indptr.copy(), rd.indices.copy()
    row0 = np.arange(ip[0], ip[1])
    far = int(lay.vertices[-1]) * 20
    ix2 = np.sort(np.concatenate([ix[row0], [far]])) if far not in ix[row0] else ix[row0]
    ip2 = ip.copy()
    ip2[1:] += len(ix2) - len(row0)
    with pytest.raises(ValueError, match="outside the cell structure"):
        CondensedLU(lay, ip2, np.concatenate([ix2, ix[ip[1]:]]))


def test_reader_reads_aij_and_baij_in_place(belt_matrix):
    Ab = _baij(belt_matrix)
    Aa = _copy_as(Ab, "aij")
    for M in (Ab, Aa):
        rd = linsolve.MatrixReader(M)
        assert rd.zero_copy, M.getType()
        assert np.array_equal(rd.csr_values(M), M.getValuesCSR()[2])
    # a view: a change of the matrix shows in it
    rd = linsolve.MatrixReader(Aa)
    before = rd.csr_values(Aa)
    Aa.scale(2.0)
    assert np.array_equal(rd.csr_values(Aa), 2.0 * before)


@needs_sparse
def test_sparse_lu_grows_its_pattern_when_a_new_nonzero_appears():
    n = 6
    A = PETSc.Mat().createAIJ((n, n), nnz=3)
    for i in range(n):
        A.setValue(i, i, 4.0)
        for j in (i - 1, i + 1):
            if 0 <= j < n:
                A.setValue(i, j, 0.0)                  # in the pattern, zero for now
    A.assemble()
    ctx = linsolve.SparseLU()
    b = A.createVecLeft()
    b.setArray(np.arange(1.0, n + 1))
    x = _solve_with(ctx, A, b)
    assert ctx.nnz == n and np.allclose(x, np.arange(1.0, n + 1) / 4.0)
    A.setValue(2, 3, 1.0)
    A.assemble()
    pc = linsolve.python_pc(ctx, A)
    y = b.duplicate()
    pc.apply(b, y)
    dense = _copy_as(A, "dense").getDenseArray()
    assert ctx.pattern_builds == 2 and ctx.nnz == n + 1
    assert np.allclose(dense @ y.getArray(), b.getArray(), rtol=1e-14, atol=1e-14)


# -- a DAE with a known solution --------------------------------------------------------------------------

def _oscillator():
    r"""y0' = -y1, y1' = y0 and the algebraic w = y0 y1, on each node of a P1 mesh: (cos t, sin t, sin 2t / 2)."""
    msh = interval_mesh(np.linspace(0.0, 1.0, 3))
    V = fc.functionspace(msh, fc.element("Lagrange", "interval", 1, shape=(3,)))
    u, ut, v = fem.Function(V), fem.Function(V), ufl.TestFunction(V)
    u.x.array[0::3] = 1.0
    F = ((ut[0] + u[1]) * v[0] + (ut[1] - u[0]) * v[1] + (u[2] - u[0] * u[1]) * v[2]) * ufl.dx
    return F, u, ut


def _integrate(tol, T=20.0, order=3, **kw):
    F, u, ut = _oscillator()
    atol = np.tile([tol, tol, 1e10], u.x.array.size // 3)        # the algebraic unknown out of the error norm
    integ = TSIntegrator(F, u, ut, [], rtol=tol, atol=atol, order=order, dt0=1e-4, **kw)
    integ.newton_scales(np.ones(u.x.array.size))
    while integ.time < T - 1e-12:
        integ.ts.setMaxTime(T)
        integ.step()
    t, y = integ.time, u.x.array.copy()
    mid = 0.5 * (float(integ.ts.getPrevTime()) + t)
    out = {"y": y, "steps": integ.stats.steps, "t": t, "stats": integ.stats,
           "err": max(np.max(np.abs(y[0::3] - np.cos(t))), np.max(np.abs(y[1::3] - np.sin(t)))),
           "err_alg": np.max(np.abs(y[2::3] - 0.5 * np.sin(2 * t))),
           "err_dense": np.max(np.abs(integ.interpolate(mid)[0::3] - np.cos(mid))),
           "err_rate": np.max(np.abs(integ.rate(t)[0::3] + np.sin(t)))}
    integ.destroy()
    return out


@pytest.mark.parametrize("order", [2, 3])
def test_bdf_global_error_falls_at_its_order(order):
    from helpers import fitted_order
    runs = [_integrate(tol, order=order) for tol in (1e-5, 1e-6, 1e-7, 1e-8)]
    steps = np.array([r["steps"] for r in runs], dtype=float)
    err = np.array([r["err"] for r in runs])
    # over 3 periods with error control per step: error ~ (1/steps)^p, measured 3.0 (BDF3), 2.0 (BDF2)
    p = -fitted_order(steps, err)
    assert abs(p - order) < 0.3, (order, p, steps, err)
    for r in runs:
        # the algebraic unknown follows (index 1), and the dense output is as accurate as the steps
        assert r["err_alg"] < 3 * r["err"] and r["err_dense"] < 3 * r["err"] and r["err_rate"] < 10 * r["err"], r
    # steps grow as tol^(-1/(p+1)): 10^(1/4) = 1.78 a decade for BDF3, 10^(1/3) = 2.15 for BDF2
    assert abs(np.mean(np.diff(np.log10(steps))) - 1.0 / (order + 1)) < 0.05, steps


@pytest.mark.parametrize("kw", [{"linear_solver": "petsc"}, {"linear_solver": "lu"},
                                {"linear_solver": "sparse", "matrix_type": "aij"},
                                {"linear_solver": "condensed"}, {"lifting": "always"}])
def test_every_linear_solver_takes_the_same_steps(kw):
    base = _integrate(1e-6)
    r = _integrate(1e-6, **kw)
    # the direct solvers differ by round-off only: the same steps, the same answer to round-off
    assert r["steps"] == base["steps"]
    assert np.allclose(r["y"], base["y"], rtol=1e-10, atol=1e-12)
    assert r["stats"].jacobians >= 1 and r["stats"].cpu_total > 0.0


def test_the_split_jacobian_gives_the_same_solution_to_the_tolerance():
    base = _integrate(1e-6)
    r = _integrate(1e-6, jacobian="split")
    # other Newton matrices (the shift updated, the parts kept): other Newton iterates, so the
    # same solution to Newton's accuracy (newton_kappa of the local error), not to round-off
    assert abs(r["steps"] - base["steps"]) <= 2
    assert np.allclose(r["y"], base["y"], atol=0.1 * base["err"])
    assert r["stats"].reshifts + r["stats"].jacobians >= 2


def test_bad_choices_are_refused():
    from solver.errors import ParameterError
    F, u, ut = _oscillator()
    for kw in ({"linear_solver": "mumps"}, {"jacobian": "both"}, {"matrix_type": "dense"}):
        with pytest.raises(ParameterError):
            TSIntegrator(F, u, ut, [], **kw)
