"""3D scenes made from results folders: a hanging thread, and the thread laid on the plane z = 0.

A :class:`Scene` is plain data (numpy arrays, regions and labels); :mod:`postprocess.render`
draws it with pyvista in a child process: the whole thread and, when the contact is much
smaller than the whole, a close-up of the contact region beside it. An :class:`Animation`
is a sequence of scenes seen by one camera (a GIF). Builders, one per case that has 3D
pictures, read the folder's files and return ``{picture name: function making its Scene or
Animation}`` (made only when that picture is drawn, so that one picture's missing input
does not cost the others; None when the folder lacks the optional input of that picture):

* ``steady_coiling``: ``thread.png`` (the whole thread over the coil laid on the plate,
  the circle of radius R_c that the contact point traces, and a close-up of its lowest
  part, up to four coil radii) and ``coil.png`` (that close-up alone, larger); from
  ``profile.csv`` and ``summary.json`` (``a_contact``, params);
* ``dragged_thread``: ``thread.png`` (the catenary, side view, with the thread laid along
  the belt, +x from the contact, and a close-up of the heel at true scale); from
  ``profile.csv`` and ``summary.json`` (``V``);
* ``belt``: ``snapshot.png`` (the hanging thread at the last instant in perspective over
  the trace laid on the belt, and a close-up of the contact region), from ``snapshot.csv``
  (columns s, x, y, z, a, U: the hanging thread in the lab frame, nozzle at (0, 0, H)),
  ``trace.csv`` (columns t_laid, x, y, a: the laid thread in the belt frame, moved into
  the lab frame by ``summary.json["belt_travel"]``), ``contact.csv`` (the contact orbit,
  for the close-up) and ``summary.json``; ``laying.gif`` (:func:`laying`: the last coiling
  periods of the run, from ``thread.xdmf`` + ``thread.h5``, ``trace.csv`` and
  ``contact.csv``; skipped for a folder without ``thread.xdmf``);
* ``path`` (``--model rod``): ``laying3d.gif``, the hanging thread as the nozzle follows the
  path (:mod:`postprocess.path_scenes`; skipped for a folder without ``thread.xdmf``, the GM's).
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from postprocess.figures import LEN, SPEED, TIME, load, thread_inputs
from solver.framework.results import read_csv

#: A close-up is drawn beside the whole when the contact region is smaller than this fraction of it.
CLOSE_UP_BELOW = 0.35


@dataclass
class Scene:
    """What a 3D picture shows (lengths in units of (nu^2/g)^(1/3)).

    Attributes:
        title: the picture's title.
        thread: (n, 3) centreline of the hanging thread, from the nozzle to the contact.
        radius: (n,) its radius a(s).
        colour: (n,) the quantity shown in colour along it.
        colour_title: that quantity with its unit (the colour bar's title).
        laid: (m, 3) centreline of the thread lying on the plane z = 0, or None.
        laid_radius: the laid thread's radius.
        surface: what the plane is ("plate" or "belt").
        notes: lines of the caption (the frame, the belt speed...).
        view: the whole view's camera (:data:`postprocess.view.VIEWS`): "oblique" (from
            above at an angle, for coils), "side" (along +y, for catenaries in the x-z
            plane), "belt" (in perspective from the front, the belt running to the right).
        nozzle_radius: the nozzle, drawn as a short cylinder above ``thread[0]``; None: not drawn.
        whole_title, close_up_title: the panels' titles.
        box: the region (x0, x1, y0, y1, z0, z1) of the whole view, what lies outside is cut
            off; None: all of it, with a margin.
        close_up: the region of the close-up of the contact, drawn beside the whole; None: none.
        close_up_view: the close-up's camera.
        close_up_only: draw the close-up alone.
        unit: the lengths' unit on the axes (the package's, or "mm" for a tool path's).
    """

    title: str
    thread: np.ndarray
    radius: np.ndarray
    colour: np.ndarray
    colour_title: str = f"U [{SPEED}]"
    laid: np.ndarray | None = None
    laid_radius: float = 0.0
    surface: str = "plate"
    notes: list[str] = field(default_factory=list)
    view: str = "oblique"
    nozzle_radius: float | None = None
    whole_title: str = "the whole thread"
    box: list[float] | None = None
    close_up: list[float] | None = None
    close_up_title: str = "close-up at the contact"
    close_up_view: str = "closeup"
    close_up_only: bool = False
    unit: str = LEN


def _size(region) -> float:
    r = np.asarray(region, float).reshape(3, 2)
    return float(np.max(r[:, 1] - r[:, 0]))


def keep_close_up(scene: Scene) -> Scene:
    """Drop the close-up of ``scene`` when the contact region is not much smaller than the whole."""
    from postprocess.render import whole_region
    if scene.close_up is not None and not scene.close_up_only:
        whole = scene.box if scene.box is not None else whole_region(scene)
        if _size(scene.close_up) > CLOSE_UP_BELOW * _size(whole):
            scene.close_up = None
    return scene


def _thread(folder: Path, name: str = "profile.csv"):
    """The summary, the thread's inputs, the profile table and its centreline points."""
    _, summ, prof = load(folder, name)
    return summ, thread_inputs(summ), prof, np.column_stack([prof["x"], prof["y"], prof["z"]])


def lowest_part(points: np.ndarray, z_top: float) -> slice:
    """The last stretch of the thread (ending at the contact) that stays below ``z_top``."""
    above = np.nonzero(points[:, 2] > z_top)[0]
    return slice(int(above[-1]) + 1 if above.size else 0, None)


def steady_coiling(folder: Path) -> dict:
    """``thread.png`` and ``coil.png`` of a steady-coiling folder."""
    summ, th, prof, pts = _thread(folder)
    R = float(np.hypot(pts[-1, 0], pts[-1, 1]))
    t = np.linspace(0.0, 2 * np.pi, 121)
    circle = np.column_stack([R * np.cos(t), R * np.sin(t), np.zeros_like(t)])
    notes = ["rotating frame at Omega_c: the shape is steady, the fluid flows along it; "
             f"brown: the coil laid on the plate (circle of radius R_c = {summ['R_c']:.4g})"]
    r_max = float(np.max(np.hypot(pts[:, 0], pts[:, 1])))
    z_top = 4.0 * r_max
    pad = 0.35 * r_max + 2 * float(summ["a_contact"])
    close = [-r_max - pad, r_max + pad, -r_max - pad, r_max + pad, 0.0, z_top]
    title = (f"steady coiling H={th['H']:.3g} a0={th['a0']:.3g} U0={th['U0']:.3g}: "
             f"U_c={summ['U_c']:.4g} [{SPEED}], R_c={summ['R_c']:.4g}, Omega_c={summ['Omega_c']:.4g}")
    common = dict(laid=circle, laid_radius=float(summ["a_contact"]), notes=notes, nozzle_radius=float(prof["a"][0]))
    full = keep_close_up(Scene(title, pts, prof["a"], prof["U"], close_up=close,
                               close_up_title=f"close-up: the lowest {z_top:.2g} of the fall", **common))
    coil = Scene(title, pts, prof["a"], prof["U"], close_up=close, close_up_only=True,
                 close_up_title=f"the coil: the lowest {z_top:.2g} of the fall", **common)
    return {"thread.png": lambda: full, "coil.png": lambda: coil}


def dragged_thread(folder: Path) -> dict:
    """``thread.png`` of a dragged-thread folder: side view, and the heel at true scale beside it."""
    from postprocess.dragged_plots import heel_window
    summ, th, prof, pts = _thread(folder)
    reach = max(np.ptp(pts[:, 0]), np.ptp(pts[:, 2]))
    a_c = float(prof["a"][-1])
    laid = np.array([pts[-1], pts[-1] + [0.35 * reach, 0.0, 0.0]])
    lo, hi, top, stretch = heel_window(prof)
    width = hi - lo
    if stretch != 1:                        # a tangential catenary: its boundary layer, at true scale
        lo, hi = lo - 0.25 * width, hi + 0.25 * width
        width = hi - lo
        top = 0.3 * width
    half_y = max(3 * a_c, 0.12 * width)
    close = [lo, hi, -half_y, half_y, 0.0, max(top, 3 * a_c)]
    scene = Scene(f"dragged thread H={th['H']:.3g} a0={th['a0']:.3g} U0={th['U0']:.3g} V={summ['V']:.4g} [{SPEED}]: "
                  f"x_c={summ['contact_x']:.4g}, L={summ['L']:.4g}", pts, prof["a"], prof["U"], laid=laid,
                  laid_radius=a_c, surface="belt", view="side", nozzle_radius=float(prof["a"][0]),
                  notes=[f"lab frame; the belt moves to +x at V = {summ['V']:.4g}; brown: the thread laid on the belt"],
                  close_up=close, close_up_view="side", close_up_title="close-up: the heel at the belt")
    return {"thread.png": lambda: keep_close_up(scene)}


# -- the belt --------------------------------------------------------------------------------------
def belt_regions(summ: dict, thread: np.ndarray, trace_lab: np.ndarray, contact: dict) -> tuple[list, list]:
    """The whole view's region and the contact close-up's region of a belt scene (lab frame).

    The whole view holds the hanging thread and 1.6 H of the trace downstream of the
    contact; the close-up holds the contact's orbit over the last period and three coil
    radii of trace downstream of it, up to a height that gives it a square-ish frame.
    """
    H = float(np.max(thread[:, 2]))
    R = float(summ.get("R_c") or 0.25 * H)
    t = np.asarray(contact["t"], float)
    last = t >= t[-1] - float(summ.get("period") or summ.get("T_c") or 0.0)
    ox, oy = np.asarray(contact["x"], float)[last], np.asarray(contact["y"], float)[last]
    pad = 0.1 * H
    x_end = float(np.max(ox)) + 1.6 * H
    shown = trace_lab[trace_lab[:, 0] <= x_end]
    y_half = max(float(np.max(np.abs(thread[:, 1]))), float(np.max(np.abs(shown[:, 1]))) if len(shown) else 0.0)
    whole = [min(float(np.min(thread[:, 0])), float(np.min(ox))) - pad, x_end, -y_half - pad, y_half + pad,
             0.0, 1.06 * H]
    low = thread[lowest_part(thread, 4 * R)]
    near = trace_lab[trace_lab[:, 0] <= float(np.max(ox)) + 3 * R]
    yc = max(float(np.max(np.abs(oy))), float(np.max(np.abs(near[:, 1]))) if len(near) else 0.0,
             float(np.max(np.abs(low[:, 1]))))
    x0 = min(float(np.min(ox)), float(np.min(low[:, 0]))) - 0.5 * R
    x1 = float(np.max(ox)) + 3 * R
    close = [x0, x1, -yc - 0.5 * R, yc + 0.5 * R, 0.0, 0.7 * (x1 - x0)]
    return whole, close


def _laid_lab(tr: dict, travel: float) -> np.ndarray:
    return np.column_stack([np.asarray(tr["x"], float) + travel, tr["y"], np.zeros(len(tr["x"]))])


def belt(folder: Path) -> dict:
    """``snapshot.png`` and ``laying.gif`` of a time-dependent belt folder."""
    folder = Path(folder)
    summ, th, prof, pts = _thread(folder, "snapshot.csv")
    tr = read_csv(folder / "trace.csv")
    contact = read_csv(folder / "contact.csv")
    # trace.csv is in the belt frame: shifted by how far the belt has moved, into the lab (nozzle) frame
    travel = float(summ.get("belt_travel", 0.0))
    laid = _laid_lab(tr, travel)
    a_laid = float(np.mean(tr["a"])) if "a" in tr else float(prof["a"][-1])
    whole, close = belt_regions(summ, pts, laid, contact)
    T = float(summ.get("simulated_time", float("nan")))
    what = f"{summ['pattern'].replace('_', ' ')}, " if summ.get("pattern") else ""
    scene = Scene(
        f"thread falling onto a moving belt, H={th['H']:.3g} a0={th['a0']:.3g} U0={th['U0']:.3g}, "
        f"V={summ['V']:.4g} [{SPEED}]" + (f" = {summ['V_over_U_c']:.3g} U_c" if summ.get("V_over_U_c") else "")
        + f": {what}t = {T:.4g} [{TIME}]", pts, prof["a"], prof["U"], laid=laid, laid_radius=a_laid, surface="belt",
        view="belt", nozzle_radius=float(prof["a"][0]), box=whole, close_up=close,
        whole_title=f"the whole hanging thread; the trace up to x = {whole[1]:.2g}",
        close_up_title="close-up: the contact region",
        notes=[f"lab frame at the last instant; the belt moves to +x at V = {summ['V']:.4g}; "
               "brown: the trace laid on the belt (all of it: trace.png)"])
    # an older folder has no thread.xdmf: no animation (not a failure)
    return {"snapshot.png": lambda: keep_close_up(scene),
            "laying.gif": lambda: laying(folder) if (folder / "thread.xdmf").is_file() else None}


def read_series(folder: Path, name: str = "thread", steps=None) -> tuple[np.ndarray, list[dict]]:
    """The times of an XDMF time series (meshio's layout) and, for the steps asked, its point data.

    Returns:
        (all times, [{field: array} for each step of ``steps``]); ``position`` is the
        reference line moved by ``displacement`` when the file has no ``position``.
    """
    import h5py
    folder = Path(folder)
    root = ET.parse(folder / f"{name}.xdmf").getroot()
    grids = [g for g in root.iter("Grid") if g.find("Time") is not None]
    times = np.array([float(g.find("Time").get("Value")) for g in grids])
    geo = next(g for g in root.iter("Grid") if g.get("Name") == "mesh").find("Geometry/DataItem")
    out: list[dict] = []
    files: dict = {}

    def read(item) -> np.ndarray:
        name, path = item.text.strip().split(":", 1)
        if name not in files:
            files[name] = h5py.File(folder / name, "r")
        return np.asarray(files[name][path])

    try:
        for k in steps if steps is not None else []:
            d = {a.get("Name"): read(a.find("DataItem")) for a in grids[k].findall("Attribute")}
            if "position" not in d:
                d["position"] = read(geo) + d["displacement"]
            out.append(d)
    finally:
        for f in files.values():
            f.close()
    return times, out


def belt_travel(tr: dict, contact: dict, V: float):
    """How far the belt had moved at time t, from the folder's records: the function t -> travel.

    A point laid by the contact at t_laid is recorded at the contact's lab position minus
    the belt's travel then; so travel(t_laid) = x_contact(t_laid) - x_trace. Beyond the
    records the belt moves at V.
    """
    ev = np.asarray(tr["event"], float) == 0 if "event" in tr else np.ones(len(tr["x"]), bool)
    t_l = np.asarray(tr["t_laid"], float)[ev]
    b = np.interp(t_l, contact["t"], contact["x"]) - np.asarray(tr["x"], float)[ev]
    if t_l.size == 0:
        return lambda t: V * np.asarray(t, float)
    return lambda t: np.where(np.asarray(t) > t_l[-1], b[-1] + V * (np.asarray(t) - t_l[-1]),
                              np.interp(t, t_l, b, left=b[0]))


@dataclass
class Animation:
    """The laying, frame by frame: the hanging thread at each instant over the trace laid so far.

    Attributes:
        title: the first line at the top of each frame (the second is the time).
        caption: the lines at the bottom of each frame.
        times: (k,) the frames' times (from the start of the run's records).
        threads, radii, colours: per frame, the thread's centreline (lab frame), radius and U.
        trace: (m, 2) the laid thread in the belt frame; trace_t: (m,) when each point was laid.
        travel: (k,) how far the belt had moved at each frame.
        laid_radius: the laid thread's radius.
        box: the region shown (fixed; the camera does not move).
        clim, log_scale: the colour range (the same on every frame).
    """

    title: str
    caption: list[str]
    times: np.ndarray
    threads: list
    radii: list
    colours: list
    trace: np.ndarray
    trace_t: np.ndarray
    travel: np.ndarray
    laid_radius: float
    box: list[float]
    clim: tuple[float, float]
    log_scale: bool = False
    nozzle_radius: float | None = None
    T_c: float | None = None
    view: str = "belt"
    fps: float = 10.0
    height_px: int = 420

    def scene(self, j: int) -> Scene:
        """Frame ``j``: the thread then, over the trace laid until then, moved by the belt's travel."""
        done = self.trace_t <= self.times[j] + 1e-12
        laid = np.column_stack([self.trace[done, 0] + self.travel[j], self.trace[done, 1], np.zeros(int(done.sum()))])
        return Scene(self.title, self.threads[j], self.radii[j], self.colours[j], laid=laid if len(laid) > 1 else None,
                     laid_radius=self.laid_radius, surface="belt", view=self.view, nozzle_radius=self.nozzle_radius,
                     box=self.box)

    def label(self, j: int) -> str:
        """The title and the time of frame ``j`` (two lines)."""
        t = float(self.times[j])
        return f"{self.title}\nt = {t:.1f}" + (f" = {t / self.T_c:.1f} T_c" if self.T_c else "")


def frame_steps(times: np.ndarray, span: float, most: int = 48) -> np.ndarray:
    """Indices of the snapshots in the last ``span`` of ``times``, evenly thinned to at most ``most``.

    The start of the span is left out: over a period, the frame at the start is the one at the end.
    """
    sel = np.nonzero(times > times[-1] - span + 1e-9)[0]
    stride = max(1, math.ceil(len(sel) / most))
    return sel[::-1][::stride][::-1]


def animation_span(T_c: float | None, period: float | None, total: float, least: float = 3.0) -> float:
    """How much of the end of a run the animation shows.

    A whole number of pattern periods (so that the GIF loops without a jump), at least
    ``least`` coiling periods; 4 T_c when the run is not periodic; never more than the run.
    """
    if period and period > 0 and T_c:
        return min(total, math.ceil(least * T_c / period - 1e-9) * period)
    return min(total, 4 * T_c) if T_c else total


def laying(folder: Path, most: int = 48) -> Animation:
    """The ``laying.gif`` animation of a belt folder: the end of the run (:func:`animation_span`).

    The snapshots of ``thread.xdmf`` are at t - t0 (their first one is the run's start);
    the trace laid up to each one is moved into the lab frame by the belt's travel then.
    """
    folder = Path(folder)
    summ, th, prof, pts = _thread(folder, "snapshot.csv")
    tr = read_csv(folder / "trace.csv")
    contact = read_csv(folder / "contact.csv")
    times, _ = read_series(folder)
    times = times - times[0]
    T_c = float(summ.get("T_c") or 0.0) or None
    span = animation_span(T_c, summ.get("period") if summ.get("periodic", True) else None, float(times[-1]))
    steps = frame_steps(times, span, most)
    _, data = read_series(folder, steps=steps)
    threads = [d["position"] for d in data]
    move = belt_travel(tr, contact, float(summ["V"]))
    t_f = times[steps]
    trace = np.column_stack([tr["x"], tr["y"]]).astype(float)
    travel_end = float(summ.get("belt_travel", move(times[-1])))
    whole, _ = belt_regions(summ, np.vstack(threads + [pts]), _laid_lab(tr, travel_end), contact)
    us = np.concatenate([d["U"] for d in data])
    lo, hi = float(np.min(us)), float(np.max(us))
    return Animation(
        f"laying on the belt, H={th['H']:.3g}, V={summ['V']:.4g} [{SPEED}]"
        + (f" = {summ['V_over_U_c']:.3g} U_c" if summ.get("V_over_U_c") else ""),
        ["lab frame; the belt moves to +x; brown: the trace laid so far; grey: the nozzle",
         f"colour: U [{SPEED}]; lengths in {LEN}, t in {TIME}"],
        t_f, threads, [d["a"] for d in data], [d["U"] for d in data], trace, np.asarray(tr["t_laid"], float),
        np.asarray(move(t_f), float), float(np.mean(tr["a"])) if "a" in tr else float(prof["a"][-1]), whole,
        (lo, hi), bool(lo > 0 and hi > 30 * lo), nozzle_radius=float(prof["a"][0]), T_c=T_c)


def path(folder: Path) -> dict:
    """``laying3d.gif`` of a ``path --model rod`` folder (:mod:`postprocess.path_scenes`)."""
    from postprocess.path_scenes import path_scenes
    return path_scenes(folder)


BUILDERS = {"steady_coiling": steady_coiling, "dragged_thread": dragged_thread, "belt": belt, "path": path}
