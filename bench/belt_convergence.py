"""Converged answers where the thread touches down: the belt scene at three resolutions.

    python bench/belt_convergence.py [--H 1.0] [--v 0.30,0.35,0.60] [--levels 40:1e-5,56:3e-6,80:1e-6]
                                     [--periods 120] [--out bench/results/belt_convergence.jsonl]

Each speed is run from the coil (independent starts, as `belt`) at every level (cells and
tolerance refined together); the frequency, wavelength and amplitude of each level, their
differences from level to level, the observed ratio of successive differences, the
extrapolated value (Richardson with the observed ratio, or the finest value when the
differences do not shrink) and its estimated error (the last difference, or the
extrapolation's correction), and the touchdowns per period. One JSON line per run is appended
to ``--out`` (resumable); the table is printed at the end.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

QUANTITIES = ("frequency_over_Omega_c", "wavelength_over_R_c", "amplitude_over_R_c")


def run(H: float, v: float, cells: int, tol: float, periods: float) -> dict:
    """One belt run from the coil; its summary's numbers."""
    from solver.rod.model import Thread
    from solver.rod.problem import Discretisation
    from solver.rod.scenes import belt_io
    from solver.rod.scenes.belt import BeltOptions

    t0 = time.perf_counter()
    ref = belt_io.prepare(Thread(H=H, a0=0.05, U0=0.05), Discretisation(n_cells=cells, degree=3))
    sim, r = belt_io.run_belt(ref, v * ref.U_c, options=BeltOptions(tol=tol, order=3), t_max=periods * ref.T_c)
    s = belt_io.belt_summary(sim, r, ref)
    return {"H": H, "v": v, "cells": cells, "tol": tol, "status": s["status"], "pattern": s["pattern"],
            "reason": s["reason"], "frequency_over_Omega_c": s["frequency_over_Omega_c"],
            "wavelength_over_R_c": s["wavelength"] / ref.R_c if s["wavelength"] else None,
            "amplitude_over_R_c": s["amplitude_over_R_c"], "touchdowns_per_period": s["touchdowns_per_period"],
            "events": s["events"], "wall_s": time.perf_counter() - t0}


def estimate(values: list[float]) -> dict:
    """Differences, their ratio, and the extrapolated value with its error estimate."""
    d = [b - a for a, b in zip(values[:-1], values[1:])]
    out = {"values": values, "differences": d}
    if len(d) >= 2 and d[-2] != 0 and abs(d[-1]) < abs(d[-2]):
        q = d[-1] / d[-2]                       # the observed contraction of the differences
        corr = d[-1] * q / (1 - q)
        out.update(ratio=q, value=values[-1] + corr, error=abs(corr), shrinking=True)
    else:
        out.update(ratio=None, value=values[-1], error=abs(d[-1]) if d else None, shrinking=False)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--H", type=float, default=1.0)
    ap.add_argument("--v", default="0.30,0.35,0.60")
    ap.add_argument("--levels", default="40:1e-5,56:3e-6,80:1e-6")
    ap.add_argument("--periods", type=float, default=120.0)
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "belt_convergence.jsonl"))
    a = ap.parse_args(argv)
    levels = [(int(c), float(t)) for c, t in (x.split(":") for x in a.levels.split(","))]
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    rows = [json.loads(line) for line in out.read_text().splitlines()] if out.is_file() else []
    for v in (float(x) for x in a.v.split(",")):
        for cells, tol in levels:
            if any(r["H"] == a.H and r["v"] == v and r["cells"] == cells and r["tol"] == tol for r in rows):
                continue
            row = run(a.H, v, cells, tol, a.periods)
            rows.append(row)
            with out.open("a") as f:
                f.write(json.dumps(row) + "\n")
            print(f"H = {a.H:g} V/U_c = {v:.3f} {cells} cells tol {tol:g}: {row['status']} {row['pattern']} "
                  f"f {row['frequency_over_Omega_c']} ({row['wall_s']:.0f} s)", flush=True)
    print("| V/U_c | level (cells, tol) | pattern | f/Omega_c | lambda/R_c | A/R_c | touchdowns/period |")
    print("|---|---|---|---|---|---|---|")
    for v in (float(x) for x in a.v.split(",")):
        sel = [next(r for r in rows if r["H"] == a.H and r["v"] == v and r["cells"] == c and r["tol"] == t)
               for c, t in levels]
        for r in sel:
            print(f"| {v:.3f} | {r['cells']}, {r['tol']:g} | {r['pattern']} | {r['frequency_over_Omega_c']} | "
                  f"{r['wavelength_over_R_c']} | {r['amplitude_over_R_c']:.5g} | {r['touchdowns_per_period']:.3g} |")
        if all(r["status"] == "ok" and r["frequency_over_Omega_c"] for r in sel):
            for q in QUANTITIES:
                e = estimate([r[q] for r in sel])
                trend = "shrinking" if e["shrinking"] else "NOT shrinking"
                print(f"  {q}: differences {[f'{x:.2e}' for x in e['differences']]}, ratio {e['ratio']}, "
                      f"value {e['value']:.6g} +- {e['error']:.1e} ({trend})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
