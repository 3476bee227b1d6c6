"""The view of a 3D picture, computed before anything is drawn: camera, framing, axis labels.

Pure numpy (no VTK): :class:`Camera` projects as VTK will (perspective or parallel), so a
panel can be sized to its content (:func:`frame`) and its axes labelled (:func:`axes_layout`)
before :mod:`postprocess.render` draws it. The number of labels on an axis follows its
length on the screen, so that labels never overlap; an axis seen end-on is not labelled.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from postprocess.figures import LEN, round_125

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
#: Where each view looks from: (azimuth from -y towards +x, elevation) in degrees, and
#: whether the projection is parallel (a uniform scale that reads like a ruler).
VIEWS = {"oblique": (35.0, 24.0, False), "side": (-14.0, 9.0, True), "belt": (-34.0, 21.0, False),
         "closeup": (32.0, 30.0, False)}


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
