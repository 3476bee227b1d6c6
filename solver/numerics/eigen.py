r"""Generalised eigenproblems ``A x = lambda B x`` of compiled dolfinx forms (SLEPc).

* :func:`assemble_pencil`: the pencil of a residual :math:`F(u, \dot u)` linear in
  :math:`\dot u`: :math:`A = \partial F/\partial u`, :math:`B = -\partial F/\partial\dot u`
  (Dirichlet rows: identity in A, zero in B, i.e. infinite eigenvalues);
* :func:`solve_pencil`: the eigenvalues nearest a target by Krylov-Schur with
  shift-and-invert (MUMPS), with numerically infinite eigenvalues and inaccurate pairs
  filtered, and a failure raised rather than returned;
* :func:`sub_pencil` (a block of dofs, e.g. one symmetry family) and
  :func:`dense_spectrum` (scipy's QZ, for validation on small pencils);
* :func:`growth_rate`: the rate of the leading mode seen in a time series (linear
  prediction), to hold a time integration against the pencil's eigenvalue.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from solver.errors import SolveError

log = logging.getLogger(__name__)


def assemble_pencil(F, u, ut, bcs):
    """PETSc matrices A = dF/du and B = -dF/dut (Dirichlet rows: identity in A, zero in B)."""
    import ufl
    from dolfinx import fem

    from solver.numerics.fem_compat import petsc as fpetsc

    V = u.function_space
    du = ufl.TrialFunction(V)
    a = fem.form(ufl.derivative(F, u, du))
    b = fem.form(-ufl.derivative(F, ut, du))
    A = fpetsc.assemble_matrix(a, bcs=bcs, diagonal=1.0)
    A.assemble()
    B = fpetsc.assemble_matrix(b, bcs=bcs, diagonal=0.0)
    B.assemble()
    return A, B


@dataclass
class Eigenpairs:
    """Finite eigenvalues of a pencil, sorted by decreasing real part, with their vectors."""

    values: np.ndarray
    vectors: list = field(default_factory=list)      # complex numpy arrays
    errors: np.ndarray = field(default_factory=lambda: np.zeros(0))
    iterations: int = 0
    wall_time_s: float = 0.0


def solve_pencil(A, B, nev: int = 24, target: float = 0.0, tol: float = 1e-10, err_max: float = 1e-6,
                 max_it: int = 1000, vectors: bool = True, infinite: float = 1e6) -> Eigenpairs:
    """Eigenvalues of ``A x = lambda B x`` nearest ``target``: SLEPc Krylov-Schur, shift-and-invert.

    Eigenvalues with ``|lambda| >= infinite`` (numerically infinite ones) are dropped.

    Raises:
        SolveError: fewer than ``nev`` pairs converged, or a pair whose residual error is above
            ``err_max`` could be the leading one (inaccurate pairs further left are dropped):
            a failed eigen-solve is never returned as a result.
    """
    from slepc4py import SLEPc

    t0 = time.perf_counter()
    eps = SLEPc.EPS().create(A.getComm())
    eps.setOperators(A, B)
    eps.setProblemType(SLEPc.EPS.ProblemType.GNHEP)
    n = A.getSize()[0]
    nev = min(nev, max(1, n - 2))
    eps.setDimensions(nev, min(n - 1, max(2 * nev + 1, nev + 16)))
    eps.setType(SLEPc.EPS.Type.KRYLOVSCHUR)
    st = eps.getST()
    st.setType(SLEPc.ST.Type.SINVERT)
    ksp = st.getKSP()
    ksp.setType("preonly")
    pc = ksp.getPC()
    pc.setType("lu")
    pc.setFactorSolverType("mumps")
    eps.setTarget(target)
    eps.setWhichEigenpairs(SLEPc.EPS.Which.TARGET_MAGNITUDE)
    eps.setTolerances(tol, max_it)
    try:
        eps.solve()
    except Exception as e:  # noqa: BLE001  (PETSc errors carry no SolveError)
        raise SolveError(f"eigen-solve failed in SLEPc: {e}", "SLEPC_ERROR") from None
    nconv = eps.getConverged()
    its = eps.getIterationNumber()
    if nconv < nev:
        raise SolveError(f"eigen-solve: only {nconv} of {nev} eigenpairs converged in {its} iterations",
                         str(eps.getConvergedReason()), float("nan"), its)
    vals, vecs, errs = [], [], []
    vr, vi = A.createVecs()
    for k in range(nconv):
        lam = eps.getEigenpair(k, vr, vi)
        vals.append(complex(lam))
        errs.append(eps.computeError(k))
        if vectors:
            vecs.append(vr.getArray().copy() + 1j * vi.getArray().copy())
    eps.destroy()
    vals = np.array(vals)
    errs = np.array(errs)
    if not np.all(np.isfinite(vals)):
        raise SolveError("eigen-solve: non-finite eigenvalues", "EPS_NAN", float("nan"), its)
    bad = (errs > err_max) & (np.abs(vals) < infinite)
    if np.any(bad):
        # An inaccurate pair far from the imaginary axis does not matter for stability, but
        # one that could be the leading eigenvalue does: then the solve has failed.
        good_re = vals[~bad & (np.abs(vals) < infinite)].real
        if good_re.size == 0 or vals[bad].real.max() >= good_re.max() - 1e-3 * (1 + np.abs(good_re).max()):
            raise SolveError(f"eigen-solve: residual error up to {np.nanmax(errs[bad]):.2e} (accepted {err_max:g}) "
                             f"on an eigenvalue that may be the leading one", "EPS_INACCURATE",
                             float(np.nanmax(errs[bad])), its)
        log.debug("eigen-solve: dropped %d inaccurate pairs (errors up to %.1e)", int(bad.sum()), errs[bad].max())
        vals, errs = vals[~bad], errs[~bad]
        vecs = [v for v, b in zip(vecs, bad) if not b] if vectors else vecs
    # The pencil's infinite eigenvalues map to theta = 0 under shift-and-invert; round-off
    # turns them into huge finite values (seen: 7e7 on 10 cells). Physical rates here are
    # O(1-100) in (g^2/nu)^(1/3), so |lambda| >= 1e6 is treated as infinite.
    keep = np.nonzero(np.abs(vals) < infinite)[0]
    order = keep[np.argsort(-vals[keep].real, kind="stable")]
    return Eigenpairs(vals[order], [vecs[k] for k in order] if vectors else [], errs[order], its,
                      time.perf_counter() - t0)


def sub_pencil(A, B, rows: np.ndarray):
    """The square sub-matrices on the dof indices ``rows`` (serial matrices)."""
    from petsc4py import PETSc
    iset = PETSc.IS().createGeneral(np.asarray(rows, dtype=np.int32), comm=A.getComm())
    return A.createSubMatrix(iset, iset), B.createSubMatrix(iset, iset)


def dense_spectrum(A, B, cutoff: float = 1e6) -> np.ndarray:
    """All finite eigenvalues of a small pencil by scipy's QZ (for validation only)."""
    import scipy.linalg as sl
    Ad = A.convert("dense").getDenseArray()
    Bd = B.convert("dense").getDenseArray()
    w = sl.eig(Ad, Bd, right=False, homogeneous_eigvals=True)
    alpha, beta = w
    fin = np.abs(beta) > 1e-300
    lam = alpha[fin] / beta[fin]
    lam = lam[np.abs(lam) < cutoff]
    return lam[np.argsort(-lam.real)]


def growth_rate(t, y, t0: float, t1: float, n: int = 400) -> complex:
    """The complex rate of one growing (or decaying) oscillating pair in the series y(t) on [t0, t1].

    The series is resampled uniformly (n points, cubic spline) and fitted by the two-term
    linear prediction y_k = a y_(k-1) + b y_(k-2) in least squares; the root of largest
    modulus of z^2 - a z - b is exp(lambda h). Returns lambda with a non-negative imaginary part.
    """
    from scipy.interpolate import CubicSpline

    t, y = np.asarray(t, float), np.asarray(y, float)
    sel = (t >= t0) & (t <= t1)
    tu = np.linspace(t[sel][0], t[sel][-1], n)
    yu = CubicSpline(t[sel], y[sel])(tu)
    a, b = np.linalg.lstsq(np.column_stack([yu[1:-1], yu[:-2]]), yu[2:], rcond=None)[0]
    z = np.roots([1.0, -a, -b]).astype(complex)
    lam = np.log(z[np.argmax(np.abs(z))]) / (tu[1] - tu[0])
    return complex(lam.real, abs(lam.imag))
