"""Benchmark of the dragged thread: time to V_c at a stated accuracy, and the onset map in parallel.

Run from the project root: ``PYTHONPATH=. .venv/bin/python bench/bench_dragged.py``.

1. **Work-precision of V_c** at H = 0.8, a0 = 0.03, U0 = 0.003: the whole onset search
   (steady solves from scratch, the V scan 2 U_c .. 0.5 U_c with 10 points, Brent to 1e-11)
   for P2 and P3 elements on 10..160 cells, warm (forms compiled). The error is against a
   P3/320-cell reference; "digits" = -log10(relative error). Also a steady dragged solve
   (V = 0.15, from a converged neighbour) per mesh.
2. **onset_map over 10 heights** (0.5..1.4, 40 P3 cells, the case defaults): serial,
   ``--workers 2`` (local processes) and ``mpirun -n 2``; wall times and speed-ups, each
   run once as a subprocess (cold start included: imports and JIT cache hits).

Writes ``bench/results/dragged_bench.csv``, ``bench/results/dragged_parallel.csv`` and
``bench/results/dragged_work_precision.png``, and prints both tables with the machine,
the load average and the commit (the machines are shared: compare ratios, not absolutes).
"""
from __future__ import annotations

import argparse
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from solver.framework.results import write_csv
from solver.rod.model import Thread
from solver.rod.scenes.dragged import solve_dragged
from solver.rod.scenes.onset import onset
from solver.rod.scenes.stability import MeanderStability
from solver.rod.scenes.steady import Discretisation, SteadyCoiling, solve_robust

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "results"
TH = Thread(H=0.8, a0=0.03, U0=0.003)


def machine() -> dict:
    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                            text=True).stdout.strip()
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "load": " ".join(f"{x:.2f}" for x in os.getloadavg()), "commit": commit}


def onset_run(n, k, U_c):
    st = MeanderStability(TH, Discretisation(n, k, 8.0, 0.15), nev=24)
    st.steady_solve(2 * U_c)            # warm-up: compiles the forms (timed separately)
    st2 = MeanderStability(TH, Discretisation(n, k, 8.0, 0.15), nev=24)
    t0 = time.perf_counter()
    o = onset(st2, 2 * U_c, 0.5 * U_c, points=10, tol=1e-11)
    return o, time.perf_counter() - t0, st2.bvp.ndofs


def work_precision(quick: bool):
    coil = SteadyCoiling(TH, Discretisation(80, 3, 8.0, 0.15))
    U_c = solve_robust(coil)[0].U_c
    ref, _, _ = onset_run(320, 3, U_c)
    meshes = [(10, 3), (20, 3), (40, 3), (80, 3), (40, 2), (80, 2), (160, 2)]
    if quick:
        meshes = [(20, 3), (40, 3), (40, 2)]
    prev = solve_dragged(TH, 0.15, Discretisation(40, 3, 8.0, 0.15))[0]
    rows = []
    for n, k in meshes:
        o, dt, ndofs = onset_run(n, k, U_c)
        e = abs(o.V_c - ref.V_c) / ref.V_c
        p, _ = solve_dragged(TH, 0.15, Discretisation(n, k, 8.0, 0.15), start=prev)
        t0 = time.perf_counter()
        p.set_V(0.1501)
        r = p.solve()
        t_steady = time.perf_counter() - t0
        rows.append(["onset", n, k, ndofs, dt, o.V_c, e, -np.log10(max(e, 1e-16)), abs(o.omega_c - ref.omega_c)
                     / ref.omega_c, o.evaluations, t_steady, r.newton_iterations])
    cols = ["what", "cells", "degree", "dofs_per_eigenproblem", "wall_time_s", "V_c", "rel_error", "digits",
            "omega_rel_error", "steady_plus_eigen_solves", "steady_solve_s", "steady_newton_its"]
    return cols, rows, ref, U_c


def parallel(points: int):
    args = ["-m", "solver.case", "onset_map", "--H-min", "0.5", "--H-max", "1.4", "--points", str(points),
            "--no-progress", "--no-plots"]
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(ROOT))
    runs = [("serial", [sys.executable, *args]), ("2 processes", [sys.executable, *args, "--workers", "2"])]
    mpirun = shutil.which("mpirun")
    if mpirun:
        runs.append(("mpirun -n 2", [mpirun, "--allow-run-as-root", "-n", "2", sys.executable, *args]))
    rows = []
    for name, cmd in runs:
        out = Path(tempfile.mkdtemp()) / "m"
        t0 = time.perf_counter()
        p = subprocess.run([*cmd, "--out", str(out)], cwd=ROOT, env=env, capture_output=True, text=True)
        dt = time.perf_counter() - t0
        if p.returncode != 0:
            raise RuntimeError(f"{name} failed: {p.stderr[-400:]}")
        rows.append([name, points, dt])
    base = rows[0][2]
    for r in rows:
        r.append(base / r[2])
    return ["run", "heights", "wall_time_s", "speed_up"], rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="three meshes and 4 heights only")
    ap.add_argument("--skip-parallel", action="store_true")
    ap.add_argument("--skip-precision", action="store_true", help="only the parallel onset_map runs")
    a = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    m = machine()
    print(f"machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, load {m['load']}; commit {m['commit']}")
    if not a.skip_precision:
        cols, rows, ref, U_c = work_precision(a.quick)
        write_csv(OUT / "dragged_bench.csv", cols, rows)
        print(f"\nV_c reference (P3, 320 cells): {ref.V_c:.12g}  V_c/U_c = {ref.V_c / U_c:.8f}  "
              f"omega_c = {ref.omega_c:.10g}")
        print(f"{'cells':>5} {'k':>2} {'dofs':>6} {'time/s':>8} {'V_c':>16} {'rel.err':>9} {'digits':>6} {'solves':>6}"
              f" {'steady/s':>8}")
        for r in rows:
            print(f"{r[1]:5d} {r[2]:2d} {r[3]:6d} {r[4]:8.2f} {r[5]:16.12f} {r[6]:9.2e} {r[7]:6.1f} {r[9]:6d} "
                  f"{r[10]:8.3f}")
        try:
            import matplotlib
            matplotlib.use("Agg")
            import matplotlib.pyplot as plt
            fig, ax = plt.subplots(figsize=(5, 4))
            for k, st in ((2, "bs-"), (3, "ro-")):
                sel = [r for r in rows if r[2] == k]
                ax.loglog([r[4] for r in sel], [max(r[6], 1e-16) for r in sel], st, label=f"P{k}")
            ax.set_xlabel("wall time to V_c [s]")
            ax.set_ylabel("relative error of V_c")
            ax.grid(alpha=0.3, which="both")
            ax.legend()
            ax.set_title(f"commit {m['commit']}, load {m['load']}", fontsize=8)
            fig.tight_layout()
            fig.savefig(OUT / "dragged_work_precision.png", dpi=120)
        except ImportError:
            pass
    if not a.skip_parallel:
        pc, pr = parallel(4 if a.quick else 10)
        write_csv(OUT / "dragged_parallel.csv", pc, pr)
        load = " ".join(f"{x:.2f}" for x in os.getloadavg())
        print(f"\nonset_map, {pr[0][1]} heights 0.5..1.4 (40 P3 cells); load {load}")
        for r in pr:
            print(f"  {r[0]:12s} {r[2]:8.1f} s   speed-up {r[3]:.2f}")


if __name__ == "__main__":
    main()
