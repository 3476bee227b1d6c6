r"""What watches a belt run: the records and checks, and the pattern detector.

Both attach to the time loop of :class:`~solver.rod.scenes.belt.simulation.BeltSimulation`
as observers (as py-pde's trackers or PETSc TS monitors do): ``step(sim, vals, rates)``
after every accepted step, ``event(sim, ev, piece)`` after a contact event, and
``state()``/``restore(ck)`` for checkpoints. Neither changes the state.

:class:`Recorder` keeps the seed's contact variables at every step, the trace laid on the
belt (the contact's track and the pieces laid at once by events), snapshots of the hanging
thread, the time average of the radius profile a(z) once the pattern is periodic, and the
checks: the volume balance :math:`Qt = \Delta V_{hanging} + V_{laid}` (relative to the volume
in play, the hanging volume at the start plus the volume fed), the instantaneous
power identity of physics notes section 2, the penetration below the belt.

:class:`PatternDetector` watches the contact orbit on the Poincare section "y through its
mean, upward" and decides periodic (the section state (x, theta) returns within
``max(return_tol, 10 tol)`` times min(1, orbit size) after k crossings, twice in a row, smallest k),
straight (the contact has stopped moving, or the orbit shrinks geometrically), and names
the measured orbit with the geometrical model's classifier.
"""
from __future__ import annotations

import bisect

import numpy as np

#: the contact series recorded at every step
CONTACT_KEYS = ("t", "x", "y", "r", "psi", "theta", "phi", "kappa", "kappa_z", "U_contact", "L", "laying")
#: the trace: time laid, position in the belt frame, radius; event = 1 for pieces laid at once
TRACE_KEYS = ("t_laid", "x", "y", "a", "event")


class Recorder:
    """Records and checks of a belt run (see the module docstring)."""

    _SCALARS = ("max_mass_error", "max_power_error", "max_power_error_restart", "max_penetration", "max_remap_error",
                "max_tangent_defect",
                "max_press", "hanging0", "laid0", "t0", "_next_snapshot")

    def __init__(self, snapshots_per_period: int):
        self.snapshots_per_period = snapshots_per_period
        self.reset(0.0)

    def reset(self, t0: float) -> None:
        """Empty records starting at t0."""
        self.contact = {k: [] for k in CONTACT_KEYS}
        self.trace = {k: [] for k in TRACE_KEYS}
        self.snapshots: list = []
        self.max_mass_error = self.max_power_error = self.max_power_error_restart = self.max_penetration = 0.0
        self.max_remap_error = self.max_tangent_defect = self.max_press = 0.0
        self.hanging0 = None
        self.laid0 = 0.0
        self.t0 = t0
        self._next_snapshot = t0
        self._acc = {"z": None}

    def start(self, sim, vals) -> None:
        """The reference volumes at the start."""
        self.hanging0 = sim.geom.hanging_volume(vals)
        self.laid0 = float(vals[0, sim.i["Vl"]])

    def step(self, sim, vals, rates, checks: bool = True) -> dict:
        """Record the state at sim.t; returns its contact variables."""
        i = sim.i
        cs = sim.geom.contact_state(vals, rates, sim.thread.U0)
        cs["laying"] = 1.0 if sim.contact.mode == "laying" else 0.0
        c = self.contact
        c["t"].append(sim.t)
        for k in CONTACT_KEYS[1:]:
            c[k].append(cs[k])
        tr = self.trace
        tr["t_laid"].append(sim.t)
        X, Y = sim.belt.displacement(sim.t)
        tr["x"].append(cs["x"] - X)
        tr["y"].append(cs["y"] - Y)
        tr["a"].append(float(np.sqrt(sim.geom.area(vals)[-1] / np.pi)))
        tr["event"].append(0.0)
        if checks:
            hang = sim.geom.hanging_volume(vals)
            laid = (vals[0, i["Vl"]] - self.laid0) * sim.Q
            fed = sim.Q * (sim.t - self.t0)
            if fed > 0:
                # relative to the volume in play, the hanging thread's and what was fed since (the
                # fed volume alone vanishes at the start, where the error is that of the section)
                self.max_mass_error = max(self.max_mass_error,
                                          abs(fed - (hang - self.hanging0) - laid) / (fed + self.hanging0))
            if rates is not None:
                # the first steps after a restart have the rates of BDF1 and BDF2 (first and second
                # order from the restart's state): their identity is kept apart
                err = sim.rod.power_balance()["relative_error"]
                if sim.integ.steps_since_restart >= 3:
                    self.max_power_error = max(self.max_power_error, err)
                else:
                    self.max_power_error_restart = max(self.max_power_error_restart, err)
            zlow, _ = sim.geom.lowest_point(vals)
            self.max_penetration = max(self.max_penetration, sim.contact.h - zlow)
            self.max_tangent_defect = max(self.max_tangent_defect, sim.geom.tangent_defect(vals))
        if sim.detector.periodic_at is not None:
            self._accumulate(sim, vals)
        if sim.t >= self._next_snapshot - 1e-12:
            self.snapshots.append((sim.t, vals.copy()))
            self._next_snapshot = sim.t + sim.T_c / self.snapshots_per_period
        return cs

    def event(self, sim, ev, piece) -> None:
        """A piece laid at once goes into the trace (its horizontal projection, carried by the belt)."""
        if piece is None:
            return
        i = sim.i
        a = np.sqrt(sim.geom.area(piece) / np.pi)
        X, Y = sim.belt.displacement(ev.t)
        for k in range(1, len(piece)):
            self.trace["t_laid"].append(ev.t)
            self.trace["x"].append(float(piece[k, i["x0"]] - X))
            self.trace["y"].append(float(piece[k, i["x1"]] - Y))
            self.trace["a"].append(float(a[k]))
            self.trace["event"].append(1.0)
        if ev.laid_volume > 0:
            self.max_remap_error = max(self.max_remap_error,
                                       abs(ev.laid_volume - ev.hanging_volume_change) / ev.laid_volume)
        self.max_press = max(self.max_press, ev.press)

    def _accumulate(self, sim, vals) -> None:
        i = sim.i
        z = vals[:, i["x2"]]
        a = np.sqrt(sim.geom.area(vals) / np.pi)
        zg = np.linspace(0.05 * sim.thread.H, 0.95 * sim.thread.H, 60)
        o = np.argsort(z)
        ag = np.interp(zg, z[o], a[o])
        t = self.contact["t"]
        dt = t[-1] - t[-2] if len(t) > 1 else 0.0
        if self._acc["z"] is None:
            self._acc = {"z": zg, "sum": np.zeros_like(zg), "w": 0.0}
        self._acc["sum"] += dt * ag
        self._acc["w"] += dt

    def restart_average(self) -> None:
        """Forget the radius average (the pattern's measurement starts again)."""
        self._acc = {"z": None}

    @property
    def radius_average(self) -> dict:
        """{"z", "sum", "w"} of the time average of a(z), or {"z": None}."""
        return self._acc

    def state(self) -> dict:
        """For a checkpoint."""
        ck = {f"rec_{k}": float(getattr(self, k)) for k in self._SCALARS if getattr(self, k) is not None}
        for k, v in self.contact.items():
            ck[f"contact_{k}"] = np.asarray(v, dtype=float)
        for k, v in self.trace.items():
            ck[f"trace_{k}"] = np.asarray(v, dtype=float)
        ck["snapshot_t"] = np.array([s[0] for s in self.snapshots])
        ck["snapshot_vals"] = np.array([s[1] for s in self.snapshots]) if self.snapshots else np.zeros((0,))
        if self._acc["z"] is not None:
            ck["acc_z"], ck["acc_sum"], ck["acc_w"] = self._acc["z"], self._acc["sum"], self._acc["w"]
        return ck

    def restore(self, ck: dict) -> None:
        """From :meth:`state`."""
        for k in self._SCALARS:
            if f"rec_{k}" in ck:
                setattr(self, k, float(ck[f"rec_{k}"]))
        self.contact = {k: list(np.asarray(ck[f"contact_{k}"])) for k in CONTACT_KEYS}
        self.trace = {k: list(np.asarray(ck[f"trace_{k}"])) for k in TRACE_KEYS}
        vals = np.asarray(ck["snapshot_vals"])
        self.snapshots = [(float(t), vals[j]) for j, t in enumerate(np.asarray(ck["snapshot_t"]))]
        self._acc = ({"z": np.asarray(ck["acc_z"]), "sum": np.asarray(ck["acc_sum"]).copy(),
                      "w": float(ck["acc_w"])} if "acc_z" in ck else {"z": None})


#: coiling periods without a crossing after which the section line is moved
STALE_PERIODS = 8.0


class PatternDetector:
    """The contact orbit's section, its periodicity and its name (see the module docstring)."""

    _SCALARS = ("best_return", "_section_set", "_next_section_check", "_next_straight_check", "period",
                "k_period")

    def __init__(self, options, scales: tuple[float, float, float]):
        self.opt = options
        self.R_c, self.T_c, self.U_c = scales
        # a return distance is measured through the integrator's local error: the section
        # crossings of a settled orbit scatter by about 5 tol (measured at tol 1e-3 on the still
        # belt: 2e-3..8e-3 R_c), so a tolerance below 10 tol would pick a period by chance
        self.return_tol = max(options.return_tol, 10 * options.tol)
        self.reset(0.0)

    def reset(self, t0: float) -> None:
        """Forget the orbit (a new run from t0)."""
        self.crossings: list = []
        self.section = None
        self.best_return = np.inf
        self.periodic_at = None
        self.period = np.nan
        self.k_period = 0
        self.return_distance = None
        self.decay_rate = None
        self.n_measured = self.opt.measure_periods
        self.t0 = t0
        self._ycum = [0.0]
        self._yrange = [np.inf, -np.inf]
        self._section_set = t0
        self._next_section_check = t0
        self._next_straight_check = t0

    # -- the section ---------------------------------------------------------------------------------
    def step(self, sim, cs: dict, jump: bool = False) -> None:
        """Update the section with the new contact point cs (its crossings located on the dense output).

        ``jump``: the contact jumped to cs at an event since the previous point (a crossing
        through the jump is not located: there is no orbit between the two).
        """
        c = sim.recorder.contact
        if len(c["t"]) < 2:
            return
        t_last, y_last, t = c["t"][-2], c["y"][-2], c["t"][-1]
        self._ycum.append(self._ycum[-1] + 0.5 * (y_last + cs["y"]) * (t - t_last))
        if t >= self._next_section_check:
            self._next_section_check = t + 0.25 * self.T_c
            # the first line: the mean of y over the coiling period after the ramp (and at
            # least one period after the start); later ones over the last four periods, when
            # the orbit has not crossed the line for STALE_PERIODS T_c (longer than the longest
            # pattern period: alternating loops cross the line once a period, 3.7 T_c at
            # 0.6 U_c, H = 1, and a shorter rule moved the line before every second crossing)
            settle = self.t0 + max(sim.belt.ramp_end - self.t0, self.T_c)
            want = self.T_c if self.section is None else 4 * self.T_c
            span = min(want, t - settle)
            last = self.crossings[-1][0] if self.crossings else self._section_set
            stale = self.section is not None and last < t - STALE_PERIODS * self.T_c
            if span >= want - 1e-12 and (self.section is None or stale):
                k = bisect.bisect_left(c["t"], t - span)
                self.section = (self._ycum[-1] - self._ycum[k]) / (t - c["t"][k])
                self._section_set = t
                self.crossings = []
        if self.section is None:
            return
        self._yrange = [min(self._yrange[0], cs["y"]), max(self._yrange[1], cs["y"])]
        y0, y1 = y_last - self.section, cs["y"] - self.section
        if jump or not (y0 < 0.0 <= y1):
            return
        dof = sim.contact_dof
        a, b, fa, fb = t_last, t, y0, y1
        m, ym = b, None
        for _ in range(60):
            m = b - fb * (b - a) / (fb - fa) if fb != fa else 0.5 * (a + b)
            ym = sim.integ.interpolate(m)
            fm = ym[dof["x1"]] - self.section
            if abs(fm) < 1e-13 * self.R_c or b - a < 1e-13 * self.T_c:
                break
            if fm < 0:
                a, fa = m, fm
            else:
                b, fb = m, fm
        th = float(np.arctan2(-ym[dof["d1"]], -ym[dof["d0"]]))
        # (t, x, theta, the lateral range of y over the orbit since the previous crossing)
        self.crossings.append((m, float(ym[dof["x0"]]), th, float(self._yrange[1] - self._yrange[0])))
        self._yrange = [cs["y"], cs["y"]]

    def _distance(self, a, b) -> float:
        dth = (a[2] - b[2] + np.pi) % (2 * np.pi) - np.pi
        return max(abs(a[1] - b[1]) / self.R_c, abs(dth))

    # -- the decision ---------------------------------------------------------------------------------
    def done(self, sim):
        """(pattern, reason) once measured ("periodic" stands for a named orbit), None to go on."""
        opt = self.opt
        t = sim.t
        if self.periodic_at is not None:
            return ("periodic", "") if t >= self.periodic_at + opt.measure_periods * self.period else None
        t_ramp = sim.belt.ramp_end
        cr = [x for x in self.crossings if x[0] > t_ramp]
        n = len(cr)
        for k in range(1, min(opt.max_crossings, (n - 1) // 2) + 1):
            w = max(x[3] for x in cr[-k:]) / self.R_c
            if w < 10 * opt.straight_tol:
                break
            rel = min(1.0, w)
            d1, d2 = self._distance(cr[-1], cr[-1 - k]), self._distance(cr[-2], cr[-2 - k])
            self.best_return = min(self.best_return, max(d1, d2) / rel)
            if max(d1, d2) < self.return_tol * rel:
                # the smallest period: a divisor of k whose returns are within a few tolerances
                for j in range(1, k):
                    if k % j == 0 and all(self._distance(cr[-1 - m], cr[-1 - m - j]) < 5 * self.return_tol * rel
                                          for m in range(k)):
                        k = j
                        break
                d1, d2 = self._distance(cr[-1], cr[-1 - k]), self._distance(cr[-2], cr[-2 - k])
                self.k_period = k
                self.period = cr[-1][0] - cr[-1 - k][0]
                self.periodic_at = t
                self.return_distance = max(d1, d2) / rel
                sim.recorder.restart_average()
                return None
        if n >= 7:
            w = np.array([x[3] for x in cr[-7:]])
            ratio = w[1:] / np.maximum(w[:-1], 1e-300)
            if w[-1] < 0.1 * self.R_c and np.all(ratio < 0.97) and np.ptp(ratio) < 0.01 * np.mean(ratio):
                dt = (cr[-1][0] - cr[-7][0]) / 6
                self.decay_rate = float(np.log(np.mean(ratio)) / dt)
                self.period = np.nan
                self.return_distance = float(w[-1] / self.R_c)
                return "straight", (f"decaying onto the straight thread: the orbit shrinks by {np.mean(ratio):.4f} "
                                    f"per crossing (rate {self.decay_rate:.4g}), lateral range "
                                    f"{w[-1] / self.R_c:.2e} R_c now")
        # straight: no orbit, a contact that has stopped moving (checked once a period)
        if t - self.t0 > 3 * self.T_c and t >= self._next_straight_check and t > t_ramp:
            self._next_straight_check = t + self.T_c
            c = sim.recorder.contact
            k = bisect.bisect_left(c["t"], t - self.T_c)
            xs, ys = c["x"][k:], c["y"][k:]
            lat = (max(ys) - min(ys)) / self.R_c
            # along the belt the contact carries the integrator's noise through the laying
            # contact (measured 5e-4..1e-3 R_c a period at tol 1e-5 on a settled straight
            # thread): it must be still to 100 straight_tol, an in-plane oscillation is far larger
            along = (max(xs) - min(xs)) / self.R_c
            # the period before: a motion that is still growing (a small kick below the onset
            # of meandering) is not the straight thread, however small it is yet
            k2 = bisect.bisect_left(c["t"], t - 2 * self.T_c)
            yp = c["y"][k2:k + 1]
            lat_prev = (max(yp) - min(yp)) / self.R_c
            # crossings of an orbit far smaller than the tolerance are noise around the line
            live = [x for x in self.crossings if x[0] > t - 2 * self.T_c and x[3] > 10 * opt.straight_tol * self.R_c]
            if (len(xs) >= 10 and lat < opt.straight_tol and along < 100 * opt.straight_tol and lat <= lat_prev
                    and not live):
                self.period = np.nan
                self.return_distance = lat
                return "straight", (f"the contact stopped moving (lateral range {lat:.1e} R_c, along the belt "
                                    f"{along:.1e} R_c over a coiling period)")
        return None

    def measured_periods(self, t_end: float) -> None:
        """At the time limit with a periodic orbit found: measure on the periods there are."""
        self.n_measured = max(1, int((t_end - self.periodic_at) / self.period) + 1)

    def final_period(self) -> float:
        """The period averaged over the measured periods (crossing times on the dense output)."""
        k, cr = self.k_period, self.crossings
        n = max(1, min(self.n_measured, (len(cr) - 1) // max(k, 1)))
        if k >= 1 and len(cr) > n * k:
            self.period = (cr[-1][0] - cr[-1 - n * k][0]) / n
        return self.period

    def measured(self, contact: dict, t: float) -> dict:
        """The contact series over the measured periods (the last n_measured periods)."""
        c = {k: np.asarray(v) for k, v in contact.items()}
        t0 = t - self.n_measured * self.period if np.isfinite(self.period) else t - self.T_c
        k = max(int(np.searchsorted(c["t"], t0 - 1e-12, side="right")) - 1, 0)
        return {k_: v[k:] for k_, v in c.items()}

    def classify(self, contact: dict, t: float, V: float) -> tuple[str, dict]:
        """The geometrical model's name of the measured orbit and its signature."""
        from solver.gm import patterns

        m = self.measured(contact, t)
        T, n_per, n = self.period, self.n_measured, 400
        tt = m["t"][-1] - T * n_per + np.linspace(0.0, n_per * T, n_per * n + 1)
        th = np.unwrap(m["theta"])
        traj = np.column_stack([np.interp(tt, m["t"], m["x"]) / self.R_c, np.interp(tt, m["t"], m["y"]) / self.R_c,
                                np.interp(tt, m["t"], th)])
        # mirror symmetry with a half-period shift: (x, y, theta)(t + T/2) = (x, -y, -theta) (mod 2 pi)
        m_len = min(n + 1, len(traj) - n // 2)
        half, base = traj[n // 2: n // 2 + m_len], traj[:m_len]
        dth = (half[:, 2] + base[:, 2] + np.pi) % (2 * np.pi) - np.pi
        sym_err = max(np.max(np.abs(half[:, 0] - base[:, 0])), np.max(np.abs(half[:, 1] + base[:, 1])),
                      np.max(np.abs(dth)))
        symmetric = bool(sym_err < 20 * self.return_tol)
        s = (tt - tt[0]) * self.U_c / self.R_c
        v = V / self.U_c
        sig = patterns.signature(s, traj, v, T * self.U_c / self.R_c, symmetric, n_per)
        d = sig.as_dict()
        d["symmetry_error"] = float(sym_err)
        return patterns.classify(sig, v), d

    def state(self) -> dict:
        """For a checkpoint."""
        ck = {f"pat_{k}": float(getattr(self, k)) for k in self._SCALARS}
        ck.update(pat_section=np.nan if self.section is None else float(self.section),
                  pat_periodic_at=np.nan if self.periodic_at is None else float(self.periodic_at),
                  pat_return=np.nan if self.return_distance is None else float(self.return_distance),
                  pat_t0=self.t0, pat_n_measured=float(self.n_measured),
                  crossings=np.array(self.crossings, dtype=float).reshape(-1, 4), ycum=np.array(self._ycum),
                  yrange=np.array(self._yrange))
        return ck

    def restore(self, ck: dict) -> None:
        """From :meth:`state`."""
        for k in self._SCALARS:
            setattr(self, k, float(ck[f"pat_{k}"]))
        self.k_period = int(self.k_period)
        sec, per, ret = (float(ck[k]) for k in ("pat_section", "pat_periodic_at", "pat_return"))
        self.section = None if np.isnan(sec) else sec
        self.periodic_at = None if np.isnan(per) else per
        self.return_distance = None if np.isnan(ret) else ret
        self.t0 = float(ck["pat_t0"])
        self.n_measured = int(float(ck["pat_n_measured"]))
        self.crossings = [tuple(map(float, r)) for r in np.asarray(ck["crossings"]).reshape(-1, 4)]
        self._ycum = list(np.asarray(ck["ycum"], dtype=float))
        self._yrange = [float(v) for v in np.asarray(ck["yrange"])]
