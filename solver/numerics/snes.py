"""PETSc SNES driver for dolfinx forms (residual, Jacobian, Dirichlet conditions).

dolfinx 0.5.2 has its own Newton solver; we drive PETSc's SNES directly so that every PETSc
option (``-snes_monitor``, ``-snes_linesearch_type bt``, ``-ksp_type``...) works from the
command line. Linear solves are direct: PETSc's own LU with nested-dissection ordering by
default (about twice as fast as MUMPS on these small banded systems, measured in
``bench/bench_steady.py``), but it does not pivot; so a failed solve is retried once, from
the same start, with MUMPS (which pivots), and the solver keeps MUMPS from then on.

A failed solve raises :class:`solver.errors.SolveError` with SNES's converged reason and the
last residual norm, after restoring the last converged state into the solution function:
the caller never sees a half-updated state.

**What counts as converged.** SNES may stop on a small Newton step (``stol``) while the
residual is still large (a stalled, not a converged, iteration: seen with a tiny exit speed,
residual 7e-2 after a 1e-11 relative step). Every solve that SNES reports as converged is
therefore checked: the final residual norm must be below ``accept_atol`` (default
:data:`ACCEPT_ATOL` times the square root of the number of unknowns, the unknowns being
O(1)-scaled). Otherwise the solve fails with reason ``DIVERGED_RESIDUAL_NOT_SMALL``.
"""
from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field

import numpy as np
from petsc4py import PETSc

from solver.errors import SolveError
from solver.numerics.fem_compat import petsc_callbacks, petsc_vec

_REASONS = {v: k for k, v in vars(PETSc.SNES.ConvergedReason).items() if isinstance(v, int)}
_count = itertools.count()

#: Residual norm (per square root of the number of unknowns) below which a solve SNES
#: reports as converged is accepted. The round-off floor of these O(1)-scaled residuals is
#: about 1e-14 per unknown (measured 5e-11 for 4,338 unknowns), so 1e-9 leaves four decades.
ACCEPT_ATOL = 1e-9


@dataclass
class SolveInfo:
    """Outcome of one SNES solve."""

    converged: bool
    reason: str
    iterations: int
    residual: float
    wall_time_s: float
    residual_history: list = field(default_factory=list)


DEFAULT_OPTIONS = {
    "snes_type": "newtonls",
    "snes_linesearch_type": "basic",
    "snes_max_it": 50,
    "snes_rtol": 1e-12,
    "snes_stol": 1e-11,
    "ksp_type": "preonly",
    "pc_type": "lu",
    "pc_factor_mat_solver_type": "petsc",
    "pc_factor_mat_ordering_type": "nd",
}

#: The fallback linear solver. Extra MUMPS workspace (percent): pivoting on these
#: saddle-like Jacobians can exceed the default estimate near folds, which otherwise fails
#: the factorisation (PC failed).
FALLBACK_OPTIONS = {"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "mumps",
                    "mat_mumps_icntl_14": 200}


class SNESSolver:
    """Newton's method (PETSc SNES) for ``F(u) = 0`` given dolfinx forms.

    Args:
        F: compiled residual form (``dolfinx.fem.form``).
        J: compiled Jacobian form.
        u: the solution Function (initial guess on entry).
        bcs: Dirichlet conditions.
        options: PETSc options for this solver (merged over :data:`DEFAULT_OPTIONS`;
            the command line's global options are applied last and win).
    """

    def __init__(self, F, J, u, bcs, options=None, global_options=None, accept_atol: float | None = None):
        from solver.errors import ParameterError
        from solver.numerics.fem_compat import petsc as fpetsc

        self._fp = fpetsc
        self.F, self.J, self.u, self.bcs = F, J, u, bcs
        try:
            self.b = fpetsc.create_vector(F)
            self.A = fpetsc.create_matrix(J)
        except (PETSc.Error, MemoryError, RuntimeError) as e:
            # dolfinx's C++ layer raises RuntimeError ("... PETSc error code is: 55, Out of memory"),
            # petsc4py PETSc.Error with a multi-line traceback: one line of it
            why = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise SolveError(f"could not allocate the Newton system ({why}); reduce --cells or --degree",
                             "ALLOCATION_FAILED") from None
        self.x = petsc_vec(self.u).copy()
        n = max(self.b.getSize(), 1)
        self.accept_atol = ACCEPT_ATOL * n**0.5 if accept_atol is None else accept_atol
        self._ParameterError = ParameterError
        merged = dict(DEFAULT_OPTIONS)
        # Termination: a relative Newton step below 1e-11 (stol; with quadratic convergence
        # the next error is far below any discretisation error), or a residual at the
        # round-off floor, which grows with the number of unknowns (measured 5e-11 for
        # 4,338 O(1)-scaled unknowns): atol = 1e-14 per dof.
        merged["snes_atol"] = 1e-14 * max(self.b.getSize(), 1)
        merged.update(options or {})
        merged.update(global_options or {})
        user = {**(options or {}), **(global_options or {})}
        if merged["pc_factor_mat_solver_type"] != "petsc" and "pc_factor_mat_ordering_type" not in user:
            # PETSc's ordering is for its own LU; handed to MUMPS it fails the factorisation
            merged.pop("pc_factor_mat_ordering_type", None)
            merged.setdefault("mat_mumps_icntl_14", FALLBACK_OPTIONS["mat_mumps_icntl_14"])
        self.fallback = merged["pc_factor_mat_solver_type"] == "petsc" and "pc_factor_mat_solver_type" not in user
        self._history: list = []
        self._make_snes(merged)

    def _make_snes(self, merged: dict) -> None:
        """A fresh SNES configured from ``merged`` options under a unique prefix."""
        self.merged = merged
        self.linear_solver = merged["pc_factor_mat_solver_type"]
        self.prefix = f"rod{next(_count)}_"
        opts = PETSc.Options()
        for k, v in merged.items():
            opts[self.prefix + k] = v
        self.snes = PETSc.SNES().create(self.u.function_space.mesh.comm)
        self.snes.setOptionsPrefix(self.prefix)
        self.snes.setFunction(self._residual, self.b)
        self.snes.setJacobian(self._jacobian, self.A)
        try:
            self.snes.setFromOptions()
            self.snes.getKSP().setFromOptions()
        except PETSc.Error as e:
            bad = {k: v for k, v in merged.items() if k not in DEFAULT_OPTIONS or DEFAULT_OPTIONS[k] != v}
            given = " ".join(f"-{k} {v}".strip() for k, v in bad.items() if k != "snes_atol")
            raise self._ParameterError(f"PETSc rejected the options ({given or 'defaults'}): error code "
                                       f"{e.ierr}; PETSc's own list of options: its manual pages "
                                       "(https://petsc.org/release/manualpages/)") from None
        finally:
            # PETSc's options database holds at most 512 entries per process: once SNES has
            # read its options, remove them, or a long sweep or test session of many solvers
            # overflows it ("Number of options 512 < max number of options 512").
            for k in merged:
                opts.delValue(self.prefix + k)
        self.snes.setMonitor(lambda snes, it, norm: self._history.append(float(norm)))

    def _residual(self, snes, x, b):
        from solver.numerics.fem_compat import assemble_residual
        x.copy(petsc_vec(self.u))
        petsc_vec(self.u).ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        assemble_residual(b, self.F, self.J, self.bcs, x)

    def _jacobian(self, snes, x, A, P):
        self.A.zeroEntries()
        self._fp.assemble_matrix(self.A, self.J, bcs=self.bcs)
        self.A.assemble()

    # -- the public interface of the residual and Jacobian (continuation, eigen-solves) -------
    def residual(self, x, out) -> None:
        """Assemble the residual at ``x`` into ``out`` (Dirichlet rows: ``x - value``)."""
        self._residual(None, x, out)

    def jacobian(self, x) -> PETSc.Mat:
        """Assemble the Jacobian at ``x`` into :attr:`A` and return it."""
        self._jacobian(None, x, self.A, self.A)
        return self.A

    def residual_norm(self) -> float:
        """The residual norm at the current state of ``u``."""
        petsc_vec(self.u).copy(self.x)
        self._residual(self.snes, self.x, self.b)
        return float(self.b.norm())

    def _switch_to_fallback(self) -> None:
        """Replace the non-pivoting LU by MUMPS for this solver from now on (a new SNES)."""
        merged = {k: v for k, v in self.merged.items() if k != "pc_factor_mat_ordering_type"}
        merged.update(FALLBACK_OPTIONS)
        self.snes.destroy()
        self._make_snes(merged)
        self.fallback = False

    def solve(self, raise_on_failure: bool = True) -> SolveInfo:
        """Run SNES from the current state of ``u``.

        If it fails with the default non-pivoting LU, it is retried once with MUMPS. On
        failure ``u`` is reset to its state on entry (the last converged one) and a
        :class:`SolveError` is raised (or the info returned when ``raise_on_failure`` is
        False).
        """
        info = self._solve_once()
        if not info.converged and self.fallback:
            self._switch_to_fallback()
            info = self._solve_once()
        if not info.converged and raise_on_failure:
            raise SolveError("Newton (SNES) did not converge", info.reason, info.residual, info.iterations)
        return info

    def _solve_once(self) -> SolveInfo:
        start = petsc_vec(self.u).copy()
        petsc_vec(self.u).copy(self.x)
        self._history = []
        t0 = time.perf_counter()
        with np.errstate(all="ignore"), petsc_callbacks():
            self.snes.solve(None, self.x)
        dt = time.perf_counter() - t0
        reason = self.snes.getConvergedReason()
        its = self.snes.getIterationNumber()
        name = _REASONS.get(reason, str(reason))
        ok = reason > 0 and bool(np.all(np.isfinite(self.x.array)))
        if ok:
            # the residual at the returned state, not SNES's last monitored norm (a step
            # test can stop before the residual is evaluated at the new iterate)
            with np.errstate(all="ignore"):
                self._residual(self.snes, self.x, self.b)
            norm = float(self.b.norm())
            if not norm <= self.accept_atol:
                ok = False
                name = f"DIVERGED_RESIDUAL_NOT_SMALL (SNES stopped on {name})"
        else:
            norm = self._history[-1] if self._history else float("nan")
        info = SolveInfo(bool(ok), name, its, norm, dt, list(self._history))
        if ok:
            self.x.copy(petsc_vec(self.u))
        else:
            start.copy(petsc_vec(self.u))
        petsc_vec(self.u).ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        start.destroy()
        return info

    def destroy(self):
        """Free the PETSc objects."""
        self.snes.destroy()
        self.A.destroy()
        self.b.destroy()
        self.x.destroy()
