"""The branch of steady dragged threads against the belt speed, by pseudo-arclength continuation.

From ``--V-max-over-Uc`` times the coiling speed down to ``--V-min-over-Uc`` times it (U_c
from the steady-coiling solver at the same H, a0, U0), the belt speed becomes an unknown and
each step solves the 18-unknown problem of :mod:`solver.rod.scenes.dragged` with a
pseudo-arclength row on the scaled contact scalars (ln V, x_c/H, L/H): the branch can pass
folds in V (the CSV then lists V going back and forth, in arclength order, and
``summary.json`` lists the folds found).

Also the seed's Fig. 2: the radius profile a(z) of the dragged solutions at the speeds
``--profiles-at`` (in units of U_c), against the steady-coiling a(z). The study is
:mod:`solver.studies.dragged_sweep`.

Writes ``branch.csv`` (V, V_over_U_c, contact_x, heel_angle, heel_length, heel_height,
tension_contact, N_x, L, U_contact, a_contact, newton_iterations, power_relative_error),
``summary.json`` (U_c, Omega_c, R_c, the folds, the speed where the belt tension changes sign
and where the backward heel appears), ``params.json``, ``profiles/<V>.csv``, ``branch.png``
and ``radius_profiles.png``.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from postprocess import plot_folder
from solver.framework import registry
from solver.framework.params import POSITIVE, ParameterError, Range, as_dict, param
from solver.framework.results import write_columns, write_csv, write_json
from solver.rod.parameters import H_RANGE, LEN, DiscParams, ThreadParams, check_dragged_params, disc_from, thread_from


@dataclass(frozen=True)
class DraggedSweepParams(ThreadParams, DiscParams):
    """Parameters of the continuation in belt speed."""

    H: float = param(0.8, "fall height (nozzle to belt)", LEN, range=H_RANGE)
    V_max_over_Uc: float = param(3.0, "first belt speed, in units of the coiling speed U_c", range=POSITIVE)
    V_min_over_Uc: float = param(0.2, "last belt speed, in units of U_c", range=POSITIVE)
    ds_max: float = param(0.04, "largest arclength step (on ln V, x_c/H, L/H)", range=Range(0, 1, True, False))
    profiles_at: tuple[float, ...] = param((0.3, 0.6, 0.9, 1.2, 2.0, 3.0),
                                           "belt speeds (units of U_c) for the a(z) comparison ('' = none)",
                                           range=Range(0, 100, True, False), allow_empty=True)
    meanders_at: tuple[float, ...] = param((0.6, 0.9), "belt speeds below V_c (V_c < U_c: units of U_c) for "
                                           "nonlinear quasi-static runs whose time-averaged a(z) joins the "
                                           "comparison ('' = none)", range=Range(0, 1, True, True), allow_empty=True)
    meander_time: float = param(60.0, "duration of each nonlinear run", "(nu/g^2)^(1/3)",
                                range=Range(0, 1e5, False, True))
    plots: bool = param(True, "write the PNG pictures")


def _check(p: DraggedSweepParams) -> None:
    check_dragged_params(p)
    if not p.V_max_over_Uc > p.V_min_over_Uc:
        raise ParameterError("--V-max-over-Uc must exceed --V-min-over-Uc, got "
                             f"{p.V_max_over_Uc} and {p.V_min_over_Uc}")


def cost(p: DraggedSweepParams) -> float:
    """Rough run time [s] at 80 P3 cells.

    About 0.1 s per branch point, 0.3 s per profile, and 0.5 s per unit of simulated time in each meander run.
    """
    scale = p.cells * p.degree / 240
    branch = 0.1 * math.log(p.V_max_over_Uc / p.V_min_over_Uc) / p.ds_max
    meanders = len(p.meanders_at) * 0.5 * p.meander_time
    return 5.0 + scale * (branch + 0.3 * len(p.profiles_at) + meanders)


def run(p: DraggedSweepParams, ctx: registry.RunContext) -> dict:
    """Steady coiling for U_c, then the branch and the profiles (:func:`solver.studies.dragged_sweep.sweep`)."""
    from solver.studies.dragged_sweep import COLUMNS, sweep

    th, record = thread_from(p)
    t0 = time.perf_counter()
    res = sweep(th, disc_from(p), p.V_max_over_Uc, p.V_min_over_Uc, ds_max=p.ds_max, profiles_at=p.profiles_at,
                meanders_at=p.meanders_at, meander_time=p.meander_time, petsc_options=ctx.petsc_options,
                progress=ctx.progress)
    out, U_c, V = ctx.out, res.U_c, res.column("V")
    write_csv(out / "branch.csv", COLUMNS, res.rows)
    (out / "profiles").mkdir(exist_ok=True)
    for name, cols in res.files.items():
        write_columns(out / "profiles" / name, cols)
    reached = float(V.min())
    summary = {
        "params": {**as_dict(p), **record}, "U_c": U_c, "Omega_c": res.Omega_c, "R_c": res.R_c,
        "points": len(res.rows), "V_first": float(V[0]), "V_last": float(V[-1]), "V_min_reached": reached,
        "reached_V_min": bool(reached <= p.V_min_over_Uc * U_c * (1 + 1e-9)),
        "folds_V": res.folds_V, "folds_V_over_U_c": [f / U_c for f in res.folds_V],
        "tension_sign_change_V_over_U_c": [c / U_c for c in res.tension_changes_V],
        "backward_heel_appears_V_over_U_c": [c / U_c for c in res.heel_appears_V],
        "a_of_z_max_relative_deviation_from_coiling": res.a_deviation,
        "power_relative_error_max": float(np.nanmax(res.column("power_relative_error"))),
        "meanders": res.meanders,
        "timings_s": {"branch": res.t_branch, "total": time.perf_counter() - t0},
        "wall_time_s": time.perf_counter() - t0, "converged": True,
    }
    write_json(out / "params.json", summary["params"])
    summary["files"] = ["branch.csv", "summary.json", "params.json", "profiles/"]
    summary = plot_folder(out, "dragged_sweep", summary, draw=p.plots)
    print(f"dragged sweep H={th.H:g}: {len(res.rows)} points, V/U_c from {V[0] / U_c:.3g} to {V[-1] / U_c:.3g} "
          f"(U_c = {U_c:.6g}); branch {res.t_branch:.1f} s, total {time.perf_counter() - t0:.1f} s")
    for m in res.meanders:
        if "error" in m:
            print(f"  meanders at V/U_c = {m['V_over_U_c']:.3g}: run failed ({m['error']})")
            continue
        print(f"  meanders at V/U_c = {m['V_over_U_c']:.3g}: arrival speed {m['U_contact_mean_over_U_c']:.4f} U_c, "
              f"lateral amplitude {m['y_amplitude']:.4g}, frequency {m['frequency_over_Omega_c']:.3f} Omega_c, "
              f"a(z) within {100 * m['a_of_z_max_relative_deviation_from_coiling']:.2f} % of coiling")
    print(f"  folds at V/U_c = {summary['folds_V_over_U_c']}; belt tension changes sign at V/U_c = "
          f"{summary['tension_sign_change_V_over_U_c']}; backward heel from V/U_c = "
          f"{summary['backward_heel_appears_V_over_U_c']}")
    return summary


registry.register("dragged_sweep", "steady dragged thread: pseudo-arclength branch in the belt speed V",
                  DraggedSweepParams, run, terms=("gravity", "stretching", "bending", "twist"), check=_check,
                  cost=cost)
