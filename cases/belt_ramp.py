"""The belt ramped quasi-statically up and down: the rod's own hysteresis, beside the geometrical model's.

The seed's protocol with the time-dependent FE rod (:mod:`solver.studies.ramp`): from the
steady coil at V = 0 the belt speed is stepped by ``--dv`` (in U_c) up to ``--v-max`` and back
down; at each speed the belt changes speed over ``--ramp-periods`` coiling periods, the
thread gets a kick of ``--perturbation`` R_c, and the run goes on until its pattern is
measured (as ``belt`` does) or ``--wait-periods`` have passed; the next speed starts from
that final state. The geometrical model (seed law, b = 0.715) is swept over the same
speeds for comparison.

Writes ``ramp.csv`` (direction, V, V_over_U_c, pattern, frequency_over_Omega_c,
wavelength, amplitude_over_R_c, ...), ``intervals.json`` in the format of ``gm_sweep``
(``{"up": [[pattern, lo, hi], ...], "down": [...]}`` in v = V/U_c), ``gm_intervals.json``
(the geometrical model's on the same speeds), ``radius_profiles.csv`` (the time-averaged
a(z) of every periodic step and steady coiling's: the seed's Fig. 2 collapse; the
largest deviation is in the summary), ``summary.json``, ``params.json``, and the
pictures ``hysteresis.png`` (rod and model, up and down) and ``radius_collapse.png``.
Resumable: every finished speed is saved next to the results folder; the same command
continues an interrupted ramp.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from solver.framework import registry
from solver.framework.params import ParameterError, Range, as_dict, param
from solver.rod.parameters import BeltStepParams, BeltThreadParams, check_belt_params, disc_from, thread_from


@dataclass(frozen=True)
class BeltRampParams(BeltStepParams, BeltThreadParams):
    """Parameters of the belt ramp."""

    # the defaults are a quick look (7 speeds, a few minutes); the README's table is
    # --dv 0.15 --cells 24 (17 speeds), a finer ramp takes proportionally longer
    cells: int = param(24, "number of cells on the arc length", range=Range(4, 1e5, False, False))
    v_min: float = param(0.0, "lowest belt speed, in U_c", range=Range(0, 3, False, True))
    v_max: float = param(1.2, "highest belt speed, in U_c", range=Range(0, 3, True, False))
    dv: float = param(0.4, "belt-speed step, in U_c", range=Range(0, 1, True, False))
    wait_periods: float = param(15.0, "longest run at one speed, in coiling periods", range=Range(1, 1e4, False, False))
    down: bool = param(True, "also ramp back down")
    plots: bool = param(True, "write the PNG pictures")


def check(p: BeltRampParams) -> None:
    """Cross-field rules: a whole number of steps, glued contact, no inertia."""
    check_belt_params(p)
    if not p.v_max > p.v_min:
        raise ParameterError(f"--v-max must exceed --v-min, got {p.v_max} and {p.v_min}")
    from solver.studies.ramp import schedule
    try:
        schedule(p.v_min, p.v_max, p.dv, p.down)
    except ValueError as e:
        raise ParameterError(f"--dv: {e}") from None


def cost(p: BeltRampParams) -> float:
    """Rough run time [s]: about 12 s per speed at 40 P3 cells (a pattern measured in about 12 periods)."""
    from solver.studies.ramp import schedule
    n = len(schedule(p.v_min, p.v_max, p.dv, p.down))
    return 5.0 + 12.0 * n * p.cells * p.degree / 120 * min(p.wait_periods, 25.0) / 25.0


def run(p: BeltRampParams, ctx: registry.RunContext) -> dict:
    """Ramp up and down, compare with the geometrical model, write the results."""
    from tqdm import tqdm

    from postprocess import plot_folder
    from solver.framework.results import write_columns, write_json
    from solver.rod.scenes import belt_io
    from solver.rod.scenes.belt import BeltOptions
    from solver.studies.ramp import ROW_KEYS, RampState, intervals, radius_collapse, run_ramp, schedule

    th, record = thread_from(p)
    disc = disc_from(p)
    ref = belt_io.prepare(th, disc, ctx.petsc_options)
    steps = schedule(p.v_min, p.v_max, p.dv, p.down)
    params = {**as_dict(p), **record}
    meta = {"case": "belt_ramp", "params": {k: v for k, v in params.items() if k != "plots"}}
    done = RampState.load(ctx.resume_dir, meta) if ctx.resume_dir is not None else RampState()
    resumed = len(done.rows)
    bar = tqdm(total=len(steps), initial=resumed, disable=not ctx.progress, desc="belt_ramp", unit="speed")

    def save(st, sim, run):
        if ctx.resume_dir is not None:
            st.save(ctx.resume_dir, meta)

    t0 = time.perf_counter()
    try:
        st = run_ramp(ref, steps, options=BeltOptions(tol=p.tol, order=p.order, measure_periods=p.measure_periods),
                      wait_periods=p.wait_periods, ramp_periods=p.ramp_periods, perturbation=p.perturbation,
                      done=done, on_step=save, progress=lambda n: bar.update(n - bar.n),
                      petsc_options=ctx.petsc_options)
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    out = ctx.out
    rows = st.rows
    write_columns(out / "ramp.csv", {k: np.array([r.get(k) for r in rows], dtype=object) for k in ROW_KEYS})
    iv = {"up": intervals(rows, "up"), "down": intervals(rows, "down") if p.down else []}
    write_json(out / "intervals.json", iv)
    gm = _gm_sweep(steps, p.down)
    write_json(out / "gm_intervals.json", gm)
    files = ["ramp.csv", "intervals.json", "gm_intervals.json", "params.json"]
    if st.profiles:
        cols = {k: [] for k in ("direction", "V_over_U_c", "pattern", "z", "a_mean", "a_steady_coiling")}
        for prof in st.profiles:
            n = len(prof["z"])
            for k in ("direction", "V_over_U_c", "pattern"):
                cols[k] += [prof[k]] * n
            for k in ("z", "a_mean", "a_steady_coiling"):
                cols[k] += list(prof[k])
        write_columns(out / "radius_profiles.csv", {k: np.array(v, dtype=object) for k, v in cols.items()})
        files.append("radius_profiles.csv")
    write_json(out / "params.json", params)
    collapse = radius_collapse(st.profiles, th.a0)
    agree = _agreement(rows, gm)
    summary = dict(intervals=iv, gm_intervals=gm, agreement_with_gm=agree, radius_collapse=collapse,
                   U_c=ref.U_c, Omega_c=ref.Omega_c, R_c=ref.R_c, T_c=ref.T_c, steps=len(rows),
                   resumed_steps=resumed, failed=[r["V_over_U_c"] for r in rows if r["pattern"] == "failed"],
                   not_periodic=[r["V_over_U_c"] for r in rows if r["pattern"] == "not_periodic"],
                   wall_time_s=wall, wall_time_per_step_s=wall / max(len(rows) - resumed, 1), params=params,
                   files=sorted(["summary.json", *files]))
    summary = plot_folder(out, "belt_ramp", summary, draw=p.plots)
    _report(summary, rows)
    return summary


def _gm_sweep(steps, down: bool) -> dict:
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


def _agreement(rows, gm) -> dict:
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


def _report(s: dict, rows) -> None:
    print(f"belt ramp: {s['steps']} speeds ({s['resumed_steps']} resumed), U_c = {s['U_c']:.6g}, "
          f"{s['wall_time_s']:.1f} s")
    for r in rows:
        f = r.get("frequency_over_Omega_c")
        print(f"  {r['direction']:4s} v = {r['V_over_U_c']:.3f}  {r['pattern']:20s}"
              + (f"  f/Omega_c = {f:.4f}" if f else ""))
    for d in ("up", "down"):
        print(f"  {d}: rod {s['intervals'][d]}")
        print(f"  {d}: GM  {s['gm_intervals'][d]}")


registry.register("belt_ramp", "belt speed ramped up and down in time (FE rod): hysteresis against the "
                  "geometrical model, a(z) collapse", BeltRampParams, run,
                  terms=("gravity", "stretching", "bending", "twist", "surface_tension (optional)"),
                  check=check, cost=cost, resumable=True)
