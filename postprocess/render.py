"""Off-screen 3D pictures with pyvista, drawn in a child process so that a crash loses nothing.

VTK needs an OpenGL context even off screen (EGL or OSMesa). On a machine without one it
can die inside the render with a segmentation fault, which no Python handler catches
(and which PETSc turns into an MPI abort). The pictures are therefore drawn by a child,
``python -m postprocess.render FOLDER --case NAME PICTURE...``, from the files already
written in the folder; :func:`render_in_child` runs it with a time limit and turns any
failure into a warning ("thread.png not rendered: <reason>").

The environment variable ``THREADS_RENDER_COMMAND`` replaces the child's command
``<python> -m postprocess.render`` (for example ``xvfb-run -a python3 -m postprocess.render``
on a machine with an X server but no off-screen OpenGL); the folder, case and picture
names are appended to it.

A scene (:class:`postprocess.scenes.Scene`) is drawn at true aspect ratio (the same scale
on the three axes) as a tube of radius a(s) coloured by a quantity, the laid thread as a
brown tube on a light plate or belt, the nozzle as a short grey cylinder, and labelled
axes. Each panel is framed so that its content fills it. When the scene has a close-up
region (the contact, much smaller than the whole thread) it is drawn as a second panel
beside the whole. The panels are rendered by VTK without text; matplotlib lays them out
with the titles, one colour bar and the caption (:func:`compose`). The number of labels
on each axis is chosen from its length on the screen, so that labels never overlap; an
axis seen end-on is not labelled. When the true radius would be thinner than a few pixels
the tube is thickened by a round factor, and the caption says so.

An animation (:class:`postprocess.scenes.Animation`) is drawn frame by frame with one
fixed camera (the nozzle's frame) and written as a GIF with Pillow (:func:`render_animation`).
"""
from __future__ import annotations

import argparse
import functools
import logging
import math
import os
import re
import shlex
import signal
import subprocess
import sys
import textwrap
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from postprocess.figures import LEN, round_125
from postprocess.view import (
    DPI,
    PANEL_PX,
    STACKED_PX,
    TITLE_PT,
    Axes,
    Camera,
    Label,
    aim,
    corners,
    frame,
    screen_aspect,
)

#: Seconds a child may take for one folder's 3D pictures before it is stopped.
TIMEOUT_S = 180.0
#: stderr lines of a render child that are noise, not a reason: VTK first tries an X
#: display and says so on every headless run before it falls back to EGL or OSMesa.
NOISE = (re.compile(r"bad X server connection"),)
_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")
_VTK_LOG = re.compile(r"^\S+ \S+ \(\s*[\d.]+s\) \[[^\]]*\]\s*\S+\s+(?:WARN|ERR|INFO)\|\s*")
_ROOT = Path(__file__).resolve().parents[1]
log = logging.getLogger(__name__)

#: The colours of the plate or belt, the laid thread, the nozzle and the axes.
PLANE = {"plate": "#ece3cf", "belt": "#e1e1dc"}
LAID = "sienna"
NOZZLE = "#6b6b6b"
AXES = "#333333"


def exaggeration(radius, size: float, visible: float = 0.004) -> float:
    """A round factor (1 if none is needed) that brings the median tube radius near ``visible`` times ``size``."""
    need = visible * size / max(float(np.median(radius)), 1e-300)
    return 1.0 if need < 2.0 else round_125(need, up=False)


def _polyline(points):
    """One polyline cell through ``points`` (one cell per segment would draw seams in the tube)."""
    import pyvista as pv
    return pv.PolyData(np.asarray(points, float), lines=np.r_[len(points), np.arange(len(points))])


# -- the camera, computed here (not by VTK) so that a panel can be sized and labelled before it is drawn --

# -- one panel ----------------------------------------------------------------------------------------
@dataclass
class Panel:
    """What one panel shows: its region, camera, tube factor, size in pixels and axes."""

    box: list[float]
    cam: Camera
    k: float
    size: tuple[int, int]
    axes: Axes


def plan_panel(scene, region, view: str, height_px: int | None = PANEL_PX, width_px: int | None = None) -> Panel:
    """A camera from ``view`` that fills a panel with ``region`` (x0, x1, y0, y1, z0, z1), and its axes.

    The panel's width follows the region's shape on the screen (between 0.5 and 1.8 times
    its height); given ``width_px`` and no height, the height follows it (a third to 0.8
    of the width). The axes' floor is lowered to the plane's surface (below z = 0 by the
    laid thread's radius).
    """
    box = [float(v) for v in region]
    cam = aim(view, box)
    aspect = 1.08 * screen_aspect(cam, corners(box))
    if width_px is None:
        size = (int(round(height_px * float(np.clip(aspect, 0.5, 1.8)) / 2)) * 2, int(height_px))
    elif height_px is None:
        size = (int(width_px), int(round(width_px / float(np.clip(aspect, 1.25, 3.0)))))
    else:
        size = (int(width_px), int(height_px))
    k = exaggeration(scene.radius, float(np.max(np.ptp(np.asarray(box).reshape(3, 2), axis=1))))
    # the floor of the axes is the plane's surface, on which the laid thread (of radius k a) lies
    box[4] = min(box[4], -k * (scene.laid_radius if scene.laid is not None else float(scene.radius[-1])))
    axes = frame(cam, box, size, unit=getattr(scene, "unit", LEN))
    return Panel(box, cam, k, size, axes)


def _inside(mesh, box):
    b = np.asarray(box, float).reshape(3, 2)
    inside = np.all((mesh.points >= b[:, 0] - 1e-12) & (mesh.points <= b[:, 1] + 1e-12), axis=1)
    if inside.all():
        return mesh
    if not inside.any():
        return None
    out = mesh.clip_box(list(b.ravel()), invert=False)
    return out if out.n_points else None


def thread_tube(points, radius, colour, title: str, k: float, box=None, sides: int = 28):
    """The thread as a tube of radius k a(s) carrying ``colour`` (the part inside ``box``), or None."""
    pts = np.asarray(points, float)
    radius, colour = np.asarray(radius, float), np.asarray(colour, float)
    if box is not None:                 # the stretch ending at the contact that lies below the box's top
        b = np.asarray(box, float).reshape(3, 2)
        out = np.nonzero(pts[:, 2] > b[2, 1])[0]
        start = int(out[-1]) if out.size else 0
        if len(pts) - start < 2:
            return None
        pts, radius, colour = pts[start:].copy(), radius[start:], colour[start:]
        if out.size:                    # end the tube at the top of the box, not one node above it
            z0, z1 = pts[0, 2], pts[1, 2]
            pts[0] = pts[0] + (z0 - b[2, 1]) / max(z0 - z1, 1e-300) * (pts[1] - pts[0])
    line = _polyline(pts)
    line["tube radius"] = k * radius
    line[title] = colour
    tube = line.tube(scalars="tube radius", absolute=True, n_sides=sides, capping=True)
    if box is None:
        return tube
    b = np.asarray(box, float).reshape(3, 2)
    b[:2] += np.array([-1.0, 1.0]) * 1e-9
    b[2] = [-1e9, 1e9]
    return _inside(tube, b)


def clip_polyline(points, box) -> list[np.ndarray]:
    """The stretches of the polyline ``points`` inside the sides (x, y) of ``box``, cut where they cross them."""
    pts = np.asarray(points, float)
    if len(pts) < 2:
        return []
    b = np.asarray(box, float).reshape(3, 2)[:2]
    p, d = pts[:-1], np.diff(pts, axis=0)
    t0, t1 = np.zeros(len(d)), np.ones(len(d))
    for j in range(2):                       # Liang-Barsky: the part of each segment inside the slab of axis j
        flat = np.abs(d[:, j]) < 1e-300
        with np.errstate(divide="ignore", invalid="ignore"):
            ta, tb = (b[j, 0] - p[:, j]) / d[:, j], (b[j, 1] - p[:, j]) / d[:, j]
        t0 = np.where(flat, np.where((p[:, j] >= b[j, 0]) & (p[:, j] <= b[j, 1]), t0, 2.0),
                      np.maximum(t0, np.minimum(ta, tb)))
        t1 = np.where(flat, t1, np.minimum(t1, np.maximum(ta, tb)))
    keep = t0 <= t1
    runs = []
    # a run: consecutive kept segments, each leaving where the next one enters (t1 = 1, then t0 = 0)
    joined = keep[:-1] & keep[1:] & (t1[:-1] >= 1.0) & (t0[1:] <= 0.0)
    starts = np.flatnonzero(keep & ~np.r_[False, joined])
    ends = np.flatnonzero(keep & ~np.r_[joined, False])
    for i, j in zip(starts, ends):
        seg = np.vstack([p[i] + t0[i] * d[i], pts[i + 1:j + 1], p[j] + t1[j] * d[j]])
        if np.linalg.norm(seg[-1] - seg[0]) > 0 or len(seg) > 2:
            runs.append(seg)
    return runs


def laid_tube(points, radius: float, k: float, box=None, sides: int = 18):
    """The laid thread as a tube; with ``box``, the stretches inside its sides, each a capped tube (or None)."""
    if points is None or len(points) < 2:
        return None
    runs = [np.asarray(points, float)] if box is None else clip_polyline(points, box)
    tube = None
    for r in runs:
        t = _polyline(r).tube(radius=k * radius, n_sides=sides, capping=True)
        tube = t if tube is None else tube.merge(t)
    return tube


def colour_scale(colour) -> tuple[tuple[float, float], bool]:
    """The colour range of the thread, and whether it is shown on a log scale (it spans decades)."""
    c = np.asarray(colour, float)
    lo, hi = float(np.min(c)), float(np.max(c))
    if hi <= lo:
        hi = lo + max(abs(lo), 1.0) * 1e-6
    return (lo, hi), bool(lo > 0 and hi > 30 * lo)


def draw_panel(pl, scene, panel: Panel, clip: bool, clim, log_c: bool, sides: int = 28) -> None:
    """Draw ``scene`` in the active renderer: plate, thread, laid thread, nozzle, axis lines, camera."""
    import pyvista as pv
    box, k = panel.box, panel.k
    b = np.asarray(box, float).reshape(3, 2)
    quiet = dict(render=False, reset_camera=False)
    z_plane = -k * (scene.laid_radius if scene.laid is not None else float(scene.radius[-1]))
    plane = pv.Plane(center=(b[0].mean(), b[1].mean(), z_plane), direction=(0, 0, 1),
                     i_size=b[0, 1] - b[0, 0], j_size=b[1, 1] - b[1, 0])
    pl.add_mesh(plane, color=PLANE.get(scene.surface, PLANE["plate"]), ambient=0.45, diffuse=0.6, **quiet)
    tube = thread_tube(scene.thread, scene.radius, scene.colour, scene.colour_title, k, box if clip else None,
                       sides=sides)
    if tube is not None:
        pl.add_mesh(tube, scalars=scene.colour_title, cmap="viridis", clim=clim, log_scale=log_c,
                    smooth_shading=True, show_scalar_bar=False, specular=0.3, **quiet)
    laid = laid_tube(scene.laid, scene.laid_radius, k, box, sides=max(12, sides * 2 // 3))
    if laid is not None:
        pl.add_mesh(laid, color=LAID, smooth_shading=True, specular=0.2, **quiet)
    top = np.asarray(scene.thread[0], float)
    if scene.nozzle_radius and top[2] <= b[2, 1] + 1e-9:
        h = 0.045 * float(np.max(b[:, 1] - b[:, 0]))
        nozzle = pv.Cylinder(center=top + [0, 0, 0.5 * h], direction=(0, 0, 1), radius=1.6 * k * scene.nozzle_radius,
                             height=h, resolution=48)
        pl.add_mesh(nozzle, color=NOZZLE, smooth_shading=True, **quiet)
    if panel.axes.segments:
        seg = np.asarray([np.vstack(s) for s in panel.axes.segments], float)
        n = len(seg)
        lines = pv.PolyData(seg.reshape(-1, 3), lines=np.column_stack([np.full(n, 2), 2 * np.arange(n),
                                                                         2 * np.arange(n) + 1]).ravel())
        scale = pl.window_size[0] / panel.size[0]          # a supersampled picture is shrunk afterwards
        pl.add_mesh(lines, color=AXES, line_width=1.5 * scale, lighting=False, **quiet)
    _apply(pl, panel.cam)


def _apply(pl, cam: Camera) -> None:
    c = pl.camera
    c.SetFocalPoint(*cam.focal)
    c.SetPosition(*cam.position)
    c.SetViewUp(*cam.up)
    if cam.distance:
        c.SetParallelProjection(False)
        c.SetViewAngle(math.degrees(2 * math.atan(cam.half)))
    else:
        c.SetParallelProjection(True)
        c.SetParallelScale(cam.half)
    pl.renderer.ResetCameraClippingRange()


def plotter(size, supersample: float = 1.0):
    """An off-screen plotter of ``supersample`` times ``size`` without multisampling (see :func:`shrink`)."""
    import pyvista as pv
    samples = pv.global_theme.multi_samples
    pv.global_theme.multi_samples = 1
    try:
        pl = pv.Plotter(off_screen=True, window_size=[int(round(supersample * size[0])),
                                                      int(round(supersample * size[1]))])
    finally:
        pv.global_theme.multi_samples = samples
    pl.set_background("white")
    return pl


def shrink(pl, size):
    """The plotter's picture (rendered now) at ``size``: drawn larger and shrunk, its edges are smooth.

    On a software OpenGL (no GPU) this costs a fraction of VTK's multisampling or SSAA.
    """
    from PIL import Image
    pl.render()                          # a screenshot alone may repeat the previous frame
    shot = Image.fromarray(np.asarray(pl.screenshot(return_img=True))[..., :3])
    return shot if shot.size == tuple(size) else shot.resize(tuple(size), Image.Resampling.LANCZOS)


def render_panel(scene, panel: Panel, clip: bool, clim, log_c: bool, supersample: float = 2.0) -> np.ndarray:
    """One panel as an RGB image (no text: the labels are written over it)."""
    pl = plotter(panel.size, supersample)
    try:
        draw_panel(pl, scene, panel, clip, clim, log_c)
        return np.asarray(shrink(pl, panel.size))
    finally:
        pl.close()


def whole_region(scene) -> list[float]:
    """The region around the whole thread and what is laid, with a margin, down to the plane."""
    pts = scene.thread if scene.laid is None else np.vstack([scene.thread, scene.laid])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = 0.12 * max(float(np.max(hi[:2] - lo[:2])), 0.2 * float(hi[2] - lo[2]))
    top = float(hi[2]) + (0.06 * float(hi[2] - lo[2]) if scene.nozzle_radius else 0.0)
    return [lo[0] - pad, hi[0] + pad, lo[1] - pad, hi[1] + pad, 0.0, top]


def regions(scene) -> list[tuple[str, list[float], str, bool]]:
    """(title, region, view, clipped) of each panel of ``scene``: the whole (unless close-up only), the close-up."""
    out = []
    if not scene.close_up_only:
        region = list(scene.box) if scene.box is not None else whole_region(scene)
        out.append((scene.whole_title, region, scene.view, scene.box is not None))
    if scene.close_up is not None:
        out.append((scene.close_up_title, list(scene.close_up), scene.close_up_view, True))
    return out


def compose(panels, images, titles, scene, clim, log_c, notes, path: Path, stacked: bool = False) -> Path:
    """Lay the panels out with matplotlib, side by side (or one above the other when ``stacked``).

    Around them: the title, the panels' titles and axis labels, one colour bar and the caption.
    """
    from matplotlib import cm, colors

    from postprocess.figures import pyplot, save
    plt = pyplot()
    gap, bar_w, head = 16, 150, 26
    if stacked:
        cols = max(im.shape[1] for im in images)
        rows = [im.shape[0] for im in images]
        W = cols + bar_w + 16
        body = sum(rows) + head * (len(images) - 1)
    else:
        W = sum(im.shape[1] for im in images) + gap * (len(images) - 1) + bar_w + 16
        body = max(im.shape[0] for im in images)
    per_line = max(40, int((W - 20) / (0.56 * 12 * DPI / 72)))
    title = textwrap.wrap(scene.title, per_line)
    notes = [part for line in notes for part in textwrap.wrap(line, int(per_line * 12 / 9.5))]
    top_px, bottom_px = 44 + 18 * len(title), 18 + 18 * len(notes)
    H = body + top_px + bottom_px
    fig = plt.figure(figsize=(W / DPI, H / DPI), dpi=DPI)
    x, y_top = 10, H - top_px
    for panel, im, t in zip(panels, images, titles):
        h, w = im.shape[:2]
        bottom = y_top - h if stacked else H - top_px - body + (body - h) / 2
        ax = fig.add_axes([x / W, bottom / H, w / W, h / H])
        ax.imshow(im, interpolation="none")
        ax.set_xlim(-0.5, w - 0.5)
        ax.set_ylim(h - 0.5, -0.5)
        ax.set_axis_off()
        ax.set_title(t, fontsize=TITLE_PT, pad=4)
        for lab in panel.axes.labels:
            ax.text(lab.x, lab.y, lab.text, fontsize=lab.size, rotation=lab.rotation, ha="center", va="center",
                    rotation_mode="anchor", color=AXES)
        if stacked:
            y_top -= h + head
        else:
            x += w + gap
    x_bar = (10 + max(im.shape[1] for im in images)) if stacked else x - gap
    cax = fig.add_axes([(x_bar + 30) / W, (bottom_px + 0.22 * body) / H, 20 / W, 0.56 * body / H])
    norm = colors.LogNorm(*clim) if log_c else colors.Normalize(*clim)
    cb = fig.colorbar(cm.ScalarMappable(norm=norm, cmap="viridis"), cax=cax)
    cb.set_label(scene.colour_title + (" (log scale)" if log_c else ""), fontsize=10)
    cb.ax.tick_params(labelsize=9)
    fig.text(10 / W, 1 - 10 / H, "\n".join(title), fontsize=12, va="top", ha="left", linespacing=1.3)
    for j, line in enumerate(notes):
        fig.text(10 / W, (bottom_px - 8 - 18 * j) / H, line, fontsize=9.5, va="top", ha="left")
    return save(fig, path, dpi=DPI, tight=False)


def radius_note(factors) -> str:
    """What the caption says about the tube radius of the panels (their factors)."""
    if all(k == 1 for k in factors):
        return "tubes drawn at the thread's true radius; the same scale on the three axes"
    if len(factors) == 1:
        said = f"x{factors[0]:g}"
    else:
        said = ", ".join(f"x{k:g} in the {'close-up' if j else 'whole view'}" for j, k in enumerate(factors) if k != 1)
    return f"tube radius drawn {said} (the true radius is too thin to see); the same scale on the three axes"


def render_scene(scene, path: Path) -> Path:
    """Draw ``scene`` off screen into ``path`` (written through a temporary file).

    Two panels that are both wide (a long catenary and its flat contact) are stacked one
    above the other at a common width; otherwise they stand side by side at a common height.
    """
    os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")
    import pyvista as pv
    pv.OFF_SCREEN = True
    clim, log_c = colour_scale(scene.colour)
    regs = regions(scene)
    plans = [plan_panel(scene, reg, view) for _, reg, view, _ in regs]
    stacked = len(plans) == 2 and all(p.size[0] > 1.4 * p.size[1] for p in plans)
    if stacked:
        plans = [plan_panel(scene, reg, view, height_px=None, width_px=STACKED_PX) for _, reg, view, _ in regs]
    images = [render_panel(scene, p, clip, clim, log_c) for p, (_, _, _, clip) in zip(plans, regs)]
    notes = list(scene.notes)
    if scene.nozzle_radius:
        notes.append(f"grey: the nozzle, at height {scene.thread[0][2]:.3g}")
    notes.append(radius_note([p.k for p in plans]) + f"; lengths in {LEN}")
    return compose(plans, images, [r[0] for r in regs], scene, clim, log_c, notes, Path(path), stacked)


# -- the animation -----------------------------------------------------------------------------------
@functools.lru_cache(maxsize=8)
def _font(pt: float):
    from matplotlib import font_manager
    from PIL import ImageFont
    return ImageFont.truetype(font_manager.findfont("DejaVu Sans"), int(round(pt * DPI / 72)))


def _write(img, lab: Label, fill=(40, 40, 40, 255)) -> None:
    """Write ``lab`` (centred at its position, rotated) on the PIL image ``img``."""
    from PIL import Image, ImageDraw
    font = _font(lab.size)
    l, t, r, b = font.getbbox(lab.text)
    tile = Image.new("L", (r - l + 4, b - t + 4), 0)
    ImageDraw.Draw(tile).text((2 - l, 2 - t), lab.text, font=font, fill=255)
    if lab.rotation:
        tile = tile.rotate(lab.rotation, expand=True, resample=Image.Resampling.BICUBIC)
    img.paste(Image.new(img.mode, tile.size, fill[:len(img.mode)]),
              (int(round(lab.x - tile.width / 2)), int(round(lab.y - tile.height / 2))), tile)


def _gif(frames, path: Path, fps: float) -> Path:
    """Write RGB ``frames`` (PIL images) as a looping GIF through one shared palette (via a temporary file)."""
    from PIL import Image
    # one palette for every frame, from four of them (the thread's colours at different instants)
    picks = [frames[i] for i in sorted({0, len(frames) // 3, 2 * len(frames) // 3, len(frames) - 1})]
    probe = Image.new("RGB", (frames[0].width, len(picks) * frames[0].height))
    for i, f in enumerate(picks):
        probe.paste(f, (0, i * frames[0].height))
    pal = probe.quantize(colors=160, method=Image.Quantize.MEDIANCUT)
    q = [im.quantize(palette=pal, dither=Image.Dither.NONE) for im in frames]
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")
    try:
        q[0].save(tmp, format="GIF", save_all=True, append_images=q[1:], duration=int(round(1000 / fps)), loop=0,
                  optimize=False, disposal=1)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def render_animation(anim, path: Path, supersample: float = 1.5) -> Path:
    """Draw every frame of ``anim`` with one fixed camera and write them as a GIF.

    VTK draws the geometry (at ``supersample`` times the size, then shrunk: :func:`shrink`);
    the axis labels and the caption (the same on every frame) and the title with the time
    are written over it with Pillow.
    """
    os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")
    import pyvista as pv
    from PIL import Image
    pv.OFF_SCREEN = True
    panel = plan_panel(anim.scene(0), anim.box, anim.view, height_px=anim.height_px)
    W, H = panel.size
    caption = list(anim.caption) + [("tubes at the true radius" if panel.k == 1 else
                                     f"tube radius drawn x{panel.k:g} (the true radius is too thin to see)")
                                    + "; the same scale on the three axes"]
    caption = [part for c in caption for part in _wrap(c, _font(8), W - 12)]
    top, line = 40, 14
    bottom = 4 + line * len(caption)
    text = Image.new("RGBA", (W, H + top + bottom), (255, 255, 255, 0))
    for lab in panel.axes.labels:
        _write(text, Label(lab.x, lab.y + top, lab.text, lab.w, lab.h, lab.rotation, lab.size - 1.5))
    for i, c in enumerate(caption):
        _write_left(text, c, 6, H + top + 2 + line * i, 8)
    frames = []
    pl = plotter(panel.size, supersample)
    try:
        for j in range(len(anim.times)):
            pl.clear_actors()
            draw_panel(pl, anim.scene(j), panel, True, anim.clim, anim.log_scale, sides=12)
            img = Image.new("RGB", text.size, "white")
            img.paste(shrink(pl, panel.size), (0, top))
            img.paste(text, (0, 0), text)
            for i, t in enumerate(anim.label(j).splitlines()):
                _write_left(img, t, 6, 4 + 17 * i, 9.5)
            frames.append(img)
    finally:
        pl.close()
    return _gif(frames, path, anim.fps)


def _wrap(text: str, font, width: float) -> list[str]:
    """``text`` cut into lines no wider than ``width`` pixels in ``font`` (at spaces)."""
    lines, cur = [], ""
    for word in text.split(" "):
        nxt = f"{cur} {word}" if cur else word
        if cur and font.getlength(nxt) > width:
            lines.append(cur)
            nxt = word
        cur = nxt
    return lines + [cur]


def _write_left(img, text: str, x: float, y: float, pt: float) -> None:
    from PIL import ImageDraw
    ImageDraw.Draw(img).text((x, y), text, font=_font(pt), fill=(20, 20, 20, 255))


def main(argv: list[str] | None = None) -> int:
    """The render child: draw the named 3D pictures of a results folder (exit 0 when all are drawn).

    Prints "rendered NAME" for each picture drawn and "skipped NAME" for one whose optional
    input the folder lacks (its builder gives None). A picture that fails is reported on
    stderr and the others are still drawn.
    """
    from postprocess.scenes import BUILDERS, Animation
    ap = argparse.ArgumentParser(prog="python -m postprocess.render",
                                 description="Draw the 3D pictures of a results folder (off screen).")
    ap.add_argument("folder", type=Path)
    ap.add_argument("--case", required=True, choices=sorted(BUILDERS))
    ap.add_argument("pictures", nargs="+", help="picture names, e.g. thread.png")
    ns = ap.parse_args(argv)
    scenes = BUILDERS[ns.case](ns.folder)
    unknown = [p for p in ns.pictures if p not in scenes]
    if unknown:
        ap.error(f"case {ns.case} has no 3D picture {unknown[0]} (it has {', '.join(scenes)})")
    status = 0
    for name in ns.pictures:
        try:
            what = scenes[name]()
            if what is None:                 # the folder lacks this picture's optional input
                print(f"skipped {name}", flush=True)
                continue
            if isinstance(what, Animation):
                render_animation(what, ns.folder / name)
            else:
                render_scene(what, ns.folder / name)
        except Exception as e:   # one picture that cannot be made does not cost the others
            traceback.print_exc(file=sys.stderr)
            print(f"{name}: {type(e).__name__}: {e}", file=sys.stderr, flush=True)
            status = 1
            continue
        print(f"rendered {name}", flush=True)
    return status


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
        or raised) nor as skipped (the folder lacks its optional input).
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
    lines = out.splitlines()
    drawn = [p for p in pictures if f"rendered {p}" in lines]
    missing = [p for p in pictures if p not in drawn and f"skipped {p}" not in lines]
    if missing and reason is None:
        reason = "the renderer did not report it"
    return drawn, [f"{p} not rendered: {reason}" for p in missing]


if __name__ == "__main__":
    sys.exit(main())
