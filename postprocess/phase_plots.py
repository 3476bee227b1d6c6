"""The phase diagram of a ``phase_diagram`` folder, as the seed's Fig. 1b: up and down side by side.

Both pictures read ``phase_diagram.csv`` (H, U_c, V, V_over_U_c, direction, kind, pattern) and
``boundaries.json`` (the located transitions of each direction and the hysteresis pairs):

* :func:`plot_phase_V` (``phase_diagram_V.png``): the (H, V) plane, U_c(H) dashed;
* :func:`plot_phase_scaled` (``phase_diagram_V_over_Uc.png``): the (H, V/U_c) plane, where the
  seed finds the boundaries horizontal.

In each, the left panel is the ramp up and the right one the ramp down: the grid runs as
squares coloured by pattern (``failed`` as crosses), the bisection runs as small dots, the
located transitions as lines (open markers: unresolved brackets), and the bistable band of
each pair of patterns met both ways (between the down and the up threshold) shaded grey in
both panels.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from postprocess.figures import LEN, SPEED, axes_style, load, pyplot, save


def _num(col) -> np.ndarray:
    return np.array([float(x) if x not in ("", "None", None) else np.nan for x in col], dtype=float)


def _draw(folder: Path, scaled: bool, name: str) -> Path:
    from postprocess.gm_plots import _color

    folder, summ, d = load(folder, "phase_diagram.csv")
    bnd = json.loads((folder / "boundaries.json").read_text())
    H, V, v = _num(d["H"]), _num(d["V"]), _num(d["V_over_U_c"])
    Uc = _num(d["U_c"])
    y = v if scaled else V
    uc_of = {round(h, 10): u for h, u in zip(H, Uc)}
    Hs = np.array(sorted(uc_of))

    def yv(hkey: str, val: float) -> float:
        return val if scaled else val * uc_of.get(round(float(hkey), 10), np.nan)

    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.2), sharey=True)
    pats = list(dict.fromkeys(str(x) for x in d["pattern"]))
    dh = 0.5 * (np.min(np.diff(Hs)) if Hs.size > 1 else 0.1)
    for ax, direction in zip(axes, ("up", "down")):
        # bistable bands first, under the points
        for k, hy in enumerate(bnd.get("hysteresis", [])):
            hk = sorted(hy["band"], key=float)
            if not hk:
                continue
            hh = np.array([float(h) for h in hk])
            lo = np.array([yv(h, hy["band"][h][0]) for h in hk])
            hi = np.array([yv(h, hy["band"][h][1]) for h in hk])
            if hh.size == 1:
                hh, lo, hi = np.array([hh[0] - dh, hh[0] + dh]), np.repeat(lo, 2), np.repeat(hi, 2)
            ax.fill_between(hh, lo, hi, color="0.6", alpha=0.35, lw=0, hatch="//" if k % 2 else None,
                            label="bistable (" + " / ".join(hy["patterns"]) + ")")
        sel_d = np.array([str(x) == direction for x in d["direction"]])
        grid = np.array([str(x) == "grid" for x in d["kind"]])
        for pat in pats:
            sel = sel_d & np.array([str(x) == pat for x in d["pattern"]])
            if pat == "failed":
                ax.scatter(H[sel & grid], y[sel & grid], s=40, marker="x", color="k", label="failed")
                continue
            ax.scatter(H[sel & grid], y[sel & grid], s=46, marker="s", color=_color(pat), label=pat)
            ax.scatter(H[sel & ~grid], y[sel & ~grid], s=9, marker="o", color=_color(pat))
        for b in bnd.get(direction, []):
            hk = sorted(b["V_over_U_c"], key=float)
            if hk:
                ax.plot([float(h) for h in hk], [yv(h, b["V_over_U_c"][h]) for h in hk], "-", color="k", lw=1.1,
                        marker="_", ms=10)
            for h, u in b.get("unresolved", {}).items():
                ax.errorbar(float(h), yv(h, 0.5 * (u["lo"] + u["hi"])), yerr=abs(yv(h, 0.5 * (u["hi"] - u["lo"]))),
                            fmt="o", mfc="none", color="k", ms=4, capsize=2)
        if scaled:
            ax.axhline(1.0, color="k", ls="--", lw=1.0)
        else:
            ax.plot(Hs, [uc_of[h] for h in Hs], "k--", lw=1.2, label="U_c(H)")
        axes_style(ax, f"H  [{LEN}]", ("V / U_c" if scaled else f"V  [{SPEED}]") if direction == "up" else None,
                   title=f"belt speed ramped {direction}" + (" (boundaries: black lines)" if direction == "up" else ""))
    handles, labels = axes[0].get_legend_handles_labels()
    h2, l2 = axes[1].get_legend_handles_labels()
    seen = dict(zip(labels, handles))
    for h, lab in zip(h2, l2):
        seen.setdefault(lab, h)
    fig.legend(list(seen.values()), list(seen), fontsize=7, ncol=min(len(seen), 5), loc="lower center",
               frameon=False, bbox_to_anchor=(0.5, -0.01))
    tol = bnd.get("tolerance")
    fig.suptitle(("stitch patterns in (H, V/U_c)" if scaled else "stitch patterns in (H, V), U_c(H) dashed")
                 + (f"; transitions located to {tol:g} U_c" if tol else ""), fontsize=10)
    fig.subplots_adjust(bottom=0.2)
    return save(fig, folder / name, tight=False)


def plot_phase_V(folder: Path) -> Path:
    """``phase_diagram_V.png``: the patterns up and down in the (H, V) plane, U_c(H) dashed."""
    return _draw(Path(folder), False, "phase_diagram_V.png")


def plot_phase_scaled(folder: Path) -> Path:
    """``phase_diagram_V_over_Uc.png``: the same in the (H, V/U_c) plane."""
    return _draw(Path(folder), True, "phase_diagram_V_over_Uc.png")
