"""Quasi-static belt-speed ramps of the time-dependent rod: the seed's protocol for hysteresis.

A ramp is a list of belt speeds; at each one the belt goes from the previous speed to the
new one over ``ramp_periods`` coiling periods, the thread is given a small kick (so that
it cannot stay on an unstable steady state for ever), and the run goes on until its pattern
is measured or ``wait_periods`` have passed (then ``not_periodic``); the next speed starts
from that final state. Where two consecutive speeds give different patterns the transition
is located by bisection from the state on the side the ramp comes from
(:mod:`solver.studies.transitions`: the rod is its :func:`belt_run_at`). ``belt_ramp`` (up
and down at one H) and ``phase_diagram`` (up and down at each H) are made of
:func:`up_down`; :func:`journaled` keeps every outcome and state so that an interrupted ramp
continues to the same result.

A step whose run cannot go on (a :class:`~solver.errors.SolveError`, or the status
``failed``) is recorded as ``failed`` with the reason, and the next speed starts again from
the last good state. A step is also capped at 120 time steps per coiling period waited
(then ``not_periodic``, "stopped after N steps"): a heel chattering on the belt must not
hold the sweep.
"""
from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from solver.errors import SolveError
from solver.rod.scenes import belt_io
from solver.studies.transitions import TOL, Journal, RampResult, ramp

#: the columns of a ramp's table (ramp.csv, and the rows of phase_diagram.csv)
ROW_KEYS = ("direction", "kind", "attempt", "V", "V_over_U_c", "pattern", "periodic", "frequency_over_Omega_c",
            "wavelength", "amplitude_over_R_c", "period", "U_contact_mean_over_U_c", "touchdowns",
            "touchdowns_per_period", "retries", "status", "simulated_time", "steps", "wall_time_s", "cpu_time_s",
            "reason")


def schedule(v_min: float, v_max: float, dv: float, down: bool = True, window: tuple[float, float] | None = None,
             fine_dv: float | None = None) -> list[tuple[str, float]]:
    """(direction, V/U_c) from v_min up to v_max in steps dv, then (``down``) back to v_min.

    With ``window`` (lo, hi) and ``fine_dv``, the way up also runs the speeds lo, lo + fine_dv,
    ..., hi in between (a finer look at a window, e.g. the W-pattern, which the seed finds
    only on the way up); the way down keeps the steps dv.
    """
    n = int(round((v_max - v_min) / dv))
    if n < 1 or abs(v_min + n * dv - v_max) > 1e-9 * max(1.0, v_max):
        raise ValueError(f"the range {v_min}..{v_max} is not a whole number of steps {dv}")
    # rounded to 12 digits: 0.1 * 3 is 0.3, as the user wrote it
    ups = [round(v_min + k * dv, 12) for k in range(n + 1)]
    if window is not None and fine_dv:
        lo, hi = window
        if not v_min <= lo < hi <= v_max:
            raise ValueError(f"the fine window {lo}..{hi} must lie in {v_min}..{v_max}")
        m = int(math.floor((hi - lo) / fine_dv + 1e-9))
        ups = sorted({*ups, *(round(lo + k * fine_dv, 12) for k in range(m + 1))})
    up = [("up", v) for v in ups]
    dn = [("down", round(v_min + k * dv, 12)) for k in range(n - 1, -1, -1)] if down else []
    return up + dn


def rod_same(a: str, b: str) -> bool:
    """Whether two outcomes of the rod are the same pattern (steady coiling is translated coiling at V = 0)."""
    coil = ("steady_coiling", "translated_coiling")
    return a == b or (a in coil and b in coil)


def rod_usable(pattern: str) -> bool:
    """Whether an outcome can bracket a transition: a pattern, not ``failed`` nor ``not_periodic``."""
    return pattern not in ("failed", "not_periodic")


def _failed_row(V: float, v: float, reason: str, wall: float, cpu: float) -> dict:
    row = {k: None for k in ROW_KEYS}
    row.update(V=V, V_over_U_c=v, pattern="failed", periodic=False, status="failed", wall_time_s=wall,
               cpu_time_s=cpu, reason=reason)
    return row


def belt_run_at(ref: belt_io.CoilReference, *, options, wait_periods: float, ramp_periods: float = 1.0,
                perturbation: float = 1e-3, petsc_options=None, profiles: bool = True):
    """The rod on the belt as a system of :mod:`solver.studies.transitions`: ``run_at(v, state)``.

    ``run_at(v, None)`` starts from the steady coil (the belt ramped up from rest, as
    ``belt`` does); ``run_at(v, state)`` from another run's final state (``sim.checkpoint()``),
    the belt going from that run's speed to v U_c over ``ramp_periods`` coiling periods, with a
    kick of ``perturbation`` R_c. The run goes on until its pattern is measured or
    ``wait_periods`` coiling periods have passed (``not_periodic``), at most 120 time steps
    per coiling period waited (a heel chattering on the belt must not hold a sweep).

    A run that cannot go on, a :class:`~solver.errors.SolveError` (today's scene) or a run
    whose status is ``failed`` (the scene with the contact model), is the outcome ``failed``
    with its reason, and gives no state. The row holds :data:`ROW_KEYS` (and, when the scene
    gives them, ``status``, ``touchdowns_per_period``, ``retries``) and, for a periodic run
    with ``profiles``, its time-averaged radius profile (``profile``: z, a_mean,
    a_steady_coiling).
    """
    import dataclasses

    options = dataclasses.replace(options, max_steps=min(options.max_steps, int(120 * wait_periods)))

    def run_at(v: float, state):
        V = v * ref.U_c
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            if state is None:
                sim, run = belt_io.run_belt(ref, V, options=options, start="coiling", perturbation=perturbation,
                                            t_max=wait_periods * ref.T_c, petsc_options=petsc_options)
            else:
                sim, run = belt_io.run_belt(ref, V, options=options, start="state", state=state,
                                            perturbation=perturbation, ramp=ramp_periods,
                                            t_max=wait_periods * ref.T_c, petsc_options=petsc_options)
        except SolveError as e:
            return "failed", None, _failed_row(V, v, f"the run could not go on: {e}", time.perf_counter() - t0,
                                               time.process_time() - c0)
        s = belt_io.belt_summary(sim, run, ref)
        row = {k: s.get(k) for k in ROW_KEYS if k in s}
        # the CPU time of this process: what the run costs on a machine shared with other jobs
        row.update(V_over_U_c=v, wall_time_s=time.perf_counter() - t0, cpu_time_s=time.process_time() - c0)
        status = s.get("status", getattr(run, "status", None))
        if status == "failed":
            why = getattr(run, "reason", None) or s.get("reason") or "failed"
            row.update(pattern="failed", periodic=False, status="failed", reason=f"the run could not go on: {why}")
            return "failed", None, row
        if status is not None:
            row["status"] = status
        if profiles and s["periodic"]:
            rp = belt_io.radius_profile(sim, ref)
            if rp is not None:
                row["profile"] = {k: np.asarray(x).tolist() for k, x in rp.items()}
        return s["pattern"], sim.checkpoint(), row

    return run_at


def scene_version() -> str:
    """A hash of the belt scene's source (the scene, its driver, the residual, the time stepper).

    Part of every ramp's journal identity: a resume folder written by another version of the
    scene (whose states may not even load) is not replayed.
    """
    import hashlib

    import solver.numerics.timestepping as ts
    import solver.rod.quasistatic as qs
    import solver.rod.scenes.belt as scene

    root = Path(scene.__file__).parent
    files = sorted(root.glob("*.py")) if root.name == "belt" else [Path(scene.__file__)]
    h = hashlib.sha1()
    for f in [*files, Path(belt_io.__file__), Path(qs.__file__), Path(ts.__file__)]:
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def journaled(run_at, folder: Path | None, meta: dict) -> Journal:
    """``run_at`` with its outcomes and final states kept in ``folder`` (resumable; None: in memory only).

    The journal's identity is ``meta`` and :func:`scene_version`.
    """
    meta = {**meta, "scene": scene_version()}
    return Journal(folder, meta, run_at, save_state=lambda path, ck: belt_io.save_checkpoint(path, ck, {}),
                   load_state=lambda path: belt_io.load_checkpoint(path)[0])


def up_down(run_at, speeds, *, down: bool | Sequence[float] = True, tol: float | None = TOL, on_run=None,
            extend: int = 1) -> dict[str, RampResult]:
    """The seed's ramp with the rod: up over ``speeds`` (increasing), then down from the top state.

    The down ramp runs the same speeds below the top one (or the speeds ``down``, when it is a
    list), in decreasing order, the first from the up ramp's final state; every change of
    pattern in either direction is refined to ``tol`` (:func:`solver.studies.transitions.ramp`).
    A ``not_periodic`` run (a slow transient near a threshold: the meanders' amplitude near
    V = U_c) is continued at its speed from its own final state ``extend`` times (each as
    long again) before it counts as such.
    """
    speeds = [float(v) for v in speeds]
    kw = dict(tol=tol, same=rod_same, usable=rod_usable, on_run=on_run, extend=extend)
    out = {"up": ramp(run_at, speeds, direction="up", **kw)}
    if down is True:
        out["down"] = ramp(run_at, speeds[-2::-1], direction="down", start=out["up"].end, **kw)
    elif down:
        out["down"] = ramp(run_at, sorted((float(v) for v in down), reverse=True), direction="down",
                           start=out["up"].end, **kw)
    return out


def table_rows(ramps: dict[str, RampResult]) -> list[dict]:
    """The runs of the ramps as table rows (:data:`ROW_KEYS`, ``kind`` grid or refine), in run order."""
    rows = []
    for d in ("up", "down"):
        if d not in ramps:
            continue
        for r in ramps[d].runs:
            row = {k: r.row.get(k) for k in ROW_KEYS}
            row.update(direction=d, kind=r.kind, attempt=r.attempt, V_over_U_c=r.v, pattern=r.pattern)
            rows.append(row)
    return rows


def profiles(ramps: dict[str, RampResult]) -> list[dict]:
    """The time-averaged a(z) of every periodic run of the ramps (grid and refinement)."""
    out = []
    for d in ("up", "down"):
        for r in ramps.get(d, RampResult(d)).runs:
            if r.row.get("profile"):
                out.append({"direction": d, "V_over_U_c": r.v, "pattern": r.pattern, **r.row["profile"]})
    return out


def grid_outcomes(rows: list[dict]) -> list[dict]:
    """The outcome of each grid speed, in ramp order: its last attempt (a speed continued at itself)."""
    last: dict = {}
    for r in rows:
        if r.get("kind", "grid") == "grid":
            last[(r["direction"], r["V_over_U_c"])] = r
    return list(last.values())


def intervals(rows: list[dict], direction: str) -> list:
    """The grid rows of one direction as ``[pattern, v_lo, v_hi]`` runs in v (as ``gm_sweep``'s intervals.json).

    Refinement rows (``kind`` refine) are left out: the intervals are the grid's, as the
    model's sweeps on the same speeds; the located transitions are the ramp's own.
    """
    from solver.gm.analysis import intervals as gm_intervals

    @dataclass
    class _R:
        v: float
        pattern: str

    rows = grid_outcomes(rows)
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


def write_profiles(path: Path, prof: list[dict]) -> list[str]:
    """The radius profiles of a ramp as one table (direction, V_over_U_c, pattern, z, a_mean, a_steady_coiling)."""
    from solver.framework.results import write_columns

    if not prof:
        return []
    cols = {k: [] for k in ("direction", "V_over_U_c", "pattern", "z", "a_mean", "a_steady_coiling")}
    for pr in prof:
        n = len(pr["z"])
        for k in ("direction", "V_over_U_c", "pattern"):
            cols[k] += [pr[k]] * n
        for k in ("z", "a_mean", "a_steady_coiling"):
            cols[k] += list(pr[k])
    write_columns(Path(path), {k: np.array(v, dtype=object) for k, v in cols.items()})
    return [Path(path).name]


def refinement_share(rows) -> float | None:
    """The share of the runs' wall time spent on refinement runs."""
    t = [(r["kind"], r.get("wall_time_s") or 0.0) for r in rows]
    total = sum(w for _, w in t)
    return sum(w for k, w in t if k == "refine") / total if total > 0 else None


def gm_sweep_on(steps, down: bool) -> dict:
    """The geometrical model (seed law) swept over the same speeds: intervals as gm_sweep's.

    The model is defined for 0 <= v <= 1; above V = U_c the thread is straight (the model's
    own limit), so speeds above 1 are recorded as ``straight`` without a sweep.
    """
    from types import SimpleNamespace

    from solver.gm.analysis import intervals, sweep

    def run(vs, start=None):
        inside = [v for v in vs if v <= 1.0]
        recs = sweep(inside, None, start) if inside else []
        it = iter(recs)
        out = [next(it) if v <= 1.0 else SimpleNamespace(v=v, pattern="straight", orbit=None) for v in vs]
        return out, (recs[-1].orbit.u0 if recs and recs[-1].orbit is not None else None)

    vu = [v for d, v in steps if d == "up"]
    up, last = run(vu)
    out = {"up": intervals(up), "down": []}
    if down:
        # from the top speed down, as gm_sweep (and the rod's down intervals) do
        vd = [vu[-1]] + [v for d, v in steps if d == "down"]
        dn, _ = run(vd, last)
        out["down"] = intervals(dn[::-1])
    return out


def agreement(rows, gm) -> dict:
    """Per direction: the speeds where the rod and the geometrical model name the same pattern."""
    out = {}
    for d in ("up", "down"):
        same, n = 0, 0
        for r in rows:
            if r["direction"] != d:
                continue
            n += 1
            v = r["V_over_U_c"]
            g = [pat for pat, lo, hi in gm.get(d, []) if lo - 1e-9 <= v <= hi + 1e-9]
            same += bool(g) and g[0] == r["pattern"]
        out[d] = {"speeds": n, "same_pattern": same}
    return out
