"""Pictures of the ``stitch`` and ``stitch_map`` results, in SI units (matplotlib, Agg).

* :func:`plot_trace`: the deposited trace to scale in mm (belt frame) and the contact
  point's orbit under the nozzle, from ``trace.csv``/``orbit.csv``;
* :func:`plot_speeds`: the pattern, wavelength and period against belt speed at the height
  of a ``stitch`` run (up and down sweeps), from ``speeds.csv``;
* :func:`plot_map`: the settings map (height against belt speed) coloured by pattern, with
  wavelength contours, hysteresis hatched and U_c(H), from ``stitch_map.csv``/``coil.csv``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from postprocess.figures import load, pyplot, save
from postprocess.gm_plots import COLORS

#: the map's colours: the GM's, plus heights without a coil
MAP_COLORS = {**COLORS, "no_coil": "#ffffff"}


def _pattern_color(name: str) -> str:
    return MAP_COLORS.get(str(name), "#5e3c99")


def _mm(x) -> str:
    return "-" if x is None else f"{1e3 * x:.3g} mm"


def plot_trace(folder: Path) -> Path | None:
    """The stitch to scale (mm) and the contact orbit; None for a design that found no setting."""
    folder = Path(folder)
    if not (folder / "trace.csv").exists():
        return None
    folder, summ, tr, orb = load(folder, "trace.csv", "orbit.csv")
    plt = pyplot()
    fig = plt.figure(figsize=(10.5, 6.2))
    gs = fig.add_gridspec(2, 2, height_ratios=[1.25, 1], width_ratios=[1, 1.25])
    a1, a2, a3 = fig.add_subplot(gs[0, :]), fig.add_subplot(gs[1, 0]), fig.add_subplot(gs[1, 1])
    c = _pattern_color(summ["pattern"])
    a1.plot(1e3 * tr["x_m"], 1e3 * tr["y_m"], color=c, lw=1.6)
    a1.plot([0], [0], "k+", ms=10, label="below the nozzle")
    a1.plot(1e3 * tr["x_m"][-1:], 1e3 * tr["y_m"][-1:], "ko", ms=4, label="contact point now")
    a1.set_aspect("equal", adjustable="datalim")
    a1.set_xlabel("x along the belt [mm] (the belt moves to +x)")
    a1.set_ylabel("y [mm]")
    a1.legend(fontsize=8, loc="upper right")
    a1.set_title(f"the stitch on the belt, to scale: {summ['pattern']}", fontsize=10)
    a2.plot(1e3 * orb["x_m"], 1e3 * orb["y_m"], color=c, lw=1.4)
    a2.plot([0], [0], "k+", ms=10)
    a2.set_aspect("equal", adjustable="datalim")
    a2.set_xlabel("x [mm]")
    a2.set_ylabel("y [mm]")
    a2.set_title("contact point under the nozzle (one period)", fontsize=9)
    cs = summ["coil_si"]
    lines = [f"height H = {_mm(cs['H_si'])}, belt V = {1e3 * summ['V_si']:.4g} mm/s",
             f"coil: U_c = {1e3 * summ['U_c_si']:.4g} mm/s, R_c = {_mm(cs['R_c_si'])}, "
             f"{cs['Omega_c_si'] / (2 * np.pi):.3g} turns/s",
             f"V/U_c = {summ['V_over_U_c']:.4g}: {summ['pattern']}"]
    if summ.get("period_si") is not None:
        lines.append(f"period {summ['period_si']:.4g} s, wavelength {_mm(summ['wavelength_si'])}")
    lines.append(f"width {_mm(summ['width_si'])}")
    for o in summ.get("coexisting_patterns", []):
        lines.append(f"also attracting: {o['pattern']} ({o['reached_by']})")
    d = summ.get("design")
    if d is not None:
        lines.append(f"designed for wavelength {_mm(d['wavelength_si'])}")
    n_ice = sum(1 for w in summ.get("warnings", []) if "not drawn" not in w)
    lines.append(f"{n_ice} thin-ice warnings: see summary.json")
    a3.axis("off")
    a3.text(0.0, 0.98, "\n".join(lines), va="top", fontsize=9, transform=a3.transAxes)
    return save(fig, folder / "stitch.png", "FE steady coil + geometrical model (seed eqs. 4-6), SI units", dpi=110)


def _runs(pats):
    """(start, stop) index ranges of equal consecutive entries."""
    out, i = [], 0
    while i < len(pats):
        j = i
        while j + 1 < len(pats) and pats[j + 1] == pats[i]:
            j += 1
        out.append((i, j + 1))
        i = j + 1
    return out


def plot_speeds(folder: Path) -> Path:
    """Wavelength, period and width against belt speed at one height, up (solid) and down (dashed)."""
    folder, summ, sp = load(folder, "speeds.csv")
    plt = pyplot()
    fig, axs = plt.subplots(3, 1, figsize=(8.5, 8.0), sharex=True)
    V = 1e3 * sp["V_si"]
    for tag, ls in (("", "-"), ("_down", "--"), ("_other", ":")):
        if f"pattern{tag}" not in sp:
            continue
        pats = sp[f"pattern{tag}"]
        for i, j in _runs(list(pats)):
            if str(pats[i]) in ("", "nan"):
                continue
            sl = slice(i, j)
            c = _pattern_color(pats[i])
            lab = str(pats[i]) if tag == "" or (tag == "_other" and str(pats[i]) not in sp["pattern"]) else None
            axs[0].plot(V[sl], 1e3 * sp[f"wavelength{tag}_si"][sl], ls, color=c, lw=1.6, label=lab)
            axs[1].plot(V[sl], sp[f"period{tag}_si"][sl], ls, color=c, lw=1.6)
            axs[2].plot(V[sl], 1e3 * sp[f"width{tag}_si"][sl], ls, color=c, lw=1.6)
    d = summ.get("design")
    if d is not None:
        axs[0].axhline(1e3 * d["wavelength_si"], color="k", lw=0.8, ls=":", label="wanted wavelength")
    if summ.get("V_si") is not None:
        for a in axs:
            a.axvline(1e3 * summ["V_si"], color="k", lw=0.8, alpha=0.6)
    axs[0].set_ylabel("wavelength [mm]")
    axs[1].set_ylabel("period [s]")
    axs[2].set_ylabel("width [mm]")
    axs[2].set_xlabel("belt speed V [mm/s] (U_c at the right end)")
    axs[0].legend(fontsize=8, ncol=3)
    for a in axs:
        a.grid(alpha=0.3)
    H = summ.get("H_si") or summ["coil_si"]["H_si"]
    return save(fig, folder / "speeds.png", f"patterns at height {_mm(H)}: belt speeding up (solid), slowing "
                "down (dashed), other starts (dotted); vertical line: the setting", dpi=110)


def plot_map(folder: Path) -> Path:
    """The settings map: pattern colours, wavelength contours (mm), hysteresis hatched, V = U_c(H)."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    folder, summ, m, coil = load(folder, "stitch_map.csv", "coil.csv")
    plt = pyplot()
    Hs = np.unique(m["H_si"])
    Vs = np.unique(m["V_si"])
    nH, nV = Hs.size, Vs.size
    order = np.lexsort((m["V_si"], m["H_si"]))
    pats = np.asarray(m["pattern"], dtype=object)[order].reshape(nH, nV)
    lam = m["wavelength_si"][order].reshape(nH, nV)
    other = np.asarray(m["coexisting_pattern"], dtype=object)[order].reshape(nH, nV)
    names = [p for p in MAP_COLORS if np.any(pats == p)] + sorted({str(p) for p in pats.ravel()} - set(MAP_COLORS))
    idx = np.vectorize(lambda p: names.index(str(p)))(pats)
    fig, ax = plt.subplots(figsize=(9, 6.2))
    X, Y = 1e3 * Vs, 1e3 * Hs
    ax.pcolormesh(X, Y, idx, cmap=ListedColormap([_pattern_color(p) for p in names]), vmin=-0.5,
                  vmax=len(names) - 0.5, shading="nearest")
    hyst = np.vectorize(lambda s: 1.0 if s not in ("", "nan", None) else 0.0)(other)
    if hyst.any() and nH > 1 and nV > 1:
        ax.contourf(X, Y, hyst, levels=[0.5, 1.5], colors="none", hatches=["///"])
    for p in names:
        z = np.where(pats == p, 1e3 * lam, np.nan)
        if p in ("steady_coiling", "straight", "no_coil") or nH < 2 or np.isfinite(z).sum() < 4:
            continue
        cs = ax.contour(X, Y, z, levels=8, colors="k", linewidths=0.6)
        ax.clabel(cs, fontsize=7, fmt="%.3g")
    ax.plot(1e3 * coil["U_c_si"], 1e3 * coil["H_si"], "k--", lw=1.2, label="V = U_c(H)")
    ax.set_xlim(X.min(), X.max())
    ax.set_ylim(Y.min(), Y.max())
    H_in = summ.get("inertia_height_si")
    if H_in is not None and 1e3 * H_in > Y.min():
        ax.axhline(1e3 * H_in, color="#9e0142", lw=1.0, ls=":", label="inertia not negligible above")
    elif H_in is not None:
        ax.text(0.99, 0.01, "inertia not negligible anywhere on this map", transform=ax.transAxes, ha="right",
                va="bottom", fontsize=8, color="#9e0142", bbox=dict(facecolor="white", alpha=0.8, lw=0))
    handles = [Patch(facecolor=_pattern_color(p), edgecolor="0.5", label=p) for p in names]
    if hyst.any():
        handles.append(Patch(facecolor="none", hatch="///", label="two patterns coexist"))
    h2, l2 = ax.get_legend_handles_labels()
    ax.legend(handles + h2, [h.get_label() for h in handles] + l2, fontsize=8, loc="upper left",
              bbox_to_anchor=(1.01, 1.0))
    ax.set_xlabel("belt speed V [mm/s]")
    ax.set_ylabel("nozzle height H [mm]")
    ax.set_title("pattern laid by a belt brought up to speed; contours: wavelength [mm]", fontsize=10)
    return save(fig, folder / "stitch_map.png", "FE U_c(H) + geometrical model, SI units", dpi=110)
