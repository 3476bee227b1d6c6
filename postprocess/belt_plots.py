"""Matplotlib pictures of the time-dependent thread on a moving belt (case ``belt``).

Each reads the folder's files (lengths in (nu^2/g)^(1/3), times in (nu/g^2)^(1/3)):

* :func:`plot_trace` (``trace.png``): ``trace.csv``, columns x, y: the thread laid on the
  belt, in the belt frame (seed Fig. 1a);
* :func:`plot_contact_orbit` (``orbit.png``): ``orbit.csv``, columns t, x, y: the contact
  point in the nozzle frame;
* :func:`plot_mean_radius` (``radius_profile.png``): ``radius_profile.csv``, columns z,
  a_mean (the time-averaged radius) and a_steady_coiling (steady coiling at the same H,
  a0, U0).

``summary.json`` gives ``V`` and, when known, ``U_c``, with the thread's params.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from postprocess.figures import LEN, SPEED, TIME, axes_style, load, pyplot, save, thread_inputs
from postprocess.rod_plots import radius_panel


def _speed(summ: dict) -> str:
    V = summ["V"]
    return f"V={V:.4g} [{SPEED}]" + (f" = {V / summ['U_c']:.3g} U_c" if summ.get("U_c") else "")


def plot_trace(folder: Path) -> Path:
    """``trace.png``: the laid thread seen from above, in the belt frame."""
    folder, summ, tr = load(folder, "trace.csv")
    fig, ax = pyplot().subplots(figsize=(10, 3.6))
    ax.plot(tr["x"], tr["y"], "-", color="sienna", lw=1.3)
    ax.set_aspect("equal", adjustable="datalim")
    axes_style(ax, f"x  [{LEN}]  (the belt moves to +x)", f"y  [{LEN}]",
               title=f"thread laid on the belt (belt frame), {_speed(summ)}")
    return save(fig, folder / "trace.png")


def plot_contact_orbit(folder: Path) -> Path:
    """``orbit.png``: the path of the contact point in the nozzle frame, coloured by time."""
    folder, summ, orb = load(folder, "orbit.csv")
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.6, 5))
    pts = ax.scatter(orb["x"], orb["y"], c=orb["t"], s=3, cmap="viridis")
    ax.plot(orb["x"], orb["y"], "-", color="0.7", lw=0.5, zorder=0)
    ax.plot([0], [0], "k+", ms=12, label="nozzle axis")
    ax.set_aspect("equal", adjustable="datalim")
    fig.colorbar(pts, ax=ax, label=f"time t  [{TIME}]")
    axes_style(ax, f"x  [{LEN}]", f"y  [{LEN}]", legend=True,
               title=f"contact point, nozzle frame, {_speed(summ)}")
    return save(fig, folder / "orbit.png")


def plot_mean_radius(folder: Path) -> Path:
    """``radius_profile.png``: the time-averaged a(z) against steady coiling's (seed Fig. 2)."""
    folder, summ, d = load(folder, "radius_profile.csv")
    th = thread_inputs(summ)
    fig, ax = pyplot().subplots(figsize=(4.6, 5.2))
    radius_panel(ax, [(d["z"], d["a_steady_coiling"], dict(color="k", lw=2.5, label="steady coiling (V=0)")),
                      (d["z"], d["a_mean"], dict(color="C3", ls="--", lw=1.5, label="on the belt, time average"))],
                 th["a0"])
    rel = np.nanmax(np.abs(d["a_mean"] / d["a_steady_coiling"] - 1))
    ax.set_title(f"a(z), H={th['H']:.3g}, {_speed(summ)}\nlargest difference {100 * rel:.2g} %", fontsize=9)
    return save(fig, folder / "radius_profile.png")
