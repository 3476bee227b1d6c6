"""What a nozzle that follows a printer's tool path lays on a fixed substrate.

``path --gcode FILE`` (or ``--path SPEC``, a built-in line, circle or zigzag; without either, a
square zigzag of four moves, :data:`DEFAULT_PATH`) with the thread
in SI units (``--nu``, ``--H-si``, ``--a0-si``, ``--Q-si``, as ``stitch``) or in the package's
units (``--H``, ``--a0``, ``--U0``, with ``--nu`` setting the SI scales, since the path is in
millimetres). Each move is laid at its fall height (the file's Z, else ``--H-si``/``--H``),
whose FE steady coil gives U_c and R_c there; the laying model (``--model gm``: the
geometrical model with the substrate moving at minus the nozzle's velocity,
:mod:`solver.gm.path`) gives, per move, the stitch laid once settled (pattern, period,
wavelength, width) and how far along the move it took to settle, and per corner the
overshoot beyond the stitch's edge and the settling distance
(:mod:`solver.studies.toolpath.laying` defines them).

Heights: a G-code ``Z`` is the nozzle's height above the substrate, i.e. the fall height,
from the move that carries it on. ``--H-si`` (or ``--H``) is the height of the moves before
the file's first ``Z``; when the file sets ``Z`` before its first move, ``--H-si`` may be
left out (given anyway, it is unused and a warning says so). ``--ignore-z`` skips the Z
words: every move is then at ``--H-si`` (for printer files whose Z is a layer height).

Writes ``summary.json`` (``model``, ``U_c_si``, ``segments``, ``corners``, ``laid_length_si``,
``wall_time_s``, ``params``, ``warnings``, ...; SI lengths in metres), ``segments.csv``,
``trace.csv`` (the laid thread on the substrate: t_s, x_mm, y_mm, segment), ``path.csv``
(the nozzle at the same times), ``params.json`` and the pictures ``path.png``, ``path.svg``
(the tool path and the laid thread over it, coloured by pattern) and ``laying.gif`` (the
laying, animated).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from postprocess import plot_folder
from solver.framework import registry
from solver.framework.params import POSITIVE, ParameterError, Range, as_dict, exclusive, given, param
from solver.gm.cli import LawParams
from solver.rod.parameters import DiscParams, ThreadParams, si_given

#: rows of trace.csv and path.csv at most (the trace is thinned evenly beyond)
MAX_ROWS = 100_000
#: the path without --gcode or --path: V/U_c = 0.41 with the default thread (U_c = 24 mm/s at 17.4 mm)
DEFAULT_PATH = "zigzag:corner=90,leg=0.03,legs=4,speed=0.01"


@dataclass(frozen=True)
class PathParams(ThreadParams, DiscParams, LawParams):
    """Parameters of ``path``."""

    unused_fields: ClassVar[tuple[str, ...]] = ("inertia", "contact")
    unused_why: ClassVar[str] = "the coil is the seed's quasi-static glued one, as in stitch"

    h: float = param(0.01, "RK4 step of the GM along the path (and of the shooting mesh of its orbits)",
                     "R_c (arc length)", range=Range(1e-4, 0.1, False, False))
    H_si: float | None = param(None, "fall height (SI input) of the moves before the file's first Z; may be left "
                               "out when the file sets Z before its first move", "m", range=POSITIVE, optional=True)
    gcode: str | None = param(None, "G-code file of the tool path (G0/G1/G2/G3 in XY, mm or inches; Z = fall "
                              "height; see README 'Tool paths')", optional=True)
    path: str | None = param(DEFAULT_PATH, "a built-in path instead of a file (m, m/s, degrees): "
                             "line:length=L,speed=V[,angle=A] | circle:radius=R,speed=V[,turns=N,angle=A,sense=cw] | "
                             "zigzag:corner=C,leg=L,speed=V[,legs=N,angle=A] (C: change of heading at each corner); "
                             "the default is alternating loops round three square corners with the default thread",
                             optional=True)
    rapid: float | None = param(None, "speed of G0 (rapid) moves; G0 is refused without it", "m/s",
                                range=POSITIVE, optional=True)
    ignore_z: bool = param(False, "skip the file's Z words: every move at --H-si/--H (Z as a printer's layer height)")
    model: str = param("gm", "the laying model: gm (the geometrical model with a moving substrate)", choices=("gm",))
    nu: float | None = param(1e-2, "kinematic viscosity (sets the SI scales; SI thread input must give it)",
                             "m^2/s", range=POSITIVE, optional=True)
    frames: int = param(36, "frames of the laying animation (laying.gif, 12 per second)",
                        range=Range(2, 600, False, False))
    plots: bool = param(True, "write the pictures (path.png, path.svg, laying.gif)")


def read_path(p: PathParams):
    """The :class:`~solver.studies.toolpath.geometry.ToolPath` the parameters name."""
    if p.gcode is not None:
        from solver.studies.toolpath.gcode import read_gcode
        return read_gcode(p.gcode, rapid=p.rapid, ignore_z=p.ignore_z)
    from solver.studies.toolpath.builtin import build
    return build(p.path)


def _thread_params(p: PathParams, tp):
    """The parameters with the height the thread is built at (the file's first Z when --H-si is left out)."""
    from solver.studies.stitch_params import with_height
    if si_given(p) and p.H_si is None and tp.z_before_first_move is not None:
        return with_height(p, tp.z_before_first_move)
    return p


def check(p: PathParams) -> None:
    """One tool path (file or spec) that can be read; the thread as in ``stitch``; --rapid/--ignore-z with a file."""
    from solver.studies.stitch_params import check_base
    g = given(p)
    exclusive(p, "gcode", "path", why="one tool path per run")
    if p.gcode is None and not p.path:
        raise ParameterError("--path: give a built-in path (e.g. line:length=0.2,speed=0.028) or --gcode FILE")
    for name in ("rapid", "ignore_z"):
        if name in g and p.gcode is None:
            raise ParameterError(f"--{name.replace('_', '-')} is used only with --gcode")
    tp = read_path(p)
    if si_given(p) and p.H_si is None:
        if tp.z_before_first_move is None:
            raise ParameterError("SI input needs the fall height --H-si (m): the tool path sets no Z before its "
                                 "first move")
    check_base(_thread_params(p, tp))


def cost(p: PathParams) -> float:
    """Rough run time [s]: imports and pictures (5 s), one coil per height (2 s each, at least one)."""
    return 8.0


def run(p: PathParams, ctx: registry.RunContext) -> dict:
    """Lay the path, measure it, write the tables and the summary."""
    from solver.framework.results import write_json
    from solver.framework.units import Scales
    from solver.gm.cli import law_from
    from solver.rod.parameters import disc_from, thread_from
    from solver.studies.toolpath.laying import Setup, lay

    t0 = time.perf_counter()
    tp = read_path(p)
    pt = _thread_params(p, tp)
    th, record = thread_from(pt)
    sc = Scales(p.nu, p.g)
    default_H = th.H * sc.length
    setup = Setup(th, sc, default_H, disc_from(p), ctx.petsc_options, law_from(p), p.h)
    res = lay(tp, setup, p.model)
    laid = res.pop("laid")
    warnings = res.pop("warnings")
    if p.gcode is not None and tp.z_before_first_move is not None and ("H_si" in given(p) or "H" in given(p)):
        flag = "--H-si" if "H_si" in given(p) else "--H"
        warnings.append(f"{flag} was not used: the file sets the fall height (Z) before its first move")
    _write_tables(ctx.out, laid, res["segments"])
    t_end = time.perf_counter()
    timings = res.pop("timings")
    summary = {"model": p.model, "source": tp.source, "moves": len(tp.moves), **res,
               "wall_time_s": {**timings, "total": t_end - t0},
               "params": {**as_dict(p), **record}, "law": setup.law.describe(), "warnings": warnings,
               "files": ["summary.json", "params.json", "segments.csv", "trace.csv", "path.csv"]}
    write_json(ctx.out / "params.json", {**as_dict(p), **record})
    summary = plot_folder(ctx.out, "path", summary, draw=p.plots)
    _print(summary)
    return summary


def _write_tables(folder, laid, segs):
    from solver.framework.results import write_columns

    n = laid.t.size
    stride = max(1, math.ceil(n / MAX_ROWS))
    rows = np.unique(np.concatenate([np.arange(0, n, stride), [n - 1]]))
    write_columns(folder / "trace.csv", {"t_s": laid.t[rows], "x_mm": 1e3 * laid.trace[rows, 0],
                                         "y_mm": 1e3 * laid.trace[rows, 1], "segment": laid.segment[rows]})
    write_columns(folder / "path.csv", {"t_s": laid.t[rows], "x_mm": 1e3 * laid.nozzle[rows, 0],
                                        "y_mm": 1e3 * laid.nozzle[rows, 1], "segment": laid.segment[rows]})
    keys = ("index", "line", "kind", "length_si", "speed_si", "height_si", "U_c_si", "R_c_si", "V_over_U_c",
            "pattern", "settled", "period_si", "wavelength_si", "width_si", "settle_si")
    write_columns(folder / "segments.csv", {k: [np.nan if s[k] is None else s[k] for s in segs] for k in keys})


def _mm(x) -> str:
    return "-" if x is None else f"{1e3 * x:.4g} mm"


def _span(xs) -> str:
    if not xs:
        return "-"
    lo, hi = min(xs), max(xs)
    return f"{1e3 * lo:.3g} mm" if hi == lo else f"{1e3 * lo:.3g} to {1e3 * hi:.3g} mm"


def _print(s: dict) -> None:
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
    for w in s.get("warnings", []):
        lines.append(f"  warning: {w}")
    print("\n".join(lines))


registry.register("path", "what a nozzle following a tool path (G-code or a built-in path) lays on a fixed substrate, "
                  "in SI units (FE coil per height + geometrical model with a moving substrate)",
                  PathParams, run, terms=("gravity", "stretching", "bending", "twist", "geometrical_model"),
                  check=check, cost=cost)
