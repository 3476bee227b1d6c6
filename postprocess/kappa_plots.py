"""Pictures of the curvature-law fit (``kappa_fit``) and of the GM check (``gm_check``).

Each function takes a results folder and writes one PNG there:

* :func:`plot_collapse` (``collapse.png``, ``kappa_fit``): the seed's Fig. 3, the rescaled
  curvature kappa / (sqrt(r) (1 + A r)) against phi with sin(phi), and the measured kappa
  against the fitted law, from ``samples.csv``;
* :func:`plot_samples` (``samples_plane.png``, ``kappa_fit``): the samples in the (r, phi)
  plane over the tabulated law's departure from the fitted seed law, with the box where the
  table is trusted, from ``samples.csv`` and ``kappa_table.csv``;
* :func:`plot_check` (``gm_check.png``, ``gm_check``): the pattern intervals of every source
  (GM with each law, up and down; the rod's ramp) side by side against v = V/U_c, with the
  GM's bifurcation points, from ``summary.json``.

Lengths in units of R_c (the summary gives R_c in the rod's units).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from postprocess.figures import axes_style, load, pyplot, save, summary
from postprocess.gm_plots import LABELS, MARKERS, _color


def _by_speed(fig, ax, x, y, sm) -> None:
    """Samples coloured by the belt speed of their run."""
    pts = ax.scatter(x, y, c=sm["V_over_U_c"], s=2, cmap="viridis", rasterized=True)
    fig.colorbar(pts, ax=ax, label="V / U_c")


def plot_collapse(folder: Path) -> Path:
    """``collapse.png``: the rescaled curvature against phi, and kappa against the fitted law."""
    folder, summ, sm = load(folder, "samples.csv")
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.6))
    _by_speed(fig, a1, sm["phi"], sm["collapse"], sm)
    ph = np.linspace(-np.pi, np.pi, 400)
    a1.plot(ph, np.sin(ph), "k-", lw=1.2, label="sin(phi)")
    lo, hi = np.nanmin(sm["phi"]), np.nanmax(sm["phi"])
    a1.set_xlim(lo - 0.3, hi + 0.3)
    axes_style(a1, "phi = theta - psi  [rad]", "kappa R_c / (sqrt(r/R_c) (1 + A(phi) r/R_c))", legend=True,
               title=f"collapse (seed Fig. 3), b = {summ['b']:.4f} +- {summ['b_uncertainty']:.2g}: "
                     f"RMS off sin(phi) {summ['collapse_rms']:.2g}")
    _by_speed(fig, a2, sm["kappa_fit"], sm["kappa"], sm)
    k = np.array([np.nanmin(sm["kappa"]), np.nanmax(sm["kappa"])])
    a2.plot(k, k, "k-", lw=1)
    axes_style(a2, "fitted law: kappa R_c", "measured: kappa R_c",
               title=f"RMS residual {summ['fit_rms_residual']:.2g} / R_c "
                     f"(b = {summ['b_seed']:g}: {summ['seed_b_rms_residual']:.2g})")
    return save(fig, folder / "collapse.png",
                f"contact curvature of {summ['samples']} samples from {len(summ['runs'])} belt runs, "
                f"H = {summ['H']:.3g}", dpi=110)


def plot_samples(folder: Path) -> Path:
    """``samples_plane.png``: where the samples lie in (r, phi), over the table's departure from the seed law."""
    folder, summ, sm, tab = load(folder, "samples.csv", "kappa_table.csv")
    from solver.studies.kappa import seed_form
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8.5, 5.2))
    rs, ps = np.unique(tab["r"]), np.unique(tab["phi"])
    if rs.size * ps.size == tab["r"].size:
        order = np.lexsort((tab["phi"], tab["r"]))
        dk = (tab["kappa"] - seed_form(tab["r"], tab["phi"], summ["table"]["b"])[0])[order].reshape(rs.size, ps.size)
        m = float(np.max(np.abs(dk))) or 1.0
        mesh = ax.pcolormesh(rs, ps, dk.T, cmap="RdBu_r", vmin=-m, vmax=m, shading="nearest")
        fig.colorbar(mesh, ax=ax, label=f"table - seed law with b = {summ['table']['b']:.4g}  [1/R_c]")
    ax.scatter(sm["r"], sm["phi"], c="k", s=1, alpha=0.4, rasterized=True, label="samples")
    tr = summ["table"]["trusted"]
    for sgn in (1, -1):
        lo, hi = sorted((sgn * tr["abs_phi"][0], sgn * tr["abs_phi"][1]))
        ax.add_patch(plt.Rectangle((tr["r"][0], lo), tr["r"][1] - tr["r"][0], hi - lo, fill=False, ec="C2", lw=1.5,
                                   label="trusted (and its mirror)" if sgn == 1 else None))
    t = summ["table"]
    axes_style(ax, "r / R_c", "phi  [rad]", legend=True,
               title=f"samples in the (r, phi) plane; table - seed law: max {t['correction_max_inside']:.2g}"
                     f" inside, {t['correction_max_outside']:.2g} outside the trusted box")
    return save(fig, folder / "samples_plane.png", dpi=110)


def _half_gap(ivs) -> float:
    """Half the smallest gap between consecutive intervals (half a sweep step), else 0.0025."""
    ivs = sorted(ivs, key=lambda e: e[1])
    gaps = [b[1] - a[2] for a, b in zip(ivs[:-1], ivs[1:]) if b[1] - a[2] > 1e-12]
    return 0.5 * min(gaps) if gaps else 0.0025


def plot_check(folder: Path) -> Path:
    """``gm_check.png``: every source's pattern intervals, up and down, against v; GM bifurcations marked."""
    folder = Path(folder)
    summ = summary(folder)
    plt = pyplot()
    srcs = [k for k in ("seed", "fitted", "table", "rod") if k in summ["sources"]]
    names = dict(seed="GM, seed b = 0.715", fitted="GM, fitted b", table="GM, tabulated law", rod="rod (belt_ramp)")
    fig = plt.figure(figsize=(12, 1.4 + 1.1 * len(srcs)))
    gs = fig.add_gridspec(1, 2, width_ratios=[5, 1])
    ax, lax = fig.add_subplot(gs[0, 0]), fig.add_subplot(gs[0, 1])
    met, ticks, labels, vmax = {}, [], [], 1.0
    marks = {}
    for i, key in enumerate(srcs):
        src = summ["sources"][key]
        base = 3 * (len(srcs) - 1 - i)
        for j, d in enumerate(("up", "down")):
            y = base + 1 - j
            g = _half_gap(src["intervals"][d])
            # each value of a sweep stands for the half steps on either side of it
            for pat, lo, hi in src["intervals"][d]:
                ax.barh(y, hi - lo + 2 * g, left=lo - g, color=_color(pat), height=0.7, edgecolor="none")
                met.setdefault(pat, _color(pat))
                vmax = max(vmax, hi)
            ticks.append(y)
            labels.append(f"{names[key]}  {d}")
        for b in src.get("bifurcations", []):
            h, = ax.plot(b["v"], base + 1.75, MARKERS[b["type"]], color="k", mfc="none", ms=6)
            marks.setdefault(f"{LABELS[b['type']]}  {b['type'].replace('_', ' ')}", h)
    ax.set_yticks(ticks)
    ax.set_yticklabels(labels, fontsize=8)
    ax.set_xlim(-0.02, vmax + 0.03)
    absent = "; ".join(f"{k}: {v}" for k, v in summ.get("absent", {}).items())
    axes_style(ax, "v = V / U_c", title="pattern intervals on increasing (up) and decreasing (down) belt speed"
               + (f"\n{absent}" if absent else ""))
    lax.axis("off")
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in met.values()]
    leg = lax.legend(handles, list(met), fontsize=7, loc="upper left", frameon=False, title="patterns",
                     title_fontsize=7)
    if marks:
        lax.add_artist(leg)
        lax.legend(list(marks.values()), list(marks), fontsize=7, loc="lower left", frameon=False,
                   title="GM bifurcations", title_fontsize=7)
    return save(fig, folder / "gm_check.png", dpi=110)
