"""The phase diagram of the stitch patterns from the rod: ramps up and down at each height, boundaries.

At each fall height the steady coil gives U_c(H); the belt is ramped up over the speeds
V/U_c of the diagram and back down from the top (the seed's protocol, each speed from the
previous final state), every change of pattern located by bisection to the tolerance
(:func:`solver.studies.ramp.up_down`, :mod:`solver.studies.transitions`). A height is one item
of :func:`solver.framework.parallel.run_items`; its runs are journaled under the resume folder
(:class:`~solver.studies.transitions.Journal`), so an interrupted height continues from its
last finished run, to the same result.

:func:`boundaries` gathers the transitions met in each direction over the heights: the
located V/U_c at every height where a transition occurs, their mean and spread (max - min:
the seed's claim is that the boundaries are horizontal lines in V/U_c), and, for each pair
of patterns met both ways (A -> B up, B -> A down), the hysteresis width at each height and
the bistable band between the two thresholds.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

#: the columns of phase_diagram.csv
COLUMNS = ("H", "U_c", "Omega_c", "R_c", "V", "V_over_U_c", "direction", "kind", "attempt", "pattern",
           "frequency_over_Omega_c", "wavelength", "amplitude_over_R_c", "touchdowns", "touchdowns_per_period",
           "status", "retries", "wall_time_s", "cpu_time_s", "worker", "reason")


def height_key(H: float) -> str:
    """The key of a height in boundaries.json: ``f"{H:g}"`` of H rounded to 10 digits (0.7, not 0.7000000000000001)."""
    return f"{round(float(H), 10):g}"


#: parameters that do not change a height's runs (a resume with other values replays them)
NOT_IDENTITY = ("workers", "plots")


def identity(params: dict) -> dict:
    """The parameters that identify a height's runs (for the resume journal)."""
    return {k: v for k, v in params.items() if k not in NOT_IDENTITY}


def compute_height(H: float, cache: dict, *, params_type, params: dict, petsc_options: dict | None = None,
                   resume_dir: Path | None = None) -> dict:
    """One height: the steady coil, the ramps up and down with their transitions, the rows.

    Args:
        H: the fall height.
        cache: the worker's cache (unused: each height builds its own thread).
        params_type: the case's parameter dataclass (thread, mesh, steps, speeds).
        params: the case's parameters (as_dict), with ``v_min``, ``v_max``, ``v_points``,
            ``refine_tol``, ``wait_periods``, ``ramp_periods``, ``perturbation``, ``tol``, ``order``,
            ``measure_periods`` and the thread's.
        petsc_options: PETSc options of every solve.
        resume_dir: where the height's journal goes (None: not resumable).

    Returns:
        ``{"H", "U_c", "Omega_c", "R_c", "rows", "transitions": {"up": [...], "down": [...]},
        "replayed", "runs"}``.
    """
    from solver.rod.parameters import disc_from, thread_from
    from solver.rod.scenes import belt_io
    from solver.rod.scenes.belt import BeltOptions
    from solver.studies.ramp import belt_run_at, journaled, table_rows, up_down

    p = dataclasses.replace(params_type(**params), H=float(H))
    th, _ = thread_from(p)
    ref = belt_io.prepare(th, disc_from(p), petsc_options)
    run_at = belt_run_at(ref, options=BeltOptions(tol=p.tol, order=p.order, measure_periods=p.measure_periods),
                         wait_periods=p.wait_periods, ramp_periods=p.ramp_periods, perturbation=p.perturbation,
                         petsc_options=petsc_options, profiles=False)
    folder = None if resume_dir is None else Path(resume_dir) / f"height-{height_key(H)}"
    journal = journaled(run_at, folder, {"H": float(H), "params": identity(params), "petsc": petsc_options})
    ramps = up_down(journal, speeds(p.v_min, p.v_max, p.v_points), down=True, tol=p.refine_tol or None)
    rows = []
    for r in table_rows(ramps):
        rows.append({**{k: r.get(k) for k in COLUMNS}, "H": float(H), "U_c": ref.U_c, "Omega_c": ref.Omega_c,
                     "R_c": ref.R_c, "V": r["V_over_U_c"] * ref.U_c, "reason": r.get("reason") or ""})
    return {"H": float(H), "U_c": ref.U_c, "Omega_c": ref.Omega_c, "R_c": ref.R_c, "rows": rows,
            "transitions": {d: [t.as_dict() for t in ramps[d].transitions] for d in ramps},
            "replayed": journal.replayed, "runs": len(rows)}


def speeds(v_min: float, v_max: float, n: int) -> list[float]:
    """The grid speeds V/U_c of every height (rounded to 12 digits)."""
    return [round(float(v), 12) for v in np.linspace(v_min, v_max, n)]


def boundaries(heights: list[dict], tol: float | None = None) -> dict:
    """The transitions of each direction over the heights (boundaries.json).

    Args:
        heights: the results of :func:`compute_height` (any order).
        tol: the refinement tolerance (recorded).

    Returns:
        ``{"up": [...], "down": [...], "hysteresis": [...], "tolerance": tol}``: each entry of
        a direction is one transition ``{"from", "to", "V_over_U_c": {H: v}, "bracket": {H:
        [lo, hi]}, "mean", "spread", "std", "heights", "unresolved": {H: {"lo", "hi",
        "reason"}}}`` (``V_over_U_c``, mean and spread over the resolved heights only), in
        increasing mean; ``hysteresis`` pairs A -> B up with B -> A down: the width (up minus
        down) at each height where both are resolved.
    """
    hs = sorted(heights, key=lambda h: h["H"])
    out: dict = {"tolerance": tol}
    for d in ("up", "down"):
        found: dict[tuple[str, str], dict] = {}
        for h in hs:
            key_h = height_key(h["H"])
            for t in h["transitions"].get(d, []):
                e = found.setdefault((t["from"], t["to"]), {"from": t["from"], "to": t["to"], "V_over_U_c": {},
                                                            "bracket": {}, "unresolved": {}, "repeats": {}})
                if key_h in e["V_over_U_c"] or key_h in e["unresolved"]:
                    e["repeats"].setdefault(key_h, []).append(t["V_over_U_c"])
                elif t["resolved"]:
                    e["V_over_U_c"][key_h] = t["V_over_U_c"]
                    e["bracket"][key_h] = [t["lo"], t["hi"]]
                else:
                    e["unresolved"][key_h] = {"lo": t["lo"], "hi": t["hi"], "reason": t["reason"]}
        lst = []
        for e in found.values():
            v = np.array(list(e["V_over_U_c"].values()), dtype=float)
            e.update(mean=float(v.mean()) if v.size else None, spread=float(np.ptp(v)) if v.size else None,
                     std=float(v.std()) if v.size else None, heights=int(v.size))
            if not e["repeats"]:
                del e["repeats"]
            lst.append(e)
        lst.sort(key=lambda e: (e["mean"] if e["mean"] is not None else
                                np.mean([0.5 * (u["lo"] + u["hi"]) for u in e["unresolved"].values()] or [math.inf])))
        out[d] = lst
    out["hysteresis"] = hysteresis(out["up"], out["down"])
    return {"up": out["up"], "down": out["down"], "hysteresis": out["hysteresis"], "tolerance": tol}


def hysteresis(up: list[dict], down: list[dict]) -> list[dict]:
    """Each pair A -> B (up) and B -> A (down): the width up - down and the bistable band at each height."""
    out = []
    for u in up:
        for dn in down:
            if (dn["from"], dn["to"]) != (u["to"], u["from"]):
                continue
            common = [h for h in u["V_over_U_c"] if h in dn["V_over_U_c"]]
            common.sort(key=float)
            w = {h: u["V_over_U_c"][h] - dn["V_over_U_c"][h] for h in common}
            ws = np.array(list(w.values()), dtype=float)
            out.append({"patterns": [u["from"], u["to"]], "up": f"{u['from']} -> {u['to']}",
                        "down": f"{dn['from']} -> {dn['to']}", "width": w,
                        "band": {h: [min(dn["V_over_U_c"][h], u["V_over_U_c"][h]),
                                     max(dn["V_over_U_c"][h], u["V_over_U_c"][h])] for h in common},
                        "mean": float(ws.mean()) if ws.size else None,
                        "min": float(ws.min()) if ws.size else None, "max": float(ws.max()) if ws.size else None})
    return out


def timing(sweep) -> dict:
    """Costs of a diagram's sweep: points per minute, the share of run time spent at transitions, the load balance.

    ``points_per_minute`` counts the runs computed in this invocation (not those of heights
    resumed whole, nor the runs of a height replayed from its journal) over its wall time.
    """
    rows, new, replayed, resumed = [], 0, 0, 0
    for o in sweep.outcomes:
        if o.error is not None:
            continue
        h = o.result
        rows += h["rows"]
        if o.resumed:
            resumed += h["runs"]
        else:
            new += h["runs"] - h.get("replayed", 0)
            replayed += h.get("replayed", 0)
    wall = [(r["kind"], r.get("wall_time_s") or 0.0) for r in rows]
    cpu = [(r["kind"], r["cpu_time_s"]) for r in rows if r.get("cpu_time_s") is not None]
    total, total_cpu = sum(w for _, w in wall), sum(c for _, c in cpu)
    return {"points": len(rows), "grid_points": sum(k == "grid" for k, _ in wall),
            "refinement_points": sum(k == "refine" for k, _ in wall), "points_computed_now": new,
            "replayed_runs": replayed, "resumed_runs": resumed,
            "points_per_minute": 60.0 * new / max(sweep.wall_time_s, 1e-9),
            "run_time_s": total, "transition_time_share": sum(w for k, w in wall if k == "refine") / total
            if total > 0 else None,
            # CPU time: what the runs cost on their own (the wall time counts the other jobs of a shared machine)
            "run_cpu_time_s": total_cpu, "cpu_s_per_point": total_cpu / len(cpu) if cpu else None,
            "transition_cpu_share": sum(c for k, c in cpu if k == "refine") / total_cpu if total_cpu > 0 else None,
            "load_balance": sweep.load_balance()}
