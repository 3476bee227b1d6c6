"""The belt scene on a grid of heights and belt speeds: does any run fall over, and what does each cost?

    python bench/belt_grid.py [--H 0.5,0.7,0.9,1.1,1.4] [--v-min 0.05 --v-max 1.2 --dv 0.05]
                              [--periods 40] [--workers 2] [--out bench/results/belt_grid.jsonl]
                              [--cells 40 --tol 1e-5]

Independent runs from the steady coil (the belt ramped up from rest), default settings of the
``belt`` case (a0 = U0 = 0.05, 40 P3 cells, tol 1e-5, BDF3, at most ``--periods`` coiling
periods). One JSON line per run in ``--out`` (appended as each run ends: the grid resumes
where it stopped; points already there are not run again), with the run's status, pattern,
frequency, wavelength and amplitude, events, the checks (volume balance, power identity,
penetration, tangent), steps and wall time. At the end a Markdown table per height and the
totals (failures, not_periodic, worst penetration and volume balance, median and worst wall
time) are printed. Runs are handed to ``--workers`` processes as they become free.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

KEYS = ("status", "pattern", "reason", "frequency_over_Omega_c", "amplitude_over_R_c", "simulated_time", "T_c",
        "steps", "rejected_steps", "retries", "events", "touchdowns_per_period", "mass_balance", "power_balance",
        "max_penetration_over_R_c", "max_tangent_defect", "max_press_over_R_c", "event_remap_error",
        "return_distance", "periods_measured", "wall_time_s", "R_c", "U_c")

_CACHE: dict = {}


def run_point(item) -> dict:
    """One belt run at (H, v) from the coil; the coil is solved once per height in each worker."""
    H, v, periods, cells, tol = item
    from solver.rod.model import Thread
    from solver.rod.problem import Discretisation
    from solver.rod.scenes import belt_io
    from solver.rod.scenes.belt import BeltOptions

    t0 = time.perf_counter()
    key = (H, cells)
    if key not in _CACHE:
        _CACHE[key] = belt_io.prepare(Thread(H=H, a0=0.05, U0=0.05), Discretisation(n_cells=cells, degree=3))
    ref = _CACHE[key]
    sim, run = belt_io.run_belt(ref, v * ref.U_c, options=BeltOptions(tol=tol, order=3), t_max=periods * ref.T_c)
    s = belt_io.belt_summary(sim, run, ref)
    row = {k: s.get(k) for k in KEYS}
    row["wavelength_over_R_c"] = s["wavelength"] / ref.R_c if s["wavelength"] else None
    row.update(H=H, v=v, cells=cells, tol=tol, periods_max=periods, wall_s=time.perf_counter() - t0,
               ts_s=run.stats["t_total"], pid=os.getpid())
    return row


def table(rows: list[dict]) -> str:
    """Markdown: one line per run, grouped by height."""
    out = ["| H | V/U_c | status | pattern | f/Omega_c | lambda/R_c | touchdowns/period | penetration/R_c | "
           "wall s |", "|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: (r["H"], r["v"])):
        f = "-" if r["frequency_over_Omega_c"] is None else f"{r['frequency_over_Omega_c']:.5f}"
        w = "-" if r["wavelength_over_R_c"] is None else f"{r['wavelength_over_R_c']:.4g}"
        out.append(f"| {r['H']:g} | {r['v']:.2f} | {r['status']} | {r['pattern']} | {f} | {w} | "
                   f"{r['touchdowns_per_period']:.3g} | {r['max_penetration_over_R_c']:.1e} | {r['wall_s']:.1f} |")
    return "\n".join(out)


SHORT = {"translated_coiling": "TC", "alternating_loops": "AL", "asymmetric_alternating_loops": "aAL",
         "W_pattern": "W", "meanders": "M", "asymmetric_meanders": "aM", "straight": "S", "steady_coiling": "C",
         "not_periodic": "NP", "failed": "FAILED"}


def matrix(rows: list[dict]) -> str:
    """Markdown: a row per belt speed, a column per height; the pattern (short) and f/Omega_c."""
    Hs = sorted({r["H"] for r in rows})
    vs = sorted({round(r["v"], 6) for r in rows})
    at = {(r["H"], round(r["v"], 6)): r for r in rows}
    out = ["| V/U_c | " + " | ".join(f"H = {H:g}" for H in Hs) + " |", "|---" * (len(Hs) + 1) + "|"]
    for v in vs:
        cells = []
        for H in Hs:
            r = at.get((H, v))
            if r is None:
                cells.append("")
                continue
            name = SHORT.get(r["pattern"], r["pattern"])
            f = r["frequency_over_Omega_c"]
            td = r["touchdowns_per_period"] or 0.0
            cells.append(name + ("" if f is None else f" {f:.4f}") + (" *" if td > 0 else ""))
        out.append(f"| {v:.2f} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def totals(rows: list[dict]) -> str:
    """The grid's verdict in a few lines."""
    walls = np.array([r["wall_s"] for r in rows])
    lines = [f"{len(rows)} runs: {sum(r['status'] == 'ok' for r in rows)} ok, "
             f"{sum(r['status'] == 'not_periodic' for r in rows)} not_periodic, "
             f"{sum(r['status'] == 'failed' for r in rows)} failed",
             f"worst penetration {max(r['max_penetration_over_R_c'] for r in rows):.2e} R_c, worst volume balance "
             f"{max(r['mass_balance'] for r in rows):.2e}, worst tangent defect "
             f"{max(r['max_tangent_defect'] for r in rows):.2e}",
             f"wall time per run: median {np.median(walls):.1f} s, worst {walls.max():.1f} s, "
             f"total {walls.sum():.0f} s"]
    for H in sorted({r["H"] for r in rows}):
        w = np.array([r["wall_s"] for r in rows if r["H"] == H])
        lines.append(f"  H = {H:g}: median {np.median(w):.1f} s, worst {w.max():.1f} s")
    bad = [r for r in rows if r["status"] != "ok"]
    for r in bad:
        lines.append(f"  {r['status']} at H = {r['H']:g}, V/U_c = {r['v']:.2f}: {r['reason']}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--H", default="0.5,0.7,0.9,1.1,1.4")
    ap.add_argument("--v-min", type=float, default=0.05)
    ap.add_argument("--v-max", type=float, default=1.2)
    ap.add_argument("--dv", type=float, default=0.05)
    ap.add_argument("--periods", type=float, default=40.0)
    ap.add_argument("--cells", type=int, default=40)
    ap.add_argument("--tol", type=float, default=1e-5)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--long-periods", type=float, default=80.0,
                    help="a run not periodic within --periods is run again to this many (0: not)")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "belt_grid.jsonl"))
    a = ap.parse_args(argv)
    Hs = [float(x) for x in a.H.split(",")]
    vs = [round(v, 6) for v in np.arange(a.v_min, a.v_max + 0.5 * a.dv, a.dv)]
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    done = []
    if out.is_file():
        done = [json.loads(line) for line in out.read_text().splitlines() if line.strip()]
    have = {(r["H"], round(r["v"], 6), r["cells"], r["tol"], r["periods_max"]) for r in done}
    items = [(H, v, a.periods, a.cells, a.tol) for H in Hs for v in vs
             if (H, v, a.cells, a.tol, a.periods) not in have]
    # the runs not periodic within --periods, again to --long-periods (is the orbit really aperiodic?)
    if a.long_periods > a.periods:
        items += [(r["H"], round(r["v"], 6), a.long_periods, a.cells, a.tol) for r in done
                  if r["status"] == "not_periodic" and r["periods_max"] == a.periods
                  and (r["H"], round(r["v"], 6), a.cells, a.tol, a.long_periods) not in have]
    # the dearest first (the touchdown range) so that the workers finish together
    items.sort(key=lambda it: abs(it[1] - 0.45))
    print(f"{len(items)} runs to do ({len(have)} already in {out})", flush=True)
    rows = [r for r in done if r["H"] in Hs and round(r["v"], 6) in vs and r["cells"] == a.cells and r["tol"] == a.tol]
    t0 = time.perf_counter()
    if items:
        import multiprocessing as mp
        ctx = mp.get_context("spawn")
        with ctx.Pool(a.workers) as pool:
            for k, row in enumerate(pool.imap_unordered(run_point, items), 1):
                with out.open("a") as f:
                    f.write(json.dumps(row) + "\n")
                rows.append(row)
                if row["status"] == "not_periodic" and a.long_periods > row["periods_max"]:
                    print(f"  (not periodic within {row['periods_max']:g} periods: run it again with the same "
                          f"command to go on to {a.long_periods:g})", flush=True)
                print(f"[{k}/{len(items)}, {time.perf_counter() - t0:.0f} s] H = {row['H']:g} V/U_c = {row['v']:.2f}: "
                      f"{row['status']} {row['pattern']} ({row['wall_s']:.1f} s)", flush=True)
    # a point run twice (to --long-periods): its longer run is the one reported
    best: dict = {}
    for r in rows:
        key = (r["H"], round(r["v"], 6))
        if key not in best or r["periods_max"] > best[key]["periods_max"]:
            best[key] = r
    rows = list(best.values())
    print(table(rows))
    print(matrix(rows))
    print(totals(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
