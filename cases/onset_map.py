"""The onset map: V_c(H) from the meander stability against U_c(H) from steady coiling.

For each fall height of ``--H-min .. --H-max`` (``--points`` heights, uniform), the
coiling speed U_c and frequency Omega_c (steady-coiling solver, glued contact) and the onset
V_c, omega_c of :mod:`cases.meander_onset` at the same a0, U0. The seed's Fig. 1b plots U_c(H)
as the dashed line that bounds the straight pattern (V >= V_c); the collapse V_c/U_c tests
its claim V_c = U_c.

Parallel runs. The heights are independent items of :func:`solver.framework.parallel.run_items`:

* ``--workers N``: N local processes (spawn start method), each with its own meshes;
* ``mpirun -n K python -m solver.case onset_map ...``: the heights are dealt round-robin
  to the K ranks (any K, also more ranks than heights), each on ``MPI.COMM_SELF``; rank 0
  gathers the rows, writes the results folder and prints.

Each process reuses one steady-coiling and one stability problem for all its heights.
Finished heights are kept in the resume folder, so an interrupted map continues where it
stopped when run again with the same parameters.

A height whose solve fails is recorded with its error and NaN values; the run fails only if
every height fails. Writes ``onset_map.csv`` (H, U_c, Omega_c, R_c, free_fall_speed, V_c,
V_c_over_U_c, omega_c, omega_over_Omega_c, evaluations, wall_time_s, worker),
``summary.json`` (mean and spread of V_c/U_c and omega_c/Omega_c, failures, parallel
layout, timings), ``params.json`` and ``onset_map.png``.
"""
from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass

import numpy as np

from postprocess import plot_folder
from solver.errors import SolveError
from solver.framework import parallel, registry
from solver.framework.params import Range, as_dict, param
from solver.framework.results import write_csv, write_json
from solver.rod.parameters import (
    DiscParams,
    HeightSweepParams,
    OnsetSearchParams,
    ThreadParams,
    check_height_sweep,
    check_onset_params,
)

log = logging.getLogger(__name__)

COLUMNS = ["H", "U_c", "Omega_c", "R_c", "free_fall_speed", "V_c", "V_c_over_U_c", "omega_c",
           "omega_over_Omega_c", "evaluations", "wall_time_s", "worker"]


@dataclass(frozen=True)
class OnsetMapParams(HeightSweepParams, OnsetSearchParams, ThreadParams, DiscParams):
    """Parameters of the onset map (no --H, --H-si: the range --H-min..--H-max is swept)."""

    cells: int = param(40, "number of cells on the arc length", range=Range(2, 1e6, False, False))
    points: int = param(10, "number of heights", range=Range(1, 10000, False, False))


def _check(p: OnsetMapParams) -> None:
    check_onset_params(p)
    check_height_sweep(p, p.points)


def cost(p: OnsetMapParams) -> float:
    """Rough run time [s]: about 3 s per height at 40 P3 cells, shared by the workers."""
    per_height = 3.0 * (p.cells * p.degree / 120) * (p.scan_points + 25) / 35 * p.nev / 30
    return 5.0 + per_height * p.points / min(p.workers, p.points)


def heights(p: OnsetMapParams) -> np.ndarray:
    """The fall heights of the map."""
    return np.linspace(p.H_min, p.H_max, p.points) if p.points > 1 else np.array([p.H_min])


def compute_height(H: float, cache: dict, params: dict, petsc_options: dict | None = None) -> dict:
    """One row of the map: U_c, Omega_c, R_c of steady coiling and the onset V_c, omega_c at height H.

    ``cache`` keeps the steady-coiling and stability problems of this process for its next
    height (see :func:`solver.framework.parallel.run_items`).
    """
    from solver.reference import exact
    from solver.rod.parameters import disc_from, thread_from
    from solver.rod.scenes.onset import compute_onset
    from solver.rod.scenes.stability import MeanderStability
    from solver.rod.scenes.steady import SteadyCoiling, solve_robust

    pH = dataclasses.replace(OnsetMapParams(**params), H=float(H))
    th, _ = thread_from(pH)
    if "coil" not in cache:
        cache["coil"] = SteadyCoiling(th, disc_from(pH), petsc_options)
    else:
        cache["coil"].set_thread(th)
    sres, _ = solve_robust(cache["coil"])
    if "stab" not in cache:
        cache["stab"] = MeanderStability(th, disc_from(pH), petsc_options, nev=pH.nev, target=pH.target)
    else:
        cache["stab"].set_thread(th)
    o = compute_onset(cache["stab"], sres.U_c, pH.V_hi_over_Uc, pH.V_lo_over_Uc, pH.scan_points, pH.tol,
                      Omega_c=sres.Omega_c)
    return {"H": float(H), "U_c": sres.U_c, "Omega_c": sres.Omega_c, "R_c": sres.R_c,
            "free_fall_speed": exact.free_fall_speed(H, th.U0), "V_c": o.V_c,
            "V_c_over_U_c": o.V_c / sres.U_c, "omega_c": o.omega_c,
            "omega_over_Omega_c": o.omega_c / sres.Omega_c, "evaluations": o.evaluations}


def _row(o: parallel.Outcome) -> dict:
    if o.error is not None:
        log.warning("H=%g failed: %s", o.item, o.error)
        row = {"H": float(o.item), **{c: math.nan for c in COLUMNS[1:-2]}, "error": o.error}
    else:
        row = dict(o.result)
    row.update(wall_time_s=o.wall_time_s, worker=o.worker)
    return row


def run(p: OnsetMapParams, ctx: registry.RunContext) -> dict:
    """Distribute the heights, gather the rows, write the map (rank 0)."""
    Hs = heights(p)
    params = as_dict(p)
    sweep = parallel.run_case_items(compute_height, [float(h) for h in Hs], params, ctx, workers=p.workers,
                                    desc="onset_map")
    if sweep is None:
        return {}                     # an MPI rank other than 0: rank 0 writes the results
    rows = [_row(o) for o in sweep.outcomes]
    wall, mode = sweep.wall_time_s, sweep.layout
    failed = [{"H": r["H"], "error": r["error"]} for r in rows if "error" in r]
    if len(failed) == len(rows):
        raise SolveError(f"onset map: every height failed (first: H={failed[0]['H']:g}: {failed[0]['error']})")
    out = ctx.out
    write_csv(out / "onset_map.csv", COLUMNS, [[r[c] for c in COLUMNS] for r in rows])
    ratio = np.array([r["V_c_over_U_c"] for r in rows], dtype=float)
    wr = np.array([r["omega_over_Omega_c"] for r in rows], dtype=float)
    ok = np.isfinite(ratio)
    summary = {
        "params": params, "heights": [float(h) for h in Hs], "parallel": mode, "ranks_or_workers": sweep.workers,
        "V_c_over_U_c_mean": float(np.mean(ratio[ok])), "V_c_over_U_c_min": float(np.min(ratio[ok])),
        "V_c_over_U_c_max": float(np.max(ratio[ok])),
        "omega_over_Omega_c_mean": float(np.mean(wr[ok])), "omega_over_Omega_c_min": float(np.min(wr[ok])),
        "omega_over_Omega_c_max": float(np.max(wr[ok])),
        "failed": failed, "wall_time_s": wall, "resumed_heights": sweep.resumed,
        "cpu_time_per_height_s": float(np.mean([r["wall_time_s"] for r in rows])),
        "converged": not failed,
    }
    write_json(out / "params.json", params)
    summary["files"] = ["onset_map.csv", "summary.json", "params.json"]
    summary = plot_folder(out, "onset_map", summary, draw=p.plots)
    print(f"onset map: {len(rows)} heights {p.H_min:g}..{p.H_max:g}, {mode}, {wall:.1f} s"
          + (f" ({sweep.resumed} resumed)" if sweep.resumed else ""))
    print(f"  V_c/U_c in [{summary['V_c_over_U_c_min']:.4f}, {summary['V_c_over_U_c_max']:.4f}] "
          f"(mean {summary['V_c_over_U_c_mean']:.4f}); omega_c/Omega_c in "
          f"[{summary['omega_over_Omega_c_min']:.4f}, {summary['omega_over_Omega_c_max']:.4f}]"
          + (f"; {len(failed)} heights failed" if failed else ""))
    return summary


registry.register("onset_map", "V_c(H) of meandering against U_c(H) of steady coiling, in parallel (processes/MPI)",
                  OnsetMapParams, run, terms=("gravity", "stretching", "bending", "twist"), check=_check,
                  resumable=True, cost=cost, parallel=True)

