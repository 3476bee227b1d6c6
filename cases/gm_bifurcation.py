"""Bifurcation diagram of the geometrical model's periodic orbits (seed Fig. 5c, GM part).

Every periodic branch reachable from the attractors is continued in v = V/U_c by
pseudo-arclength with Newton shooting (:mod:`solver.gm.continuation`); stability comes
from the Floquet multipliers; folds (FP), period doublings (PD), tori (TR,
Neimark-Sacker) and symmetry-breaking points (SB) are detected by sign changes of test
functions and located to |dv| < 1e-11 (the discretisation error of the RK4 mesh, measured
by ``bench/bench_gm.py``, is what limits the digits). The branches born at SB and PD
points are followed by branch switching. Seeds: coarse sweeps up and down plus a
multi-start set of integrations (:mod:`solver.gm.analysis`), which is how attractors that
a sweep never enters (the W-pattern) are found.

Writes ``bifurcations.json`` (a list of {type, v, branch, period, multipliers}),
``branches.csv`` (all branches: branch, v, period, amplitude, multipliers, stable,
pattern), ``branches/<name>.csv``, ``summary.json`` (stable intervals of each branch,
seeds, timings: ``wall_time_s`` and its parts ``timings_s`` = {seeds, continuation}) and
``bifurcation_diagram.png``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

from postprocess import plot_folder
from solver.framework import registry
from solver.framework.params import Range, as_dict, exclusive, param
from solver.gm.cli import LawParams
from solver.gm.interrupt import interruptible


@dataclass(frozen=True)
class GMBifurcationParams(LawParams):
    """Parameters of ``gm_bifurcation``."""

    resonant: bool = param(False, "also continue resonant orbits (loops separated by several meanders, "
                           "0.66 < v < 0.82; slow: long periods)")
    depth: int = param(1, "levels of branch switching at SB/PD points", range=Range(0, 3, False, False))
    plots: bool = param(True, "write the PNG picture")


def check(p: GMBifurcationParams) -> None:
    """The curvature law is valid."""
    from solver.gm.cli import law_from
    exclusive(p, "b", "kappa_table", why="the table replaces the seed's fit")
    law_from(p)


@interruptible
def run(p: GMBifurcationParams, ctx: registry.RunContext) -> dict:
    """Continue all branches, locate bifurcations, write the results."""
    from solver.framework.results import write_columns, write_json
    from solver.gm.analysis import diagram
    from solver.gm.cli import law_from

    law = law_from(p)
    bar = None
    if ctx.progress:
        from tqdm import tqdm
        bar = tqdm(desc="gm_bifurcation", unit="point", leave=False)
    t0 = time.perf_counter()
    dg = diagram(law, h=p.h, max_depth=p.depth, resonant=p.resonant,
                 progress=(lambda: bar.update()) if bar is not None else None)
    wall = time.perf_counter() - t0
    if bar is not None:
        bar.close()
    bifs = sorted(dg.bifurcations, key=lambda b: (b.branch, b.v))
    write_json(ctx.out / "bifurcations.json", [b.as_dict() for b in bifs])
    (ctx.out / "branches").mkdir(exist_ok=True)
    allrows = []
    for br in dg.branches:
        rows = br.rows()
        for r in rows:
            r["branch"] = br.name
        write_columns(ctx.out / "branches" / f"{br.name}.csv",
                      {k: [r[k] for r in rows] for k in rows[0]})
        allrows.extend(rows)
    cols = ["branch"] + [k for k in allrows[0] if k != "branch"]
    write_columns(ctx.out / "branches.csv", {k: [r[k] for r in allrows] for k in cols})
    summary = dict(case="gm_bifurcation", law=law.describe(), params=as_dict(p),
                   branches=[dict(name=b.name, symmetric=b.sym, points=len(b.points),
                                  v_range=[min(q.v for q in b.points), max(q.v for q in b.points)],
                                  stable_intervals=b.stable_intervals(), origin=b.origin,
                                  found_by=sorted(b.found_by), ends=b.ends) for b in dg.branches],
                   bifurcations=[b.as_dict() for b in bifs], seeds=dg.seeds,
                   corrections=dg.corrections, wall_time_s=wall,
                   timings_s=dg.timings)
    write_json(ctx.out / "params.json", as_dict(p))
    return plot_folder(ctx.out, "gm_bifurcation", summary, draw=p.plots)


registry.register("gm_bifurcation", "geometrical model: continuation of periodic branches, Floquet stability, "
                  "fold/PD/torus/symmetry-breaking points", GMBifurcationParams, run,
                  terms=("geometrical_model",), check=check)
