"""Steady coiling of a viscous thread on a fixed plate (V = 0): the package's main job.

Physics terms: gravity, stretching, bending, twist (always); inertia with ``--inertia``;
surface tension when ``--gamma > 0``. Contact model: **glued** by default (no slip and no
rotation of the laid thread, u = 0 and omega = 0 at the contact, as in the discrete viscous
rod code DVR; then |kappa(L)| = 1/R_c), or ``--contact moment_free`` (u = 0, M = 0). With
``--compare-contact`` the other model is solved too and the change in U_c is reported.

Equations and boundary conditions: :mod:`solver.rod.scenes.steady`. Scaling: lengths in
(nu^2/g)^(1/3), speeds in (nu g)^(1/3), frequencies in (g^2/nu)^(1/3); SI inputs are
converted by :mod:`solver.framework.units`.

Writes ``summary.json``, ``params.json``, ``profile.csv``, ``thread.vtu``/``thread.xdmf``,
``thread.png`` (3D), ``coil.png`` (close-up of the coil) and ``radius_profile.png`` (a(z)).
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass

from postprocess import plot_folder
from solver.framework import registry
from solver.framework.params import as_dict, param
from solver.framework.results import write_json
from solver.rod.parameters import DiscParams, ThreadParams, check_thread_params, disc_from, thread_from

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SteadyCoilingParams(ThreadParams, DiscParams):
    """Parameters of the steady-coiling case."""

    compare_contact: bool = param(True, "also solve the other contact model and report the U_c change")
    plots: bool = param(True, "write the PNG pictures")


#: How the returned coil is chosen where several coexist (with inertia).
STATE_SELECTION = ("the coil connected to the inertia-free coil of the same thread: solved without inertia, then "
                   "the inertia factor continued from 0 to 1 by pseudo-arclength, first arrival at 1 "
                   "(uc_curve --inertia gives every coexisting coil of the H-branch)")

TERMS = ("gravity", "stretching", "bending", "twist", "inertia (optional)", "surface_tension (optional)")


def cost(p: SteadyCoilingParams) -> float:
    """Rough run time [s]: about 1.5 s per solve at 80 P3 cells, linear in the unknowns."""
    return 3.0 + 1.5 * (2 if p.compare_contact else 1) * p.cells * p.degree / 240


def run(p: SteadyCoilingParams, ctx: registry.RunContext) -> dict:
    """Solve, report and write the results folder."""
    from solver.errors import SolveError
    from solver.reference import exact
    from solver.rod.output import write_profile, write_thread_fields
    from solver.rod.scenes.steady import SteadyCoiling, other_contact, solve_robust

    th, record = thread_from(p)
    t0 = time.perf_counter()
    prob = SteadyCoiling(th, disc_from(p), ctx.petsc_options)
    t_build = time.perf_counter() - t0
    t1 = time.perf_counter()
    res, how = solve_robust(prob)
    t_solve = time.perf_counter() - t1
    prof = prob.profiles()
    U_ff = exact.free_fall_speed(th.H, th.U0)
    summary = res.summary()
    summary.update(params={**as_dict(p), **record}, free_fall_speed=U_ff, route=how,
                   U_c_over_free_fall=res.U_c / U_ff, kappa_contact_times_R_c=res.kappa_contact * res.R_c,
                   U_contact_over_Omega_R=res.U_contact / (res.Omega_c * res.R_c),
                   timings_s={"build_and_jit": t_build, "solve_total": t_solve},
                   linear_solver=prob.solver.linear_solver)
    summary["wall_time_s"] = t_solve
    # The power identity holds only to discretisation error: a large mismatch flags an
    # under-resolved thread (typically a tall thread with a thin heel).
    if res.power_balance["relative_error"] > 1e-6:
        summary["warning"] = (f"power identity off by {res.power_balance['relative_error']:.1e}: the mesh "
                              "under-resolves this thread; raise --cells or --degree")
    if th.has("inertia"):
        summary["state_selection"] = STATE_SELECTION
    if p.compare_contact:
        # the other contact model on the SAME coil: continued from this one in the contact blend
        other = "moment_free" if th.contact == "glued" else "glued"
        try:
            r2 = other_contact(prob, other)
        except SolveError as e:
            # the comparison is secondary: report its failure and keep the main result
            log.warning("contact comparison failed: %s", e)
            summary["other_contact"] = {"contact": other, "error": str(e)}
        else:
            summary["other_contact"] = {"contact": other, "Omega_c": r2.Omega_c, "R_c": r2.R_c, "U_c": r2.U_c,
                                        "L": r2.L, "kappa_contact": r2.kappa_contact,
                                        "U_c_relative_change": (r2.U_c - res.U_c) / res.U_c,
                                        "route": "continuation in the contact blend from the main coil"}
    out = ctx.out
    write_json(out / "params.json", {**as_dict(p), **record})
    write_profile(out, prof)
    files = write_thread_fields(out, prof)
    summary["files"] = sorted(["summary.json", "params.json", "profile.csv", *files])
    summary = plot_folder(out, "steady_coiling", summary, draw=p.plots)
    _report(summary)
    return summary


def _report(s: dict) -> None:
    pb = s["power_balance"]
    lines = [
        f"steady coiling ({s['params']['contact']} contact, terms {', '.join(s['params']['terms'])})",
        f"  Omega_c = {s['Omega_c']:.10g}   R_c = {s['R_c']:.10g}   U_c = R_c Omega_c = {s['U_c']:.10g}",
        f"  L = {s['L']:.10g}   a_contact = {s['a_contact']:.6g}   kappa_contact = {s['kappa_contact']:.6g}"
        f" (x R_c = {s['kappa_contact_times_R_c']:.8f})",
        f"  free-fall speed {s['free_fall_speed']:.6g}  (U_c / free fall = {s['U_c_over_free_fall']:.4f})",
        f"  Newton: {s['newton_iterations']} iterations ({s['route']}), {s['reason']}, residual {s['residual']:.2e},"
        f" {s['ndofs']} dofs, solve {s['wall_time_s']:.3f} s, build+JIT {s['timings_s']['build_and_jit']:.2f} s",
        f"  power: input {pb['input']:.8e}  dissipation {pb['dissipation']:.8e}  rel. error {pb['relative_error']:.1e}",
    ]
    if "warning" in s:
        lines.append(f"  WARNING: {s['warning']}")
    if "other_contact" in s and "error" in s["other_contact"]:
        lines.append(f"  {s['other_contact']['contact']} contact comparison failed: {s['other_contact']['error']}")
    elif "other_contact" in s:
        o = s["other_contact"]
        lines.append(f"  {o['contact']} contact: U_c = {o['U_c']:.8g} ({100 * o['U_c_relative_change']:+.2f} %),"
                     f" Omega_c = {o['Omega_c']:.6g}, R_c = {o['R_c']:.6g}")
    print("\n".join(lines))


registry.register("steady_coiling", "steady coiling on a fixed plate: Omega_c, R_c, U_c, a(z) (FE rod, SNES)",
                  SteadyCoilingParams, run, terms=TERMS, check=check_thread_params, cost=cost)
