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
Each change of pattern between two consecutive speeds is located by bisection to
``--refine-tol`` (each bisection run from the state on the side the ramp comes from;
:mod:`solver.studies.transitions`): ``transitions.json`` (``{"up": [{"from", "to",
"V_over_U_c", "lo", "hi", "resolved", ...}], "down": [...]}``); the refinement runs are rows
of ``ramp.csv`` with ``kind`` refine (``intervals.json`` is the grid's).

The defaults are the useful ramp: steps of 0.05 U_c from rest to 1.2 U_c (past the
straight thread at U_c) and back, at most 40 coiling periods at each speed (a speed's
pattern is measured after about 15 from its neighbour's state; the cap only costs where
a run does not settle), 24 cells (the patterns and frequencies of 40 cells to 1e-4).

Resumable: every finished run (and its final state) is saved next to the results folder;
the same command continues an interrupted ramp to the same result.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from solver.framework import registry
from solver.framework.params import ParameterError, Range, as_dict, param
from solver.rod.parameters import RampParams, check_belt_params, disc_from, thread_from

#: the most belt speeds of one ramp direction (a day of runs at a few seconds each)
MAX_SPEEDS = 1000


@dataclass(frozen=True)
class BeltRampParams(RampParams):
    """Parameters of the belt ramp (by default 49 speeds, each change of pattern located to 0.025 U_c)."""

    v_max: float = param(1.2, "highest belt speed, in U_c", range=Range(0, 3, True, False))
    dv: float = param(0.05, "belt-speed step, in U_c", range=Range(0, 1, True, False))
    fine_window: tuple[float, ...] = param((), "lo,hi: on the way up, also the speeds lo, lo + --fine-dv, ..., hi "
                                           "(a finer look at a window)", range=Range(0, 3, False, False),
                                           allow_empty=True)
    fine_dv: float = param(0.01, "belt-speed step inside --fine-window, in U_c", range=Range(0, 1, True, False))
    down: bool = param(True, "also ramp back down")
    plots: bool = param(True, "write the PNG pictures")


def check(p: BeltRampParams) -> None:
    """Cross-field rules: a whole number of steps, glued contact, no inertia."""
    check_belt_params(p)
    if not p.v_max > p.v_min:
        raise ParameterError(f"--v-max must exceed --v-min, got {p.v_max} and {p.v_min}")
    from solver.studies.ramp import schedule
    # the schedule is built before anything runs: a step far too fine would fill the memory
    for name, step, span in (("--dv", p.dv, p.v_max - p.v_min),
                             ("--fine-dv", p.fine_dv, (p.fine_window[1] - p.fine_window[0]) if len(p.fine_window) == 2
                              else 0.0)):
        if span / step > MAX_SPEEDS:
            raise ParameterError(f"{name}: at most {MAX_SPEEDS} speeds a ramp, got {span / step:.3g} "
                                 f"(step {step:g} over {span:g} U_c)")
    if p.fine_window and len(p.fine_window) != 2:
        raise ParameterError(f"--fine-window: give lo,hi, got {p.fine_window}")
    try:
        schedule(p.v_min, p.v_max, p.dv, p.down, tuple(p.fine_window) or None, p.fine_dv)
    except ValueError as e:
        raise ParameterError(f"--dv, --fine-window: {e}") from None


def cost(p: BeltRampParams) -> float:
    """Rough run time [s]: about 3 s per speed at 24 P3 cells (a pattern measured in about 15 periods)."""
    from solver.studies.ramp import schedule
    from solver.studies.transitions import bisection_runs
    n = len(schedule(p.v_min, p.v_max, p.dv, p.down, tuple(p.fine_window) or None, p.fine_dv)) \
        + 8 * bisection_runs(p.dv, p.refine_tol)
    return 5.0 + 3.0 * n * p.cells * p.degree / 72 * min(p.wait_periods, 15.0) / 15.0


def run(p: BeltRampParams, ctx: registry.RunContext) -> dict:
    """Ramp up and down, compare with the geometrical model, write the results."""
    from tqdm import tqdm

    from postprocess import plot_folder
    from solver.framework.results import write_columns, write_json
    from solver.rod.scenes import belt_io
    from solver.rod.scenes.belt import BeltOptions
    from solver.studies import ramp as R

    th, record = thread_from(p)
    ref = belt_io.prepare(th, disc_from(p), ctx.petsc_options)
    steps = R.schedule(p.v_min, p.v_max, p.dv, p.down, tuple(p.fine_window) or None, p.fine_dv)
    params = {**as_dict(p), **record}
    meta = {"case": "belt_ramp", "params": {k: v for k, v in params.items() if k != "plots"}}
    run_at = R.belt_run_at(ref, options=BeltOptions(tol=p.tol, order=p.order, measure_periods=p.measure_periods),
                           wait_periods=p.wait_periods, ramp_periods=p.ramp_periods, perturbation=p.perturbation,
                           petsc_options=ctx.petsc_options)
    journal = R.journaled(run_at, ctx.resume_dir, meta)
    bar = tqdm(total=len(steps), disable=not ctx.progress, desc="belt_ramp", unit="speed")
    t0 = time.perf_counter()
    try:
        ramps = R.up_down(journal, [v for d, v in steps if d == "up"], tol=p.refine_tol or None,
                          down=[v for d, v in steps if d == "down"] if p.down else False,
                          on_run=lambda r: bar.update(r.kind == "grid"))
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    out = ctx.out
    rows = R.table_rows(ramps)
    write_columns(out / "ramp.csv", {k: np.array([r.get(k) for r in rows], dtype=object) for k in R.ROW_KEYS})
    iv = {"up": R.intervals(rows, "up"), "down": R.intervals(rows, "down") if p.down else []}
    write_json(out / "intervals.json", iv)
    tr = {d: [t.as_dict() for t in ramps[d].transitions] if d in ramps else [] for d in ("up", "down")}
    write_json(out / "transitions.json", {**tr, "tolerance": p.refine_tol})
    gm = R.gm_sweep_on(steps, p.down)
    write_json(out / "gm_intervals.json", gm)
    files = ["ramp.csv", "intervals.json", "transitions.json", "gm_intervals.json", "params.json"]
    prof = R.profiles(ramps)
    files += R.write_profiles(out / "radius_profiles.csv", prof)
    write_json(out / "params.json", params)
    grid = R.grid_outcomes(rows)
    n_new = len(rows) - journal.replayed
    summary = dict(intervals=iv, transitions=tr, gm_intervals=gm, agreement_with_gm=R.agreement(grid, gm),
                   radius_collapse=R.radius_collapse(prof, th.a0), U_c=ref.U_c, Omega_c=ref.Omega_c, R_c=ref.R_c,
                   T_c=ref.T_c, steps=len(grid), refinement_runs=sum(r["kind"] == "refine" for r in rows),
                   continued_runs=sum(r["attempt"] > 0 for r in rows), resumed_steps=journal.replayed,
                   failed=[r["V_over_U_c"] for r in rows if r["pattern"] == "failed"],
                   not_periodic=[r["V_over_U_c"] for r in rows if r["pattern"] == "not_periodic"],
                   wall_time_s=wall, wall_time_per_step_s=wall / max(n_new, 1),
                   refinement_time_share=R.refinement_share(rows), params=params,
                   files=sorted(["summary.json", *files]))
    summary = plot_folder(out, "belt_ramp", summary, draw=p.plots)
    _report(summary, rows)
    return summary


def _report(s: dict, rows) -> None:
    print(f"belt ramp: {s['steps']} speeds, {s['refinement_runs']} refinement runs, {s['continued_runs']} continued "
          f"({s['resumed_steps']} resumed), U_c = {s['U_c']:.6g}, {s['wall_time_s']:.1f} s")
    for r in rows:
        f = r.get("frequency_over_Omega_c")
        print(f"  {r['direction']:4s} {'' if r['kind'] == 'grid' else '(refine) '}v = {r['V_over_U_c']:.4f}  "
              f"{r['pattern']:20s}" + (f"  f/Omega_c = {f:.4f}" if f else ""))
    for d in ("up", "down"):
        print(f"  {d}: rod {s['intervals'][d]}")
        print(f"  {d}: GM  {s['gm_intervals'][d]}")
        for t in s["transitions"][d]:
            print(f"  {d}: {t['from']} -> {t['to']} at V/U_c = {t['V_over_U_c']:.4f} (bracket {t['lo']:.4f}.."
                  f"{t['hi']:.4f}{'' if t['resolved'] else ', unresolved: ' + t['reason']})")


registry.register("belt_ramp", "belt speed ramped up and down in time (FE rod): hysteresis against the "
                  "geometrical model, a(z) collapse", BeltRampParams, run,
                  terms=("gravity", "stretching", "bending", "twist", "surface_tension (optional)"),
                  check=check, cost=cost, resumable=True)
