"""The thread fed at a nozzle and laid on a belt moving at V, followed in time (the sewing machine).

Lab frame, inertia-free (the seed's quasi-static limit); nozzle at (0, 0, H) pointing down,
belt z = 0 moving at V e_x. Physics terms: gravity, stretching, bending, twist; surface
tension when ``--gamma > 0``. Contact: glued (u = V e_x, omega = 0) at a free contact
s = L(t), with the complementarity of :class:`solver.rod.scenes.belt.BeltSimulation` (touchdowns of
interior points, the heel rolling on, the contact sticking and laying). Time integration:
PETSc TS, BDF of order ``--order`` with local error control ``--tol``.

The belt speed: ``--V-over-Uc`` (in units of the steady coiling speed U_c of the same
thread, solved first), ``--V`` or ``--V-si`` (m/s, with ``--nu``). Starts: the steady coil
perturbed, the belt ramped up from rest over ``--ramp`` coiling periods (``--start
coiling``), the steady dragged thread perturbed (``--start dragged``), or the final state of
an earlier run (``--restart DIR``, its belt speed ramped to this one).

The run ends when the contact orbit has been periodic for ``measure_periods`` periods
(Poincare section y = its running mean, upward; the state (x, theta) there returns within
``--return-tol`` times the orbit's size, twice in a row), when it has settled onto the
straight thread, or after ``--periods`` coiling periods (``not_periodic``, a result).

Writes ``summary.json`` (pattern, periodic, period, frequency_over_Omega_c, wavelength,
amplitude_over_R_c, U_contact_mean_over_U_c, V, V_over_U_c, U_c, Omega_c, R_c,
simulated_time, steps, rejected_steps, touchdowns, mass_balance, power_balance,
wall_time_s, params, ...), ``params.json``, ``contact.csv`` (t, x, y, r, psi, theta, phi,
kappa, kappa_z, U_contact, L: the contact point in the nozzle frame, the seed's variables),
``trace.csv`` (the laid thread in the belt frame: t_laid, x, y, a), ``snapshot.csv`` (the
hanging thread at the end), ``events.csv``, ``radius_profile.csv`` (time-averaged a(z) and
steady coiling's), ``thread.xdmf``/``thread.h5`` (time series for ParaView),
``checkpoint.npz`` (for ``--restart``), and the pictures ``trace.png``, ``orbit.png``,
``radius_profile.png``, ``snapshot.png``. An interrupted run keeps its checkpoint next to
the results folder and the same command resumes it.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

from solver.framework import registry
from solver.framework.params import NONNEGATIVE, POSITIVE, ParameterError, Range, as_dict, param
from solver.rod.parameters import LEN, SPEED, DiscParams, ThreadParams, check_dragged_params, disc_from, thread_from

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BeltParams(ThreadParams, DiscParams):
    """Parameters of the belt case."""

    H: float = param(1.0, "fall height (nozzle to belt)", LEN, range=Range(0.2, 2.0, False, False))
    a0: float = param(0.05, "nozzle radius", LEN, range=POSITIVE)
    U0: float = param(0.05, "exit speed at the nozzle", SPEED, range=POSITIVE)
    cells: int = param(40, "number of cells on the arc length", range=Range(4, 1e5, False, False))
    V_over_Uc: float | None = param(None, "belt speed in units of U_c (default 0.15 when no speed is given)",
                                    range=Range(0, 3, False, False), optional=True)
    V: float | None = param(None, "belt speed", SPEED, range=Range(0, 1e3, False, False), optional=True)
    V_si: float | None = param(None, "belt speed (SI input, needs --nu)", "m/s", range=NONNEGATIVE, optional=True)
    periods: float = param(40.0, "longest run, in coiling periods 2 pi/Omega_c", range=Range(0.5, 1e5, False, False))
    start: str = param("coiling", "initial state: the steady coil or the steady dragged thread (perturbed)",
                       choices=("coiling", "dragged"))
    restart: str | None = param(None, "start from the final state (checkpoint.npz) of an earlier belt run in DIR",
                                optional=True)
    perturbation: float = param(1e-3, "size of the initial perturbation, in R_c", range=Range(0, 0.1, False, False))
    ramp: float | None = param(None, "belt start-up ramp in coiling periods (default max(1, 2 V/U_c))",
                               range=Range(0, 100, False, False), optional=True)
    tol: float = param(1e-5, "relative local error tolerance of the time steps", range=Range(1e-10, 1e-2, False, False))
    order: int = param(3, "BDF order", range=Range(1, 5, False, False))
    return_tol: float = param(1e-3, "Poincare return distance (relative to the orbit size) counted as periodic",
                              range=Range(1e-8, 0.1, False, False))
    measure_periods: int = param(3, "periods recorded once periodic", range=Range(1, 100, False, False))
    plots: bool = param(True, "write the PNG pictures")


def check(p: BeltParams) -> None:
    """Cross-field rules: one belt speed, glued contact, no inertia, dragged start needs V > 0."""
    check_dragged_params(p)
    given = [k for k in ("V_over_Uc", "V", "V_si") if getattr(p, k) is not None]
    if len(given) > 1:
        raise ParameterError(f"give one belt speed: {', '.join('--' + k.replace('_', '-') for k in given)} "
                             "are alternatives")
    if p.inertia:
        raise ParameterError("--inertia: the belt simulation is quasi-static (inertia-free), as the seed's")
    if p.restart is not None:
        ck = Path(p.restart) / "checkpoint.npz"
        if not ck.is_file():
            raise ParameterError(f"--restart {p.restart}: no checkpoint.npz there (a belt results folder is needed)")
        if "start" in _given(p):
            raise ParameterError("--restart and --start are alternatives (the restart state is the start)")
    if p.start == "dragged" and p.restart is None and (p.V == 0 or p.V_si == 0 or p.V_over_Uc == 0):
        raise ParameterError("--start dragged needs a belt speed > 0 (there is no dragged thread at V = 0)")


def _given(p):
    from solver.framework.params import given
    return given(p)


def cost(p: BeltParams) -> float:
    """Rough run time [s]: about 0.15 s per coiling period at 40 P3 cells, tol 1e-5; fewer once periodic."""
    return 3.0 + 0.15 * min(p.periods, 40.0) * p.cells * p.degree / 120 * (1e-5 / p.tol) ** (1 / 3)


def run(p: BeltParams, ctx: registry.RunContext) -> dict:
    """Run, classify, write the results folder."""
    from tqdm import tqdm

    from solver.rod.scenes import belt_io

    th, record = thread_from(p)
    disc = disc_from(p)
    ref = belt_io.prepare(th, disc, ctx.petsc_options)
    V = belt_io.belt_speed(p, ref.U_c)
    params = {**as_dict(p), **record, "V": V}
    meta = {"case": "belt", "params": params}
    resume = None
    ck_path = ctx.resume_dir / "checkpoint.npz" if ctx.resume_dir is not None else None
    if ck_path is not None and ck_path.is_file():
        ck, m = belt_io.load_checkpoint(ck_path)
        if m == belt_io.checkpoint_meta(meta):
            resume = ck
            log.info("resuming the interrupted run from t = %.6g", float(ck["t"]))
        else:
            log.info("a checkpoint of other parameters is in %s: starting afresh", ctx.resume_dir)
    state, start = None, p.start
    if p.restart is not None and resume is None:
        state, start = belt_io.restart_state(Path(p.restart), p, record), "state"
    t_max = p.periods * ref.T_c
    bar = tqdm(total=round(t_max, 3), disable=not ctx.progress, desc=f"belt V/U_c={V / ref.U_c:.3g}",
               unit="t", bar_format="{l_bar}{bar}| t={n:.4g}/{total:.4g} [{elapsed}<{remaining}]")

    def progress(t):
        bar.n = round(min(t, t_max), 3)
        bar.refresh()

    t0 = time.perf_counter()
    try:
        sim, res = belt_io.run_belt(ref, V, options=belt_io.options_from(p), start=start, state=state,
                                    perturbation=p.perturbation, ramp=p.ramp, t_max=t_max, progress=progress,
                                    checkpoint_path=ck_path, checkpoint_meta=belt_io.checkpoint_meta(meta),
                                    resume=resume,
                                    petsc_options=ctx.petsc_options)
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    extra = dict(start="restart" if start == "state" else start, restart_from=p.restart,
                 resumed_from_t=None if resume is None else float(resume["t"]),
                 total_wall_time_s=wall + ref.wall_time_s,
                 section="y through its running mean, upward; (x, theta) returns within return_tol times "
                         "min(1, lateral range / R_c), twice in a row, smallest period")
    summary = belt_io.write_case_folder(ctx.out, sim, res, ref, params, belt_io.checkpoint_meta(meta), draw=p.plots,
                                        extra=extra)
    belt_io.report(summary)
    return summary


registry.register("belt", "thread laid on a moving belt, in time: stitch pattern, period, trace (FE rod, PETSc TS)",
                  BeltParams, run, terms=("gravity", "stretching", "bending", "twist", "surface_tension (optional)"),
                  check=check, cost=cost, resumable=True)
