"""The phase diagram of the stitch patterns in (H, V), from the time-dependent FE rod (seed Fig. 1b).

At each fall height of ``--H-min .. --H-max`` (``--H-points``, uniform) the belt is ramped up
(the seed's protocol: increasing V, each speed starting from the last state; see
:mod:`solver.studies.ramp`) over ``--v-points`` speeds V/U_c from ``--v-min`` to
``--v-max``, U_c(H) being the steady coiling speed at that height. The heights are
independent items of :func:`solver.framework.parallel.run_items`: ``--workers N`` local processes, or
``mpirun -n K`` ranks (any K); finished heights are kept in the resume folder, so an
interrupted diagram continues where it stopped.

Each boundary between two patterns met in increasing V is reported by the V/U_c midway
between the last speed of one and the first of the next, at each H; its spread over H
(max - min, and the standard deviation) answers the seed's claim that the boundaries are
horizontal lines in V/U_c.

Writes ``phase_diagram.csv`` (H, U_c, Omega_c, R_c, V, V_over_U_c, pattern,
frequency_over_Omega_c, wavelength, amplitude_over_R_c, touchdowns, wall_time_s, worker),
``summary.json`` (boundaries, their spread, the layout, costs), ``params.json`` and
``phase_diagram.png`` (the (H, V) plane with U_c(H) dashed, and the (H, V/U_c) plane).
"""
from __future__ import annotations

import dataclasses
import functools
import logging
from dataclasses import dataclass

import numpy as np

from solver.errors import SolveError
from solver.framework import parallel, registry
from solver.framework.params import ParameterError, Range, as_dict, param
from solver.rod.parameters import (
    BeltStepParams,
    BeltThreadParams,
    HeightSweepParams,
    check_belt_params,
    check_height_sweep,
)

log = logging.getLogger(__name__)

COLUMNS = ["H", "U_c", "Omega_c", "R_c", "V", "V_over_U_c", "pattern", "frequency_over_Omega_c", "wavelength",
           "amplitude_over_R_c", "touchdowns", "wall_time_s", "worker"]


@dataclass(frozen=True)
class PhaseDiagramParams(HeightSweepParams, BeltStepParams, BeltThreadParams):
    """Parameters of the phase diagram (no --H: the heights are swept)."""

    H_points: int = param(10, "number of heights", range=Range(1, 1000, False, False))
    v_min: float = param(0.075, "lowest belt speed, in U_c", range=Range(0, 3, False, True))
    v_max: float = param(1.2, "highest belt speed, in U_c", range=Range(0, 3, True, False))
    v_points: int = param(16, "number of belt speeds at each height", range=Range(2, 1000, False, False))


def check(p: PhaseDiagramParams) -> None:
    """Cross-field rules: ordered ranges, glued contact, no inertia, workers or mpirun."""
    check_belt_params(p)
    check_height_sweep(p, p.H_points)
    if not p.v_max > p.v_min:
        raise ParameterError(f"--v-max must exceed --v-min, got {p.v_max} and {p.v_min}")


def cost(p: PhaseDiagramParams) -> float:
    """Rough run time [s]: about 10 s per (H, V) point at 40 P3 cells, shared by the workers."""
    ranks = parallel.world()[2]
    w = max(ranks, p.workers)
    return 5.0 + 10.0 * p.cells * p.degree / 120 * p.v_points * p.H_points / min(w, p.H_points)


def speeds(p: PhaseDiagramParams) -> np.ndarray:
    """The belt speeds V/U_c of every height."""
    return np.linspace(p.v_min, p.v_max, p.v_points)


def compute_height(H: float, cache: dict, params: dict, petsc_options: dict | None = None) -> dict:
    """One height: the steady coil, then the belt ramped up over the speeds (rows of the diagram)."""
    from solver.rod.parameters import disc_from, thread_from
    from solver.rod.scenes import belt_io
    from solver.rod.scenes.belt import BeltOptions
    from solver.studies.ramp import run_ramp

    p = dataclasses.replace(PhaseDiagramParams(**params), H=float(H))
    th, _ = thread_from(p)
    ref = belt_io.prepare(th, disc_from(p), petsc_options)
    steps = [("up", float(v)) for v in speeds(p)]
    st = run_ramp(ref, steps, options=BeltOptions(tol=p.tol, order=p.order, measure_periods=p.measure_periods),
                  wait_periods=p.wait_periods, ramp_periods=p.ramp_periods, perturbation=p.perturbation,
                  petsc_options=petsc_options)
    rows = []
    for r in st.rows:
        rows.append({"H": float(H), "U_c": ref.U_c, "Omega_c": ref.Omega_c, "R_c": ref.R_c, "V": r["V"],
                     "V_over_U_c": r["V_over_U_c"], "pattern": r["pattern"],
                     "frequency_over_Omega_c": r.get("frequency_over_Omega_c"), "wavelength": r.get("wavelength"),
                     "amplitude_over_R_c": r.get("amplitude_over_R_c"), "touchdowns": r.get("touchdowns"),
                     "wall_time_s": r["wall_time_s"], "reason": r.get("reason", "")})
    return {"H": float(H), "rows": rows}


def boundaries(rows: list[dict]) -> dict:
    """Each transition between consecutive patterns in increasing V/U_c, per height, and its spread over H."""
    by_H: dict[float, list] = {}
    for r in rows:
        by_H.setdefault(r["H"], []).append(r)
    found: dict[str, list] = {}
    for H, rs in sorted(by_H.items()):
        rs = sorted(rs, key=lambda r: r["V_over_U_c"])
        for a, b in zip(rs[:-1], rs[1:]):
            if a["pattern"] != b["pattern"] and "failed" not in (a["pattern"], b["pattern"]):
                key = f"{a['pattern']} -> {b['pattern']}"
                found.setdefault(key, []).append((H, 0.5 * (a["V_over_U_c"] + b["V_over_U_c"])))
    out = {}
    for key, pts in found.items():
        v = np.array([x[1] for x in pts])
        out[key] = {"H": [x[0] for x in pts], "V_over_U_c": v.tolist(), "mean": float(v.mean()),
                    "spread": float(np.ptp(v)), "std": float(v.std()), "heights": len(pts)}
    return out


def run(p: PhaseDiagramParams, ctx: registry.RunContext) -> dict:
    """Distribute the heights, gather the rows, write the diagram (rank 0)."""
    from postprocess import plot_folder
    from solver.framework.results import write_csv, write_json

    Hs = np.linspace(p.H_min, p.H_max, p.H_points) if p.H_points > 1 else np.array([p.H_min])
    params = as_dict(p)
    sweep = parallel.run_items(functools.partial(compute_height, params=params, petsc_options=ctx.petsc_options),
                               [float(h) for h in Hs], workers=p.workers, resume_dir=ctx.resume_dir,
                               fingerprint={"params": params, "petsc": ctx.petsc_options},
                               catch=(SolveError, ValueError), progress=ctx.progress, desc="phase_diagram")
    if sweep is None:
        return {}
    rows, failed = [], []
    for o in sweep.outcomes:
        if o.error is not None:
            failed.append({"H": float(o.item), "error": o.error})
            continue
        for r in o.result["rows"]:
            rows.append({**r, "worker": o.worker})
    if not rows:
        raise SolveError(f"phase diagram: every height failed (first: H={failed[0]['H']:g}: {failed[0]['error']})")
    out = ctx.out
    write_csv(out / "phase_diagram.csv", COLUMNS + ["reason"], [[r.get(c) for c in COLUMNS + ["reason"]] for r in rows])
    bnd = boundaries(rows)
    n_pts = len(rows)
    summary = {"params": params, "heights": [float(h) for h in Hs], "speeds_over_U_c": speeds(p).tolist(),
               "boundaries": bnd, "points": n_pts, "failed_heights": failed, "parallel": sweep.layout,
               "ranks_or_workers": sweep.workers, "wall_time_s": sweep.wall_time_s, "resumed_heights": sweep.resumed,
               "points_per_minute": 60.0 * n_pts / max(sweep.wall_time_s, 1e-9),
               "patterns": sorted({r["pattern"] for r in rows}),
               "horizontal_boundaries": {k: v["spread"] for k, v in bnd.items()}}
    write_json(out / "params.json", params)
    summary["files"] = ["phase_diagram.csv", "summary.json", "params.json"]
    summary = plot_folder(out, "phase_diagram", summary, draw=p.plots)
    print(f"phase diagram: {len(Hs)} heights x {p.v_points} speeds, {sweep.layout}, {sweep.wall_time_s:.1f} s "
          f"({summary['points_per_minute']:.1f} points per minute)")
    for k, v in bnd.items():
        print(f"  {k:40s} V/U_c = {v['mean']:.3f}, spread over {v['heights']} heights {v['spread']:.3f}")
    return summary


registry.register("phase_diagram", "stitch patterns over (H, V) from the time-dependent rod, in parallel "
                  "(processes/MPI), boundaries in V/U_c (seed Fig. 1b)", PhaseDiagramParams, run,
                  terms=("gravity", "stretching", "bending", "twist", "surface_tension (optional)"), check=check,
                  cost=cost, resumable=True, parallel=True)
