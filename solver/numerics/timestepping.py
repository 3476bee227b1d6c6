r"""Time integration of implicit DAEs :math:`F(t, y, \dot y) = 0` from dolfinx forms with PETSc TS.

The residual is one compiled form in which a Function ``ut`` stands for :math:`\dot y`
(linear in it), with Dirichlet rows; the Jacobian that TS asks for is the single form

.. math:: J = \partial F/\partial y + a\,\partial F/\partial\dot y ,

with the shift :math:`a` a Constant, compiled once. The integrator is PETSc's variable-step
BDF (``TSBDF``, order 2 by default: A-stable, stiffly accurate for the algebraic rows) with
its local error estimate and the basic step adaptor; steps are taken one at a time
(:meth:`TSIntegrator.step`), so the scene between the steps can observe the state, locate
events on TS's own dense output (:meth:`TSIntegrator.interpolate`) and restart from a
changed state (:meth:`TSIntegrator.restart`). The scene's events and outputs stay out of
this module (it is generic).

**Jacobian reuse.** Assembling and factorising the Jacobian costs far more than a residual
(measured on the 18-field rod, P3, 40 cells: residual 0.05 ms, Jacobian 3.3 ms, LU 1.9 ms,
triangular solves 0.1 ms). The IJacobian callback therefore decides when to refresh: at the
first call, after a restart or a rejected step, when the shift has changed by more than
``shift_tol`` relative to the one the matrix was assembled with, or when the current Newton
solve has already taken ``refresh_after`` iterations (the stale matrix is not good enough
any more). Otherwise it leaves the matrix untouched, and PETSc keeps its factorisation (the
operator's state is unchanged).

**Newton's convergence test** is the one of the BDF codes (Hairer & Wanner, *Solving ODEs
II*, IV.8; CVODE): Newton on a stale Jacobian converges linearly at a rate :math:`\rho`,
estimated from successive updates, and the error left after update :math:`\delta_k` is
about :math:`\rho/(1-\rho)\,\|\delta_k\|`, measured in the error-control norm
:math:`\|\cdot\|_w` (RMS of :math:`\delta_i/(a_i + r|y_i|)`). The iterate is accepted when
that estimate is below ``newton_kappa`` (a fraction of the local error allowed) **and** the
residual has fallen since the predictor, so a stalled iteration (rate near 1, or a residual
that does not decrease) is never accepted: it is a failure, and TS retries with a smaller
step after the Jacobian is refreshed. A residual below ``newton_atol`` (times the square
root of the number of unknowns) is accepted as such.

Error control weighs each unknown with ``atol + rtol |y|``; the algebraic unknowns of a DAE
(forces, moments, rates) can be left out of it by a huge ``atol`` (see ``atol`` below), as
DASSL recommends for the higher-index parts.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from petsc4py import PETSc

from solver.errors import SolveError
from solver.numerics.fem_compat import petsc_callbacks, petsc_vec


@dataclass
class StepStats:
    """Counters and the split of the wall time (seconds) of an integration."""

    steps: int = 0
    rejected: int = 0
    newton_iterations: int = 0
    newton_failures: int = 0
    residuals: int = 0
    jacobians: int = 0
    restarts: int = 0
    t_residual: float = 0.0
    t_jacobian: float = 0.0
    t_total: float = 0.0
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        """JSON-ready."""
        d = dict(self.__dict__)
        d.update(d.pop("extra"))
        return d


class TSIntegrator:
    """PETSc TS (BDF) on a dolfinx residual ``F(u, ut)`` (see the module docstring).

    Args:
        F: the residual (UFL), linear in ``ut``.
        u: the unknown Function (its vector is the TS solution).
        ut: the Function standing for the time derivative.
        bcs: Dirichlet conditions (time independent).
        rtol: relative tolerance of the local error estimate.
        atol: absolute tolerance: a number, or an array over the dofs (use a huge value to
            leave an unknown out of the error control).
        order: BDF order (1..6; 2 by default).
        dt0: first step.
        dt_min, dt_max: step limits.
        newton_atol: absolute residual tolerance of Newton per square root of the number of
            unknowns.
        newton_kappa: Newton's error estimate (in the error-control norm, where the local
            error allowed is 1) accepted.
        max_newton: Newton iterations per step before the attempt is rejected.
        refresh_after: refresh the Jacobian once Newton has taken this many iterations.
        shift_tol: refresh when the shift changed by more than this fraction.
        petsc_options: extra options (e.g. ``{"ts_bdf_order": 3}``), applied last.
        at_time: called with t before every assembly (time-dependent data: set Constants).
    """

    def __init__(self, F, u, ut, bcs, *, rtol: float = 1e-6, atol=1e-6, order: int = 2, dt0: float = 1e-3,
                 dt_min: float = 1e-10, dt_max: float = np.inf, newton_atol: float = 1e-10, max_newton: int = 8,
                 refresh_after: int = 3, shift_tol: float = 0.2, petsc_options=None, at_time=None,
                 newton_kappa: float = 0.1):
        import ufl
        from dolfinx import fem

        from solver.errors import ParameterError
        from solver.numerics.fem_compat import petsc as fpetsc

        self._fp = fpetsc
        self.u, self.ut, self.bcs = u, ut, bcs
        V = u.function_space
        self.shift = fem.Constant(V.mesh, PETSc.ScalarType(1.0))
        du = ufl.TrialFunction(V)
        J = ufl.derivative(F, u, du) + self.shift * ufl.derivative(F, ut, du)
        self.F_form, self.J_form = fem.form(F), fem.form(J)
        self.b = fpetsc.create_vector(self.F_form)
        self.A = fpetsc.create_matrix(self.J_form)
        self.stats = StepStats()
        self._J_shift = None
        self._force_refresh = True
        self.max_newton, self.refresh_after, self.shift_tol = max_newton, refresh_after, shift_tol
        self.at_time = at_time

        comm = V.mesh.comm
        ts = self.ts = PETSc.TS().create(comm)
        ts.setProblemType(PETSc.TS.ProblemType.NONLINEAR)
        ts.setType(PETSc.TS.Type.BDF)
        ts.setEquationType(PETSc.TS.EquationType.DAE_IMPLICIT_INDEX1)
        ts.setIFunction(self._ifunction, self.b)
        ts.setIJacobian(self._ijacobian, self.A)
        ts.setTime(0.0)
        ts.setTimeStep(dt0)
        ts.setMaxSteps(10**9)
        ts.setMaxTime(1e300)                # PETSc 3.22 rejects inf in TSSetFromOptions (error 63)
        ts.setExactFinalTime(PETSc.TS.ExactFinalTime.MATCHSTEP)
        ts.setMaxSNESFailures(-1)           # a failed Newton solve rejects the step, it does not abort
        ts.setMaxStepRejections(40)        # then the step fails with a clear error
        n = self.b.getSize()
        self.n = n
        self._atol_vec = None
        if np.ndim(atol) == 0:
            ts.setTolerances(rtol=rtol, atol=float(atol))
        else:
            self._atol_vec = self.b.duplicate()
            self._atol_vec.getArray()[:] = np.asarray(atol, dtype=float)
            ts.setTolerances(rtol=rtol, atol=self._atol_vec)
        prefix = f"belt{id(self)}_"
        ts.setOptionsPrefix(prefix)
        opts = PETSc.Options()
        # LU with quotient minimum degree: on the rod's block-banded Jacobian (2420 dofs, 100
        # nonzeros a row at 40 P3 cells) its numeric refactorisation measured 11.6 ms
        # against 23.5 ms with nested dissection (fill 240k against 264k), MUMPS 65 ms
        merged = {"ts_bdf_order": order, "ts_adapt_type": "basic", "ts_adapt_dt_min": dt_min,
                  "ts_adapt_dt_max": dt_max if np.isfinite(dt_max) else 1e300,
                  "snes_type": "newtonls", "snes_linesearch_type": "basic", "snes_max_it": max_newton + 4,
                  "snes_atol": newton_atol * n**0.5, "snes_rtol": 1e-300, "snes_stol": 1e-300,
                  "ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "petsc",
                  "pc_factor_mat_ordering_type": "qmd"}
        merged.update(petsc_options or {})
        for k, v in merged.items():
            opts[prefix + k] = v
        try:
            ts.setFromOptions()
            ts.getSNES().setFromOptions()
            ts.getSNES().getKSP().setFromOptions()
        except PETSc.Error as e:
            raise ParameterError(f"PETSc rejected the time-integration options: error code {e.ierr}") from None
        finally:
            for k in merged:
                opts.delValue(prefix + k)
        self.newton_atol = newton_atol * n**0.5
        self.newton_kappa = newton_kappa
        self.rtol = rtol
        self._atol_arr = np.broadcast_to(np.asarray(atol, dtype=float), (n,)).copy()
        #: the weights of Newton's convergence test; unknowns left out of the error control
        #: (huge atol) still count in it, at the tolerance times their size (see newton_scales)
        self._newton_atol_arr = self._atol_arr.copy()
        self._newton = {"dn": None, "f0": None, "rate": 0.5}
        self.ts.getSNES().setConvergenceTest(self._converged)
        # TS owns its solution vector; the Function is loaded from it for each assembly and
        # after each step (the callbacks overwrite the Function with stage values)
        self.y = petsc_vec(self.u).copy()
        self.ts.setSolution(self.y)
        self._last = (None, None)
        #: accepted steps since the last restart (BDF's order builds up over the first ones)
        self.steps_since_restart = 0

    # -- callbacks ---------------------------------------------------------------------------
    def _ifunction(self, ts, t, x, xdot, F):
        from solver.numerics.fem_compat import assemble_residual
        t0 = time.perf_counter()
        if self.at_time is not None:
            self.at_time(t)
        x.copy(petsc_vec(self.u))
        xdot.copy(petsc_vec(self.ut))
        self._last = (x, xdot)
        assemble_residual(F, self.F_form, self.J_form, self.bcs, x)
        self.stats.residuals += 1
        self.stats.t_residual += time.perf_counter() - t0

    def _ijacobian(self, ts, t, x, xdot, a, A, P):
        it = ts.getSNES().getIterationNumber()
        stale = (self._J_shift is None or self._force_refresh or it >= self.refresh_after
                 or abs(a / self._J_shift - 1.0) > self.shift_tol
                 or (it >= 1 and self._newton["rate"] > 0.3))
        if not stale:
            return          # the matrix, and so PETSc's factorisation of it, is kept
        t0 = time.perf_counter()
        if self.at_time is not None:
            self.at_time(t)
        x.copy(petsc_vec(self.u))
        xdot.copy(petsc_vec(self.ut))
        self.shift.value = a
        A.zeroEntries()
        self._fp.assemble_matrix(A, self.J_form, bcs=self.bcs)
        A.assemble()
        self._newton["rate"] = 0.05          # a fresh Jacobian: expect fast convergence
        self._J_shift = a
        self._force_refresh = False
        self.stats.jacobians += 1
        self.stats.t_jacobian += time.perf_counter() - t0

    def _converged(self, snes, it, norms):
        """Newton's convergence test (see the module docstring)."""
        R = PETSc.SNES.ConvergedReason
        xnorm, ynorm, fnorm = norms
        st = self._newton
        if not np.isfinite(fnorm):
            return R.DIVERGED_FNORM_NAN
        if it == 0:
            st["f0"], st["dn"], st["f"] = fnorm, None, [fnorm]
            return R.CONVERGED_FNORM_ABS if fnorm <= self.newton_atol else R.ITERATING
        if fnorm <= self.newton_atol:
            return R.CONVERGED_FNORM_ABS
        x = snes.getSolution().getArray()
        d = snes.getSolutionUpdate().getArray()
        dn = float(np.sqrt(np.mean((d / (self._newton_atol_arr + self.rtol * np.abs(x))) ** 2)))
        if st["dn"] is not None and st["dn"] > 0:
            st["rate"] = max(0.2 * st["rate"], dn / st["dn"])
        st["dn"] = dn
        rate = st["rate"]
        st.setdefault("f", []).append(fnorm)
        if it == 1:
            st["f"] = [st["f0"], fnorm]
        # diverging: the updates do not shrink and the residual has not fallen for three
        # iterations (a first iteration from an inconsistent state may grow before it settles)
        if it >= 4 and rate >= 0.9 and fnorm >= min(st["f"][-4:-1]):
            return R.DIVERGED_DTOL
        if rate < 0.9 and fnorm < st["f0"] and dn * rate / (1.0 - rate) <= self.newton_kappa:
            return R.CONVERGED_SNORM_RELATIVE
        if it >= self.max_newton:
            return R.DIVERGED_MAX_IT
        return R.ITERATING

    # -- stepping ----------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """The time of the current state."""
        return float(self.ts.getTime())

    @property
    def dt(self) -> float:
        """The step TS proposes next."""
        return float(self.ts.getTimeStep())

    def step(self) -> None:
        """One accepted step (TS retries rejected attempts with smaller steps itself).

        Raises:
            SolveError: the step could not be taken (TS diverged, or the step fell below
                its minimum); the state is that of the last accepted step.
        """
        t0 = time.perf_counter()
        rej0 = self.ts.getStepRejections()
        fail0 = self.ts.getSNESFailures()
        its0 = self.ts.getSNESIterations()
        keep = self.y.copy()
        t_keep = self.time
        try:
            with np.errstate(all="ignore"), petsc_callbacks():
                self.ts.step()
        except PETSc.Error as e:
            keep.copy(self.y)
            self.y.copy(petsc_vec(self.u))
            self.ts.setTime(t_keep)
            raise SolveError(f"time step from t={t_keep:.6g} failed in PETSc TS (error code {e.ierr}; "
                             f"last step {self.dt:.3g}, {self.ts.getStepRejections() - rej0} rejected attempts)",
                             str(self.ts.getConvergedReason()), float("nan"), 0) from None
        finally:
            keep.destroy()
        reason = self.ts.getConvergedReason()
        if reason < 0:
            self.y.copy(petsc_vec(self.u))
            raise SolveError(f"time step from t={t_keep:.6g} failed: TS reason {reason}", str(reason))
        self.y.copy(petsc_vec(self.u))
        self._load_rate()
        st = self.stats
        rej = self.ts.getStepRejections() - rej0
        st.steps += 1
        self.steps_since_restart += 1
        st.rejected += rej
        st.newton_failures += self.ts.getSNESFailures() - fail0
        st.newton_iterations += self.ts.getSNESIterations() - its0
        if rej:
            self._force_refresh = True
        st.t_total += time.perf_counter() - t0

    def newton_scales(self, scales: np.ndarray) -> None:
        """Set the sizes (per dof) of the unknowns left out of the error control, for Newton's test.

        An algebraic unknown must still be converged by Newton: its weight is ``rtol``
        times its size (e.g. the largest modulus of its field).
        """
        out = np.where(self._atol_arr > 1e9, self.rtol * np.asarray(scales, dtype=float), self._atol_arr)
        self._newton_atol_arr = np.maximum(out, 1e-300)

    def _load_rate(self) -> None:
        """Put the time derivative of the accepted state into ``ut``.

        The last residual TS evaluated is, when it was at the accepted state, Newton's
        convergence check there, and its ``xdot`` is the BDF derivative of that state;
        otherwise the derivative of TS's interpolation polynomial (:meth:`rate`).
        """
        x, xdot = self._last
        if x is not None and np.array_equal(x.getArray(), self.y.getArray()):
            xdot.copy(petsc_vec(self.ut))
            return
        self.ut.x.array[:] = self.rate(self.time)

    def rate(self, t: float) -> np.ndarray:
        """The time derivative of TS's dense output at ``t`` in the last step (one-sided, 2nd order)."""
        t0, t1 = float(self.ts.getPrevTime()), self.time
        h = 1e-4 * max(t1 - t0, 1e-300)
        if t - 2 * h >= t0:
            return (3.0 * self.interpolate(t) - 4.0 * self.interpolate(t - h) + self.interpolate(t - 2 * h)) / (2 * h)
        return (-3.0 * self.interpolate(t) + 4.0 * self.interpolate(t + h) - self.interpolate(t + 2 * h)) / (2 * h)

    def interpolate(self, t: float) -> np.ndarray:
        """TS's dense output (the BDF interpolation polynomial) at ``t`` within the last step."""
        v = self.y.duplicate()
        t = min(max(t, float(self.ts.getPrevTime())), self.time)
        self.ts.interpolate(t, v)
        out = v.getArray().copy()
        v.destroy()
        return out

    def restart(self, t: float, y: np.ndarray, dt: float) -> None:
        """Continue from the state ``y`` at time ``t`` (the history is dropped: BDF restarts at order 1)."""
        self.u.x.array[:] = y
        self.y.getArray()[:] = y
        self.ts.setTime(t)
        self.ts.setTimeStep(dt)
        self.ts.restartStep()
        self._force_refresh = True
        self.stats.restarts += 1
        self.steps_since_restart = 0

    def residual_norm(self) -> float:
        """The norm of F(y, ydot) at the current state with the time derivative last used."""
        F = self.b.duplicate()
        x, xdot = petsc_vec(self.u).copy(), petsc_vec(self.ut).copy()
        self._ifunction(self.ts, self.time, x, xdot, F)
        x.destroy()
        xdot.destroy()
        nrm = float(F.norm())
        F.destroy()
        return nrm

    def destroy(self) -> None:
        """Free the PETSc objects."""
        self.ts.destroy()
        self.y.destroy()
        self.A.destroy()
        self.b.destroy()
        if self._atol_vec is not None:
            self._atol_vec.destroy()
