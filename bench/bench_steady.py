"""Work-precision benchmark of the steady-coiling solve: FE (dolfinx + SNES) vs scipy solve_bvp.

Both solve the same equations at H = 0.8, a0 = 0.03, U0 = 0.003 (glued contact). The error
is the largest relative error over U_c, Omega_c, R_c and L against a very fine FE
reference (P4, 320 cells; its own error is below 1e-12, checked against P4/240). Three
starts, all timed warm (forms compiled, imports done; best of ``--repeat``):

* ``warm``: from the converged solution at H - 0.001 (a converged neighbour);
* ``step``: one continuation step, from the converged solution at H - 0.0184 (the step of
  the 50-point uc_curve over 0.5..1.4);
* ``crude``: from the crude stem-plus-heel guess (each code its own).

FE: degrees 2, 3, 4 on 8..160 cells (default linear solver, and MUMPS for P4). solve_bvp:
tol 1e-4..1e-9 with the analytic
``fun_jac``/``bc_jac``, restarted on a coarse 101-node mesh (it only adds nodes), the
crude start through its own recipe (``bvp_reference.solve``). Cold JIT time of the FE
forms is measured separately in a subprocess with an empty cache.

Writes ``bench/results/steady_bench.csv`` and ``steady_work_precision.png`` and prints a
table with the machine and commit.
"""
from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
if sys.version_info < (3, 12):  # stdlib distutils: quiet JIT builds; Python >= 3.12 has none
    os.environ.setdefault("SETUPTOOLS_USE_DISTUTILS", "stdlib")

from solver.reference import bvp_reference as ref  # noqa: E402
from solver.rod.model import Thread  # noqa: E402
from solver.rod.scenes.steady import Discretisation, SteadyCoiling, solve_robust  # noqa: E402

TH = Thread(H=0.8, a0=0.03, U0=0.003)
STARTS = {"warm": 0.001, "step": 0.9 / 49}
KEYS = ("U_c", "Omega_c", "R_c", "L")


def err(vals, refv):
    return max(abs(vals[k] - refv[k]) / abs(refv[k]) for k in KEYS)


def fe_values(r):
    return {"U_c": r.U_c, "Omega_c": r.Omega_c, "R_c": r.R_c, "L": r.L}


def bvp_values(r):
    return {"U_c": r.U_c, "Omega_c": r.Omega, "R_c": r.R, "L": r.L}


def best(fn, repeat):
    ts, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return min(ts), out


FE_RUNS = [("FE", 2, [10, 20, 40, 80, 160], None),
           ("FE", 3, [10, 14, 20, 28, 40, 56, 80, 160], None),
           ("FE", 4, [8, 10, 12, 16, 20, 28, 40, 80], None),
           # The default linear solver is PETSc's LU with nested dissection (MUMPS only as the
           # fallback after a failed solve); this variant uses MUMPS throughout.
           ("FE-mumps", 4, [8, 10, 12, 16, 20, 28, 40, 80], {"pc_factor_mat_solver_type": "mumps"})]


def bench_fe(refv, repeat, rows):
    for meth, k, cells, opts in FE_RUNS:
        for n in cells:
            disc = Discretisation(n_cells=n, degree=k)
            prob = SteadyCoiling(TH, disc, opts)
            solve_robust(prob)
            sol = prob.bvp.values()
            for start, dH in STARTS.items():
                prob.set_param(TH.H - dH)
                prob.bvp.set_nodal(sol)
                prob.solve()
                nb = prob.bvp.values()

                def go(prob=prob, nb=nb):
                    prob.set_param(TH.H)
                    prob.bvp.set_nodal(nb)
                    return prob.solve()
                t, r = best(go, repeat)
                rows.append((meth, start, k, n, prob.bvp.ndofs, t, err(fe_values(r), refv), r.newton_iterations))

            def crude(prob=prob):
                prob.set_param(TH.H)
                prob.crude_guess()
                return prob.solve()
            t, r = best(crude, repeat)
            rows.append((meth, "crude", k, n, prob.bvp.ndofs, t, err(fe_values(r), refv), r.newton_iterations))
            print(f"{meth} P{k} {n:4d} cells: err {rows[-1][6]:.2e}, warm {rows[-3][5]*1e3:.1f} ms,"
                  f" step {rows[-2][5]*1e3:.1f} ms, crude {t*1e3:.1f} ms", flush=True)


def bench_bvp(refv, repeat, rows):
    # (tol 1e-10 takes 15 s per solve and is no more accurate than 1e-9: 2e-13)
    for tol in (1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9):
        for start, dH in STARTS.items():
            nb = ref.solve(TH.with_(H=TH.H - dH), tol=tol)
            t, r = best(lambda nb=nb, tol=tol: ref.continue_in_H(TH, [TH.H], start=nb, tol=tol, nodes=101)[0],
                        repeat)
            rows.append(("solve_bvp", start, 4, r.nodes, 16 * r.nodes, t, err(bvp_values(r), refv), r.niter))
        t, r = best(lambda tol=tol: ref.solve(TH, tol=tol), max(1, repeat // 2))
        rows.append(("solve_bvp", "crude", 4, r.nodes, 16 * r.nodes, t, err(bvp_values(r), refv), r.niter))
        print(f"solve_bvp tol {tol:.0e}: err {rows[-1][6]:.2e}, warm {rows[-3][5]*1e3:.1f} ms,"
              f" step {rows[-2][5]*1e3:.1f} ms, crude {t*1e3:.1f} ms", flush=True)


def cold_jit():
    """Wall time of building the FE problem with an empty JIT cache (fresh process)."""
    code = ("import time; t=time.perf_counter(); from solver.rod.scenes.steady import SteadyCoiling, Discretisation;"
            "from solver.rod.model import Thread; t1=time.perf_counter();"
            "SteadyCoiling(Thread(0.8,0.03,0.003), Discretisation(40,3)); print(t1-t, time.perf_counter()-t1)")
    with tempfile.TemporaryDirectory() as home:
        env = {**os.environ, "HOME": home, "PYTHONPATH": str(ROOT)}
        cold = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, cwd=ROOT)
        warm = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, cwd=ROOT)
    return [float(v) for v in cold.stdout.split()[-2:]], [float(v) for v in warm.stdout.split()[-2:]]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    prob = SteadyCoiling(TH, Discretisation(n_cells=320, degree=4))
    r, _ = solve_robust(prob)
    refv = fe_values(r)
    chk = SteadyCoiling(TH, Discretisation(n_cells=240, degree=4))
    chk.bvp.set_values(prob.bvp.sigma, prob.bvp.values())
    print(f"reference P4/320: {refv}; P4/240 differs by {err(fe_values(chk.solve()), refv):.1e}")
    rows = []
    bench_fe(refv, a.repeat, rows)
    bench_bvp(refv, a.repeat, rows)
    (imp_c, build_c), (imp_w, build_w) = cold_jit()
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                            text=True).stdout.strip()
    machine = (f"{platform.node()} {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
               f"{platform.python_version()}")
    from solver.framework.results import write_csv
    write_csv(a.out / "steady_bench.csv", ["method", "start", "degree", "mesh", "dofs", "wall_time_s",
                                           "rel_error", "iterations"], rows)
    print(f"\nmachine: {machine}; commit {commit}")
    print(f"FE cold JIT build {build_c:.2f} s (warm cache {build_w:.2f} s); import {imp_c:.2f} s")
    summarise(rows)
    plot(rows, a.out / "steady_work_precision.png", f"{machine}, commit {commit}")


def summarise(rows):
    """Speed ratio at matched accuracy: the fastest run reaching each target error."""
    print("\n| start | target error | FE best (ms) | FE-mumps best (ms) | solve_bvp best (ms) | ratio FE "
          "| ratio FE-mumps |")
    print("|---|---|---|---|---|---|---|")

    def fastest(meth, start, target):
        ts = [r[5] for r in rows if r[0] == meth and r[1] == start and r[6] <= target]
        return min(ts) * 1e3 if ts else float("nan")
    for start in ("warm", "step", "crude"):
        for target in (1e-6, 1e-7, 1e-8, 1e-9, 1e-10):
            f, g, b = (fastest(m, start, target) for m in ("FE", "FE-mumps", "solve_bvp"))
            print(f"| {start} | {target:.0e} | {f:.1f} | {g:.1f} | {b:.1f} | {b / f:.1f}x | {b / g:.1f}x |")


def plot(rows, path, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axs = plt.subplots(1, 3, figsize=(13, 4), sharey=True)
    for ax, start in zip(axs, ("warm", "step", "crude")):
        for meth, k, style in (("FE", 2, "o-"), ("FE", 3, "s-"), ("FE", 4, "^-"), ("FE-mumps", 4, "v:"),
                               ("solve_bvp", 4, "kx--")):
            sel = [r for r in rows if r[0] == meth and r[1] == start and (meth == "solve_bvp" or r[2] == k)]
            if sel:
                ax.loglog([r[5] for r in sel], [max(r[6], 1e-16) for r in sel], style,
                          label=f"{meth} P{k}" if meth != "solve_bvp" else "solve_bvp (analytic Jacobians)")
        ax.set_title(f"start: {start}")
        ax.set_xlabel("wall time [s]")
        ax.grid(alpha=0.3, which="both")
    axs[0].set_ylabel("max rel. error in U_c, Omega_c, R_c, L")
    axs[0].legend(fontsize=8)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
