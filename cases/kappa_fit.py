r"""The seed's curvature law fitted to our rod's belt runs (seed eq. 3, Fig. 3).

The contact-point time series of translated coiling, (r, phi, kappa) in units of the
steady-coiling radius R_c (r the distance from the nozzle's vertical, phi the angle from the
radial direction to the trace tangent, kappa the signed curvature of the deposited trace at
the contact), are fitted with the seed's law

.. math::

    \kappa R_c = \sqrt{r/R_c}\,\bigl(1 + A(\phi)\,r/R_c\bigr)\sin\phi, \qquad
    A(\phi) = \frac{b^2\cos\phi}{1 - b\cos\phi}

(seed: b = 0.715 from DVR runs at H = 0.6, 0 < V/U_c < 0.4). The numerics are in
:mod:`solver.kappa`: weights by time step, one weight per run, the standard error of b from
cluster-robust least squares (blocks of one period, and whole runs), the collapse of the
seed's Fig. 3, and a tabulated law.

``--runs DIR1,DIR2,...`` fits existing ``belt`` results folders (comma-separated; each must
be a ``belt`` folder with summary.json and contact.csv; trace.csv, when present, serves to
cross-check the kappa column against the curvature of the laid trace). All runs must be of
one thread (same H, a0, U0). In this version ``--runs`` is required: the case does not run
the belt simulations itself (without it: a one-line error, exit 2).

Writes ``summary.json`` (``b``, ``b_uncertainty`` and its parts, ``fit_rms_residual`` (units
1/R_c), ``collapse_rms``, ``samples``, ``R_c``, ``U_c``, ``V_over_U_c``, the runs, the trace
cross-check, the table's range of trust), ``samples.csv`` (run, V_over_U_c, t, block,
weight, r, phi, kappa in units of R_c, the fitted law, the rescaled curvature of Fig. 3),
``kappa_table.csv`` (r, phi, kappa on a grid: ``gm_orbit --kappa-table kappa_table.csv``
runs the GM with it), ``params.json``, ``collapse.png`` and ``samples_plane.png``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from postprocess import plot_folder
from solver import registry
from solver.params import ParameterError, Range, as_dict, param

#: the file gm_check and gm_orbit --kappa-table read
TABLE_FILE = "kappa_table.csv"


@dataclass(frozen=True)
class KappaFitParams:
    """Parameters of ``kappa_fit``."""

    runs: str | None = param(None, "belt results folders to fit, comma-separated (DIR1,DIR2,...)", optional=True)
    table_modes: int = param(4, "Fourier modes sin(n phi), n = 1..N, of the tabulated law's correction to "
                             "the seed law (fitted with it; 0: the fitted seed law alone)",
                             range=Range(0, 12, False, False))
    plots: bool = param(True, "write the PNG pictures")


def run_folders(p: KappaFitParams) -> list[Path]:
    """The folders of ``--runs`` (entries stripped; empty entries and repeats refused)."""
    names = [s.strip() for s in (p.runs or "").split(",")]
    if any(not n for n in names):
        raise ParameterError(f"--runs: empty entry in {p.runs!r} (give DIR1,DIR2,...)")
    paths = [Path(n) for n in names]
    seen = set()
    for q in paths:
        key = q.resolve()
        if key in seen:
            raise ParameterError(f"--runs: {q} is given twice")
        seen.add(key)
    return paths


def check(p: KappaFitParams) -> None:
    """Every folder of ``--runs`` is a readable belt run (that they are of one thread: in the fit)."""
    if p.runs is None:
        return
    from solver.kappa import read_belt_run
    for q in run_folders(p):
        try:
            read_belt_run(q)
        except ValueError as e:
            raise ParameterError(f"--runs {e}") from None


def run(p: KappaFitParams, ctx: registry.RunContext) -> dict:
    """Fit the runs of ``--runs`` and write the results."""
    from solver.kappa import fit_folders
    if p.runs is None:
        raise ParameterError("--runs: give the belt results folders to fit (DIR1,DIR2,...)")
    t0 = time.perf_counter()
    try:
        fit = fit_folders(run_folders(p), p.table_modes)
    except ValueError as e:
        raise ParameterError(f"--runs: {e}") from None
    return write_results(ctx.out, fit, p, time.perf_counter() - t0)


def write_results(out: Path, fit, p: KappaFitParams, wall: float) -> dict:
    """Write the files of a :class:`solver.kappa.KappaFit` into ``out``; returns the summary."""
    from solver.kappa import SEED_B, seed_form
    from solver.results import write_columns, write_json
    sm, f, tab = fit.samples, fit.fit, fit.table
    runs = fit.runs
    vr = np.array([runs[j].V_over_U_c for j in sm.run])
    k_fit, _, _ = seed_form(sm.r, sm.phi, f.b)
    write_columns(out / "samples.csv", dict(run=sm.run, V_over_U_c=vr, t=sm.t, block=sm.block, weight=sm.weight,
                                            r=sm.r, phi=sm.phi, kappa=sm.kappa, kappa_fit=k_fit,
                                            kappa_table=tab.law(sm.r, sm.phi), collapse=fit.collapse_y))
    write_columns(out / TABLE_FILE, dict(r=tab.r, phi=tab.phi, kappa=tab.kappa))
    write_json(out / "params.json", as_dict(p))
    run_rows = [dict(folder=r.source, V_over_U_c=r.V_over_U_c, pattern=r.pattern, period=r.period,
                     measure_from=r.measure_from, samples=int(np.sum(sm.run == j)), b=fit.b_per_run[j],
                     trace_check=fit.trace_checks[j]) for j, r in enumerate(runs)]
    summary = dict(
        case="kappa_fit", b=f.b, b_uncertainty=f.uncertainty, b_uncertainty_blocks=f.uncertainty_blocks,
        b_uncertainty_runs=f.uncertainty_runs, b_uncertainty_iid=f.uncertainty_iid,
        uncertainty_method=("cluster-robust least squares: the larger of the standard errors with clusters of one "
                            "period of each run and with whole runs (the latter with >= 3 runs); "
                            "b_uncertainty_iid counts every sample as independent (for comparison only)"),
        b_seed=SEED_B, newton_step=f.newton_step, fit_rms_residual=f.rms, fit_rms_relative=f.rms_relative,
        seed_b_rms_residual=fit.seed_rms, collapse_rms=fit.collapse_rms,
        collapse_excluded=int(np.sum(~fit.collapse_used)), samples=sm.size, blocks=f.blocks,
        R_c=fit.R_c, U_c=fit.U_c, Omega_c=fit.Omega_c, H=fit.thread["H"], a0=fit.thread["a0"],
        U0=fit.thread["U0"], V_over_U_c=[r.V_over_U_c for r in runs], runs=run_rows,
        table=dict(file=TABLE_FILE, modes=p.table_modes, b=tab.b, rms_residual=tab.rms,
                   interpolation_rms=tab.projection_rms, interpolation_max=tab.projection_max,
                   trusted=tab.trusted, correction_max_inside=tab.correction_max_inside,
                   correction_max_outside=tab.correction_max_outside,
                   outside=("outside the trusted box (and its mirror phi -> -phi) the table is the seed law "
                            "with b = table.b plus the extrapolated low-order correction; beyond the grid's r_max "
                            "the series is extrapolated in powers of r"),
                   r_max=float(tab.r.max())),
        units="r, 1/kappa in R_c; t in (nu/g^2)^(1/3)", warnings=list(fit.warnings), wall_time_s=wall,
        params=as_dict(p), files=["samples.csv", TABLE_FILE, "params.json"])
    return plot_folder(out, "kappa_fit", summary, draw=p.plots)


registry.register("kappa_fit", "the seed's curvature law kappa(r, phi): fit of b, collapse and a tabulated law "
                  "from belt runs", KappaFitParams, run, terms=(), check=check)
