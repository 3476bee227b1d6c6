"""Which stitch will a nozzle and a belt lay? The pattern predictor and designer, in SI units.

Forward: ``stitch --nu 10 --Q-si 2e-9 --a0-si 5e-4 --H-si 0.03 --V-si 0.01`` gives the laying
speed U_c (m/s) of the steady coil at that height (FE rod, quasi-static, glued contact),
V/U_c, and the pattern the geometrical model (seed eqs. 4-6) lays when the belt is brought
up to V: its period (s), its wavelength along the belt and its width across it (m), with the
other patterns that coexist at V (reached by slowing the belt down, or from other starts)
and the hysteresis window. The chain and the scaling are in :mod:`solver.studies.stitch`: lengths
(nu^2/g)^(1/3), times (nu/g^2)^(1/3); the GM's lengths R_c and arc length U_c t.

The thread is given as in the other rod cases: in SI (``--nu``, ``--H-si``, ``--a0-si``,
``--Q-si``), or dimensionless (``--H``, ``--a0``, ``--U0``) with ``--nu`` setting the SI scales
of the answer. The defaults are the project's default thread (H = 0.8, a0 = 0.03,
U0 = 0.003) with nu = 1e-2 m^2/s (17.4 mm, 0.65 mm, 1.84e-9 m^3/s) and a belt at 10 mm/s.

Inverse: ``stitch --design meanders --wavelength-si 2e-3 ...`` gives the belt speed (within
``--V-si-range``, default 0 to U_c) at which a belt brought up to speed lays that pattern
with that wavelength; with ``--design-height`` the height is chosen too, on a grid over
``--H-si-range``. Where several settings do, the one deepest inside the pattern's range of
belt speeds is returned (the largest margin in V/U_c to the nearest change of pattern) and
all are listed. Where none does, the run still succeeds (exit 0) and says so: ``found`` is
false and ``statement`` gives the wavelengths the pattern can have. Bad input (a pattern
that does not exist, a wavelength without ``--design``, ...) exits 2. On the default grid
of the GM's sweeps (``--gm-points 201``, steps of 0.005 in v) a belt that speeds up never
lays the W-pattern: past the alternating loops' fold it lands on the meanders (with steps
of 0.01 it lands on the W-pattern: both attract there). Designing one then finds no
setting, and ``stitch`` lists it among the coexisting patterns where it can occur.

Thin ice (:func:`solver.studies.stitch.thin_ice`): inertia (criterion U_c R_c^3/(nu a_c^2), and the
coil re-solved with inertia at this height, ``--inertia-check``), surface tension (criterion
gamma/(rho nu U_c); with ``--gamma-si`` the coil is also solved without it), a nozzle too
close for a coil (no steady coil: exit 2 naming ``--H-si``; a coil under two thread radii
wide: a warning), and the reliance on the GM alone. Each is in ``thin_ice`` and, when
crossed, in ``warnings``.

Writes ``summary.json``, ``params.json``, ``speeds.csv`` (the GM's patterns against belt speed
at this height: up, down, and the branches neither sweep meets), ``trace.csv`` (the deposited trace, m, belt frame),
``orbit.csv`` (the contact point over one period, m, nozzle frame), ``design.csv`` (with
``--design``: every setting found), ``stitch.png`` (the trace to scale, in mm) and
``speeds.png`` (pattern, wavelength and period against belt speed).
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np

from postprocess import plot_folder
from solver.errors import SolveError
from solver.framework import registry
from solver.framework.params import NONNEGATIVE, POSITIVE, ParameterError, Range, as_dict, given, param
from solver.rod.parameters import si_given
from solver.studies.stitch import DESIGN_PATTERNS
from solver.studies.stitch_params import StitchBase, check_base, pair, with_height

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class StitchParams(StitchBase):
    """Parameters of ``stitch``."""

    V_si: float = param(0.01, "belt speed", "m/s", range=NONNEGATIVE)
    design: str | None = param(None, "inverse question: the belt speed (with --design-height also the height) "
                               "at which this pattern is laid with --wavelength-si", choices=DESIGN_PATTERNS,
                               optional=True)
    wavelength_si: float | None = param(None, "wanted wavelength along the belt (with --design)", "m",
                                        range=POSITIVE, optional=True)
    V_si_range: tuple[float, ...] | None = param(None, "with --design: admissible belt speeds lo,hi "
                                                 "(default: 0 to U_c)", "m/s", range=NONNEGATIVE, optional=True)
    design_height: bool = param(False, "with --design: choose the height too, within --H-si-range (no --H-si)")
    H_si_range: tuple[float, ...] | None = param(None, "with --design-height: admissible heights lo,hi", "m",
                                                 range=POSITIVE, optional=True)
    H_points: int = param(25, "with --design-height: heights on the grid over --H-si-range",
                          range=Range(2, 2000, False, False))
    inertia_check: bool = param(True, "also solve the coil with inertia at this height and report the change")
    multistart: bool = param(True, "look for coexisting patterns from twelve other starting states too")
    periods: int = param(4, "periods of the deposited trace written and drawn", range=Range(1, 100, False, False))
    simulate: bool = param(False, "confirm the prediction with the time-dependent belt simulation (FE rod, "
                           "about a minute; its folder goes to simulation/)")
    simulate_periods: float = param(40.0, "with --simulate: the longest simulated run, in coiling periods",
                                    range=Range(1, 1e4, False, False))


def check(p: StitchParams) -> None:
    """SI input; forward (--V-si) or inverse (--design --wavelength-si), never a mix."""
    g = given(p)
    if p.design is None:
        for name in ("wavelength_si", "V_si_range", "design_height", "H_si_range", "H_points"):
            if name in g:
                raise ParameterError(f"--{name.replace('_', '-')} is used only with --design PATTERN")
        check_base(p)
        return
    if "V_si" in g:
        raise ParameterError("--V-si and --design contradict each other: the design returns the belt speed "
                             "(give the admissible speeds as --V-si-range lo,hi)")
    if p.wavelength_si is None:
        raise ParameterError(f"--design {p.design} needs --wavelength-si (the wanted wavelength, m)")
    pair(p, "V_si_range", "m/s")
    if p.design_height:
        for name in ("H_si", "H"):
            if name in g:
                raise ParameterError(f"--{name.replace('_', '-')} and --design-height contradict each other: the "
                                     "height is designed within --H-si-range lo,hi")
        rng = pair(p, "H_si_range", "m")
        if rng is None:
            raise ParameterError("--design-height needs --H-si-range lo,hi (m)")
        check_base(with_height(p, rng[0]))
    else:
        for name in ("H_si_range", "H_points"):
            if name in g:
                raise ParameterError(f"--{name.replace('_', '-')} is used only with --design-height")
        check_base(p)


def cost(p: StitchParams) -> float:
    """Rough run time [s]: the coil (1.5 s), the inertia check (2 to 6 s), the GM sweeps (0.01 s per orbit)."""
    scale = p.cells * p.degree / 240
    fe = 1.5 * scale + (4.0 * scale if p.inertia_check else 0.0)
    if p.design_height:
        fe += 0.06 * scale * p.H_points
    return 3.0 + fe + 0.01 * 2 * p.gm_points * (0.01 / p.h) + (60.0 if p.simulate else 0.0)


def run(p: StitchParams, ctx: registry.RunContext) -> dict:
    """Predict (or design), write and report."""
    from solver.framework.units import Scales
    from solver.gm.cli import law_from
    from solver.rod.parameters import disc_from, thread_from
    from solver.studies.stitch import GMTable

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
        out = _forward(p, ctx, th, coil, p.V_si / sc.speed, table, sc, disc)
        V_sim, th_sim = p.V_si / sc.speed, th
    else:
        out = _design(p, ctx, th, table, sc, disc, H_rng, where)
        setting = (out.get("design") or {}).get("setting") if (out.get("design") or {}).get("found") else None
        V_sim = setting["V_si"] / sc.speed if setting else None
        th_sim = th.with_(H=setting["H_si"] / sc.length) if setting else th
    if p.simulate:
        if V_sim is None:
            out.setdefault("warnings", []).append("--simulate: no setting was found, nothing to simulate")
        else:
            out["simulation"] = _simulate(p, ctx, th_sim, V_sim, sc, out)
    out.update(params={**as_dict(p), **record}, law=table.law.describe(), scales=record.get("scales"),
               gm_intervals=table.intervals,
               timings_s={"gm_sweeps": t_gm, "total": time.perf_counter() - t0})
    from solver.framework.results import write_json
    write_json(ctx.out / "params.json", {**as_dict(p), **record})
    summary = plot_folder(ctx.out, "stitch", out, draw=p.plots)
    _print(summary)
    return summary


def _simulate(p, ctx, th, V, sc, pred: dict) -> dict:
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
    from solver.studies.stitch import solve_coil
    try:
        return solve_coil(th, disc, ctx.petsc_options)[1]
    except SolveError as e:
        raise SolveError(f"{where}: no steady coiling solution at H = {th.H:.4g} (nu^2/g)^(1/3) = "
                         f"{th.H * sc.length:.4g} m, so no "
                         f"stitch can be predicted; the nozzle may be too close to the belt for a coil to form "
                         f"(stitch_map shows the heights with a coil): {e}", e.reason, e.residual,
                         e.iterations) from None


def _forward(p, ctx, th, coil, V, table, sc, disc) -> dict:
    """The prediction at one setting with its thin-ice checks; writes the tables."""
    from solver.studies.stitch import compare_terms, groups, predict, report, thin_ice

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


def _design(p, ctx, th, table, sc, disc, H_rng, where) -> dict:
    """The inverse question: settings, the chosen one's forward prediction, design.csv."""
    from solver.framework.results import write_columns
    from solver.studies.stitch import coil_curve, design_speeds, wavelength_range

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
        out = _forward(p, ctx, th_best, c, V, table, sc, disc)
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
    from solver.framework.results import write_columns
    from solver.studies.stitch import trace_of

    _write_speeds(folder, table, coil, sc)
    ell = coil.R_c * sc.length
    (s1, x1, y1), (s, qx, qy) = trace_of(table, pred.primary, periods)
    write_columns(folder / "orbit.csv", {"s_R_c": s1, "x_m": x1 * ell, "y_m": y1 * ell})
    write_columns(folder / "trace.csv", {"s_R_c": s, "x_m": qx * ell, "y_m": qy * ell})


def _write_speeds(folder, table, coil, sc):
    from solver.framework.results import write_columns
    from solver.studies.stitch import stitch_si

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


def _print(s: dict) -> None:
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
    print("\n".join(lines))


registry.register("stitch", "which stitch a nozzle and a belt lay, in SI units (FE coil + geometrical model); "
                  "--design: the setting for a wanted pattern and wavelength",
                  StitchParams, run, terms=("gravity", "stretching", "bending", "twist", "surface_tension (optional)",
                                            "inertia (check)", "geometrical_model"),
                  check=check, cost=cost)
