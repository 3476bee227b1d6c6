"""The steady thread dragged by a belt moving at speed V: the stretching catenary and its heel.

Lab frame, steady; nozzle at (0, 0, H) pointing down, belt z = 0 moving at V e_x. Physics
terms: gravity, stretching, bending, twist (always); surface tension when ``--gamma > 0``;
inertia with ``--inertia`` (lab-frame steady acceleration U U' d + U^2 d'). Contact: glued
(no slip u = V e_x and no rotation omega = 0 at the contact, as in DVR); the contact
position is an unknown. Equations, boundary conditions and the condition count:
:mod:`solver.rod.scenes.dragged`. Scaling: lengths (nu^2/g)^(1/3), speeds (nu g)^(1/3); an SI
belt speed ``--V-si`` (m/s) needs ``--nu``.

Heel measures (summary.json): ``heel_angle`` = the largest backward lean of the tangent
from the downward vertical, in radians (0 on a forward catenary; > 0 when the thread
curls back before it is laid, i.e. a backward heel), ``heel_length`` = x_c - min x,
``heel_height`` = the height of the point of largest curvature, and ``kappa_max``.

Writes ``summary.json`` (contact_x, L, U_contact, a_contact, heel measures, tension at the
belt, converged, power_balance, V/U_c with U_c from the steady-coiling solver unless
``--no-compare-coiling``), ``params.json``, ``profile.csv``, ``thread.vtu``/``thread.xdmf``,
``steady_coiling_profile.csv`` (the reference), ``shape.png`` (side view and heel close-up),
``thread.png`` (3D) and ``radius_profile.png``.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass

from postprocess import plot_folder
from solver.framework import registry
from solver.framework.params import POSITIVE, as_dict, param
from solver.framework.results import write_json
from solver.rod.parameters import (
    H_RANGE,
    LEN,
    SPEED,
    DiscParams,
    ThreadParams,
    check_dragged_params,
    check_draw_ratio,
    disc_from,
    thread_from,
)

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DraggedParams(ThreadParams, DiscParams):
    """Parameters of the dragged-thread case."""

    H: float = param(0.8, "fall height (nozzle to belt)", LEN, range=H_RANGE)
    V: float = param(1.2, "belt speed, at most 1e7 times the exit speed U0", SPEED, range=POSITIVE)
    V_si: float | None = param(None, "belt speed (SI input, needs --nu), at most 1e7 times the exit speed",
                               "m/s", range=POSITIVE, optional=True)
    compare_coiling: bool = param(True, "also solve steady coiling at the same H, a0, U0 (for V/U_c)")
    plots: bool = param(True, "write the PNG pictures")


def check(p: DraggedParams) -> None:
    """The belt cases' rules, and a belt speed within the draw ratio the solver reaches."""
    check_dragged_params(p)
    check_draw_ratio(p)


def cost(p: DraggedParams) -> float:
    """Rough run time [s]: about 1.5 s for the continuation to V, 1.5 s for the coiling reference (80 P3 cells)."""
    return 2.0 + (1.5 + (1.5 if p.compare_coiling else 0.0)) * p.cells * p.degree / 240


def belt_speed(p) -> float:
    """The dimensionless belt speed from --V or --V-si."""
    if getattr(p, "V_si", None) is not None:
        from solver.framework.units import Scales
        return p.V_si / Scales(p.nu, p.g).speed
    return p.V


def run(p: DraggedParams, ctx: registry.RunContext) -> dict:
    """Solve, report and write the results folder."""
    from solver.reference import exact
    from solver.rod.output import write_profile, write_thread_fields
    from solver.rod.scenes.dragged import solve_dragged

    th, record = thread_from(p)
    V = belt_speed(p)
    disc = disc_from(p)
    t0 = time.perf_counter()
    prob, res = solve_dragged(th, V, disc, ctx.petsc_options)
    t_solve = time.perf_counter() - t0
    prof = prob.profiles()
    U_ff = exact.free_fall_speed(th.H, th.U0)
    summary = res.summary()
    summary.update(params={**as_dict(p), **record, "V": V}, free_fall_speed=U_ff, V_over_free_fall=V / U_ff,
                   heel_measure="heel_angle: largest backward lean of the tangent from the downward "
                                "vertical [rad], 0 on a forward catenary",
                   timings_s={"solve_with_continuation": t_solve})
    steady_prof = None
    if p.compare_coiling:
        from solver.errors import SolveError
        from solver.rod.scenes.steady import solve_steady
        try:
            coil, sres = solve_steady(th, disc, ctx.petsc_options)
            steady_prof = coil.profiles()
        except SolveError as e:
            # the dragged solution stands on its own: report the missing comparison
            log.warning("steady-coiling reference failed: %s", e)
            summary["coiling_reference_error"] = str(e)
        else:
            summary.update(U_c=sres.U_c, Omega_c=sres.Omega_c, R_c=sres.R_c, V_over_U_c=V / sres.U_c,
                           a_contact_over_coiling=res.a_contact / sres.a_contact)
    out = ctx.out
    write_json(out / "params.json", summary["params"])
    write_profile(out, prof)
    files = write_thread_fields(out, prof)
    if steady_prof is not None:
        write_profile(out, steady_prof, "steady_coiling_profile")
        files.append("steady_coiling_profile.csv")
    files = sorted(["summary.json", "params.json", "profile.csv", *files])
    summary = plot_folder(out, "dragged_thread", {**summary, "files": files}, draw=p.plots)
    _report(summary)
    return summary


def _report(s: dict) -> None:
    pb = s["power_balance"]
    lines = [f"dragged thread, V = {s['V']:.6g} (free-fall speed {s['free_fall_speed']:.5g})",
             f"  contact_x = {s['contact_x']:.10g}   L = {s['L']:.10g}   U_contact = {s['U_contact']:.8g}"
             f"   a_contact = {s['a_contact']:.6g}",
             f"  heel: backward lean {s['heel_angle']:.4g} rad, length {s['heel_length']:.4g}, height "
             f"{s['heel_height']:.4g}, max curvature {s['kappa_max']:.4g}; belt tension {s['tension_contact']:.4e}",
             f"  Newton: {s['newton_iterations']} iterations, {s['reason']}, residual {s['residual']:.2e},"
             f" {s['ndofs']} dofs; total solve {s['timings_s']['solve_with_continuation']:.2f} s",
             f"  power: input {pb['input']:.8e}  dissipation {pb['dissipation']:.8e}  rel. error "
             f"{pb['relative_error']:.1e}"]
    if "U_c" in s:
        lines.append(f"  steady coiling: U_c = {s['U_c']:.6g}, V/U_c = {s['V_over_U_c']:.4g}")
    print("\n".join(lines))


registry.register("dragged_thread", "steady thread on a moving belt: catenary, heel, contact position (FE rod)",
                  DraggedParams, run, terms=("gravity", "stretching", "bending", "twist",
                                             "inertia (optional)", "surface_tension (optional)"),
                  check=check, cost=cost)

