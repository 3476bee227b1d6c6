r"""The thread on a moving belt followed in time (quasi-static dynamics of :mod:`solver.rod.quasistatic`).

:class:`QuasiStaticStepper` takes backward-Euler steps of the nonlinear residual
:math:`F(y, (y - y^n)/\Delta t) = 0` (each step a Newton solve of the full problem, the
contact moving, :math:`L(t)` an unknown); :func:`simulate` runs it from the perturbed steady
dragged thread, with step halving on failure and a penetration monitor.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from solver.errors import SolveError
from solver.rod.scenes.stability import MeanderStability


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

        from solver.numerics.snes import SNESSolver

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


# =====================================================================================================
# The thread laid on a moving belt, followed in time with PETSc TS: events, trace, pattern
# =====================================================================================================

#: Pattern names shared with the geometrical model (its classifier is reused on the trace).
BELT_PATTERNS = ("translated_coiling", "alternating_loops", "W_pattern", "meanders", "straight", "steady_coiling")


@dataclass
class BeltOptions:
    """Numerical settings of a belt run.

    Attributes:
        tol: relative local-error tolerance of the BDF steps; the absolute one is ``tol``
            times each unknown's scale (R_c for lengths, 1 for the tangent, U_c for speeds).
        order: BDF order.
        return_tol: Poincare return distance that counts as periodic (x in R_c, theta in rad).
        measure_periods: periods recorded once the orbit is periodic (the pattern is measured
            on them; at least 3 for its signature).
        max_crossings: the longest period looked for, in section crossings.
        straight_tol: lateral range of the contact over a coiling period (in R_c) below which
            the thread has settled onto the straight pattern.
        roll_window: length (in R_c) at the contact left out of the touchdown indicator: a
            heel rolling onto the belt is laid by pieces of this length.
        roll_speed: the laying speed (in U_c) above which the heel counts as rolling onto the
            belt (the laying speed of the glued contact diverges as the heel flattens: the
            piece ``roll_window`` is then laid at once).
        event_tol: relative time tolerance of event location (of the step).
        snapshots_per_period: hanging-thread snapshots per coiling period (thread.xdmf).
        max_steps: cap on the number of steps.
    """

    tol: float = 1e-5
    order: int = 2
    return_tol: float = 1e-3
    measure_periods: int = 3
    max_crossings: int = 12
    straight_tol: float = 1e-4
    roll_window: float = 0.05
    event_tol: float = 1e-10
    roll_speed: float = 5.0
    snapshots_per_period: int = 20
    max_steps: int = 10**7


#: Event kinds: a touchdown (an interior point of the hanging thread reached the belt), a roll
#: (the thread next to the contact window reached it), the contact stopping laying (stick)
#: and starting again (unstick).
EVENT_KINDS = ("touchdown", "roll", "stick", "unstick")


@dataclass
class BeltEvent:
    """A contact event (see :data:`EVENT_KINDS`): where, and what it laid at once."""

    kind: str
    t: float
    s: float
    L_before: float
    laid_length: float
    laid_volume: float
    hanging_volume_change: float


@dataclass
class BeltRun:
    """The outcome of a belt run (see :meth:`BeltSimulation.run`)."""

    pattern: str
    periodic: bool
    reason: str
    period: float
    return_distance: float
    signature: dict
    t: float
    steps: int
    rejected_steps: int
    touchdowns: int
    rolls: int
    sticks: int
    mass_balance: float
    power_balance: float
    max_penetration: float
    wall_time_s: float
    stats: dict
    measure_from: float


class BeltSimulation:
    r"""The quasi-static thread fed at the nozzle and laid on a belt moving at ``V e_x``.

    **Model.** The residual of :mod:`solver.rod.quasistatic` (lab frame, inertia off, the
    glued belt contact :math:`z = 0`, :math:`u = Ve_x`, :math:`\omega = 0` at :math:`s = L(t)`,
    the contact position free), with the laid volume and length integrated alongside
    (:data:`~solver.rod.quasistatic.LAID`). Time integration: PETSc TS BDF with local error
    control (:class:`solver.numerics.timestepping.TSIntegrator`); the forces, moments and rates are
    algebraic unknowns and are left out of the error norm.

    **Contact complementarity.** The thread must stay above the belt, :math:`z(s) \ge 0`. The
    indicator :math:`g(t) = \min z(s)` over :math:`0 \le s \le L - \ell_w` (the hanging
    thread without the last :math:`\ell_w`, ``roll_window`` :math:`R_c`, at the contact, where
    :math:`z` vanishes quadratically) is watched after every step; a sign change is an event,
    located by the secant (Illinois) method on TS's dense output to ``event_tol``:

    * **touchdown**: the minimum is an interior local minimum of :math:`z` (the first touch
      of a smooth thread is tangential): that point :math:`s^*` becomes the contact, the
      thread below it is laid at once (its horizontal projection, glued, advected with the
      belt) and the simulation continues on :math:`[0, s^*]`;
    * **roll**: the minimum sits at the window's edge (the heel is flattening onto the
      belt, its vertical curvature at the contact going through zero): the piece of length
      :math:`\ell_w` is laid likewise. A heel rolling onto the belt is thus laid piece by
      piece (as a discrete rod lays node by node).

    After an event the state is remapped onto :math:`\sigma = s/s^*` (the same mesh) and TS
    restarts from it at order 1 (the algebraic unknowns are made consistent by the first
    step). The laid volume and length jump by what was laid, so the totals stay conserved.

    **Checks at every step.** Volume: :math:`Qt = \Delta V_{hanging} + V_{laid}`; the power
    identity of physics notes section 2 with the instantaneous rates; the lowest point of
    the thread (the penetration).

    **Pattern.** The contact orbit in the nozzle frame is watched on the Poincare section
    "y through its running mean, upward" (crossings located on the dense output); the orbit
    is periodic when the state (x, theta) at the section returns within ``return_tol`` after
    k crossings, twice in a row, for the smallest such k; then ``measure_periods`` more
    periods are recorded and named with the geometrical model's classifier
    (:func:`solver.gm.patterns.classify`) on the trace, lengths in :math:`R_c` and arc length
    :math:`U_c t`. With no section crossings and a contact that stops moving, the pattern is
    straight.

    Args:
        thread: the thread (gravity, stretching, bending, twist; surface tension allowed).
        disc: mesh and element.
        V: belt speed.
        coil: steady coiling of the same thread (a :class:`~solver.rod.scenes.steady.SteadyResult`):
            its Omega_c, R_c, U_c set the scales and the pattern names.
        options: numerical settings.
        petsc_options: PETSc options for TS/SNES (e.g. ``{"ts_bdf_order": 3}``).
    """

    def __init__(self, thread, disc, V: float, coil, options: BeltOptions | None = None, petsc_options=None):
        from solver.numerics.timestepping import TSIntegrator
        from solver.rod.fem import NodalInterpolant
        from solver.rod.quasistatic import QuasiStaticRod

        self.opt = options or BeltOptions()
        self.V = float(V)
        self.coil = coil
        self.Om, self.Rc, self.Uc = float(coil.Omega_c), float(coil.R_c), float(coil.U_c)
        self.Tc = 2 * np.pi / self.Om
        self.thread = thread
        self.qs = QuasiStaticRod(thread, disc, V, laid=True, mass="area")
        b = self.bvp = self.qs.bvp
        self.rod = self.qs.rod
        self.i = b.index
        self.P = NodalInterpolant(b.sigma, disc.degree)
        # fixed sample points (8 per cell) for the lowest point, and d'(1) for the curvature
        self._zs = self.P.sampler(np.unique(np.concatenate([np.linspace(0.0, 1.0, 8 * self.P.n_cells + 1),
                                                            self.P.sigma])))
        self._end_slope = self.P.sampler([1.0], derivative=True)
        self._integrate = self.P.quadrature()
        self.Q = thread.Q
        scales = {nm: 1e10 for nm in b.names}        # algebraic unknowns: out of the error norm
        for k in range(3):
            scales[f"x{k}"] = self.Rc
            scales[f"d{k}"] = 1.0
        scales.update(A=thread.U0 / self.Uc, L=self.Rc, Vl=self.Tc, Ll=self.Rc)
        atol = np.tile([self.opt.tol * scales[nm] if scales[nm] < 1e9 else 1e10 for nm in b.names], b.ndofs // b.n)
        self.ramp = (0.0, 0.0, self.V)  # (start, duration, speed before) of the belt's ramp
        self.integ = TSIntegrator(self.qs.F, b.u, self.rod.ut, b.bcs, rtol=self.opt.tol, atol=atol,
                                  order=self.opt.order, dt0=1e-3 * self.Tc, newton_atol=1e-3 * self.opt.tol,
                                  # steps of at most T_c/10: the error estimate sees only the shape,
                                  # and a nearly steady thread would otherwise step over a touchdown
                                  # or a whole coiling period (no section crossings, no samples)
                                  dt_max=0.1 * self.Tc,
                                  petsc_options=petsc_options, at_time=self._at_time)
        # the dofs of the contact node (sigma = 1), for cheap access to the dense output
        order = np.argsort(b.V.tabulate_dof_coordinates()[:, 0], kind="stable")
        last = int(order[-1])
        self._contact_dof = {nm: last * b.n + j for nm, j in b.index.items()}
        self.t = 0.0
        self.mode = "laying"
        self._hold_stuck = False
        self._reset_records()

    def belt_speed(self, t: float) -> float:
        """The belt speed at time t: from the speed before the ramp to V by a C2 smoothstep."""
        t0, tau, V0 = self.ramp
        if tau <= 0.0 or t >= t0 + tau:
            return self.V
        x = max(0.0, (t - t0) / tau)
        return V0 + (self.V - V0) * x**3 * (10.0 - 15.0 * x + 6.0 * x**2)

    def belt_position(self, t: float) -> float:
        """How far the belt has moved since the start of this run's records (the integral of its speed)."""
        t0, tau, V0 = self.ramp
        if tau <= 0.0:
            return self.V * (t - self.t0)
        x = min(max(0.0, (t - t0) / tau), 1.0)
        F = x**4 * (2.5 - 3.0 * x + x**2)              # the integral of the smoothstep, F(1) = 1/2
        return V0 * (t - self.t0) + (self.V - V0) * (tau * F + max(0.0, t - t0 - tau))

    def _at_time(self, t: float) -> None:
        self.qs.set_V(self.belt_speed(t))

    # -- records -----------------------------------------------------------------------------------
    def _reset_records(self):
        self.contact: dict[str, list] = {k: [] for k in ("t", "x", "y", "r", "psi", "theta", "phi", "kappa",
                                                          "kappa_z", "U_contact", "L", "laying")}
        #: the laid thread in the belt frame; ``event`` is 1 for the points of a piece laid at
        #: once by an event (its horizontal projection), 0 for the contact's track
        self.trace: dict[str, list] = {k: [] for k in ("t_laid", "x", "y", "a", "event")}
        self.events: list[BeltEvent] = []
        self.snapshots: list = []
        self.crossings: list = []
        self.section = None
        self.max_mass_error = 0.0
        self.max_power_error = 0.0
        self.max_penetration = 0.0
        self.max_remap_error = 0.0
        self.best_return = np.inf
        self.periodic_at = None
        self.period = np.nan
        self.k_period = 0
        self._acc = {"z": None}
        self.hanging0 = None
        self.laid0 = 0.0
        self.t0 = 0.0
        self._next_snapshot = 0.0
        self._ycum = [0.0]
        self.__dict__.pop("_n_measured", None)
        self._yrange = [np.inf, -np.inf]      # y's range since the last section crossing
        self._section_set = 0.0
        self._next_section_check = 0.0
        self._next_straight_check = 0.0

    # -- starts ------------------------------------------------------------------------------------------
    def _newton_scales(self) -> None:
        """Newton's weights for the algebraic fields: their largest modulus in the current state."""
        vals = self._nodal()
        size = np.max(np.abs(vals), axis=0) + 1e-12
        self.integ.newton_scales(np.tile(size, vals.shape[0]))

    def _load(self, table16L: np.ndarray, sigma: np.ndarray, perturbation: float) -> None:
        """Load (x, d, U, N, M, w, L) nodal columns; perturb; restart TS.

        The section is that of the flux Q (A = Q/U), nothing is laid yet.
        """
        b = self.bvp
        m = len(sigma)
        tab = np.column_stack([table16L, 1.0 / table16L[:, self.i["U"]], np.zeros((m, 2))])   # A_hat, Vl, Ll
        b.set_values(sigma, tab)
        if perturbation:
            self._perturb(perturbation)
        self.t = self.t0 = 0.0
        self._reset_records()
        self.set_mode("laying")
        self.hanging0 = self.hanging_volume()
        self.integ.restart(0.0, b.u.x.array.copy(), 1e-3 * self.Tc)
        self._newton_scales()

    def start_coiling(self, coil_problem, perturbation: float = 1e-3, ramp: float = 2.0) -> None:
        """Start from the steady coil (its lab-frame shape and rates at t = 0), perturbed.

        The belt is started from rest over ``ramp`` coiling periods (a smooth C2 ramp): the
        glued contact forbids a jump of the belt speed (the rates at the contact would be
        inconsistent with the coil's).
        """
        self.ramp = (0.0, ramp * self.Tc, 0.0)
        vals = coil_problem.bvp.values()
        names = coil_problem.bvp.names
        cols = [vals[:, names.index(nm)] for nm in self.bvp.names[:16]] + [vals[:, names.index("L")]]
        self._load(np.column_stack(cols), coil_problem.bvp.sigma, perturbation)

    def start_dragged(self, dragged, perturbation: float = 1e-3) -> None:
        """Start from the steady dragged thread at this belt speed, perturbed out of plane."""
        self._load(dragged.bvp.values(), dragged.bvp.sigma, perturbation)

    def _perturb(self, amplitude: float) -> None:
        r"""A smooth generic perturbation of the shape that keeps the contact consistent.

        The tangent is turned about the vertical by the angle :math:`\epsilon\sigma^2`,
        :math:`\delta d = \epsilon\sigma^2\, e_z\times d` (unit to first order), and the
        centreline is integrated from it, so that :math:`x' = Ld` still holds. Heights and
        vertical slopes do not change: the contact stays on the belt, tangent to it, with
        the vertical curvature the glued contact requires (zero); only the contact's
        horizontal position moves, by about ``amplitude`` :math:`R_c`. (A perturbation that
        moves the contact off the belt is inconsistent with the contact conditions of this
        higher-index DAE, and the first step fails.)
        """
        b = self.bvp
        vals = b.values()
        i = self.i
        L = vals[0, i["L"]]
        d = vals[:, [i["d0"], i["d1"], i["d2"]]]
        turn = np.cross(np.array([0.0, 0.0, 1.0])[None, :], d)
        eps = 3.0 * amplitude * self.Rc / L
        dd = eps * (b.sigma**2)[:, None] * turn
        vals[:, [i["d0"], i["d1"], i["d2"]]] += dd
        vals[:, [i["x0"], i["x1"], i["x2"]]] += L * self.P.collocation_integral(dd)
        b.set_nodal(vals)

    # -- geometry of the current state ------------------------------------------------------------------
    def _nodal(self, y=None) -> np.ndarray:
        return self.bvp.values() if y is None else self.bvp.to_nodal(y)

    def area(self, vals) -> np.ndarray:
        """The section A at the nodes (or at the points of an interpolated table)."""
        return self.Q / self.thread.U0 * vals[:, self.i["A"]]

    def hanging_volume(self, vals=None) -> float:
        """Volume of the hanging thread, the integral of A ds."""
        vals = self._nodal() if vals is None else vals
        return float(vals[0, self.i["L"]] * self._integrate(self.area(vals)))

    def lowest(self, vals, window: bool = True) -> tuple[float, float, bool]:
        """The touchdown indicator: (z, sigma, True) at the lowest interior local minimum of z.

        Interior local minima are found on fixed samples (8 per cell) and refined by Newton
        on z' = 0; the contact end itself is not one (there z vanishes with its slope). With
        no interior minimum the indicator is (H, 1, False): nothing is about to touch. With
        ``window=False`` this is the lowest point of the thread, anywhere (for the
        penetration check).
        """
        i = self.i
        z = vals[:, [i["x2"]]]
        pts = self._zs.points
        zs = self._zs(z)[:, 0]
        if not window:
            j = int(np.argmin(zs[:-1]))
            return float(zs[j]), float(pts[j]), True
        mins = np.nonzero((zs[1:-1] < zs[:-2]) & (zs[1:-1] <= zs[2:]))[0] + 1
        if mins.size == 0:
            return float(self.thread.H), 1.0, False
        j = int(mins[np.argmin(zs[mins])])
        sm, lo, hi = pts[j], pts[j - 1], pts[j + 1]
        for _ in range(20):
            d1 = float(self.P(z, [sm], derivative=True)[0, 0])
            h = 1e-6 * (hi - lo)
            d2 = (float(self.P(z, [sm + h], derivative=True)[0, 0]) - d1) / h
            if d2 <= 0:
                break
            step = d1 / d2
            sm = min(max(sm - step, lo), hi)
            if abs(step) < 1e-14:
                break
        zm = float(self.P(z, [sm])[0, 0])
        if zm > zs[j]:
            sm, zm = pts[j], float(zs[j])
        return zm, float(sm), True

    def contact_state(self, vals=None, rates=None) -> dict:
        """The seed's contact variables (physics notes section 6) of a state.

        theta is the angle of t = -d(L) from e_x, phi = theta - psi, kappa the signed
        curvature of the deposited trace at the contact (with the glued contact, the
        thread's in-plane curvature there: kappa = -e_z . (d x d')).
        """
        vals = self._nodal() if vals is None else vals
        i = self.i
        last = vals[-1]
        x, y = last[i["x0"]], last[i["x1"]]
        L = last[i["L"]]
        d = last[[i["d0"], i["d1"], i["d2"]]]
        dd = self._end_slope(vals[:, [i["d0"], i["d1"], i["d2"]]])[0] / L
        theta = float(np.arctan2(-d[1], -d[0]))
        psi = float(np.arctan2(y, x))
        phi = float((theta - psi + np.pi) % (2 * np.pi) - np.pi)
        kappa = float(-(d[0] * dd[1] - d[1] * dd[0]))
        W = last[i["U"]] * self.thread.U0
        Lt = float(rates[i["L"]]) if rates is not None else 0.0
        return {"x": float(x), "y": float(y), "r": float(np.hypot(x, y)), "psi": psi, "theta": theta, "phi": phi,
                "kappa": kappa, "kappa_z": float(dd[2]), "U_contact": float(W - Lt), "L": float(L),
                "laying": 1.0 if self.mode == "laying" else 0.0}

    # -- the time loop ----------------------------------------------------------------------------------
    def run(self, t_max: float, progress=None, checkpoint=None, checkpoint_every: float | None = None) -> BeltRun:
        """Integrate until the pattern is measured, or to ``t_max``.

        Args:
            t_max: the longest simulated time.
            progress: called with the simulated time after each step.
            checkpoint: called with :meth:`checkpoint` every ``checkpoint_every`` time units.

        Raises:
            SolveError: a step could not be taken (Newton failing after TS cut the step to
                its minimum); the records up to the last accepted step are kept.
        """
        wall0 = time.perf_counter()
        opt = self.opt
        integ = self.integ
        next_ck = self.t + (checkpoint_every or np.inf)
        vals = self._nodal()
        self._record_step(vals, first=True)
        reason = ""
        pattern = "not_periodic"
        g_prev = self._indicators(vals, None)
        while True:
            if self.t >= t_max - 1e-12 * self.Tc:
                if self.periodic_at is not None:
                    # periodic, but fewer periods recorded than asked: name it on those there are
                    # (the period before the detection returned too)
                    self._n_measured = max(1, int((self.t - self.periodic_at) / self.period) + 1)
                    pattern = "periodic"
                    reason = (f"measured on {self._n_measured} period(s) only: t = {t_max:.4g} reached "
                              f"{self.t - self.periodic_at:.4g} after the orbit became periodic")
                    break
                reason = (f"no periodic orbit within t = {t_max:.4g} (best return distance {self.best_return:.2e} "
                          f"of the orbit's size, tolerance {self.opt.return_tol:.1e})")
                break
            if integ.stats.steps >= opt.max_steps:
                reason = f"stopped after {opt.max_steps} steps"
                break
            t_prev = self.t
            y_prev = integ.y.getArray().copy()
            integ.ts.setMaxTime(t_max)
            just_unstuck = (self.mode == "laying" and self.events and self.events[-1].kind == "unstick"
                            and self.events[-1].t == t_prev)
            try:
                integ.step()
                ok = True
            except SolveError:
                if not just_unstuck:
                    raise
                ok = False
            if ok:
                self.t = integ.time
                vals = self._nodal()
                g_new = self._indicators(vals, self.bvp.to_nodal(self.rod.ut.x.array)[0])
            if just_unstuck and (not ok or not 0.0 <= g_new.get("laying", 0.0) <= opt.roll_speed * self.Uc):
                # laying cannot start from this flattened contact (the laying speed would be
                # negative or unbounded): it stays stuck until the thread next to it touches the
                # belt (a touchdown), which then lays it
                self.events.pop()
                self._hold_stuck = True
                self._switch(t_prev, self._nodal(y_prev), "stuck", record=False)
                g_prev = self._indicators(self._nodal(), None)
                continue
            fired = [k for k in g_new if k in g_prev and g_prev[k] >= 0.0 > g_new[k]]
            if not fired and g_new.get("laying", 1.0) < 0.0 and "laying" not in g_prev:
                # the first step after a restart already un-lays: the contact sticks at once
                self._switch(t_prev, self._nodal(y_prev), "stuck")
                g_prev = self._indicators(self._nodal(), None)
                continue
            if fired:
                self._event(fired, t_prev, self.t, g_prev, g_new)
                vals = self._nodal()
                g_new = self._indicators(vals, None)
            self._record_step(vals)
            g_prev = g_new
            if progress is not None:
                progress(self.t)
            if checkpoint is not None and self.t >= next_ck:
                checkpoint(self.checkpoint())
                next_ck = self.t + checkpoint_every
            done = self._pattern_done()
            if done:
                pattern, reason = done
                break
        run = self._finish(pattern, reason, time.perf_counter() - wall0)
        return run

    # -- the contact complementarity -----------------------------------------------------------------
    def _indicators(self, vals, rates) -> dict:
        """The event functions of the state (each event is a downward zero crossing).

        ``touch``: the lowest point of the hanging thread off the contact window (both
        modes). Laying mode: ``laying`` = the laying speed W(L) - dL/dt (needs the rates; a
        state without them skips it). Stuck mode: ``flat`` = the vertical curvature at the
        contact.
        """
        g = {"touch": self.lowest(vals)[0]}
        if self.mode == "laying":
            if rates is not None:
                lam = float(vals[-1, self.i["U"]] * self.thread.U0 - rates[self.i["L"]])
                g["laying"] = lam
                g["rolling"] = self.opt.roll_speed * self.Uc - lam
        elif not self._hold_stuck:
            g["flat"] = self.contact_state(vals)["kappa_z"]
        return g

    def _indicator_at(self, key: str, t: float) -> float:
        """One event function on TS's dense output at time t."""
        vals = self._nodal(self.integ.interpolate(t))
        if key == "touch":
            return self.lowest(vals)[0]
        if key == "flat":
            return self.contact_state(vals)["kappa_z"]
        i = self.i
        Lt = self.integ.rate(t)[self._contact_dof["L"]]
        lam = float(vals[-1, i["U"]] * self.thread.U0 - Lt)
        return lam if key == "laying" else self.opt.roll_speed * self.Uc - lam

    def _event(self, fired, t0: float, t1: float, g0: dict, g1: dict) -> None:
        """Locate the earliest of the fired events in (t0, t1] (Illinois on the dense output) and act."""
        tol = self.opt.event_tol * max(t1 - t0, 1e-300)
        when = {}
        for key in fired:
            a, fa, b, fb = t0, g0[key], t1, g1[key]
            side = 0
            for _ in range(100):
                c = b - fb * (b - a) / (fb - fa)
                fc = self._indicator_at(key, c)
                if fc >= 0.0:
                    a, fa = c, fc
                    if side == -1:
                        fb *= 0.5
                    side = -1
                else:
                    b, fb = c, fc
                    if side == 1:
                        fa *= 0.5
                    side = 1
                if b - a < tol:
                    break
            when[key] = b
        key = min(when, key=when.get)
        t_star = when[key]
        y = self.integ.interpolate(t_star)
        vals = self._nodal(y)
        if key == "touch":
            _, s_cut, _ = self.lowest(vals)
            L = vals[0, self.i["L"]]
            w = self._roll_piece(t_star, commit=False)
            # a touch within three roll pieces of the contact is the heel rolling onto the
            # belt (the thread there is nearly flat on it): laid as a roll, at least one
            # piece, pressed and laying at once, rather than stuck and released again a few
            # steps later
            near = (1.0 - s_cut) * L < 3.0 * w
            if near:
                self._roll_piece(t_star)
                s_cut = max(min(s_cut, 1.0 - w / L), 0.5)
            self._cut(t_star, vals, s_cut, "roll" if near else "touchdown")
        elif key == "rolling":
            L = vals[0, self.i["L"]]
            w = self._roll_piece(t_star)
            self._cut(t_star, vals, max(1.0 - w / L, 0.5), "roll")
        else:
            self._switch(t_star, vals, "stuck" if key == "laying" else "laying")

    def _roll_piece(self, t: float, commit: bool = True) -> float:
        """The length a roll at time t lays: ``roll_window`` R_c, doubled (to 4 times) while rolls follow fast.

        Each roll within 0.02 T_c of the previous one doubles it (measured: up to 16 times
        made a flattened heel at H = 1 lay 0.8 R_c at once, and the next touchdown failed).

        A heel lying nearly flat on the belt rolls on in a rapid sequence of small rolls (the
        point contact of the model stands for a contact line that runs along the heel);
        laying longer pieces while the sequence lasts keeps the number of events, and of
        restarts, bounded. The length goes back to ``roll_window`` after a pause.
        """
        last, scale = getattr(self, "_last_roll", (-np.inf, 1.0))
        scale = min(2.0 * scale, 4.0) if t - last < 0.02 * self.Tc else 1.0
        if commit:
            self._last_roll = (t, scale)
        return self.opt.roll_window * self.Rc * scale

    def _switch(self, t: float, vals, mode: str, record: bool = True) -> None:
        """Change the contact mode at t (no cut) and restart TS from the state there."""
        self.set_mode(mode)
        if record:
            self.events.append(BeltEvent("stick" if mode == "stuck" else "unstick", t, float(vals[0, self.i["L"]]),
                                         float(vals[0, self.i["L"]]), 0.0, 0.0, 0.0))
        self.bvp.set_nodal(vals)
        self.t = t
        self.integ.restart(t, self.bvp.u.x.array.copy(), max(1e-3 * self.Tc, 0.1 * self.integ.dt))
        self._newton_scales()

    def set_mode(self, mode: str) -> None:
        """The contact mode: ``laying`` (z(L) = 0; material passes the contact) or ``stuck``."""
        if mode not in ("laying", "stuck"):
            raise ValueError(f"contact mode must be 'laying' or 'stuck', got {mode!r}")
        self.mode = mode
        self.qs.c.stuck.value = 0.0 if mode == "laying" else 1.0

    def _cut(self, t: float, vals: np.ndarray, sigma_cut: float, kind: str) -> None:
        """Lay the thread below sigma_cut, remap the rest onto the mesh, restart TS at t."""
        i, P = self.i, self.P
        L = vals[0, i["L"]]
        V_before = self.hanging_volume(vals)
        # the laid piece, from the old contact back up to the new one (laying order)
        s_piece = np.linspace(1.0, sigma_cut, 41)
        piece = P(vals, s_piece)
        A_piece = self.area(piece)
        for k in range(1, len(s_piece)):
            self.trace["t_laid"].append(t)
            self.trace["x"].append(piece[k, i["x0"]] - self.belt_position(t))
            self.trace["y"].append(piece[k, i["x1"]])
            self.trace["a"].append(float(np.sqrt(A_piece[k] / np.pi)))
            self.trace["event"].append(1.0)
        vol = float(L * P.integral(self.area(vals)[:, None], sigma_cut, 1.0)[0])
        new = P(vals, self.bvp.sigma * sigma_cut)
        new[:, i["L"]] = L * sigma_cut
        if kind == "roll":
            self._press(new)
        self._consistent_shape(new)
        V_after = self.hanging_volume(new)
        L_after = float(new[0, i["L"]])
        # likewise the laid length: hanging plus laid length is continuous across the event
        new[:, i["Ll"]] = vals[0, i["Ll"]] + (L - L_after)
        # the belt receives exactly what the hanging thread lost (volume conserved by
        # construction); the piece's own integral differs from it by the remap error
        # (interpolation onto the shorter thread, the press), which is reported
        new[:, i["Vl"]] = vals[0, i["Vl"]] + (V_before - V_after) / self.Q
        self.max_remap_error = max(self.max_remap_error, abs(vol - (V_before - V_after)) / max(abs(vol), 1e-300))
        self.events.append(BeltEvent(kind, t, L_after, L, L - L_after, vol, V_before - V_after))
        self.bvp.set_nodal(new)
        # after a touchdown the new contact is a material point stuck on the belt until its
        # vertical curvature (positive at a touchdown) has relaxed to zero; after a roll the
        # pressed contact lays at once
        self.set_mode("stuck" if kind == "touchdown" else "laying")
        self._hold_stuck = False
        self.t = t
        self.integ.restart(t, self.bvp.u.x.array.copy(), max(1e-3 * self.Tc, 0.1 * self.integ.dt))
        self._newton_scales()

    def _consistent_shape(self, vals: np.ndarray) -> None:
        r"""Make a remapped state satisfy the collocation constraint :math:`x' = L d` exactly.

        :math:`x' = Ld` ties differential unknowns to each other; a state interpolated onto a
        new mesh (after a cut) satisfies it only to the interpolation error, and the DAE
        would then need an impulsive correction (measured: the tangent jumping by 3e-5 in a
        step of 1e-10). The centreline is therefore rebuilt from the tangent with the
        discrete antiderivative of the collocation (:meth:`NodalInterpolant.collocation_integral`),
        and L rescaled so that the contact is on the belt, :math:`z(L) = 0`.
        """
        i = self.i
        cols = [i["d0"], i["d1"], i["d2"]]
        I = self.P.collocation_integral(vals[:, cols])
        x0 = vals[0, [i["x0"], i["x1"], i["x2"]]]
        L = -x0[2] / I[-1, 2]
        vals[:, [i["x0"], i["x1"], i["x2"]]] = x0[None, :] + L * I
        vals[:, i["L"]] = L

    def _press(self, vals: np.ndarray) -> None:
        r"""Make the new contact of a roll consistent with a laying contact.

        A laying glued contact has :math:`z = z' = z'' = 0` at :math:`s = L` (the last because
        :math:`\omega(L) = 0` makes :math:`d'(L)` horizontal). The height near the contact is
        corrected by :math:`-(z_c + z'_c(s - L) + \tfrac12 z''_c(s - L)^2)\varphi(s)` with the
        quintic :math:`\varphi = 10u^3 - 15u^4 + 6u^5`, :math:`u = (s - L + \ell_w)/\ell_w`,
        rising from 0 to 1 with vanishing first and second derivatives at both ends. The
        heights corrected are of order :math:`z^{(3)}\ell_w^3` (the heel is nearly flat
        there), the tangent keeps unit length to second order in the slope corrected, and
        the correction makes :math:`z^{(3)}(L)` more negative (the heel more admissible).
        """
        i = self.i
        L = vals[0, i["L"]]
        sig = self.bvp.sigma
        # over the roll window, but at least the last three cells, so that the quintic is
        # resolved by the elements (it is not in their space)
        a = min(max(1.0 - self.opt.roll_window * self.Rc / L, 0.5), float(self.P.bounds[-4]))
        ell = (1.0 - a) * L
        u = np.clip((sig - a) / (1.0 - a), 0.0, 1.0)
        phi = u**3 * (10.0 - 15.0 * u + 6.0 * u * u)
        dphi = 30.0 * u * u * (1.0 - u) ** 2 / ell                 # d phi / ds
        zc = float(vals[-1, i["x2"]])
        z1 = float(vals[-1, i["d2"]])
        z2 = float(self._end_slope(vals[:, [i["d2"]]])[0, 0] / L)
        ds = L * (sig - 1.0)
        quad = zc + z1 * ds + 0.5 * z2 * ds**2
        dquad = z1 + z2 * ds
        vals[:, i["x2"]] -= quad * phi
        vals[:, i["d2"]] -= dquad * phi + quad * dphi

    def _record_step(self, vals: np.ndarray, first: bool = False) -> None:
        i = self.i
        rates = self.bvp.to_nodal(self.rod.ut.x.array)[0] if not first else None
        cs = self.contact_state(vals, rates)
        c = self.contact
        if c["t"]:
            self._section(c, cs)
        c["t"].append(self.t)
        for k, v in cs.items():
            c[k].append(v)
        self.trace["t_laid"].append(self.t)
        self.trace["x"].append(cs["x"] - self.belt_position(self.t))
        self.trace["y"].append(cs["y"])
        self.trace["a"].append(float(np.sqrt(self.Q / (np.pi * cs["U_contact"] if cs["U_contact"] > 0 else np.inf))))
        self.trace["event"].append(0.0)
        # checks: volume, power, penetration
        hang = self.hanging_volume(vals)
        laid = (vals[0, i["Vl"]] - self.laid0) * self.Q
        fed = self.Q * (self.t - self.t0)
        if fed > 0:
            self.max_mass_error = max(self.max_mass_error, abs(fed - (hang - self.hanging0) - laid) / fed)
        if not first:
            pb = self.rod.power_balance()
            self.max_power_error = max(self.max_power_error, pb["relative_error"])
        zmin = self.lowest(vals, window=False)[0]
        self.max_penetration = max(self.max_penetration, -zmin)
        # the time average of a(z) over the measured periods
        if self.periodic_at is not None:
            self._accumulate(vals)
        if self.t >= self._next_snapshot - 1e-12:
            self.snapshots.append((self.t, vals.copy()))
            self._next_snapshot = self.t + self.Tc / self.opt.snapshots_per_period

    def _accumulate(self, vals):
        i = self.i
        z = vals[:, i["x2"]]
        A = self.area(vals)
        zg = np.linspace(0.05 * self.thread.H, 0.95 * self.thread.H, 60)
        o = np.argsort(z)
        a = np.interp(zg, z[o], np.sqrt(A[o] / np.pi))
        dt = self.contact["t"][-1] - self.contact["t"][-2] if len(self.contact["t"]) > 1 else 0.0
        if self._acc["z"] is None:
            self._acc = {"z": zg, "sum": np.zeros_like(zg), "w": 0.0}
        self._acc["sum"] += dt * a
        self._acc["w"] += dt

    # -- the pattern -------------------------------------------------------------------------------------
    def _section(self, c: dict, cs: dict) -> None:
        """Poincare crossings (y upward through the section line), located on the dense output.

        The section line y = const is the mean of y over the coiling period that follows the
        belt's ramp (and at least one period after the start); a return map needs a fixed
        line, so it is moved (to the mean over the last two periods, the crossings forgotten)
        only when the orbit has not crossed it for 3 T_c (checked every quarter period).
        """
        import bisect

        t_last, y_last = c["t"][-1], c["y"][-1]
        self._ycum.append(self._ycum[-1] + 0.5 * (y_last + cs["y"]) * (self.t - t_last))
        if self.t >= self._next_section_check:
            self._next_section_check = self.t + 0.25 * self.Tc
            # the first line: the mean of y over the coiling period after the ramp (and at
            # least one period after the start); later lines over the last two periods
            settle = self.t0 + max(self.ramp[0] + self.ramp[1] - self.t0, self.Tc)
            span = min(self.Tc if self.section is None else 2 * self.Tc, self.t - settle)
            last = self.crossings[-1][0] if self.crossings else self._section_set
            stale = self.section is not None and last < self.t - 3 * self.Tc
            if span >= (self.Tc if self.section is None else 2 * self.Tc) - 1e-12 and (self.section is None or stale):
                k = bisect.bisect_left(c["t"], self.t - span)
                self.section = (self._ycum[-1] - self._ycum[k]) / (self.t - c["t"][k])
                self._section_set = self.t
                self.crossings = []
        if self.section is None:
            return
        self._yrange = [min(self._yrange[0], cs["y"]), max(self._yrange[1], cs["y"])]
        y0, y1 = y_last - self.section, cs["y"] - self.section
        if not (y0 < 0.0 <= y1):
            return
        integ, dof = self.integ, self._contact_dof
        a, b = t_last, self.t
        fa, fb = y0, y1
        m, ym = b, None
        for _ in range(60):
            m = b - fb * (b - a) / (fb - fa) if fb != fa else 0.5 * (a + b)
            ym = integ.interpolate(m)
            fm = ym[dof["x1"]] - self.section
            if abs(fm) < 1e-13 * self.Rc or b - a < 1e-13 * self.Tc:
                break
            if fm < 0:
                a, fa = m, fm
            else:
                b, fb = m, fm
        th = float(np.arctan2(-ym[dof["d1"]], -ym[dof["d0"]]))
        # (t, x, theta, the lateral range of y over the orbit since the previous crossing)
        self.crossings.append((m, float(ym[dof["x0"]]), th, float(self._yrange[1] - self._yrange[0])))
        self._yrange = [cs["y"], cs["y"]]

    def _pattern_done(self):
        """(pattern, reason) once measured; None to go on.

        Periodic: the section state (x, theta) returns within ``return_tol`` times
        min(1, w) after k crossings, twice in a row, w the lateral range of the orbit over
        those k crossings in R_c (relative to the orbit's size, so that a small orbit
        spiralling onto the straight thread is not mistaken for a periodic one), and the
        orbit is not vanishingly small (w > 10 ``straight_tol``). Straight: the contact
        has stopped moving (lateral range below ``straight_tol`` over a coiling period), or
        the orbit shrinks geometrically (the same factor per crossing, to 1 %, for six
        crossings, below 0.1 R_c): it is decaying onto the straight thread at that rate.
        """
        opt = self.opt
        c = self.contact
        if self.periodic_at is None:
            t_ramp = self.ramp[0] + self.ramp[1]
            cr = [x for x in self.crossings if x[0] > t_ramp]
            n = len(cr)
            for k in range(1, min(opt.max_crossings, (n - 1) // 2) + 1):
                w = max(x[3] for x in cr[-k:]) / self.Rc
                if w < 10 * opt.straight_tol:
                    break
                rel = min(1.0, w)
                d1 = _return_distance(cr[-1], cr[-1 - k], self.Rc)
                d2 = _return_distance(cr[-2], cr[-2 - k], self.Rc)
                self.best_return = min(self.best_return, max(d1, d2) / rel)
                if max(d1, d2) < opt.return_tol * rel:
                    # the smallest period: a divisor of k whose returns are within a few
                    # tolerances (the noise of the return map is that of the integration)
                    for j in range(1, k):
                        if k % j == 0 and all(_return_distance(cr[-1 - m], cr[-1 - m - j], self.Rc)
                                              < 5 * opt.return_tol * rel for m in range(k)):
                            k = j
                            break
                    d1 = _return_distance(cr[-1], cr[-1 - k], self.Rc)
                    d2 = _return_distance(cr[-2], cr[-2 - k], self.Rc)
                    self.k_period = k
                    self.period = cr[-1][0] - cr[-1 - k][0]
                    self.periodic_at = self.t
                    self.return_distance = max(d1, d2) / rel
                    self._acc = {"z": None}
                    return None
            if n >= 7:
                w = np.array([x[3] for x in cr[-7:]])
                ratio = w[1:] / np.maximum(w[:-1], 1e-300)
                if w[-1] < 0.1 * self.Rc and np.all(ratio < 0.97) and np.ptp(ratio) < 0.01 * np.mean(ratio):
                    dt = (cr[-1][0] - cr[-7][0]) / 6
                    self.decay_rate = float(np.log(np.mean(ratio)) / dt)
                    self.period = np.nan
                    self.return_distance = float(w[-1] / self.Rc)
                    return "straight", (f"decaying onto the straight thread: the orbit shrinks by {np.mean(ratio):.4f} "
                                        f"per crossing (rate {self.decay_rate:.4g}), lateral range "
                                        f"{w[-1] / self.Rc:.2e} R_c now")
            # the straight pattern: no orbit, a contact that has stopped moving (checked once a period)
            if self.t - self.t0 > 3 * self.Tc and self.t >= self._next_straight_check and self.t > t_ramp:
                import bisect
                self._next_straight_check = self.t + self.Tc
                k = bisect.bisect_left(c["t"], self.t - self.Tc)
                xs, ys = c["x"][k:], c["y"][k:]
                lat = max(max(xs) - min(xs), max(ys) - min(ys)) / self.Rc
                # crossings of an orbit far smaller than the tolerance are noise around the line
                live = [x for x in self.crossings if x[0] > self.t - 2 * self.Tc
                        and x[3] > 10 * opt.straight_tol * self.Rc]
                if len(xs) >= 10 and lat < opt.straight_tol and not live:
                    self.period = np.nan
                    self.return_distance = lat
                    return "straight", f"the contact stopped moving (lateral range {lat:.1e} R_c over a coiling period)"
            return None
        if self.t >= self.periodic_at + opt.measure_periods * self.period:
            return "periodic", ""
        return None

    def _finish(self, pattern: str, reason: str, wall: float) -> BeltRun:
        sig = {}
        periodic = pattern == "periodic"
        if periodic:
            # the period, averaged over the measured periods (crossing times on the dense output)
            k, cr = self.k_period, self.crossings
            n = max(1, min(self.n_measured, (len(cr) - 1) // max(k, 1)))
            if k >= 1 and len(cr) > n * k:
                self.period = (cr[-1][0] - cr[-1 - n * k][0]) / n
            name, sig = self.classify()
            if name in BELT_PATTERNS:
                pattern = name
            else:
                pattern, reason = "other", f"the geometrical model's classifier names it {name!r}"
        st = self.integ.stats
        ret = float(getattr(self, "return_distance", self.best_return))
        return BeltRun(pattern=pattern, periodic=periodic or pattern == "straight", reason=reason,
                       period=float(self.period), return_distance=ret,
                       signature=sig, t=self.t, steps=st.steps, rejected_steps=st.rejected,
                       touchdowns=sum(e.kind == "touchdown" for e in self.events),
                       rolls=sum(e.kind == "roll" for e in self.events),
                       sticks=sum(e.kind == "stick" for e in self.events), mass_balance=self.max_mass_error,
                       power_balance=self.max_power_error, max_penetration=self.max_penetration,
                       wall_time_s=wall, stats=st.as_dict(),
                       measure_from=float(self.periodic_at) if self.periodic_at is not None else np.nan)

    @property
    def n_measured(self) -> int:
        """The number of periods the pattern is measured on."""
        return getattr(self, "_n_measured", self.opt.measure_periods)

    def measured(self) -> dict:
        """The contact series over the measured periods (the last ``measure_periods`` periods)."""
        c = {k: np.asarray(v) for k, v in self.contact.items()}
        t0 = self.t - self.n_measured * self.period if np.isfinite(self.period) else self.t - self.Tc
        # from the last sample at or before t0, so that interpolation covers the whole window
        k = max(int(np.searchsorted(c["t"], t0 - 1e-12, side="right")) - 1, 0)
        return {k_: v[k:] for k_, v in c.items()}

    def classify(self) -> tuple[str, dict]:
        """The geometrical model's name of the measured orbit and its signature."""
        from solver.gm import patterns

        m = self.measured()
        T = self.period
        n_per = self.n_measured
        n = 400
        tt = m["t"][-1] - T * n_per + np.linspace(0.0, n_per * T, n_per * n + 1)
        th = np.unwrap(m["theta"])
        traj = np.column_stack([np.interp(tt, m["t"], m["x"]) / self.Rc, np.interp(tt, m["t"], m["y"]) / self.Rc,
                                np.interp(tt, m["t"], th)])
        # mirror symmetry with a half-period shift: (x, y, theta)(t + T/2) = (x, -y, -theta) (mod 2 pi)
        m_len = min(n + 1, len(traj) - n // 2)
        half = traj[n // 2: n // 2 + m_len]
        base = traj[:m_len]
        dth = (half[:, 2] + base[:, 2] + np.pi) % (2 * np.pi) - np.pi
        sym_err = max(np.max(np.abs(half[:, 0] - base[:, 0])), np.max(np.abs(half[:, 1] + base[:, 1])),
                      np.max(np.abs(dth)))
        symmetric = bool(sym_err < 20 * self.opt.return_tol)
        s = (tt - tt[0]) * self.Uc / self.Rc
        v = self.V / self.Uc
        sig = patterns.signature(s, traj, v, T * self.Uc / self.Rc, symmetric, n_per)
        d = sig.as_dict()
        d["symmetry_error"] = float(sym_err)
        return patterns.classify(sig, v), d

    # -- checkpoints ----------------------------------------------------------------------------------------
    #: scalar state of a run saved in a checkpoint besides the arrays (restored as floats)
    _CK_SCALARS = ("t", "t0", "hanging0", "laid0", "max_mass_error", "max_power_error", "max_penetration",
                   "max_remap_error", "last_roll_t", "roll_scale",
                   "best_return", "_next_snapshot", "section_value", "_section_set", "_next_section_check",
                   "_next_straight_check", "periodic_at_value", "period", "k_period", "return_distance_value",
                   "V")

    def checkpoint(self) -> dict:
        """Everything needed to continue the run exactly (numpy arrays and scalars).

        The TS history is not saved: a resumed run restarts BDF at order 1 from the state
        (its steps differ from an uninterrupted run's by the integration tolerance).
        """
        self.section_value = np.nan if self.section is None else float(self.section)
        self.periodic_at_value = np.nan if self.periodic_at is None else float(self.periodic_at)
        self.return_distance_value = float(getattr(self, "return_distance", np.nan))
        self.last_roll_t, self.roll_scale = getattr(self, "_last_roll", (-1e300, 1.0))
        ck = {k: float(getattr(self, k)) for k in self._CK_SCALARS}
        ck.update(y=self.integ.y.getArray().copy(), dt=self.integ.dt, mode=np.array(self.mode),
                  hold_stuck=float(self._hold_stuck), ramp=np.array(self.ramp, dtype=float),
                  stats=np.array([self.integ.stats.steps, self.integ.stats.rejected]),
                  crossings=np.array(self.crossings, dtype=float).reshape(-1, 4), ycum=np.array(self._ycum),
                  yrange=np.array(self._yrange))
        for k, v in self.contact.items():
            ck[f"contact_{k}"] = np.asarray(v)
        for k, v in self.trace.items():
            ck[f"trace_{k}"] = np.asarray(v)
        ck["events"] = np.array([[EVENT_KINDS.index(e.kind), e.t, e.s, e.L_before, e.laid_length,
                                  e.laid_volume, e.hanging_volume_change] for e in self.events]).reshape(-1, 7)
        ck["snapshot_t"] = np.array([s[0] for s in self.snapshots])
        ck["snapshot_vals"] = np.array([s[1] for s in self.snapshots]) if self.snapshots else np.zeros((0,))
        if self._acc["z"] is not None:
            ck["acc_z"], ck["acc_sum"], ck["acc_w"] = self._acc["z"], self._acc["sum"], self._acc["w"]
        return ck

    def start_checkpoint(self, ck) -> None:
        """Continue an interrupted run from :meth:`checkpoint` data (TS restarts at order 1)."""
        if abs(float(ck["V"]) - self.V) > 1e-12 * max(1.0, abs(self.V)):
            raise ValueError(f"the checkpoint is of a run at V = {float(ck['V'])}, not {self.V}")
        self._reset_records()
        for k in self._CK_SCALARS:
            setattr(self, k, float(ck[k]))
        self.k_period = int(self.k_period)
        self._last_roll = (self.last_roll_t, self.roll_scale)
        self.section = None if np.isnan(self.section_value) else self.section_value
        self.periodic_at = None if np.isnan(self.periodic_at_value) else self.periodic_at_value
        if np.isnan(self.return_distance_value):
            del self.return_distance_value
        else:
            self.return_distance = self.return_distance_value
        self.ramp = tuple(float(v) for v in np.asarray(ck["ramp"]))
        self.crossings = [tuple(map(float, r)) for r in np.asarray(ck["crossings"]).reshape(-1, 4)]
        self._yrange = [float(v) for v in np.asarray(ck["yrange"])]
        self._ycum = list(np.asarray(ck["ycum"], dtype=float))
        for k in self.contact:
            self.contact[k] = list(np.asarray(ck[f"contact_{k}"]))
        for k in self.trace:
            self.trace[k] = list(np.asarray(ck[f"trace_{k}"]))
        for row in np.asarray(ck["events"]).reshape(-1, 7):
            self.events.append(BeltEvent(EVENT_KINDS[int(row[0])], *map(float, row[1:])))
        vals = np.asarray(ck["snapshot_vals"])
        self.snapshots = [(float(t), vals[j]) for j, t in enumerate(np.asarray(ck["snapshot_t"]))]
        if "acc_z" in ck:
            self._acc = {"z": np.asarray(ck["acc_z"]), "sum": np.asarray(ck["acc_sum"]).copy(),
                         "w": float(ck["acc_w"])}
        self.set_mode(str(ck["mode"]))
        self._hold_stuck = bool(float(ck["hold_stuck"]))
        y = np.asarray(ck["y"])
        self.bvp.u.x.array[:] = y
        self.integ.restart(self.t, y, float(ck["dt"]))
        self._newton_scales()
        self.integ.stats.steps, self.integ.stats.rejected = (int(v) for v in np.asarray(ck["stats"]))
        # the last recorded contact point is the state itself: drop it (run() records it again)
        for k in self.contact:
            self.contact[k].pop()
        self._ycum.pop()

    def start_state(self, ck, ramp: float = 1.0, perturbation: float = 0.0) -> None:
        """Start a new run (new records) from the final state of another run, e.g. at another V.

        The belt speed goes from that run's V to this one's over ``ramp`` coiling periods
        (the glued contact forbids a jump). The state keeps its contact mode; with
        ``perturbation`` (in R_c) it is kicked as a fresh start is (see :meth:`_perturb`),
        so that a state left on an unstable steady thread does not stay there forever.
        """
        self._reset_records()
        y = np.asarray(ck["y"])
        if y.size != self.bvp.ndofs:
            raise ValueError(f"the state has {y.size} unknowns, this mesh {self.bvp.ndofs}: another mesh")
        self.t = self.t0 = float(ck["t"])
        self.ramp = (self.t, ramp * self.Tc if abs(float(ck["V"]) - self.V) > 0 else 0.0, float(ck["V"]))
        self.set_mode(str(ck["mode"]))
        self._hold_stuck = bool(float(ck["hold_stuck"]))
        self.bvp.u.x.array[:] = y
        if perturbation and self.mode == "laying":
            self._perturb(perturbation)
            y = self.bvp.u.x.array.copy()
        vals = self._nodal()
        self.hanging0 = self.hanging_volume(vals)
        self.laid0 = float(vals[0, self.i["Vl"]])
        self._next_snapshot = self.t
        self.integ.restart(self.t, y, max(1e-3 * self.Tc, min(float(ck["dt"]), 0.01 * self.Tc)))
        self._newton_scales()


def _return_distance(a, b, R_c: float) -> float:
    """Distance between two section crossings (t, x, theta): x in R_c, theta mod 2 pi."""
    dth = (a[2] - b[2] + np.pi) % (2 * np.pi) - np.pi
    return max(abs(a[1] - b[1]) / R_c, abs(dth))
