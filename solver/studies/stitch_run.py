"""One ``stitch`` run: the forward prediction or the design, its thin-ice checks, tables and simulation.

:func:`run_stitch` is what the ``stitch`` case calls: it builds the GM table
(:class:`solver.studies.stitch_table.GMTable`), solves the coil (:mod:`solver.studies.stitch`),
answers the forward question (:func:`forward`: the stitch at ``--V-si``) or the inverse one
(:func:`inverse`: the setting for a pattern and a wavelength, :mod:`solver.studies.stitch_design`),
optionally confirms it with the belt simulation (:func:`simulate`), and writes the tables
``speeds.csv``, ``trace.csv``, ``orbit.csv`` and ``design.csv`` into the results folder. The
case writes ``params.json``, ``summary.json`` and the pictures; :func:`summary_text` is the
report it prints.

The parameters ``p`` are those of ``cases/stitch.py`` (a :class:`solver.studies.stitch_params.StitchBase`
with the forward, design and simulation fields).
"""
from __future__ import annotations

import math
import time

import numpy as np

from solver.errors import SolveError
from solver.framework.params import as_dict
from solver.framework.results import write_columns
from solver.rod.parameters import si_given
from solver.studies.stitch import coil_curve, compare_terms, groups, predict, report, solve_coil, thin_ice
from solver.studies.stitch_design import design_speeds, wavelength_range
from solver.studies.stitch_params import pair, with_height
from solver.studies.stitch_table import GMTable, stitch_si, trace_of


def run_stitch(p, ctx) -> tuple[dict, dict]:
    """Predict (or design) and write the tables into ``ctx.out``.

    Returns:
        (the summary before the pictures, the thread's parameter record for ``params.json``).
    """
    from solver.framework.units import Scales
    from solver.gm.cli import law_from
    from solver.rod.parameters import disc_from, thread_from

    t0 = time.perf_counter()
    H_rng = pair(p, "H_si_range", "m") if p.design_height else None
    th, record = thread_from(with_height(p, H_rng[0]) if H_rng else p)
    sc = Scales(p.nu, p.g)
    record["si"]["H_m"] = None if H_rng else th.H * sc.length
    record["dimensionless"]["H"] = None if H_rng else th.H
    where = "--H-si" if si_given(p) else "--H"
    disc = disc_from(p)
    bar = _bar(ctx, 2 * p.gm_points)
    table = GMTable(law_from(p), p.gm_points, p.h, progress=bar.update if bar else None)
    if bar:
        bar.close()
    t_gm = time.perf_counter() - t0
    if p.design is None:
        coil = _coil(th, disc, ctx, where, sc)
        out = forward(p, ctx, th, coil, p.V_si / sc.speed, table, sc, disc)
        V_sim, th_sim = p.V_si / sc.speed, th
    else:
        out = inverse(p, ctx, th, table, sc, disc, H_rng, where)
        setting = (out.get("design") or {}).get("setting") if (out.get("design") or {}).get("found") else None
        V_sim = setting["V_si"] / sc.speed if setting else None
        th_sim = th.with_(H=setting["H_si"] / sc.length) if setting else th
    if p.simulate:
        if V_sim is None:
            out.setdefault("warnings", []).append("--simulate: no setting was found, nothing to simulate")
        else:
            out["simulation"] = simulate(p, ctx, th_sim, V_sim, sc, out)
    out.update(params={**as_dict(p), **record}, law=table.law.describe(), scales=record.get("scales"),
               gm_intervals=table.intervals,
               timings_s={"gm_sweeps": t_gm, "total": time.perf_counter() - t0})
    return out, record


def simulate(p, ctx, th, V, sc, pred: dict) -> dict:
    """The belt simulation at the predicted setting (40 P3 cells, from the coil): its pattern against the model's."""
    from solver.rod.problem import Discretisation
    from solver.rod.scenes import belt_io
    from solver.rod.scenes.belt import BeltOptions

    t0 = time.perf_counter()
    ref = belt_io.prepare(th, Discretisation(n_cells=40, degree=3), ctx.petsc_options)
    sim, run = belt_io.run_belt(ref, V, options=BeltOptions(tol=1e-5, order=3), t_max=p.simulate_periods * ref.T_c,
                                petsc_options=ctx.petsc_options)
    params = {"H": th.H, "a0": th.a0, "U0": th.U0, "gamma": th.gamma, "V": V, "cells": 40, "degree": 3,
              "dimensionless": {"H": th.H, "a0": th.a0, "U0": th.U0}}
    s = belt_io.write_case_folder(ctx.out / "simulation", sim, run, ref, params, {"case": "belt", "params": params},
                                  draw=p.plots)
    per = s["period"]
    res = {"pattern": s["pattern"], "periodic": s["periodic"], "reason": s["reason"],
           "period_si": per * sc.time if per else None,
           "wavelength_si": s["wavelength"] * sc.length if s["wavelength"] else None,
           "width_si": 2 * s["amplitude_over_R_c"] * ref.R_c * sc.length,
           "V_over_U_c": s["V_over_U_c"], "agrees_with_prediction": s["pattern"] == pred.get("pattern"),
           "folder": "simulation", "wall_time_s": time.perf_counter() - t0}
    # the prediction no longer rests on the geometrical model alone
    pred["warnings"] = [w for w in pred.get("warnings", []) if "geometrical model alone" not in w]
    if not res["agrees_with_prediction"]:
        pred.setdefault("warnings", []).append(
            f"the belt simulation lays {s['pattern']!r} where the geometrical model predicts {pred.get('pattern')!r} "
            f"(V/U_c = {s['V_over_U_c']:.3g}): trust the simulation (it solves the rod itself)")
    return res


def _bar(ctx, total):
    if not ctx.progress:
        return None
    from tqdm import tqdm
    return tqdm(total=total, desc="GM sweeps", unit="orbit", leave=False)


def _coil(th, disc, ctx, where, sc):
    try:
        return solve_coil(th, disc, ctx.petsc_options)[1]
    except SolveError as e:
        raise SolveError(f"{where}: no steady coiling solution at H = {th.H:.4g} (nu^2/g)^(1/3) = "
                         f"{th.H * sc.length:.4g} m, so no "
                         f"stitch can be predicted; the nozzle may be too close to the belt for a coil to form "
                         f"(stitch_map shows the heights with a coil): {e}", e.reason, e.residual,
                         e.iterations) from None


def forward(p, ctx, th, coil, V, table, sc, disc) -> dict:
    """The prediction at one setting with its thin-ice checks; writes the tables."""
    pred = predict(table, coil, V, p.multistart)
    out = report(pred, sc)
    inertia_fe = compare_terms(th, disc, coil, ctx.petsc_options, add=("inertia",)) if p.inertia_check else None
    capillary_fe = (compare_terms(th, disc, coil, ctx.petsc_options, drop=("surface_tension",))
                    if th.gamma > 0 else None)
    ice, warns = thin_ice(coil, pred.v, sc, gamma=th.gamma, rho=p.rho, inertia_fe=inertia_fe,
                          capillary_fe=capillary_fe)
    if inertia_fe is not None and "coil" in inertia_fe:
        # the same GM with the inertial coil's scales: how far inertia could move the answer
        alt = report(predict(table, inertia_fe["coil"], V, multistart=False), sc)
        ice["inertia"]["stitch_with_inertial_coil"] = {k: alt[k] for k in (
            "pattern", "U_c_si", "V_over_U_c", "period_si", "wavelength_si", "width_si")}
    if pred.coexisting:
        names = ", ".join(f"{o.pattern} ({o.reached_by})" for o in pred.coexisting)
        warns.insert(0, f"more than one pattern is attracting here: {pred.primary.pattern} (speeding up) and {names};"
                        " which one is laid depends on how the belt speed changed and on disturbances")
    out.update(thin_ice=ice, warnings=warns, groups=groups(th, sc, p.gamma_si, p.rho))
    _write_tables(ctx.out, table, pred, coil, sc, p.periods)
    return out


def inverse(p, ctx, th, table, sc, disc, H_rng, where) -> dict:
    """The inverse question: settings, the chosen one's forward prediction, design.csv."""
    target = p.wavelength_si / sc.length
    V_rng = pair(p, "V_si_range", "m/s")
    notes = []
    if H_rng:
        Hs = np.linspace(H_rng[0], H_rng[1], p.H_points) / sc.length
        try:
            curve = coil_curve(th, disc, Hs, ctx.petsc_options)
        except SolveError as e:
            raise SolveError(f"--H-si-range: no steady coiling solution even at the top height "
                             f"{H_rng[1]:g} m: {e}", e.reason, e.residual, e.iterations) from None
        coils = [c for c in curve.coils if c is not None]
        if curve.failure:
            notes.append(f"no steady coil below H_si = {min(c.H for c in coils) * sc.length:.4g} m "
                         "(the nozzle is too close for a coil there): those heights were left out")
    else:
        coils = [_coil(th, disc, ctx, where, sc)]
    cands = []
    for c in coils:
        vr = (0.0, 1.0) if V_rng is None else (V_rng[0] / sc.speed / c.U_c, V_rng[1] / sc.speed / c.U_c)
        for d in design_speeds(table, c, p.design, target, vr):
            cands.append({**d, "coil": c})
    design = {"pattern": p.design, "wavelength_si": p.wavelength_si, "found": bool(cands),
              "V_si_range": list(V_rng) if V_rng else None, "H_si_range": list(H_rng) if H_rng else None,
              "choice": "largest margin in V/U_c to the nearest change of the pattern on a belt that speeds up",
              "notes": notes}
    U = sc.speed
    if cands:
        best = max(cands, key=lambda d: d["margin_v"])
        c = best["coil"]
        V = best["v"] * c.U_c
        th_best = th.with_(H=c.H)
        out = forward(p, ctx, th_best, c, V, table, sc, disc)
        win = best["window_v"]
        design.update(setting={"H_si": c.H * sc.length, "V_si": V * U, "V_over_U_c": best["v"],
                               "clean": best["clean"],
                               "window_V_si": None if win is None else [x * c.U_c * U for x in win],
                               "margin_V_si": best["margin_v"] * c.U_c * U},
                      statement=(f"{p.design} with wavelength {1e3 * p.wavelength_si:.4g} mm: belt speed "
                                 f"{1e3 * V * U:.5g} mm/s at height {1e3 * c.H * sc.length:.5g} mm"))
        out["H_si"] = c.H * sc.length
        if not best["clean"]:
            out["warnings"].insert(0, f"the designed setting lies where {p.design} is not the only attracting pattern "
                                      "(hysteresis, a coexisting pattern, or past the FE onset of meandering): no "
                                      "setting within the ranges lays it alone with this wavelength")
    else:
        ranges = [(r[0] * c.R_c * sc.length, r[1] * c.R_c * sc.length, c)
                  for c in coils if (r := wavelength_range(table, p.design)) is not None]
        if not ranges:
            why = (f"{p.design} is never laid by a belt that speeds up (the GM's up sweep: "
                   + ", ".join(f"{n} {lo:.3g}..{hi:.3g}" for n, lo, hi in table.intervals["up"]) + " in V/U_c)")
            alt = [(w, wavelength_range(table, p.design, coexisting=True)) for w in table.other_windows()
                   if w["pattern"] == p.design]
            for w, r in alt:
                c = coils[-1]
                why += (f"; it coexists with another pattern for V/U_c in {w['v'][0]:.3g}..{w['v'][1]:.3g}, with "
                        f"wavelengths {1e3 * r[0] * c.R_c * sc.length:.4g} to {1e3 * r[1] * c.R_c * sc.length:.4g} "
                        f"mm at H = {1e3 * c.H * sc.length:.4g} mm, reached only from some disturbances "
                        "(stitch lists it under coexisting_patterns)")
        else:
            lo, hi = min(r[0] for r in ranges), max(r[1] for r in ranges)
            why = (f"{p.design} has wavelengths {1e3 * lo:.4g} to {1e3 * hi:.4g} mm here"
                   + (f" (over all belt speeds; --V-si-range {V_rng[0]:g},{V_rng[1]:g} m/s narrows that)"
                      if V_rng else ""))
        design["statement"] = (f"no setting within the ranges gives {p.design} with wavelength "
                               f"{1e3 * p.wavelength_si:.4g} mm: " + why)
        c = coils[-1]
        out = {k: None for k in ("pattern", "U_c_si", "V_si", "V_over_U_c", "period_si", "wavelength_si",
                                 "width_si", "hysteresis")}
        out.update(coexisting_patterns=[], warnings=[], H_si=c.H * sc.length,
                   Omega_c=c.Omega_c, R_c=c.R_c, U_c=c.U_c, coil_si=c.si(sc))
        _write_speeds(ctx.out, table, c, sc)
    design["candidates"] = [{"H_si": d["coil"].H * sc.length, "V_si": d["v"] * d["coil"].U_c * U,
                             "V_over_U_c": d["v"], "margin_V_over_U_c": d["margin_v"], "clean": d["clean"],
                             "window_V_si": (None if d["window_v"] is None else
                                             [x * d["coil"].U_c * U for x in d["window_v"]])} for d in cands]
    cols = {k: [d[k] for d in design["candidates"]]
            for k in ("H_si", "V_si", "V_over_U_c", "margin_V_over_U_c", "clean")}
    for j, end in enumerate(("lo", "hi")):
        cols[f"window_{end}_V_si"] = [np.nan if d["window_V_si"] is None else d["window_V_si"][j]
                                      for d in design["candidates"]]
    write_columns(ctx.out / "design.csv", cols)
    out["design"] = design
    return out


def _write_tables(folder, table, pred, coil, sc, periods):
    """speeds.csv, trace.csv and orbit.csv of a prediction (SI lengths)."""
    _write_speeds(folder, table, coil, sc)
    ell = coil.R_c * sc.length
    (s1, x1, y1), (s, qx, qy) = trace_of(table, pred.primary, periods)
    write_columns(folder / "orbit.csv", {"s_R_c": s1, "x_m": x1 * ell, "y_m": y1 * ell})
    write_columns(folder / "trace.csv", {"s_R_c": s, "x_m": qx * ell, "y_m": qy * ell})


def _write_speeds(folder, table, coil, sc):
    """speeds.csv: the patterns of the up and down sweeps and of the other branches against belt speed (SI)."""
    cols = {"V_si": table.v * coil.U_c * sc.speed, "V_over_U_c": table.v}
    for which in ("up", "down"):
        pats, T, W = table.grid(which)
        si = stitch_si(coil.R_c, coil.U_c, sc, table.v, T, W)
        tag = "" if which == "up" else "_down"
        cols[f"pattern{tag}"] = pats
        for k in ("period_si", "wavelength_si", "width_si"):
            cols[k.replace("_si", f"{tag}_si")] = si[k]
    # the attractors neither sweep meets (the W-pattern), where they exist
    pats = np.full(table.v.size, "", dtype=object)
    T, W = np.full(table.v.size, np.nan), np.full(table.v.size, np.nan)
    for b in table.others:
        free = [j for j in b["index"] if pats[j] == ""]
        sel = [b["index"].index(j) for j in free]
        pats[free], T[free], W[free] = b["pattern"], b["T"][sel], b["width"][sel]
    si = stitch_si(coil.R_c, coil.U_c, sc, table.v, T, W)
    cols["pattern_other"] = pats
    for k in ("period_si", "wavelength_si", "width_si"):
        cols[k.replace("_si", "_other_si")] = si[k]
    write_columns(folder / "speeds.csv", cols)


def _mm(x) -> str:
    return "-" if x is None else f"{1e3 * x:.4g} mm"


def summary_text(s: dict) -> str:
    """The lines ``stitch`` prints: the design's statement, the coil, the stitch, its neighbours, thin ice."""
    lines = []
    d = s.get("design")
    if d is not None:
        lines.append(f"stitch --design {d['pattern']} (wavelength {_mm(d['wavelength_si'])}): {d['statement']}")
    if s.get("pattern") is not None:
        c = s["coil_si"]
        lines += [f"stitch: coil at H = {_mm(c['H_si'])}: U_c = {1e3 * s['U_c_si']:.5g} mm/s, R_c = {_mm(c['R_c_si'])},"
                  f" {c['Omega_c_si'] / (2 * math.pi):.4g} turns/s",
                  f"  belt V = {1e3 * s['V_si']:.5g} mm/s, V/U_c = {s['V_over_U_c']:.4g}: {s['pattern']}"
                  + ("" if s["period_si"] is None else
                     f", period {s['period_si']:.4g} s, wavelength {_mm(s['wavelength_si'])}")
                  + f", width {_mm(s['width_si'])}"]
        for o in s["coexisting_patterns"]:
            lines.append(f"  also attracting here: {o['pattern']} ({o['reached_by']}), wavelength "
                         f"{_mm(o['wavelength_si'])}, width {_mm(o['width_si'])}")
        h = s.get("hysteresis")
        if h:
            lines.append(f"  hysteresis: {h['up']} (speeding up) / {h['down']} (slowing down) for V in "
                         f"{1e3 * h['V_si'][0]:.4g}..{1e3 * h['V_si'][1]:.4g} mm/s")
    sim = s.get("simulation")
    if sim:
        lines.append(f"  belt simulation: {sim['pattern']}" + ("" if sim["period_si"] is None else
                     f", period {sim['period_si']:.4g} s, wavelength {_mm(sim['wavelength_si'])}")
                     + f", width {_mm(sim['width_si'])} ({'agrees' if sim['agrees_with_prediction'] else 'DIFFERS'};"
                     f" {sim['wall_time_s']:.0f} s)")
    for w in s.get("warnings", []):
        lines.append(f"  thin ice: {w}")
    return "\n".join(lines)

