r"""The substrate's motion under a nozzle that follows a tool path: what the belt scene sees (``--model rod``).

The belt scene (:class:`solver.rod.scenes.belt.BeltSimulation`) keeps the nozzle fixed and
moves the substrate; it asks its substrate object (``sim.belt``) for ``velocity(t)``,
``displacement(t)`` (how far the substrate has moved since the start), ``ramp_end`` and
``state()``. A nozzle moving at :math:`\mathbf V_n(t)` over a fixed substrate is the same
thing seen from the nozzle: the substrate moves at :math:`-\mathbf V_n(t)` and has moved by
:math:`-(\mathbf P(t) - \mathbf P_0)`, with :math:`\mathbf P` the nozzle's position.
:class:`PathMotion` is that object for a :class:`~solver.studies.toolpath.geometry.ToolPath`,
in the rod's units (lengths :math:`(\nu^2/g)^{1/3}`, times :math:`(\nu/g^2)^{1/3}`).

The glued contact forbids a jump of the substrate's velocity (the contact's rates would be
inconsistent with its rows and the step fails), so wherever the nominal path's velocity
jumps (the start from rest, a corner, a change of feed rate) it is either

* **blended** (``mode="blend"``): over a time :math:`\tau` centred on the junction,
  :math:`\mathbf V = \mathbf V_{\rm nominal} + \Delta\mathbf V\,[S(\xi) - H(t - t_j)]`,
  :math:`\xi = (t - t_j)/\tau + 1/2`, with the C2 smoothstep
  :math:`S = \xi^3(10 - 15\xi + 6\xi^2)` and :math:`\Delta\mathbf V` the jump at
  :math:`t_j`. :math:`S(\xi) + S(1 - \xi) = 1`, so the blend moves the nozzle by exactly as
  much as the nominal path over the window: it cuts the corner (by at most
  :math:`5|\Delta\mathbf V|\tau/64`, at :math:`t_j`) and is back on the path, at the path's
  time, once the window is over. The acceleration peaks at :math:`15|\Delta\mathbf V|/(8\tau)`:
  a printer's acceleration limit. The start from rest is such a blend over the start-up
  ramp, centred on the path's time 0 (the nozzle leaves the first move's start half a ramp
  before it, at the simulation's t = 0, exactly as ``belt`` ramps its belt);
* or **a jump** (``mode="jump"``, corners and feed changes only): the velocity jumps at
  :math:`t_j` (the earlier move's up to and including :math:`t_j`, the later one's after),
  and the caller stops the integration at :math:`t_j` and restarts it consistently (the
  algebraic unknowns re-solved with the new velocity).

Arcs turn the velocity continuously (no junction where a line meets an arc tangentially:
only the acceleration jumps there, and the integration is stopped at every move boundary).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from solver.studies.toolpath.geometry import ToolPath

#: modes of the junctions where the nominal velocity jumps
MODES = ("blend", "jump")


def smoothstep(x):
    """The C2 smoothstep S(x) = x^3 (10 - 15 x + 6 x^2) on [0, 1] (0 below, 1 above)."""
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x**2)


def smoothstep_integral(x):
    """The integral of :func:`smoothstep` from 0 to x in [0, 1]: x^4 (5/2 - 3 x + x^2) (1/2 at 1)."""
    x = np.clip(x, 0.0, 1.0)
    return x**4 * (2.5 - 3.0 * x + x**2)


@dataclass(frozen=True)
class Junction:
    """Where the nominal velocity jumps (rod units).

    Attributes:
        t: the simulation time of the jump.
        tau: the blend's length (0: a jump).
        dv: the nozzle's velocity after minus before, at t.
        after: the index of the move that starts there (0 for the start from rest).
    """

    t: float
    tau: float
    dv: tuple
    after: int


class PathMotion:
    """The substrate under a nozzle following ``path``, as the belt scene asks for it (module docstring).

    Args:
        path: the tool path (SI).
        length, time: the rod's length and time scales, m and s.
        ramp: the start-up ramp (rod time units), from rest to the first move's velocity.
        blend: the blend of the other junctions (rod time units).
        mode: ``blend`` or ``jump`` (:data:`MODES`).

    A blend is shortened to half of the shorter of its two moves, the ramp to the first
    move (so that no two windows overlap); :attr:`junctions` holds the lengths used.
    """

    def __init__(self, path: ToolPath, length: float, time: float, ramp: float, blend: float, mode: str = "blend"):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        self.path, self.mode = path, mode
        self.length, self.time = float(length), float(time)
        speed = length / time
        mv = path.moves
        self.duration = np.array([m.duration / time for m in mv])
        self.ramp = min(float(ramp), float(self.duration[0]))
        #: the simulation time of the path's time 0 (the middle of the start-up ramp)
        self.t_off = 0.5 * self.ramp
        self.starts = self.t_off + np.concatenate([[0.0], np.cumsum(self.duration)[:-1]])
        self.t_end = float(self.t_off + np.sum(self.duration))
        self.speed = np.array([m.speed / speed for m in mv])
        self.omega = np.array([m.turn_rate * time for m in mv])
        self.h0 = np.array([m.heading_start for m in mv])
        self.p0 = np.array([m.start for m in mv]) / length
        self.center = np.array([m.center if m.kind == "arc" else (np.nan, np.nan) for m in mv]) / length
        self.arc = np.array([m.kind == "arc" for m in mv])
        self.a0 = np.array([math.atan2(m.start[1] - m.center[1], m.start[0] - m.center[0]) if m.kind == "arc"
                            else 0.0 for m in mv])
        self.radius = np.array([m.radius / length if m.kind == "arc" else np.inf for m in mv])
        js = [Junction(self.t_off, self.ramp, tuple(self._move_velocity(0, 0.0)), 0)]
        for k in range(1, len(mv)):
            dv = self._move_velocity(k, 0.0) - self._move_velocity(k - 1, self.duration[k - 1])
            if float(np.hypot(*dv)) <= 1e-12 * max(self.speed[k], self.speed[k - 1]):
                continue
            tau = 0.0 if mode == "jump" else min(float(blend), 0.5 * min(self.duration[k - 1], self.duration[k]))
            js.append(Junction(float(self.starts[k]), tau, tuple(dv), k))
        self.junctions = js

    # -- the nominal path (rod units) ---------------------------------------------------------------
    def _move_velocity(self, k: int, tau: float) -> np.ndarray:
        """The nozzle's velocity on move k at time tau since its start (continued beyond its ends)."""
        h = self.h0[k] + self.omega[k] * tau
        return self.speed[k] * np.array([math.cos(h), math.sin(h)])

    def _move_position(self, k: int, tau: float) -> np.ndarray:
        if self.arc[k]:
            a = self.a0[k] + self.omega[k] * tau
            return self.center[k] + self.radius[k] * np.array([math.cos(a), math.sin(a)])
        return self.p0[k] + self.speed[k] * tau * np.array([math.cos(self.h0[k]), math.sin(self.h0[k])])

    def move_at(self, t: float) -> int:
        """The move the nozzle is on at simulation time t (-1 before the path; a move owns (start, end])."""
        if t <= self.t_off:
            return -1
        return int(min(np.searchsorted(self.starts, t, side="left") - 1, len(self.starts) - 1))

    def nominal_velocity(self, t: float) -> np.ndarray:
        """The path's own velocity at t (jumps at the junctions; 0 before the path)."""
        k = self.move_at(t)
        return np.zeros(2) if k < 0 else self._move_velocity(k, t - self.starts[k])

    def nominal_position(self, t: float) -> np.ndarray:
        """The path's own position at t (rod units; the first move's start before the path)."""
        k = self.move_at(t)
        return self.p0[0].copy() if k < 0 else self._move_position(k, t - self.starts[k])

    # -- what the nozzle does -----------------------------------------------------------------------
    def nozzle_velocity(self, t: float) -> np.ndarray:
        """The nozzle's velocity over the substrate at t, blends included."""
        v = self.nominal_velocity(t)
        for j in self.junctions:
            if j.tau > 0.0 and abs(t - j.t) < 0.5 * j.tau:
                x = (t - j.t) / j.tau + 0.5
                v = v + np.asarray(j.dv) * (float(smoothstep(x)) - (1.0 if t > j.t else 0.0))
        return v

    def nozzle_position(self, t: float) -> np.ndarray:
        """The nozzle's position at t (rod units), blends included."""
        p = self.nominal_position(t)
        for j in self.junctions:
            if j.tau > 0.0 and abs(t - j.t) < 0.5 * j.tau:
                x = (t - j.t) / j.tau + 0.5
                p = p + np.asarray(j.dv) * j.tau * (float(smoothstep_integral(x)) - max(0.0, x - 0.5))
        return p

    def nozzle_positions(self, t) -> np.ndarray:
        """Rows of :meth:`nozzle_position` at the times t."""
        return np.array([self.nozzle_position(float(x)) for x in np.atleast_1d(t)]).reshape(-1, 2)

    # -- the belt scene's substrate interface ---------------------------------------------------------
    def velocity(self, t: float) -> tuple[float, float]:
        """The substrate's velocity seen from the nozzle: minus the nozzle's."""
        v = self.nozzle_velocity(t)
        return -float(v[0]), -float(v[1])

    def displacement(self, t: float) -> tuple[float, float]:
        """How far the substrate has moved since the start: minus the nozzle's displacement."""
        d = self.nozzle_position(t) - self.p0[0]
        return -float(d[0]), -float(d[1])

    @property
    def ramp_end(self) -> float:
        """When the start-up ramp ends."""
        return self.ramp

    def state(self) -> np.ndarray:
        """For the scene's checkpoint: the ramp (start, length, 0, 0) and the final speed, as the belt's."""
        return np.array([0.0, self.ramp, 0.0, 0.0, float(self.speed[-1])])

    # -- where the integration stops ------------------------------------------------------------------
    def breakpoints(self) -> np.ndarray:
        """The times at which the integration is stopped: every move boundary, blend edges, the end."""
        ts = {float(x) for x in self.starts} | {self.t_end}
        for j in self.junctions:
            if j.tau > 0.0:
                ts |= {j.t - 0.5 * j.tau, j.t + 0.5 * j.tau}
        ts.discard(0.0)
        return np.array(sorted(x for x in ts if 0.0 < x <= self.t_end))

    def jumps(self) -> list[float]:
        """The times of the velocity jumps (``jump`` mode): a consistent restart after each."""
        return [j.t for j in self.junctions if j.tau == 0.0 and j.after > 0]

    def window(self, k: int) -> tuple[float, float]:
        """Move k's time window without its blends (the first: after the start-up ramp's second half)."""
        a, b = float(self.starts[k]), float(self.starts[k] + self.duration[k])
        for j in self.junctions:
            if j.after == k:
                a = max(a, j.t + 0.5 * j.tau)
            elif j.after == k + 1:
                b = min(b, j.t - 0.5 * j.tau)
        return a, b

    def frame_angle(self, k: int, t) -> np.ndarray:
        """The direction of the substrate's velocity on move k at times t: the heading plus pi (co-rotating on arcs)."""
        return self.h0[k] + math.pi + self.omega[k] * (np.asarray(t, float) - self.starts[k])
