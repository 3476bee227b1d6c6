r"""Studies of the FE rod along tool paths: the checks the README quotes (``--model rod``).

All in the rod's units (lengths :math:`(\nu^2/g)^{1/3}`, times :math:`(\nu/g^2)^{1/3}`: the
tool path is given in them, :func:`unit_setup`), on one steady coil
(:class:`~solver.rod.scenes.belt_io.CoilReference`):

* :func:`line_against_belt`: a path that is one straight line heading beta against the
  ``belt`` run at the same speed (the belt scene with its own substrate, ramped the same
  way): both records analysed by the same estimator (:mod:`~.rod_segments`), the path's
  trace turned back by -alpha = -(beta + pi) against the belt's; the belt's own detector's
  pattern and period beside them.
* :func:`corner_prerun` and :func:`corner`: a 90 degree (or any) corner between two
  straight moves at one speed, at a chosen phase of the incoming stitch. The incoming move
  is run once (from the coil, until settled) and checkpointed; each corner continues from
  that checkpoint under its own path (the incoming move ends at the phase), so a phase costs
  only its outgoing move. :func:`corner_study` over phases and senses.
"""
from __future__ import annotations

import math
import time

import numpy as np

from solver.studies.toolpath.geometry import Move, ToolPath
from solver.studies.toolpath.rod_laying import RodOptions, advance, laid_of, resume, start_rod
from solver.studies.toolpath.rod_motion import PathMotion
from solver.studies.toolpath.rod_segments import analyse_move, move_records


class UnitScales:
    """Scales that are the rod's own units (``Scales(1, 1)``: nu = g = 1)."""

    length = time = speed = 1.0


def line_path(V: float, heading_deg: float, duration: float) -> ToolPath:
    """One straight move from the origin at speed V (rod units) heading ``heading_deg``, lasting ``duration``."""
    b = math.radians(heading_deg)
    L = V * duration
    return ToolPath([Move("line", (0.0, 0.0), (L * math.cos(b), L * math.sin(b)), V, None, 0, "line")], "line")


def _analyse(sim, t0, t1, alpha, v, ref, opt):
    c = {k: np.asarray(x, float) for k, x in sim.recorder.contact.items()}
    ev = [e.t for e in sim.events if e.kind in ("touchdown", "roll")]
    return analyse_move(move_records(c, ev, t0, t1, alpha, v / ref.U_c), ref.R_c, ref.U_c, ref.T_c, opt.return_tol)


def _track(sim) -> tuple[np.ndarray, np.ndarray]:
    """The contact's track in the trace (rows not laid at once by an event): times, (x, y)."""
    tr = {k: np.asarray(x, float) for k, x in sim.recorder.trace.items()}
    keep = tr["event"] == 0
    return tr["t_laid"][keep], np.column_stack([tr["x"], tr["y"]])[keep]


def belt_records(ref, V: float, t_end: float, opt: RodOptions, petsc_options=None) -> dict:
    """The ``belt`` run at V to ``t_end`` (its ramp as the path's), and its records analysed as a move's."""
    from solver.rod.scenes import belt_io
    from solver.rod.scenes.belt import BeltOptions

    w0 = time.perf_counter()
    sim, run = belt_io.run_belt(ref, V, options=BeltOptions(tol=opt.tol, order=opt.order, detect=False),
                                ramp=opt.ramp, t_max=t_end, petsc_options=petsc_options)
    wall = time.perf_counter() - w0
    r = opt.ramp if opt.ramp is not None else belt_io.default_ramp(V / ref.U_c)
    mp = _analyse(sim, r * ref.T_c, sim.t, lambda t: np.zeros_like(np.asarray(t, float)), V, ref, opt)
    t, q = _track(sim)
    return {"sim": sim, "run": run, "move": mp, "t": t, "trace": q, "wall_time_s": wall, "steps": run.steps,
            "wall_per_T_c": run.wall_time_s / ((sim.t - sim.t0) / ref.T_c)}


def belt_detected(ref, V: float, opt: RodOptions, periods: float = 60.0, petsc_options=None) -> dict:
    """What the ``belt`` case itself reports at V (its detector stops once the pattern is measured)."""
    from solver.rod.scenes import belt_io
    from solver.rod.scenes.belt import BeltOptions

    sim, run = belt_io.run_belt(ref, V, options=BeltOptions(tol=opt.tol, order=opt.order), ramp=opt.ramp,
                                t_max=periods * ref.T_c, petsc_options=petsc_options)
    return {"pattern": run.pattern, "period": run.period, "signature": run.signature, "status": run.status,
            "t": sim.t, "sim": sim, "run": run}


def trace_difference(t_a, q_a, t_b, q_b, t_from: float = 0.0) -> float:
    """The largest distance between two tracks at the times of the first (linear interpolation of the second)."""
    sel = (t_a >= max(t_from, t_b[0])) & (t_a <= t_b[-1])
    qb = np.column_stack([np.interp(t_a[sel], t_b, q_b[:, 0]), np.interp(t_a[sel], t_b, q_b[:, 1])])
    return float(np.max(np.hypot(*(q_a[sel] - qb).T))) if np.any(sel) else float("nan")


def line_against_belt(ref, v: float, headings=(0.0, 30.0, 135.0), periods: float = 20.0,
                      opt: RodOptions | None = None, petsc_options=None) -> dict:
    """A straight path at v U_c heading each of ``headings`` (degrees) against ``belt`` at the same speed.

    Returns:
        dict with ``belt`` (the belt run's move analysis: pattern, T, width, settle; its
        wall time per coiling period) and ``paths`` (per heading: the same from the path's
        records, the period's and width's differences, the trace's largest distance from
        the belt's once turned back by -alpha, over the whole run and after the ramp, in
        R_c; its wall time per coiling period).
    """
    opt = opt or RodOptions()
    V = v * ref.U_c
    duration = periods * ref.T_c
    t_end = None
    out = []
    for beta in headings:
        path = line_path(V, beta, duration)
        run = start_rod(path, ref, 1.0, 1.0, opt, petsc_options)
        advance(run)
        t_end = run.motion.t_end
        mo = run.motion
        mp = _analyse(run.sim, mo.window(0)[0], run.sim.t, lambda t, mo=mo: mo.frame_angle(0, t), V, ref, opt)
        t, q = _track(run.sim)
        a = -(math.radians(beta) + math.pi)
        rot = np.column_stack([math.cos(a) * q[:, 0] - math.sin(a) * q[:, 1],
                               math.sin(a) * q[:, 0] + math.cos(a) * q[:, 1]])
        out.append({"heading_deg": beta, "move": mp, "t": t, "trace": rot, "status": run.status,
                    "wall_per_T_c": run.wall_time_s / run.periods, "steps": run.sim.integ.stats.steps})
    belt = belt_records(ref, V, t_end, opt, petsc_options)
    for r in out:
        mp, mb = r["move"], belt["move"]
        r["pattern_equal"] = mp.pattern == mb.pattern
        r["dT_rel"] = None if (mp.T is None or mb.T is None) else abs(mp.T / mb.T - 1)
        r["dwidth_R_c"] = None if (mp.width is None or mb.width is None) else abs(mp.width - mb.width)
        r["trace_R_c"] = trace_difference(belt["t"], belt["trace"], r["t"], r["trace"]) / ref.R_c
    return {"v": v, "belt": belt, "paths": out}


# -- corners -------------------------------------------------------------------------------------------------

def corner_path(V: float, t_in: float, turn_deg: float, sense: int, t_out: float) -> ToolPath:
    """Two straight moves at V (rod units): along +x for ``t_in``, then turned by ``turn_deg`` left (+1) or right."""
    P1 = (V * t_in, 0.0)
    a = math.radians(turn_deg) * (1 if sense > 0 else -1)
    L = V * t_out
    P2 = (P1[0] + L * math.cos(a), P1[1] + L * math.sin(a))
    return ToolPath([Move("line", (0.0, 0.0), P1, V), Move("line", P1, P2, V)], "corner")


def corner_prerun(ref, v: float, opt: RodOptions | None = None, periods_in: float = 16.0, petsc_options=None):
    """The incoming move along +x at v U_c, run from the coil for ``periods_in`` coiling periods and checkpointed.

    Returns:
        dict with the run (to continue from), its checkpoint ``ck`` and laid-length record,
        the incoming stitch's analysis ``move`` (its period T and the reference crossing
        ``t_ref``: of the last period's upward section crossings, the one farthest
        downstream, as the GM's corner study takes its phase from), and the wall time.
    """
    opt = opt or RodOptions()
    V = v * ref.U_c
    long = ToolPath([Move("line", (0.0, 0.0), (V * 10 * periods_in * ref.T_c, 0.0), V)], "prerun")
    run = start_rod(long, ref, 1.0, 1.0, opt, petsc_options)
    t_ck = run.motion.t_off + periods_in * ref.T_c
    w0 = time.perf_counter()
    advance(run, until=t_ck)
    run.sim.run(t_ck)
    wall = time.perf_counter() - w0
    mp = _analyse(run.sim, run.motion.window(0)[0], run.sim.t, lambda t: np.full(np.shape(t), math.pi), V, ref, opt)
    if not mp.settled:
        raise ValueError(f"the incoming stitch at v = {v:g} did not settle in {periods_in:g} T_c: {mp.note}")
    return {"run": run, "ck": run.sim.checkpoint(), "laid_at": list(run.laid_at), "t_ck": t_ck, "move": mp,
            "t_ref": mp.t_ref, "T": mp.T, "v": v, "wall_time_s": wall, "opt": opt}


def corner(pre: dict, phase: float, turn_deg: float = 90.0, sense: int = 1, periods_out: float = 20.0,
           keep_trace: bool = False) -> dict:
    """The corner at ``phase`` (0..1) of the incoming stitch after the reference crossing, continuing ``pre``.

    Returns:
        the corner record of :func:`solver.studies.toolpath.laying.corner_records` (lengths in
        rod units; ``*_over_R_c`` over R_c), with both moves' patterns and settling, and the
        outgoing run's wall time (with ``keep_trace``, the laid thread ``trace`` and the
        corner's position ``corner_xy``, rod units).
    """
    from solver.studies.toolpath.laying import Setup, measure

    run, ref, opt = pre["run"], pre["run"].ref, pre["opt"]
    V, T = pre["v"] * ref.U_c, pre["T"]
    tau = opt.blend * ref.T_c if opt.corners == "blend" else 0.0
    m = math.ceil((pre["t_ck"] + 0.5 * tau + 1e-6 * T - pre["t_ref"]) / T - phase)
    t_corner = pre["t_ref"] + (m + phase) * T
    t_off = run.motion.t_off
    path = corner_path(V, t_corner - t_off, turn_deg, sense, periods_out * T)
    motion = PathMotion(path, 1.0, 1.0, run.motion.ramp, opt.blend * ref.T_c,
                        "jump" if opt.corners == "jump" else "blend")
    resume(run, pre["ck"], motion, pre["laid_at"])
    advance(run)
    laid = laid_of(run, path, UnitScales, opt, ref.disc)
    setup = Setup(None, UnitScales, None, ref.disc)
    res = measure(path, setup, laid, "rod")
    c = res["corners"][0]
    c.update(v=pre["v"], phase=phase % 1.0, period=T, status=run.status, wall_time_s=run.wall_time_s,
             segments=[{k: s[k] for k in ("pattern", "settled", "settle_si", "width_si", "period_si")}
                       for s in res["segments"]])
    if keep_trace:
        c.update(trace=laid.trace, corner_xy=path.moves[0].end)
    return c


def corner_study(ref, v: float, turn_deg: float = 90.0, phases: int = 4, senses=(1, -1),
                 opt: RodOptions | None = None, periods_in: float = 16.0, periods_out: float = 20.0,
                 petsc_options=None) -> dict:
    """:func:`corner` at ``phases`` equally spaced phases and both senses from one pre-run; the ranges (R_c)."""
    pre = corner_prerun(ref, v, opt, periods_in, petsc_options)
    runs = [corner(pre, i / phases, turn_deg, s, periods_out) for s in senses for i in range(phases)]

    def rng(key):
        x = [r[key] for r in runs if r[key] is not None]
        return [min(x), max(x)] if x else None

    return {"v": v, "turn_deg": turn_deg, "runs": runs, "overshoot_R_c": rng("overshoot_over_R_c"),
            "outer_reach_R_c": rng("outer_reach_over_R_c"), "settle_R_c": rng("settle_over_R_c"),
            "patterns_in": pre["move"].pattern, "patterns_out": sorted({r["pattern_out"] for r in runs}),
            "unsettled": sum(r["settle_si"] is None for r in runs), "prerun_wall_time_s": pre["wall_time_s"],
            "wall_time_s": pre["wall_time_s"] + sum(r["wall_time_s"] for r in runs)}
