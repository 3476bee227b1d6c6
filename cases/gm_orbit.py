"""One attracting periodic orbit of the geometrical model (seed Fig. 5a-b).

Integrates the GM (Brun et al., PRL 114, 174501 (2015), eqs. 4-6; :mod:`solver.gm.model`)
from a perturbed coil (the v = 0 circle offset by ``--perturbation`` in y, or the state
given by ``--start-x --start-y --start-theta``; with ``--ramp N`` v is first raised from 0
in N quasi-static steps) at the given v = V/U_c, settles onto the attracting periodic orbit,
refines it by Newton shooting with the variational equations and reports its pattern,
period (in arc length, units R_c, and relative to the coiling period 2 pi), Floquet
multipliers and symmetry. Lengths are in units of R_c, arc length s = U_c t.

Writes ``summary.json``, ``params.json``, ``orbit.csv`` (s, x, y, theta, r, psi, phi,
kappa over one period), ``trace.csv`` (the deposited trace q(s, t) over several periods
at the final time) and ``orbit.png`` (orbit and trace).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from postprocess import plot_folder
from solver.framework import registry
from solver.framework.params import UNIT_INTERVAL, ParameterError, Range, as_dict, exclusive, given, param
from solver.gm.cli import LawParams
from solver.gm.interrupt import interruptible


@dataclass(frozen=True)
class GMOrbitParams(LawParams):
    """Parameters of ``gm_orbit``."""

    v: float = param(0.3, "belt speed over coiling speed V/U_c", range=UNIT_INTERVAL)
    perturbation: float = param(0.05, "initial offset of the starting coil in y", "R_c",
                                range=Range(0.0, 1.0, False, False))
    start_x: float | None = param(None, "start from this x instead of the perturbed coil (with --start-y, "
                                     "--start-theta): reaches coexisting attractors", "R_c", optional=True)
    start_y: float | None = param(None, "start y (see --start-x)", "R_c", optional=True)
    start_theta: float | None = param(None, "start tangent angle theta (see --start-x)", "rad", optional=True)
    ramp: int = param(0, "reach v quasi-statically: this many equal steps from v = 0, each started on the "
                      "previous orbit (0: integrate at v directly)", range=Range(0, 10000, False, False))
    periods: int = param(6, "periods of the deposited trace written and drawn",
                         range=Range(1, 100, False, False))
    plots: bool = param(True, "write the PNG picture")


def check(p: GMOrbitParams) -> None:
    """The curvature law is valid; a start state is given completely or not at all, and not with --perturbation."""
    from solver.gm.cli import law_from
    exclusive(p, "b", "kappa_table", why="the table replaces the seed's fit")
    law_from(p)
    start = [x is not None for x in (p.start_x, p.start_y, p.start_theta)]
    if any(start) and not all(start):
        raise ParameterError("--start-x, --start-y and --start-theta go together")
    if all(start) and "perturbation" in given(p):
        raise ParameterError("--perturbation and --start-x contradict each other: the perturbation offsets the "
                             "default start (the coil), which --start-x/--start-y/--start-theta replace")
    for name in ("start_x", "start_y", "start_theta"):
        x = getattr(p, name)
        if x is not None and not abs(x) < 1e6:
            raise ParameterError(f"--{name.replace('_', '-')} must be a finite number below 1e6 in modulus, got {x!r}")


def cost(p: GMOrbitParams) -> float:
    """Rough run time [s]: about 0.5 s for the orbit, 15 ms per ramp step, with the default RK4 step."""
    return 1.0 + (0.5 + 0.015 * p.ramp) * (0.01 / p.h)


@interruptible
def run(p: GMOrbitParams, ctx: registry.RunContext) -> dict:
    """Find, refine and write the attracting orbit at v."""
    from solver.framework.results import write_columns, write_json
    from solver.gm.analysis import START
    from solver.gm.cli import law_from
    from solver.gm.model import GM, trace
    from solver.gm.orbits import find_orbit, n_steps, name_orbit, orbit_trajectory

    law = law_from(p)
    model = GM(p.v, law)
    u_start = START.copy()
    u_start[1] = p.perturbation
    if p.start_x is not None:
        u_start = np.array([p.start_x, p.start_y, p.start_theta], float)
    t0 = time.perf_counter()
    if p.ramp > 0 and p.v > 0:
        from solver.gm.analysis import sweep
        recs = sweep(np.linspace(0.0, p.v, p.ramp + 1)[:-1], law, u_start, h=p.h)
        last = recs[-1].orbit
        if last is not None:
            u_start = last.u0.copy()
            u_start[1] += 1e-6
    orb, st = find_orbit(model, u_start, h=p.h)
    t_find = time.perf_counter() - t0
    pattern, sig = name_orbit(model, orb)
    summary = dict(case="gm_orbit", v=p.v, pattern=pattern, law=law.describe(),
                   params=as_dict(p))
    if orb is None:
        # the straight pattern (v = 1): a fixed point t = -e_x on the x axis
        x = st.state
        summary.update(period=None, period_over_coil=None, multipliers=[], stable=True,
                       symmetric=True, symmetry="straight line y = 0", fixed_point=list(x))
        s = np.array([0.0, 1.0])
        traj = np.array([x, x])
    else:
        mu = orb.multipliers
        hm = orb.half_multipliers
        s1, traj1 = orbit_trajectory(model, orb, 1)
        phi = traj1[:, 2] - np.arctan2(traj1[:, 1], traj1[:, 0])
        r = np.hypot(traj1[:, 0], traj1[:, 1])
        write_columns(ctx.out / "orbit.csv", dict(
            s=s1, x=traj1[:, 0], y=traj1[:, 1], theta=traj1[:, 2], r=r,
            psi=np.arctan2(traj1[:, 1], traj1[:, 0]), phi=phi, kappa=law(r, phi)))
        s, traj = orbit_trajectory(model, orb, p.periods)
        summary.update(
            period=orb.T, period_over_coil=orb.T / (2 * np.pi),
            multipliers=[[float(m.real), float(m.imag)] for m in mu],
            multipliers_abs=[float(abs(m)) for m in mu],
            all_multipliers=[[float(m.real), float(m.imag)] for m in orb.all_multipliers],
            half_period_multipliers=None if hm is None else [[float(m.real), float(m.imag)] for m in hm],
            stable=orb.stable, symmetric=orb.sym,
            symmetry=("mirror y -> -y with a half-period shift" if orb.sym
                      else "none (its mirror image is also an orbit)"),
            winding=orb.winding, signature=sig.as_dict(), start_state=list(orb.u0),
            newton=dict(iterations=orb.iterations, residual=orb.residual, converged=orb.converged,
                        mesh_steps=n_steps(orb.N), graded_mesh=isinstance(orb.N, np.ndarray),
                        h=p.h),
            s_settle=st.s_settle)
    q = trace(traj, s, p.v)
    write_columns(ctx.out / "trace.csv", dict(s=s, qx=q[:, 0], qy=q[:, 1], x=traj[:, 0], y=traj[:, 1]))
    summary["wall_time_s"] = dict(find_and_refine=t_find, total=time.perf_counter() - t0)
    write_json(ctx.out / "params.json", as_dict(p))
    return plot_folder(ctx.out, "gm_orbit", summary, draw=p.plots)


registry.register("gm_orbit", "geometrical model: attracting periodic orbit at v = V/U_c, Floquet multipliers, pattern",
                  GMOrbitParams, run, terms=("geometrical_model",), check=check, cost=cost)
