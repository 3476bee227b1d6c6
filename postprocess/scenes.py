"""3D scenes made from results folders: a hanging thread, and the thread laid on the plane z = 0.

A :class:`Scene` is plain data (numpy arrays and labels); :mod:`postprocess.render` draws
it with pyvista in a child process. Builders, one per case that has 3D pictures, read
the folder's files and return ``{png name: Scene}``:

* ``steady_coiling``: ``thread.png`` (the whole thread, with the coil laid on the plate:
  the circle of radius R_c that the contact point traces) and ``coil.png`` (its lowest
  part, up to four coil radii, which fills the frame); from ``profile.csv`` and
  ``summary.json`` (``a_contact``, params);
* ``dragged_thread``: ``thread.png`` (the catenary and the thread laid along the belt,
  +x from the contact); from ``profile.csv`` and ``summary.json`` (``V``);
* ``belt``: ``snapshot.png`` (the hanging thread at the last instant and the trace laid
  so far); from ``snapshot.csv`` (columns s, x, y, z, a, U: the hanging thread, nozzle
  frame) and ``trace.csv`` (columns x, y and optionally a: the laid thread at the last
  instant, in the same frame) and ``summary.json`` (``V``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from postprocess.figures import LEN, SPEED, load, thread_inputs
from solver.framework.results import read_csv


@dataclass
class Scene:
    """What a 3D picture shows (lengths in units of (nu^2/g)^(1/3)).

    Attributes:
        title: the picture's title.
        thread: (n, 3) centreline of the hanging thread.
        radius: (n,) its radius a(s).
        colour: (n,) the quantity shown in colour along it.
        colour_title: that quantity with its unit (the colour bar's title).
        laid: (m, 3) centreline of the thread lying on the plane z = 0, or None.
        laid_radius: the laid thread's radius.
        surface: what the plane is ("plate" or "belt"), for the notes.
        notes: lines written in the picture's corner (the frame, the belt speed...).
        view: "oblique" (from above at an angle, for coils) or "side" (along -y, for
            catenaries in the x-z plane).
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


def _thread(folder: Path, name: str = "profile.csv"):
    """The summary, the thread's inputs, the profile table and its centreline points."""
    _, summ, prof = load(folder, name)
    return summ, thread_inputs(summ), prof, np.column_stack([prof["x"], prof["y"], prof["z"]])


def lowest_part(points: np.ndarray, z_top: float) -> slice:
    """The last stretch of the thread (ending at the contact) that stays below ``z_top``."""
    above = np.nonzero(points[:, 2] > z_top)[0]
    return slice(int(above[-1]) + 1 if above.size else 0, None)


def steady_coiling(folder: Path) -> dict[str, Scene]:
    """``thread.png`` and ``coil.png`` of a steady-coiling folder."""
    summ, th, prof, pts = _thread(folder)
    R = float(np.hypot(pts[-1, 0], pts[-1, 1]))
    t = np.linspace(0.0, 2 * np.pi, 121)
    circle = np.column_stack([R * np.cos(t), R * np.sin(t), np.zeros_like(t)])
    notes = ["rotating frame at Omega_c: the shape is steady, the fluid flows along it",
             f"brown: the coil laid on the plate (circle of radius R_c = {summ['R_c']:.4g})"]
    full = Scene(f"steady coiling H={th['H']:.3g} a0={th['a0']:.3g} U0={th['U0']:.3g}: "
                 f"U_c={summ['U_c']:.4g} [{SPEED}]", pts, prof["a"], prof["U"], laid=circle,
                 laid_radius=float(summ["a_contact"]), notes=notes)
    low = lowest_part(pts, 4.0 * float(np.max(np.hypot(pts[:, 0], pts[:, 1]))))
    coil = Scene(f"coil close-up: R_c={summ['R_c']:.4g} [{LEN}], Omega_c={summ['Omega_c']:.4g}",
                 pts[low], prof["a"][low], prof["U"][low], laid=circle, laid_radius=float(summ["a_contact"]),
                 notes=notes)
    return {"thread.png": full, "coil.png": coil}


def dragged_thread(folder: Path) -> dict[str, Scene]:
    """``thread.png`` of a dragged-thread folder."""
    summ, th, prof, pts = _thread(folder)
    reach = max(np.ptp(pts[:, 0]), np.ptp(pts[:, 2]))
    laid = np.array([pts[-1], pts[-1] + [0.35 * reach, 0.0, 0.0]])
    return {"thread.png": Scene(
        f"dragged thread H={th['H']:.3g} V={summ['V']:.4g} [{SPEED}]: x_c={summ['contact_x']:.4g}, "
        f"L={summ['L']:.4g}", pts, prof["a"], prof["U"], laid=laid, laid_radius=float(prof["a"][-1]),
        surface="belt", view="side",
        notes=[f"lab frame; the belt moves to +x at V = {summ['V']:.4g}", "brown: the thread laid on the belt"])}


def belt(folder: Path) -> dict[str, Scene]:
    """``snapshot.png`` of a time-dependent belt folder: the thread now and the trace laid so far."""
    summ, th, prof, pts = _thread(folder, "snapshot.csv")
    tr = read_csv(Path(folder) / "trace.csv")
    # trace.csv is in the belt frame: shifted by how far the belt has moved, into the nozzle frame
    travel = float(summ.get("belt_travel", 0.0))
    laid = np.column_stack([tr["x"] + travel, tr["y"], np.zeros_like(tr["x"])])
    a_laid = float(np.mean(tr["a"])) if "a" in tr else float(prof["a"][-1])
    return {"snapshot.png": Scene(
        f"thread on a moving belt, H={th['H']:.3g} V={summ['V']:.4g} [{SPEED}]: last instant",
        pts, prof["a"], prof["U"], laid=laid, laid_radius=a_laid, surface="belt",
        notes=[f"nozzle frame; the belt moves to +x at V = {summ['V']:.4g}", "brown: the trace laid on the belt"])}


BUILDERS = {"steady_coiling": steady_coiling, "dragged_thread": dragged_thread, "belt": belt}
