"""The 3D animation of a ``path --model rod`` folder: the hanging thread as the nozzle follows the path.

``laying3d.gif`` (drawn by :mod:`postprocess.render` in its child process, as ``belt``'s
``laying.gif``): the FE rod's hanging thread at the snapshots of ``thread.xdmf`` +
``thread.h5`` (written by :func:`solver.rod.scenes.belt_io.write_thread_series`: the
nozzle frame, rod units) over the thread laid on the substrate so far (``trace.csv``: the
substrate frame, mm), seen by one camera that moves with the nozzle: the substrate slides
under it, and the laid thread with it. Lengths in mm (``summary.json``'s ``rod`` entry
gives the scales and the simulation time of the path's time 0). A folder of the GM (no
``thread.xdmf``) has no such animation.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from postprocess.figures import load
from postprocess.scenes import Animation, Scene, read_series

#: the trace points drawn at most (the laid tube is rebuilt on every frame)
MOST_TRACE = 20_000


@dataclass
class PathAnimation(Animation):
    """An :class:`~postprocess.scenes.Animation` whose substrate moves in the plane: ``travel`` is (k, 2)."""

    def scene(self, j: int) -> Scene:
        """Frame ``j``: the thread then, over the trace laid until then, in the nozzle's frame."""
        done = self.trace_t <= self.times[j] + 1e-12
        xy = self.trace[done] + self.travel[j]
        laid = np.column_stack([xy, np.zeros(len(xy))])
        return Scene(self.title, self.threads[j], self.radii[j], self.colours[j], laid=laid if len(laid) > 1 else None,
                     laid_radius=self.laid_radius, surface="belt", view=self.view, nozzle_radius=self.nozzle_radius,
                     box=self.box, unit="mm")

    def label(self, j: int) -> str:
        """The title and the time of frame ``j`` (seconds, and coiling periods)."""
        t = float(self.times[j])
        return f"{self.title}\nt = {t:.2f} s" + (f" = {t / self.T_c:.1f} T_c" if self.T_c else "")


def laying_3d(folder: Path, most: int = 48) -> PathAnimation:
    """The animation of a rod folder: up to ``most`` frames (and ``--frames``) evenly over the whole path."""
    folder = Path(folder)
    folder, summ, tr, pa = load(folder, "trace.csv", "path.csv")
    rod = summ["rod"]
    mm = 1e3 * float(rod["length_scale_m"])
    t_scale, t_off = float(rod["time_scale_s"]), float(rod["t_offset"])
    times, _ = read_series(folder)
    t_s = (times - t_off) * t_scale
    n = min(most, int(summ.get("params", {}).get("frames", most)), len(times))
    steps = np.unique(np.linspace(0, len(times) - 1, n).round().astype(int))
    _, data = read_series(folder, steps=steps)
    threads = [mm * d["position"] for d in data]
    radii = [mm * d["a"] for d in data]
    speed = 1e3 * float(rod["speed_scale_m_s"])
    colours = [speed * d["U"] for d in data]
    t_f = t_s[steps]
    # the nozzle at each frame (path.csv: the nozzle at the trace's times) and the trace, thinned
    noz = np.column_stack([np.interp(t_f, pa["t_s"], pa["x_mm"]), np.interp(t_f, pa["t_s"], pa["y_mm"])])
    keep = np.unique(np.linspace(0, tr["t_s"].size - 1, min(MOST_TRACE, tr["t_s"].size)).astype(int))
    trace = np.column_stack([tr["x_mm"][keep], tr["y_mm"][keep]]).astype(float)
    H = float(np.max([th[:, 2].max() for th in threads]))
    reach = max(float(np.max([np.hypot(th[:, 0], th[:, 1]).max() for th in threads])), 1e-9)
    half = max(0.9 * H, 2.5 * reach)
    box = [-half, half, -half, half, 0.0, 1.06 * H]
    us = np.concatenate(colours)
    lo, hi = float(np.min(us)), float(np.max(us))
    R = 1e3 * float(summ["R_c_si"])
    T_c = float(rod.get("T_c_si") or 0.0) or None
    return PathAnimation(
        f"the FE rod along the path: U_c = {1e3 * summ['U_c_si']:.4g} mm/s, R_c = {R:.3g} mm",
        ["the nozzle's frame: the substrate slides under the fixed nozzle (grey) as the nozzle follows the path; "
         "brown: the thread laid so far", "colour: U [mm/s]; lengths in mm"],
        t_f, threads, radii, colours, trace, np.asarray(tr["t_s"], float)[keep], -noz,
        float(np.mean(tr["a_mm"])) if "a_mm" in tr else float(radii[0][-1]), box, (lo, hi),
        bool(lo > 0 and hi > 30 * lo), nozzle_radius=float(radii[0][0]), T_c=T_c, view="belt")


def path_scenes(folder: Path) -> dict:
    """``laying3d.gif`` of a path folder: only when the folder has the rod's thread.xdmf."""
    folder = Path(folder)
    return {"laying3d.gif": lambda: laying_3d(folder) if (folder / "thread.xdmf").is_file() else None}
