"""Which stitch will a nozzle and a belt lay? The pattern predictor and designer, in SI units.

Forward: ``stitch --nu 10 --Q-si 2e-9 --a0-si 5e-4 --H-si 0.03 --V-si 0.01`` gives the laying
speed U_c (m/s) of the steady coil at that height (FE rod, quasi-static, glued contact),
V/U_c, and the pattern the geometrical model (seed eqs. 4-6) lays when the belt is brought
up to V: its period (s), its wavelength along the belt and its width across it (m), with the
other patterns that coexist at V (reached by slowing the belt down, or from other starts)
and the hysteresis window. The chain and the scaling are in :mod:`solver.studies.stitch`: lengths
(nu^2/g)^(1/3), times (nu/g^2)^(1/3); the GM's lengths R_c and arc length U_c t. The run itself
is :func:`solver.studies.stitch_run.run_stitch`.

The thread is given as in the other rod cases: in SI (``--nu``, ``--H-si``, ``--a0-si``,
``--Q-si``), or dimensionless (``--H``, ``--a0``, ``--U0``) with ``--nu`` setting the SI scales
of the answer. The defaults are the project's default thread (H = 0.8, a0 = 0.03,
U0 = 0.003) with nu = 1e-2 m^2/s (17.4 mm, 0.65 mm, 1.84e-9 m^3/s) and a belt at 10 mm/s.

Inverse: ``stitch --design meanders --wavelength-si 2e-3 ...`` gives the belt speed (within
``--V-si-range``, default 0 to U_c) at which a belt brought up to speed lays that pattern
with that wavelength; with ``--design-height`` the height is chosen too, on a grid over
``--H-si-range``. Where several settings do, the one deepest inside the pattern's range of
belt speeds is returned (the largest margin in V/U_c to the nearest change of pattern) and
all are listed. Where none does, the run still succeeds (exit 0) and says so: ``found`` is
false and ``statement`` gives the wavelengths the pattern can have. Bad input (a pattern
that does not exist, a wavelength without ``--design``, ...) exits 2. On the default grid
of the GM's sweeps (``--gm-points 201``, steps of 0.005 in v) a belt that speeds up never
lays the W-pattern: past the alternating loops' fold it lands on the meanders (with steps
of 0.01 it lands on the W-pattern: both attract there). Designing one then finds no
setting, and ``stitch`` lists it among the coexisting patterns where it can occur.

Tool paths: ``stitch --path FILE|SPEC --want PATTERN [--width-si W]`` gives, for every move of a
G-code file (or a built-in path, as in the ``path`` case), the feed rates at which the GM lays
that stitch and nothing else at the move's height, chooses one (the move's own when it is
inside, else the nearest; with ``--width-si``, the one of that width) and writes the file
again with them (``designed.gcode``), checked by laying the designed path
(:func:`solver.studies.toolpath.design.run_path_design`).

Thin ice (:func:`solver.studies.stitch.thin_ice`): inertia (criterion U_c R_c^3/(nu a_c^2), and the
coil re-solved with inertia at this height, ``--inertia-check``), surface tension (criterion
gamma/(rho nu U_c); with ``--gamma-si`` the coil is also solved without it), a nozzle too
close for a coil (no steady coil: exit 2 naming ``--H-si``; a coil under two thread radii
wide: a warning), and the reliance on the GM alone. Each is in ``thin_ice`` and, when
crossed, in ``warnings``.

Writes ``summary.json``, ``params.json``, ``speeds.csv`` (the GM's patterns against belt speed
at this height: up, down, and the branches neither sweep meets), ``trace.csv`` (the deposited trace, m, belt frame),
``orbit.csv`` (the contact point over one period, m, nozzle frame), ``design.csv`` (with
``--design``: every setting found), ``stitch.png`` (the trace to scale, in mm) and
``speeds.png`` (pattern, wavelength and period against belt speed).
"""
from __future__ import annotations

from dataclasses import dataclass

from postprocess.folders import finish_case
from solver.framework import registry
from solver.framework.params import NONNEGATIVE, POSITIVE, ParameterError, Range, as_dict, given, param
from solver.studies.stitch import DESIGN_PATTERNS
from solver.studies.stitch_params import StitchBase, check_base, pair, with_height
from solver.studies.toolpath.design import WANTS


@dataclass(frozen=True)
class StitchParams(StitchBase):
    """Parameters of ``stitch``."""

    V_si: float = param(0.01, "belt speed", "m/s", range=NONNEGATIVE)
    design: str | None = param(None, "inverse question: the belt speed (with --design-height also the height) "
                               "at which this pattern is laid with --wavelength-si", choices=DESIGN_PATTERNS,
                               optional=True)
    wavelength_si: float | None = param(None, "wanted wavelength along the belt (with --design)", "m",
                                        range=POSITIVE, optional=True)
    V_si_range: tuple[float, ...] | None = param(None, "with --design: admissible belt speeds lo,hi "
                                                 "(default: 0 to U_c)", "m/s", range=NONNEGATIVE, optional=True)
    design_height: bool = param(False, "with --design: choose the height too, within --H-si-range (no --H-si)")
    H_si_range: tuple[float, ...] | None = param(None, "with --design-height: admissible heights lo,hi", "m",
                                                 range=POSITIVE, optional=True)
    H_points: int = param(25, "with --design-height: heights on the grid over --H-si-range",
                          range=Range(2, 2000, False, False))
    inertia_check: bool = param(True, "also solve the coil with inertia at this height and report the change")
    multistart: bool = param(True, "look for coexisting patterns from twelve other starting states too")
    periods: int = param(4, "periods of the deposited trace written and drawn", range=Range(1, 100, False, False))
    simulate: bool = param(False, "confirm the prediction with the time-dependent belt simulation (FE rod, "
                           "about a minute; its folder goes to simulation/)")
    simulate_periods: float = param(40.0, "with --simulate: the longest simulated run, in coiling periods",
                                    range=Range(1, 1e4, False, False))
    path: str | None = param(None, "a tool path to design (G-code file, or a built-in spec as in the path case): "
                             "with --want, the feed rate of every move (designed.gcode)", optional=True)
    want: str | None = param(None, "with --path: the stitch every move should lay", choices=WANTS, optional=True)
    width_si: float | None = param(None, "with --want: its width across the path", "m", range=POSITIVE,
                                   optional=True)
    rapid: float | None = param(None, "with --path: the speed of G0 moves in the file", "m/s", range=POSITIVE,
                                optional=True)


def check(p: StitchParams) -> None:
    """SI input; forward (--V-si), inverse (--design --wavelength-si) or a tool path (--path --want), never a mix."""
    g = given(p)
    if p.path is not None or {"want", "width_si", "rapid"} & g:
        from solver.studies.toolpath.design import check_path_design
        check_path_design(p)
        return
    if p.design is None:
        for name in ("wavelength_si", "V_si_range", "design_height", "H_si_range", "H_points"):
            if name in g:
                raise ParameterError(f"--{name.replace('_', '-')} is used only with --design PATTERN")
        check_base(p)
        return
    if "V_si" in g:
        raise ParameterError("--V-si and --design contradict each other: the design returns the belt speed "
                             "(give the admissible speeds as --V-si-range lo,hi)")
    if p.wavelength_si is None:
        raise ParameterError(f"--design {p.design} needs --wavelength-si (the wanted wavelength, m)")
    pair(p, "V_si_range", "m/s")
    if p.design_height:
        for name in ("H_si", "H"):
            if name in g:
                raise ParameterError(f"--{name.replace('_', '-')} and --design-height contradict each other: the "
                                     "height is designed within --H-si-range lo,hi")
        rng = pair(p, "H_si_range", "m")
        if rng is None:
            raise ParameterError("--design-height needs --H-si-range lo,hi (m)")
        check_base(with_height(p, rng[0]))
    else:
        for name in ("H_si_range", "H_points"):
            if name in g:
                raise ParameterError(f"--{name.replace('_', '-')} is used only with --design-height")
        check_base(p)


def cost(p: StitchParams) -> float:
    """Rough run time [s]: the coil (1.5 s), the inertia check (2 to 6 s), the GM sweeps (0.01 s per orbit)."""
    scale = p.cells * p.degree / 240
    fe = 1.5 * scale + (4.0 * scale if p.inertia_check else 0.0)
    if p.design_height:
        fe += 0.06 * scale * p.H_points
    return 3.0 + fe + 0.01 * 2 * p.gm_points * (0.01 / p.h) + (60.0 if p.simulate else 0.0)


def run(p: StitchParams, ctx: registry.RunContext) -> dict:
    """Predict (or design) with :func:`solver.studies.stitch_run.run_stitch`, write and report."""
    from solver.studies.stitch_run import run_stitch, summary_text

    if p.path is not None:
        from solver.studies.toolpath.design import path_design_text as summary_text
        from solver.studies.toolpath.design import run_path_design as run_stitch
    out, record = run_stitch(p, ctx)
    return finish_case(ctx.out, "stitch", {**as_dict(p), **record}, out, draw=p.plots, text=summary_text)


registry.register("stitch", "which stitch a nozzle and a belt lay, in SI units (FE coil + geometrical model); "
                  "--design: the setting for a wanted pattern and wavelength",
                  StitchParams, run, terms=("gravity", "stretching", "bending", "twist", "surface_tension (optional)",
                                            "inertia (check)", "geometrical_model"),
                  check=check, cost=cost)
