"""A settings map in SI units: which stitch a fluid and a nozzle lay, against height and belt speed.

``stitch_map --nu 10 --Q-si 2e-9 --a0-si 5e-4 --H-si-range 0.01,0.06 --V-si-range 0,0.05``
solves the steady coil (FE rod, quasi-static, glued contact) over ``--H-points`` heights by
natural continuation from the top down (:func:`solver.studies.stitch.coil_curve`), runs the
geometrical model's up and down sweeps once on ``--gm-points`` values of v = V/U_c
(:class:`solver.studies.stitch_table.GMTable`), and then reads each map point off them: v = V/U_c(H) is
looked up in the up sweep (the pattern a belt brought up to speed lays), its period and
width interpolated within the pattern's run, and converted to SI
(:func:`solver.studies.stitch_table.stitch_si`).
The pattern boundaries are thus U_c(H) times the sweep's, resolved to half the sweep's step
in v and to the map's grid in V. Where the down sweep lays another pattern, both coexist
(hysteresis): ``coexisting_pattern`` names it.

The thread is given as in ``stitch`` (SI, or dimensionless with ``--nu``); the defaults are
the project's default thread with nu = 1e-2 m^2/s over 8..30 mm and 0..50 mm/s.

Heights below the lowest coil found are ``no_coil`` (the nozzle too close for a coil).
Thin ice over the map (:mod:`solver.studies.stitch`): the inertia criterion U_c R_c^3/(nu a_c^2)
along U_c(H) (``inertia_height_si``: the height above which it exceeds its threshold), the
surface-tension criterion, the coils under two thread radii wide, and the GM's fit height.
Run ``stitch`` at one setting for the FE comparisons with inertia and surface tension.

Writes ``stitch_map.csv`` (H_si, V_si, V_over_U_c, pattern, period_si, wavelength_si,
width_si, coexisting_pattern), ``coil.csv`` (H_si, U_c_si, R_c_si, Omega_c_si,
a_contact_si, inertia_to_viscous), ``summary.json``, ``params.json`` and ``stitch_map.png``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from postprocess import plot_folder
from solver.errors import SolveError
from solver.framework import registry
from solver.framework.params import NONNEGATIVE, POSITIVE, Range, as_dict, param
from solver.studies.stitch_params import NOT_USED, NOT_USED_WHY, StitchBase, check_base, pair


@dataclass(frozen=True)
class StitchMapParams(StitchBase):
    """Parameters of ``stitch_map`` (no --H-si: heights span --H-si-range)."""

    unused_fields: ClassVar[tuple[str, ...]] = ("H", "H_si", *NOT_USED)
    unused_why: ClassVar[str] = ("the map spans the heights of --H-si-range lo,hi in metres (uc_curve spans "
                                 "--H-min..--H-max); " + NOT_USED_WHY)

    H_si_range: tuple[float, ...] = param((0.008, 0.03), "heights lo,hi (nozzle to belt)", "m", range=POSITIVE)
    V_si_range: tuple[float, ...] = param((0.0, 0.05), "belt speeds lo,hi", "m/s", range=NONNEGATIVE)
    H_points: int = param(50, "heights on the map (uniform in H)", range=Range(2, 5000, False, False))
    V_points: int = param(50, "belt speeds on the map (uniform in V)", range=Range(2, 5000, False, False))
    cells: int = param(20, "number of cells on the arc length (20 P3 cells: U_c and R_c to 1e-5 or better)",
                       range=Range(2, 1e6, False, False))


def check(p: StitchMapParams) -> None:
    """SI input and both ranges, each lo < hi."""
    check_base(p)
    pair(p, "H_si_range", "m")
    pair(p, "V_si_range", "m/s")


def cost(p: StitchMapParams) -> float:
    """Rough run time [s]: about 0.05 s per height at 40 P3 cells, 0.01 s per GM orbit, 5 us per map point."""
    return 3.0 + 0.05 * p.H_points * p.cells * p.degree / 120 + 0.02 * p.gm_points * (0.01 / p.h) \
        + 5e-6 * p.H_points * p.V_points


def run(p: StitchMapParams, ctx: registry.RunContext) -> dict:
    """U_c(H) by continuation, the GM sweeps once, then a lookup per map point."""
    from solver.framework.results import write_columns, write_json
    from solver.framework.units import Scales
    from solver.gm.cli import law_from
    from solver.rod.parameters import disc_from, thread_from
    from solver.studies.stitch import coil_curve, groups, inertia_ratio, thin_ice
    from solver.studies.stitch_table import GMTable, stitch_si

    t0 = time.perf_counter()
    th, record = thread_from(p)
    sc = Scales(p.nu, p.g)
    (H_lo, H_hi), (V_lo, V_hi) = pair(p, "H_si_range", "m"), pair(p, "V_si_range", "m/s")
    H_si = np.linspace(H_lo, H_hi, p.H_points)
    V_si = np.linspace(V_lo, V_hi, p.V_points)
    bar = None
    if ctx.progress:
        from tqdm import tqdm
        bar = tqdm(total=p.H_points + 2 * p.gm_points, desc="stitch_map", unit="solve", leave=False)
    tick = bar.update if bar is not None else None
    try:
        curve = coil_curve(th, disc_from(p), H_si / sc.length, ctx.petsc_options, progress=tick)
    except SolveError as e:
        raise SolveError(f"--H-si-range: no steady coiling solution even at the top height {H_hi:g} m: {e}",
                         e.reason, e.residual, e.iterations) from None
    t_coil = time.perf_counter() - t0
    table = GMTable(law_from(p), p.gm_points, p.h, progress=tick)
    t_gm = time.perf_counter() - t0 - t_coil
    if bar is not None:
        bar.close()

    U_c = curve.column("U_c")
    R_c = curve.column("R_c")
    has = np.isfinite(U_c)
    Hm, Vm = np.meshgrid(H_si, V_si, indexing="ij")
    v = np.where(has[:, None], (Vm / sc.speed) / np.where(has, U_c, 1.0)[:, None], np.nan)
    pats, T, W = table.lookup(np.nan_to_num(v, nan=0.0), "up")
    down, _, _ = table.lookup(np.nan_to_num(v, nan=0.0), "down")
    pats = np.where(has[:, None], pats, "no_coil")
    extra = table.other_at(np.nan_to_num(v, nan=0.0))
    other = np.where(down != pats, down, np.where(extra != pats, extra, ""))
    other = np.where(has[:, None], other, "")
    si = stitch_si(R_c[:, None], U_c[:, None], sc, v, T, W)
    t_map = time.perf_counter() - t0 - t_coil - t_gm

    out = ctx.out
    write_columns(out / "stitch_map.csv", {
        "H_si": Hm.ravel(), "V_si": Vm.ravel(), "V_over_U_c": v.ravel(), "pattern": pats.ravel(),
        "period_si": si["period_si"].ravel(), "wavelength_si": si["wavelength_si"].ravel(),
        "width_si": si["width_si"].ravel(), "coexisting_pattern": other.ravel()})
    ok = [c for c in curve.coils if c is not None]
    ratio = np.array([float(inertia_ratio(c)) if c is not None else np.nan for c in curve.coils])
    write_columns(out / "coil.csv", {
        "H_si": H_si[has], "U_c_si": U_c[has] * sc.speed, "R_c_si": R_c[has] * sc.length,
        "Omega_c_si": curve.column("Omega_c")[has] / sc.time,
        "a_contact_si": curve.column("a_contact")[has] * sc.length, "inertia_to_viscous": ratio[has]})
    summary = _summary(p, curve, table, pats, ratio, H_si, sc, th, record, thin_ice, groups)
    summary["timings_s"] = {"coil_curve": t_coil, "gm_sweeps": t_gm, "map_lookup": t_map,
                            "total": time.perf_counter() - t0}
    summary["coils_found"] = len(ok)
    write_json(out / "params.json", {**as_dict(p), **record})
    summary = plot_folder(out, "stitch_map", summary, draw=p.plots)
    print(f"stitch_map: {p.H_points} x {p.V_points} settings, H {1e3 * H_lo:.4g}..{1e3 * H_hi:.4g} mm, "
          f"V {1e3 * V_lo:.4g}..{1e3 * V_hi:.4g} mm/s; coils at {len(ok)} heights; "
          + ", ".join(f"{k} {n}" for k, n in summary["pattern_counts"].items())
          + f"; {summary['timings_s']['total']:.2f} s (coil {t_coil:.2f} s, GM {t_gm:.2f} s)")
    for w in summary["warnings"]:
        print(f"  thin ice: {w}")
    return summary


def _summary(p, curve, table, pats, ratio, H_si, sc, th, record, thin_ice, groups) -> dict:
    """Pattern counts, boundaries and the thin-ice warnings over the map."""
    from solver.studies.stitch import INERTIA_RATIO_WARN, SLENDER_WARN

    names, counts = np.unique(pats, return_counts=True)
    warns = []
    has = np.array([c is not None for c in curve.coils])
    if curve.failure:
        warns.append(f"nozzle too close for a coil: no steady coil below H_si = {H_si[has].min():.4g} m "
                     f"(those settings are no_coil); {curve.failure}")
    high = ratio > INERTIA_RATIO_WARN
    H_inertia = None
    if np.any(high):
        H_inertia = float(H_si[np.argmax(high)])
        warns.append(f"inertia not negligible above H_si = {H_inertia:.4g} m: U_c R_c^3/(nu a_c^2) reaches "
                     f"{np.nanmax(ratio):.3g} (threshold {INERTIA_RATIO_WARN:g}); run stitch there for the FE "
                     "comparison with inertia")
    coils = [c for c in curve.coils if c is not None]
    thin = [c for c in coils if c.R_c / c.a_contact < SLENDER_WARN]
    if thin:
        warns.append(f"coils under {SLENDER_WARN:g} thread radii wide (R_c/a_c) below H_si = "
                     f"{max(c.H for c in thin) * sc.length:.4g} m: FE and GM are rough there")
    # surface tension: its criterion is largest where U_c is smallest, the lowest coil
    _, w = thin_ice(coils[0], 0.0, sc, gamma=th.gamma, rho=p.rho)
    warns += [x.replace("the coil", "the lowest coil") for x in w if x.startswith("surface tension")]
    Hd = np.array([c.H for c in coils])
    warns.append(f"patterns, periods and widths come from the geometrical model alone, whose curvature law was "
                 f"fitted at H = 0.6, 0 < V/U_c < 0.4: this map spans H = {Hd.min():.3g}..{Hd.max():.3g}")
    return {"pattern_counts": {str(k): int(n) for k, n in zip(names, counts)},
            "gm_intervals": table.intervals, "gm_other_branches": table.other_windows(),
            "boundaries_note": ("pattern boundaries are U_c(H) times the GM up sweep's, resolved to half the "
                                f"sweep's step in v ({0.5 / (p.gm_points - 1):.4g}) and to the map's grid in V"),
            "H_si_range": [float(H_si[0]), float(H_si[-1])], "lowest_coil_H_si": float(H_si[has].min()),
            "inertia_height_si": H_inertia, "warnings": warns, "law": table.law.describe(),
            "groups_at_top": groups(th.with_(H=float(coils[-1].H)), sc, p.gamma_si, p.rho),
            "scales": record.get("scales"), "params": {**as_dict(p), **record},
            "newton_iterations_total": curve.newton_iterations}


registry.register("stitch_map", "settings map in SI units (height against belt speed): pattern, wavelength, "
                  "period (FE U_c(H) + geometrical model)", StitchMapParams, run,
                  terms=("gravity", "stretching", "bending", "twist", "surface_tension (optional)",
                         "geometrical_model"), check=check, cost=cost)

