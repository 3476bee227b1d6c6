r"""The finite-element rod as a laying model (``--model rod``): the belt scene with the substrate following the path.

One :class:`~solver.rod.scenes.belt.BeltSimulation` (the quasi-static FE rod, glued
contact, PETSc TS BDF with error control, touchdowns and rolls) at the path's single fall
height: its substrate object is replaced by the path's motion
(:class:`~solver.studies.toolpath.rod_motion.PathMotion`: the substrate moves at minus the
nozzle's velocity), and the run goes to the path's end (``BeltOptions(detect=False)``: the
belt's Poincare section assumes a motion along x; the records are analysed afterwards, move
by move, :mod:`solver.studies.toolpath.rod_segments`).

Start: the steady coil, perturbed as ``belt`` perturbs it, turned about the vertical by the
first move's alpha = heading + pi (as the GM starts from the coil turned by alpha), so that
a path that is one straight line is the ``belt`` run turned by alpha; the nozzle is brought
from rest over the start-up ramp (``belt``'s default, max(1, 2 V/U_c) coiling periods,
:func:`solver.rod.scenes.belt_io.default_ramp`). Junctions of the velocity (corners, feed
changes) are blended over ``blend`` coiling periods (default 0.05 T_c), or jumped with a
consistent restart (``corners="jump"``): see :mod:`~solver.studies.toolpath.rod_motion`.
The integration is stopped at every move boundary and blend edge (the velocity's derivatives
jump there), which also gives the laid length of each move from the scene's counter.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from solver.studies.toolpath.geometry import ToolPath
from solver.studies.toolpath.laying import Laid, SegmentLaid, Setup
from solver.studies.toolpath.rod_motion import PathMotion
from solver.studies.toolpath.rod_segments import analyse_move, dense_trace, move_records

#: the rod's vector fields (x, d, N, M, omega), turned with the thread about the vertical
VECTORS = ("x", "d", "N", "M", "w")
#: the laid thread's time step in trace.csv and the corner measurements (coiling periods): about
#: 0.016 R_c of thread (the scene's steps lay about 0.1 R_c; :func:`~.rod_segments.dense_trace`)
TRACE_DT = 0.0025
#: how the velocity's junctions are gone through (see rod_motion)
CORNER_MODES = ("blend", "jump")


@dataclass(frozen=True)
class RodOptions:
    """Settings of the rod along a path.

    Attributes:
        tol: the BDF steps' relative local-error tolerance (``belt``'s ``--tol``).
        order: BDF order.
        ramp: the start-up ramp in coiling periods (None: ``belt``'s default for the first move's speed).
        blend: the corners' and feed changes' blend, in coiling periods.
        corners: ``blend`` or ``jump`` (a consistent restart at each junction).
        perturbation: the start's perturbation (R_c), as ``belt``'s.
        return_tol: the section's return tolerance that gives a move its period (relative to the orbit's size;
            the GM's for lines); whether the move settled is the envelope's test.
        snapshots_per_period: hanging-thread snapshots per coiling period (thread.xdmf).
    """

    tol: float = 1e-5
    order: int = 3
    ramp: float | None = None
    blend: float = 0.05
    corners: str = "blend"
    perturbation: float = 1e-3
    return_tol: float = 2e-2
    snapshots_per_period: int = 20


@dataclass
class RodRun:
    """A rod run along a path: the simulation, its motion and what it cost.

    Attributes:
        laid_at: the scene's laid-length counter at the start (t = 0, the first move's thread
            includes what the start-up ramp lays before the path's time 0), at the start of
            every later move and at the end (rod units).
        wall_time_s: the time loop's wall time (the coil and the set-up not counted).
    """

    sim: object
    motion: PathMotion
    ref: object
    status: str = "ok"
    reason: str = ""
    laid_at: list = field(default_factory=list)
    wall_time_s: float = 0.0
    setup_s: float = 0.0
    restarts: int = 0

    @property
    def periods(self) -> float:
        """Coiling periods simulated."""
        return (self.sim.t - self.sim.t0) / self.ref.T_c


def rotate_state(sim, vals: np.ndarray, angle: float) -> np.ndarray:
    """The nodal state turned about the vertical (the nozzle's axis) by ``angle``: every in-plane vector."""
    out = vals.copy()
    c, s = math.cos(angle), math.sin(angle)
    for v in VECTORS:
        i, j = sim.i[f"{v}0"], sim.i[f"{v}1"]
        out[:, i] = c * vals[:, i] - s * vals[:, j]
        out[:, j] = s * vals[:, i] + c * vals[:, j]
    return out


def coil_reference(setup: Setup, H_m: float):
    """The belt scene's steady coil at the fall height ``H_m`` (solved once per height, kept in ``setup.rods``)."""
    from solver.errors import SolveError
    from solver.rod.scenes import belt_io

    key = round(float(H_m), 12)
    if key not in setup.rods:
        th = setup.thread.with_(H=float(H_m) / setup.scales.length)
        try:
            setup.rods[key] = belt_io.prepare(th, setup.disc, setup.petsc_options)
        except SolveError as e:
            raise SolveError(f"no steady coiling solution at the fall height {1e3 * H_m:.4g} mm, so the rod cannot "
                             f"lay there: {e}", e.reason, e.residual, e.iterations) from None
    return setup.rods[key]


def start_rod(path: ToolPath, ref, length: float, time_scale: float, opt: RodOptions | None = None,
              petsc_options=None) -> RodRun:
    """The belt scene of ``ref`` (a :class:`~solver.rod.scenes.belt_io.CoilReference`) started for ``path``.

    The steady coil, perturbed, turned by the first move's alpha; the substrate object is
    the path's motion (module docstring). Nothing is integrated yet (:func:`advance`).
    """
    from solver.rod.scenes.belt import BeltOptions, BeltSimulation
    from solver.rod.scenes.belt_io import default_ramp

    opt = opt or RodOptions()
    if opt.corners not in CORNER_MODES:
        raise ValueError(f"corners must be one of {CORNER_MODES}, got {opt.corners!r}")
    t0 = time.perf_counter()
    v0 = path.moves[0].speed * time_scale / length
    ramp = default_ramp(v0 / ref.U_c) if opt.ramp is None else opt.ramp
    bo = BeltOptions(tol=opt.tol, order=opt.order, detect=False, snapshots_per_period=opt.snapshots_per_period)
    sim = BeltSimulation(ref.thread, ref.disc, v0, ref.result, bo, petsc_options)
    sim.start_coiling(ref.problem, opt.perturbation, ramp=ramp)
    motion = PathMotion(path, length, time_scale, ramp * ref.T_c, opt.blend * ref.T_c,
                        "jump" if opt.corners == "jump" else "blend")
    alpha = path.moves[0].heading_start + math.pi
    if alpha % (2 * math.pi):
        sim._restart(0.0, rotate_state(sim, sim.nodal(), alpha), consistent=None)
    sim.belt = motion
    run = RodRun(sim, motion, ref, setup_s=time.perf_counter() - t0)
    run.laid_at = [float(sim.nodal()[0, sim.i["Ll"]])]
    return run


def advance(run: RodRun, until: float | None = None, progress=None) -> RodRun:
    """Integrate ``run`` to ``until`` (default: the path's end), stopping at every breakpoint of its motion.

    After a jump of the velocity (``corners="jump"``) the run restarts consistently. Never
    raises for a step that fails: the run stops there (``status`` ``failed``, the reason).
    """
    sim, motion = run.sim, run.motion
    until = motion.t_end if until is None else until
    jumps = set(motion.jumps())
    starts = {float(s) for s in motion.starts[1:]}
    wall0 = time.perf_counter()
    for tb in motion.breakpoints():
        if tb <= sim.t + 1e-12 * run.ref.T_c or tb > until + 1e-12 * run.ref.T_c or run.status == "failed":
            continue
        res = sim.run(tb, progress=progress)
        if res.status == "failed":
            run.status, run.reason = "failed", res.reason
            break
        if tb in starts or tb == motion.t_end:
            run.laid_at.append(float(sim.nodal()[0, sim.i["Ll"]]))
        if tb in jumps:
            sim._restart(tb, sim.nodal(), consistent="cut")
            run.restarts += 1
    run.wall_time_s += time.perf_counter() - wall0
    return run


def resume(run: RodRun, ck: dict, motion: PathMotion, laid_at: list) -> RodRun:
    """Continue from the checkpoint ``ck`` of the same simulation under another motion (which must agree up to then).

    The records up to the checkpoint are restored with the state; ``laid_at`` is the
    counter's record up to then (:attr:`RodRun.laid_at`).
    """
    from solver.rod.scenes.belt import BeltSpeed

    sim = run.sim
    sim.belt = BeltSpeed(sim.V)
    sim.start_checkpoint(ck)
    sim.belt = motion
    run.motion, run.laid_at, run.status, run.reason, run.restarts = motion, list(laid_at), "ok", "", 0
    run.wall_time_s = 0.0
    return run


def lay_rod(path: ToolPath, setup: Setup, rod: RodOptions | None = None, progress: bool = False) -> Laid:
    """Lay ``path`` with the FE rod (module docstring); every move at one fall height.

    Raises:
        ParameterError: the moves are at more than one height (the rod takes one per run).
    """
    from solver.errors import ParameterError

    opt = rod or RodOptions()
    sc = setup.scales
    heights = path.heights(setup.default_height)
    if len({round(float(h), 12) for h in heights}) > 1:
        raise ParameterError("the rod model lays at one fall height per run: the moves are at "
                             f"{', '.join(sorted({f'{1e3 * h:.4g} mm' for h in heights}))}")
    t0 = time.perf_counter()
    ref = coil_reference(setup, heights[0])
    t1 = time.perf_counter()
    run = start_rod(path, ref, sc.length, sc.time, opt, setup.petsc_options)
    from tqdm import tqdm
    total = run.motion.t_end
    with tqdm(total=round(total * sc.time, 3), disable=not progress, desc="rod along the path", unit="s",
              bar_format="{l_bar}{bar}| t={n:.4g}/{total:.4g} s [{elapsed}<{remaining}]") as bar:
        def tick(t):
            bar.n = round(min(t, total) * sc.time, 3)
            bar.refresh()
        advance(run, progress=tick if progress else None)
    laid = laid_of(run, path, sc, opt, setup.disc)
    laid.timings = {"coil": t1 - t0, "rod_setup": run.setup_s, "rod_time_loop": run.wall_time_s,
                    **laid.timings}
    return laid


def laid_of(run: RodRun, path: ToolPath, sc, opt: RodOptions, disc) -> Laid:
    """What the rod laid along ``path`` in ``run``: per move (:mod:`~.rod_segments`), the trace in SI, the record."""
    from solver.studies.stitch import Coil

    t2 = time.perf_counter()
    sim, mo, ref = run.sim, run.motion, run.ref
    R, U, T_c = ref.R_c, ref.U_c, ref.T_c
    c = {k: np.asarray(v, float) for k, v in sim.recorder.contact.items()}
    ev = [e.t for e in sim.events if e.kind in ("touchdown", "roll")]
    segs = []
    coil = Coil.of(ref.thread.H, ref.result)
    for k, mv in enumerate(path.moves):
        a, b = mo.window(k)
        end = float(mo.starts[k] + mo.duration[k])
        omega_s = mo.omega[k] * R / U
        m = move_records(c, ev, a, min(b, sim.t), lambda t, k=k: mo.frame_angle(k, t), mo.speed[k] / U, omega_s,
                         mo.radius[k] / R)
        mp = analyse_move(m, R, U, T_c, opt.return_tol, t_phase=end)
        settle = None if mp.settle is None else mp.settle + a - float(mo.starts[k])
        laid = (np.nan if k + 1 >= len(run.laid_at) else (run.laid_at[k + 1] - run.laid_at[k]) * sc.length)
        extra = {"method": "rod_records", "signature": mp.signature or None, "symmetric": mp.symmetric,
                 "periods_named": mp.periods, "laid_length_si": None if not np.isfinite(laid) else float(laid),
                 "rod": {"period_T_c": None if mp.T is None else mp.T / T_c,
                         "width_R_c": mp.width, "settle_T_c": None if settle is None else settle / T_c}}
        if end > sim.t + 1e-9 * T_c:
            mp.note = f"the run stopped at t = {(sim.t - mo.t_off) * sc.time:.4g} s, before this move's end"
        if mp.note:
            extra["note"] = mp.note
        if mp.heading_for:
            extra["heading_for"] = mp.heading_for

        def si(x):
            return None if x is None else float(x) * R * sc.length

        segs.append(SegmentLaid.from_shape(mp, None if mp.T is None else mp.T * sc.time, si,
                                           None if settle is None else mv.speed * settle * sc.time, extra))
    tr = dense_trace({k: np.asarray(v, float) for k, v in sim.recorder.trace.items()}, TRACE_DT * T_c)
    tl = tr["t_laid"]
    q = (mo.p0[0] + np.column_stack([tr["x"], tr["y"]])) * sc.length
    nozzle = mo.nozzle_positions(tl) * sc.length
    seg = np.array([max(mo.move_at(float(x)), 0) for x in tl], dtype=np.int64)
    t3 = time.perf_counter()
    warnings = []
    if run.status == "failed":
        warnings.append(f"the rod run failed at t = {(sim.t - mo.t_off) * sc.time:.4g} s of {path.duration:.4g} s: "
                        f"{run.reason}")
    return Laid(segs, [coil] * len(path.moves), (tl - mo.t_off) * sc.time, q, nozzle, seg, warnings,
                {"analysis": t3 - t2}, radius=tr["a"] * sc.length, record=rod_record(run, opt, sc, disc),
                write=lambda folder: write_rod_files(folder, run, sc))


def rod_record(run: RodRun, opt: RodOptions, sc, disc) -> dict:
    """The rod's own summary: settings, the motion's blends, the integrator's counters, checks and cost."""
    sim, mo, ref = run.sim, run.motion, run.ref
    R, U, T_c = ref.R_c, ref.U_c, ref.T_c
    counts = {}
    for e in sim.events:
        counts[e.kind] = counts.get(e.kind, 0) + 1
    st = sim.integ.stats
    blends = []
    for j in mo.junctions:
        dv = float(np.hypot(*j.dv))
        blends.append({"before_move": j.after, "time_si": (j.t - mo.t_off) * sc.time, "tau_T_c": j.tau / T_c,
                       "dv_over_U_c": dv / U,
                       "peak_acceleration_si": 15 / 8 * dv / j.tau * sc.speed / sc.time if j.tau > 0 else None})
    return {"status": run.status, "reason": run.reason, "corners": opt.corners,
            "blend_T_c": opt.blend if opt.corners == "blend" else 0.0, "ramp_T_c": mo.ramp / T_c, "blends": blends,
            "tol": opt.tol, "order": opt.order, "cells": disc.n_cells, "degree": disc.degree,
            "U_c": U, "R_c": R, "T_c": T_c, "T_c_si": T_c * sc.time, "coiling_periods": run.periods,
            "steps": int(st.steps), "rejected_steps": int(st.rejected), "retries": int(sim.retries),
            "consistent_restarts": run.restarts, "events": counts, "mass_balance": float(sim.recorder.max_mass_error),
            "max_penetration_over_R_c": float(sim.recorder.max_penetration) / R,
            "time_loop_s": run.wall_time_s,
            "wall_time_per_coiling_period_s": run.wall_time_s / max(run.periods, 1e-300),
            "length_scale_m": sc.length, "time_scale_s": sc.time, "speed_scale_m_s": sc.speed, "t_offset": mo.t_off}


def write_rod_files(folder, run: RodRun, sc) -> list[str]:
    """``contact.csv`` (the contact point in the nozzle frame, SI) and ``thread.xdmf``/``thread.h5`` (snapshots)."""
    from pathlib import Path

    from solver.framework.results import write_columns
    from solver.rod.scenes.belt_io import write_thread_series

    sim, mo = run.sim, run.motion
    c = {k: np.asarray(v, float) for k, v in sim.recorder.contact.items()}
    write_columns(Path(folder) / "contact.csv",
                  {"t_s": (c["t"] - mo.t_off) * sc.time, "x_mm": 1e3 * c["x"] * sc.length,
                   "y_mm": 1e3 * c["y"] * sc.length, "theta": c["theta"], "kappa_per_mm": c["kappa"] / sc.length / 1e3,
                   "U_contact_m_s": c["U_contact"] * sc.speed, "L_mm": 1e3 * c["L"] * sc.length,
                   "laying": c["laying"]})
    return ["contact.csv", *write_thread_series(Path(folder), sim)]
