"""Off-screen 3D pictures with pyvista, drawn in a child process so that a crash loses nothing.

VTK needs an OpenGL context even off screen (EGL or OSMesa). On a machine without one it
can die inside the render with a segmentation fault, which no Python handler catches
(and which PETSc turns into an MPI abort). The pictures are therefore drawn by a child,
``python -m postprocess.render FOLDER --case NAME PNG...``, from the files already written
in the folder; :func:`render_in_child` runs it with a time limit and turns any failure into
a warning ("thread.png not rendered: <reason>").

The environment variable ``THREADS_RENDER_COMMAND`` replaces the child's command
``<python> -m postprocess.render`` (for example ``xvfb-run -a python3 -m postprocess.render``
on a machine with an X server but no off-screen OpenGL); the folder, case and picture
names are appended to it.

A scene (:class:`postprocess.scenes.Scene`) is drawn as a tube of radius a(s) coloured by
a quantity with its colour bar, the laid thread as a brown tube on a plate or belt sized
to the thread, and labelled bounds (axes with units). When the true radius would be
thinner than a few pixels the tube is thickened by a round factor, and the picture says so.
"""
from __future__ import annotations

import argparse
import logging
import os
import re
import shlex
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np

from postprocess.figures import LEN, round_125

#: Seconds a child may take for one folder's 3D pictures before it is stopped.
TIMEOUT_S = 180.0
#: stderr lines of a render child that are noise, not a reason: VTK first tries an X
#: display and says so on every headless run before it falls back to EGL or OSMesa.
NOISE = (re.compile(r"bad X server connection"),)
_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")
_VTK_LOG = re.compile(r"^\S+ \S+ \(\s*[\d.]+s\) \[[^\]]*\]\s*\S+\s+(?:WARN|ERR|INFO)\|\s*")
_ROOT = Path(__file__).resolve().parents[1]
log = logging.getLogger(__name__)


def exaggeration(scene, visible: float = 0.004) -> float:
    """A round factor (1 if none is needed) that brings the median tube radius near ``visible`` times the scene size."""
    pts = scene.thread if scene.laid is None else np.vstack([scene.thread, scene.laid])
    size = float(np.max(np.ptp(pts, axis=0)))
    need = visible * size / max(float(np.median(scene.radius)), 1e-300)
    return 1.0 if need < 2.0 else round_125(need, up=False)


def _polyline(points):
    """One polyline cell through ``points`` (one cell per segment would draw seams in the tube)."""
    import pyvista as pv
    poly = pv.PolyData(np.asarray(points, float))
    poly.lines = np.r_[len(points), np.arange(len(points))]
    return poly


def _ticks(lo: float, hi: float) -> tuple[float, float, int]:
    """Bounds widened to round values, and how many labels (at most 7) put one at each round step."""
    step = round_125(max(hi - lo, 1e-12) / 6, up=False)
    while True:
        a, b = step * np.floor(lo / step + 1e-9), step * np.ceil(hi / step - 1e-9)
        if round((b - a) / step) <= 6:
            return float(a), float(b), int(round((b - a) / step)) + 1
        step = round_125(1.01 * step)


def _box(scene, k: float):
    """The plate or belt, sized to the thread's footprint, and the labelled bounds around the scene.

    Returns:
        (plane mesh, bounds [x0, x1, y0, y1, z0, z1] at round values, labels per axis).
    """
    import pyvista as pv
    pts = scene.thread if scene.laid is None else np.vstack([scene.thread, scene.laid])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = 0.15 * max(float(np.max(hi[:2] - lo[:2])), 0.25 * float(hi[2] - lo[2]))
    axes = [_ticks(lo[j] - pad, hi[j] + pad) for j in range(2)] + [_ticks(0.0, float(hi[2]))]
    (x0, x1, _), (y0, y1, _) = axes[:2]
    z = -k * (scene.laid_radius if scene.laid is not None else float(scene.radius[-1]))
    plane = pv.Plane(center=(0.5 * (x0 + x1), 0.5 * (y0 + y1), z), direction=(0, 0, 1),
                     i_size=x1 - x0, j_size=y1 - y0)
    return plane, [v for a in axes for v in a[:2]], [a[2] for a in axes]


def render_scene(scene, path: Path, window=None) -> Path:
    """Draw ``scene`` off screen into ``path`` (written through a temporary file)."""
    os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")
    import pyvista as pv
    pv.OFF_SCREEN = True
    k = exaggeration(scene)
    side = scene.view == "side"
    line = _polyline(scene.thread)
    line["tube radius"] = k * np.asarray(scene.radius, float)
    line[scene.colour_title] = np.asarray(scene.colour, float)
    tube = line.tube(scalars="tube radius", absolute=True, n_sides=24)
    ext = np.ptp(scene.thread, axis=0)
    tall = ext[2] > 1.5 * max(ext[0], ext[1])
    window = window or ((850, 1000) if tall else (1300, 760))
    pl = pv.Plotter(off_screen=True, window_size=window)
    pl.set_background("white")
    plate, bounds, labels = _box(scene, k)
    pl.add_mesh(plate, color="wheat", opacity=0.7)
    c = np.asarray(scene.colour, float)
    # a colour that spans decades (the speed on a fast belt) is shown on a log scale
    log_c = bool(np.min(c) > 0 and np.max(c) > 30 * np.min(c))
    bar = dict(title=scene.colour_title + ("\n(log scale)" if log_c else ""), vertical=True, position_x=0.87,
               position_y=0.3, height=0.45, width=0.045, title_font_size=14, label_font_size=13, fmt="%.3g",
               color="black")
    pl.add_mesh(tube, scalars=scene.colour_title, cmap="viridis", smooth_shading=True, log_scale=log_c,
                scalar_bar_args=bar)
    if scene.laid is not None:
        laid = _polyline(scene.laid).tube(radius=k * scene.laid_radius, n_sides=16)
        pl.add_mesh(laid, color="sienna", smooth_shading=True)
    pl.show_bounds(bounds=bounds, xtitle=f"x [{LEN}]", ytitle=f"y [{LEN}]", ztitle=f"z [{LEN}]",
                   location="front" if side else "outer", ticks="outside", font_size=11, fmt="%.3g",
                   color="black", n_xlabels=labels[0], n_ylabels=labels[1], n_zlabels=labels[2],
                   show_yaxis=not side)        # seen edge-on from the side, the y axis is unreadable
    notes = list(scene.notes) + ([f"tube radius drawn x{k:g} (true radius too thin to see)"] if k != 1 else [])
    pl.add_text(scene.title, position="upper_left", font_size=10, color="black")
    pl.add_text("\n".join(notes), position="lower_left", font_size=8, color="black")
    pl.view_xz()
    pl.camera.elevation, pl.camera.azimuth = (12, -18) if side else (28, 35)
    if side:
        pl.enable_parallel_projection()      # a uniform scale: the axes read like a ruler
    pl.reset_camera(bounds=bounds)
    pl.camera.zoom(0.95 if tall else 1.15)
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")
    try:
        pl.screenshot(str(tmp))
        os.replace(tmp, path)
    finally:
        pl.close()
        if tmp.exists():
            tmp.unlink()
    return path


def main(argv: list[str] | None = None) -> int:
    """The render child: draw the named 3D pictures of a results folder (exit 0 when all are drawn)."""
    from postprocess.scenes import BUILDERS
    ap = argparse.ArgumentParser(prog="python -m postprocess.render",
                                 description="Draw the 3D pictures of a results folder (off screen).")
    ap.add_argument("folder", type=Path)
    ap.add_argument("--case", required=True, choices=sorted(BUILDERS))
    ap.add_argument("pictures", nargs="+", help="PNG names, e.g. thread.png")
    ns = ap.parse_args(argv)
    scenes = BUILDERS[ns.case](ns.folder)
    unknown = [p for p in ns.pictures if p not in scenes]
    if unknown:
        ap.error(f"case {ns.case} has no 3D picture {unknown[0]} (it has {', '.join(scenes)})")
    for name in ns.pictures:
        render_scene(scenes[name], ns.folder / name)
        print(f"rendered {name}", flush=True)
    return 0


def _command() -> list[str]:
    env = os.environ.get("THREADS_RENDER_COMMAND", "").strip()
    return shlex.split(env) if env else [sys.executable, "-m", "postprocess.render"]


def _reason(returncode: int | None, stderr: str) -> str:
    """Why the child failed, in one line: its signal or status, and its last informative messages."""
    msgs = []
    for raw in stderr.splitlines():
        line = _VTK_LOG.sub("", _ANSI.sub("", raw)).strip()
        if line and not any(n.search(line) for n in NOISE) and line not in msgs:
            msgs.append(line)
    if returncode is None:
        head = "the renderer did not finish"
    elif returncode < 0:
        try:
            head = f"the renderer was killed by {signal.Signals(-returncode).name}"
        except ValueError:
            head = f"the renderer was killed by signal {-returncode}"
    else:
        head = f"the renderer exited with status {returncode}"
    tail = " | ".join(m[:200] for m in msgs[-2:])
    return f"{head}: {tail}" if tail else head


def render_in_child(folder: Path, case: str, pictures: list[str], timeout: float = TIMEOUT_S
                    ) -> tuple[list[str], list[str]]:
    """Draw ``pictures`` of ``folder`` in a child process.

    Returns:
        (pictures drawn, warnings): one warning "<name> not rendered: <reason>" for each
        picture the child did not report as drawn (it crashed, timed out, failed to start
        or raised).
    """
    if not pictures:
        return [], []
    env = dict(os.environ, PYVISTA_OFF_SCREEN="true")
    env["PYTHONPATH"] = os.pathsep.join([str(_ROOT)] + [p for p in [env.get("PYTHONPATH", "")] if p])
    cmd = _command() + [str(folder), "--case", case, *pictures]
    try:
        cp = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env,
                            stdin=subprocess.DEVNULL, check=False)
        out, reason = cp.stdout, (None if cp.returncode == 0 else _reason(cp.returncode, cp.stderr))
        if cp.returncode == 0 and cp.stderr.strip():
            log.debug("render child's stderr: %s", _ANSI.sub("", cp.stderr).strip())
    except subprocess.TimeoutExpired as e:
        out = e.stdout.decode(errors="replace") if isinstance(e.stdout, bytes) else (e.stdout or "")
        reason = f"the renderer took more than {timeout:g} s and was stopped"
    except OSError as e:
        out, reason = "", f"the renderer could not start ({' '.join(cmd[:3])}): {e}"
    drawn = [p for p in pictures if f"rendered {p}" in out.splitlines()]
    missing = [p for p in pictures if p not in drawn]
    if missing and reason is None:
        reason = "the renderer did not report it"
    return drawn, [f"{p} not rendered: {reason}" for p in missing]


if __name__ == "__main__":
    sys.exit(main())
