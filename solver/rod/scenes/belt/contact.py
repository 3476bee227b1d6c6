r"""The glued contact of the thread with the belt: its modes, event functions and events.

**Physics** (physics notes, section 6; re-derived in docs/belt.md). The hanging thread
:math:`s\in[0, L(t)]` ends at the contact, where it is glued: :math:`u(L) = Ve_x`,
:math:`\omega(L) = 0`, at the belt's height. The contact is in one of two modes, each a set
of rows of the compiled residual (:class:`solver.rod.quasistatic.QuasiStaticRod`, the
Constants ``stuck`` and ``h``):

* *laying*: material passes the contact onto the belt at the laying speed
  :math:`\lambda = W(L) - \dot L \ge 0`; rows :math:`z(L) = h`, :math:`d_z(L) = 0`. With
  :math:`\omega(L) = 0` the tangency at all times forces :math:`\lambda\,d_z'(L) = 0`: a
  laying contact has no vertical curvature;
* *stuck*: no material passes, the contact is a material point carried by the belt; rows
  :math:`\dot L = W(L)`, :math:`z(L) = h` (the vertical no-slip follows).

**Events** (downward zero crossings of event functions, located on the integrator's
dense output to ``event_tol`` of the step by the Illinois method):

==========  ==============================================  ===================================
event       event function                                  action
==========  ==============================================  ===================================
touchdown   lowest interior local minimum of z, minus h     cut there; the arch below is laid;
                                                            the new contact starts stuck
roll        the same, the minimum inside the last           cut there, press the new contact
            ``roll_cells`` cells                            flat (inside the element space);
                                                            it lays at once
stick       laying speed (laying mode)                      stuck
unstick     vertical curvature at the contact (stuck)       laying
==========  ==============================================  ===================================

A touchdown makes a new contact at a local minimum of the height: on the belt, tangent to
it, with a positive vertical curvature, so it cannot lay and starts stuck; it lays once that
curvature has relaxed to zero. The arch between the new contact and the old one has both
ends glued: it no longer acts on the hanging thread (the belt takes every force and moment
at a glued point), so it is laid at once, as its horizontal projection, and only the
recorded trace carries that approximation. A touch inside the last cell is a feature the
mesh does not resolve (the heel of the thread flattening onto the belt): it is laid, and
the new contact's vertical curvature is removed by :meth:`ThreadGeometry.press` (a change
of the height of the order of that curvature times the cell's length squared, reported).

Each mode's event function is *armed* only once it has exceeded ``arm`` (relative) after
the switch to that mode, so that a switch made at the zero of an event function cannot
fire its own reverse at once; a contact that starts laying with a negative laying speed
(it cannot) is stuck again and waits, disarmed, until its curvature has grown.
"""
from __future__ import annotations

import numpy as np

from solver.rod.scenes.belt.options import BeltEvent

MODES = ("laying", "stuck")


class GluedContact:
    """The contact component of the belt scene (modes, event functions, events).

    Args:
        qs: the compiled residual (:class:`~solver.rod.quasistatic.QuasiStaticRod`, with
            ``laid=True``): its Constants ``stuck`` and ``h`` select the rows.
        geom: the shape queries (:class:`~solver.rod.scenes.belt.geometry.ThreadGeometry`).
        scales: (R_c, U_c) for the arming levels and lengths.
        Q: the flow rate (volumes over Q are times).
        options: :class:`~solver.rod.scenes.belt.options.BeltOptions`.
    """

    #: relative level an event function must exceed after a switch before it is armed
    arm = 1e-6

    def __init__(self, qs, geom, scales: tuple[float, float], Q: float, options, U0: float):
        self.qs, self.geom, self.opt = qs, geom, options
        self.R_c, self.U_c = scales
        self.Q, self.U0 = float(Q), float(U0)
        self.i = geom.i
        self.mode = "laying"
        self.h = 0.0
        self.dz = 0.0
        self.armed = {}
        self.set_mode("laying")

    # -- modes ------------------------------------------------------------------------------------
    def set_mode(self, mode: str, armed: bool = False) -> None:
        """Select the rows of a mode; its own event function starts disarmed (unless ``armed``)."""
        if mode not in MODES:
            raise ValueError(f"contact mode must be one of {MODES}, got {mode!r}")
        self.mode = mode
        self.qs.c.stuck.value = 0.0 if mode == "laying" else 1.0
        self.qs.c.h.value = self.h
        self.qs.c.dz.value = self.dz
        self.armed = {"laying": armed and mode == "laying", "flat": armed and mode == "stuck", "heel": False}

    def state(self) -> dict:
        """For a checkpoint."""
        return {"mode": np.array(self.mode), "h": self.h, "dz": self.dz,
                **{f"armed_{k}": float(v) for k, v in self.armed.items()}}

    def restore(self, ck: dict) -> None:
        """From :meth:`state`."""
        self.h = float(ck.get("h", 0.0))
        self.dz = float(ck.get("dz", 0.0))
        self.set_mode(str(ck["mode"]))
        self.armed = {k: bool(float(ck.get(f"armed_{k}", 0.0))) for k in ("laying", "flat", "heel")}

    # -- event functions --------------------------------------------------------------------------
    def laying_speed(self, vals: np.ndarray, rates: np.ndarray) -> float:
        """W(L) - dL/dt."""
        return float(vals[-1, self.i["U"]] * self.U0 - rates[-1, self.i["L"]])

    def indicators(self, vals: np.ndarray, rates: np.ndarray | None) -> dict:
        """The event functions of a state (rates: nodal rates, or None when unknown).

        ``touch`` (both modes); ``laying`` (laying mode, the laying speed over U_c); ``flat``
        (stuck mode, the vertical curvature at the contact times R_c). The mode functions
        are included only when armed (and arm themselves here).
        """
        g = {"touch": self.geom.lowest_minimum(vals, self.h)[0] / self.R_c}
        heel = self.heel(vals)
        if not self.armed.get("heel") and heel > self.arm:
            self.armed["heel"] = True
        if self.armed.get("heel"):
            g["heel"] = heel
        if self.mode == "laying" and rates is not None:
            lam = self.laying_speed(vals, rates) / self.U_c
            if not self.armed["laying"] and lam > self.arm:
                self.armed["laying"] = True
            if self.armed["laying"] or lam < -self.arm:
                # (unarmed and negative: a contact that cannot start laying; the loop sticks it)
                g["laying"] = lam
        elif self.mode == "stuck":
            kz = self.geom.vertical_curvature(vals) * self.R_c
            if not self.armed["flat"] and kz > self.arm:
                self.armed["flat"] = True
            if self.armed["flat"]:
                g["flat"] = kz
        return g

    def roll_sigma(self) -> float:
        """Where a roll cuts: ``roll_cells`` cells up from the contact (in sigma)."""
        return 1.0 - self.opt.roll_cells * self.geom.last_cell

    def heel(self, vals: np.ndarray) -> float:
        """The heel's event function: the height at the roll point above the contact, minus heel_tol (in R_c)."""
        z = float(self.geom.P(vals[:, [self.i["x2"]]], [self.roll_sigma()])[0, 0])
        return (z - self.h) / self.R_c - self.opt.heel_tol

    def indicator_at(self, key: str, vals: np.ndarray, rates_end: float | None) -> float:
        """One event function of an interpolated state (``rates_end``: dL/dt there, for ``laying``)."""
        if key == "touch":
            return self.geom.lowest_minimum(vals, self.h)[0] / self.R_c
        if key == "heel":
            return self.heel(vals)
        if key == "flat":
            return self.geom.vertical_curvature(vals) * self.R_c
        return float(vals[-1, self.i["U"]] * self.U0 - rates_end) / self.U_c

    @staticmethod
    def fired(g0: dict, g1: dict) -> list[str]:
        """The event functions that crossed zero downward between two states."""
        return [k for k in g1 if k in g0 and g0[k] >= 0.0 > g1[k]]

    # -- events -----------------------------------------------------------------------------------
    def apply(self, key: str, t: float, vals: np.ndarray) -> tuple[np.ndarray, BeltEvent, np.ndarray | None]:
        """Act on the event ``key`` located at t in the state ``vals``.

        Returns (the new nodal state, the event, the piece laid at once: nodal interpolant
        rows from the old contact up to the new one, or None).
        """
        L = float(vals[0, self.i["L"]])
        if key in ("laying", "flat"):
            mode = "stuck" if key == "laying" else "laying"
            self.set_mode(mode)
            return vals, BeltEvent("stick" if mode == "stuck" else "unstick", t, L, L), None
        zmin, s_min = self.geom.lowest_minimum(vals, self.h)
        s_roll = self.roll_sigma()
        if key == "touch" and s_min < s_roll:
            return self.cut(t, vals, s_min, "touchdown", 0.0)
        # a touch inside the roll zone, or a heel flat within heel_tol over it: the zone is laid
        # at once (the mesh does not resolve it), from the roll point if the thread descends
        # there towards the contact, else from the lowest point above it
        slope = float(self.geom.P(vals[:, [self.i["d2"]]], [s_roll])[0, 0])
        if slope > 0.0 and s_min < s_roll:
            return self.cut(t, vals, s_min, "roll", 0.0)
        return self.cut(t, vals, s_roll, "roll", min(slope, 0.0))

    def cut(self, t: float, vals: np.ndarray, sigma_cut: float, kind: str, slope: float):
        """Lay the thread below sigma_cut, remap the rest onto the mesh; the new contact starts stuck.

        ``slope``: the new contact's d_z (0 at a minimum of the height), kept as the laying
        mode's tangency row once it lays (a stuck contact's tangent is frozen).
        """
        i, geom = self.i, self.geom
        L = float(vals[0, i["L"]])
        V_before = geom.hanging_volume(vals)
        piece = geom.piece(vals, sigma_cut)
        vol = geom.piece_volume(vals, sigma_cut)
        new = geom.remap(vals, sigma_cut)
        z_cut = float(new[-1, i["x2"]])
        geom.make_consistent(new, self.h)
        V_after = geom.hanging_volume(new)
        L_after = float(new[0, i["L"]])
        # what the hanging thread lost goes to the belt: length and volume conserved by
        # construction (the piece's own integral differs from it by the remap error)
        new[:, i["Ll"]] = vals[0, i["Ll"]] + (L - L_after)
        new[:, i["Vl"]] = vals[0, i["Vl"]] + (V_before - V_after) / self.Q
        self.qs.c.dz.value = float(new[-1, i["d2"]]) if kind == "roll" else 0.0
        self.dz = float(self.qs.c.dz.value)
        self.set_mode("stuck")
        # the press: how far the new contact was above its height (a uniform stretch of the
        # thread by dL puts it there)
        ev = BeltEvent(kind, t, L_after, L, L - L_after, vol, V_before - V_after, abs(z_cut - self.h))
        return new, ev, piece
