"""The geometrical model checked against the rod it models: thresholds side by side.

The GM (seed eqs. 4-6, :mod:`solver.gm.model`) is run with up to three curvature laws:

* ``seed``: the seed's law with b = 0.715 (always);
* ``fitted``: the seed's law with the b fitted to our rod (``--kappa-fit DIR``, a
  ``kappa_fit`` results folder: its ``b``);
* ``table``: the tabulated law of the same folder (its ``kappa_table.csv``, read exactly as
  ``gm_orbit --kappa-table`` reads it).

For each law: the bifurcation diagram (:func:`solver.gm.analysis.diagram`, the code and
defaults of ``gm_bifurcation``: folds FP, period doublings PD, tori TR, symmetry breaking SB)
and the quasi-static sweeps up and down in v = V/U_c (:func:`solver.gm.analysis.sweep`, the
protocol and defaults of ``gm_sweep``). Next to them, the rod's own pattern intervals from a
``belt_ramp`` results folder (``--ramp DIR``, its ``intervals.json`` in gm_sweep's format).
Without ``--kappa-fit`` only the seed's law is run; without ``--ramp`` the rod's column says
it is absent. ``--H``, when given, must be the H of the folders (they must agree with each
other in any case); the GM itself does not depend on H (lengths in R_c, speeds in U_c).

The transitions of a sweep are placed half-way between the last value of one pattern and
the first of the next (resolution: half the sweep's step). The study is
:mod:`solver.studies.gm_check`.

Writes ``thresholds.csv`` (kind, direction, name, then v for each source: ``v_seed``,
``v_fitted``, ``v_table``, ``v_rod``; a source not run says so in its column), the same
table and every source's intervals, bifurcations and law in ``summary.json``, ``params.json``
and ``gm_check.png`` (the intervals of each source side by side against v).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import ClassVar

from postprocess import plot_folder
from solver.framework import registry
from solver.framework.params import POSITIVE, Range, as_dict, param
from solver.gm.cli import LawParams
from solver.gm.interrupt import interruptible


@dataclass(frozen=True)
class GMCheckParams(LawParams):
    """Parameters of ``gm_check``."""

    unused_fields: ClassVar[tuple[str, ...]] = ("b", "kappa_table")
    unused_why: ClassVar[str] = ("gm_check runs the seed's b = 0.715 and, with --kappa-fit, the fitted b and the "
                                 "tabulated law of that folder")

    H: float | None = param(None, "fall height of the compared rod runs (checked against the folders)",
                            "(nu^2/g)^(1/3)", range=POSITIVE, optional=True)
    kappa_fit: str | None = param(None, "kappa_fit results folder: adds its fitted b and its tabulated law",
                                  optional=True)
    ramp: str | None = param(None, "belt_ramp results folder: adds the rod's own pattern intervals", optional=True)
    points: int = param(201, "values of v in [0, 1] in each direction of the GM sweeps",
                        range=Range(2, 100001, False, False))
    plots: bool = param(True, "write the PNG picture")


def check(p: GMCheckParams) -> None:
    """The folders are readable results of the right cases and agree on H."""
    from solver.studies.gm_check import inputs
    inputs(p.kappa_fit, p.ramp, p.H)


def cost(p: GMCheckParams) -> float:
    """Rough run time [s]: per closed-form law 4 s (diagram) + 2.5 ms per sweep value; the table law ~7x.

    Measured on the 2-core machine at load 3-5: seed law alone 2.5-4 s (21 values), all three
    laws 44 s (201 values), of which the tabulated law (a 48-term series, evaluated by the
    GM's kernels term by term) takes about 35 s.
    """
    one = 4.0 + 2 * p.points * 0.0025
    return 2.0 + one * (0.01 / p.h) * (1 + (1 + 7) * (p.kappa_fit is not None))


@interruptible
def run(p: GMCheckParams, ctx: registry.RunContext) -> dict:
    """Run the GM with each law, read the rod's intervals, write the table and the picture."""
    from solver.framework.results import write_csv, write_json
    from solver.studies.gm_check import SOURCES, compare, inputs
    kf, rp, H = inputs(p.kappa_fit, p.ramp, p.H)
    t0 = time.perf_counter()
    sources, notes, rows = compare(kf, rp, p.points, p.h, progress=ctx.progress)
    cols = ["kind", "direction", "name"] + [f"v_{k}" for k in SOURCES]
    write_csv(ctx.out / "thresholds.csv", cols, ([r[c] for c in cols] for r in rows))
    write_json(ctx.out / "params.json", as_dict(p))
    summary = dict(case="gm_check", H=H, sources=sources, absent=notes, thresholds=rows,
                   resolution=dict(gm_sweep_step=1.0 / (p.points - 1),
                                   note="a transition is placed half-way between the last v of one pattern and "
                                        "the first of the next; bifurcations are located to |dv| < 1e-11"),
                   wall_time_s=time.perf_counter() - t0, params=as_dict(p),
                   files=["thresholds.csv", "params.json"])
    return plot_folder(ctx.out, "gm_check", summary, draw=p.plots)


registry.register("gm_check", "geometrical model vs the rod: thresholds with the seed's b, the fitted b and the "
                  "tabulated law, next to the rod's belt_ramp intervals", GMCheckParams, run,
                  terms=("geometrical_model",), check=check, cost=cost)
