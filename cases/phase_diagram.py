"""The phase diagram of the stitch patterns in (H, V) from the time-dependent FE rod, with its hysteresis (Fig. 1b).

At each fall height of ``--H-min .. --H-max`` (``--H-points``, uniform) the belt is ramped
up over ``--v-points`` speeds V/U_c from ``--v-min`` to ``--v-max`` and back down from the
top (the seed's protocol: each speed from the last state), U_c(H) being the steady coiling
speed at that height; each change of pattern between two consecutive speeds is located by
bisection to ``--refine-tol`` (in U_c), each bisection run starting from the state on the
side the ramp comes from (:mod:`solver.studies.phase`, :mod:`solver.studies.transitions`).
The heights are items of :func:`solver.framework.parallel.run_items`, handed out as workers
become free (``--workers N`` local processes, or ``mpirun -n K`` ranks, any K); every run
of a height is kept in the resume folder, so an interrupted diagram continues where it
stopped, to the same result.

Writes ``phase_diagram.csv`` (one row per run: H, U_c, Omega_c, R_c, V, V_over_U_c,
direction, kind (grid or refine), pattern (``failed`` with its reason), frequency_over_Omega_c,
wavelength, amplitude_over_R_c, touchdowns, ..., wall_time_s, worker, reason),
``boundaries.json`` (``{"up": [{"from", "to", "V_over_U_c": {H: v}, "mean", "spread", ...}],
"down": [...], "hysteresis": [...]}``), ``summary.json`` (the boundaries, the costs: points per
minute, the share of time spent at transitions, the busy time of each worker),
``params.json``, and the pictures ``phase_diagram_V.png`` (the (H, V) plane, U_c(H) dashed)
and ``phase_diagram_V_over_Uc.png`` (the (H, V/U_c) plane), up and down side by side, the
bistable bands shaded.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

from solver.errors import SolveError
from solver.framework import parallel, registry
from solver.framework.params import ParameterError, Range, as_dict, param
from solver.rod.parameters import (
    HeightSweepParams,
    RampParams,
    check_belt_params,
    check_height_sweep,
)


@dataclass(frozen=True)
class PhaseDiagramParams(HeightSweepParams, RampParams):
    """Parameters of the phase diagram (no --H: the heights are swept)."""

    H_points: int = param(10, "number of heights", range=Range(1, 1000, False, False))
    v_max: float = param(1.1, "highest belt speed, in U_c", range=Range(0, 3, True, False))
    v_points: int = param(16, "number of belt speeds at each height", range=Range(2, 1000, False, False))


def check(p: PhaseDiagramParams) -> None:
    """Cross-field rules: ordered ranges, glued contact, no inertia, workers or mpirun."""
    check_belt_params(p)
    check_height_sweep(p, p.H_points)
    if not p.v_max > p.v_min:
        raise ParameterError(f"--v-max must exceed --v-min, got {p.v_max} and {p.v_min}")


def cost(p: PhaseDiagramParams) -> float:
    """Rough run time [s]: about 3 s per run at 24 P3 cells, 4 transitions a ramp, shared by the workers."""
    from solver.studies.transitions import bisection_runs

    w = max(parallel.world()[2], p.workers)
    runs = (2 * p.v_points - 1) + 8 * bisection_runs((p.v_max - p.v_min) / (p.v_points - 1), p.refine_tol)
    return 5.0 + 3.0 * p.cells * p.degree / 72 * runs * p.H_points / min(w, p.H_points)


def run(p: PhaseDiagramParams, ctx: registry.RunContext) -> dict:
    """Distribute the heights, gather the rows and transitions, write the diagram (rank 0)."""
    import numpy as np

    from postprocess import plot_folder
    from solver.framework.results import write_csv, write_json
    from solver.studies import phase
    from solver.studies.ramp import scene_version

    Hs = np.linspace(p.H_min, p.H_max, p.H_points) if p.H_points > 1 else np.array([p.H_min])
    params = as_dict(p)
    fn = functools.partial(phase.compute_height, params_type=PhaseDiagramParams, params=params,
                           petsc_options=ctx.petsc_options, resume_dir=ctx.resume_dir)
    sweep = parallel.run_items(fn, [float(h) for h in Hs], workers=p.workers, resume_dir=ctx.resume_dir,
                               fingerprint={"params": phase.identity(params), "petsc": ctx.petsc_options,
                                            "scene": scene_version()},
                               catch=(SolveError, ValueError), progress=ctx.progress, desc="phase_diagram")
    if sweep is None:
        return {}
    heights, failed = [], []
    for o in sweep.outcomes:
        if o.error is not None:
            failed.append({"H": float(o.item), "error": o.error})
            continue
        heights.append(o.result)
        for r in o.result["rows"]:
            r["worker"] = o.worker
    if not heights:
        raise SolveError(f"phase diagram: every height failed (first: H={failed[0]['H']:g}: {failed[0]['error']})")
    out = ctx.out
    rows = [r for h in heights for r in h["rows"]]
    write_csv(out / "phase_diagram.csv", list(phase.COLUMNS), [[r.get(c) for c in phase.COLUMNS] for r in rows])
    bnd = phase.boundaries(heights, p.refine_tol or None)
    write_json(out / "boundaries.json", bnd)
    cost_ = phase.timing(sweep)
    summary = {"params": params, "heights": [float(h) for h in Hs],
               "speeds_over_U_c": phase.speeds(p.v_min, p.v_max, p.v_points),
               "U_c": {phase.height_key(h["H"]): h["U_c"] for h in heights}, "boundaries": bnd,
               "failed_heights": failed, "parallel": sweep.layout, "ranks_or_workers": sweep.workers,
               "wall_time_s": sweep.wall_time_s, "resumed_heights": sweep.resumed, **cost_,
               "failed_runs": sum(r["pattern"] == "failed" for r in rows),
               "not_periodic_runs": sum(r["pattern"] == "not_periodic" for r in rows),
               "patterns": sorted({r["pattern"] for r in rows}),
               "horizontal_boundaries": {d: {f"{b['from']} -> {b['to']}": b["spread"] for b in bnd[d]}
                                         for d in ("up", "down")}}
    write_json(out / "params.json", params)
    summary["files"] = ["phase_diagram.csv", "boundaries.json", "summary.json", "params.json"]
    summary = plot_folder(out, "phase_diagram", summary, draw=p.plots)
    _report(summary, len(Hs), p.v_points)
    return summary


def _report(s: dict, n_h: int, n_v: int) -> None:
    lb = s["load_balance"]
    print(f"phase diagram: {n_h} heights x {n_v} speeds up and down, {s['points']} runs ({s['refinement_points']} "
          f"at transitions, {100 * (s['transition_time_share'] or 0):.0f} % of the run time), {s['parallel']}, "
          f"{s['wall_time_s']:.1f} s ({s['points_per_minute']:.1f} points per minute)")
    print("  busy time per worker: " + ", ".join(f"{w}: {d['busy_s']:.0f} s ({d['items']} heights)"
                                                 for w, d in lb["workers"].items()))
    for d in ("up", "down"):
        for b in s["boundaries"][d]:
            where = f"V/U_c = {b['mean']:.3f}, spread {b['spread']:.3f} over {b['heights']} heights" \
                if b["mean"] is not None else "unresolved"
            extra = f", {len(b['unresolved'])} unresolved" if b["unresolved"] else ""
            print(f"  {d:4s} {b['from'] + ' -> ' + b['to']:45s} {where}{extra}")
    for h in s["boundaries"]["hysteresis"]:
        if h["mean"] is not None:
            print(f"  hysteresis {h['up']:40s} width {h['mean']:.3f} ({h['min']:.3f}..{h['max']:.3f})")


registry.register("phase_diagram", "stitch patterns over (H, V) from the time-dependent rod, up and down with each "
                  "transition refined, in parallel (processes/MPI), boundaries in V/U_c (seed Fig. 1b)",
                  PhaseDiagramParams, run,
                  terms=("gravity", "stretching", "bending", "twist", "surface_tension (optional)"), check=check,
                  cost=cost, resumable=True, parallel=True)
