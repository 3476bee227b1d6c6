"""Benchmark of the geometrical-model solvers (``python bench/bench_gm.py [--full] [--quick]``).

Measures, on this machine and commit (printed with the load average, since the machine
is shared):

1. the bifurcation diagram end to end, as a user runs it: ``python -m solver.case
   gm_bifurcation --no-plots --no-progress`` in a fresh process, warm (numba cache
   filled), three runs: wall time min/median/max, and the parts the case reports itself
   (starting orbits, continuation); points per branch, and the located special points;
2. the numba cold start: the same command with an empty numba cache (compilation), then
   a second process that finds the cache filled; and the first orbit in a new process,
   cold and cached.

With ``--full`` also (the earlier sections of this benchmark, minutes):

3. one attracting orbit with its Floquet multipliers (v = 0.3, from the perturbed coil):
   the package (numba RK4 mesh, Newton shooting with variational equations) against the
   same algorithm driven by scipy's ``solve_ivp`` (DOP853) at tolerances giving a similar
   error; error = |T - T_ref| + max |mu - mu_ref| against a fine reference; a
   work-precision table for that orbit (RK4 mesh steps h vs DOP853 rtol);
4. the two-way sweep of 201 values of v (orbit refinement and multipliers included), and
   the scipy peer on a subset of the sweep, extrapolated (said so in the output);
5. (not with ``--quick``) the bifurcation thresholds on three meshes (h = 0.02, 0.01,
   0.005): the digits that stay fixed, and a Richardson estimate (RK4, order 4).

AUTO-07p, the peer for the diagram, cannot be installed from the package registries and
is not run here; the README quotes the issue's figures for it (built from source at
commit 44cc1c4 with gfortran 12 on this machine kind: 5.1 s end to end, 0.70 s for its
seven continuations), which the output compares with.

Writes ``bench/results/gm_bench.csv``, ``bench/results/gm_bench.json`` (and with
``--full`` ``gm_thresholds.csv`` and ``gm_work_precision.png``); prints Markdown tables.
"""
from __future__ import annotations

import argparse
import math
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from solver.framework.results import write_csv, write_json  # noqa: E402
from solver.gm.analysis import START, diagram, sweep  # noqa: E402
from solver.gm.curvature import SEED_B  # noqa: E402
from solver.gm.model import GM  # noqa: E402
from solver.gm.orbits import find_orbit, refine  # noqa: E402

OUT = ROOT / "bench" / "results"
TWO_PI = 2 * math.pi


# -- the scipy peer: same algorithm (settle on section crossings, Newton shooting) ----------
def _rhs(s, u, v, b=SEED_B):
    x, y, th = u[0], u[1], u[2]
    r = math.hypot(x, y)
    phi = th - math.atan2(y, x)
    c, sn = math.cos(phi), math.sin(phi)
    A = b * b * c / (1 - b * c)
    return [math.cos(th) + v, math.sin(th), math.sqrt(r) * (1 + A * r) * sn]


def _var_rhs(s, z, v, b=SEED_B):
    x, y, th = z[0], z[1], z[2]
    r2 = x * x + y * y
    r = math.sqrt(r2)
    phi = th - math.atan2(y, x)
    c, sn = math.cos(phi), math.sin(phi)
    d = 1 - b * c
    A = b * b * c / d
    Ap = -b * b * sn / (d * d)
    sr = math.sqrt(r)
    k = sr * (1 + A * r) * sn
    kr = (1 + A * r) * sn / (2 * sr) + sr * A * sn
    kp = sr * (Ap * r * sn + (1 + A * r) * c)
    J = np.array([[0, 0, -math.sin(th)], [0, 0, math.cos(th)],
                  [kr * x / r + kp * y / r2, kr * y / r - kp * x / r2, kp]])
    Y = np.asarray(z[3:12]).reshape(3, 3)
    return np.concatenate([[math.cos(th) + v, math.sin(th), k], (J @ Y).ravel()])


def scipy_orbit(v, rtol, start=START, s_chunk=120.0, s_max=6000.0, loose=2e-3):
    """Attracting orbit at v with solve_ivp (DOP853, rtol = atol): (T, multipliers)."""
    opts = dict(method="DOP853", rtol=rtol, atol=rtol)
    u = np.array(start, float)
    s_done, crossings, tol = 0.0, [], loose

    def ev(s, u, v):
        return u[1]
    ev.direction = 1
    while s_done < s_max:
        sol = solve_ivp(_rhs, (s_done, s_done + s_chunk), u, args=(v,), events=ev, **opts)
        crossings += [np.concatenate([[t], y]) for t, y in zip(sol.t_events[0], sol.y_events[0])]
        u = sol.y[:, -1]
        s_done += s_chunk
        if s_done <= s_chunk:
            continue
        for k in range(1, min(12, len(crossings) // 2 - 1) + 1):
            a, b_ = crossings[-1], crossings[-1 - k]
            dth = (a[3] - b_[3] + math.pi) % TWO_PI - math.pi
            if max(abs(a[1] - b_[1]), abs(a[2] - b_[2]), abs(dth)) < tol:
                u0, T = a[1:].copy(), a[0] - b_[0]
                w = int(round((a[3] - b_[3]) / TWO_PI))
                return _scipy_newton(v, u0, T, w, opts)
    raise RuntimeError("scipy peer: not settled")


def _scipy_newton(v, u0, T, w, opts, maxit=20):
    uref = u0.copy()
    f = np.array(_rhs(0, uref, v))
    fref = f / np.linalg.norm(f)
    for _ in range(maxit):
        z0 = np.concatenate([u0, np.eye(3).ravel()])
        sol = solve_ivp(_var_rhs, (0, T), z0, args=(v,), **opts)
        z = sol.y[:, -1]
        u1, M = z[:3], z[3:].reshape(3, 3)
        G = u1 - u0 - np.array([0, 0, TWO_PI * w])
        A = np.zeros((4, 4))
        A[:3, :3] = M - np.eye(3)
        A[:3, 3] = _rhs(0, u1, v)
        A[3, :3] = fref
        d = np.linalg.solve(A, -np.concatenate([G, [fref @ (u0 - uref)]]))
        u0, T = u0 + d[:3], T + d[3]
        if np.linalg.norm(d) < 1e-10:
            break
    p, q = np.trace(M) - 1, np.linalg.det(M)
    sq = np.sqrt(complex(p * p - 4 * q))
    mu = np.array([(p + sq) / 2, (p - sq) / 2])
    return T, mu[np.argsort(-np.abs(mu))]


# -- helpers -----------------------------------------------------------------------------
def log(msg):
    """A timestamped progress line on stderr."""
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def best_time(fn, repeats=5):
    """The result of ``fn`` (a first, warm-up call) and the best of ``repeats`` timed calls."""
    out = fn()
    return min(timeit.repeat(fn, number=1, repeat=repeats)), out


def machine():
    cpu = ""
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                                text=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "solver/gm", "bench/bench_gm.py"],
                               cwd=ROOT, capture_output=True, text=True).stdout.strip()
    except OSError:
        commit, dirty = "?", ""
    import numba
    import scipy
    return dict(cpu=cpu, cores=os.cpu_count(), python=platform.python_version(), numpy=np.__version__,
                scipy=scipy.__version__, numba=numba.__version__, commit=commit + ("+dirty" if dirty else ""),
                date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()))


def err(T, mu, ref):
    return abs(T - ref[0]) + float(np.max(np.abs(np.sort_complex(mu) - np.sort_complex(ref[1]))))


#: the peer's figures, from the issue (not measured by this script)
AUTO = dict(end_to_end_s=5.1, continuation_s=0.70, commit="44cc1c4", compiler="gfortran 12")
CASE = [sys.executable, "-m", "solver.case", "gm_bifurcation", "--no-plots", "--no-progress"]


def load() -> str:
    """The load averages (1, 5, 15 min) from /proc/loadavg."""
    try:
        return " ".join(open("/proc/loadavg").read().split()[:3])
    except OSError:
        return "?"


def run_diagram(out: Path, env=None) -> dict:
    """The case in a fresh process: its wall time and what its summary.json reports."""
    import json
    import shutil
    shutil.rmtree(out, ignore_errors=True)
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    p = subprocess.run(CASE + ["--out", str(out)], cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    # CPU time of the process (user + system): what the wall time approaches on an idle machine
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    if p.returncode != 0:
        raise RuntimeError(f"gm_bifurcation failed: {p.stderr.strip()}")
    s = json.loads((out / "summary.json").read_text())
    return dict(wall_s=wall, cpu_s=cpu, case_s=s["wall_time_s"], seeds_s=s["timings_s"]["seeds"],
                continuation_s=s["timings_s"]["continuation"], summary=s, load=load())


def mmm(xs) -> tuple:
    """(min, median, max)."""
    return float(np.min(xs)), float(np.median(xs)), float(np.max(xs))


def bench_diagram(repeats: int, out: Path) -> dict:
    """Section 1: the diagram end to end, warm, ``repeats`` times."""
    run_diagram(out)  # fills the numba cache if this tree has none yet
    runs = [run_diagram(out) for _ in range(repeats)]
    s = runs[-1]["summary"]
    return dict(runs=[{k: v for k, v in r.items() if k != "summary"} for r in runs],
                wall_s=mmm([r["wall_s"] for r in runs]), cpu_s=mmm([r["cpu_s"] for r in runs]),
                case_s=mmm([r["case_s"] for r in runs]),
                seeds_s=mmm([r["seeds_s"] for r in runs]),
                continuation_s=mmm([r["continuation_s"] for r in runs]),
                branches=[dict(name=b["name"], points=b["points"], ends=b["ends"],
                               v_range=b["v_range"]) for b in s["branches"]],
                special_points=[dict(branch=b["branch"], type=b["type"], v=b["v"], period=b["period"])
                                for b in s["bifurcations"]],
                corrections=s["corrections"])


def cold_start(out: Path) -> dict:
    """Section 2: empty numba cache (compilation) vs a second process with it filled."""
    code = ("import time; t=time.perf_counter(); from solver.gm.model import GM; "
            "from solver.gm.orbits import find_orbit, name_orbit; from solver.gm.analysis import START; "
            "o,_=find_orbit(GM(0.3), START); name_orbit(GM(0.3), o); print(time.perf_counter()-t)")
    res = {}
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, NUMBA_CACHE_DIR=d)
        for label in ("first orbit, empty numba cache", "first orbit, cache filled"):
            p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True)
            res[label] = float(p.stdout.strip().splitlines()[-1])
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, NUMBA_CACHE_DIR=d)
        for label in ("gm_bifurcation, empty numba cache", "gm_bifurcation, cache filled"):
            res[label] = run_diagram(out, env)["wall_s"]
    return res


def bench_peers(quick: bool, rows: list) -> list:
    """Sections 3-5 (``--full``): one orbit against solve_ivp, the sweep, thresholds vs mesh."""
    log('3. one orbit')
    v = 0.3
    ref_orb = refine(GM(v), *(lambda o: (o.u0, o.T, o.sym, o.m))(find_orbit(GM(v), START)[0]), h=0.00125)
    ref = (ref_orb.T, ref_orb.multipliers)
    for h in (0.04, 0.02, 0.01, 0.005):
        find_orbit(GM(v), START, h=h)
        t, (orb, _) = best_time(lambda h=h: find_orbit(GM(v), START, h=h), 7)
        rows.append(dict(task="orbit v=0.3", method="gm RK4 mesh + Newton", setting=f"h={h}", wall_s=t,
                         error=err(orb.T, orb.multipliers, ref), note=""))
    for rtol in (1e-6, 1e-8, 1e-10):
        t, (T, mu) = best_time(lambda rtol=rtol: scipy_orbit(v, rtol), 2)
        log(f"  scipy rtol={rtol:g}: {t:.3f} s")
        rows.append(dict(task="orbit v=0.3", method="scipy solve_ivp DOP853 + Newton", setting=f"rtol={rtol:g}",
                         wall_s=t, error=err(T, mu, ref), note=""))
    log('4. sweep')
    vs = np.linspace(0, 1, 201)

    def two_way():
        up = sweep(vs)
        st = up[-1].orbit.u0.copy() if up[-1].orbit is not None else np.array([1.0, 0.0, math.pi])
        st[1] += 1e-2
        return up, sweep(vs[::-1], u_start=st)
    two_way()
    t_sw, _ = best_time(two_way, 2)
    rows.append(dict(task="two-way sweep, 201 v", method="gm", setting="h=0.01", wall_s=t_sw, error=np.nan,
                     note="402 orbits with refinement and multipliers"))
    # the peer on every 20th value (v = 0.1 ... 0.9; v = 0 and 1 are trivial), each from the
    # orbit of the package at the previous value, i.e. the same quasi-static start
    sub = vs[20:-1:20]
    t_sub = 0.0
    for vv in sub:
        prev = find_orbit(GM(vv - 0.005), START)[0]
        t1 = time.perf_counter()
        try:
            scipy_orbit(vv, 1e-10, start=prev.u0, s_max=1200.0)
        except Exception as e:  # a failed peer orbit is reported, not hidden
            log(f"scipy peer failed at v={vv:g}: {e}")
        t_sub += time.perf_counter() - t1
    rows.append(dict(task="two-way sweep, 201 v", method="scipy solve_ivp DOP853 + Newton", setting="rtol=1e-10",
                     wall_s=t_sub / len(sub) * 402, error=np.nan,
                     note=f"extrapolated from {len(sub)} orbits ({t_sub:.1f} s), each started on the orbit "
                          "at v - 0.005"))
    th_rows = []
    if quick:
        return th_rows
    log('5. thresholds')
    by_h = {}
    for h in (0.02, 0.01, 0.005):
        d = diagram(h=h)
        by_h[h] = {(b.branch, b.type, round(b.v, 3)): b.v for b in d.bifurcations}
    for key, v01 in sorted(by_h[0.01].items()):
        near = {h: min((x for k, x in by_h[h].items() if k[:2] == key[:2]), key=lambda x: abs(x - v01),
                       default=np.nan) for h in (0.02, 0.005)}
        v02, v005 = near[0.02], near[0.005]
        rich = v005 + (v005 - v01) / 15
        diff = abs(v005 - v01)
        digits = int(math.floor(-math.log10(max(diff, 1e-16)))) if np.isfinite(diff) else 0
        th_rows.append([key[0], key[1], v02, v01, v005, rich, diff, digits])
    # tolerance change: bifurcations located to |dv| < 1e-8 instead of 1e-11
    loose = diagram(cont_kw=dict(locate_tol=1e-8))
    by_loose = {(b.branch, b.type, round(b.v, 3)): b.v for b in loose.bifurcations}
    for r in th_rows:
        x = min((x for k, x in by_loose.items() if k[:2] == (r[0], r[1])), key=lambda x: abs(x - r[3]),
                default=np.nan)
        r.append(x)
        r.append(abs(x - r[3]))
    write_csv(OUT / "gm_thresholds.csv", ["branch", "type", "v_h0.02", "v_h0.01", "v_h0.005",
                                           "richardson", "|v(0.01)-v(0.005)|", "decimals_stable",
                                           "v_locate_tol_1e-8", "|dv| tol change"], th_rows)
    return th_rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--full", action="store_true", help="also the orbit, sweep and threshold sections")
    ap.add_argument("--quick", action="store_true", help="with --full: skip the three-mesh threshold study")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs of the diagram")
    a = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    info = machine()
    info["load_before"] = load()
    tmp = Path(tempfile.mkdtemp(prefix="gm_bench_"))
    log('1. diagram end to end')
    dg = bench_diagram(a.repeats, tmp / "diagram")
    log('2. cold start')
    cold = cold_start(tmp / "cold")
    rows = [dict(task="bifurcation diagram, end to end", method="gm", setting=f"warm, {a.repeats} runs",
                 wall_s=dg["wall_s"][1], error=np.nan,
                 note="min/median/max {:.2f}/{:.2f}/{:.2f} s".format(*dg["wall_s"])),
            dict(task="continuation part", method="gm", setting=f"warm, {a.repeats} runs",
                 wall_s=dg["continuation_s"][1], error=np.nan,
                 note="min/median/max {:.3f}/{:.3f}/{:.3f} s".format(*dg["continuation_s"]))]
    rows += [dict(task="cold start", method="gm", setting=k, wall_s=t, error=np.nan, note="new process")
             for k, t in cold.items()]
    th_rows = bench_peers(a.quick, rows) if a.full else []
    info["load_after"] = load()
    write_csv(OUT / "gm_bench.csv", list(rows[0]), [list(r.values()) for r in rows])
    write_json(OUT / "gm_bench.json", dict(machine=info, diagram=dg, cold_start=cold, rows=rows,
                                           thresholds=th_rows, auto_peer=AUTO))
    if a.full:
        _plot(rows)
    print(f"machine: {info['cpu']}, {info['cores']} cores; python {info['python']}, numpy {info['numpy']}, "
          f"scipy {info['scipy']}, numba {info['numba']}; commit {info['commit']}; {info['date']}; "
          f"load average {info['load_before']} before, {info['load_after']} after")
    w, c = dg["wall_s"], dg["continuation_s"]
    print(f"\n`{' '.join(['python'] + CASE[1:])}`, warm, {a.repeats} runs (min / median / max):\n")
    print("| part | gm (s) | AUTO-07p, issue's figures (s) | ratio AUTO / gm (median) |\n|---|---|---|---|")
    print(f"| end to end | {w[0]:.2f} / {w[1]:.2f} / {w[2]:.2f} | {AUTO['end_to_end_s']} | "
          f"{AUTO['end_to_end_s'] / w[1]:.1f} |")
    print("| end to end, CPU time of the process | {:.2f} / {:.2f} / {:.2f} | | |".format(*dg["cpu_s"]))
    print(f"| continuation (7 branches) | {c[0]:.3f} / {c[1]:.3f} / {c[2]:.3f} | {AUTO['continuation_s']} | "
          f"{AUTO['continuation_s'] / c[1]:.1f} |")
    print("| starting orbits | {:.3f} / {:.3f} / {:.3f} | | |".format(*dg["seeds_s"]))
    print("\n| branch | points | ends |\n|---|---|---|")
    for b in dg["branches"]:
        print(f"| {b['name']} | {b['points']} | {', '.join(b['ends'])} |")
    print(f"\n{sum(b['points'] for b in dg['branches'])} points, {dg['corrections']} Newton steps\n")
    print("| branch | type | v | period |\n|---|---|---|---|")
    for b in dg["special_points"]:
        print(f"| {b['branch']} | {b['type']} | {b['v']:.12f} | {b['period']:.6f} |")
    print("\n| cold start | wall time (s) |\n|---|---|")
    for k, t in cold.items():
        print(f"| {k} | {t:.2f} |")
    if a.full:
        print("\n| task | method | setting | wall time (s) | error |\n|---|---|---|---|---|")
        for r in rows:
            e = "" if not np.isfinite(r["error"]) else f"{r['error']:.1e}"
            print(f"| {r['task']} | {r['method']} | {r['setting']} | {r['wall_s']:.4g} | {e} | {r['note']}")
    if th_rows:
        print("\n| branch | type | h=0.02 | h=0.01 | h=0.005 | Richardson | decimals stable (mesh) "
              "| change with locate_tol 1e-8 |\n|---|---|---|---|---|---|---|---|")
        for r in th_rows:
            print(f"| {r[0]} | {r[1]} | {r[2]:.9f} | {r[3]:.9f} | {r[4]:.9f} | {r[5]:.9f} | {r[7]} | {r[9]:.1e} |")
    import shutil
    shutil.rmtree(tmp, ignore_errors=True)


def _plot(rows):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for meth, mk in (("gm RK4 mesh + Newton", "o-"), ("scipy solve_ivp DOP853 + Newton", "s-")):
        rr = [r for r in rows if r["method"] == meth and r["task"] == "orbit v=0.3"]
        ax.loglog([r["wall_s"] for r in rr], [r["error"] for r in rr], mk, label=meth)
        for r in rr:
            ax.annotate(r["setting"], (r["wall_s"], r["error"]), fontsize=7)
    ax.set_xlabel("wall time (s), warm")
    ax.set_ylabel("|T - T_ref| + max|mu - mu_ref|")
    ax.set_title("one attracting orbit with multipliers, v = 0.3")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(OUT / "gm_work_precision.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
