"""The coiling speed U_c(H) = R_c(H) Omega_c(H) by continuation in the fall height.

Each solve starts from the previous one. Without inertia the curve is single-valued and
natural continuation on the H grid is used (a failed step is halved before giving up);
with ``--inertia`` (or ``--arclength``) pseudo-arclength continuation follows the curve
around its folds (Ribe 2004: several coexisting coiling states over a range of H) and the
CSV lists the branch in arclength order, so H may go back and forth.

The free-fall speed of the tension-free vertical thread of the same length (physics notes,
section 4) is written next to U_c. The sweep is resumable: converged points are kept in a
hidden ``.<out>.resume`` folder until the run completes. The study is
:mod:`solver.studies.uc_curve`.

Writes ``uc_curve.csv`` (H, Omega_c, R_c, U_c, L, free_fall_speed, a_contact,
kappa_contact, newton_iterations, power_relative_error), ``summary.json``, ``params.json``
and ``uc_curve.png``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from postprocess import plot_folder
from solver.framework import registry
from solver.framework.params import POSITIVE, ParameterError, Range, as_dict, given, param
from solver.framework.results import write_csv, write_json
from solver.rod.parameters import (
    DiscParams,
    ThreadParams,
    check_height_range,
    check_thread_params,
    disc_from,
    thread_from,
)


@dataclass(frozen=True)
class UcCurveParams(ThreadParams, DiscParams):
    """Parameters of the U_c(H) sweep (no --H, --H-si: the range --H-min..--H-max is swept)."""

    unused_fields: ClassVar[tuple[str, ...]] = ("H", "H_si")
    unused_why: ClassVar[str] = "the fall height is swept from --H-min to --H-max (dimensionless)"

    H_min: float = param(0.5, "first fall height", "(nu^2/g)^(1/3)", range=POSITIVE)
    H_max: float = param(1.4, "last fall height", "(nu^2/g)^(1/3)", range=POSITIVE)
    points: int = param(50, "number of heights (natural continuation) or target point count (arclength)",
                        range=Range(2, 100000, False, False))
    arclength: bool = param(False, "pseudo-arclength continuation (always on with --inertia)")
    plots: bool = param(True, "write the PNG picture")


def _check(p: UcCurveParams) -> None:
    check_thread_params(p)
    check_height_range(p)
    if p.inertia and not p.arclength and "arclength" in given(p):
        raise ParameterError("--no-arclength and --inertia contradict each other: with inertia the curve has folds "
                             "and is always followed by pseudo-arclength continuation")


def cost(p: UcCurveParams) -> float:
    """Rough run time [s]: build and first solve, then about 0.06 s per point at 80 P3 cells (0.2 s by arclength)."""
    per_point = (0.2 if (p.inertia or p.arclength) else 0.06) * p.cells * p.degree / 240
    return 3.0 + per_point * p.points


def run(p: UcCurveParams, ctx: registry.RunContext) -> dict:
    """Sweep H (:func:`solver.studies.uc_curve.coil_speed_curve`), write the curve."""
    from solver.studies.uc_curve import COLUMNS, CurveResume, coil_speed_curve

    th, record = thread_from(p)
    use_arc = p.arclength or p.inertia
    curve = coil_speed_curve(th, disc_from(p), p.H_min, p.H_max, p.points, arclength=use_arc,
                             resume=CurveResume(ctx.resume_dir, as_dict(p)), petsc_options=ctx.petsc_options,
                             progress=ctx.progress)
    rows, located, out = curve.rows, curve.folds_located, ctx.out
    write_csv(out / "uc_curve.csv", COLUMNS, rows)
    H, U_c, free_fall = curve.column("H"), curve.column("U_c"), curve.column("free_fall_speed")
    folds = [float(H[i]) for i in range(1, len(H) - 1) if (H[i] - H[i - 1]) * (H[i + 1] - H[i]) < 0]
    summary = {"points": len(rows), "H_range": [float(H.min()), float(H.max())], "folds_in_H": folds,
               "folds_located_H": located if use_arc else [], "method": curve.method, "wall_time_s": curve.t_sweep,
               "build_and_jit_s": curve.t_build,
               "newton_iterations_total": int(curve.column("newton_iterations").sum()),
               "max_power_relative_error": float(np.nanmax(curve.column("power_relative_error"))),
               "U_c_over_free_fall": {"min": float(np.min(U_c / free_fall)), "max": float(np.max(U_c / free_fall))},
               "params": {**as_dict(p), **record}}
    write_json(out / "params.json", {**as_dict(p), **record})
    summary = plot_folder(out, "uc_curve", summary, draw=p.plots)
    print(f"uc_curve: {len(rows)} points, H in [{H.min():.4g}, {H.max():.4g}], {summary['method']},"
          f" {curve.t_sweep:.2f} s ({summary['newton_iterations_total']} Newton iterations),"
          f" folds at H = {', '.join(f'{f:.4g}' for f in folds) or 'none'}"
          + (" (located: " + ", ".join(f"{f['H']:.7g}" for f in located) + ")" if located else ""))
    return summary


registry.register("uc_curve", "U_c(H), R_c(H), Omega_c(H) by continuation in H (pseudo-arclength with inertia)",
                  UcCurveParams, run, terms=("gravity", "stretching", "bending", "twist", "inertia (optional)"),
                  check=_check, resumable=True, cost=cost)
