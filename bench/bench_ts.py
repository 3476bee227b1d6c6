"""Speed against error of the belt scene's time stepping (TSIntegrator's choices), in one run.

Run from the project root: ``PYTHONPATH=. .venv/bin/python bench/bench_ts.py [--quick]``
(``--only work|solvers|mesh``, ``--repeats N``, ``--configs NAME ...``, ``--tols TOL ...``;
the whole run takes about 15 minutes on this machine, ``--quick`` about 2). The configurations
are :data:`CONFIGS` (the TSIntegrator keywords of each), all in the same run and interleaved.

The case: meanders at V = 0.9 U_c, H = 1, a0 = U0 = 0.05, from the standard start (the
steady coil, the belt ramped up over 1.8 periods), BDF3, until the pattern is measured
(about 14.5 coiling periods). The error is that of ``frequency_over_Omega_c`` against a
run at tol 1e-8 on the same mesh (the time-stepping error); ``--only mesh`` compares meshes
(P2 and P3, 16 to 60 cells) at tol 2e-6 against that reference (time and space together).

``--only solvers`` times each linear solver's factorisation and solve on a belt Newton matrix
and checks that they agree with PETSc's LU. Instruction counts of the same loop, which the
machine's load does not change: ``bench/callgrind_belt.py``.

Costs are CPU seconds (``time.process_time``; the machine is shared, its wall time counts
the other jobs' time too), medians over ``--repeats`` runs:

* ``cpu/T``: the belt loop (``BeltSimulation.run``) per simulated coiling period, without
  the final classification (``_finish``, counted apart: it imports and JIT-loads numba);
* ``ts/T``: the part of it inside ``TSIntegrator.step``; ``loop/T`` the rest (the belt
  scene's Python between the steps: records, power identity, events);
* the split of one step: residuals, Jacobian assemblies, factorisations, solves, and the
  rest of TS (BDF history, predictor, error estimate, SNES, the convergence test).

Writes ``bench/results/ts_bench.csv`` and prints the tables with the machine and commit.
"""
from __future__ import annotations

import argparse
import os
import platform
import subprocess
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "results"

#: the Newton and refresh settings before this work (kappa 0.1, refresh at rate 0.3 or 3
#: iterations, shift change 0.2, after every rejected step)
OLD = {"newton_kappa": 0.1, "refresh_rate": 0.3, "refresh_after": 3, "shift_tol": 0.2, "refresh_on_reject": True}
#: the configurations compared: name -> TSIntegrator keyword arguments (the defaults are "sparse (default)")
CONFIGS = {
    "before (petsc LU, aij)": {"linear_solver": "petsc", "matrix_type": "aij", "lifting": "always", **OLD},
    "lu aij, old policy": {"linear_solver": "lu", "matrix_type": "aij", **OLD},
    "sparse baij, old policy": {"linear_solver": "sparse", "matrix_type": "baij", **OLD},
    "lu aij": {"linear_solver": "lu", "matrix_type": "aij"},
    "lu baij": {"linear_solver": "lu", "matrix_type": "baij"},
    "sparse (default)": {},
    "sparse, newton_kappa 0.3": {"newton_kappa": 0.3},
    "sparse rcm": {"petsc_options": {"pc_factor_mat_ordering_type": "rcm"}},
    "condensed": {"linear_solver": "condensed"},
    "sparse split": {"jacobian": "split"},
}


def _commit() -> str:
    out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT)
    return out.stdout.strip()


def machine() -> str:
    """The machine, its load and the commit (a line for the tables)."""
    return (f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load "
            f"{os.getloadavg()[0]:.2f}; commit {_commit()}")


class _Patched:
    """Within the block, the belt scene's TSIntegrator gets extra keyword arguments (belt.py untouched)."""

    def __init__(self, **kw):
        self.kw = kw

    def __enter__(self):
        import solver.numerics.timestepping as ts
        self._orig = ts.TSIntegrator
        kw = self.kw

        class Configured(self._orig):
            def __init__(self, *a, **k):
                super().__init__(*a, **{**k, **kw})
        ts.TSIntegrator = Configured
        return self

    def __exit__(self, *exc):
        import solver.numerics.timestepping as ts
        ts.TSIntegrator = self._orig


def belt_run(ref, v_over_uc: float, tol: float, ts_kwargs: dict, order: int = 3, periods: float = 40.0) -> dict:
    """One belt run from the standard start; frequency, counters and CPU times."""
    from solver.rod.scenes import belt_io
    from solver.rod.scenes.belt import BeltOptions, BeltSimulation

    fin = {"cpu": 0.0}
    orig_finish = BeltSimulation._finish

    def timed_finish(self, *a, **k):
        c0 = time.process_time()
        out = orig_finish(self, *a, **k)
        fin["cpu"] += time.process_time() - c0
        return out
    orig_run = BeltSimulation.run
    runc = {"cpu": 0.0}

    def timed_run(self, *a, **k):
        c0 = time.process_time()
        out = orig_run(self, *a, **k)
        runc["cpu"] += time.process_time() - c0
        return out
    BeltSimulation._finish, BeltSimulation.run = timed_finish, timed_run
    try:
        with _Patched(**ts_kwargs):
            w0 = time.perf_counter()
            sim, run = belt_io.run_belt(ref, v_over_uc * ref.U_c, options=BeltOptions(tol=tol, order=order),
                                        t_max=periods * ref.T_c)
            wall = time.perf_counter() - w0
    finally:
        BeltSimulation._finish, BeltSimulation.run = orig_finish, orig_run
    s = belt_io.belt_summary(sim, run, ref)
    st = sim.integ.stats.as_dict()
    T = s["simulated_time"] / ref.T_c
    cpu_loop = runc["cpu"] - fin["cpu"]
    out = {"pattern": s["pattern"], "freq": s["frequency_over_Omega_c"], "amp": s["amplitude_over_R_c"],
           "periods": T, "steps": run.steps, "rejected": run.rejected_steps, "wall": wall,
           "cpu_run": cpu_loop, "cpu_finish": fin["cpu"], "cpu_ts": st["cpu_total"],
           "cpu_residual": st["cpu_residual"], "cpu_jacobian": st["cpu_jacobian"],
           "cpu_factor": st.get("cpu_factor"), "cpu_solve": st.get("cpu_solve"),
           "residuals": st["residuals"], "jacobians": st["jacobians"], "reshifts": st.get("reshifts", 0),
           "factorizations": st.get("factorizations"), "newton": st["newton_iterations"],
           "reasons": {k: st[k] for k in st if k.startswith("refresh_")}}
    sim.integ.destroy()
    return out


def _median(runs: list[dict]) -> dict:
    """The first run's results with the median CPU and wall times of all."""
    out = dict(runs[0])
    for key in ("wall", "cpu_run", "cpu_finish", "cpu_ts", "cpu_residual", "cpu_jacobian", "cpu_factor", "cpu_solve"):
        vals = [r[key] for r in runs if r[key] is not None]
        out[key] = float(np.median(vals)) if vals else None
    for r in runs[1:]:                       # the runs are deterministic: the same steps each time
        if r["steps"] != out["steps"] or r["freq"] != out["freq"]:
            out["pattern"] += " (runs differ!)"
    return out


def _row(name, tol, r, f_ref) -> dict:
    T = r["periods"]
    err = abs(r["freq"] / f_ref - 1.0) if r["freq"] and f_ref else None
    n = max(r["steps"], 1)
    ts_other = r["cpu_ts"] - r["cpu_residual"] - r["cpu_jacobian"] - (r["cpu_factor"] or 0.0) - (r["cpu_solve"] or 0.0)
    return {"config": name, "tol": tol, "pattern": r["pattern"], "freq": r["freq"], "err_freq": err,
            "cpu_per_T": r["cpu_run"] / T, "ts_per_T": r["cpu_ts"] / T, "loop_per_T": (r["cpu_run"] - r["cpu_ts"]) / T,
            "finish_s": r["cpu_finish"], "wall_per_T": r["wall"] / T, "steps_per_T": r["steps"] / T,
            "newton_per_step": r["newton"] / n, "jac_per_step": r["jacobians"] / n,
            "fact_per_step": (r["factorizations"] or r["jacobians"]) / n,
            "ms_step": 1e3 * r["cpu_ts"] / n, "ms_res": 1e3 * r["cpu_residual"] / n,
            "ms_jac": 1e3 * r["cpu_jacobian"] / n, "ms_fact": 1e3 * (r["cpu_factor"] or 0.0) / n,
            "ms_solve": 1e3 * (r["cpu_solve"] or 0.0) / n, "ms_ts_other": 1e3 * ts_other / n,
            "ms_loop": 1e3 * (r["cpu_run"] - r["cpu_ts"]) / n, "steps": r["steps"], "rejected": r["rejected"],
            "jacobians": r["jacobians"], "factorizations": r["factorizations"], "reasons": r["reasons"]}


def _fmt(x, f):
    return format(x, f) if isinstance(x, (int, float)) and x is not None else "-"


def print_rows(rows) -> None:
    print(f"{'config':24s} {'tol':>7s} {'err f':>8s} {'cpu/T':>6s} {'ts/T':>6s} {'loop/T':>6s} {'wall/T':>6s} "
          f"{'st/T':>5s} {'nwt':>4s} {'fac':>5s} | ms/step: {'ts':>5s} {'res':>5s} {'jac':>5s} {'fact':>5s} "
          f"{'solve':>5s} {'other':>5s} {'loop':>5s}")
    for r in rows:
        print(f"{r['config']:24s} {r['tol']:7.0e} {_fmt(r['err_freq'], '8.1e')} {r['cpu_per_T']:6.3f} "
              f"{r['ts_per_T']:6.3f} {r['loop_per_T']:6.3f} {r['wall_per_T']:6.3f} {r['steps_per_T']:5.1f} "
              f"{r['newton_per_step']:4.2f} {r['fact_per_step']:5.3f} | {r['ms_step']:13.2f} {r['ms_res']:5.2f} "
              f"{r['ms_jac']:5.2f} {r['ms_fact']:5.2f} {r['ms_solve']:5.2f} {r['ms_ts_other']:5.2f} "
              f"{r['ms_loop']:5.2f}")


def work_precision(configs, tols, repeats: int, cells: int = 40, degree: int = 3, v: float = 0.9,
                   ref_tol: float = 1e-8) -> list[dict]:
    """Each configuration at each tolerance, against the reference run (tol ``ref_tol``)."""
    from solver.rod.model import Thread
    from solver.rod.problem import Discretisation
    from solver.rod.scenes import belt_io
    ref = belt_io.prepare(Thread(H=1.0, a0=0.05, U0=0.05), Discretisation(n_cells=cells, degree=degree))
    fine = belt_run(ref, v, ref_tol, {})
    print(f"reference: {cells} P{degree} cells, tol {ref_tol:g}: f/Omega_c = {fine['freq']:.10f} "
          f"({fine['steps']} steps)")
    rows = []
    for tol in tols:
        # the repeats interleaved (A B C A B C ...): a change of the machine's load falls on all
        runs = {name: [] for name in configs}
        for _ in range(repeats):
            for name in configs:
                runs[name].append(belt_run(ref, v, tol, CONFIGS[name]))
        for name in configs:
            rows.append(_row(name, tol, _median(runs[name]), fine["freq"]))
        print_rows(rows[-len(configs):])
    return rows


def linear_solvers(cells: int = 40, degree: int = 3, repeats: int = 21) -> list[dict]:
    """Factorisation and solve CPU times (medians) of each solver on a belt Jacobian, and their agreement."""
    from petsc4py import PETSc

    from solver.numerics import linsolve
    from solver.numerics.condensed import CondensedLU, IntervalLayout
    from solver.rod.model import Thread
    from solver.rod.problem import Discretisation
    from solver.rod.scenes import belt_io
    ref = belt_io.prepare(Thread(H=1.0, a0=0.05, U0=0.05), Discretisation(n_cells=cells, degree=degree))
    with _Patched(linear_solver="lu", matrix_type="baij"):
        sim, _ = belt_io.run_belt(ref, 0.9 * ref.U_c, t_max=3 * ref.T_c)
    integ = sim.integ
    Ab = integ.A                                     # BAIJ, the last Newton matrix
    Aa = PETSc.Mat()
    Ab.convert("aij", Aa)                           # a copy (without ``out`` petsc4py converts in place)
    b = Aa.createVecLeft()
    b.setRandom()
    x = b.duplicate()
    rows = []

    def median(f, n=repeats):
        ts = []
        for _ in range(n):
            c0 = time.process_time()
            f()
            ts.append(time.process_time() - c0)
        return 1e3 * float(np.median(ts))

    def pc_case(name, ctx, M):
        pc = linsolve.python_pc(ctx, M)
        fac = median(lambda: (M.stateIncrease(), pc.setUp()))
        sol = median(lambda: pc.apply(b, x))
        r = b.duplicate()
        Aa.mult(x, r)
        r.axpy(-1.0, b)
        rows.append({"solver": name, "ms_factor": fac, "ms_solve": sol, "residual": r.norm() / b.norm(),
                     "x": x.getArray().copy()})
        pc.destroy()

    pc_case("PETSc LU, dolfinx pattern (aij)", linsolve.SparseLU(compress=False), Aa)
    pc_case("PETSc LU, dolfinx pattern (baij)", linsolve.SparseLU(compress=False), Ab)
    pc_case("PETSc LU, true nonzeros (qmd)", linsolve.SparseLU(), Ab)
    pc_case("PETSc LU, true nonzeros (rcm)", linsolve.SparseLU(ordering="rcm"), Ab)
    lay = IntervalLayout.from_space(sim.bvp.V)
    pc_case("condensed (numpy, LAPACK)", linsolve.CondensedPC(lay), Ab)
    # the parts of the condensed factorisation
    rd = linsolve.MatrixReader(Ab)
    lu = CondensedLU(lay, rd.indptr, rd.indices)
    lu.compose(rd.csr_index)
    N, ni, bs = lu.N, lu.ni, lu.bs
    kii = np.random.default_rng(0).standard_normal((N, ni, ni)) + 10 * np.eye(ni)
    kib = np.random.default_rng(1).standard_normal((N, ni, 2 * bs))
    parts = {"gather": median(lambda: lu.factor_source(rd.source(Ab))) - median(lambda: np.linalg.inv(kii))
             - 2 * median(lambda: kii @ kib),
             "inv": median(lambda: np.linalg.inv(kii)), "2 matmul": 2 * median(lambda: kii @ kib)}
    base = rows[0]["x"]
    for r in rows:
        r["rel_diff_vs_lu"] = float(np.linalg.norm(r["x"] - base) / np.linalg.norm(base))
        del r["x"]
    print(f"linear solvers on a belt Jacobian ({Aa.getSize()[0]} unknowns, {cells} P{degree} cells, "
          f"{len(rd.indices)} entries in dolfinx's pattern); CPU ms, medians of {repeats}:")
    for r in rows:
        print(f"  {r['solver']:36s} factor {r['ms_factor']:7.3f}  solve {r['ms_solve']:6.3f}  "
              f"rel. residual {r['residual']:.1e}  |x - x_lu|/|x_lu| {r['rel_diff_vs_lu']:.1e}")
    print("  condensed factorisation parts: " + ", ".join(f"{k} {v:.2f} ms" for k, v in parts.items()))
    integ.destroy()
    return rows


def meshes(tol: float = 2e-6, v: float = 0.9, ref_tol: float = 1e-8,
           grid=((3, 16), (3, 24), (2, 40), (2, 60), (3, 40))) -> list[dict]:
    """Each mesh at ``tol``: the frequency's error against 40 P3 cells at ``ref_tol`` (time and space), and the cost.

    (Finer meshes are left out: 60 P3 cells need twice the steps, stability-limited, and 60 P2
    cells at tol 1e-7 ran for more than 8 minutes; docs/timestepping.md.)
    """
    from solver.rod.model import Thread
    from solver.rod.problem import Discretisation
    from solver.rod.scenes import belt_io
    th = Thread(H=1.0, a0=0.05, U0=0.05)
    f_ref = belt_run(belt_io.prepare(th, Discretisation(n_cells=40, degree=3)), v, ref_tol, {})["freq"]
    rows = []
    print(f"reference: 40 P3 cells, tol {ref_tol:g}: f/Omega_c = {f_ref:.10f}")
    print(f"{'P':>2s} {'cells':>5s} {'dofs':>5s} {'err f':>8s} {'cpu/T':>6s} {'st/T':>5s}")
    for degree, cells in grid:
        ref = belt_io.prepare(th, Discretisation(n_cells=cells, degree=degree))
        r = belt_run(ref, v, tol, {}, periods=25)
        rows.append({"degree": degree, "cells": cells, "dofs": (degree * cells + 1) * 20, "freq": r["freq"],
                     "err": abs(r["freq"] / f_ref - 1.0) if r["freq"] else None,
                     "cpu_per_T": r["cpu_run"] / r["periods"], "steps_per_T": r["steps"] / r["periods"]})
        x = rows[-1]
        print(f"{degree:2d} {cells:5d} {x['dofs']:5d} {_fmt(x['err'], '8.1e')} {x['cpu_per_T']:6.3f} "
              f"{x['steps_per_T']:5.1f}")
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer settings (a smoke run of the script)")
    ap.add_argument("--only", choices=("work", "solvers", "mesh"), default=None)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--configs", nargs="*", default=None)
    ap.add_argument("--tols", nargs="*", type=float, default=None)
    a = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    print(machine())
    if a.only in (None, "solvers"):
        linear_solvers(repeats=7 if a.quick else 21)
    if a.only in (None, "mesh"):
        meshes(grid=((3, 16), (2, 40)) if a.quick else meshes.__defaults__[3])
    if a.only in (None, "work"):
        configs = a.configs or (["before (petsc LU, aij)", "sparse (default)"] if a.quick else list(CONFIGS))
        tols = a.tols or ([1e-5] if a.quick else [1e-5, 2e-6])
        rows = work_precision(configs, tols, 1 if a.quick else a.repeats)
        from solver.framework.results import write_csv
        cols = [k for k in rows[0] if k != "reasons"]
        write_csv(OUT / "ts_bench.csv", cols, [[r[c] for c in cols] for r in rows])
        print(machine())
        print_rows(rows)


if __name__ == "__main__":
    main()
