"""3D scenes made from results folders: a hanging thread, and the thread laid on the plane z = 0.

A :class:`Scene` is plain data (numpy arrays, regions and labels); :mod:`postprocess.render`
draws it with pyvista in a child process: the whole thread and, when the contact is much
smaller than the whole, a close-up of the contact region beside it. Builders, one per case that has 3D
pictures, read the folder's files and return ``{picture name: function making its Scene}``
(made only when that picture is drawn, so that one picture's missing input does not cost
the others; None when the folder lacks the optional input of that picture):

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
  for the close-up) and ``summary.json``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from postprocess.figures import SPEED, TIME, load, thread_inputs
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
        view: the whole view's camera (:data:`postprocess.render.VIEWS`): "oblique" (from
            above at an angle, for coils), "side" (along +y, for catenaries in the x-z
            plane), "belt" (in perspective from the front, the belt running to the right).
        nozzle_radius: the nozzle, drawn as a short cylinder above ``thread[0]``; None: not drawn.
        whole_title, close_up_title: the panels' titles.
        box: the region (x0, x1, y0, y1, z0, z1) of the whole view, what lies outside is cut
            off; None: all of it, with a margin.
        close_up: the region of the close-up of the contact, drawn beside the whole; None: none.
        close_up_view: the close-up's camera.
        close_up_only: draw the close-up alone.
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
    """``snapshot.png`` of a time-dependent belt folder."""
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
    return {"snapshot.png": lambda: keep_close_up(scene)}


BUILDERS = {"steady_coiling": steady_coiling, "dragged_thread": dragged_thread, "belt": belt}
