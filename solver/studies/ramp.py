"""Quasi-static belt-speed ramps of the time-dependent rod: the seed's protocol for hysteresis.

A ramp is a schedule of belt speeds; at each one the belt goes from the previous speed to the
new one over ``ramp_periods`` coiling periods, the thread is given a small kick (so that
it cannot stay on an unstable steady state for ever), and the run goes on until its pattern
is measured or ``wait_periods`` have passed (then ``not_periodic``); the next speed starts
from that final state. ``belt_ramp`` (up and down at one H) and ``phase_diagram`` (up at
each H) are made of these.

A step whose run cannot go on (a :class:`~solver.errors.SolveError`) is recorded as
``failed`` with the reason, and the next speed starts again from the last good state. A
step is also capped at 120 time steps per coiling period waited (then ``not_periodic``,
"stopped after N steps"): a heel chattering on the belt must not hold the sweep.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from solver.errors import SolveError
from solver.framework.results import write_text_atomic
from solver.rod.scenes import belt_io

#: the columns of a ramp's table (ramp.csv, and the rows of phase_diagram.csv)
ROW_KEYS = ("direction", "V", "V_over_U_c", "pattern", "periodic", "frequency_over_Omega_c", "wavelength",
            "amplitude_over_R_c", "period", "U_contact_mean_over_U_c", "touchdowns", "simulated_time", "steps",
            "wall_time_s", "reason")


def schedule(v_min: float, v_max: float, dv: float, down: bool = True) -> list[tuple[str, float]]:
    """(direction, V/U_c) from v_min up to v_max in steps dv, then (``down``) back to v_min."""
    n = int(round((v_max - v_min) / dv))
    if n < 1 or abs(v_min + n * dv - v_max) > 1e-9 * max(1.0, v_max):
        raise ValueError(f"the range {v_min}..{v_max} is not a whole number of steps {dv}")
    # rounded to 12 digits: 0.1 * 3 is 0.3, as the user wrote it
    up = [("up", round(v_min + k * dv, 12)) for k in range(n + 1)]
    dn = [("down", round(v_min + k * dv, 12)) for k in range(n - 1, -1, -1)] if down else []
    return up + dn


@dataclass
class RampState:
    """What a ramp has done: its rows and the final state to go on from (resumable)."""

    rows: list = field(default_factory=list)
    state: dict | None = None
    profiles: list = field(default_factory=list)

    def save(self, folder: Path, meta: dict) -> None:
        """Write rows (JSON) and state (npz) atomically into ``folder``."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        if self.state is not None:
            belt_io.save_checkpoint(folder / "state.npz", self.state, meta)
        write_text_atomic(folder / "rows.json", json.dumps({"meta": meta, "rows": self.rows,
                                                            "profiles": self.profiles}, default=_plain))

    @classmethod
    def load(cls, folder: Path, meta: dict) -> RampState:
        """The saved ramp in ``folder`` if it is of the same run (``meta``), else an empty one."""
        folder = Path(folder)
        try:
            d = json.loads((folder / "rows.json").read_text())
        except (OSError, ValueError):
            return cls()
        if d.get("meta") != json.loads(json.dumps(meta, default=_plain)):
            return cls()
        st = None
        if (folder / "state.npz").is_file():
            st, _ = belt_io.load_checkpoint(folder / "state.npz")
        elif d["rows"]:
            return cls()
        return cls(d["rows"], st, d.get("profiles", []))


def _plain(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o))


def run_ramp(ref: belt_io.CoilReference, steps: list[tuple[str, float]], *, options, wait_periods: float,
             ramp_periods: float = 1.0, perturbation: float = 1e-3, done: RampState | None = None,
             on_step=None, progress=None, petsc_options=None) -> RampState:
    """Run the schedule ``steps`` ((direction, V/U_c)) from ``done`` (or from the steady coil).

    Args:
        ref: the steady coil of the thread.
        steps: the schedule (:func:`schedule`).
        options: :class:`~solver.rod.scenes.belt.BeltOptions` of every run.
        wait_periods: the longest run at one speed, in coiling periods.
        ramp_periods: the belt's change of speed between two steps, in coiling periods.
        perturbation: the kick at each step (in R_c).
        done: a ramp already partly run (resumed); its rows are not run again.
        on_step: called as ``on_step(ramp_state, sim, run)`` after each step (e.g. to save).
        progress: called with the number of steps done.

    Returns:
        The ramp state: one row per step (:data:`ROW_KEYS`), the time-averaged a(z) of
        each periodic step, the final state.
    """
    import dataclasses

    st = done or RampState()
    # at most 120 steps per coiling period waited on average (a pattern takes 55 to 80 at
    # tol 1e-5): a heel chattering on the belt (an event every few steps, each a restart
    # costing about 0.1 s) ends as not_periodic rather than holding the whole sweep
    options = dataclasses.replace(options, max_steps=min(options.max_steps, int(120 * wait_periods)))
    for j, (direction, v) in enumerate(steps):
        if j < len(st.rows):
            continue
        V = v * ref.U_c
        t0 = time.perf_counter()
        try:
            if st.state is None:
                sim, run = belt_io.run_belt(ref, V, options=options, start="coiling", perturbation=perturbation,
                                            t_max=wait_periods * ref.T_c, petsc_options=petsc_options)
            else:
                sim, run = belt_io.run_belt(ref, V, options=options, start="state", state=st.state,
                                            perturbation=perturbation, ramp=ramp_periods,
                                            t_max=wait_periods * ref.T_c, petsc_options=petsc_options)
        except SolveError as e:
            st.rows.append({"direction": direction, "V": V, "V_over_U_c": v, "pattern": "failed", "periodic": False,
                            "frequency_over_Omega_c": None, "wavelength": None, "amplitude_over_R_c": None,
                            "period": None, "U_contact_mean_over_U_c": None, "touchdowns": None,
                            "simulated_time": None, "steps": None, "wall_time_s": time.perf_counter() - t0,
                            "reason": f"the run could not go on: {e}"})
            if on_step is not None:
                on_step(st, None, None)
            if progress is not None:
                progress(len(st.rows))
            continue
        s = belt_io.belt_summary(sim, run, ref)
        row = {k: s.get(k) for k in ROW_KEYS if k in s}
        row.update(direction=direction, V_over_U_c=v, wall_time_s=time.perf_counter() - t0)
        st.rows.append(row)
        rp = belt_io.radius_profile(sim, ref)
        if rp is not None and s["periodic"]:
            st.profiles.append({"direction": direction, "V_over_U_c": v, "pattern": s["pattern"],
                                **{k: np.asarray(x).tolist() for k, x in rp.items()}})
        st.state = sim.checkpoint()
        if on_step is not None:
            on_step(st, sim, run)
        if progress is not None:
            progress(len(st.rows))
    return st


def intervals(rows: list[dict], direction: str) -> list:
    """The rows of one direction as ``[pattern, v_lo, v_hi]`` runs in v (as ``gm_sweep``'s intervals.json)."""
    from solver.gm.analysis import intervals as gm_intervals

    @dataclass
    class _R:
        v: float
        pattern: str

    recs = [_R(r["V_over_U_c"], r["pattern"]) for r in rows if r["direction"] == direction]
    if direction == "down":
        # the down sweep starts at the top speed, as gm_sweep's does: the last up row is its first
        ups = [r for r in rows if r["direction"] == "up"]
        if ups and recs:
            recs = [_R(ups[-1]["V_over_U_c"], ups[-1]["pattern"]), *recs]
        recs = recs[::-1]
    return gm_intervals(recs)


def radius_collapse(profiles: list[dict], a0: float) -> dict:
    """The largest deviation of the time-averaged a(z) of each pattern from steady coiling's (relative)."""
    out = {}
    for p in profiles:
        a, ac = np.asarray(p["a_mean"]), np.asarray(p["a_steady_coiling"])
        dev = float(np.max(np.abs(a / ac - 1)))
        key = p["pattern"]
        out[key] = max(out.get(key, 0.0), dev)
    return {"largest_relative_deviation": max(out.values()) if out else None, "by_pattern": out, "a0": a0}
