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
(measured on the 20-field rod of the belt scene, P3, 40 cells, CPU time on a loaded
machine: residual 0.1 ms, a Newton iteration with its solve and test about 0.3 ms, Jacobian
0.6 ms into BAIJ (4.7 ms into AIJ), LU of the true nonzeros about 3-4 ms (5-6 ms on
dolfinx's pattern); docs/timestepping.md). The IJacobian callback therefore decides when to
refresh: at the first call, after a restart or a rejected step, when the shift has changed
by more than ``shift_tol`` relative to the one the matrix was assembled with (0.3, CVODE's
rule), when the current Newton solve contracts slower than ``refresh_rate`` (0.5) or has
already taken ``refresh_after`` iterations (4), or when the matrix is ``max_age`` steps
old. Otherwise it leaves the matrix untouched, and the factorisation is kept (the
operator's state is unchanged). The thresholds are set by measurement: an iteration costs
a tenth of a refresh, so a few more iterations on a stale matrix are cheaper than a
refresh (at the belt's tolerance 2e-6: 0.10 refreshes and 2.3 iterations a step).

**Newton's convergence test** is the one of the BDF codes (Hairer & Wanner, *Solving ODEs
II*, IV.8; CVODE): Newton on a stale Jacobian converges linearly at a rate :math:`\rho`,
estimated from successive updates, and the error left after update :math:`\delta_k` is
about :math:`\rho/(1-\rho)\,\|\delta_k\|`, measured in the error-control norm
:math:`\|\cdot\|_w` (RMS of :math:`\delta_i/(a_i + r|y_i|)`). The iterate is accepted when
that estimate is below ``newton_kappa`` (a fraction of the local error allowed, 0.1; 0.3,
CVODE's looser choice, was tried and lost: on a thread that settles onto the straight
dragged state the Newton error at 0.3 of the tolerance jittered the contact by 2e-3 R_c a
period, the error test answered with 78 steps a period instead of 10, and the run never
settled to be called straight; ``start_kappa``, 0.1, for the first
``order`` steps after a start or restart, from a possibly inconsistent state) **and** the
residual has fallen since the predictor, so a stalled iteration (rate near 1, or a residual
that does not decrease) is never accepted: it is a failure, and TS retries with a smaller
step after the Jacobian is refreshed. A residual below ``newton_atol`` (times the square
root of the number of unknowns) is accepted as such.

Error control weighs each unknown with ``atol + rtol |y|``; the algebraic unknowns of a DAE
(forces, moments, rates) can be left out of it by a huge ``atol`` (see ``atol`` below), as
DASSL recommends for the higher-index parts.

**The cost of a step** (measured on the belt scene, docs/timestepping.md). Three choices
(the defaults: ``sparse``, ``baij``, ``combined``):

* ``linear_solver``: ``"petsc"``, the PC that the PETSc options say (by default LU,
  quotient minimum degree ordering, PETSc's own); ``"lu"``, the same LU with its cost
  counted (a python PC around it); ``"sparse"``, PETSc's LU on the matrix's true
  nonzeros (:class:`solver.numerics.linsolve.SparseLU`: dolfinx's pattern of a vector space
  is full in the components, a quarter of it is nonzero on the rod); ``"condensed"``, the
  block solver of :mod:`solver.numerics.condensed` (static condensation of the
  cell-interior nodes and a band LU of the vertex system; interval meshes only).
* ``matrix_type``: ``"aij"`` or ``"baij"``, the PETSc matrix dolfinx assembles into; on a
  blocked space ``baij`` takes each cell's dense element matrix block by block, several
  times faster than ``aij``'s row-by-row insertion (the default with the python solvers).
* ``jacobian``: ``"combined"``, one form :math:`\partial_y F + a\,\partial_{\dot y}F`;
  ``"split"``, the two parts assembled as two matrices and combined (MatAXPY) into the
  Newton matrix, so a change of the shift alone re-forms it without an assembly.

The residual is assembled without dolfinx's lifting when the state satisfies the Dirichlet
values to round-off (then the lifting adds round-off), which halves its cost; the lifting is
kept for a state off them.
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
    #: the Newton matrix re-formed from stale parts with a new shift (``jacobian="split"``)
    reshifts: int = 0
    #: CPU time (time.process_time) of the same parts; the wall times above count the waits
    #: of a shared machine too
    cpu_residual: float = 0.0
    cpu_jacobian: float = 0.0
    cpu_total: float = 0.0
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        """JSON-ready."""
        d = dict(self.__dict__)
        d.update(d.pop("extra"))
        return d


#: the linear solvers (see the module docstring)
LINEAR_SOLVERS = ("petsc", "lu", "sparse", "condensed")
#: how the Newton matrix is assembled
JACOBIANS = ("combined", "split")
MATRIX_TYPES = ("aij", "baij")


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
        linear_solver: ``"petsc"``, ``"lu"``, ``"sparse"`` or ``"condensed"`` (module docstring);
            None: :func:`default_linear_solver` ("sparse" on PETSc 3.18, else "petsc").
        jacobian: ``"combined"`` or ``"split"`` (module docstring).
        matrix_type: ``"aij"`` or ``"baij"`` (default: ``aij`` with ``"petsc"`` and ``"lu"``, else
            ``baij``).
        max_age: refresh the Jacobian when it is this many steps old (None: never for age).
        refresh_rate: refresh the Jacobian during a Newton solve whose contraction rate (the
            ratio of successive updates) is above this.
        lifting: ``"auto"`` (dolfinx's lifting of the Dirichlet columns only for a state off
            the Dirichlet values) or ``"always"`` (as before; for comparisons).
        refresh_on_reject: refresh the Jacobian after a step rejected by the error test too
            (it always is after a failed Newton solve; a rejected step's smaller dt changes the
            shift, which ``shift_tol`` sees).
        fresh_rate: the contraction rate assumed on a fresh Jacobian until two updates measure it.
        start_kappa: ``newton_kappa`` of the first ``order`` steps after a start or restart,
            which also refresh at 3 iterations and a rate of 0.3 (the rules before): from a
            state whose algebraic unknowns may be inconsistent, with steps far below the
            tolerance's, Newton's error must be small against the step's change, not only
            against the local error allowed (with 0.3 and 4 iterations there the belt scene's
            volume balance, relative to the volume fed since the start, was off by 2e-4 after
            its first step).
    """

    def __init__(self, F, u, ut, bcs, *, rtol: float = 1e-6, atol=1e-6, order: int = 2, dt0: float = 1e-3,
                 dt_min: float = 1e-10, dt_max: float = np.inf, newton_atol: float = 1e-10, max_newton: int = 8,
                 refresh_after: int = 4, shift_tol: float = 0.3, petsc_options=None, at_time=None,
                 newton_kappa: float = 0.1, linear_solver: str | None = None, jacobian: str = "combined",
                 matrix_type: str | None = None, max_age: int | None = None, refresh_rate: float = 0.5,
                 lifting: str = "auto", refresh_on_reject: bool = False, fresh_rate: float = 0.05,
                 start_kappa: float = 0.1):
        import ufl
        from dolfinx import fem

        from solver.errors import ParameterError
        from solver.numerics.fem_compat import petsc as fpetsc

        if linear_solver is None:
            linear_solver = default_linear_solver()
        for name, val, allowed in (("linear_solver", linear_solver, LINEAR_SOLVERS), ("jacobian", jacobian, JACOBIANS),
                                   ("matrix_type", matrix_type, (*MATRIX_TYPES, None))):
            if val not in allowed:
                raise ParameterError(f"{name} must be one of {', '.join(map(str, allowed))}, got {val!r}")
        self._fp = fpetsc
        self.u, self.ut, self.bcs = u, ut, bcs
        V = u.function_space
        comm = V.mesh.comm
        if comm.size > 1 and linear_solver != "petsc":
            linear_solver = "petsc"                 # the python solvers are sequential
        if matrix_type is None:
            matrix_type = "aij" if linear_solver in ("petsc", "lu") else "baij"
        self.linear_solver, self.jacobian, self.matrix_type = linear_solver, jacobian, matrix_type
        self.max_age, self.refresh_rate, self.refresh_on_reject = max_age, refresh_rate, refresh_on_reject
        self.fresh_rate = fresh_rate
        self._order = order
        self.shift = fem.Constant(V.mesh, PETSc.ScalarType(1.0))
        du = ufl.TrialFunction(V)
        J = ufl.derivative(F, u, du) + self.shift * ufl.derivative(F, ut, du)
        self.F_form, self.J_form = fem.form(F), fem.form(J)
        self.b = fpetsc.create_vector(self.F_form)
        def matrix(form):
            return fpetsc.create_matrix(form) if matrix_type == "aij" else fpetsc.create_matrix(form, matrix_type)
        self.A = matrix(self.J_form)
        self._parts = None
        if jacobian == "split":
            self.Jy_form = fem.form(ufl.derivative(F, u, du))
            self.Jyt_form = fem.form(ufl.derivative(F, ut, du))
            self._parts = (matrix(self.Jy_form), matrix(self.Jyt_form))
            fpetsc.assemble_matrix(self.A, self.J_form, bcs=bcs)    # its pattern, for MatCopy
            self.A.assemble()
        self.stats = StepStats()
        self.stats.extra.update(refresh_first=0, refresh_forced=0, refresh_slow=0, refresh_shift=0, refresh_age=0)
        self._J_shift = None
        self._A_shift = None
        self._age = 0
        self._force_refresh = True
        self.max_newton, self.refresh_after, self.shift_tol = max_newton, refresh_after, shift_tol
        self.at_time = at_time
        self._bc_dofs = self._dirichlet_dofs(bcs) if lifting == "auto" else None
        self._pc_ctx = None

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
        merged, ordering = _ts_options(order, dt_min, dt_max, max_newton, newton_atol * n**0.5, linear_solver,
                                       petsc_options)
        _configure(ts, f"belt{id(self)}_", merged)
        if linear_solver != "petsc":
            self._pc_ctx = _python_context(linear_solver, ordering, V)
            pc = ts.getSNES().getKSP().getPC()
            pc.setType(PETSc.PC.Type.PYTHON)
            pc.setPythonContext(self._pc_ctx)
        self.rtol = rtol
        self._atol_arr = np.broadcast_to(np.asarray(atol, dtype=float), (n,)).copy()
        self.newton = NewtonTest(rtol, self._atol_arr, newton_atol * n**0.5, newton_kappa, start_kappa, max_newton,
                                 starting=lambda: self.steps_since_restart < self._order)
        self.ts.getSNES().setConvergenceTest(self.newton)
        # TS owns its solution vector; the Function is loaded from it for each assembly and
        # after each step (the callbacks overwrite the Function with stage values)
        self.y = petsc_vec(self.u).copy()
        self._keep = self.y.duplicate()
        self._bc_scratch = self.b.duplicate()
        self.ts.setSolution(self.y)
        self._last = (None, None)
        #: accepted steps since the last restart (BDF's order builds up over the first ones)
        self.steps_since_restart = 0

    @staticmethod
    def _dirichlet_dofs(bcs):
        """The constrained dofs (None when they cannot be listed: the lifting is then always applied)."""
        try:
            return np.unique(np.concatenate([np.asarray(bc.dof_indices()[0]) for bc in bcs])) if bcs else \
                np.zeros(0, dtype=np.int32)
        except (AttributeError, TypeError, IndexError):
            return None

    def _assemble_residual(self, b, x) -> None:
        """F(x, xdot) into ``b`` with the Dirichlet rows x - g (as :func:`fem_compat.assemble_residual`).

        dolfinx's lifting adds J(g - x) on the constrained columns: zero when the state
        satisfies the Dirichlet values, as TS's states do up to round-off (the history
        satisfies them, and its extrapolations do to a few ulps); then it is skipped (it packs
        and assembles the Jacobian on the boundary cells: half the cost of a residual). A
        state off them by more than 1e-13 (relative) is lifted.
        """
        fp = self._fp
        lift = self._bc_dofs is None
        if not lift and self._bc_dofs.size:
            s = self._bc_scratch
            fp.set_bc(s, self.bcs, x, -1.0)                 # x - g on the constrained dofs, only there
            off = s.getArray(readonly=True)[self._bc_dofs]
            xb = x.getArray(readonly=True)[self._bc_dofs]
            lift = bool(np.any(np.abs(off) > 1e-13 * np.maximum(1.0, np.abs(xb))))
        with b.localForm() as bl:
            bl.set(0.0)
        fp.assemble_vector(b, self.F_form)
        if lift:
            fp.apply_lifting(b, [self.J_form], bcs=[self.bcs], x0=[x], alpha=-1.0)
            self.stats.extra["liftings"] = self.stats.extra.get("liftings", 0) + 1
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        fp.set_bc(b, self.bcs, x, -1.0)

    # -- callbacks ---------------------------------------------------------------------------
    def _ifunction(self, ts, t, x, xdot, F):
        t0, c0 = time.perf_counter(), time.process_time()
        if self.at_time is not None:
            self.at_time(t)
        x.copy(petsc_vec(self.u))
        xdot.copy(petsc_vec(self.ut))
        self._last = (x, xdot)
        self._assemble_residual(F, x)
        st = self.stats
        st.residuals += 1
        st.t_residual += time.perf_counter() - t0
        st.cpu_residual += time.process_time() - c0

    def _refresh_reason(self, it: int, a: float) -> str | None:
        """Why the Jacobian must be assembled anew (None: it may be kept)."""
        if self._J_shift is None:
            return "refresh_first"
        if self._force_refresh:
            return "refresh_forced"
        after, rate = self.refresh_after, self.refresh_rate
        if self.steps_since_restart < self._order:            # the start's stricter rules (start_kappa)
            after, rate = min(after, 3), min(rate, 0.3)
        if it >= after or (it >= 1 and self.newton.rate > rate):
            return "refresh_slow"
        if self.max_age is not None and self._age >= self.max_age:
            return "refresh_age"
        if self.jacobian == "combined" and abs(a / self._J_shift - 1.0) > self.shift_tol:
            return "refresh_shift"
        return None

    def _ijacobian(self, ts, t, x, xdot, a, A, P):
        it = ts.getSNES().getIterationNumber()
        reason = self._refresh_reason(it, a)
        reshift = reason is None and self.jacobian == "split" and abs(a / self._A_shift - 1.0) > self.shift_tol
        if reason is None and not reshift:
            return          # the matrix, and so the factorisation of it, is kept
        t0, c0 = time.perf_counter(), time.process_time()
        st = self.stats
        if reason is not None:
            if self.at_time is not None:
                self.at_time(t)
            x.copy(petsc_vec(self.u))
            xdot.copy(petsc_vec(self.ut))
            if self.jacobian == "combined":
                self.shift.value = a
                self._assemble_matrix(A, self.J_form, 1.0)
            else:
                self.shift.value = a             # for the lifting (a state off the Dirichlet values)
                Jy, Jyt = self._parts
                self._assemble_matrix(Jy, self.Jy_form, 1.0)
                self._assemble_matrix(Jyt, self.Jyt_form, 0.0)
            self.newton.rate = self.fresh_rate   # a fresh Jacobian: its rate is not known yet
            self._J_shift = a
            self._age = 0
            self._force_refresh = False
            st.jacobians += 1
            st.extra[reason] += 1
        else:
            st.reshifts += 1
        if self.jacobian == "split":
            Jy, Jyt = self._parts
            same = PETSc.Mat.Structure.SAME_NONZERO_PATTERN
            Jy.copy(A, structure=same)
            A.axpy(a, Jyt, structure=same)
        self._A_shift = a
        st.t_jacobian += time.perf_counter() - t0
        st.cpu_jacobian += time.process_time() - c0

    def _assemble_matrix(self, M, form, diagonal: float) -> None:
        M.zeroEntries()
        self._fp.assemble_matrix(M, form, bcs=self.bcs, diagonal=diagonal)
        M.assemble()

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
        t0, c0 = time.perf_counter(), time.process_time()
        rej0 = self.ts.getStepRejections()
        fail0 = self.ts.getSNESFailures()
        its0 = self.ts.getSNESIterations()
        keep = self._keep
        self.y.copy(keep)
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
        failed = self.ts.getSNESFailures() - fail0
        if failed or (rej and self.refresh_on_reject):
            self._force_refresh = True      # a failed Newton solve: the matrix was not good enough
        self._age += 1
        st.t_total += time.perf_counter() - t0
        st.cpu_total += time.process_time() - c0
        if self._pc_ctx is not None:
            st.extra.update(self._pc_ctx.counters())

    def newton_scales(self, scales: np.ndarray) -> None:
        """Set the sizes (per dof) of the unknowns left out of the error control, for Newton's test.

        An algebraic unknown must still be converged by Newton: its weight is ``rtol``
        times its size (e.g. the largest modulus of its field).
        """
        out = np.where(self._atol_arr > 1e9, self.rtol * np.asarray(scales, dtype=float), self._atol_arr)
        self.newton.weights = np.maximum(out, 1e-300)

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
        if self._pc_ctx is not None and hasattr(self._pc_ctx, "destroy"):
            self._pc_ctx.destroy()
        self.y.destroy()
        self._keep.destroy()
        self._bc_scratch.destroy()
        self.A.destroy()
        for M in self._parts or ():
            M.destroy()
        self.b.destroy()
        if self._atol_vec is not None:
            self._atol_vec.destroy()


class NewtonTest:
    """Newton's convergence test of the BDF codes (module docstring), a PETSc SNES convergence test.

    ``weights`` are the error-control weights a_i of the test (atol, or the tolerance times
    the size of an unknown left out of the error control); ``rate`` is the contraction rate
    estimated from successive updates (the integrator resets it on a fresh Jacobian);
    ``starting()`` says whether the strict ``start_kappa`` applies (the first steps after a
    start or restart).
    """

    def __init__(self, rtol: float, atol_arr: np.ndarray, newton_atol: float, kappa: float, start_kappa: float,
                 max_newton: int, starting):
        self.rtol, self.newton_atol, self.kappa, self.start_kappa = rtol, newton_atol, kappa, start_kappa
        self.max_newton, self.starting = max_newton, starting
        self.weights = atol_arr.copy()
        self.rate = 0.5
        self._dn = self._f0 = None
        self._f: list[float] = []
        self._w = np.empty(atol_arr.size)

    def __call__(self, snes, it, norms):
        """The SNES reason after iteration ``it`` (ITERATING to go on)."""
        R = PETSc.SNES.ConvergedReason
        fnorm = norms[2]
        if not np.isfinite(fnorm):
            return R.DIVERGED_FNORM_NAN
        if it == 0:
            self._f0, self._dn, self._f = fnorm, None, [fnorm]
            return R.CONVERGED_FNORM_ABS if fnorm <= self.newton_atol else R.ITERATING
        if fnorm <= self.newton_atol:
            return R.CONVERGED_FNORM_ABS
        x = snes.getSolution().getArray(readonly=True)
        d = snes.getSolutionUpdate().getArray(readonly=True)
        w = self._w                         # RMS of d / (atol + rtol |x|), without temporaries
        np.abs(x, out=w)
        w *= self.rtol
        w += self.weights
        np.divide(d, w, out=w)
        dn = float(np.sqrt(np.dot(w, w) / w.size))
        if self._dn is not None and self._dn > 0:
            self.rate = max(0.2 * self.rate, dn / self._dn)
        self._dn = dn
        rate = self.rate
        self._f = [self._f0, fnorm] if it == 1 else self._f + [fnorm]
        # diverging: the updates do not shrink and the residual has not fallen for three
        # iterations (a first iteration from an inconsistent state may grow before it settles)
        if it >= 4 and rate >= 0.9 and fnorm >= min(self._f[-4:-1]):
            return R.DIVERGED_DTOL
        kappa = min(self.kappa, self.start_kappa) if self.starting() else self.kappa
        if rate < 0.9 and fnorm < self._f0 and dn * rate / (1.0 - rate) <= kappa:
            return R.CONVERGED_SNORM_RELATIVE
        if it >= self.max_newton:
            return R.DIVERGED_MAX_IT
        return R.ITERATING


#: the PETSc versions on which the python sparse LU (linsolve.SparseLU on the true nonzeros)
#: is validated: Debian 12's 3.18. On Debian 13's 3.22 its factors were wrong (a backward
#: error of 2e-6 instead of 1e-16, tests/test_timestepping.py in CI), not yet understood
SPARSE_LU_PETSC = ((3, 18), (3, 19))


def default_linear_solver() -> str:
    """"sparse" on the PETSc versions where it is validated (SPARSE_LU_PETSC), else PETSc's own LU."""
    v = tuple(PETSc.Sys.getVersion()[:2])
    return "sparse" if SPARSE_LU_PETSC[0] <= v < SPARSE_LU_PETSC[1] else "petsc"


def _ts_options(order, dt_min, dt_max, max_newton, snes_atol, linear_solver, petsc_options) -> tuple[dict, str]:
    """The PETSc options of the integrator (BDF, basic adaptivity, Newton, LU), the user's on top; the LU ordering."""
    # LU with quotient minimum degree: on the rod's block-banded Jacobian (2420 dofs, 100
    # nonzeros a row at 40 P3 cells) its numeric refactorisation measured 11.6 ms
    # against 23.5 ms with nested dissection (fill 240k against 264k), MUMPS 65 ms
    merged = {"ts_bdf_order": order, "ts_adapt_type": "basic", "ts_adapt_dt_min": dt_min,
              "ts_adapt_dt_max": dt_max if np.isfinite(dt_max) else 1e300,
              "snes_type": "newtonls", "snes_linesearch_type": "basic", "snes_max_it": max_newton + 4,
              "snes_atol": snes_atol, "snes_rtol": 1e-300, "snes_stol": 1e-300,
              "ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "petsc",
              "pc_factor_mat_ordering_type": "qmd"}
    merged.update(petsc_options or {})
    ordering = str(merged["pc_factor_mat_ordering_type"])
    if linear_solver != "petsc":    # the PC is a python context (set by the integrator)
        for k in ("pc_type", "pc_factor_mat_solver_type", "pc_factor_mat_ordering_type"):
            merged.pop(k, None)
    return merged, ordering


def _configure(ts, prefix: str, merged: dict) -> None:
    """Set the options ``merged`` on ``ts``, its SNES and KSP (under ``prefix``, removed after)."""
    from solver.errors import ParameterError

    ts.setOptionsPrefix(prefix)
    opts = PETSc.Options()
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


def _python_context(linear_solver: str, ordering: str, V):
    """The python PC context of ``linear_solver`` ("lu", "sparse" or "condensed") on the space V."""
    from solver.numerics import linsolve
    if linear_solver in ("lu", "sparse"):
        return linsolve.SparseLU(ordering=ordering, compress=linear_solver == "sparse")
    from solver.numerics.condensed import IntervalLayout
    return linsolve.CondensedPC(IntervalLayout.from_space(V))
