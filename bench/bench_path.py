"""The numbers of the README's "Tool paths" section: the GM along tool paths (python bench/bench_path.py).

Prints, in the GM's units (R_c, arc length U_c t, speeds over U_c):
1. a straight move against the belt (gm_orbit) at five directions: state, trace, period;
2. circles of radius 5..40 R_c against the line: frequency differences and their decay;
3. 90 degree corners at v = 0.9 and 0.15, 8 phases, both senses: overshoot, reach, settle;
4. speed ramps: smooth (lag against the thresholds) and staircase (the sweep's grid);
5. wall times: 100 moves through the GM, and ``path`` end to end on the contract's file.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from solver.gm import kernels  # noqa: E402
from solver.gm.analysis import START  # noqa: E402
from solver.gm.curvature import seed_law  # noqa: E402
from solver.gm.model import GM, trace  # noqa: E402
from solver.gm.orbits import find_orbit, name_orbit  # noqa: E402
from solver.gm.path import Leg, OrbitCache, classify_leg, integrate_path  # noqa: E402
from solver.studies.toolpath.builtin import build  # noqa: E402
from solver.studies.toolpath.gm_studies import (  # noqa: E402
    _unit_setup,
    circle_frequency,
    corner_study,
    decay_rate,
    ramp_transitions,
)
from solver.studies.toolpath.laying import lay  # noqa: E402

LAW = seed_law()


def rot(a, xy):
    c, s = math.cos(a), math.sin(a)
    return np.column_stack([c * xy[:, 0] - s * xy[:, 1], s * xy[:, 0] + c * xy[:, 1]])


def straight():
    out = []
    for v in (0.15, 0.3, 0.8):
        orb, _ = find_orbit(GM(v, LAW), START.copy())
        pat, _ = name_orbit(GM(v, LAW), orb, crossings=False)
        worst = {"state": 0.0, "trace": 0.0, "period": 0.0}
        for b in (0, 30, 90, 135, 200):
            a = math.radians(b) + math.pi
            L = 60 * 2 * math.pi
            tr = integrate_path([Leg(L, v, a)], LAW, 0.01)
            n = tr.u.shape[0] - 1
            ref = np.empty((n + 1, 3))
            kernels.integrate(START.copy(), v, L / n, n, LAW.code, LAW.params, 0.0, np.empty((0, 4)), ref)
            e = max(np.max(np.abs(rot(-a, tr.u[:, :2]) - ref[:, :2])), np.max(np.abs(tr.u[:, 2] - a - ref[:, 2])))
            qb = trace(ref, tr.s, v)
            qb[:, 0] -= v * tr.s[-1]
            et = np.max(np.abs(tr.trace() - rot(a, qb)))
            lp = classify_leg(tr, 0, LAW, OrbitCache(LAW))
            assert lp.pattern == pat
            worst = {"state": max(worst["state"], e), "trace": max(worst["trace"], et),
                     "period": max(worst["period"], abs(lp.T - orb.T))}
        out.append({"v": v, "pattern": pat, "T": orb.T, **worst})
        print(f"straight v={v}: {pat}, T={orb.T:.10f}; max over 5 directions: state {worst['state']:.1e}, "
              f"trace {worst['trace']:.1e}, period {worst['period']:.1e}")
    return out


def circles():
    out = []
    for v in (0.15, 0.45):
        for sense in (1, -1):
            rows = [circle_frequency(v, r, LAW, sense=sense) for r in (5.0, 10.0, 20.0, 40.0)]
            p = decay_rate([r["rho"] for r in rows], [r["df"] for r in rows])
            out.append({"v": v, "sense": sense, "rows": rows, "rate": p})
            print(f"circle v={v} sense={sense:+d}: f_line={rows[0]['f_line']:.8f}; df at rho=5,10,20,40: "
                  + ", ".join(f"{r['df']:+.3e}" for r in rows) + f"; |df| ~ rho^-{p:.3f}; patterns "
                  + ", ".join(sorted({r["pattern_circle"] for r in rows})))
    return out


def corners():
    out = []
    for v in (0.9, 0.15):
        t0 = time.perf_counter()
        r = corner_study(v, 90.0, 8)
        took = time.perf_counter() - t0
        out.append({k: r[k] for k in ("v", "overshoot_R_c", "outer_reach_R_c", "settle_R_c", "patterns_out",
                                       "unsettled")} | {"T": r["runs"][0]["period"], "runs": [
                                           {k: x[k] for k in ("sense", "phase", "overshoot_si", "outer_reach_si",
                                                              "settle_si")} for x in r["runs"]]})
        print(f"corner 90 deg v={v} (period {r['runs'][0]['period']:.4g}, wavelength "
              f"{v * r['runs'][0]['period']:.4g} R_c): overshoot "
              f"{r['overshoot_R_c'][0]:.3f}..{r['overshoot_R_c'][1]:.3f}"
              f", outer reach {r['outer_reach_R_c'][0]:.3f}..{r['outer_reach_R_c'][1]:.3f}, settle "
              f"{r['settle_R_c'][0]:.3g}..{r['settle_R_c'][1]:.3g} R_c; out: {r['patterns_out']} ({took:.1f} s)")
        for s in ("left", "right"):
            xs = [x for x in r["runs"] if x["sense"] == s]
            print(f"   {s:5s} phase: " + "  ".join(f"{x['phase']:.3f}:{x['overshoot_si']:.3f}/{x['settle_si']:.3g}"
                                                   for x in xs))
    return out


def ramps():
    out = {"smooth": [], "staircase": []}
    for rate in (3e-3, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5):
        r = ramp_transitions(rate, 0.2, 0.75, LAW)
        out["smooth"].append(r)
        print(f"ramp dv/ds={rate:.0e}: " + "; ".join(f"{a}->{b} at {v:.4f}" for a, b, v in r["transitions"])
              + " | lags " + ", ".join(f"{a[:2]}->{b[:2]} {lag:+.4f}" for a, b, lag in r["lags"]))
    fold = [(r["rate"], next(x[2] for x in r["lags"] if x[0] == "alternating_loops")) for r in out["smooth"]]
    pos = [(a, b) for a, b in fold if b > 0]
    p = float(np.polyfit(np.log([a for a, _ in pos]), np.log([b for _, b in pos]), 1)[0])
    out["fold_lag_exponent"] = p
    print(f"alternating loops' fold: lag ~ rate^{p:.2f} (rates with a positive lag)")
    for Ls in (800.0, 200.0, 50.0, 10.0):
        r = ramp_transitions(0.005 / Ls, 0.2, 0.75, LAW, dv=0.005)
        out["staircase"].append(r)
        print(f"staircase dv=0.005, {Ls:g} R_c per speed: " + "; ".join(f"{a}->{b} at {v:.4f}"
                                                                       for a, b, v in r["transitions"]))
    return out


def timings():
    st = _unit_setup(LAW, 0.01)
    lay(build("zigzag:corner=90,leg=6,speed=0.15,legs=3"), st)
    t = []
    for _ in range(3):
        t0 = time.perf_counter()
        res = lay(build("zigzag:corner=90,leg=6,speed=0.15,legs=100"), st)
        t.append(time.perf_counter() - t0)
    print(f"100 moves (zigzag, v = 0.15, {res['steps']} RK4 steps) through the GM: "
          f"{min(t):.2f} / {np.median(t):.2f} / {max(t):.2f} s (min/median/max of 3, warm)")
    g = Path(tempfile.mkdtemp()) / "line.gcode"
    g.write_text("G21\nG90\nG1 X173.205 Y100 F1680\n")
    cmd = [sys.executable, "-m", "solver.case", "path", "--gcode", str(g), "--nu", "1e-2", "--H-si", "0.0217",
           "--a0-si", "1.08e-3", "--Q-si", "8.5e-8", "--no-progress", "--out", str(g.parent / "res")]
    walls = {}
    for tag, extra in (("no_plots", ["--no-plots"]), ("with_pictures", [])):
        t0 = time.perf_counter()
        subprocess.run(cmd + extra, check=True, capture_output=True, cwd=ROOT)
        walls[tag] = time.perf_counter() - t0
    s = json.loads((g.parent / "res" / "summary.json").read_text())
    print(f"path on the contract's file, end to end: {walls['no_plots']:.1f} s without pictures, "
          f"{walls['with_pictures']:.1f} s with them; inside: {json.dumps(s['wall_time_s'])}")
    return {"gm_100_moves_s": t, "cli_s": walls, "inside": s["wall_time_s"]}


if __name__ == "__main__":
    import os
    print(f"load average {os.getloadavg()}")
    res = {"straight": straight(), "circles": circles(), "corners": corners(), "ramps": ramps(),
           "timings": timings()}
    print(f"load average {os.getloadavg()}")
