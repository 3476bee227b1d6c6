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

#: Seconds a child may take for one folder's 3D pictures before it is stopped.
TIMEOUT_S = 180.0
#: stderr lines of a render child that are noise, not a reason: VTK first tries an X
#: display and says so on every headless run before it falls back to EGL or OSMesa.
NOISE = (re.compile(r"bad X server connection"),)
_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")
_VTK_LOG = re.compile(r"^\S+ \S+ \(\s*[\d.]+s\) \[[^\]]*\]\s*\S+\s+(?:WARN|ERR|INFO)\|\s*")
_ROOT = Path(__file__).resolve().parents[1]
log = logging.getLogger(__name__)

#: Height in pixels of a rendered panel.
PANEL_PX = 640
#: Width in pixels of panels stacked one above the other.
STACKED_PX = 1100
#: Text sizes (points, at :data:`DPI`): tick labels, axis titles, panel titles.
DPI = 100
TICK_PT, AXIS_PT, TITLE_PT = 10.5, 10.5, 11.5
#: Below this length on screen an axis is not labelled (it is seen end-on).
SHORT_AXIS_PX = 90
#: The most labels on one axis.
MOST_LABELS = 6
#: The colours of the plate or belt, the laid thread, the nozzle and the axes.
PLANE = {"plate": "#ece3cf", "belt": "#e1e1dc"}
LAID = "sienna"
NOZZLE = "#6b6b6b"
AXES = "#333333"
#: Where each view looks from: (azimuth from -y towards +x, elevation) in degrees, and
#: whether the projection is parallel (a uniform scale that reads like a ruler).
VIEWS = {"oblique": (35.0, 24.0, False), "side": (-14.0, 9.0, True), "belt": (-34.0, 21.0, False),
         "closeup": (32.0, 30.0, False)}


def exaggeration(radius, size: float, visible: float = 0.004) -> float:
    """A round factor (1 if none is needed) that brings the median tube radius near ``visible`` times ``size``."""
    need = visible * size / max(float(np.median(radius)), 1e-300)
    return 1.0 if need < 2.0 else round_125(need, up=False)


def _polyline(points):
    """One polyline cell through ``points`` (one cell per segment would draw seams in the tube)."""
    import pyvista as pv
    return pv.PolyData(np.asarray(points, float), lines=np.r_[len(points), np.arange(len(points))])


# -- the camera, computed here (not by VTK) so that a panel can be sized and labelled before it is drawn --
@dataclass
class Camera:
    """A camera looking along ``direction`` at ``focal``; ``distance`` None is a parallel projection.

    ``half`` is the half-height of the view: tan(view angle / 2) in perspective, the
    parallel scale otherwise (VTK's conventions, so that :meth:`pixels` is where VTK draws).
    """

    focal: np.ndarray
    direction: np.ndarray
    up: np.ndarray
    distance: float | None
    half: float = 1.0

    @property
    def right(self) -> np.ndarray:
        """The screen's x direction."""
        return np.cross(self.direction, self.up)

    @property
    def position(self) -> np.ndarray:
        """Where the camera stands (for a parallel projection, one unit before the focal point)."""
        return self.focal - (self.distance or 1.0) * self.direction

    def project(self, pts) -> np.ndarray:
        """(n, 2) screen coordinates in units of the view's half-height (the frame is [-w/h, w/h] x [-1, 1])."""
        q = np.atleast_2d(np.asarray(pts, float)) - (self.position if self.distance else self.focal)
        xy = np.column_stack([q @ self.right, q @ self.up])
        if self.distance:
            xy /= np.maximum(q @ self.direction, 1e-12)[:, None]
        return xy / self.half

    def pixels(self, pts, size) -> np.ndarray:
        """(n, 2) pixel coordinates (from the top left corner) in an image of ``size`` (width, height)."""
        xy = self.project(pts)
        return np.column_stack([0.5 * size[0] + 0.5 * size[1] * xy[:, 0], 0.5 * size[1] * (1 - xy[:, 1])])

    def pan(self, dx: float, dy: float) -> None:
        """Move the view by (dx, dy) screen units (of the half-height): what was there comes to the centre."""
        depth = float(self.distance) if self.distance else 1.0
        self.focal = self.focal + self.half * depth * (dx * self.right + dy * self.up)


def aim(view: str, box) -> Camera:
    """The camera of ``view`` looking at the centre of ``box`` (x0, x1, y0, y1, z0, z1)."""
    az, el, parallel = VIEWS[view]
    az, el = math.radians(az), math.radians(el)
    eye = np.array([math.cos(el) * math.sin(az), -math.cos(el) * math.cos(az), math.sin(el)])
    d = -eye
    up = np.array([0.0, 0.0, 1.0])
    up = up - (up @ d) * d
    b = np.asarray(box, float).reshape(3, 2)
    diag = float(np.linalg.norm(b[:, 1] - b[:, 0]))
    return Camera(b.mean(axis=1), d, up / np.linalg.norm(up), None if parallel else 2.6 * diag)


def corners(box) -> np.ndarray:
    """The eight corners of ``box`` (x0, x1, y0, y1, z0, z1)."""
    b = np.asarray(box, float).reshape(3, 2)
    return np.array([[b[0, i], b[1, j], b[2, k]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])


def screen_aspect(cam: Camera, pts) -> float:
    """Width over height of ``pts`` on the screen."""
    xy = cam.project(pts)
    ext = xy.max(axis=0) - xy.min(axis=0)
    return float(ext[0] / max(ext[1], 1e-12))


# -- axes: lines and ticks drawn by VTK, labels placed here (in pixels) and written by matplotlib or Pillow --
@dataclass
class Label:
    """A text centred at pixel (x, y), of width w and height h in pixels before its rotation (degrees)."""

    x: float
    y: float
    text: str
    w: float
    h: float
    rotation: float = 0.0
    size: float = TICK_PT

    def extent(self) -> tuple[float, float]:
        """Half-width and half-height of the upright box around the (rotated) text."""
        c, s = abs(math.cos(math.radians(self.rotation))), abs(math.sin(math.radians(self.rotation)))
        return 0.5 * (self.w * c + self.h * s), 0.5 * (self.w * s + self.h * c)

    def bbox(self, pad: float = 0.0) -> tuple[float, float, float, float]:
        """(x0, x1, y0, y1) of that box, widened by ``pad`` pixels."""
        ex, ey = self.extent()
        return self.x - ex - pad, self.x + ex + pad, self.y - ey - pad, self.y + ey + pad

    def reach(self, origin, n) -> float:
        """How far the box reaches from the line through ``origin`` along the unit normal ``n``."""
        ex, ey = self.extent()
        return float((np.array([self.x, self.y]) - origin) @ n + abs(n[0]) * ex + abs(n[1]) * ey)


def text_size(text: str, pt: float) -> tuple[float, float]:
    """A generous estimate of a one-line text's width and height in pixels (DejaVu Sans at :data:`DPI`)."""
    px = pt * DPI / 72
    return 0.64 * px * len(text) + 2, 1.25 * px


def overlap(a, b) -> bool:
    """Whether the boxes (x0, x1, y0, y1) ``a`` and ``b`` overlap."""
    return a[0] < b[1] and b[0] < a[1] and a[2] < b[3] and b[2] < a[3]


def label_text(v: float, step: float) -> str:
    """A tick value as written: rounded to its step, no -0, no float noise."""
    v = step * round(v / step)
    return f"{0.0 if abs(v) < 1e-9 * step else v:.6g}"


def _ladder(start: float):
    """1, 2, 5 times powers of ten from ``start`` up."""
    v = round_125(start, up=False)
    while True:
        yield v
        v = round_125(1.01 * v)


@dataclass
class Axes:
    """The axes of a panel: the segments VTK draws (lines and ticks) and the labels written beside them."""

    segments: list
    labels: list


def _edges(cam: Camera, b: np.ndarray):
    """(start, end, outward direction of the ticks) of the x, y and z axes on the edges of the box ``b``.

    x runs along the front edge of the floor, y along its near side, z up a back corner.
    """
    eye = -cam.direction
    nx, ny = (0 if eye[0] < 0 else 1), (0 if eye[1] < 0 else 1)
    sx, sy = (-1.0 if nx == 0 else 1.0), (-1.0 if ny == 0 else 1.0)
    zb = b[2, 0]
    return [((b[0, 0], b[1, ny], zb), (b[0, 1], b[1, ny], zb), np.array([0.0, sy, 0.0])),
            ((b[0, nx], b[1, 0], zb), (b[0, nx], b[1, 1], zb), np.array([sx, 0.0, 0.0])),
            ((b[0, nx], b[1, 1 - ny], b[2, 0]), (b[0, nx], b[1, 1 - ny], b[2, 1]),
             np.array([sx, -sy, 0.0]) / math.sqrt(2))]


def _tick_labels(cam, size, p0, p1, lo, hi, out, tick_len, u):
    """The finest round ticks (2 to :data:`MOST_LABELS`) whose labels, beside them along ``u``, do not touch.

    Returns:
        [(tick position, its Label)], or None when not even two labels fit.
    """
    for step in _ladder((hi - lo) / 8):
        vals = step * np.arange(math.ceil(lo / step - 1e-9), math.floor(hi / step + 1e-9) + 1)
        if len(vals) < 2:
            return None
        if len(vals) > MOST_LABELS:
            continue
        labs = []
        for v in vals:
            p = p0 + (v - lo) / (hi - lo) * (p1 - p0)
            q = cam.pixels(p + tick_len * out, size)[0]
            text = label_text(v, step)
            w, h = text_size(text, TICK_PT)
            off = 5 + abs(u[0]) * 0.5 * w + abs(u[1]) * 0.5 * h
            labs.append((p, Label(*(q + off * u), text, w, h)))
        if all(not overlap(a.bbox(4), c.bbox(4)) for (_, a), (_, c) in zip(labs, labs[1:])):
            return labs
    return None


def axes_layout(cam: Camera, box, size, titles=("x", "y", "z"), unit: str = LEN) -> Axes:
    """Axis lines on three edges of ``box``, round ticks, their labels and the axes' titles.

    The ticks are spaced so that their labels never touch (an axis too short on the screen
    for two labels is not drawn); each title runs along its axis beyond the labels; a label
    that would overlap another (two axes meet at a corner) is dropped, titles first kept.
    """
    b = np.asarray(box, float).reshape(3, 2)
    tick_len = 0.012 * float(np.max(b[:, 1] - b[:, 0]))
    centre = cam.pixels(b.mean(axis=1), size)[0]
    segments, ticks, heads = [], [], []
    for j, (p0, p1, out) in enumerate(_edges(cam, b)):
        p0, p1 = np.array(p0), np.array(p1)
        q0, q1 = cam.pixels(np.vstack([p0, p1]), size)
        length = float(np.linalg.norm(q1 - q0))
        if length < SHORT_AXIS_PX:
            continue
        along = (q1 - q0) / length
        normal = np.array([-along[1], along[0]])
        if normal @ (0.5 * (q0 + q1) - centre) < 0:      # away from the box's centre
            normal = -normal
        # the labels go beside their ticks, along the ticks on the screen unless these run along the axis
        mid = 0.5 * (p0 + p1)
        u = cam.pixels(mid + tick_len * out, size)[0] - cam.pixels(mid, size)[0]
        if np.linalg.norm(u) < 1e-6 * length or abs(u @ along) > 0.8 * np.linalg.norm(u):
            u = normal
        u = u / np.linalg.norm(u)
        if normal @ u < 0:
            normal = -normal
        labs = _tick_labels(cam, size, p0, p1, b[j, 0], b[j, 1], out, tick_len, u)
        if labs is None:
            continue
        segments.append((p0, p1))
        for p, lab in labs:
            segments.append((p, p + tick_len * out))
            ticks.append((j, lab))
        angle = math.degrees(math.atan2(-along[1], along[0])) % 180
        angle = angle - 180 if angle > 120 else angle     # read from left to right, or upwards
        text = f"{titles[j]} [{unit}]"
        head = Label(0, 0, text, *text_size(text, AXIS_PT), rotation=angle, size=AXIS_PT)
        ex, ey = head.extent()
        off = max(lab.reach(q0, normal) for _, lab in labs) + 5 + abs(normal[0]) * ex + abs(normal[1]) * ey
        head.x, head.y = 0.5 * (q0 + q1) + off * normal
        heads.append(head)
    kept: list[Label] = []
    for lab in heads + [lab for j in (2, 0, 1) for k, lab in ticks if k == j]:
        if all(not overlap(lab.bbox(2), o.bbox(2)) for o in kept):
            kept.append(lab)
    return Axes(segments, kept)


def frame(cam: Camera, box, size, margin: float = 10.0, rounds: int = 8, unit: str = LEN) -> Axes:
    """Pan and zoom so that ``box`` and its axis labels fill the image of ``size``; returns the axes.

    The geometry scales with the zoom and the texts beside it do not, so this is iterated.
    A label that still falls outside the image is left out.
    """
    W, H = size
    pts = corners(box)
    xy = cam.project(pts)
    cam.pan(*(0.5 * (xy.min(axis=0) + xy.max(axis=0))))
    xy = cam.project(pts)
    cam.half *= max(np.ptp(xy[:, 0]) / (2 * W / H), 0.5 * np.ptp(xy[:, 1])) / 0.8
    for _ in range(rounds):
        axes = axes_layout(cam, box, size, unit=unit)
        q = cam.pixels(pts, size)
        x0, x1, y0, y1 = q[:, 0].min(), q[:, 0].max(), q[:, 1].min(), q[:, 1].max()
        gx, gy = x1 - x0, y1 - y0
        for lab in axes.labels:
            a = lab.bbox()
            x0, x1, y0, y1 = min(x0, a[0]), max(x1, a[1]), min(y0, a[2]), max(y1, a[3])
        f = max(min((W - 2 * margin - (x1 - x0 - gx)) / max(gx, 1e-9),
                    (H - 2 * margin - (y1 - y0 - gy)) / max(gy, 1e-9)), 0.2)
        cam.pan((0.5 * (x0 + x1) - 0.5 * W) / (0.5 * H), -(0.5 * (y0 + y1) - 0.5 * H) / (0.5 * H))
        cam.half /= f
        if abs(f - 1) < 0.01:
            break
    axes = axes_layout(cam, box, size, unit=unit)
    axes.labels = [lab for lab in axes.labels if inside_image(lab, size)]
    return axes


def inside_image(lab: Label, size) -> bool:
    """Whether all of ``lab`` lies in an image of ``size``."""
    x0, x1, y0, y1 = lab.bbox()
    return x0 >= 0 and y0 >= 0 and x1 <= size[0] and y1 <= size[1]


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
