r"""The thread laid on a moving belt, followed in time: the scene and its time loop.

:class:`BeltSimulation` composes the quasi-static rod (:mod:`solver.rod.quasistatic`, lab
frame, inertia off, the area form of mass, the laid volume and length as two counters),
PETSc TS (:class:`solver.numerics.timestepping.TSIntegrator`, BDF with local error control
on the differential unknowns), the contact model (:class:`~.contact.GluedContact`), and
two observers (:class:`~.observers.Recorder`, :class:`~.observers.PatternDetector`). Its
loop, for every step:

1. TS takes a step (rejecting and retrying smaller attempts itself);
2. the new state is checked: no point below the belt by more than ``penetration_tol`` R_c
   that an event does not explain, a positive section and speed everywhere, a unit
   tangent to ``tangent_tol``; an unphysical state is rejected and the step retried from
   the last accepted state with a quarter of it;
3. the contact's event functions are compared with the previous step's; the earliest
   crossing is located on TS's dense output and acted on (a cut, a mode switch), and the
   run restarts from the changed state with a consistent initialisation (a damped Newton
   solve of a tiny backward-Euler step, so that the algebraic unknowns, forces, moments,
   rates, are made consistent with the new contact before BDF takes over);
4. the observers record the step; a checkpoint is written every ``checkpoint_every``.

A step that cannot be taken (Newton failing at every step size TS tries) is retried from
the last accepted state with a consistent initialisation and a smaller step; after
``max_retries`` consecutive failures the run stops: its outcome is ``failed`` with TS's and
Newton's reason, and everything recorded up to then is kept.
"""
from __future__ import annotations

import logging
import math
import time

import numpy as np

from solver.errors import SolveError
from solver.rod.scenes.belt.contact import GluedContact
from solver.rod.scenes.belt.geometry import ThreadGeometry
from solver.rod.scenes.belt.observers import PatternDetector, Recorder
from solver.rod.scenes.belt.options import BELT_PATTERNS, BeltEvent, BeltOptions, BeltRun

log = logging.getLogger(__name__)


class BeltSpeed:
    """The belt's speed in time: a C2 smoothstep from V0 to V over ``tau`` from ``t_start``, then V."""

    def __init__(self, V: float):
        self.V = float(V)
        self.set_ramp(0.0, 0.0, self.V, 0.0)

    def set_ramp(self, t_start: float, tau: float, V0: float, t0: float) -> None:
        """Ramp from V0 at t_start over tau; positions counted from t0."""
        self.t_start, self.tau, self.V0, self.t0 = float(t_start), float(tau), float(V0), float(t0)

    @property
    def ramp_end(self) -> float:
        """When the belt reaches its speed."""
        return self.t_start + self.tau

    def speed(self, t: float) -> float:
        """The belt speed at t."""
        if self.tau <= 0.0 or t >= self.t_start + self.tau:
            return self.V
        x = max(0.0, (t - self.t_start) / self.tau)
        return self.V0 + (self.V - self.V0) * x**3 * (10.0 - 15.0 * x + 6.0 * x**2)

    def position(self, t: float) -> float:
        """How far the belt has moved since t0 (the integral of its speed)."""
        if self.tau <= 0.0:
            return self.V * (t - self.t0)
        x = min(max(0.0, (t - self.t_start) / self.tau), 1.0)
        F = x**4 * (2.5 - 3.0 * x + x**2)               # the integral of the smoothstep, F(1) = 1/2
        return self.V0 * (t - self.t0) + (self.V - self.V0) * (self.tau * F + max(0.0, t - self.t_start - self.tau))

    def state(self) -> np.ndarray:
        """For a checkpoint."""
        return np.array([self.t_start, self.tau, self.V0, self.t0, self.V])


class BeltSimulation:
    r"""The quasi-static thread fed at the nozzle and laid on a belt moving at ``V e_x``.

    Args:
        thread: the thread (gravity, stretching, bending, twist; surface tension allowed).
        disc: mesh and element.
        V: belt speed.
        coil: steady coiling of the same thread (a :class:`~solver.rod.scenes.steady.SteadyResult`):
            its Omega_c, R_c, U_c set the scales and the pattern names.
        options: :class:`~solver.rod.scenes.belt.options.BeltOptions`.
        petsc_options: PETSc options for TS/SNES (e.g. ``{"ts_bdf_order": 3}``).
    """

    def __init__(self, thread, disc, V: float, coil, options: BeltOptions | None = None, petsc_options=None):
        from solver.numerics.timestepping import TSIntegrator
        from solver.rod.quasistatic import QuasiStaticRod

        self.opt = opt = options or BeltOptions()
        self.V = float(V)
        self.thread = thread
        self.Om, self.R_c, self.U_c = float(coil.Omega_c), float(coil.R_c), float(coil.U_c)
        self.T_c = 2 * math.pi / self.Om
        self.Q = thread.Q
        self.qs = QuasiStaticRod(thread, disc, V, laid=True, mass="area")
        b = self.bvp = self.qs.bvp
        self.rod = self.qs.rod
        self.i = b.index
        self.geom = ThreadGeometry(b.sigma, disc.degree, b.index, thread.Q / thread.U0)
        self.contact = GluedContact(self.qs, self.geom, (self.R_c, self.U_c), thread.Q, opt, thread.U0)
        self.recorder = Recorder(opt.snapshots_per_period)
        self.detector = PatternDetector(opt, (self.R_c, self.T_c, self.U_c))
        self.belt = BeltSpeed(self.V)
        self.events: list[BeltEvent] = []
        # error control on the differential unknowns only (the algebraic ones: huge atol)
        scales = {nm: 1e10 for nm in b.names}
        for k in range(3):
            scales[f"x{k}"] = self.R_c
            scales[f"d{k}"] = 1.0
        scales.update(A=thread.U0 / self.U_c, L=self.R_c, Vl=self.T_c, Ll=self.R_c)
        atol = np.tile([opt.tol * s if s < 1e9 else 1e10 for s in (scales[nm] for nm in b.names)], b.ndofs // b.n)
        self.integ = TSIntegrator(self.qs.F, b.u, self.rod.ut, b.bcs, rtol=opt.tol, atol=atol, order=opt.order,
                                  dt0=1e-3 * self.T_c, newton_atol=1e-3 * opt.tol, dt_max=opt.max_step * self.T_c,
                                  petsc_options=petsc_options, at_time=self._at_time)
        order = np.argsort(b.V.tabulate_dof_coordinates()[:, 0], kind="stable")
        last = int(order[-1])
        #: the dofs of the contact node (sigma = 1), for cheap access to the dense output
        self.contact_dof = {nm: last * b.n + j for nm, j in b.index.items()}
        self.t = self.t0 = 0.0
        self.retries = 0
        self._init = None

    def _at_time(self, t: float) -> None:
        self.qs.set_V(self.belt.speed(t))

    # -- state access ------------------------------------------------------------------------------
    def nodal(self, y=None) -> np.ndarray:
        """The nodal table of the current state (or of a dof vector)."""
        return self.bvp.values() if y is None else self.bvp.to_nodal(y)

    def rates(self) -> np.ndarray:
        """The nodal table of the rates of the last accepted step."""
        return self.bvp.to_nodal(self.rod.ut.x.array)

    @property
    def mode(self) -> str:
        """The contact mode."""
        return self.contact.mode

    # -- starts --------------------------------------------------------------------------------------
    def _load(self, table16L: np.ndarray, sigma: np.ndarray, perturbation: float) -> None:
        """Load (x, d, U, N, M, w, L) nodal columns (section of the flux Q, nothing laid); perturb; restart."""
        b = self.bvp
        m = len(sigma)
        tab = np.column_stack([table16L, 1.0 / table16L[:, self.i["U"]], np.zeros((m, 2))])   # A_hat, Vl, Ll
        b.set_values(sigma, tab)
        vals = self.nodal()
        if perturbation:
            self._perturb(vals, perturbation)
        self.t = self.t0 = 0.0
        self._new_records(vals)
        self.contact.h = 0.0
        self.contact.set_mode("laying")
        self._restart(0.0, vals, consistent=None)

    def _new_records(self, vals) -> None:
        self.recorder.reset(self.t0)
        self.detector.reset(self.t0)
        self.events = []
        self.retries = 0
        self.recorder.start(self, vals)

    def start_coiling(self, coil_problem, perturbation: float = 1e-3, ramp: float = 2.0) -> None:
        """Start from the steady coil (its lab-frame shape and rates at t = 0), perturbed.

        The belt is started from rest over ``ramp`` coiling periods (a smooth C2 ramp): the
        glued contact forbids a jump of the belt speed.
        """
        self.belt.set_ramp(0.0, ramp * self.T_c, 0.0, 0.0)
        vals = coil_problem.bvp.values()
        names = coil_problem.bvp.names
        cols = [vals[:, names.index(nm)] for nm in self.bvp.names[:16]] + [vals[:, names.index("L")]]
        self._load(np.column_stack(cols), coil_problem.bvp.sigma, perturbation)

    def start_dragged(self, dragged, perturbation: float = 1e-3) -> None:
        """Start from the steady dragged thread at this belt speed, perturbed out of plane."""
        self.belt.set_ramp(0.0, 0.0, self.V, 0.0)
        self._load(dragged.bvp.values(), dragged.bvp.sigma, perturbation)

    def _perturb(self, vals: np.ndarray, amplitude: float) -> None:
        r"""A smooth generic perturbation of the shape that keeps the contact consistent.

        The tangent is turned about the vertical by the angle :math:`\epsilon\sigma^2`,
        :math:`\delta d = \epsilon\sigma^2\, e_z\times d` (unit to first order), and the
        centreline integrated from it, so that :math:`x' = Ld` still holds. Heights and
        vertical slopes do not change: the contact stays on the belt, tangent to it, with
        the vertical curvature it had; only the contact's horizontal position moves, by
        about ``amplitude`` :math:`R_c`.
        """
        i, geom = self.i, self.geom
        L = vals[0, i["L"]]
        d = vals[:, geom.d_cols]
        turn = np.cross(np.array([0.0, 0.0, 1.0])[None, :], d)
        eps = 3.0 * amplitude * self.R_c / L
        dd = eps * (self.bvp.sigma**2)[:, None] * turn
        vals[:, geom.d_cols] += dd
        vals[:, geom.x_cols] += L * geom.P.collocation_integral(dd)

    def start_state(self, ck, ramp: float = 1.0, perturbation: float = 0.0) -> None:
        """Start a new run (new records) from the final state of another run, e.g. at another V.

        The belt speed goes from that run's V to this one's over ``ramp`` coiling periods.
        The state keeps its contact mode; with ``perturbation`` (in R_c) a laying contact is
        kicked as a fresh start is, so that a state left on an unstable steady thread does not
        stay there forever.
        """
        y = np.asarray(ck["y"])
        if y.size != self.bvp.ndofs:
            raise ValueError(f"the state has {y.size} unknowns, this mesh {self.bvp.ndofs}: another mesh")
        t = float(ck["t"])
        V_prev = float(np.asarray(ck["belt"])[4])
        self.t = self.t0 = t
        self.belt.set_ramp(t, ramp * self.T_c if abs(V_prev - self.V) > 0 else 0.0, V_prev, t)
        self.contact.restore(ck)
        vals = self.nodal(y)
        if perturbation and self.contact.mode == "laying":
            self._perturb(vals, perturbation)
        self._new_records(vals)
        self._restart(t, vals, dt=max(1e-3 * self.T_c, min(float(ck["dt"]), 0.01 * self.T_c)), consistent=None)

    # -- restarts ----------------------------------------------------------------------------------
    def _init_solver(self):
        """The damped Newton solve of a backward-Euler step F(y, (y - y0)/h) = 0 (compiled once)."""
        if self._init is None:
            import ufl
            from dolfinx import fem

            from solver.numerics.snes import SNESSolver
            b = self.bvp
            u_old = fem.Function(b.V)
            h = b.constant(1e-4)
            F = ufl.replace(self.qs.F, {self.rod.ut: (b.u - u_old) / h})
            J = ufl.derivative(F, b.u, ufl.TrialFunction(b.V))
            s = SNESSolver(fem.form(F), fem.form(J), b.u, b.bcs,
                           {"snes_linesearch_type": "bt", "snes_max_it": 15}, None)
            self._init = (u_old, h, s)
        return self._init

    #: the backward-Euler steps (in T_c) tried, in order, to start consistently after a change
    #: of the state (a cut: the algebraic unknowns jump) or of the rows (an unstick: the
    #: discrete laying mode's hidden constraint holds only to the discretisation error at the
    #: switch, and a step much shorter than 1e-3 T_c cannot absorb the difference)
    CONSISTENT_STEPS = {"cut": (1e-4, 1e-3, 1e-2), "unstick": (1e-3, 3e-3), "retry": (1e-4, 1e-3, 1e-5)}

    def _restart(self, t: float, vals: np.ndarray, dt: float | None = None, consistent: str | None = "cut",
                 fallback: bool = True) -> bool:
        """Continue from the nodal state ``vals`` at t (BDF restarts at order 1); False when no start is found.

        With ``consistent`` (a key of :attr:`CONSISTENT_STEPS`), the algebraic unknowns are
        first made consistent with the state's shape and contact by a damped Newton solve of
        one backward-Euler step (the first of the listed lengths that converges to a physical
        state); the run then continues from the end of that step. Without, TS starts from the
        state itself. When no listed step works, TS starts from the state itself
        (``fallback``) or nothing is changed and False is returned.
        """
        b = self.bvp
        b.set_nodal(vals)
        self.t = t
        h_used = 0.0
        if consistent:
            u_old, h, s = self._init_solver()
            y0 = b.u.x.array.copy()
            for frac in self.CONSISTENT_STEPS[consistent]:
                hh = frac * self.T_c
                u_old.x.array[:] = y0
                b.u.x.array[:] = y0
                h.value = hh
                self._at_time(t + hh)
                info = s.solve(raise_on_failure=False)
                why = self.unphysical(self.nodal()) if info.converged else ""
                if info.converged and not why:
                    h_used = hh
                    break
                log.debug("t=%.6g consistent start with h = %.2g T_c failed: %s, residual %.3g %s", t, frac,
                          info.reason, info.residual, why)
            else:
                b.u.x.array[:] = y0
                if not fallback:
                    return False
        self.t = t + h_used
        self.integ.restart(self.t, b.u.x.array.copy(), dt or max(min(3.0 * h_used, 1e-2 * self.T_c), 1e-4 * self.T_c))
        self._newton_scales()
        return True

    def _newton_scales(self) -> None:
        """Newton's weights for the algebraic fields: their largest modulus in the current state."""
        vals = self.nodal()
        size = np.max(np.abs(vals), axis=0) + 1e-12
        self.integ.newton_scales(np.tile(size, vals.shape[0]))

    # -- checks ---------------------------------------------------------------------------------------
    def unphysical(self, vals: np.ndarray) -> str:
        """Why a state is not physical ("" when it is): penetration, section, speed, tangent."""
        i, geom = self.i, self.geom
        z, s = geom.lowest_point(vals)
        if self.contact.h - z > self.opt.penetration_tol * self.R_c:
            return f"the thread is {(self.contact.h - z) / self.R_c:.3g} R_c below the belt at s/L = {s:.4g}"
        if np.min(vals[:, i["A"]]) <= 0.0:
            return "a non-positive section"
        if np.min(vals[:, i["U"]]) <= 0.0:
            return "a non-positive axial speed"
        dt = geom.tangent_defect(vals)
        if dt > self.opt.tangent_tol:
            return f"the tangent is off unit length by {dt:.2e}"
        return ""

    # -- the time loop -------------------------------------------------------------------------------
    def run(self, t_max: float, progress=None, checkpoint=None, checkpoint_every: float | None = None) -> BeltRun:
        """Integrate until the pattern is measured, or to ``t_max``; never raises for a failed step.

        Args:
            t_max: the time at which to stop (absolute).
            progress: called with the simulated time after each step.
            checkpoint: called with :meth:`checkpoint` every ``checkpoint_every`` time units.

        Returns:
            the outcome; ``status`` ``failed`` when the run could not go on (the records up
            to the last accepted step are kept).
        """
        wall0 = time.perf_counter()
        opt, integ, contact = self.opt, self.integ, self.contact
        next_ck = self.t + (checkpoint_every or np.inf)
        vals = self.nodal()
        if not self.recorder.contact["t"] or self.recorder.contact["t"][-1] < self.t:
            self._observe(vals, None, checks=False)
        g_prev = contact.indicators(vals, None)
        pattern, reason, status = "not_periodic", "", "not_periodic"
        failures = rejections = 0
        while True:
            if self.t >= t_max - 1e-12 * self.T_c:
                det = self.detector
                if det.periodic_at is not None:
                    det.measured_periods(self.t)
                    pattern, status = "periodic", "ok"
                    reason = (f"measured on {det.n_measured} period(s) only: t = {t_max:.4g} reached "
                              f"{self.t - det.periodic_at:.4g} after the orbit became periodic")
                else:
                    reason = (f"no periodic orbit within t = {t_max:.4g} (best return distance {det.best_return:.2e} "
                              f"of the orbit's size, tolerance {opt.return_tol:.1e})")
                break
            if integ.stats.steps >= opt.max_steps:
                reason = f"stopped after {opt.max_steps} steps"
                break
            t_prev, y_prev = self.t, integ.y.getArray().copy()
            mode_prev = contact.state()
            integ.ts.setMaxTime(t_max)
            try:
                integ.step()
            except SolveError as e:
                failures += 1
                self.retries += 1
                log.debug("t=%.6g step failed (%s), retry %d from a consistent state", t_prev, e, failures)
                if failures > opt.max_retries:
                    pattern = status = "failed"
                    reason = f"at t = {t_prev:.6g}: {e} [{e.reason}]; {failures - 1} retries from a consistent state"
                    break
                contact.restore(mode_prev)
                self._restart(t_prev, self.nodal(y_prev), consistent="retry")
                continue
            failures = 0
            self.t = integ.time
            vals, rates = self.nodal(), self.rates()
            g_new = contact.indicators(vals, rates)
            fired = contact.fired(g_prev, g_new)
            jump = False
            if not fired and "laying" not in g_prev and g_new.get("laying", 0.0) < 0.0:
                # the contact cannot start laying (its laying speed is negative at once): it
                # sticks at the start of the step and waits (disarmed) for its curvature to grow
                contact.set_mode("stuck")
                self.events.append(BeltEvent("stick", t_prev, float(vals[0, self.i["L"]]), float(vals[0, self.i["L"]])))
                self._restart(t_prev, self.nodal(y_prev), consistent=None)
                g_prev = contact.indicators(self.nodal(), None)
                continue
            if fired:
                self._events(fired, t_prev, g_prev, g_new)
                vals, rates, jump = self.nodal(), None, True
                g_new = contact.indicators(vals, None)
            else:
                why = self.unphysical(vals)
                if why:
                    log.debug("t=%.6g step to %.6g rejected: %s", t_prev, self.t, why)
                    rejections += 1
                    self.retries += 1
                    if rejections > opt.max_retries:
                        pattern = status = "failed"
                        reason = f"at t = {self.t:.6g}: an unphysical state that no event explains ({why})"
                        self._restart(t_prev, self.nodal(y_prev), consistent=None)
                        break
                    contact.restore(mode_prev)
                    self._restart(t_prev, self.nodal(y_prev), dt=max(0.25 * (self.t - t_prev), 1e-9 * self.T_c),
                                  consistent=None)
                    continue
                rejections = 0
            self._observe(vals, rates, jump=jump)
            g_prev = g_new
            if progress is not None:
                progress(self.t)
            if checkpoint is not None and self.t >= next_ck:
                checkpoint(self.checkpoint())
                next_ck = self.t + checkpoint_every
            done = self.detector.done(self)
            if done:
                pattern, reason = done
                status = "ok"
                break
        return self._finish(pattern, status, reason, time.perf_counter() - wall0)

    def _observe(self, vals, rates, checks: bool = True, jump: bool = False) -> None:
        cs = self.recorder.step(self, vals, rates, checks=checks)
        self.detector.step(self, cs, jump=jump)

    def _events(self, fired, t0: float, g0: dict, g1: dict) -> None:
        """Locate the earliest of the fired events in (t0, t] and act; then any that the new state fires at once."""
        t1 = self.t
        tol = self.opt.event_tol * max(t1 - t0, 1e-300)
        when = {key: self._locate(key, t0, t1, g0[key], g1[key], tol) for key in fired}
        key = min(when, key=when.get)
        t_star = when[key]
        vals = self.nodal(self.integ.interpolate(t_star))
        cut = False
        for _ in range(20):
            vals, ev, piece = self.contact.apply(key, t_star, vals)
            cut = cut or ev.kind in ("touchdown", "roll")
            log.debug("t=%.6g %s (%s): L %.6g -> %.6g, laid %.3g R_c, press %.2g R_c, mode %s", t_star, ev.kind, key,
                      ev.L_before, ev.s, ev.laid_length / self.R_c, ev.press / self.R_c, self.contact.mode)
            self.events.append(ev)
            self.recorder.event(self, ev, piece)
            g = self.contact.indicators(vals, None)
            if g["touch"] >= 0.0:
                break
            key = "touch"          # the new state touches already: cut again at once
        if ev.kind == "unstick":
            # the laying mode's discrete hidden constraint holds only to the discretisation
            # error at the switch: when no short backward-Euler step reconciles them, the
            # contact stays stuck and the roll zone is laid instead (the contact advances by
            # one cell, as a discrete rod's would by a node)
            if self._restart(t_star, vals, consistent="unstick", fallback=False):
                return
            self.events.pop()
            self.contact.set_mode("stuck")
            s_roll = self.contact.roll_sigma()
            slope = min(float(self.geom.P(vals[:, [self.i["d2"]]], [s_roll])[0, 0]), 0.0)
            vals, ev, piece = self.contact.cut(t_star, vals, s_roll, "roll", slope)
            log.debug("t=%.6g the contact cannot start laying: roll instead, L %.6g -> %.6g", t_star, ev.L_before,
                      ev.s)
            self.events.append(ev)
            self.recorder.event(self, ev, piece)
            cut = True
        # a cut needs the algebraic unknowns made consistent with the new contact; a stick
        # leaves the state consistent
        self._restart(t_star, vals, consistent="cut" if cut else None)

    def _locate(self, key: str, a: float, b: float, fa: float, fb: float, tol: float) -> float:
        """The zero of one event function in (a, b] (Illinois on the dense output); the time just after it."""
        side = 0
        dof = self.contact_dof["L"]
        for _ in range(100):
            c = b - fb * (b - a) / (fb - fa)
            vals = self.nodal(self.integ.interpolate(c))
            Lt = self.integ.rate(c)[dof] if key == "laying" else None
            fc = self.contact.indicator_at(key, vals, Lt)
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
        return b

    # -- the outcome ----------------------------------------------------------------------------------
    def _finish(self, pattern: str, status: str, reason: str, wall: float) -> BeltRun:
        det, rec = self.detector, self.recorder
        sig = {}
        periodic = pattern == "periodic"
        if periodic:
            det.final_period()
            name, sig = det.classify(rec.contact, self.t, self.V)
            if name in BELT_PATTERNS:
                pattern = name
            else:
                pattern, reason = "other", f"the geometrical model's classifier names it {name!r}"
        st = self.integ.stats
        counts = {}
        for e in self.events:
            counts[e.kind] = counts.get(e.kind, 0) + 1
        ret = det.return_distance if det.return_distance is not None else det.best_return
        checks = {"max_tangent_defect": rec.max_tangent_defect, "max_press": rec.max_press,
                  "event_remap_error": rec.max_remap_error}
        return BeltRun(pattern=pattern, status=status, periodic=periodic or pattern == "straight", reason=reason,
                       period=float(det.period), return_distance=float(ret), signature=sig, t=self.t,
                       steps=st.steps, rejected_steps=st.rejected, events=counts,
                       mass_balance=rec.max_mass_error, power_balance=rec.max_power_error,
                       max_penetration=rec.max_penetration, wall_time_s=wall, stats=st.as_dict(),
                       measure_from=float(det.periodic_at) if det.periodic_at is not None else np.nan,
                       retries=self.retries, checks=checks)

    @property
    def n_measured(self) -> int:
        """The number of periods the pattern is measured on."""
        return self.detector.n_measured

    def measured(self) -> dict:
        """The contact series over the measured periods."""
        return self.detector.measured(self.recorder.contact, self.t)

    # -- checkpoints ----------------------------------------------------------------------------------
    def checkpoint(self) -> dict:
        """Everything needed to continue the run (numpy arrays and scalars).

        The TS history is not saved: a resumed run restarts BDF at order 1 from the state
        (its steps differ from an uninterrupted run's by the integration tolerance).
        """
        ck = {"y": self.integ.y.getArray().copy(), "t": self.t, "t0": self.t0, "dt": self.integ.dt,
              "V": self.V, "belt": self.belt.state(), "retries": float(self.retries),
              "stats": np.array([self.integ.stats.steps, self.integ.stats.rejected]),
              "events": np.array([e.row() for e in self.events]).reshape(-1, 8)}
        ck.update(self.contact.state())
        ck.update(self.recorder.state())
        ck.update(self.detector.state())
        return ck

    def start_checkpoint(self, ck) -> None:
        """Continue an interrupted run from :meth:`checkpoint` data (TS restarts at order 1)."""
        if abs(float(ck["V"]) - self.V) > 1e-12 * max(1.0, abs(self.V)):
            raise ValueError(f"the checkpoint is of a run at V = {float(ck['V'])}, not {self.V}")
        self.t, self.t0 = float(ck["t"]), float(ck["t0"])
        bs = np.asarray(ck["belt"])
        self.belt.set_ramp(*bs[:4])
        self.retries = int(float(ck["retries"]))
        self.contact.restore(ck)
        self.recorder.restore(ck)
        self.detector.restore(ck)
        self.events = [BeltEvent.from_row(r) for r in np.asarray(ck["events"]).reshape(-1, 8)]
        y = np.asarray(ck["y"])
        self._restart(self.t, self.nodal(y), dt=float(ck["dt"]), consistent=None)
        self.integ.stats.steps, self.integ.stats.rejected = (int(v) for v in np.asarray(ck["stats"]))
        # the last recorded contact point is the state itself: drop it (run() records it again)
        for k in self.recorder.contact:
            self.recorder.contact[k].pop()
        self.detector._ycum.pop()
