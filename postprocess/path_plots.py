"""Pictures of a ``path`` result: the tool path and the thread laid over it (matplotlib, Agg).

* :func:`plot_path` / :func:`plot_path_svg`: the tool path (thin black) and the laid thread
  over it to scale in mm, coloured by the pattern of the move it was laid on, corners
  marked (``path.png``, ``path.svg``);
* :func:`plot_animation`: the laying in time (``laying.gif``, Pillow writer): the thread
  laid so far, the nozzle and the contact point.

All from ``trace.csv``, ``path.csv`` and ``summary.json``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from postprocess.figures import load, pyplot, save, write_atomically
from postprocess.gm_plots import COLORS

#: colours of the patterns, and of a move too short to settle
PATH_COLORS = {**COLORS, "not_settled": "#bbbbbb"}


def _color(name) -> str:
    return PATH_COLORS.get(str(name), "#5e3c99")


def _pieces(tr, segs):
    """(rows, pattern) runs of consecutive trace rows laid on moves of one pattern."""
    seg = tr["segment"].astype(int)
    pats = np.array([segs[k]["pattern"] for k in seg], dtype=object)
    out, i, n = [], 0, seg.size
    while i < n:
        j = i
        while j + 1 < n and pats[j + 1] == pats[i]:
            j += 1
        out.append((slice(i, min(j + 2, n)), pats[i]))
        i = j + 1
    return out


def _thin(n: int, most: int) -> np.ndarray:
    return np.arange(n) if n <= most else np.unique(np.linspace(0, n - 1, most).astype(int))


def _figure(folder: Path, most: int):
    folder, summ, tr, pa = load(folder, "trace.csv", "path.csv")
    keep = _thin(tr["t_s"].size, most)
    tr = {k: v[keep] for k, v in tr.items()}
    pa = {k: v[keep] for k, v in pa.items()}
    segs = summ["segments"]
    plt = pyplot()
    span = max(np.ptp(tr["x_mm"]), np.ptp(tr["y_mm"]), 1e-9)
    ratio = np.clip((np.ptp(tr["y_mm"]) + 0.1 * span) / (np.ptp(tr["x_mm"]) + 0.1 * span), 0.25, 2.0)
    fig, ax = plt.subplots(figsize=(9.0, max(3.2, min(9.0, 9.0 * ratio)) + 0.8))
    seen = set()
    for sl, pat in _pieces(tr, segs):
        ax.plot(tr["x_mm"][sl], tr["y_mm"][sl], color=_color(pat), lw=0.9,
                label=str(pat) if pat not in seen else None)
        seen.add(pat)
    ax.plot(pa["x_mm"], pa["y_mm"], color="k", lw=0.6, ls="--", label="tool path")
    ax.plot(pa["x_mm"][:1], pa["y_mm"][:1], "k^", ms=6, label="start")
    for c in summ.get("corners", []):
        ax.plot(*c["position_mm"], "kx", ms=5)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.grid(alpha=0.25)
    ax.legend(fontsize=8, loc="best")
    U, R = summ["U_c_si"], summ["R_c_si"]
    ov = [c["overshoot_si"] for c in summ.get("corners", []) if c["overshoot_si"] is not None]
    title = (f"{summ['source']}: {len(segs)} moves, {1e3 * summ['path_length_si']:.4g} mm\n"
             f"U_c = {1e3 * U:.4g} mm/s, R_c = {1e3 * R:.3g} mm"
             + (f" (first height of {len(summ['coils'])})" if len(summ.get("coils", [])) > 1 else "")
             + (f"; {len(summ['corners'])} corners, overshoot up to {1e3 * max(ov):.3g} mm" if ov else ""))
    ax.set_title(title, fontsize=9)
    return fig, folder, summ


def plot_path(folder: Path) -> Path:
    """The tool path and the laid thread over it, coloured by pattern (path.png)."""
    fig, folder, summ = _figure(folder, 200_000)
    return save(fig, folder / "path.png", f"laid by the {summ['model']} model on a fixed substrate (x, y in mm)")


def plot_path_svg(folder: Path) -> Path:
    """The same picture as a vector graphic (path.svg; the trace thinned to 20,000 points)."""
    fig, folder, summ = _figure(folder, 20_000)
    return save(fig, folder / "path.svg", f"laid by the {summ['model']} model on a fixed substrate (x, y in mm)")


def plot_animation(folder: Path) -> Path:
    """The laying in time: thread laid so far, nozzle and contact point (laying.gif, 12 frames a second)."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    folder, summ, tr, pa = load(folder, "trace.csv", "path.csv")
    keep = _thin(tr["t_s"].size, 20_000)
    tr = {k: v[keep] for k, v in tr.items()}
    pa = {k: v[keep] for k, v in pa.items()}
    segs = summ["segments"]
    frames = int(summ.get("params", {}).get("frames", 48))
    plt = pyplot()
    pad = 0.05 * max(np.ptp(tr["x_mm"]), np.ptp(tr["y_mm"]), 1e-9)
    xl = (min(tr["x_mm"].min(), pa["x_mm"].min()) - pad, max(tr["x_mm"].max(), pa["x_mm"].max()) + pad)
    yl = (min(tr["y_mm"].min(), pa["y_mm"].min()) - pad, max(tr["y_mm"].max(), pa["y_mm"].max()) + pad)
    ratio = (yl[1] - yl[0]) / (xl[1] - xl[0])
    # the figure takes the path's shape (within 1:2.5 either way), about 5 inches on its long side
    size = (5.0, max(2.4, 5.0 * ratio) + 0.7) if ratio <= 1 else (max(2.6, 5.0 / ratio) + 0.9, 5.0)
    fig, ax = plt.subplots(figsize=size)
    ax.set_xlim(*xl)
    ax.set_ylim(*yl)
    ax.set_aspect("equal", adjustable="box")
    ax.plot(pa["x_mm"], pa["y_mm"], color="0.6", lw=0.5, ls="--")
    ax.set_xlabel("x [mm]", fontsize=8)
    ax.set_ylabel("y [mm]", fontsize=8)
    ax.tick_params(labelsize=7)
    pieces = _pieces(tr, segs)
    lines = [ax.plot([], [], color=_color(p), lw=0.8)[0] for _, p in pieces]
    noz, = ax.plot([], [], "k^", ms=5)
    con, = ax.plot([], [], "o", color="#d7301f", ms=3)
    link, = ax.plot([], [], color="#d7301f", lw=0.6)
    txt = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=7)
    t = tr["t_s"]
    times = np.linspace(t[0], t[-1], frames)

    def draw(k):
        i = int(np.searchsorted(t, times[k], side="right"))
        for (sl, _), ln in zip(pieces, lines):
            hi = min(sl.stop, i)
            if hi > sl.start:
                ln.set_data(tr["x_mm"][sl.start:hi], tr["y_mm"][sl.start:hi])
            else:
                ln.set_data([], [])
        j = max(i - 1, 0)
        noz.set_data([pa["x_mm"][j]], [pa["y_mm"][j]])
        con.set_data([tr["x_mm"][j]], [tr["y_mm"][j]])
        link.set_data([pa["x_mm"][j], tr["x_mm"][j]], [pa["y_mm"][j], tr["y_mm"][j]])
        txt.set_text(f"t = {times[k]:.2f} s   move {int(tr['segment'][j])}: {segs[int(tr['segment'][j])]['pattern']}")
        return (*lines, noz, con, link, txt)

    ax.set_title("laying (nozzle: triangle, contact: dot)", fontsize=8)
    fig.tight_layout()
    anim = FuncAnimation(fig, draw, frames=frames, blit=False)
    try:
        return write_atomically(Path(folder) / "laying.gif", lambda tmp: anim.save(tmp, writer=PillowWriter(fps=12),
                                                                                   dpi=72))
    finally:
        plt.close(fig)


def plot_corner_comparison(rows: list, path: Path) -> Path:
    """Corners of the rod beside the GM's (``path_rod_corners.png`` of bench/bench_rod_path.py).

    Per speed: overshoot and settling against the incoming stitch's phase (both senses), and the
    laid thread at the corners that overshoot most and least (left turns), lengths in R_c from
    the corner.

    Args:
        rows: per speed, a record with ``v``, ``runs`` (the rod's corner records), ``gm`` (the GM's
            ``runs``, lengths in R_c) and ``_traces`` (``rod_max``, ``rod_min``, ``gm_max``, ``gm_min``:
            ``xy`` arrays in R_c from the corner, ``phase``, ``overshoot``).
    """
    plt = pyplot()
    fig, axes = plt.subplots(len(rows), 3, figsize=(15, 4.6 * len(rows)), squeeze=False)
    for r, (a1, a2, a3) in zip(rows, axes):
        for who, runs, key, scale, mk in (("rod", r["runs"], "overshoot_over_R_c", 1.0, "o"),
                                          ("GM", r.get("gm", {}).get("runs", []), "overshoot_si", 1.0, "s")):
            for sense, col in (("left", "C0"), ("right", "C3")):
                # the rod's measured phase (a corner just before the reference crossing is at phase 0)
                xs = sorted((((x.get("phase_in", x["phase"]) if who == "rod" else x["phase"]) + 0.01) % 1.0 - 0.01,
                             x[key],
                             x["settle_over_R_c" if who == "rod" else "settle_si"])
                            for x in runs if x["sense"] == sense)
                if not xs:
                    continue
                ph = [x[0] for x in xs]
                a1.plot(ph, [np.nan if x[1] is None else x[1] * scale for x in xs], mk + ("-" if who == "rod" else ":"),
                        color=col, mfc="none" if who == "GM" else col, label=f"{who}, {sense} turn")
                a2.plot(ph, [np.nan if x[2] is None else x[2] for x in xs], mk + ("-" if who == "rod" else ":"),
                        color=col, mfc="none" if who == "GM" else col, label=f"{who}, {sense} turn")
        a1.set_title(f"90 degree corner at v = {r['v']} U_c: overshoot (rod: {r['pattern_in']}, wavelength "
                     f"{r['wavelength_R_c']:.3g} R_c)", fontsize=9)
        a1.set_xlabel("phase of the incoming stitch at the corner")
        a1.set_ylabel("overshoot / R_c")
        a2.set_title("settling distance after the corner", fontsize=9)
        a2.set_xlabel("phase of the incoming stitch at the corner")
        a2.set_ylabel("settle / R_c")
        for a in (a1, a2):
            a.grid(alpha=0.3)
            a.legend(fontsize=7)
        tr = r.get("_traces", {})
        span = 1.5 * max(3.0, r["wavelength_R_c"])
        a3.plot([-2 * span, 0, 0], [0, 0, 2 * span], "k--", lw=0.7, label="tool path")
        for tag, col, lab in (("rod_max", "C3", "rod, most"), ("rod_min", "C0", "rod, least"),
                              ("gm_max", "#e6a0a0", "GM, most"), ("gm_min", "#9ec3e6", "GM, least")):
            if tag not in tr:
                continue
            xy = np.asarray(tr[tag]["xy"])
            near = (np.abs(xy[:, 0]) < 2 * span) & (np.abs(xy[:, 1]) < 2 * span)
            q = np.where(near[:, None], xy, np.nan)
            ov = tr[tag]["overshoot"]
            a3.plot(q[:, 0], q[:, 1], color=col, lw=0.9 if tag.startswith("rod") else 0.7,
                    label=f"{lab} overshoot (phase {tr[tag]['phase']:.3g}, {ov:.3g} R_c)")
        a3.set_xlim(-span, 0.6 * span)
        a3.set_ylim(-0.6 * span, span)
        a3.set_aspect("equal")
        a3.grid(alpha=0.3)
        a3.legend(fontsize=7, loc="lower right")
        a3.set_title("laid thread at left turns (lengths in R_c from the corner)", fontsize=9)
    fig.tight_layout()
    return save(fig, Path(path), "the FE rod (--model rod) against the geometrical model at 90 degree corners")
