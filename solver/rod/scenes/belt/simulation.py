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
from solver.rod.scenes.belt import starts
from solver.rod.scenes.belt.contact import GluedContact
from solver.rod.scenes.belt.geometry import ThreadGeometry
from solver.rod.scenes.belt.observers import PatternDetector, Recorder
from solver.rod.scenes.belt.options import BELT_PATTERNS, BeltEvent, BeltOptions, BeltRun
from solver.rod.scenes.belt.restarts import ConsistentRestart
from solver.rod.scenes.belt.substrate import BeltSpeed

log = logging.getLogger(__name__)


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
        self.restarter = ConsistentRestart(self)

    def _at_time(self, t: float) -> None:
        self.qs.set_velocity(*self.belt.velocity(t))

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

    # -- starts, restarts, checkpoints (starts.py, restarts.py) -------------------------------------
    start_coiling = starts.start_coiling
    start_dragged = starts.start_dragged
    start_state = starts.start_state
    checkpoint = starts.checkpoint
    start_checkpoint = starts.start_checkpoint

    def _restart(self, t: float, vals: np.ndarray, dt: float | None = None, consistent: str | None = "cut",
                 fallback: bool = True) -> bool:
        """Continue from ``vals`` at t (see :meth:`ConsistentRestart.restart`)."""
        return self.restarter.restart(t, vals, dt, consistent, fallback)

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
                if not opt.detect:
                    pattern, status, reason = "recorded", "ok", f"recorded to t = {t_max:.4g}"
                    break
                if det.periodic_at is not None:
                    det.measured_periods(self.t)
                    pattern, status = "periodic", "ok"
                    reason = (f"measured on {det.n_measured} period(s) only: t = {t_max:.4g} reached "
                              f"{self.t - det.periodic_at:.4g} after the orbit became periodic")
                else:
                    reason = (f"no periodic orbit within t = {t_max:.4g} (best return distance {det.best_return:.2e} "
                              f"of the orbit's size, tolerance {det.return_tol:.1e})")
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
            if not fired and g_new["touch"] < 0.0:
                # touching already at the start of the step (g_prev < 0: cannot be located):
                # cut now
                self._act("touch", self.t, vals)
                vals, rates, jump = self.nodal(), None, True
                g_new = contact.indicators(vals, None)
            elif fired:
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
            done = self.detector.done(self) if opt.detect else None
            if done:
                pattern, reason = done
                status = "ok"
                break
        return self._finish(pattern, status, reason, time.perf_counter() - wall0)

    def _observe(self, vals, rates, checks: bool = True, jump: bool = False) -> None:
        cs = self.recorder.step(self, vals, rates, checks=checks)
        self.detector.step(self, cs, jump=jump)

    def _events(self, fired, t0: float, g0: dict, g1: dict) -> None:
        """Locate the earliest of the fired events in (t0, t] and act on it."""
        t1 = self.t
        tol = self.opt.event_tol * max(t1 - t0, 1e-300)
        when = {key: self._locate(key, t0, t1, g0[key], g1[key], tol) for key in fired}
        key = min(when, key=when.get)
        t_star = when[key]
        self._act(key, t_star, self.nodal(self.integ.interpolate(t_star)))

    def _act(self, key: str, t: float, vals: np.ndarray) -> None:
        """Act on the event ``key`` at t, restart consistently; then on whatever the new state fires at once.

        A cut's new state may touch again (another minimum at the belt), and the consistent
        start (a short backward-Euler step) may end touching: both are cut at once, so that the
        touchdown event function is never negative at the start of a step.
        """
        for _ in range(10):
            cut = False
            for _ in range(20):
                vals, ev, piece = self.contact.apply(key, t, vals)
                cut = cut or ev.kind in ("touchdown", "roll")
                log.debug("t=%.6g %s (%s): L %.6g -> %.6g, laid %.3g R_c, press %.2g R_c, mode %s", t, ev.kind, key,
                          ev.L_before, ev.s, ev.laid_length / self.R_c, ev.press / self.R_c, self.contact.mode)
                self.events.append(ev)
                self.recorder.event(self, ev, piece)
                if self.contact.indicators(vals, None)["touch"] >= 0.0:
                    break
                key = "touch"          # the new state touches already: cut again at once
            if ev.kind == "unstick":
                # the laying mode's discrete hidden constraint holds only to the discretisation
                # error at the switch: when no short backward-Euler step reconciles them, the
                # contact stays stuck and the roll zone is laid instead (the contact advances by
                # one cell, as a discrete rod's would by a node)
                if self._restart(t, vals, consistent="unstick", fallback=False):
                    if self.contact.indicators(self.nodal(), None)["touch"] >= 0.0:
                        return
                    key, t, vals = "touch", self.t, self.nodal()
                    continue
                self.events.pop()
                self.contact.set_mode("stuck")
                s_roll = self.contact.roll_sigma()
                slope = min(float(self.geom.P(vals[:, [self.i["d2"]]], [s_roll])[0, 0]), 0.0)
                vals, ev, piece = self.contact.cut(t, vals, s_roll, "roll", slope)
                log.debug("t=%.6g the contact cannot start laying: roll instead, L %.6g -> %.6g", t, ev.L_before, ev.s)
                self.events.append(ev)
                self.recorder.event(self, ev, piece)
                cut = True
            # a cut needs the algebraic unknowns made consistent with the new contact; a stick
            # leaves the state consistent
            self._restart(t, vals, consistent="cut" if cut else None)
            if self.contact.indicators(self.nodal(), None)["touch"] >= 0.0:
                return
            key, t, vals = "touch", self.t, self.nodal()

    def _locate(self, key: str, a: float, b: float, fa: float, fb: float, tol: float) -> float:
        """The zero of one event function in (a, b] (Illinois on the dense output); the time just after it."""
        side = 0
        dof = self.contact_dof["L"]
        for _ in range(100):
            c = b - fb * (b - a) / (fb - fa)
            vals = self.nodal(self.integ.interpolate(c))
            Lt = self.integ.rate(c)[dof] if key in ("laying", "rolling") else None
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

