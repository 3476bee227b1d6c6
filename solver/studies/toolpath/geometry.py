"""A tool path in SI units: the moves of a nozzle over a fixed substrate.

A :class:`ToolPath` is the list of moves a G-code file (:mod:`solver.studies.toolpath.gcode`)
or a built-in path (:mod:`solver.studies.toolpath.builtin`) makes the nozzle do in the
plane of the substrate, in metres and m/s, each with the fall height it is laid at (None:
the case's ``--H-si``/``--H``). Moves are straight lines or circular arcs at constant
speed; the nozzle starts at rest at the first move's start.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Move:
    """One move of the nozzle (SI).

    Attributes:
        kind: ``line`` or ``arc``.
        start, end: positions (x, y), m.
        speed: m/s (> 0).
        height: fall height (nozzle above the substrate), m; None: the case's default.
        line: the G-code line number (0 for built-in paths).
        source: the command that made it (e.g. ``G1``, ``G2``, ``circle``).
        center: arc centre (x, y), m (arcs only).
        sweep: signed angle swept about the centre, rad (> 0 counter-clockwise; arcs only).
        unit: the file's length unit where the move was read, m (1e-3: mm, 25.4e-3: inch);
            its feed rate F is in that unit per minute.
    """

    kind: str
    start: tuple
    end: tuple
    speed: float
    height: float | None = None
    line: int = 0
    source: str = ""
    center: tuple | None = None
    sweep: float = 0.0
    unit: float = 1e-3

    @property
    def radius(self) -> float:
        """Arc radius, m (inf for a line)."""
        if self.kind != "arc":
            return math.inf
        return math.hypot(self.start[0] - self.center[0], self.start[1] - self.center[1])

    @property
    def length(self) -> float:
        """Length of the move, m."""
        if self.kind == "arc":
            return self.radius * abs(self.sweep)
        return math.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1])

    @property
    def duration(self) -> float:
        """Time the move takes, s."""
        return self.length / self.speed

    @property
    def heading_start(self) -> float:
        """Direction of the nozzle's velocity at the start, rad."""
        if self.kind == "arc":
            a = math.atan2(self.start[1] - self.center[1], self.start[0] - self.center[0])
            return a + math.copysign(0.5 * math.pi, self.sweep)
        return math.atan2(self.end[1] - self.start[1], self.end[0] - self.start[0])

    @property
    def heading_end(self) -> float:
        """Direction of the nozzle's velocity at the end, rad."""
        if self.kind == "arc":
            return self.heading_start + self.sweep
        return self.heading_start

    @property
    def turn_rate(self) -> float:
        """The rate of turn d heading/dt, rad/s (0 on lines; > 0 turning left)."""
        return 0.0 if self.kind != "arc" else math.copysign(self.speed / self.radius, self.sweep)

    def position(self, t) -> np.ndarray:
        """Rows (x, y) of the nozzle at times t since the move's start (m)."""
        t = np.asarray(t, float)
        if self.kind != "arc":
            d = self.speed * t
            h = self.heading_start
            return np.column_stack([self.start[0] + d * math.cos(h), self.start[1] + d * math.sin(h)])
        a0 = math.atan2(self.start[1] - self.center[1], self.start[0] - self.center[0])
        a = a0 + self.turn_rate * t
        R = self.radius
        return np.column_stack([self.center[0] + R * np.cos(a), self.center[1] + R * np.sin(a)])

    def nearest(self, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Distance of points q (rows) to the move, the side they lie on, and where the nearest point is.

        Returns:
            (distance, side (+1: left of the nozzle's heading there, -1: right), t (0..1,
            the fraction of the move at the nearest point; 0 or 1 at its ends)).
        """
        q = np.atleast_2d(np.asarray(q, float))
        if self.kind != "arc":
            S = np.asarray(self.start)
            d = np.asarray(self.end) - S
            L2 = float(d @ d)
            t = np.clip((q - S) @ d / L2, 0.0, 1.0)
            near = S + t[:, None] * d
            rel = q - near
            side = np.sign(d[0] * rel[:, 1] - d[1] * rel[:, 0])
            return np.hypot(rel[:, 0], rel[:, 1]), side, t
        C = np.asarray(self.center)
        R = self.radius
        a0 = math.atan2(self.start[1] - C[1], self.start[0] - C[0])
        rel = q - C
        ang = np.arctan2(rel[:, 1], rel[:, 0])
        # angle from the start along the sweep's sense, in [0, 2 pi)
        u = ((ang - a0) * math.copysign(1.0, self.sweep)) % (2 * math.pi)
        span = abs(self.sweep)
        if span < 2 * math.pi - 1e-12:
            # beyond the arc's end: the nearer of its two ends
            past = u > span
            u = np.where(past & (u - span > 0.5 * (2 * math.pi - span)), 0.0, np.minimum(u, span))
        t = u / span
        a = a0 + math.copysign(1.0, self.sweep) * u
        near = C + R * np.column_stack([np.cos(a), np.sin(a)])
        d = q - near
        r = np.hypot(rel[:, 0], rel[:, 1])
        # the centre lies on the left of a counter-clockwise arc: inside the circle is left
        side = np.sign(R - r) * math.copysign(1.0, self.sweep)
        return np.hypot(d[:, 0], d[:, 1]), side, t

    def describe(self) -> dict:
        """JSON-ready description (mm for positions, as the G-code)."""
        d = {"kind": self.kind, "line": self.line, "source": self.source,
             "start_mm": [1e3 * self.start[0], 1e3 * self.start[1]], "end_mm": [1e3 * self.end[0], 1e3 * self.end[1]]}
        if self.kind == "arc":
            d.update(center_mm=[1e3 * self.center[0], 1e3 * self.center[1]], radius_si=self.radius,
                     sweep_deg=math.degrees(self.sweep))
        return d


@dataclass
class ToolPath:
    """The moves of a nozzle, in order, and what reading them noted.

    Attributes:
        moves: the moves (at least one).
        source: where they came from (a file name or a ``--path`` spec).
        warnings: remarks of the reader (skipped words, ...), one line each.
        z_before_first_move: the fall height set by the file before its first move, m (None if none).
    """

    moves: list
    source: str = ""
    warnings: list = field(default_factory=list)
    z_before_first_move: float | None = None

    @property
    def length(self) -> float:
        """Total length of the moves, m."""
        return float(sum(m.length for m in self.moves))

    @property
    def duration(self) -> float:
        """Total time, s."""
        return float(sum(m.duration for m in self.moves))

    def heights(self, default: float | None) -> list:
        """The fall height of each move (m), ``default`` where the move has none."""
        return [default if m.height is None else m.height for m in self.moves]


def wrap(a: float) -> float:
    """An angle brought into (-pi, pi]."""
    a = (a + math.pi) % (2 * math.pi) - math.pi
    return math.pi if a == -math.pi else a


def corners(path: ToolPath, min_turn: float = math.radians(0.01)) -> list[dict]:
    """The corners of a path: where the heading jumps between two moves by more than ``min_turn``.

    Returns:
        One dict per corner: ``after`` (index of the incoming move), ``position`` (m),
        ``turn`` (signed change of heading, rad, > 0 a left turn, in (-pi, pi]).
    """
    out = []
    for i in range(len(path.moves) - 1):
        a, b = path.moves[i], path.moves[i + 1]
        d = wrap(b.heading_start - a.heading_end)
        if abs(d) > min_turn:
            out.append({"after": i, "position": a.end, "turn": d})
    return out
