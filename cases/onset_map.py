"""The onset map: V_c(H) from the meander stability against U_c(H) from steady coiling.

For each fall height of ``--H-min .. --H-max`` (``--points`` heights, uniform), the
coiling speed U_c and frequency Omega_c (steady-coiling solver, glued contact) and the onset
V_c, omega_c of :mod:`cases.meander_onset` at the same a0, U0. The seed's Fig. 1b plots U_c(H)
as the dashed line that bounds the straight pattern (V >= V_c); the collapse V_c/U_c tests
its claim V_c = U_c.

Parallel runs. The heights are independent and are dealt round-robin to workers, each with
its own meshes on ``MPI.COMM_SELF``:

* ``--workers N``: N local processes (``concurrent.futures``, spawn start method);
* ``mpirun -n K python -m solver.case onset_map ...``: one worker per MPI rank (mpi4py),
  so a larger sweep runs on a cluster unchanged. Rank 0 gathers the rows and writes the
  results. Every rank runs the command-line wrapper, which gives each its own temporary
  results folder and renames it into place when ``run`` returns; the ranks therefore
  return in order (each waits until the folders of the lower non-zero ranks are renamed,
  rank 0 last) so that rank 0's complete folder is the one left in place.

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
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cases.dragged_thread import H_RANGE
from cases.meander_onset import MeanderOnsetParams
from cases.meander_onset import _check as _check_onset
from postprocess import plot_folder
from solver import registry
from solver.errors import SolveError
from solver.params import ParameterError, Range, as_dict, param
from solver.results import write_csv, write_json

log = logging.getLogger(__name__)

COLUMNS = ["H", "U_c", "Omega_c", "R_c", "free_fall_speed", "V_c", "V_c_over_U_c", "omega_c",
           "omega_over_Omega_c", "evaluations", "wall_time_s", "worker"]


@dataclass(frozen=True)
class OnsetMapParams(MeanderOnsetParams):
    """Parameters of the onset map (the thread's --H is ignored: the range is swept)."""

    cells: int = param(40, "number of cells on the arc length", range=Range(2, 1e6, False, False))
    H_min: float = param(0.5, "first fall height", "(nu^2/g)^(1/3)", range=H_RANGE)
    H_max: float = param(1.4, "last fall height", "(nu^2/g)^(1/3)", range=H_RANGE)
    points: int = param(10, "number of heights", range=Range(1, 10000, False, False))
    workers: int = param(1, "local worker processes (under mpirun: one per rank, this is ignored)",
                         range=Range(1, 1024, False, False))


def _check(p: OnsetMapParams) -> None:
    _check_onset(p)
    if p.points > 1 and not p.H_max > p.H_min:
        raise ParameterError(f"--H-max must be greater than --H-min, got H_min={p.H_min}, H_max={p.H_max}")


def heights(p: OnsetMapParams) -> np.ndarray:
    """The fall heights of the map."""
    return np.linspace(p.H_min, p.H_max, p.points) if p.points > 1 else np.array([p.H_min])


def compute_heights(params: dict, Hs: list, worker: int, petsc_options: dict | None = None) -> list:
    """Rows of the map for the heights ``Hs``: one steady-coiling and one onset problem reused."""
    from solver.rod import exact
    from solver.rod.cli import disc_from, thread_from
    from solver.rod.onset import compute_onset
    from solver.rod.stability import MeanderStability
    from solver.rod.steady import SteadyCoiling, solve_robust

    p = OnsetMapParams(**params)
    disc = disc_from(p)
    coil, stab = None, None
    rows = []
    for H in Hs:
        t0 = time.perf_counter()
        pH = dataclasses.replace(p, H=float(H))
        th, _ = thread_from(pH)
        try:
            if coil is None:
                coil = SteadyCoiling(th, disc, petsc_options)
            else:
                coil.set_thread(th)
            sres, _ = solve_robust(coil)
            if stab is None:
                stab = MeanderStability(th, disc, petsc_options, nev=p.nev, target=p.target)
            else:
                stab.set_thread(th)
            o = compute_onset(stab, sres.U_c, p.V_hi_over_Uc, p.V_lo_over_Uc, p.scan_points, p.tol,
                              Omega_c=sres.Omega_c)
            rows.append({"H": float(H), "U_c": sres.U_c, "Omega_c": sres.Omega_c, "R_c": sres.R_c,
                         "free_fall_speed": exact.free_fall_speed(H, th.U0), "V_c": o.V_c,
                         "V_c_over_U_c": o.V_c / sres.U_c, "omega_c": o.omega_c,
                         "omega_over_Omega_c": o.omega_c / sres.Omega_c, "evaluations": o.evaluations,
                         "wall_time_s": time.perf_counter() - t0, "worker": worker})
        except (SolveError, ValueError) as e:
            log.warning("H=%g failed: %s", H, e)
            rows.append({"H": float(H), **{c: math.nan for c in COLUMNS[1:-2]},
                         "wall_time_s": time.perf_counter() - t0, "worker": worker, "error": str(e)})
    return rows


def _mpi():
    try:
        from mpi4py import MPI
    except ImportError:                       # pragma: no cover  (mpi4py is a dependency)
        return None
    return MPI.COMM_WORLD


def _wait_gone(paths, timeout: float = 120.0) -> None:
    t0 = time.time()
    while any(Path(q).exists() for q in paths):
        if time.time() - t0 > timeout:
            log.warning("onset_map: other ranks' result folders still present after %.0f s", timeout)
            return
        time.sleep(0.05)


def run(p: OnsetMapParams, ctx: registry.RunContext) -> dict:
    """Distribute the heights, gather the rows, write the map (rank 0)."""
    comm = _mpi()
    size = comm.Get_size() if comm is not None else 1
    rank = comm.Get_rank() if comm is not None else 0
    Hs = heights(p)
    params = as_dict(p)
    t0 = time.perf_counter()
    if size > 1:
        mode = f"mpi ({size} ranks)"
        folders = comm.allgather(str(ctx.out))
        mine = compute_heights(params, list(Hs[rank::size]), rank, ctx.petsc_options)
        gathered = comm.gather(mine, root=0)
        if rank != 0:
            # return after the lower non-zero ranks have renamed their (empty) folders
            _wait_gone(folders[1:rank])
            return {}
        rows = [r for part in gathered for r in part]
    elif p.workers > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor
        n = min(p.workers, len(Hs))
        mode = f"processes ({n} workers)"
        with ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("spawn")) as ex:
            futs = [ex.submit(compute_heights, params, list(Hs[w::n]), w, ctx.petsc_options) for w in range(n)]
            rows = [r for f in futs for r in f.result()]
    else:
        mode = "serial"
        rows = compute_heights(params, list(Hs), 0, ctx.petsc_options)
    wall = time.perf_counter() - t0
    rows.sort(key=lambda r: r["H"])
    failed = [{"H": r["H"], "error": r["error"]} for r in rows if "error" in r]
    if len(failed) == len(rows):
        raise SolveError(f"onset map: every height failed (first: H={failed[0]['H']:g}: {failed[0]['error']})")
    out = ctx.out
    write_csv(out / "onset_map.csv", COLUMNS, [[r[c] for c in COLUMNS] for r in rows])
    ratio = np.array([r["V_c_over_U_c"] for r in rows], dtype=float)
    wr = np.array([r["omega_over_Omega_c"] for r in rows], dtype=float)
    ok = np.isfinite(ratio)
    summary = {
        "params": params, "heights": [float(h) for h in Hs], "parallel": mode, "ranks_or_workers": max(size, 1)
        if size > 1 else (min(p.workers, len(Hs)) if p.workers > 1 else 1),
        "V_c_over_U_c_mean": float(np.mean(ratio[ok])), "V_c_over_U_c_min": float(np.min(ratio[ok])),
        "V_c_over_U_c_max": float(np.max(ratio[ok])),
        "omega_over_Omega_c_mean": float(np.mean(wr[ok])), "omega_over_Omega_c_min": float(np.min(wr[ok])),
        "omega_over_Omega_c_max": float(np.max(wr[ok])),
        "failed": failed, "wall_time_s": wall,
        "cpu_time_per_height_s": float(np.mean([r["wall_time_s"] for r in rows])),
        "converged": not failed,
    }
    write_json(out / "params.json", params)
    summary["files"] = ["onset_map.csv", "summary.json", "params.json"]
    summary = plot_folder(out, "onset_map", summary, draw=p.plots)
    print(f"onset map: {len(rows)} heights {p.H_min:g}..{p.H_max:g}, {mode}, {wall:.1f} s")
    print(f"  V_c/U_c in [{summary['V_c_over_U_c_min']:.4f}, {summary['V_c_over_U_c_max']:.4f}] "
          f"(mean {summary['V_c_over_U_c_mean']:.4f}); omega_c/Omega_c in "
          f"[{summary['omega_over_Omega_c_min']:.4f}, {summary['omega_over_Omega_c_max']:.4f}]"
          + (f"; {len(failed)} heights failed" if failed else ""))
    if size > 1:
        _wait_gone(folders[1:])
    return summary


registry.register("onset_map", "V_c(H) of meandering against U_c(H) of steady coiling, in parallel (processes/MPI)",
                  OnsetMapParams, run, terms=("gravity", "stretching", "bending", "twist"), check=_check)

