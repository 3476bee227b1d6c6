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
(:mod:`solver.studies.toolpath.laying` defines them). The run itself is
:func:`solver.studies.toolpath.run.run_path`.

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

from dataclasses import dataclass
from typing import ClassVar

from postprocess.folders import finish_case
from solver.framework import registry
from solver.framework.params import POSITIVE, ParameterError, Range, as_dict, exclusive, given, param
from solver.gm.cli import LawParams
from solver.rod.parameters import DiscParams, ThreadParams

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
    model: str = param("gm", "the laying model: gm (the geometrical model with a moving substrate) or rod (the FE "
                       "rod of belt, its substrate following the path; one fall height per run)", choices=("gm", "rod"))
    tol: float = param(1e-5, "--model rod: relative local error tolerance of the time steps (as belt's)",
                       range=Range(1e-10, 1e-2, False, False))
    order: int = param(3, "--model rod: BDF order", range=Range(1, 5, False, False))
    ramp: float | None = param(None, "--model rod: start-up ramp from rest, in coiling periods (default belt's, "
                               "max(1, 2 V/U_c) for the first move)", range=Range(0, 100, True, False), optional=True)
    corners: str = param("blend", "--model rod: how a velocity jump (corner, feed change) is gone through: blend "
                         "(C2, over --blend) or jump (a consistent restart)", choices=("blend", "jump"))
    blend: float = param(0.05, "--model rod: the C2 blend of a velocity jump, in coiling periods (a printer's "
                         "acceleration limit)", range=Range(0, 10, True, False))
    perturbation: float = param(1e-3, "--model rod: size of the start's perturbation of the coil, in R_c",
                                range=Range(0, 0.1, False, False))
    nu: float | None = param(1e-2, "kinematic viscosity (sets the SI scales; SI thread input must give it)",
                             "m^2/s", range=POSITIVE, optional=True)
    frames: int = param(36, "frames of the laying animation (laying.gif, 12 per second)",
                        range=Range(2, 600, False, False))
    plots: bool = param(True, "write the pictures (path.png, path.svg, laying.gif)")


def check(p: PathParams) -> None:
    """One tool path (file or spec) that can be read; the thread as in ``stitch``; --rapid/--ignore-z with a file."""
    from solver.studies.toolpath.run import check_heights, check_rod, read_path
    g = given(p)
    exclusive(p, "gcode", "path", why="one tool path per run")
    if p.gcode is None and not p.path:
        raise ParameterError("--path: give a built-in path (e.g. line:length=0.2,speed=0.028) or --gcode FILE")
    for name in ("rapid", "ignore_z"):
        if name in g and p.gcode is None:
            raise ParameterError(f"--{name.replace('_', '-')} is used only with --gcode")
    tp = read_path(p)
    check_heights(p, tp)
    check_rod(p, tp)


def cost(p: PathParams) -> float:
    """Rough run time [s]: imports and pictures (5 s), one coil per height (2 s each, at least one)."""
    return 8.0


def run(p: PathParams, ctx: registry.RunContext) -> dict:
    """Lay the path with :func:`solver.studies.toolpath.run.run_path`, write and report."""
    from solver.studies.toolpath.run import run_path, summary_text

    summary, record = run_path(p, ctx)
    return finish_case(ctx.out, "path", {**as_dict(p), **record}, summary, draw=p.plots, text=summary_text)


registry.register("path", "what a nozzle following a tool path (G-code or a built-in path) lays on a fixed substrate, "
                  "in SI units (FE coil per height + geometrical model with a moving substrate)",
                  PathParams, run, terms=("gravity", "stretching", "bending", "twist", "geometrical_model"),
                  check=check, cost=cost)
