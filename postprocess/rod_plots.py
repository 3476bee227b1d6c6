"""Matplotlib pictures of steady coiling: the radius profile a(z) and the U_c(H) curve.

Each function reads a results folder and writes one PNG into it.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from postprocess.figures import FREQ, LEN, SPEED, axes_style, load, pyplot, save, thread_inputs


def plot_radius_profile(folder: Path) -> Path:
    """``radius_profile.png`` of ``steady_coiling``: a(z)/a0 against the height (seed Fig. 2 axes)."""
    folder, summ, prof = load(folder, "profile.csv")
    th = thread_inputs(summ)
    fig, ax = pyplot().subplots(figsize=(4.2, 4.8))
    radius_panel(ax, [(prof["z"], prof["a"], dict(color="k", lw=2, label="steady coiling"))], th["a0"])
    ax.set_title(f"steady coiling H={th['H']:.3g} a0={th['a0']:.3g} U0={th['U0']:.3g}\n"
                 f"U_c={summ['U_c']:.4g} [{SPEED}]", fontsize=9)
    return save(fig, folder / "radius_profile.png")


def plot_uc_curve(folder: Path) -> Path:
    """``uc_curve.png``: U_c(H) with the free-fall speed, Omega_c(H) and R_c(H); folds marked."""
    folder, summ, data = load(folder, "uc_curve.csv")
    th = thread_inputs(summ)
    plt = pyplot()
    fig, axs = plt.subplots(1, 3, figsize=(12, 3.8))
    H = data["H"]
    axs[0].plot(H, data["U_c"], "b.-", label="U_c = R_c Omega_c (FE)")
    axs[0].plot(H, data["free_fall_speed"], "k--", label="free-fall speed (vertical thread)")
    axs[1].plot(H, data["Omega_c"], "r.-")
    axs[2].plot(H, data["R_c"], "g.-")
    for ax, ylab in zip(axs, (f"speed  [{SPEED}]", f"Omega_c  [{FREQ}]", f"R_c  [{LEN}]")):
        for k, f in enumerate(summ.get("folds_in_H", [])):
            ax.axvline(f, color="0.5", ls=":", lw=1, label="fold in H" if k == 0 and ax is axs[0] else None)
        axes_style(ax, f"H  [{LEN}]", ylab)
    axs[0].legend(fontsize=8)
    terms = summ.get("params", {}).get("terms", [])
    return save(fig, folder / "uc_curve.png",
                f"a0={th['a0']:.3g}, U0={th['U0']:.3g}, terms: {', '.join(terms)}")


def radius_panel(ax, curves, a0: float) -> None:
    """a/a0 against z for ``curves`` = [(z, a, matplotlib style dict), ...], axes from 0."""
    for z, a, style in curves:
        ax.plot(np.asarray(a) / a0, z, **style)
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    axes_style(ax, "a / a0", f"z  [{LEN}]", legend=True)
