"""Work-precision of the belt simulation (PETSc TS, BDF) against the backward-Euler stepper, in one run.

Run from the project root: ``PYTHONPATH=. .venv/bin/python bench/bench_belt.py [--quick]``.

At H = 1, a0 = U0 = 0.05 (coiling period 3.93):

1. **Saturated meanders at V = 0.9 U_c**: frequency and lateral amplitude of the periodic
   orbit, from the standard start (the coil, the belt ramped up), for BDF3 at several
   tolerances on 20 and 40 P3 cells, against a fine run (60 cells, tol 1e-8); and for the
   backward-Euler stepper of :func:`solver.rod.scenes.belt.simulate` (fixed steps T_c/40, T_c/80,
   T_c/160, from the perturbed dragged thread) on 40 cells.
2. **Translated coiling at V = 0.15 U_c**: the loop period, BDF3 at the same settings.

For each: the relative errors, the wall time per simulated coiling period (over the whole
run, ramp and transient included), steps per period, and the cost of one step split into
residual, Jacobian, LU factorisation and the rest (Newton's linear solves and Python).
Also the wall time to a classified pattern from the standard start (the ``belt`` case's
run). Writes ``bench/results/belt_bench.csv`` and ``bench/results/belt_work_precision.png``
and prints the table with the machine, its load and the commit.
"""
from __future__ import annotations

import argparse
import os
import platform
import subprocess
import time
from pathlib import Path

import numpy as np

from solver.framework.results import write_csv
from solver.rod.model import Thread
from solver.rod.problem import Discretisation
from solver.rod.scenes import belt_io
from solver.rod.scenes.belt import BeltOptions
from solver.rod.scenes.meander_run import simulate

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "results"
TH = Thread(H=1.0, a0=0.05, U0=0.05)


def _lu_time(sim) -> float:
    """Seconds of one LU factorisation of the current Jacobian (PETSc, nested dissection), best of 3."""
    from petsc4py import PETSc
    J = sim.integ.ts.getIJacobian()[0]
    best = np.inf
    for _ in range(3):
        ksp = PETSc.KSP().create(J.getComm())
        ksp.setOperators(J)
        ksp.setType("preonly")
        pc = ksp.getPC()
        pc.setType("lu")
        pc.setFactorSolverType("petsc")
        pc.setFactorOrdering("nd")
        t0 = time.perf_counter()
        ksp.setUp()
        best = min(best, time.perf_counter() - t0)
        ksp.destroy()
    return best


def measure(sim, run, ref) -> dict:
    """Frequency, amplitude and period of a run, and its cost per coiling period and per step."""
    s = belt_io.belt_summary(sim, run, ref)
    st = run.stats
    periods = s["simulated_time"] / ref.T_c
    lu = _lu_time(sim)
    n = max(run.steps, 1)
    t_res, t_jac, t_lu = st["t_residual"] / n, st["t_jacobian"] / n, lu * st["jacobians"] / n
    return {"pattern": s["pattern"], "freq": s["frequency_over_Omega_c"], "amp": s["amplitude_over_R_c"],
            "period": s["period"], "wall_per_period": run.wall_time_s / periods,
            "steps_per_period": run.steps / periods,
            "wall": run.wall_time_s, "ms_step": 1e3 * run.wall_time_s / n, "ms_residual": 1e3 * t_res,
            "ms_jacobian": 1e3 * t_jac, "ms_lu": 1e3 * t_lu,
            "ms_other": 1e3 * (run.wall_time_s / n - t_res - t_jac - t_lu)}


def bdf(v: float, cells: int, tol: float, periods: float = 60) -> dict:
    ref = belt_io.prepare(TH, Discretisation(n_cells=cells, degree=3))
    sim, run = belt_io.run_belt(ref, v * ref.U_c, options=BeltOptions(tol=tol, order=3), t_max=periods * ref.T_c)
    return measure(sim, run, ref)


def backward_euler(v: float, cells: int, steps_per_period: int, periods: float) -> dict:
    from solver.rod.scenes.stability import MeanderStability
    disc = Discretisation(n_cells=cells, degree=3)
    ref = belt_io.prepare(TH, disc)
    stab = MeanderStability(TH, disc)
    dt = ref.T_c / steps_per_period
    t0 = time.perf_counter()
    r = simulate(stab, v * ref.U_c, periods * ref.T_c, dt, amplitude=1e-2)
    wall = time.perf_counter() - t0
    return {"pattern": "meanders (not classified)", "freq": r.frequency / ref.Omega_c if r.frequency else None,
            "amp": r.y_amplitude / ref.R_c, "period": None, "wall_per_period": wall / periods,
            "steps_per_period": steps_per_period, "wall": wall, "ms_step": 1e3 * wall / max(r.steps, 1),
            "ms_residual": None, "ms_jacobian": None, "ms_lu": None, "ms_other": None}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer settings (a smoke run of the script)")
    a = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    tols = (1e-4, 1e-5) if a.quick else (1e-3, 1e-4, 1e-5, 1e-6)
    meshes = (20,) if a.quick else (20, 40)
    rows = []
    fine = {0.9: bdf(0.9, 30 if a.quick else 60, 1e-7 if a.quick else 1e-8),
            0.15: bdf(0.15, 30 if a.quick else 60, 1e-7 if a.quick else 1e-8)}
    for v in (0.9, 0.15):
        for cells in meshes:
            for tol in tols:
                m = bdf(v, cells, tol)
                rows.append({"v": v, "method": "BDF3 (TS)", "cells": cells, "setting": f"tol {tol:g}", **m})
        if v == 0.9:
            for spp in ((40,) if a.quick else (40, 80, 160)):
                m = backward_euler(v, 40, spp, 40)
                rows.append({"v": v, "method": "backward Euler", "cells": 40, "setting": f"dt = T_c/{spp}", **m})
    for r in rows:
        f = fine[r["v"]]
        if r["v"] == 0.9:
            r["err_freq"] = abs(r["freq"] / f["freq"] - 1) if r["freq"] else None
            r["err_amp"] = abs(r["amp"] / f["amp"] - 1) if r["amp"] else None
            r["error"] = max(x for x in (r["err_freq"], r["err_amp"]) if x is not None)
        else:
            r["err_period"] = abs(r["period"] / f["period"] - 1) if r["period"] else None
            r["error"] = r["err_period"]
    cols = ["v", "method", "cells", "setting", "pattern", "error", "wall_per_period", "steps_per_period", "ms_step",
            "ms_residual", "ms_jacobian", "ms_lu", "ms_other", "wall"]
    write_csv(OUT / "belt_bench.csv", cols, [[r.get(c) for c in cols] for r in rows])
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT).stdout
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load "
          f"{os.getloadavg()[0]:.2f}; commit {commit.strip()}")
    print(f"fine runs: meanders f/Omega_c = {fine[0.9]['freq']:.8f}, amplitude/R_c = {fine[0.9]['amp']:.8f}; "
          f"translated coiling period = {fine[0.15]['period']:.8f}")
    print(f"{'V/U_c':>5} {'method':16s} {'cells':>5} {'setting':14s} {'error':>9} {'s/period':>9} {'steps/T':>8} "
          f"{'ms/step':>8} {'res':>6} {'jac':>6} {'lu':>6} {'other':>6}")
    for r in rows:
        def f(x, fmt):
            return format(x, fmt) if isinstance(x, (int, float)) else "-"
        print(f"{r['v']:5.2f} {r['method']:16s} {r['cells']:5d} {r['setting']:14s} {f(r['error'], '9.2e')} "
              f"{r['wall_per_period']:9.3f} {r['steps_per_period']:8.1f} {r['ms_step']:8.2f} "
              f"{f(r['ms_residual'], '6.2f')} {f(r['ms_jacobian'], '6.2f')} {f(r['ms_lu'], '6.2f')} "
              f"{f(r['ms_other'], '6.2f')}")
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(6.4, 4.6))
        for (v, meth, cells), mk in zip(sorted({(r["v"], r["method"], r["cells"]) for r in rows}), "osD^v<>p"):
            sel = [r for r in rows if (r["v"], r["method"], r["cells"]) == (v, meth, cells) and r["error"]]
            ax.loglog([r["wall_per_period"] for r in sel], [r["error"] for r in sel], mk + "-",
                      label=f"V={v} U_c, {meth}, {cells} cells")
        ax.axhline(1e-4, color="0.6", lw=0.8)
        ax.axvline(0.15, color="0.6", lw=0.8)
        ax.set_xlabel("wall time per simulated coiling period [s]")
        ax.set_ylabel("relative error (frequency, amplitude / loop period)")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(OUT / "belt_work_precision.png", dpi=110)
    except Exception as e:  # a picture is not the benchmark
        print(f"no picture: {e}")


if __name__ == "__main__":
    main()
