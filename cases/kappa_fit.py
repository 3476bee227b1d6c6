r"""The seed's curvature law fitted to our rod's belt runs (seed eq. 3, Fig. 3).

The contact-point time series of translated coiling, (r, phi, kappa) in units of the
steady-coiling radius R_c (r the distance from the nozzle's vertical, phi the angle from the
radial direction to the trace tangent, kappa the signed curvature of the deposited trace at
the contact), are fitted with the seed's law

.. math::

    \kappa R_c = \sqrt{r/R_c}\,\bigl(1 + A(\phi)\,r/R_c\bigr)\sin\phi, \qquad
    A(\phi) = \frac{b^2\cos\phi}{1 - b\cos\phi}

(seed: b = 0.715 from DVR runs at H = 0.6, 0 < V/U_c < 0.4). The numerics are in
:mod:`solver.studies.kappa`: weights by time step, one weight per run, the standard error of b from
cluster-robust least squares (blocks of one period, and whole runs), the collapse of the
seed's Fig. 3, and a tabulated law.

Without ``--runs`` the case runs the belt simulations itself: translated coiling of the
thread ``--H``, ``--a0``, ``--U0`` (default the seed's H = 0.6) at the belt speeds
``--v-list`` (V/U_c, default the seed's range: 0.05 to 0.40 in steps of 0.05; where the
loops touch down the contact model lays arches and rolls and the run goes on), each from
the steady coil as ``belt`` does, measured on ``--measure-periods`` periods
(:func:`solver.studies.kappa_runs.belt_runs`); their folders are kept under ``runs/`` of the
results folder. A run that does not settle onto translated coiling is left out of the fit
(with a warning naming its pattern).

``--runs DIR1,DIR2,...`` fits existing ``belt`` results folders instead (comma-separated; each
must be a ``belt`` folder with summary.json and contact.csv; trace.csv, when present,
serves to cross-check the kappa column against the curvature of the laid trace). All runs
must be of one thread (same H, a0, U0); the simulation flags are then refused.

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
from solver.framework import registry
from solver.framework.params import ParameterError, Range, as_dict, param
from solver.rod.parameters import LEN, BeltThreadParams, check_belt_params
from solver.studies.kappa import TABLE_FILE


@dataclass(frozen=True)
class KappaFitParams(BeltThreadParams):
    """Parameters of ``kappa_fit``."""

    H: float = param(0.6, "fall height (the seed fits at 0.6)", LEN, range=Range(0.2, 2.0, False, False))
    runs: str | None = param(None, "belt results folders to fit, comma-separated (DIR1,DIR2,...), instead of "
                             "simulating", optional=True)
    v_list: str = param("0.05,0.1,0.15,0.2,0.25,0.3,0.35,0.4",
                        "belt speeds V/U_c of the simulated translated-coiling runs, comma-separated, each in (0, 0.4]")
    periods: float = param(40.0, "longest run at one speed, in coiling periods", range=Range(1, 1e4, False, False))
    measure_periods: int = param(6, "periods of each run the fit uses", range=Range(1, 100, False, False))
    tol: float = param(1e-5, "relative local error tolerance of the time steps", range=Range(1e-10, 1e-2, False, False))
    table_modes: int = param(4, "Fourier modes sin(n phi), n = 1..N, of the tabulated law's correction to "
                             "the seed law (fitted with it; 0: the fitted seed law alone)",
                             range=Range(0, 12, False, False))
    plots: bool = param(True, "write the PNG pictures")


#: the parameters that belong to the simulations (refused with --runs)
SIMULATION_FIELDS = ("H", "a0", "U0", "Q", "gamma", "nu", "H_si", "a0_si", "Q_si", "gamma_si", "cells", "degree",
                     "v_list", "periods", "measure_periods", "tol")


def speeds(p: KappaFitParams) -> list[float]:
    """The belt speeds of --v-list (V/U_c)."""
    try:
        vs = [float(x) for x in p.v_list.split(",")]
    except ValueError:
        raise ParameterError(f"--v-list: give numbers separated by commas, got {p.v_list!r}") from None
    bad = [v for v in vs if not 0.0 < v <= 0.4]
    if bad or not vs:
        raise ParameterError(f"--v-list: each belt speed must be in (0, 0.4] (translated coiling), got {p.v_list!r}")
    if len(set(vs)) != len(vs):
        raise ParameterError(f"--v-list: repeated speed in {p.v_list!r}")
    return vs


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
    """--runs: readable belt runs and no simulation flag; otherwise the simulations' rules."""
    from solver.framework.params import given
    if p.runs is None:
        check_belt_params(p)
        speeds(p)
        return
    clash = [k for k in SIMULATION_FIELDS if k in given(p)]
    if clash:
        raise ParameterError(f"--runs and --{clash[0].replace('_', '-')} are alternatives: with --runs the fit "
                             "reads existing belt folders (their thread is theirs)")
    from solver.studies.kappa import read_belt_run
    for q in run_folders(p):
        try:
            read_belt_run(q)
        except ValueError as e:
            raise ParameterError(f"--runs {e}") from None


def run(p: KappaFitParams, ctx: registry.RunContext) -> dict:
    """Fit the runs of ``--runs`` (or of the simulations) and write the results."""
    from solver.studies.kappa import fit_folders
    t0 = time.perf_counter()
    warnings = []
    if p.runs is None:
        from solver.rod.parameters import disc_from, thread_from
        from solver.studies.kappa_runs import belt_runs
        th, record = thread_from(p)
        folders, warnings = belt_runs(th, disc_from(p), speeds(p), ctx.out / "runs", {**as_dict(p), **record},
                                      tol=p.tol, measure_periods=p.measure_periods, periods=p.periods,
                                      petsc_options=ctx.petsc_options, progress=ctx.progress)
    else:
        folders = run_folders(p)
    try:
        fit = fit_folders(folders, p.table_modes)
    except ValueError as e:
        raise ParameterError(f"--runs: {e}") from None
    fit.warnings[:0] = warnings
    return write_results(ctx.out, fit, p, time.perf_counter() - t0)


def write_results(out: Path, fit, p: KappaFitParams, wall: float) -> dict:
    """Write the files of a :class:`solver.studies.kappa.KappaFit` into ``out``; returns the summary."""
    from solver.framework.results import write_columns, write_json
    from solver.studies.kappa import SEED_B, seed_form
    sm, f, tab = fit.samples, fit.fit, fit.table
    runs = fit.runs
    vr = np.array([runs[j].V_over_U_c for j in sm.run])
    k_fit, _, _ = seed_form(sm.r, sm.phi, f.b)
    write_columns(out / "samples.csv", dict(run=sm.run, V_over_U_c=vr, t=sm.t, block=sm.block, weight=sm.weight,
                                            r=sm.r, phi=sm.phi, kappa=sm.kappa, kappa_fit=k_fit,
                                            kappa_table=tab.law(sm.r, sm.phi), collapse=fit.collapse_y))
    write_columns(out / TABLE_FILE, dict(r=tab.r, phi=tab.phi, kappa=tab.kappa))
    write_json(out / "params.json", as_dict(p))
    def shown(src):
        # a run simulated here lives under runs/ of this folder: named relative to it (the
        # folder being written is a temporary one until the case ends)
        q = Path(src)
        return str(q.relative_to(out)) if q.is_relative_to(out) else str(src)

    run_rows = [dict(folder=shown(r.source), V_over_U_c=r.V_over_U_c, pattern=r.pattern, period=r.period,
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
