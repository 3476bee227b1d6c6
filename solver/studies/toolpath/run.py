"""What the ``path`` case runs: read the tool path, lay it, measure it, write its tables.

The case (``cases/path.py``) holds the parameters and the results folder; this module the
rest (:func:`run_path`), and the rules that ``stitch --path`` shares with it: where a tool
path comes from (:func:`read_path`) and which height the thread is built at when the
file sets its own (:func:`thread_params`, :func:`check_heights`).
"""
from __future__ import annotations

import math
import time

import numpy as np

from solver.framework.params import ParameterError, as_dict, given
from solver.rod.parameters import si_given

#: rows of trace.csv and path.csv at most (the trace is thinned evenly beyond)
MAX_ROWS = 100_000


def read_path(p):
    """The tool path of ``p.gcode`` (with ``p.rapid``, ``p.ignore_z``) or of the built-in spec ``p.path``."""
    if getattr(p, "gcode", None) is not None:
        from solver.studies.toolpath.gcode import read_gcode
        return read_gcode(p.gcode, rapid=p.rapid, ignore_z=p.ignore_z)
    from solver.studies.toolpath.builtin import build
    return build(p.path)


def thread_params(p, tp):
    """``p`` with the height the thread is built at: the file's first Z when SI input leaves out --H-si."""
    from solver.studies.stitch_params import with_height
    if si_given(p) and p.H_si is None and tp.z_before_first_move is not None:
        return with_height(p, tp.z_before_first_move)
    return p


def check_heights(p, tp) -> None:
    """SI input needs --H-si unless the tool path sets Z before its first move; then the stitch rules.

    Raises:
        ParameterError: one line naming --H-si, or the thread's rule that is broken.
    """
    from solver.studies.stitch_params import check_base
    if si_given(p) and p.H_si is None and tp.z_before_first_move is None:
        raise ParameterError("SI input needs the fall height --H-si (m): the tool path sets no Z before its "
                             "first move")
    check_base(thread_params(p, tp))


def setup_of(p, ctx, tp):
    """The laying :class:`~solver.studies.toolpath.laying.Setup` of the parameters, and the thread's record."""
    from solver.framework.units import Scales
    from solver.gm.cli import law_from
    from solver.rod.parameters import disc_from, thread_from
    from solver.studies.toolpath.laying import Setup

    th, record = thread_from(thread_params(p, tp))
    sc = Scales(p.nu, p.g)
    return Setup(th, sc, th.H * sc.length, disc_from(p), ctx.petsc_options, law_from(p), p.h), record


def run_path(p, ctx) -> tuple[dict, dict]:
    """Lay the tool path of ``p`` with ``p.model`` and write ``trace.csv``, ``path.csv``, ``segments.csv``.

    Returns:
        (the summary without its pictures, the thread's record for ``params.json``).
    """
    from solver.studies.toolpath.laying import lay

    t0 = time.perf_counter()
    tp = read_path(p)
    setup, record = setup_of(p, ctx, tp)
    res = lay(tp, setup, p.model, **model_options(p, ctx))
    laid = res.pop("laid")
    warnings = res.pop("warnings")
    g = given(p)
    if p.gcode is not None and tp.z_before_first_move is not None and ("H_si" in g or "H" in g):
        flag = "--H-si" if "H_si" in g else "--H"
        warnings.append(f"{flag} was not used: the file sets the fall height (Z) before its first move")
    write_tables(ctx.out, laid, res["segments"])
    files = ["summary.json", "params.json", "segments.csv", "trace.csv", "path.csv"]
    if laid.write is not None:
        files += laid.write(ctx.out)
    timings = res.pop("timings")
    summary = {"model": p.model, "source": tp.source, "moves": len(tp.moves), **res,
               "wall_time_s": {**timings, "total": time.perf_counter() - t0},
               "params": {**as_dict(p), **record}, "warnings": warnings, "files": files}
    if p.model == "gm":
        summary["law"] = setup.law.describe()
    rod = summary.get("rod")
    if rod is not None and rod["status"] == "failed":
        summary.update(status="failed", reason=rod["reason"])
    return summary, record


def model_options(p, ctx) -> dict:
    """The laying model's own options: the rod's settings and progress bar (none for the GM)."""
    if p.model != "rod":
        return {}
    from solver.studies.toolpath.rod_laying import RodOptions
    return {"rod": RodOptions(tol=p.tol, order=p.order, ramp=p.ramp, blend=p.blend, corners=p.corners,
                              perturbation=p.perturbation), "progress": bool(ctx.progress)}


def check_rod(p, tp) -> None:
    """The rod lays at one fall height per run: a Z change is refused, naming its line.

    Raises:
        ParameterError: ``line N: ...`` at the first move whose height differs from the first move's.
    """
    if p.model != "rod":
        return
    from solver.framework.units import Scales
    q = thread_params(p, tp)
    default = q.H_si if si_given(q) else q.H * Scales(q.nu, q.g).length
    hs = tp.heights(default)
    for mv, h in zip(tp.moves, hs):
        if abs(h - hs[0]) > 1e-12 * hs[0]:
            where = f"line {mv.line}: " if mv.line else ""
            raise ParameterError(f"{where}a change of the fall height (Z = {1e3 * h:.4g} mm after {1e3 * hs[0]:.4g} "
                                 "mm): --model rod lays at one height per run (the belt scene's nozzle is fixed); "
                                 "use --model gm, or --ignore-z")


def write_tables(folder, laid, segs) -> None:
    """``trace.csv`` and ``path.csv`` (mm, thinned to :data:`MAX_ROWS`) and ``segments.csv``."""
    from solver.framework.results import write_columns

    n = laid.t.size
    stride = max(1, math.ceil(n / MAX_ROWS))
    rows = np.unique(np.concatenate([np.arange(0, n, stride), [n - 1]]))
    cols = {"t_s": laid.t[rows], "x_mm": 1e3 * laid.trace[rows, 0], "y_mm": 1e3 * laid.trace[rows, 1],
            "segment": laid.segment[rows]}
    if laid.radius is not None:
        cols["a_mm"] = 1e3 * laid.radius[rows]
    write_columns(folder / "trace.csv", cols)
    write_columns(folder / "path.csv", {"t_s": laid.t[rows], "x_mm": 1e3 * laid.nozzle[rows, 0],
                                        "y_mm": 1e3 * laid.nozzle[rows, 1], "segment": laid.segment[rows]})
    keys = ("index", "line", "kind", "length_si", "speed_si", "height_si", "U_c_si", "R_c_si", "V_over_U_c",
            "pattern", "settled", "period_si", "wavelength_si", "width_si", "settle_si", "laid_length_si")
    write_columns(folder / "segments.csv", {k: [np.nan if s[k] is None else s[k] for s in segs] for k in keys})


def _mm(x) -> str:
    return "-" if x is None else f"{1e3 * x:.4g} mm"


def _span(xs) -> str:
    if not xs:
        return "-"
    lo, hi = min(xs), max(xs)
    return f"{1e3 * lo:.3g} mm" if hi == lo else f"{1e3 * lo:.3g} to {1e3 * hi:.3g} mm"


def summary_text(s: dict) -> str:
    """The few lines the case prints: the path, the coils, each move (up to 12), the corners, the warnings."""
    segs, crn = s["segments"], s["corners"]
    lines = [f"path: {s['moves']} moves from {s['source']}, {_mm(s['path_length_si'])} in {s['duration_si']:.4g} s "
             f"({s['model']}); laid thread {_mm(s['laid_length_si'])}"]
    for c in s["coils"]:
        lines.append(f"  coil at H = {_mm(c['H_si'])}: U_c = {1e3 * c['U_c_si']:.5g} mm/s, R_c = {_mm(c['R_c_si'])}")
    for g in segs[:12]:
        lines.append(f"  move {g['index']}" + (f" (line {g['line']})" if g["line"] else "")
                     + f": {_mm(g['length_si'])} at {1e3 * g['speed_si']:.4g} mm/s, V/U_c = {g['V_over_U_c']:.4g}: "
                     + f"{g['pattern']}" + ("" if g["period_si"] is None else
                                            f", period {g['period_si']:.4g} s, wavelength {_mm(g['wavelength_si'])}")
                     + ("" if g["width_si"] is None else f", width {_mm(g['width_si'])}")
                     + ("" if g["settle_si"] is None else f", settled after {_mm(g['settle_si'])}"))
    if len(segs) > 12:
        lines.append(f"  ... {len(segs) - 12} more moves (summary.json, segments.csv)")
    if crn:
        ov = [c["overshoot_si"] for c in crn if c["overshoot_si"] is not None]
        st = [c["settle_si"] for c in crn if c["settle_si"] is not None]
        reach = [c["outer_reach_si"] for c in crn]
        lines.append(f"  {len(crn)} corner{'s' if len(crn) > 1 else ''}: outer reach {_span(reach)}, overshoot "
                     f"{_span(ov)}, settle {_span(st)}")
    rod = s.get("rod")
    if rod:
        how = (f"blended over {rod['blend_T_c']:g} T_c" if rod["corners"] == "blend" else
               "jumped (consistent restarts)")
        ev = ", ".join(f"{n} {k}s" for k, n in sorted(rod["events"].items())) or "no events"
        lines.append(f"  rod ({rod['cells']} P{rod['degree']} cells, tol {rod['tol']:g}): {rod['status']}, "
                     f"{rod['coiling_periods']:.4g} coiling periods in {rod['time_loop_s']:.3g} s "
                     f"({rod['wall_time_per_coiling_period_s']:.3g} s per period), {rod['steps']} steps, {ev}; "
                     f"velocity jumps {how}")
    for w in s.get("warnings", []):
        lines.append(f"  warning: {w}")
    return "\n".join(lines)
