r"""Linear stability of the steady dragged thread: the onset of meandering (SLEPc).

**Dynamics.** Inertia off (the seed's quasi-static limit; physics notes, section 6): at each
instant the balances of section 2 fix the velocity and angular velocity from the current
shape and radius (a linear problem in the rates), and the shape moves with that velocity.
Arc length :math:`s\in[0, L(t)]` from the nozzle labels the centreline :math:`x(s,t)`,
:math:`d = x_s`. Let :math:`W(s,t)` be the speed of the material relative to this
parametrisation; the material velocity is

.. math:: u = x_t|_s + W d .

The arc-length constraint :math:`|x_s| = 1` holds in time iff :math:`W_s = d\cdot u_s = e`
(the axial strain rate), with :math:`W(0) = U_0` because the nozzle point is fixed; the
shear-rigid kinematics :math:`u_s = \omega\times d + e\,d` then reads

.. math:: d_t|_s + W d_s = \omega\times d ,

i.e. :math:`d_s = (\omega\times d - d_t)/W`, which reduces to the steady
:math:`d' = (\omega/U)\times d` when :math:`d_t = 0` (then :math:`W = U`). Mass: a material
element of length :math:`\ell` and section :math:`A` keeps :math:`A\ell`, so
:math:`A_t + (AW)_s = 0`. We write :math:`AW = Q(1+q)`: the flux deviation :math:`q`
obeys :math:`q_s = -A_t/Q`, :math:`q(0) = 0`. The force and moment balances and the
constitutive laws are those of the steady problem with :math:`U\to W` and :math:`A = Q(1+q)/W`.

**Unknowns and conditions.** The 16 fields of :mod:`solver.rod.dragged` with :math:`U`
read as :math:`W`, the free length :math:`L(t)` and :math:`q`: 18. Nozzle (11, strong):
:math:`x = (0,0,H)`, :math:`d = -e_z`, :math:`W = U_0`, :math:`\omega = 0`, :math:`q = 0`.
Belt (7): :math:`z(L) = 0`, no slip :math:`u(L) = W d + x_t = V e_x`, glued
:math:`\omega(L) = 0`. The steady state is the one of :mod:`solver.rod.dragged` (with
:math:`q = 0`). The tangency of the thread to the belt is not imposed: it follows from
:math:`u_z(L) = 0` and :math:`z(L(t), t) = 0` (linearised:
:math:`\lambda\,\delta z + V\delta d_z = 0` with :math:`\delta z = 0`).

**Moving domain.** On :math:`\sigma = s/L(t)` the time derivative at fixed :math:`s` is
:math:`f_t|_s = f_t|_\sigma - \sigma (L_t/L) f_\sigma`. Writing the collocation residual as
:math:`F(y, \dot y)` with :math:`\dot y = y_t|_\sigma` (linear in :math:`\dot y`) and
linearising about the steady state :math:`\bar y` (:math:`\dot{\bar y} = 0`), a perturbation
:math:`y = \bar y + \epsilon\phi e^{\lambda t}` gives the generalised eigenproblem

.. math:: A\phi = \lambda B\phi,\qquad A = \partial_y F(\bar y, 0),\quad B = -\partial_{\dot y}F(\bar y, 0).

Dirichlet rows are identity rows in :math:`A` and zero rows in :math:`B`; the algebraic
rows (e.g. :math:`x' = Ld`, the force balance) have no :math:`B` part, so the pencil has
many infinite eigenvalues; shift-and-invert (SLEPc, MUMPS) maps them to zero.

**Symmetry.** The steady solution lies in the plane y = 0. Under the reflection
:math:`y\to -y`, polar vectors (x, d, N) change the sign of their y component and axial
vectors (M, :math:`\omega`) that of their x and z components, so the pencil is block
diagonal: out-of-plane fields (y, d_y, N_y, M_x, M_z, :math:`\omega_x`, :math:`\omega_z`;
the meanders) and in-plane fields (the other 11). Each family is solved on its own.

**Onset.** :math:`V_c` is where the leading out-of-plane pair crosses
:math:`\mathrm{Re}\,\lambda = 0` on decreasing V; :math:`\omega_c = |\mathrm{Im}\,\lambda|`
there, compared with the coiling frequency :math:`\Omega_c` (seed; physics notes s.5).
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from meshes.interval import graded_nodes
from solver.errors import SolveError
from solver.rod.dragged import STATE, DraggedThread, dragged_disc, rod_equations
from solver.rod.fem import FirstOrderBVP
from solver.rod.model import Thread, check_terms
from solver.rod.steady import Discretisation

log = logging.getLogger(__name__)

STAB_STATE = STATE + ["q"]
OUT_OF_PLANE = ("x1", "d1", "N1", "M0", "M2", "w0", "w2")
IN_PLANE = tuple(nm for nm in STAB_STATE if nm not in OUT_OF_PLANE)
FAMILIES = {"out": OUT_OF_PLANE, "in": IN_PLANE}


# -- the generic pencil and eigen-solver -----------------------------------------------------------

def assemble_pencil(F, u, ut, bcs):
    """PETSc matrices A = dF/du and B = -dF/dut (Dirichlet rows: identity in A, zero in B)."""
    import ufl
    from dolfinx import fem

    from solver.fem_compat import petsc as fpetsc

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


# -- a problem with a known spectrum, through the same path -----------------------------------------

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


# -- the dragged thread ------------------------------------------------------------------------------

@dataclass
class SpectrumResult:
    """Leading eigenvalues of the two symmetry families at one belt speed."""

    V: float
    out: np.ndarray
    inp: np.ndarray
    steady: object
    out_vectors: list = field(default_factory=list)
    wall_time_s: float = 0.0

    def leading(self, family: str = "out", oscillatory: bool | None = None) -> complex:
        """The eigenvalue of largest real part (optionally only complex or only real ones)."""
        lam = self.out if family == "out" else self.inp
        if oscillatory is True:
            lam = lam[np.abs(lam.imag) > 1e-8 * (1 + np.abs(lam))]
        elif oscillatory is False:
            lam = lam[np.abs(lam.imag) <= 1e-8 * (1 + np.abs(lam))]
        return complex(lam[0]) if lam.size else complex(np.nan, np.nan)


class MeanderStability:
    """The quasi-static linear stability of the steady dragged thread (see module docstring).

    Args:
        thread: the thread (gravity, stretching, bending, twist; surface tension allowed).
        disc: mesh and element.
        petsc_options: PETSc options for the steady Newton solves.
        nev: eigenvalues per family; ``target``: the shift (real).
    """

    def __init__(self, thread: Thread, disc: Discretisation | None = None, petsc_options=None,
                 nev: int = 16, target: float = 0.0):
        import ufl
        from dolfinx import fem

        check_terms(thread.terms, required=("gravity", "stretching", "bending", "twist"),
                    allowed=("gravity", "stretching", "bending", "twist", "surface_tension"))
        self.thread = thread
        self.disc = disc or dragged_disc()
        self.nev, self.target = nev, target
        #: radius of the disc around the target that the out-of-plane solve must fill
        self.min_radius: float | None = None
        self.petsc_options = petsc_options
        d = self.disc
        b = self.bvp = FirstOrderBVP(graded_nodes(d.n_cells, d.beta, d.delta, d.beta0, d.delta0), d.degree, STAB_STATE)
        self.ut = fem.Function(b.V)
        c = self.c = SimpleNamespace(H=b.constant(thread.H), U0=b.constant(thread.U0),
                                     a0=b.constant(thread.a0), gamma=b.constant(thread.gamma),
                                     V=b.constant(1.0))
        sigma = ufl.SpatialCoordinate(b.mesh)[0]
        L = b["L"]
        Lt = self.ut[b.index["L"]]

        def at_fixed_s(nm):
            i = b.index[nm]
            return self.ut[i] - sigma * (Lt / L) * b.u[i].dx(0)

        vec = ufl.as_vector
        rates = {"x": vec([at_fixed_s(f"x{k}") for k in range(3)]),
                 "d": vec([at_fixed_s(f"d{k}") for k in range(3)])}
        q = b["q"]
        eq = rod_equations(b, c, thread, c.V, rates=rates, flux=q)
        Q = eq.Q
        U = c.U0 * b["U"]
        U_t = c.U0 * at_fixed_s("U")
        A_t = Q * at_fixed_s("q") / U - Q * (1.0 + q) * U_t / U**2
        rhs = dict(eq.rhs)
        rhs["q"] = -L * A_t / Q
        dirichlet = dict(eq.dirichlet)
        dirichlet["q"] = 0.0
        self.F = b.residual(rhs, dirichlet, eq.contact)
        self.solver = b.compile(options=None, global_options=petsc_options)
        n = b.n
        idx = np.arange(b.ndofs).reshape(-1, n)
        self.rows = {fam: np.sort(idx[:, [b.index[nm] for nm in comps]].ravel())
                     for fam, comps in FAMILIES.items()}
        self._steady = None
        self.steady: DraggedThread | None = None
        self._fresh = False

    # -- the steady state -------------------------------------------------------------------------
    def set_steady(self, prob: DraggedThread) -> None:
        """Take the steady state from a converged :class:`DraggedThread` (q = 0) and polish it."""
        vals = prob.bvp.values()
        tab = np.column_stack([vals[:, :len(STATE)], np.zeros(len(vals))])
        self.bvp.set_values(prob.bvp.sigma, tab)
        self.c.V.value = prob.V
        self.ut.x.array[:] = 0.0
        self.solver.solve()
        self._steady = prob

    def steady_solve(self, V: float):
        """Solve the steady dragged thread at V and load it.

        One :class:`DraggedThread` (same mesh) is kept and continued in V from one call to
        the next (from scratch on the first call or after :meth:`set_thread`).
        """
        if self.steady is None or self._fresh:
            if self.steady is None:
                self.steady = DraggedThread(self.thread, V, self.disc, self.petsc_options)
            res = self.steady.solve_from_scratch(V)
            self._fresh = False
        else:
            res = self.steady.continue_to(V)
        self.set_steady(self.steady)
        return self.steady, res

    def set_thread(self, thread: Thread) -> None:
        """New H, a0, U0, gamma (no recompilation); the next steady solve starts from scratch."""
        if thread.terms != self.thread.terms:
            raise ValueError("the terms are compiled in; build a new MeanderStability")
        self.thread = thread
        for k in ("H", "U0", "a0", "gamma"):
            getattr(self.c, k).value = getattr(thread, k)
        if self.steady is not None:
            self.steady.set_thread(thread)
            self._fresh = True
        self._steady = None

    # -- the spectrum -----------------------------------------------------------------------------
    def pencil(self):
        """(A, B) on all 18 fields at the loaded steady state."""
        self.ut.x.array[:] = 0.0
        return assemble_pencil(self.F, self.bvp.u, self.ut, self.bvp.bcs)

    def spectrum(self, nev: int | None = None, vectors: bool = False) -> SpectrumResult:
        """Leading eigenvalues of each symmetry family at the loaded steady state.

        Shift-and-invert returns the ``nev`` eigenvalues nearest the target; when
        :attr:`min_radius` is set, ``nev`` is doubled (up to 480) until the computed
        eigenvalues of the out-of-plane family fill a disc of at least that radius, so that a
        pair of frequency up to ``min_radius`` cannot be missed.
        """
        t0 = time.perf_counter()
        A, B = self.pencil()
        out = {}
        vecs = []
        for fam in ("out", "in"):
            As, Bs = sub_pencil(A, B, self.rows[fam])
            k = nev or self.nev
            while True:
                ep = solve_pencil(As, Bs, k, self.target, vectors=(vectors and fam == "out"))
                radius = np.max(np.abs(ep.values - self.target)) if ep.values.size else 0.0
                if fam == "in" or self.min_radius is None or radius >= self.min_radius or k >= 480:
                    break
                k *= 2
            out[fam] = ep.values
            if fam == "out":
                vecs = ep.vectors
            As.destroy()
            Bs.destroy()
        A.destroy()
        B.destroy()
        return SpectrumResult(self.V, out["out"], out["in"], self._steady, vecs, time.perf_counter() - t0)

    def full_spectrum(self, nev: int = 40) -> Eigenpairs:
        """Leading eigenpairs of the whole pencil (both families), for the symmetry check."""
        A, B = self.pencil()
        ep = solve_pencil(A, B, nev, self.target)
        A.destroy()
        B.destroy()
        return ep

    def family_weight(self, vec: np.ndarray) -> float:
        """Fraction of the squared norm of a full-pencil eigenvector in the out-of-plane fields.

        The pencil is block diagonal, so an eigenvector of one family has exactly zero
        components in the other: the fraction is 1 (out-of-plane) or 0 (in-plane) up to
        round-off, whatever the scaling of the fields.
        """
        w = np.abs(np.asarray(vec)) ** 2
        return float(np.sum(w[self.rows["out"]]) / np.sum(w))

    def coupling(self) -> float:
        """Largest entry of A and B between the two families, relative to the largest entry."""
        A, B = self.pencil()
        worst = 0.0
        for M in (A, B):
            Md = M.convert("dense").getDenseArray()
            o, i = self.rows["out"], self.rows["in"]
            scale = np.max(np.abs(Md)) + 1e-300
            worst = max(worst, np.max(np.abs(Md[np.ix_(o, i)])) / scale, np.max(np.abs(Md[np.ix_(i, o)])) / scale)
        A.destroy()
        B.destroy()
        return float(worst)

    def split_check(self, nev: int | None = None) -> tuple[float, int]:
        """Whether the full pencil's spectrum is the union of the two families' spectra.

        Returns:
            (largest relative distance from a full-pencil eigenvalue to the union, number
            of full-pencil eigenvalues compared): only those inside the disc around the
            target that both family solves cover are compared.
        """
        nev = nev or self.nev
        sp = self.spectrum(nev)
        full = self.full_spectrum(2 * nev)
        def covered(lam, k):
            # SLEPc may return more than the requested pairs, not all of them the nearest:
            # only the k-th smallest distance to the target bounds a disc known to be complete
            d = np.sort(np.abs(lam - self.target))
            return d[min(k, d.size) - 1] if d.size else 0.0

        radius = min(covered(sp.out, nev), covered(sp.inp, nev), covered(full.values, 2 * nev))
        union = np.concatenate([sp.out, sp.inp])
        # stay clear of the disc's rim, where two solves may pick different near neighbours
        inside = full.values[np.abs(full.values - self.target) < 0.95 * radius]
        if inside.size == 0:
            return float("nan"), 0
        err = max(float(np.min(np.abs(union - lam)) / (1 + abs(lam))) for lam in inside)
        return err, int(inside.size)

    @property
    def V(self) -> float:
        """Belt speed of the loaded steady state."""
        return float(self.c.V.value)

    def mode_shape(self, vec: np.ndarray) -> dict:
        """An out-of-plane eigenvector as nodal profiles along the thread (complex arrays).

        Normalised so that the lateral displacement ``y`` has its largest modulus 1 and is
        real there. Keys: ``sigma`` and the out-of-plane field names.
        """
        full = np.zeros((self.bvp.ndofs,), dtype=complex)
        full[self.rows["out"]] = vec
        arr = full.reshape(-1, self.bvp.n)[self.bvp._order]
        y = arr[:, self.bvp.index["x1"]]
        k = int(np.argmax(np.abs(y)))
        arr = arr / y[k]
        out = {nm: arr[:, self.bvp.index[nm]] for nm in OUT_OF_PLANE}
        out["sigma"] = self.bvp.sigma.copy()
        return out


# -- scanning V and locating the onset -----------------------------------------------------------------

@dataclass
class Onset:
    """The critical belt speed and the onset frequency."""

    V_c: float
    omega_c: float
    lam_c: complex
    bracket: tuple
    scan: list
    evaluations: int
    wall_time_s: float
    found: bool


def onset(stab: MeanderStability, V_hi: float, V_lo: float, points: int = 12, tol: float = 1e-7,
          progress=None) -> Onset:
    r"""Scan V downward from ``V_hi`` (log-spaced), then locate :math:`V_c` by Brent's method.

    The function is :math:`g(V) = \mathrm{Re}\,\lambda` of the leading oscillatory
    out-of-plane eigenvalue. The scan stops at the first sign change (stable above,
    unstable below); :func:`scipy.optimize.brentq` refines it to ``tol`` relative. The
    returned ``scan`` holds every evaluation (Brent's marked ``refine``), by decreasing V.
    """
    from scipy.optimize import brentq

    t0 = time.perf_counter()
    Vs = np.geomspace(V_hi, V_lo, points)
    scan = []
    found = False
    state = {"n": 0}

    def at(V):
        stab.steady_solve(V)
        state["n"] += 1
        sp = stab.spectrum()
        return sp

    prev = None
    bracket = (float("nan"), float("nan"))
    for V in Vs:
        sp = at(V)
        lam = sp.leading("out", oscillatory=True)
        scan.append({"V": V, "lead_out": sp.leading("out"), "lead_out_osc": lam,
                     "lead_in": sp.leading("in"), "out": sp.out[:6], "in": sp.inp[:6]})
        if progress is not None:
            progress(V, lam)
        if prev is not None and prev[1].real < 0 <= lam.real:
            bracket = (V, prev[0])
            found = True
            break
        prev = (V, lam)
    if not found:
        return Onset(float("nan"), float("nan"), complex(np.nan), bracket, scan, state["n"],
                     time.perf_counter() - t0, False)
    last = {}

    def g(V):
        sp = at(V)
        lam = sp.leading("out", oscillatory=True)
        last[V] = lam
        scan.append({"V": V, "lead_out": sp.leading("out"), "lead_out_osc": lam,
                     "lead_in": sp.leading("in"), "out": sp.out[:6], "in": sp.inp[:6], "refine": True})
        return lam.real

    V_c = brentq(g, bracket[0], bracket[1], xtol=tol * bracket[0], rtol=1e-12, maxiter=60)
    lam_c = last.get(V_c)
    if lam_c is None:
        g(V_c)
        lam_c = last[V_c]
    uniq = {}
    for e in scan:                     # Brent re-evaluates the bracket's ends
        uniq.setdefault(e["V"], e)
    scan = sorted(uniq.values(), key=lambda e: -e["V"])
    return Onset(float(V_c), abs(lam_c.imag), lam_c, bracket, scan, state["n"],
                 time.perf_counter() - t0, True)


# -- time-dependent check: implicit Euler on the same quasi-static residual -------------------------------

class QuasiStaticStepper:
    r"""Backward-Euler time stepping of the quasi-static dynamics, :math:`F(y, (y - y^n)/\Delta t) = 0`.

    The residual is the one of :class:`MeanderStability` with the time derivative replaced by
    a backward difference, so each step is a Newton solve of the full nonlinear problem (the
    contact moves, L(t) is an unknown). Small out-of-plane perturbations of the steady state
    then grow or decay at the rate whose backward-Euler image is
    :math:`\lambda_{\Delta t} = -\ln(1 - \lambda\Delta t)/\Delta t`: an independent check of
    the eigen-solve, and the issue's fallback for V_c.

    Args:
        stab: the stability problem, with its steady state loaded (:meth:`~MeanderStability.steady_solve`).
        dt: time step.
    """

    def __init__(self, stab: MeanderStability, dt: float, petsc_options=None):
        import ufl
        from dolfinx import fem

        from solver.snes import SNESSolver

        self.stab = stab
        b = stab.bvp
        self.u_old = fem.Function(b.V)
        self.dt = b.constant(dt)
        F = ufl.replace(stab.F, {stab.ut: (b.u - self.u_old) / self.dt})
        J = ufl.derivative(F, b.u, ufl.TrialFunction(b.V))
        self.solver = SNESSolver(fem.form(F), fem.form(J), b.u, b.bcs, None, petsc_options)
        self.steady = b.u.x.array.copy()

    def perturb(self, amplitude: float, vector: np.ndarray | None = None) -> None:
        r"""Add an out-of-plane perturbation to the steady state.

        Without ``vector``: a smooth generic one, a lateral tilt of the tangent
        :math:`\delta d_y = \sigma^2` with :math:`\delta y = L\sigma^3/3` (zero at the nozzle), scaled
        to ``amplitude`` in y at the contact. With ``vector`` (dofs of the out-of-plane family):
        its real part, scaled so that its largest entry is ``amplitude``.
        """
        b = self.stab.bvp
        arr = self.steady.copy()
        if vector is None:
            sig = b.V.tabulate_dof_coordinates()[:, 0]
            L = arr.reshape(-1, b.n)[0, b.index["L"]]
            blk = arr.reshape(-1, b.n)
            blk[:, b.index["d1"]] += amplitude * 3.0 / L * sig**2
            blk[:, b.index["x1"]] += amplitude * sig**3
            arr = blk.ravel()
        else:
            v = np.real(vector)
            arr[self.stab.rows["out"]] += amplitude * v / np.max(np.abs(v))
        b.u.x.array[:] = arr

    def observe(self) -> float:
        """Lateral position y of the contact point."""
        return float(self.stab.bvp.values()[-1, self.stab.bvp.index["x1"]])

    def run(self, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """``steps`` backward-Euler steps; returns (t, y_contact)."""
        b = self.stab.bvp
        dt = float(self.dt.value)
        t, y = [0.0], [self.observe()]
        for k in range(steps):
            self.u_old.x.array[:] = b.u.x.array
            self.solver.solve()
            t.append((k + 1) * dt)
            y.append(self.observe())
        return np.array(t), np.array(y)


def fit_rate(t: np.ndarray, y: np.ndarray) -> complex:
    r"""The rate :math:`\lambda` of a series dominated by one real mode or one complex pair.

    Linear prediction :math:`y_{n+1} = a y_n + b y_{n-1}` by least squares; the roots
    :math:`z` of :math:`z^2 - az - b` give :math:`\lambda = \ln z/\Delta t` (the root of
    larger modulus; positive imaginary part for a pair).
    """
    dt = float(t[1] - t[0])
    Y = np.column_stack([y[1:-1], y[:-2]])
    a, b = np.linalg.lstsq(Y, y[2:], rcond=None)[0]
    z = np.roots([1.0, -a, -b]).astype(complex)
    z = z[np.argmax(np.abs(z))]
    lam = np.log(z) / dt
    return complex(lam.real, abs(lam.imag))


def backward_euler_image(lam: complex, dt: float) -> complex:
    """The per-step growth of a mode under backward Euler, as a rate."""
    z = 1.0 / (1.0 - lam * dt)
    r = np.log(z) / dt
    return complex(r.real, abs(r.imag))


@dataclass
class MeanderRun:
    """A nonlinear quasi-static run from the perturbed steady state (see :func:`simulate`)."""

    V: float
    t: np.ndarray
    x_contact: np.ndarray
    y_contact: np.ndarray
    U_contact: np.ndarray
    z: np.ndarray
    a_mean: np.ndarray
    U_contact_mean: float
    y_amplitude: float
    frequency: float
    steps: int
    rejected: int
    wall_time_s: float
    min_z: float = 0.0


def simulate(stab: MeanderStability, V: float, t_end: float, dt: float, amplitude: float = 1e-3,
             average_from: float = 0.5, nz: int = 60, penetration: float = 1e-3) -> MeanderRun:
    r"""Backward-Euler run of the nonlinear quasi-static dynamics at belt speed V.

    Starts from the steady dragged thread plus the generic out-of-plane tilt of
    :meth:`QuasiStaticStepper.perturb`; below V_c it grows into a finite-amplitude pattern.
    Newton starts each step from the secant extrapolation of the last two states; a failed
    step is retried with half the step (the previous state is kept); the step grows back
    after five good steps. Over the last ``1 - average_from`` of the run it
    time-averages the radius :math:`a(z) = \sqrt{A/\pi}`, :math:`A = Q(1+q)/W`, at fixed
    heights, and the arrival speed W(L) (the seed's Fig. 2: is a(z) that of steady
    coiling?). ``frequency`` is from the zero crossings of the contact's lateral position.
    ``min_z`` is the lowest point of the hanging thread over the run: the model has one
    contact point and does not keep the rest of the thread above the belt, so the run stops
    with an error once the thread dips below ``-penetration * H`` (a second touchdown).

    Raises:
        SolveError: the step had to be cut below dt/64, or the thread touched the belt a
            second time.
    """
    t_start = time.perf_counter()
    stab.steady_solve(V)
    ts = QuasiStaticStepper(stab, dt)
    ts.perturb(amplitude)
    b = stab.bvp
    i = b.index
    th = stab.thread
    t_end = float(t_end)
    zg = np.linspace(0.05 * th.H, 0.95 * th.H, nz)
    acc = np.zeros(nz)
    wsum, usum = 0.0, 0.0
    t, h, good, rejected = 0.0, dt, 0, 0
    T, X, Y, UL = [0.0], [], [], []
    zlow = [0.0]

    def record():
        v = b.values()
        zlow[0] = min(zlow[0], float(v[:-1, i["x2"]].min()))
        X.append(v[-1, i["x0"]])
        Y.append(v[-1, i["x1"]])
        UL.append(v[-1, i["U"]] * th.U0)
        return v

    record()
    prev, h_prev = None, None
    while t < t_end - 1e-12:
        h = min(h, t_end - t)
        ts.dt.value = h
        now = b.u.x.array.copy()
        ts.u_old.x.array[:] = now
        if prev is not None:
            # secant predictor: Newton starts from the extrapolated state
            b.u.x.array[:] = now + (h / h_prev) * (now - prev)
        info = ts.solver.solve(raise_on_failure=False)
        if not info.converged:
            b.u.x.array[:] = now
            rejected += 1
            h *= 0.5
            good = 0
            if h < dt / 64:
                b.u.x.array[:] = ts.steady
                raise SolveError(f"meander run at V={V:.5g}: Newton failed even with dt={h:.3g} at t={t:.4g} "
                                 f"(lowest point of the hanging thread so far z={zlow[0]:.3g}, lateral contact "
                                 f"position {Y[-1]:.3g})", info.reason, info.residual, info.iterations)
            continue
        t += h
        prev, h_prev = now, h
        T.append(t)
        v = record()
        if zlow[0] < -penetration * th.H:
            b.u.x.array[:] = ts.steady
            raise SolveError(f"meander run at V={V:.5g}: at t={t:.4g} the hanging thread dips through the belt "
                             f"(z={zlow[0]:.3g}): a second touchdown, outside the one-contact model",
                             "PENETRATION", float("nan"), 0)
        if t >= average_from * t_end:
            W = v[:, i["U"]] * th.U0
            A = th.Q * (1.0 + v[:, i["q"]]) / W
            z = v[:, i["x2"]]
            o = np.argsort(z)
            acc += h * np.interp(zg, z[o], np.sqrt(A[o] / np.pi))
            usum += h * UL[-1]
            wsum += h
        good += 1
        if good >= 5 and h < dt:
            h, good = min(2 * h, dt), 0
    b.u.x.array[:] = ts.steady
    T, Y = np.array(T), np.array(Y)
    late = T >= average_from * t_end
    yl = Y[late] - Y[late].mean()
    cross = np.nonzero(np.sign(yl[:-1]) * np.sign(yl[1:]) < 0)[0]
    Tl = T[late]
    freq = float(np.pi * (len(cross) - 1) / (Tl[cross[-1]] - Tl[cross[0]])) if len(cross) > 2 else float("nan")
    return MeanderRun(V, T, np.array(X), Y, np.array(UL), zg, acc / max(wsum, 1e-300), usum / max(wsum, 1e-300),
                      float(0.5 * np.ptp(Y[late])), freq, len(T) - 1, rejected, time.perf_counter() - t_start,
                      zlow[0])
