"""The branch of steady dragged threads against the belt speed, by pseudo-arclength continuation.

From ``--V-max-over-Uc`` times the coiling speed down to ``--V-min-over-Uc`` times it (U_c
from the steady-coiling solver at the same H, a0, U0), the belt speed becomes an unknown and
each step solves the 18-unknown problem of :mod:`solver.rod.scenes.dragged` with a
pseudo-arclength row on the scaled contact scalars (ln V, x_c/H, L/H): the branch can pass
folds in V (the CSV then lists V going back and forth, in arclength order, and
``summary.json`` lists the folds found).

Also the seed's Fig. 2: the radius profile a(z) of the dragged solutions at the speeds
``--profiles-at`` (in units of U_c), against the steady-coiling a(z).

Writes ``branch.csv`` (V, V_over_U_c, contact_x, heel_angle, heel_length, heel_height,
tension_contact, N_x, L, U_contact, a_contact, newton_iterations, power_relative_error),
``summary.json`` (U_c, Omega_c, R_c, the folds, the speed where the belt tension changes sign
and where the backward heel appears), ``params.json``, ``profiles/<V>.csv``, ``branch.png``
and ``radius_profiles.png``.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np

from postprocess import plot_folder
from solver.framework import registry
from solver.framework.params import POSITIVE, ParameterError, Range, as_dict, param
from solver.framework.results import write_columns, write_csv, write_json
from solver.rod.parameters import H_RANGE, LEN, DiscParams, ThreadParams, check_dragged_params, disc_from, thread_from

log = logging.getLogger(__name__)

COLUMNS = ["V", "V_over_U_c", "contact_x", "heel_angle", "heel_length", "heel_height", "tension_contact",
           "N_x", "L", "U_contact", "a_contact", "newton_iterations", "power_relative_error"]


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
    meander_time: float = param(60.0, "duration of each nonlinear run", "(nu/g^2)^(1/3)", range=POSITIVE)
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


def _row(r, U_c):
    return [r.V, r.V / U_c, r.contact_x, r.heel_angle, r.heel_length, r.heel_height, r.tension_contact, r.N_x,
            r.L, r.U_contact, r.a_contact, r.newton_iterations, r.power_balance.get("relative_error", np.nan)]


def crossings(fixed, pts, f) -> list[float]:
    """The belt speeds where ``f(result)`` changes sign along the branch, located by Brent.

    Each sign change between two branch points is refined by solves at fixed V started from
    the nearer point (:func:`solver.rod.scenes.dragged.locate_crossing`), so the speeds do not
    depend on where the continuation put its points.
    """
    from solver.rod.scenes.dragged import locate_crossing

    vals = np.array([f(b.result) for b in pts])
    out = []
    nv = len(fixed.bvp.names)
    for k in np.nonzero(np.sign(vals[:-1]) * np.sign(vals[1:]) < 0)[0]:
        fixed.bvp.set_nodal(pts[k].state[:, :nv])
        fixed.set_V(pts[k].V)
        fixed.solve()
        out.append(locate_crossing(fixed, f, pts[k].V, pts[k + 1].V))
    return out


def _meanders(p, th, disc, ctx, sres, steady_prof, out) -> list[dict]:
    """Nonlinear quasi-static runs below V_c (see :func:`solver.rod.scenes.belt.simulate`)."""
    speeds = p.meanders_at
    if not speeds:
        return []
    from solver.rod.scenes.belt import simulate
    from solver.rod.scenes.stability import MeanderStability
    stab = MeanderStability(th, disc, ctx.petsc_options)
    dt = 2 * np.pi / (sres.Omega_c * 40)
    res = []
    from solver.errors import SolveError
    for v in speeds:
        try:
            r = simulate(stab, v * sres.U_c, p.meander_time, dt)
        except SolveError as e:
            # the steady branch stands on its own: report the run that could not be completed
            log.warning("meander run at V/U_c=%g failed: %s", v, e)
            res.append({"V": v * sres.U_c, "V_over_U_c": v, "error": str(e)})
            continue
        a_sc = np.interp(r.z, steady_prof["z"][::-1], steady_prof["a"][::-1])
        write_columns(out / "profiles" / f"meander_V_over_Uc_{v:g}.csv",
                      {"z": r.z, "a_mean": r.a_mean, "a_steady_coiling": a_sc})
        write_columns(out / "profiles" / f"meander_V_over_Uc_{v:g}_contact.csv",
                      {"t": r.t, "x_contact": r.x_contact, "y_contact": r.y_contact, "U_contact": r.U_contact})
        if r.min_z < -1e-3 * th.H:
            res.append({"V": r.V, "V_over_U_c": v, "min_z": r.min_z,
                        "error": f"the thread dipped through the belt (z = {r.min_z:.3g}): a second touchdown, "
                                 "outside the one-contact model"})
            continue
        if not np.isfinite(r.frequency):
            # no lateral oscillation to time: the perturbation decayed, so this speed is above V_c
            res.append({"V": r.V, "V_over_U_c": v, "min_z": r.min_z,
                        "error": f"--meanders-at {v:g}: no meanders (the perturbation decayed, so V/U_c = {v:g} is "
                                 "above the onset V_c/U_c); give speeds below V_c (meander_onset computes it)"})
            continue
        res.append({"V": r.V, "V_over_U_c": v, "min_z": r.min_z, "U_contact_mean": r.U_contact_mean,
                    "U_contact_mean_over_U_c": r.U_contact_mean / sres.U_c, "y_amplitude": r.y_amplitude,
                    "y_amplitude_over_R_c": r.y_amplitude / sres.R_c, "frequency": r.frequency,
                    "frequency_over_Omega_c": r.frequency / sres.Omega_c,
                    "a_of_z_max_relative_deviation_from_coiling": float(np.max(np.abs(r.a_mean / a_sc - 1))),
                    "t_end": p.meander_time, "dt": dt, "steps": r.steps, "rejected_steps": r.rejected,
                    "wall_time_s": r.wall_time_s, "profile": {"z": r.z, "a": r.a_mean}})
    return res


def run(p: DraggedSweepParams, ctx: registry.RunContext) -> dict:
    """Steady coiling for U_c, then the branch and the profiles."""
    from solver.rod.scenes.dragged import DraggedThread, branch

    th, record = thread_from(p)
    disc = disc_from(p)
    t0 = time.perf_counter()
    from solver.rod.scenes.steady import solve_steady
    coil, sres = solve_steady(th, disc, ctx.petsc_options)
    steady_prof = coil.profiles()
    U_c = sres.U_c
    bar = None
    if ctx.progress:
        from tqdm import tqdm
        bar = tqdm(desc="branch", unit="pt", leave=False)
    pts = branch(th, p.V_max_over_Uc * U_c, p.V_min_over_Uc * U_c, disc, ctx.petsc_options,
                 ds_max=p.ds_max, progress=(lambda r: bar.update(1)) if bar is not None else None)
    if bar is not None:
        bar.close()
    t_branch = time.perf_counter() - t0
    rows = [_row(b.result, U_c) for b in pts]
    data = {c: np.array([r[j] for r in rows], dtype=float) for j, c in enumerate(COLUMNS)}
    V = data["V"]
    dV = np.diff(V)
    folds = [float(V[k + 1]) for k in range(len(dV) - 1) if dV[k] * dV[k + 1] < 0]
    reached = float(V.min())
    out = ctx.out
    write_csv(out / "branch.csv", COLUMNS, rows)
    # the a(z) profiles at the requested speeds: re-solve at the exact speed from the nearest point
    fixed = DraggedThread(th, float(V[0]), disc, ctx.petsc_options)
    nv = len(fixed.bvp.names)
    profiles = []
    (out / "profiles").mkdir(exist_ok=True)
    for v in p.profiles_at:
        Vt = v * U_c
        if not (V.min() <= Vt <= V.max()):
            from solver.rod.scenes.dragged import solve_dragged
            fixed2, _ = solve_dragged(th, Vt, disc, ctx.petsc_options, start=fixed if profiles else None)
            prof = fixed2.profiles()
        else:
            k = int(np.argmin(np.abs(np.log(V / Vt))))
            fixed.bvp.set_nodal(pts[k].state[:, :nv])
            fixed.set_V(Vt)
            fixed.solve()
            prof = fixed.profiles()
        write_columns(out / "profiles" / f"V_over_Uc_{v:g}.csv", prof)
        profiles.append((Vt, prof))
    write_columns(out / "profiles" / "steady_coiling.csv", steady_prof)
    tension_changes = crossings(fixed, pts, lambda r: r.tension_contact)
    heel_appears = crossings(fixed, pts, lambda r: r.heel_angle - 1e-3)
    meanders = _meanders(p, th, disc, ctx, sres, steady_prof, out)
    # a(z) of each dragged profile against steady coiling, at the same heights
    za = np.linspace(0.05 * th.H, 0.95 * th.H, 50)
    a_sc = np.interp(za, steady_prof["z"][::-1], steady_prof["a"][::-1])
    a_dev = {f"{Vt / U_c:g}": float(np.max(np.abs(np.interp(za, pr["z"][::-1], pr["a"][::-1]) / a_sc - 1.0)))
             for Vt, pr in profiles}
    summary = {
        "params": {**as_dict(p), **record}, "U_c": U_c, "Omega_c": sres.Omega_c, "R_c": sres.R_c,
        "points": len(rows), "V_first": float(V[0]), "V_last": float(V[-1]), "V_min_reached": reached,
        "reached_V_min": bool(reached <= p.V_min_over_Uc * U_c * (1 + 1e-9)),
        "folds_V": folds, "folds_V_over_U_c": [f / U_c for f in folds],
        "tension_sign_change_V_over_U_c": [c / U_c for c in tension_changes],
        "backward_heel_appears_V_over_U_c": [c / U_c for c in heel_appears],
        "a_of_z_max_relative_deviation_from_coiling": a_dev,
        "power_relative_error_max": float(np.nanmax(data["power_relative_error"])),
        "meanders": [{k: v for k, v in m.items() if k != "profile"} for m in meanders],
        "timings_s": {"branch": t_branch, "total": time.perf_counter() - t0},
        "wall_time_s": time.perf_counter() - t0, "converged": True,
    }
    write_json(out / "params.json", summary["params"])
    summary["files"] = ["branch.csv", "summary.json", "params.json", "profiles/"]
    summary = plot_folder(out, "dragged_sweep", summary, draw=p.plots)
    print(f"dragged sweep H={th.H:g}: {len(rows)} points, V/U_c from {V[0] / U_c:.3g} to {V[-1] / U_c:.3g} "
          f"(U_c = {U_c:.6g}); branch {t_branch:.1f} s, total {time.perf_counter() - t0:.1f} s")
    for m in meanders:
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
