"""The coiling speed U_c(H) = R_c(H) Omega_c(H) by continuation in the fall height.

Each solve starts from the previous one. Without inertia the curve is single-valued and
natural continuation on the H grid is used (a failed step is halved before giving up);
with ``--inertia`` (or ``--arclength``) pseudo-arclength continuation follows the curve
around its folds (Ribe 2004: several coexisting coiling states over a range of H) and the
CSV lists the branch in arclength order, so H may go back and forth.

The free-fall speed of the tension-free vertical thread of the same length (physics notes,
section 4) is written next to U_c. The sweep is resumable: converged points are kept in a
hidden ``.<out>.resume`` folder until the run completes.

Writes ``uc_curve.csv`` (H, Omega_c, R_c, U_c, L, free_fall_speed, a_contact,
kappa_contact, newton_iterations, power_relative_error), ``summary.json``, ``params.json``
and ``uc_curve.png``.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from postprocess import plot_folder
from solver.errors import SolveError
from solver.framework import registry
from solver.framework.params import POSITIVE, ParameterError, Range, as_dict, given, param
from solver.framework.results import write_csv, write_json
from solver.rod.parameters import DiscParams, ThreadParams, check_thread_params, disc_from, thread_from

COLUMNS = ["H", "Omega_c", "R_c", "U_c", "L", "free_fall_speed", "a_contact", "kappa_contact",
           "newton_iterations", "power_relative_error"]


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
    if not p.H_max > p.H_min:
        raise ParameterError(f"--H-max must be greater than --H-min, got H_min={p.H_min}, H_max={p.H_max}")
    if p.inertia and not p.arclength and "arclength" in given(p):
        raise ParameterError("--no-arclength and --inertia contradict each other: with inertia the curve has folds "
                             "and is always followed by pseudo-arclength continuation")


def cost(p: UcCurveParams) -> float:
    """Rough run time [s]: build and first solve, then about 0.06 s per point at 80 P3 cells (0.2 s by arclength)."""
    per_point = (0.2 if (p.inertia or p.arclength) else 0.06) * p.cells * p.degree / 240
    return 3.0 + per_point * p.points


def _row(H, r, U0):
    from solver.reference.exact import free_fall_speed
    return [H, r.Omega_c, r.R_c, r.U_c, r.L, free_fall_speed(H, U0), r.a_contact, r.kappa_contact,
            r.newton_iterations, r.power_balance.get("relative_error", float("nan"))]


class _Resume:
    """Converged points and the last state, kept between interrupted runs."""

    def __init__(self, folder, params: dict):
        self.dir = folder
        self.params = params
        self.rows: list = []
        self.state = None
        if folder is None:
            return
        meta = folder / "meta.json"
        if meta.exists():
            try:
                m = json.loads(meta.read_text())
                if m.get("params") == json.loads(json.dumps(params)):
                    self.rows = m["rows"]
                    self.state = np.load(folder / "state.npy")
            except (OSError, ValueError, KeyError):
                self.rows, self.state = [], None
        folder.mkdir(parents=True, exist_ok=True)

    def save(self, rows, state):
        if self.dir is None:
            return
        np.save(self.dir / "state.tmp.npy", state)
        (self.dir / "state.tmp.npy").replace(self.dir / "state.npy")
        write_json(self.dir / "meta.json", {"params": self.params, "rows": rows})


def _locate_folds(arc, rows, states) -> list[dict]:
    """Folds of the branch in H, located between the branch points around each turning point.

    ``folds_in_H`` lists the branch point nearest each fold; here each fold is located by the
    continuation engine (the extremum of H along the branch, Brent) to about 1e-12.
    """
    H = [r[0] for r in rows]
    out = []
    for i in range(1, len(H) - 1):
        if (H[i] - H[i - 1]) * (H[i + 1] - H[i]) < 0 and i - 1 in states and i + 1 in states:
            try:
                Hf, r = arc.locate_fold(states[i - 1], H[i - 1], states[i + 1], H[i + 1])
            except SolveError as e:
                out.append({"H": float("nan"), "near_H": H[i], "error": str(e)})
                continue
            out.append({"H": Hf, "Omega_c": r.Omega_c, "U_c": r.U_c, "R_c": r.R_c})
    return out


def run(p: UcCurveParams, ctx: registry.RunContext) -> dict:
    """Sweep H, write the curve."""
    from tqdm import tqdm

    from solver.numerics.continuation import Arclength, ArclengthOptions, natural_step
    from solver.rod.scenes.steady import SteadyCoiling, solve_robust

    th, record = thread_from(p)
    th = th.with_(H=p.H_min)
    t0 = time.perf_counter()
    prob = SteadyCoiling(th, disc_from(p), ctx.petsc_options)
    t_build = time.perf_counter() - t0
    resume = _Resume(ctx.resume_dir, as_dict(p))
    rows = list(resume.rows)
    t1 = time.perf_counter()
    if rows and resume.state is not None:
        prob.set_param(rows[-1][0])
        prob.bvp.set_nodal(resume.state)
        res = prob.solve()
    else:
        res, _ = solve_robust(prob)
        rows = [_row(p.H_min, res, th.U0)]
        resume.save(rows, prob.bvp.values())
    use_arc = p.arclength or p.inertia
    located = []
    bar = tqdm(total=p.points, initial=len(rows), disable=not ctx.progress, desc="uc_curve", unit="pt")

    states = {len(rows) - 1: prob.vector().copy()}

    def record_point(H, r):
        rows.append(_row(H, r, prob.thread.U0))
        resume.save(rows, prob.bvp.values())
        if use_arc:
            states[len(rows) - 1] = prob.vector().copy()
        bar.update(1)

    if not use_arc:
        grid = np.linspace(p.H_min, p.H_max, p.points)
        prev = None
        for H in grid[len(rows):]:
            here = (prob.get_param(), prob.vector().copy())
            r, _ = natural_step(prob, float(H), previous=prev)
            if prev is not None:
                prev[1].destroy()
            prev = here
            record_point(float(H), r)
    else:
        dH = (p.H_max - p.H_min) / (p.points - 1)
        arc = Arclength(prob, ArclengthOptions(ds=dH, ds_max=4 * dH, ds_min=1e-4 * dH, state_weight=0.25))
        direction = 1.0 if len(rows) < 2 or rows[-1][0] >= rows[-2][0] else -1.0
        arc.initial_tangent(direction)
        arc.run(20 * p.points, stop=lambda H: H >= p.H_max or H < p.H_min - 1e-12,
                callback=lambda H, r: record_point(H, r))
        located = _locate_folds(arc, rows, states)
    bar.close()
    t_sweep = time.perf_counter() - t1
    out = ctx.out
    write_csv(out / "uc_curve.csv", COLUMNS, rows)
    data = {c: np.array([r[j] for r in rows]) for j, c in enumerate(COLUMNS)}
    H = data["H"]
    folds = [float(H[i]) for i in range(1, len(H) - 1) if (H[i] - H[i - 1]) * (H[i + 1] - H[i]) < 0]
    summary = {"points": len(rows), "H_range": [float(H.min()), float(H.max())], "folds_in_H": folds,
               "folds_located_H": located if use_arc else [],
               "method": "pseudo-arclength" if use_arc else "natural", "wall_time_s": t_sweep,
               "build_and_jit_s": t_build, "newton_iterations_total": int(data["newton_iterations"].sum()),
               "max_power_relative_error": float(np.nanmax(data["power_relative_error"])),
               "U_c_over_free_fall": {"min": float(np.min(data["U_c"] / data["free_fall_speed"])),
                                      "max": float(np.max(data["U_c"] / data["free_fall_speed"]))},
               "params": {**as_dict(p), **record}}
    write_json(out / "params.json", {**as_dict(p), **record})
    summary = plot_folder(out, "uc_curve", summary, draw=p.plots)
    print(f"uc_curve: {len(rows)} points, H in [{H.min():.4g}, {H.max():.4g}], {summary['method']},"
          f" {t_sweep:.2f} s ({summary['newton_iterations_total']} Newton iterations),"
          f" folds at H = {', '.join(f'{f:.4g}' for f in folds) or 'none'}"
          + (" (located: " + ", ".join(f"{f['H']:.7g}" for f in located) + ")" if located else ""))
    return summary


registry.register("uc_curve", "U_c(H), R_c(H), Omega_c(H) by continuation in H (pseudo-arclength with inertia)",
                  UcCurveParams, run, terms=("gravity", "stretching", "bending", "twist", "inertia (optional)"),
                  check=_check, resumable=True, cost=cost)
