r"""Linear stability of the steady dragged thread: the meander stability model (SLEPc).

The dynamics, its unknowns and conditions are those of :mod:`solver.rod.quasistatic`
(the residual :math:`F(y, \dot y)` on the moving domain :math:`\sigma = s/L(t)`, linear in
:math:`\dot y`).

**Pencil.** Linearising the residual about the steady state :math:`\bar y`
(:math:`\dot{\bar y} = 0`), a perturbation :math:`y = \bar y + \epsilon\phi e^{\lambda t}`
gives the generalised eigenproblem :math:`A\phi = \lambda B\phi` with
:math:`A = \partial_y F(\bar y, 0)` and :math:`B = -\partial_{\dot y}F(\bar y, 0)`
(:func:`solver.numerics.eigen.assemble_pencil`). Dirichlet rows are identity rows in :math:`A` and
zero rows in :math:`B`; the algebraic rows (e.g. :math:`x' = Ld`, the force balance) have no
:math:`B` part, so the pencil has many infinite eigenvalues; shift-and-invert (SLEPc,
MUMPS) maps them to zero.

**Symmetry.** The steady solution lies in the plane y = 0. Under the reflection
:math:`y\to -y`, polar vectors (x, d, N) change the sign of their y component and axial
vectors (M, :math:`\omega`) that of their x and z components, so the pencil is block
diagonal: out-of-plane fields (y, d_y, N_y, M_x, M_z, :math:`\omega_x`, :math:`\omega_z`;
the meanders) and in-plane fields (the other 11). Each family is solved on its own.

**Onset** (:mod:`solver.rod.scenes.onset`). :math:`V_c` is where the leading out-of-plane pair crosses
:math:`\mathrm{Re}\,\lambda = 0` on decreasing V; :math:`\omega_c = |\mathrm{Im}\,\lambda|`
there, compared with the coiling frequency :math:`\Omega_c` (seed; physics notes s.5).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from solver.numerics.eigen import Eigenpairs, assemble_pencil, solve_pencil, sub_pencil
from solver.rod.model import Thread
from solver.rod.problem import Discretisation
from solver.rod.quasistatic import STATE as STAB_STATE
from solver.rod.quasistatic import QuasiStaticRod
from solver.rod.scenes.dragged import DraggedThread, dragged_disc

OUT_OF_PLANE = ("x1", "d1", "N1", "M0", "M2", "w0", "w2")
IN_PLANE = tuple(nm for nm in STAB_STATE if nm not in OUT_OF_PLANE)
FAMILIES = {"out": OUT_OF_PLANE, "in": IN_PLANE}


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
        self.disc = disc or dragged_disc()
        self.nev, self.target = nev, target
        #: radius of the disc around the target that the out-of-plane solve must fill
        self.min_radius: float | None = None
        self.petsc_options = petsc_options
        self.dynamics = QuasiStaticRod(thread, self.disc, petsc_options=petsc_options)
        self.rod = self.dynamics.rod
        b = self.bvp = self.dynamics.bvp
        self.c, self.ut, self.solver, self.F = self.dynamics.c, self.dynamics.ut, self.dynamics.solver, self.dynamics.F
        idx = np.arange(b.ndofs).reshape(-1, b.n)
        self.rows = {fam: np.sort(idx[:, [b.index[nm] for nm in comps]].ravel())
                     for fam, comps in FAMILIES.items()}
        self._steady = None
        self.steady: DraggedThread | None = None
        self._fresh = False

    @property
    def thread(self) -> Thread:
        """The thread."""
        return self.dynamics.rod.thread

    # -- the steady state -------------------------------------------------------------------------
    def set_steady(self, prob: DraggedThread) -> None:
        """Take the steady state from a converged :class:`DraggedThread` (q = 0) and polish it."""
        vals = prob.bvp.values()
        tab = np.column_stack([vals[:, :len(STAB_STATE) - 1], np.zeros(len(vals))])
        self.bvp.set_values(prob.bvp.sigma, tab)
        self.dynamics.set_V(prob.V)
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
        self.dynamics.set_thread(thread)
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
        arr = self.bvp.to_nodal(full)
        y = arr[:, self.bvp.index["x1"]]
        k = int(np.argmax(np.abs(y)))
        arr = arr / y[k]
        out = {nm: arr[:, self.bvp.index[nm]] for nm in OUT_OF_PLANE}
        out["sigma"] = self.bvp.sigma.copy()
        return out
