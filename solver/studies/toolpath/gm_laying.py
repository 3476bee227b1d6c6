"""The geometrical model as a laying model (``--model gm``): SI tool path in, SI laid thread out.

Each move is laid at its fall height, whose steady coil (the FE coil ``stitch`` uses:
quasi-static, glued contact; solved once per height, :func:`~solver.studies.toolpath.laying.coil_at`)
sets the GM's scales there: lengths in R_c, arc length s = U_c t, speed v = V/U_c. The move
becomes a :class:`~solver.gm.path.Leg` (a line, or an arc turning at the nozzle's rate),
all legs are integrated in one compiled call from the steady coil at the first move's start
(:func:`solver.gm.path.integrate_path`), and each leg's settled part is named in its own
frame (:func:`solver.gm.path.classify_leg`). A move at or above the laying speed
(V >= U_c) has no periodic orbit in the GM: it is integrated at v = 1 (the straight
pattern, whose fixed points exist only there) and reported as ``straight``.
"""
from __future__ import annotations

import math
import time

import numpy as np

from solver.gm.path import Leg, OrbitCache, classify_leg, coil_start, integrate_path
from solver.studies.toolpath.geometry import ToolPath
from solver.studies.toolpath.laying import Laid, SegmentLaid, Setup, coil_at


def legs_of(path: ToolPath, coils, sc) -> list[Leg]:
    """The GM legs of the moves, each in the units of its own coil."""
    legs, R_prev = [], None
    for mv, c in zip(path.moves, coils):
        U, R = c.U_c * sc.speed, c.R_c * sc.length
        legs.append(Leg(length=mv.duration * U / R, v=min(mv.speed / U, 1.0), alpha=mv.heading_start + math.pi,
                        omega=mv.turn_rate * R / U, scale=1.0 if R_prev is None else R_prev / R))
        R_prev = R
    return legs


def lay_gm(path: ToolPath, setup: Setup, u0=None) -> Laid:
    """Lay ``path`` with the geometrical model (module docstring).

    Args:
        u0: the start state (x, y, theta) in the nozzle frame, units R_c of the first move
            (default: the steady coil, :func:`solver.gm.path.coil_start`).
    """
    from solver.gm.curvature import seed_law

    sc = setup.scales
    law = setup.law or seed_law()
    t0 = time.perf_counter()
    heights = path.heights(setup.default_height)
    coils = [coil_at(setup, H, f" (move {i}" + (f", line {mv.line})" if mv.line else ")"))
             for i, (mv, H) in enumerate(zip(path.moves, heights))]
    t1 = time.perf_counter()
    legs = legs_of(path, coils, sc)
    tr = integrate_path(legs, law, setup.h, u0=coil_start(legs[0].alpha) if u0 is None else u0)
    t2 = time.perf_counter()
    cache = setup.orbits.setdefault((law.code, tuple(law.params), setup.h), OrbitCache(law, setup.h))
    segs = []
    for j, (mv, c) in enumerate(zip(path.moves, coils)):
        lp = classify_leg(tr, j, law, cache)
        U, R = c.U_c * sc.speed, c.R_c * sc.length
        v_true = mv.speed / U
        per = None if lp.T is None else lp.T * R / U

        def si(x, R=R):
            return None if x is None else float(x) * R

        extra = {"method": lp.method, "symmetric": lp.symmetric, "signature": lp.signature,
                 "gm": {"v": v_true, "period_R_c": lp.T, "width_R_c": lp.width, "settle_arc_length_R_c": lp.s_settle}}
        if lp.note:
            extra["note"] = lp.note
        if lp.heading_for:
            extra["heading_for"] = lp.heading_for
        segs.append(SegmentLaid.from_shape(lp, per, si, None if lp.s_settle is None else v_true * lp.s_settle * R,
                                           extra))
    t3 = time.perf_counter()
    # the laid thread in SI: q = P(t) + R_c r(s), row by row in each leg's units
    n = tr.u.shape[0]
    t = np.empty(n)
    P = np.empty((n, 2))
    q = np.empty((n, 2))
    T0 = 0.0
    for j, (mv, c) in enumerate(zip(path.moves, coils)):
        U, R = c.U_c * sc.speed, c.R_c * sc.length
        r = tr.rows(j)
        rows = np.arange(r.start if j == 0 else r.start + 1, r.stop)
        tl = (tr.s[rows] - tr.s[r.start]) * R / U
        t[rows] = T0 + tl
        P[rows] = mv.position(tl)
        q[rows] = P[rows] + R * tr.u[rows, :2]
        T0 += mv.duration
    t4 = time.perf_counter()
    return Laid(segs, coils, t, q, P, tr.leg.copy(), [],
                {"coils": t1 - t0, "gm_integration": t2 - t1, "gm_classification": t3 - t2, "trace": t4 - t3,
                 "rk4_steps": int(n - 1)})
