"""Matplotlib pictures of the time-dependent thread on a moving belt (case ``belt``).

Each reads the folder's files (lengths in (nu^2/g)^(1/3), times in (nu/g^2)^(1/3)):

* :func:`plot_trace` (``trace.png``): ``trace.csv``, columns x, y: the thread laid on the
  belt, in the belt frame (seed Fig. 1a);
* :func:`plot_contact_orbit` (``orbit.png``): ``contact.csv``, columns t, x, y: the contact
  point in the nozzle frame;
* :func:`plot_mean_radius` (``radius_profile.png``): ``radius_profile.csv``, columns z,
  a_mean (the time-averaged radius) and a_steady_coiling (steady coiling at the same H,
  a0, U0); written only by a run that became periodic, so the picture is optional.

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
    folder, summ, orb = load(folder, "contact.csv")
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


def plot_mean_radius(folder: Path) -> Path | None:
    """``radius_profile.png``: the time-averaged a(z) against steady coiling's (seed Fig. 2).

    None when the folder has no ``radius_profile.csv`` (a run that never became periodic
    measured no average).
    """
    if not (Path(folder) / "radius_profile.csv").is_file():
        return None
    folder, summ, d = load(folder, "radius_profile.csv")
    th = thread_inputs(summ)
    fig, ax = pyplot().subplots(figsize=(4.6, 5.2))
    radius_panel(ax, [(d["z"], d["a_steady_coiling"], dict(color="k", lw=2.5, label="steady coiling (V=0)")),
                      (d["z"], d["a_mean"], dict(color="C3", ls="--", lw=1.5, label="on the belt, time average"))],
                 th["a0"])
    rel = np.nanmax(np.abs(d["a_mean"] / d["a_steady_coiling"] - 1))
    ax.set_title(f"a(z), H={th['H']:.3g}, {_speed(summ)}\nlargest difference {100 * rel:.2g} %", fontsize=9)
    return save(fig, folder / "radius_profile.png")


def plot_ramp(folder: Path) -> Path:
    """``hysteresis.png`` of a ``belt_ramp`` folder: the rod's patterns up and down against the model's.

    Reads ``intervals.json`` (the rod), ``gm_intervals.json`` (the geometrical model on the
    same speeds) and ``ramp.csv`` (frequencies).
    """
    import json

    from postprocess.gm_plots import _color

    folder, summ, ramp = load(folder, "ramp.csv")
    rod = json.loads((folder / "intervals.json").read_text())
    gm = json.loads((folder / "gm_intervals.json").read_text())
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6.8), sharex=True, gridspec_kw=dict(height_ratios=[1.3, 1.6]))
    rows = [("rod up", rod["up"]), ("rod down", rod["down"]), ("GM up", gm["up"]), ("GM down", gm["down"])]
    dv = 0.5 * float(summ["params"].get("dv", 0.1))
    met = {}
    for k, (_, iv) in enumerate(rows):
        for pat, lo, hi in iv:
            a1.barh(k, hi - lo + 2 * dv, left=lo - dv, color=_color(pat), edgecolor="white", height=0.6)
            met.setdefault(pat, _color(pat))
    a1.set_yticks(range(len(rows)))
    a1.set_yticklabels([r[0] for r in rows])
    a1.invert_yaxis()
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in met.values()]
    a1.legend(handles, list(met), fontsize=7, ncol=3, loc="upper center", bbox_to_anchor=(0.5, 1.35), frameon=False)
    th = thread_inputs(summ)
    for d, mk in (("up", "^"), ("down", "v")):
        sel = ramp["direction"] == d
        f = np.array([float(x) if x not in ("", "None") else np.nan for x in ramp["frequency_over_Omega_c"][sel]])
        v = np.asarray(ramp["V_over_U_c"][sel], dtype=float)
        a2.plot(v, f, mk, ms=6, label=f"rod, {d}", color="k" if d == "up" else "C3",
                mfc="none" if d == "down" else None)
    axes_style(a2, "v = V / U_c", "pattern frequency / Omega_c", legend=True)
    fig.suptitle(f"belt ramp, H={th['H']:.3g} a0={th['a0']:.3g} U0={th['U0']:.3g}: the rod against the "
                 "geometrical model (seed law)", fontsize=10)
    return save(fig, folder / "hysteresis.png")


def plot_radius_collapse(folder: Path) -> Path | None:
    """``radius_collapse.png``: time-averaged a(z)/a0 of each periodic pattern against steady coiling's (Fig. 2)."""
    if not (folder / "radius_profiles.csv").is_file():
        return None
    from postprocess.gm_plots import _color

    folder, summ, d = load(folder, "radius_profiles.csv")
    th = thread_inputs(summ)
    a0 = th["a0"]
    fig, ax = pyplot().subplots(figsize=(5.2, 5.4))
    keys = list(dict.fromkeys(zip(d["direction"], d["V_over_U_c"], d["pattern"])))
    seen = set()
    for dirn, v, pat in keys:
        sel = (d["direction"] == dirn) & (d["V_over_U_c"] == v)
        z = np.asarray(d["z"][sel], dtype=float)
        ax.plot(np.asarray(d["a_mean"][sel], dtype=float) / a0, z, "-", lw=1, color=_color(str(pat)),
                label=None if pat in seen else str(pat))
        seen.add(pat)
    sel = (d["direction"] == keys[0][0]) & (d["V_over_U_c"] == keys[0][1])
    ax.plot(np.asarray(d["a_steady_coiling"][sel], dtype=float) / a0, np.asarray(d["z"][sel], dtype=float), "k--",
            lw=2, label="steady coiling")
    dev = summ.get("radius_collapse", {}).get("largest_relative_deviation")
    axes_style(ax, "a / a0", f"z  [{LEN}]", legend=True,
               title=f"a(z) of every pattern, H={th['H']:.3g}"
               + (f"\nlargest deviation {100 * dev:.2g} %" if dev else ""))
    return save(fig, folder / "radius_collapse.png")
