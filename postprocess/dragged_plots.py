"""Matplotlib pictures of the thread dragged by a belt, each made from a results folder.

* ``dragged_thread``: :func:`plot_shape` (``shape.png``: side view and heel close-up),
  :func:`plot_dragged_radius` (``radius_profile.png``, when the folder holds the
  steady-coiling reference ``steady_coiling_profile.csv``);
* ``dragged_sweep``: :func:`plot_branch` (``branch.png``), :func:`plot_radius_profiles`
  (``radius_profiles.png``, from ``profiles/``);
* ``meander_onset``: :func:`plot_growth` (``growth.png``, from ``scan_eigenvalues.csv``,
  or from the leading values of ``scan.csv`` in older folders), :func:`plot_spectrum`
  (``spectrum.png``), :func:`plot_mode` (``mode.png``);
* ``onset_map``: :func:`plot_onset_map` (``onset_map.png``).
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from postprocess.figures import FREQ, LEN, SPEED, axes_style, load, pyplot, round_125, save, thread_inputs
from postprocess.rod_plots import radius_panel
from solver.framework.results import read_csv

FORCE = "rho nu^2"
BELT = "saddlebrown"


def heel_window(prof: dict) -> tuple[float, float, float, float]:
    """The close-up of the thread near the belt: (x_lo, x_hi, z_hi, vertical exaggeration).

    Where the curvature has a clear peak near the contact (a heel: the thread bends,
    possibly backwards, into the belt) the window holds that bend, from where the curvature
    first exceeds a tenth of the peak, at true scale. Where it does not (a catenary laid
    tangentially, V > U_c) there is no bend to show at true scale; the window is then six
    lengths of the contact boundary layer (over which the curvature falls to half its value
    of the last tenth of the thread, then to 0 at the glued contact), with the height
    stretched by a round factor.
    """
    s, x, z, kap = (np.asarray(prof[k]) for k in ("s", "x", "z", "curvature"))
    length = s[-1] - s[0]
    tail = np.nonzero(s >= s[-1] - 0.25 * length)[0]
    k_peak = tail[int(np.argmax(kap[tail]))]
    peak = kap[k_peak]
    if k_peak > tail[0] + 1 and peak > 1.5 * kap[tail[0]]:
        j = k_peak
        while j > tail[0] and kap[j - 1] >= 0.1 * peak:
            j -= 1
        sel = slice(j, None)
    else:
        last = np.nonzero(s >= s[-1] - 0.1 * length)[0]
        half = last[kap[last] >= 0.5 * np.max(kap[last])][-1]
        sel = s >= s[-1] - 6 * max(s[-1] - s[half], 1e-6 * length)
    lo, hi = float(np.min(x[sel])), float(np.max(x[sel]))
    width = max(hi - lo, 1e-9)
    top = float(np.max(z[sel]))
    stretch = 1.0 if top >= 0.2 * width else round_125(0.5 * width / max(top, 1e-12 * width), up=False)
    # at true scale the thread is drawn with its radius: keep all of it in the frame
    pad = float(np.max(prof["a"][sel])) if stretch == 1 and "a" in prof else 0.0
    return lo - 0.1 * width - pad, hi + 0.25 * width, 1.1 * top + pad, stretch


def _outline(ax, x, z, a) -> None:
    """The thread as a band of its true radius around the centreline (x-z plane)."""
    tx, tz = np.gradient(x), np.gradient(z)
    n = np.hypot(tx, tz)
    nx, nz = -tz / n, tx / n
    ax.fill(np.r_[x + a * nx, (x - a * nx)[::-1]], np.r_[z + a * nz, (z - a * nz)[::-1]],
            color="0.6", alpha=0.5, lw=0, label="thread (true radius)")


def plot_shape(folder: Path) -> Path:
    """``shape.png``: side view (x, z) of the dragged thread, and a close-up at the belt.

    The centreline ends on z = 0 at the contact and continues as the thread laid on the
    belt; at true scale the thread is drawn with its radius, on a belt surface at z = -a_c.
    """
    folder, summ, prof = load(folder, "profile.csv")
    lo, hi, top, stretch = heel_window(prof)
    xc, a_c = float(prof["x"][-1]), float(prof["a"][-1])
    reach = max(float(np.ptp(prof["x"])), float(prof["z"][0]))
    laid = np.linspace(xc, xc + 0.4 * reach, 20)[1:]                 # the thread laid on the belt
    x, z, a = np.r_[prof["x"], laid], np.r_[prof["z"], 0 * laid], np.r_[prof["a"], a_c + 0 * laid]
    plt = pyplot()
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 4.8))
    for p in (ax, bx):
        true = p is ax or stretch == 1
        if true:
            _outline(p, x, z, a)
        p.plot(x, z, "k-", lw=1.4, label="centreline")
        p.axhspan(-1e3 * reach, -a_c if true else 0.0, color=BELT, alpha=0.45, lw=0, zorder=3,
                  label=f"belt, moving to +x at V={summ['V']:.4g}")
        p.plot([xc], [0.0], "o", color="C3", ms=5, label=f"contact x_c={xc:.4g}")
        axes_style(p, f"x  [{LEN}]", f"z  [{LEN}]")
    ax.plot([0], [z[0]], "bv", ms=8, label="nozzle")
    ax.set_xlim(min(0.0, float(x.min())) - 0.05 * reach, float(x.max()) + 0.05 * reach)
    ax.set_ylim(-0.08 * reach, float(z[0]) + 0.08 * reach)
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=7, loc="upper right")
    bx.set_xlim(lo, hi)
    bx.set_ylim(-max(0.15 * top, 1.4 * a_c if stretch == 1 else 0.0), top)
    bx.set_aspect(stretch, adjustable="box")
    bx.set_title("close-up at the belt" + (f" (vertical scale x{stretch:g})" if stretch != 1 else ""), fontsize=9)
    th = thread_inputs(summ)
    return save(fig, folder / "shape.png",
                f"dragged thread H={th['H']:.3g}, a0={th['a0']:.3g}, U0={th['U0']:.3g}, V={summ['V']:.4g}"
                f" [{SPEED}]: x_c={summ['contact_x']:.4g}, L={summ['L']:.4g}")


def _dragged_label(V: float, U_c: float | None) -> str:
    return f"steady dragged, V/U_c={V / U_c:.2f}" if U_c else f"steady dragged, V={V:.4g}"


def plot_dragged_radius(folder: Path) -> Path | None:
    """``radius_profile.png`` of ``dragged_thread``: a(z) against steady coiling's (if solved)."""
    if not (Path(folder) / "steady_coiling_profile.csv").is_file():
        return None
    folder, summ, coil, prof = load(folder, "steady_coiling_profile.csv", "profile.csv")
    th = thread_inputs(summ)
    fig, ax = pyplot().subplots(figsize=(4.6, 5.2))
    label = _dragged_label(summ["V"], summ.get("U_c"))
    radius_panel(ax, [(coil["z"], coil["a"], dict(color="k", lw=2.5, label="steady coiling (V=0)")),
                      (prof["z"], prof["a"], dict(color="C3", lw=1.3, label=label))], th["a0"])
    ax.set_title(f"a(z), H={th['H']:.3g}", fontsize=9)
    return save(fig, folder / "radius_profile.png")


def plot_branch(folder: Path) -> Path:
    """``branch.png``: contact position, heel angle, belt tension and length against V/U_c."""
    folder, summ, data = load(folder, "branch.csv")
    v = data["V_over_U_c"]
    plt = pyplot()
    fig, axs = plt.subplots(2, 2, figsize=(9, 6.5), sharex=True)
    panels = [("contact_x", f"contact position x_c  [{LEN}]"), ("heel_angle", "heel: backward lean  [rad]"),
              ("tension_contact", f"tension N.d at the belt  [{FORCE}]"), ("L", f"thread length L  [{LEN}]")]
    for a, (k, lab) in zip(axs.ravel(), panels):
        a.plot(v, data[k], "b.-", ms=3)
        a.axvline(1.0, color="r", ls="--", lw=1, label="V = U_c (steady coiling)")
        axes_style(a, "V / U_c" if a in axs[1] else "", lab)
    axs[1, 0].axhline(0.0, color="k", lw=0.6)
    axs[0, 0].legend(fontsize=8)
    th = thread_inputs(summ)
    return save(fig, folder / "branch.png", f"steady dragged thread, H={th['H']:.3g}: U_c={summ['U_c']:.4g} [{SPEED}]")


_SPEED_FILE = re.compile(r"^V_over_Uc_(.+)\.csv$")


def plot_radius_profiles(folder: Path) -> Path:
    """``radius_profiles.png`` of ``dragged_sweep``: a(z) at several V against steady coiling (seed Fig. 2).

    Solid: steady dragged threads (``profiles/V_over_Uc_<v>.csv``); dashed: time averages
    of the nonlinear meandering runs that stayed above the belt
    (``profiles/meander_V_over_Uc_<v>.csv``, listed in ``summary.json["meanders"]``).
    """
    folder, summ, coil = load(folder, "profiles/steady_coiling.csv")
    th = thread_inputs(summ)
    steady = sorted((float(m.group(1)), f) for f in (folder / "profiles").glob("V_over_Uc_*.csv")
                    if (m := _SPEED_FILE.match(f.name)))
    plt = pyplot()
    cmap = plt.get_cmap("coolwarm")
    curves = [(coil["z"], coil["a"], dict(color="k", lw=2.5, label="steady coiling (V=0)"))]
    for j, (v, f) in enumerate(steady):
        p = read_csv(f)
        curves.append((p["z"], p["a"], dict(lw=1.1, color=cmap(j / max(len(steady) - 1, 1)),
                                            label=f"steady dragged, V/U_c={v:.2f}")))
    for m in summ.get("meanders", []):
        f = folder / "profiles" / f"meander_V_over_Uc_{m['V_over_U_c']:g}.csv"
        if "error" not in m and f.is_file():
            p = read_csv(f)
            curves.append((p["z"], p["a_mean"], dict(ls="--", lw=1.4,
                                                      label=f"meandering (time average), V/U_c={m['V_over_U_c']:.2f}")))
    fig, ax = plt.subplots(figsize=(4.8, 5.4))
    radius_panel(ax, curves, th["a0"])
    ax.set_title(f"a(z): dragged vs steady coiling, H={th['H']:.3g}", fontsize=9)
    return save(fig, folder / "radius_profiles.png")


def track_modes(V, sets, gate: float = 0.15) -> list[tuple[np.ndarray, np.ndarray]]:
    """Follow oscillatory eigenvalues from one belt speed to the next by continuity of frequency.

    Args:
        V: the belt speeds, sorted.
        sets: for each speed, the eigenvalues to follow (complex array with Im > 0, any length).
        gate: a match needs |Im lambda - Im lambda_prev| <= gate (Im lambda + Im lambda_prev) / 2;
            an eigenvalue with no such predecessor starts a new mode.

    Returns:
        One (V, lambda) pair of arrays per mode. The pairing minimises the total change in
        frequency (and, ten times weaker, in growth rate) between consecutive speeds (an
        assignment problem). A mode is labelled by its frequency because near the onset its
        growth rate changes fast; so two modes that swap the lead stay apart instead of
        being joined by one line.
    """
    from scipy.optimize import linear_sum_assignment
    modes: list[list] = []
    live: list[int] = []
    for v, lam in zip(V, sets):
        lam = np.asarray(lam, dtype=complex)
        nxt, matched = [], set()
        if live and lam.size:
            prev = np.array([modes[k][-1][1] for k in live])
            dim = np.abs(prev.imag[:, None] - lam.imag[None, :])
            r, c = linear_sum_assignment(dim + 0.1 * np.abs(prev.real[:, None] - lam.real[None, :]))
            for i, j in zip(r, c):
                if dim[i, j] <= gate * 0.5 * (prev[i].imag + lam[j].imag):
                    modes[live[i]].append((v, lam[j]))
                    nxt.append(live[i])
                    matched.add(j)
        for j in range(lam.size):
            if j not in matched:
                modes.append([(v, lam[j])])
                nxt.append(len(modes) - 1)
        live = nxt
    return [(np.array([p[0] for p in m]), np.array([p[1] for p in m])) for m in modes]


def _scan_sets(folder: Path) -> tuple[np.ndarray, dict]:
    """Belt speeds (V/U_c, increasing) and, per family, the oscillatory eigenvalues (Im > 0) at each."""
    f = folder / "scan_eigenvalues.csv"
    if f.is_file():
        d = read_csv(f)
        v = np.unique(d["V_over_U_c"])
        sets = {fam: [d["re"][m] + 1j * d["im"][m] for m in
                      ((d["V_over_U_c"] == x) & (d["family"] == fam) & (d["im"] > 0) for x in v)]
                for fam in ("out", "in")}
        return v, sets
    d = read_csv(folder / "scan.csv")       # older folders: only the leading value of each family
    o = np.argsort(d["V_over_U_c"])
    return d["V_over_U_c"][o], {fam: [[complex(r, i)] for r, i in zip(d[f"re_{fam}"][o], d[f"im_{fam}"][o])]
                                for fam in ("out", "in")}


def plot_growth(folder: Path) -> Path:
    """``growth.png``: growth rate and frequency of each oscillatory mode against V/U_c.

    Every mode is one curve (followed by :func:`track_modes`), coloured per mode; the
    out-of-plane (meandering) family solid with circles, the in-plane family dashed with
    triangles. The onset V_c is where the first out-of-plane mode crosses Re lambda = 0.
    """
    folder, summ = load(folder)
    v, sets = _scan_sets(folder)
    plt = pyplot()
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(6.4, 7), sharex=True)
    style = {"out": dict(ls="-", marker="o"), "in": dict(ls="--", marker="^", alpha=0.6)}
    name = {"out": "out-of-plane (meandering)", "in": "in-plane"}
    for fam in ("out", "in"):
        modes = sorted(track_modes(v, sets[fam]), key=lambda m: -np.max(m[1].real))
        for k, (mv, lam) in enumerate(modes):
            st = dict(style[fam], ms=4, lw=1.2, color=f"C{k % 10}" if fam == "out" else "0.45")
            lab = (f"{name[fam]} mode, omega ~ {np.median(lam.imag):.3g}" if fam == "out"
                   else (f"{name[fam]} modes" if k == 0 else None))
            ax.plot(mv, lam.real, label=lab, **st)
            bx.plot(mv, lam.imag, **st)
    ax.axhline(0.0, color="k", lw=0.8)
    V_c = summ.get("V_c_over_U_c")
    for a in (ax, bx):
        if V_c is not None:
            a.axvline(V_c, color="r", ls="--", lw=1, label=f"V_c = {V_c:.4f} U_c" if a is ax else None)
        a.axvline(1.0, color="gray", ls=":", lw=1, label="V = U_c" if a is ax else None)
    axes_style(ax, "", f"growth rate Re lambda  [{FREQ}]", legend=True)
    axes_style(bx, "V / U_c", f"frequency Im lambda  [{FREQ}]")
    bx.text(0.99, 0.98, "each speed: the least stable eigenvalues only\n(a mode appears where it enters them)",
            transform=bx.transAxes, ha="right", va="top", fontsize=7, color="0.3")
    th = thread_inputs(summ)
    return save(fig, folder / "growth.png", f"oscillatory eigenvalues of the dragged thread, H={th['H']:g}"
                " (each curve one mode)")


def plot_spectrum(folder: Path) -> Path:
    """``spectrum.png``: the eigenvalues at V_c in the complex plane, one marker per family."""
    folder, summ, d = load(folder, "spectrum.csv")
    fig, ax = pyplot().subplots(figsize=(5.5, 4.5))
    for fam, st, lab in (("out", "bo", "out-of-plane"), ("in", "g^", "in-plane")):
        m = d["family"] == fam
        ax.plot(d["re"][m], d["im"][m], st, ms=4, mfc="none", label=lab)
    ax.axvline(0.0, color="k", lw=0.6)
    th = thread_inputs(summ)
    axes_style(ax, f"Re lambda  [{FREQ}]", f"Im lambda  [{FREQ}]", legend=True,
               title=f"spectrum at V_c={summ['V_c']:.5g} [{SPEED}] (H={th['H']:g})")
    return save(fig, folder / "spectrum.png")


def plot_mode(folder: Path) -> Path:
    """``mode.png``: the onset eigenvector, |delta y| along the height and top views at four phases."""
    folder, summ, mode = load(folder, "mode.csv")
    lam = complex(*summ["lambda_c"])
    plt = pyplot()
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(9.5, 4.4))
    z = mode["z"]
    ax.plot(mode["y_abs"], z, "b-", label="|delta y| (lateral)")
    ax.plot(mode["dy_abs"] / max(np.max(mode["dy_abs"]), 1e-300), z, "r--", label="|delta d_y| (scaled)")
    axes_style(ax, "amplitude (normalised)", f"z  [{LEN}]", legend=True)
    yc = mode["y_abs"] * np.exp(1j * mode["y_phase"])
    x = mode["x"]
    amp = 0.1 * max(np.ptp(x), 0.05 * float(z.max()))
    for ph in range(4):
        bx.plot(x, amp * (yc * np.exp(0.5j * np.pi * ph)).real, "-", lw=1, label=f"phase {ph * 90} deg")
    bx.plot(x, 0 * x, "k-", lw=2, alpha=0.3, label="steady")
    axes_style(bx, f"x  [{LEN}]", "y (perturbation, exaggerated)", legend=True, title="top view")
    return save(fig, folder / "mode.png", f"meander mode at onset, omega_c={summ['omega_c']:.4g} [{FREQ}]"
                f"  (lambda = {lam.real:.3g} {lam.imag:+.4g} i)")


def plot_onset_map(folder: Path) -> Path:
    """``onset_map.png``: V_c(H) against U_c(H) (seed Fig. 1b's dashed line) and the collapse V_c/U_c."""
    folder, summ, data = load(folder, "onset_map.csv")
    plt = pyplot()
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 4.2))
    H = data["H"]
    ax.plot(H, data["U_c"], "k--", label="U_c(H), steady coiling")
    ax.plot(H, data["V_c"], "ro-", ms=4, label="V_c(H), onset of meandering")
    ax.plot(H, data["free_fall_speed"], "b:", label="free-fall speed (vertical thread)")
    ax.fill_between(H, data["V_c"], np.nanmax(data["V_c"]) * 1.3, color="0.85",
                    label="steady catenary stable (straight pattern)")
    axes_style(ax, f"H  [{LEN}]", f"belt speed V  [{SPEED}]", legend=True)
    bx.plot(H, data["V_c_over_U_c"], "ro-", ms=4, label="V_c / U_c")
    bx.plot(H, data["omega_over_Omega_c"], "bs-", ms=4, label="omega_c / Omega_c")
    bx.axhline(1.0, color="k", lw=0.6)
    axes_style(bx, f"H  [{LEN}]", "ratio", legend=True)
    th = thread_inputs(summ)
    return save(fig, folder / "onset_map.png",
                f"onset of meandering vs steady coiling (a0={th['a0']:g}, U0={th['U0']:g})")
