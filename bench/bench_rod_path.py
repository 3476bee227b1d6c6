"""The numbers of the README's "Tool paths" rows for ``--model rod`` (python bench/bench_rod_path.py [SECTION...]).

The FE rod (the belt scene, its substrate following the path) at H = 1, a0 = U0 = 0.05 (the
stitch example's thread: U_c = 63.2 mm/s, R_c = 1.86 mm at 21.7 mm with nu = 1e-2), P3
cells (``--cells``, default 40 as ``belt``), tol 1e-5, BDF3. Sections (all by default):

* ``line``: a straight path heading 0, 30, 135 and 180 degrees against ``belt`` at the same
  speed (0.15 and 0.9 U_c): pattern, period, width, trace turned back; the belt at tol/2
  (the time-stepping error); the belt's own detector; wall time per coiling period;
* ``corners``: 90 degree corners at 0.9 and 0.15 U_c, ``--phases`` phases of the incoming
  stitch, both senses, from one checkpointed incoming move; the GM's (gm_studies) beside;
  the picture docs/img/path_rod_corners.png;
* ``blend``: one corner (0.9 U_c, phase 0, left) blended over 0.2, 0.1, 0.05, 0.02 T_c and
  jumped (consistent restart), at tol 1e-5 and 2.5e-6;
* ``tolcorner``: the corners of ``corners`` (4 phases, left) at tol/2: the time-stepping error;
* ``replot``: the picture again from the saved results.

Results go to bench/results/rod_path_<section>.json.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from solver.rod.model import Thread  # noqa: E402
from solver.rod.problem import Discretisation  # noqa: E402
from solver.rod.scenes import belt_io  # noqa: E402
from solver.studies.toolpath import gm_studies  # noqa: E402
from solver.studies.toolpath.rod_laying import RodOptions  # noqa: E402
from solver.studies.toolpath.rod_studies import (  # noqa: E402
    belt_detected,
    belt_records,
    corner,
    corner_prerun,
    line_against_belt,
    trace_difference,
)

OUT = ROOT / "bench" / "results"
#: outgoing periods of the corners (meanders this close to U_c settle over several wavelengths)
PERIODS_OUT = {0.9: 30.0, 0.15: 15.0}


def _clean(x):
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items() if k not in ("sim", "run", "trace", "t")}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if dataclasses.is_dataclass(x):
        return _clean(dataclasses.asdict(x))
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    return x


def save(name, data):
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"rod_path_{name}.json").write_text(json.dumps(_clean(data), indent=1, default=str))


def line(ref, opt):
    res = []
    for v in (0.15, 0.9):
        t0 = time.perf_counter()
        r = line_against_belt(ref, v, (0.0, 30.0, 135.0, 180.0), 20.0, opt)
        b, mb = r["belt"], r["belt"]["move"]
        half = belt_records(ref, v * ref.U_c, b["sim"].t, dataclasses.replace(opt, tol=opt.tol / 2))
        mh = half["move"]
        err = {"dT_rel": abs(mh.T / mb.T - 1), "dwidth_R_c": abs(mh.width - mb.width),
               "trace_R_c": trace_difference(b["t"], b["trace"], half["t"], half["trace"]) / ref.R_c}
        det = belt_detected(ref, v * ref.U_c, opt)
        print(f"v = {v}: belt {mb.pattern}, T = {mb.T / ref.T_c:.7f} T_c, width {mb.width:.5f} R_c, settle "
              f"{mb.settle / ref.T_c:.3g} T_c; {b['steps']} steps, {b['wall_per_T_c']:.3f} s per T_c")
        print(f"   belt at tol/2: dT/T {err['dT_rel']:.2e}, dwidth {err['dwidth_R_c']:.2e} R_c, trace "
              f"{err['trace_R_c']:.2e} R_c; belt's detector: {det['pattern']}, T = {det['period'] / ref.T_c:.7f} T_c "
              f"(at t = {det['t'] / ref.T_c:.3g} T_c)")
        for p in r["paths"]:
            m = p["move"]
            print(f"   heading {p['heading_deg']:5.1f}: {m.pattern}, dT/T {p['dT_rel']:.2e}, dwidth "
                  f"{p['dwidth_R_c']:.2e} R_c, trace {p['trace_R_c']:.2e} R_c; {p['steps']} steps, "
                  f"{p['wall_per_T_c']:.3f} s per T_c")
        res.append({"v": v, "belt": {"move": mb, "wall_per_T_c": b["wall_per_T_c"], "steps": b["steps"]},
                    "tol_half": err,
                    "detector": {k: det[k] for k in ("pattern", "period", "status", "t")},
                    "paths": [{k: p[k] for k in p if k not in ("t", "trace")} for p in r["paths"]],
                    "took_s": time.perf_counter() - t0})
    save("line", res)
    return res


def corners(ref, opt, phases: int, senses=(1, -1), v_list=(0.9, 0.15), name="corners", plot=True):
    res = []
    for v in v_list:
        t0 = time.perf_counter()
        pre = corner_prerun(ref, v, opt, 16.0)
        runs = []
        for s in senses:
            for i in range(phases):
                c = corner(pre, i / phases, 90.0, s, PERIODS_OUT[v], keep_trace=True)
                runs.append(c)
                print(f"   v={v} {c['sense']:5s} phase {c['phase']:.3f} (in {c['phase_in']}): reach "
                      f"{c['outer_reach_over_R_c']:.4f}, overshoot {c['overshoot_over_R_c']}, settle "
                      f"{c['settle_over_R_c']} R_c; {c['pattern_in']} -> {c['pattern_out']}, {c['wall_time_s']:.1f} s",
                      flush=True)
        gm = gm_studies.corner_study(v, 90.0, 8) if plot else None

        def rng(rs, key):
            x = [r[key] for r in rs if r[key] is not None]
            return [min(x), max(x)] if x else None

        T = pre["T"] * ref.U_c / ref.R_c
        rec = {"v": v, "T_R_c": T, "wavelength_R_c": v * T, "pattern_in": pre["move"].pattern,
               "overshoot_R_c": rng(runs, "overshoot_over_R_c"), "outer_reach_R_c": rng(runs, "outer_reach_over_R_c"),
               "settle_R_c": rng(runs, "settle_over_R_c"), "patterns_out": sorted({r["pattern_out"] for r in runs}),
               "unsettled": sum(r["settle_si"] is None for r in runs), "prerun_s": pre["wall_time_s"],
               "runs": [{k: r[k] for k in r if k not in ("trace",)} for r in runs],
               "took_s": time.perf_counter() - t0}
        if gm is not None:
            rec["gm"] = {k: gm[k] for k in ("overshoot_R_c", "outer_reach_R_c", "settle_R_c", "patterns_out")}
            rec["gm"]["T_R_c"] = gm["runs"][0]["period"]
            rec["gm"]["runs"] = [{k: r[k] for k in ("sense", "phase", "overshoot_si", "outer_reach_si", "settle_si")}
                                 for r in gm["runs"]]
        print(f"v = {v}: rod {rec['pattern_in']} (wavelength {rec['wavelength_R_c']:.3f} R_c): overshoot "
              f"{rec['overshoot_R_c']}, reach {rec['outer_reach_R_c']}, settle {rec['settle_R_c']} R_c; "
              f"{rec['took_s']:.0f} s" + (f"; GM: overshoot {rec['gm']['overshoot_R_c']}, settle "
                                            f"{rec['gm']['settle_R_c']}" if gm is not None else ""), flush=True)
        if plot:
            rec["_traces"] = _traces(ref, runs, v, gm)
        res.append(rec)
    if plot:
        OUT.mkdir(parents=True, exist_ok=True)
        np.savez(OUT / f"rod_path_{name}_traces.npz",
                 **{f"{r['v']}|{tag}|{k}": np.asarray(x[k]) for r in res for tag, x in r["_traces"].items()
                    for k in ("xy", "phase", "overshoot")})
        replot(res, name)
    for r in res:
        r.pop("_traces", None)
    save(name, res)
    return res


def replot(res=None, name="corners"):
    """docs/img/path_rod_corners.png from the saved results (bench/results/rod_path_corners*.json, .npz)."""
    from postprocess.path_plots import plot_corner_comparison
    if res is None:
        res = json.loads((OUT / f"rod_path_{name}.json").read_text())
        z = np.load(OUT / f"rod_path_{name}_traces.npz")
        for r in res:
            r["_traces"] = {}
            for key in z.files:
                v, tag, k = key.split("|")
                if float(v) == r["v"]:
                    r["_traces"].setdefault(tag, {})[k] = z[key] if k == "xy" else float(z[key])
    plot_corner_comparison(res, ROOT / "docs" / "img" / "path_rod_corners.png")


def _traces(ref, runs, v, gm):
    """The laid thread near the corner, in R_c from the corner, for the rod's and the GM's most and least overshoot."""
    out = {}
    left = [r for r in runs if r["sense"] == "left"]
    for tag, r in (("rod_max", max(left, key=lambda r: r["outer_reach_si"])),
                   ("rod_min", min(left, key=lambda r: r["outer_reach_si"]))):
        q = (np.asarray(r["trace"]) - np.asarray(r["corner_xy"])) / ref.R_c
        out[tag] = {"xy": q, "phase": r["phase"], "overshoot": r["overshoot_over_R_c"]}
    if gm is not None:
        lg = [r for r in gm["runs"] if r["sense"] == "left"]
        for tag, r in (("gm_max", max(lg, key=lambda r: r["outer_reach_si"])),
                       ("gm_min", min(lg, key=lambda r: r["outer_reach_si"]))):
            c = gm_studies.corner(v, 90.0, r["phase"], 1, keep_trace=True)
            out[tag] = {"xy": np.asarray(c["trace"]) - np.asarray(c["corner_xy"]), "phase": r["phase"],
                        "overshoot": c["overshoot_si"]}
    return out


def blend(ref, opt):
    res = []
    for tol in (opt.tol, opt.tol / 4):
        o = dataclasses.replace(opt, tol=tol)
        pre = corner_prerun(ref, 0.9, o, 16.0)
        rows = []
        for mode, bl in (("jump", opt.blend), ("blend", 0.2), ("blend", 0.1), ("blend", 0.05), ("blend", 0.02)):
            pre["opt"] = dataclasses.replace(o, corners=mode, blend=bl)
            c = corner(pre, 0.0, 90.0, 1, PERIODS_OUT[0.9])
            rows.append({"mode": mode, "blend_T_c": bl if mode == "blend" else 0.0,
                         **{k: c[k] for k in ("outer_reach_over_R_c", "overshoot_over_R_c", "settle_over_R_c",
                                              "status", "wall_time_s", "pattern_out")}})
            print(f"tol {tol:.2g} {mode:5s} {rows[-1]['blend_T_c']:.2f} T_c: reach {c['outer_reach_over_R_c']:.5f}, "
                  f"overshoot {c['overshoot_over_R_c']:.5f}, settle {c['settle_over_R_c']:.4g} R_c, "
                  f"{c['wall_time_s']:.1f} s", flush=True)
        res.append({"tol": tol, "rows": rows})
    save("blend", res)
    return res


def tolcorner(ref, opt, phases: int):
    res = {}
    for tol in (opt.tol, opt.tol / 2):
        res[str(tol)] = corners(ref, dataclasses.replace(opt, tol=tol), phases, senses=(1,), name=f"tol_{tol:g}",
                                plot=False)
    a, b = res[str(opt.tol)], res[str(opt.tol / 2)]
    for ra, rb in zip(a, b):
        d = {k: max(abs((x[k] or 0) - (y[k] or 0)) for x, y in zip(ra["runs"], rb["runs"]))
             for k in ("overshoot_over_R_c", "outer_reach_over_R_c", "settle_over_R_c")}
        print(f"v = {ra['v']}: tol against tol/2, largest difference over the phases: {d}")
        ra["tol_half_difference"] = d
    save("tolcorner", res)
    return res


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("sections", nargs="*", default=["line", "corners", "blend", "tolcorner"])
    ap.add_argument("--cells", type=int, default=40)
    ap.add_argument("--phases", type=int, default=8)
    ap.add_argument("--tol", type=float, default=1e-5)
    a = ap.parse_args()
    print(f"load average {os.getloadavg()}, {a.cells} P3 cells, tol {a.tol:g}", flush=True)
    t0 = time.perf_counter()
    ref = belt_io.prepare(Thread(H=1.0, a0=0.05, U0=0.05), Discretisation(n_cells=a.cells, degree=3))
    print(f"coil: U_c = {ref.U_c:.6g}, R_c = {ref.R_c:.6g}, T_c = {ref.T_c:.6g} ({ref.wall_time_s:.1f} s)", flush=True)
    opt = RodOptions(tol=a.tol)
    for s in a.sections:
        {"line": lambda: line(ref, opt), "corners": lambda: corners(ref, opt, a.phases),
         "blend": lambda: blend(ref, opt), "tolcorner": lambda: tolcorner(ref, opt, 4), "replot": replot}[s]()
    print(f"load average {os.getloadavg()}; {time.perf_counter() - t0:.0f} s", flush=True)

