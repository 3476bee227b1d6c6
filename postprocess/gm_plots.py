"""Pictures of the geometrical-model results (matplotlib, Agg backend, PNG files).

Each function reads a results folder written by a ``gm_*`` case and writes its PNG there;
none of them is called inside a solver loop.

* :func:`plot_orbit`: the orbit r(s) of the contact point and the deposited trace q(s, t)
  (seed Fig. 5a-b), from ``orbit.csv``/``trace.csv``;
* :func:`plot_sweep`: the patterns met on increasing and decreasing v (seed Fig. 5c
  style, hysteresis), from ``sweep_up.csv``/``sweep_down.csv``;
* :func:`plot_diagram`: the bifurcation diagram (amplitude and period against v; stable
  solid, unstable dashed; bifurcation points marked), from ``branches.csv`` and
  ``bifurcations.json``.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from postprocess.figures import load, pyplot, save
from solver.framework.results import read_csv

COLORS = dict(steady_coiling="#b2182b", translated_coiling="#d6604d", alternating_loops="#1b7837",
              W_pattern="#e08214", meanders="#2166ac", straight="#777777",
              asymmetric_meanders="#67a9cf", asymmetric_alternating_loops="#7fbf7b",
              none="#000000")
MARKERS = dict(fold="o", period_doubling="s", torus="D", symmetry_breaking="^")
LABELS = dict(fold="FP", period_doubling="PD", torus="TR", symmetry_breaking="SB")


def _color(name: str) -> str:
    if name in COLORS:
        return COLORS[name]
    if name.startswith("period_doubled"):
        return "#9e0142"
    for k, c in COLORS.items():
        if name.startswith(k) or name.endswith(k):
            return c
    return "#9e0142" if "period_doubled" in name else "#5e3c99"


def plot_orbit(folder: Path) -> Path:
    """Orbit and trace of a ``gm_orbit`` result (the trace, long and thin, spans the width)."""
    folder, summ, tr = load(folder, "trace.csv")
    fig = pyplot().figure(figsize=(11, 6.4))
    gs = fig.add_gridspec(2, 2, height_ratios=[1.5, 1], width_ratios=[1.2, 1])
    a1, a2, a3 = fig.add_subplot(gs[0, 0]), fig.add_subplot(gs[1, :]), fig.add_subplot(gs[0, 1])
    c = _color(summ["pattern"])
    if (folder / "orbit.csv").exists():
        orb = read_csv(folder / "orbit.csv")
        a1.plot(orb["x"], orb["y"], color=c, lw=1.5)
        a1.plot(orb["x"][:1], orb["y"][:1], "ko", ms=3, label="start of the period")
    a1.plot([0], [0], "k+", ms=10, label="nozzle axis")
    a1.set_aspect("equal", adjustable="datalim")
    a1.set_xlabel("x / R_c")
    a1.set_ylabel("y / R_c")
    a1.set_title("orbit r(s) of the contact point (nozzle frame)", fontsize=10)
    a2.plot(tr["qx"], tr["qy"], color=c, lw=1.2)
    a2.set_aspect("equal")
    a2.set_xlabel("x / R_c (belt moves to +x)")
    a2.set_ylabel("y / R_c")
    a2.set_title("deposited trace q(s, t) on the belt (belt frame)", fontsize=10)
    T = summ.get("period")
    lines = [f"pattern: {summ['pattern']}", f"v = V/U_c = {summ['v']:g}",
             "stable" if summ.get("stable") else "unstable"]
    if T:
        lines += [f"period T = {T:.6g} R_c/U_c = {summ['period_over_coil']:.5g} x 2 pi",
                  "Floquet |mu|: " + ", ".join(f"{m:.4g}" for m in summ.get("multipliers_abs", [])),
                  f"symmetry: {summ.get('symmetry', '')}"]
    a3.axis("off")
    a3.text(0.0, 0.95, "\n".join(lines), va="top", fontsize=9, transform=a3.transAxes)
    h, lab = a1.get_legend_handles_labels()
    a3.legend(h, lab, loc="lower left", fontsize=8, frameon=False)
    return save(fig, folder / "orbit.png", "geometrical model: lengths in units of the coil radius R_c, "
                "arc length s = U_c t", dpi=110)


def plot_sweep(folder: Path) -> Path:
    """Pattern against v on increasing and decreasing sweeps (hysteresis)."""
    folder, _, up, dn = load(folder, "sweep_up.csv", "sweep_down.csv")
    iv = json.loads((folder / "intervals.json").read_text())
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True,
                                 gridspec_kw=dict(height_ratios=[1, 1.8]))
    for row, (key, arrow) in enumerate((("up", "increasing v  ->"), ("down", "<-  decreasing v"))):
        for pat, lo, hi in iv[key]:
            dv = 0.0025
            a1.barh(row, hi - lo + 2 * dv, left=lo - dv, color=_color(pat), edgecolor="none", height=0.6)
        a1.text(1.005, row, arrow, va="center", fontsize=9)
    # the patterns in the order an increasing sweep meets them
    met = dict.fromkeys(p for d in (up, dn) if d["pattern"].dtype == object for p in d["pattern"].tolist())
    handles = {p: plt.Rectangle((0, 0), 1, 1, color=_color(p)) for p in met}
    a1.set_yticks([0, 1])
    a1.set_yticklabels(["up", "down"])
    a1.set_ylim(-0.6, 1.6)
    a2.legend(list(handles.values()), list(handles.keys()), fontsize=7, ncol=1, loc="upper right",
              frameon=False, title="patterns", title_fontsize=7)
    for d, mk in ((up, "^"), (dn, "v")):
        pats = d["pattern"] if d["pattern"].dtype == object else np.array([""] * len(d["v"]))
        cols = [_color(str(p)) for p in pats]
        a2.scatter(d["v"], d["period_over_coil"], marker=mk, s=10, c=cols, alpha=0.8)
    a2.set_ylabel("period / 2 pi  (^ up, v down)")
    a2.set_xlabel("v = V / U_c")
    a2.set_xlim(-0.02, 1.1)
    return save(fig, folder / "hysteresis.png", "quasi-static sweeps of the geometrical model", dpi=110)


def plot_diagram(folder: Path) -> Path:
    """Bifurcation diagram: amplitude and period of each branch against v."""
    folder, _, br = load(folder, "branches.csv")
    bifs = json.loads((folder / "bifurcations.json").read_text())
    fig, (a1, a2) = pyplot().subplots(2, 1, figsize=(10, 8), sharex=True)
    names = list(dict.fromkeys(br["branch"].tolist()))
    for name in names:
        sel = br["branch"] == name
        v, amp, T = br["v"][sel], br["amplitude"][sel], br["period"][sel] / (2 * np.pi)
        # located points have a multiplier on the unit circle: count them as stable ends
        st = br["mu_max_abs"][sel] <= 1 + 1e-6
        c = _color(name)
        for ax, y in ((a1, amp), (a2, T)):
            ax.plot(v, y, "--", color=c, lw=0.9)
            ys = np.where(st, y, np.nan)
            ax.plot(v, ys, "-", color=c, lw=2.2, label=name if ax is a1 else None)
    seen = set()
    for b in bifs:
        sel = br["branch"] == b["branch"]
        if not np.any(sel):
            continue
        j = int(np.argmin(np.abs(br["v"][sel] - b["v"]) + np.abs(br["period"][sel] - b["period"])))
        amp = br["amplitude"][sel][j]
        lab = LABELS[b["type"]] if b["type"] not in seen else None
        seen.add(b["type"])
        a1.plot(b["v"], amp, MARKERS[b["type"]], color="k", mfc="none", ms=7, label=lab)
        a2.plot(b["v"], b["period"] / (2 * np.pi), MARKERS[b["type"]], color="k", mfc="none", ms=7)
    a1.set_ylabel("amplitude (max y - min y)/2  [R_c]")
    a2.set_ylabel("period / 2 pi  (log scale)")
    _log_ticks(a2)
    a2.set_xlabel("v = V / U_c")
    a1.legend(fontsize=7, ncol=3, loc="upper left")
    a1.set_xlim(0, 1)
    for a in (a1, a2):
        a.grid(alpha=0.3, which="major")
    return save(fig, folder / "bifurcation_diagram.png",
                "geometrical model: periodic branches (stable solid, unstable dashed)", dpi=110)


def _log_ticks(ax) -> None:
    """A log axis labelled at 1, 2, 3 and 5 times the powers of ten (not only at the decades)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter
    ax.set_yscale("log")
    ax.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 3.0, 5.0)))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda y, _: f"{y:g}"))
    ax.yaxis.set_minor_formatter(NullFormatter())
