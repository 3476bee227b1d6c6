"""What a thread lays along a tool path: the model-independent half.

A *laying model* is a function ``model(path, setup) -> Laid``: it takes the parsed tool
path (:class:`~solver.studies.toolpath.geometry.ToolPath`, SI) and the thread
(:class:`Setup`) and returns, per move, what is laid there (:class:`SegmentLaid`) and the
laid thread on the substrate in time (the trace). The geometrical model is one
(:func:`solver.studies.toolpath.gm_laying.lay_gm`, ``--model gm``); :data:`MODELS` maps
names to them, and another model (e.g. the rod on a moving substrate) plugs in by adding
its entry. Everything that follows from the trace and the path alone (the corners'
overshoot and settling, lengths, the records in SI and over R_c) is computed here, the
same for every model (:func:`lay`).

Definitions (SI, and over the R_c of the corner's outgoing move):

* *lateral offset*: the signed distance of the laid thread from the tool path, positive
  on the nozzle's left; a move's *width* is the extent (max minus min) of the lateral
  offset once settled, its *edges* the largest offsets on each side.
* *settle* (per move and per corner): the distance along the path, from the move's start,
  after which the envelope of the lateral offset (its min and max over a sliding window
  of one steady period) stays within 5 % of the steady width (plus 1e-3 R_c) of the
  steady values; None if that does not happen at least one period before the move ends
  ("too short to settle").
* *outer reach* of a corner: the largest distance from the tool path (the incoming and
  outgoing moves) of thread laid from half-way along the incoming move to the end of the
  outgoing move, on the outer side of the turn (the right of a left turn), points beyond
  the corner in the outer wedge counted by their distance to the corner.
* *overshoot* of a corner: how far the outer reach exceeds the steady edge on that side
  (the larger of the incoming and outgoing moves' settled edges): 0 when the corner lays
  nothing beyond the stitch's own edge, None when neither move settled.
"""
from __future__ import annotations

import importlib
import math
import time
from dataclasses import dataclass, field

import numpy as np

from solver.studies.toolpath.geometry import ToolPath, corners

#: laying models by name: "module:function" taking (path, setup) and returning a Laid
MODELS = {"gm": "solver.studies.toolpath.gm_laying:lay_gm", "rod": "solver.studies.toolpath.rod_laying:lay_rod"}

#: the settling tolerance of the definitions above (a fraction of the steady width)
SETTLE_FRACTION = 0.05


@dataclass
class Setup:
    """The thread and the numerics a laying model needs.

    Attributes:
        thread: the dimensionless :class:`~solver.rod.model.Thread` (its H is replaced per height).
        scales: the SI :class:`~solver.framework.units.Scales`.
        default_height: fall height of the moves without one (m), or None.
        disc: the FE discretisation of the coil solves.
        petsc_options: passed to the FE solves.
        law: the GM's curvature law.
        h: the GM's RK4 step (arc length, R_c).
        coils: coils already solved, by height (m, rounded): shared between runs.
        orbits: the GM's refined belt orbits (:class:`solver.gm.path.OrbitCache` by law and step).
        rods: the rod's steady coils (:class:`solver.rod.scenes.belt_io.CoilReference`) by height.
    """

    thread: object
    scales: object
    default_height: float | None
    disc: object
    petsc_options: dict = field(default_factory=dict)
    law: object = None
    h: float = 0.01
    coils: dict = field(default_factory=dict)
    orbits: dict = field(default_factory=dict)
    rods: dict = field(default_factory=dict)


@dataclass
class SegmentLaid:
    """What a model lays along one move (SI).

    Attributes:
        pattern: the stitch (:mod:`solver.gm.patterns` names, ``straight`` or ``not_settled``).
        settled: whether it settled at least one period before the move's end.
        period_si: s (None unless settled with a period).
        width_si, edge_left_si, edge_right_si: m (None unless settled).
        settle_si: distance along the path from the move's start until settled, m (None if not).
        phase_end: where in its period the stitch is when the move ends (0..1, from the last
            upward crossing of its mean lateral position; None if not settled).
        extra: model-specific keys for the record (method, signature, notes, ...).
    """

    pattern: str
    settled: bool
    extra: dict = field(default_factory=dict)
    period_si: float | None = None
    width_si: float | None = None
    edge_left_si: float | None = None
    edge_right_si: float | None = None
    settle_si: float | None = None
    phase_end: float | None = None

    @classmethod
    def from_shape(cls, shape, period_si, si, settle_si, extra: dict) -> SegmentLaid:
        """From a model's :class:`solver.gm.path.StitchShape` (with ``phase_end``), lengths through ``si``."""
        return cls(shape.pattern, shape.settled, extra, period_si, si(shape.width), si(shape.edge_left),
                   si(shape.edge_right), settle_si, shape.phase_end)


@dataclass
class Laid:
    """What a model returns: per move what it lays, the coils, and the trace.

    Attributes:
        segments: one :class:`SegmentLaid` per move, in path order.
        coils: the coil of each move (``solver.studies.stitch.Coil``, dimensionless).
        t: (n,) times of the trace's rows, s.
        trace: (n, 2) the laid thread on the substrate, m (row i laid at t[i]).
        nozzle: (n, 2) the nozzle's position at t, m (the tool path).
        segment: (n,) the move each row belongs to.
        warnings: the model's remarks.
        timings: wall times of its parts, s.
        radius: (n,) the laid thread's radius, m (None: the model has none).
        record: the model's own summary items (``summary.json``'s entry named after the model).
        write: writes the model's own files into a results folder, returns their names (or None).
    """

    segments: list
    coils: list
    t: np.ndarray
    trace: np.ndarray
    nozzle: np.ndarray
    segment: np.ndarray
    warnings: list = field(default_factory=list)
    timings: dict = field(default_factory=dict)
    radius: np.ndarray | None = None
    record: dict | None = None
    write: object = None


def model_function(name: str):
    """The laying function of a model name (:data:`MODELS`)."""
    mod, fn = MODELS[name].split(":")
    return getattr(importlib.import_module(mod), fn)


def coil_at(setup: Setup, H_m: float, where: str = ""):
    """The steady coil at fall height ``H_m`` (m): the FE coil ``stitch`` uses, solved once per height.

    Raises:
        SolveError: no steady coil there (the message names the height and ``where``).
    """
    from solver.errors import SolveError
    from solver.studies.stitch import solve_coil

    key = round(float(H_m), 12)
    if key not in setup.coils:
        th = setup.thread.with_(H=float(H_m) / setup.scales.length)
        try:
            setup.coils[key] = solve_coil(th, setup.disc, setup.petsc_options)[1]
        except SolveError as e:
            raise SolveError(f"no steady coiling solution at the fall height {1e3 * H_m:.4g} mm{where}, so nothing "
                             f"can be laid there (the nozzle may be too close to the substrate for a coil): {e}",
                             e.reason, e.residual, e.iterations) from None
    return setup.coils[key]


def lay(path: ToolPath, setup: Setup, model: str = "gm", **kw) -> dict:
    """Lay ``path`` with ``model`` and measure it: the records of ``summary.json`` and the tables.

    Returns:
        dict with ``segments`` and ``corners`` (lists of JSON-ready records), ``coils``,
        ``laid_length_si``, ``path_length_si``, ``duration_si``, ``U_c_si`` (the first move's),
        ``steps`` (the model's time steps, if it counts them), ``warnings``, ``timings``,
        the model's own record under its name (if it has one) and ``laid`` (the
        :class:`Laid` itself, for the tables). Other keyword arguments go to the model (e.g.
        ``u0``, the GM's start state; ``rod``, the rod's options).
    """
    t0 = time.perf_counter()
    laid = model_function(model)(path, setup, **kw)
    return measure(path, setup, laid, model, t0)


def measure(path: ToolPath, setup: Setup, laid: Laid, model: str, t0: float | None = None) -> dict:
    """The records of :func:`lay` from what a model laid (``t0``: when the laying started, for its wall time)."""
    t0 = time.perf_counter() if t0 is None else t0
    sc = setup.scales
    segs = []
    for i, (mv, sl, c) in enumerate(zip(path.moves, laid.segments, laid.coils)):
        U, R = c.U_c * sc.speed, c.R_c * sc.length
        rec = {"index": i, **mv.describe(), "length_si": mv.length, "speed_si": mv.speed,
               "duration_si": mv.duration, "height_si": c.H * sc.length, "U_c_si": U, "R_c_si": R,
               "V_over_U_c": mv.speed / U, "pattern": sl.pattern, "settled": sl.settled,
               "period_si": sl.period_si,
               "wavelength_si": None if sl.period_si is None else mv.speed * sl.period_si,
               "width_si": sl.width_si, "edge_left_si": sl.edge_left_si, "edge_right_si": sl.edge_right_si,
               "settle_si": sl.settle_si, "phase_end": sl.phase_end,
               "laid_length_si": U * mv.duration}
        for k in ("period", "wavelength", "width", "settle"):
            x = rec[f"{k}_si"]
            if k != "period":
                rec[f"{k}_over_R_c"] = None if x is None else x / R
        rec.update(sl.extra)
        segs.append(rec)
    crn = corner_records(path, laid, segs)
    warnings = list(path.warnings) + list(laid.warnings)
    fast = [s["index"] for s in segs if s["V_over_U_c"] >= 1.0]
    if fast and len(fast) == len(segs):
        warnings.append(f"every move is at or above the laying speed (V >= U_c; V/U_c from "
                        f"{min(s['V_over_U_c'] for s in segs):.3g}): the thread is dragged straight behind the nozzle "
                        "along the whole path, no stitch is laid (the GM has no periodic orbit there)")
    elif fast:
        warnings.append(f"{len(fast)} of {len(segs)} moves are at or above the laying speed (V >= U_c): "
                        f"moves {_ranges(fast)} lay the thread straight")
    unsettled = [s["index"] for s in segs if not s["settled"]]
    if unsettled:
        warnings.append(f"{len(unsettled)} of {len(segs)} moves are too short for the stitch to settle: "
                        f"moves {_ranges(unsettled)} (their pattern is 'not_settled')")
    timings = dict(laid.timings)
    steps = timings.pop("rk4_steps", None)
    timings["total"] = time.perf_counter() - t0
    out = {"segments": segs, "corners": crn, "coils": [c.si(sc) for c in _distinct(laid.coils)],
           "U_c_si": laid.coils[0].U_c * sc.speed, "R_c_si": laid.coils[0].R_c * sc.length,
           "laid_length_si": float(sum(s["laid_length_si"] for s in segs if s["laid_length_si"] is not None)),
           "path_length_si": path.length, "duration_si": path.duration, "steps": steps,
           "warnings": warnings, "timings": timings, "laid": laid}
    if laid.record is not None:
        out[model] = laid.record
        out["steps"] = laid.record.get("steps", steps)
    return out


def _distinct(coils):
    seen, out = set(), []
    for c in coils:
        if c.H not in seen:
            seen.add(c.H)
            out.append(c)
    return out


def _ranges(idx) -> str:
    out, i = [], 0
    while i < len(idx):
        j = i
        while j + 1 < len(idx) and idx[j + 1] == idx[j] + 1:
            j += 1
        out.append(f"{idx[i]}" if i == j else f"{idx[i]}-{idx[j]}")
        i = j + 1
    return ", ".join(out[:12]) + (" ..." if len(out) > 12 else "")


def corner_records(path: ToolPath, laid: Laid, segs: list) -> list[dict]:
    """Overshoot and settling at each corner of the path (definitions in the module docstring)."""
    out = []
    for c in corners(path):
        i = c["after"]
        a, b = path.moves[i], path.moves[i + 1]
        t_c = float(sum(m.duration for m in path.moves[:i + 1]))
        sel = ((laid.segment == i) & (laid.t >= t_c - 0.5 * a.duration)) | (laid.segment == i + 1)
        q = laid.trace[sel]
        turn = c["turn"]
        C = np.array(a.end)
        d_in = np.array([math.cos(a.heading_end), math.sin(a.heading_end)])
        d_out = np.array([math.cos(b.heading_start), math.sin(b.heading_start)])
        # the nearest point of the two moves (exact geometry), the side, the wedge beyond the corner
        da, sa, ta = a.nearest(q)
        db, sb, tb = b.nearest(q)
        first = da <= db
        dist = np.where(first, da, db)
        side = np.where(first, sa, sb)
        outer = side < 0 if turn > 0 else side > 0
        at_c = np.where(first, ta >= 1.0, tb <= 0.0)
        wedge = ((q - C) @ d_in > 0) & ((q - C) @ d_out < 0)
        outer = np.where(at_c, wedge, outer)
        reach = float(dist[outer].max()) if np.any(outer) else 0.0
        key = "edge_right_si" if turn > 0 else "edge_left_si"
        edges = [s[key] for s in (segs[i], segs[i + 1]) if s["settled"] and s[key] is not None]
        over = None if not edges else max(0.0, reach - max(edges))
        R = segs[i + 1]["R_c_si"]
        rec = {"after_segment": i, "line": b.line, "position_mm": [1e3 * C[0], 1e3 * C[1]],
               "angle_deg": math.degrees(abs(turn)), "interior_angle_deg": 180.0 - math.degrees(abs(turn)),
               "sense": "left" if turn > 0 else "right",
               "speed_in_si": a.speed, "speed_out_si": b.speed,
               "phase_in": segs[i]["phase_end"], "pattern_in": segs[i]["pattern"],
               "pattern_out": segs[i + 1]["pattern"],
               "outer_reach_si": reach, "overshoot_si": over, "settle_si": segs[i + 1]["settle_si"],
               "outer_reach_over_R_c": reach / R, "overshoot_over_R_c": None if over is None else over / R,
               "settle_over_R_c": None if segs[i + 1]["settle_si"] is None else segs[i + 1]["settle_si"] / R}
        if over is None:
            rec["note"] = "neither move settled: no steady edge to measure the overshoot from"
        if segs[i + 1]["settle_si"] is None:
            rec["note_settle"] = "the stitch had not settled when the outgoing move ended"
        out.append(rec)
    return out
