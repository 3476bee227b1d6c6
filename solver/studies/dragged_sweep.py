"""The branch of steady dragged threads against the belt speed, and what it is compared with.

:func:`sweep` is the study behind the ``dragged_sweep`` case: the steady coil at the same
thread (its U_c sets the speeds), the branch of :mod:`solver.rod.scenes.dragged` by
pseudo-arclength continuation in ln V from ``V_max_over_Uc`` down to ``V_min_over_Uc``
(:func:`solver.rod.scenes.dragged.branch`), the radius profiles a(z) at chosen speeds
against the coil's (the seed's Fig. 2), the speeds where the belt tension changes sign and
where the backward heel appears (:func:`solver.rod.scenes.dragged.branch_crossings`), and,
below the onset of meandering, nonlinear quasi-static runs whose time-averaged a(z) joins
the comparison (:func:`meander_runs`).
"""
from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from solver.errors import SolveError

log = logging.getLogger(__name__)

#: the columns of a branch point (``branch.csv``)
COLUMNS = ["V", "V_over_U_c", "contact_x", "heel_angle", "heel_length", "heel_height", "tension_contact",
           "N_x", "L", "U_contact", "a_contact", "newton_iterations", "power_relative_error"]


@dataclass
class DraggedSweep:
    """A dragged-thread branch with its comparisons (units of the physics notes).

    Attributes:
        U_c, Omega_c, R_c: the steady coil of the same thread.
        rows: one row of :data:`COLUMNS` per branch point, in arclength order.
        folds_V: the branch points where V turns back.
        tension_changes_V, heel_appears_V: the located speeds where the belt tension changes
            sign and where the backward heel appears.
        a_deviation: per profile speed (V/U_c, as text), the largest relative deviation of its
            a(z) from the coil's.
        meanders: one record per meander run (an ``error`` where it could not be used).
        files: the profile tables by file name (``profiles/`` of a results folder).
        t_branch: wall time of the coil and the branch [s].
    """

    U_c: float
    Omega_c: float
    R_c: float
    rows: list
    folds_V: list
    tension_changes_V: list
    heel_appears_V: list
    a_deviation: dict
    meanders: list
    files: dict = field(default_factory=dict)
    t_branch: float = 0.0

    def column(self, name: str) -> np.ndarray:
        """One column of the branch table."""
        j = COLUMNS.index(name)
        return np.array([r[j] for r in self.rows], dtype=float)


def _row(r, U_c):
    return [r.V, r.V / U_c, r.contact_x, r.heel_angle, r.heel_length, r.heel_height, r.tension_contact, r.N_x,
            r.L, r.U_contact, r.a_contact, r.newton_iterations, r.power_balance.get("relative_error", np.nan)]


def sweep(thread, disc, V_max_over_Uc: float, V_min_over_Uc: float, *, ds_max: float,
          profiles_at: Sequence[float] = (), meanders_at: Sequence[float] = (), meander_time: float = 60.0,
          petsc_options=None, progress: bool = False) -> DraggedSweep:
    """The coil for U_c, then the branch, the profiles, the crossings and the meander runs.

    Args:
        thread, disc: the thread and the mesh.
        V_max_over_Uc, V_min_over_Uc: first and last belt speed of the branch, units of U_c.
        ds_max: largest arclength step (on ln V, x_c/H, L/H).
        profiles_at: belt speeds (units of U_c) of the a(z) comparison; outside the branch's
            range of V each is solved on its own.
        meanders_at: belt speeds below V_c (units of U_c) of the nonlinear runs.
        meander_time: duration of each nonlinear run.
        petsc_options: PETSc options of the solves.
        progress: show a progress bar of the branch points.
    """
    from solver.rod.scenes.dragged import DraggedThread, branch, branch_crossings, solve_dragged
    from solver.rod.scenes.steady import solve_steady

    t0 = time.perf_counter()
    coil, sres = solve_steady(thread, disc, petsc_options)
    steady_prof = coil.profiles()
    U_c = sres.U_c
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(desc="branch", unit="pt", leave=False)
    pts = branch(thread, V_max_over_Uc * U_c, V_min_over_Uc * U_c, disc, petsc_options,
                 ds_max=ds_max, progress=(lambda r: bar.update(1)) if bar is not None else None)
    if bar is not None:
        bar.close()
    t_branch = time.perf_counter() - t0
    rows = [_row(b.result, U_c) for b in pts]
    V = np.array([r[0] for r in rows], dtype=float)
    dV = np.diff(V)
    folds = [float(V[k + 1]) for k in range(len(dV) - 1) if dV[k] * dV[k + 1] < 0]
    files = {}
    # the a(z) profiles at the requested speeds: re-solve at the exact speed from the nearest point
    fixed = DraggedThread(thread, float(V[0]), disc, petsc_options)
    nv = len(fixed.bvp.names)
    profiles = []
    for v in profiles_at:
        Vt = v * U_c
        if not (V.min() <= Vt <= V.max()):
            fixed2, _ = solve_dragged(thread, Vt, disc, petsc_options, start=fixed if profiles else None)
            prof = fixed2.profiles()
        else:
            k = int(np.argmin(np.abs(np.log(V / Vt))))
            fixed.bvp.set_nodal(pts[k].state[:, :nv])
            fixed.set_V(Vt)
            fixed.solve()
            prof = fixed.profiles()
        files[f"V_over_Uc_{v:g}.csv"] = prof
        profiles.append((Vt, prof))
    files["steady_coiling.csv"] = steady_prof
    tension_changes = branch_crossings(fixed, pts, lambda r: r.tension_contact)
    heel_appears = branch_crossings(fixed, pts, lambda r: r.heel_angle - 1e-3)
    meanders = meander_runs(thread, disc, sres, steady_prof, meanders_at, meander_time, files, petsc_options)
    # a(z) of each dragged profile against steady coiling, at the same heights
    za = np.linspace(0.05 * thread.H, 0.95 * thread.H, 50)
    a_sc = np.interp(za, steady_prof["z"][::-1], steady_prof["a"][::-1])
    a_dev = {f"{Vt / U_c:g}": float(np.max(np.abs(np.interp(za, pr["z"][::-1], pr["a"][::-1]) / a_sc - 1.0)))
             for Vt, pr in profiles}
    return DraggedSweep(U_c, sres.Omega_c, sres.R_c, rows, folds, tension_changes, heel_appears, a_dev, meanders,
                        files, t_branch)


def meander_runs(thread, disc, sres, steady_prof: dict, speeds: Sequence[float], duration: float, files: dict,
                 petsc_options=None) -> list[dict]:
    """Nonlinear quasi-static runs below V_c (:func:`solver.rod.scenes.belt.simulate`).

    Each run starts from the dragged thread at ``v U_c`` with a lateral kick and lasts
    ``duration``; its time-averaged a(z) and contact-point series go into ``files``. A run
    that fails, dips through the belt or does not meander is recorded with its ``error``.

    Args:
        sres: the steady coil's result (U_c, R_c, Omega_c).
        steady_prof: the coil's profiles (the a(z) compared with).
        speeds: belt speeds in units of U_c.
        files: where the tables go, by file name.
    """
    if not speeds:
        return []
    from solver.rod.scenes.meander_run import simulate
    from solver.rod.scenes.stability import MeanderStability
    stab = MeanderStability(thread, disc, petsc_options)
    dt = 2 * np.pi / (sres.Omega_c * 40)
    res = []
    for v in speeds:
        try:
            r = simulate(stab, v * sres.U_c, duration, dt)
        except SolveError as e:
            # the steady branch stands on its own: report the run that could not be completed
            log.warning("meander run at V/U_c=%g failed: %s", v, e)
            res.append({"V": v * sres.U_c, "V_over_U_c": v, "error": str(e)})
            continue
        a_sc = np.interp(r.z, steady_prof["z"][::-1], steady_prof["a"][::-1])
        files[f"meander_V_over_Uc_{v:g}.csv"] = {"z": r.z, "a_mean": r.a_mean, "a_steady_coiling": a_sc}
        files[f"meander_V_over_Uc_{v:g}_contact.csv"] = {"t": r.t, "x_contact": r.x_contact,
                                                         "y_contact": r.y_contact, "U_contact": r.U_contact}
        if r.min_z < -1e-3 * thread.H:
            res.append({"V": r.V, "V_over_U_c": v, "min_z": r.min_z,
                        "error": f"the thread dipped through the belt (z = {r.min_z:.3g}): a second touchdown, "
                                 "outside the one-contact model"})
            continue
        if not np.isfinite(r.frequency):
            # no lateral oscillation to time: the perturbation decayed, so this speed is above V_c
            res.append({"V": r.V, "V_over_U_c": v, "min_z": r.min_z,
                        "error": f"--meanders-at {v:g}: no meanders (the perturbation decayed, so V/U_c = {v:g} is "
                                 "above the onset V_c/U_c); give speeds below V_c (meander_onset computes it)"})
            continue
        res.append({"V": r.V, "V_over_U_c": v, "min_z": r.min_z, "U_contact_mean": r.U_contact_mean,
                    "U_contact_mean_over_U_c": r.U_contact_mean / sres.U_c, "y_amplitude": r.y_amplitude,
                    "y_amplitude_over_R_c": r.y_amplitude / sres.R_c, "frequency": r.frequency,
                    "frequency_over_Omega_c": r.frequency / sres.Omega_c,
                    "a_of_z_max_relative_deviation_from_coiling": float(np.max(np.abs(r.a_mean / a_sc - 1))),
                    "t_end": duration, "dt": dt, "steps": r.steps, "rejected_steps": r.rejected,
                    "wall_time_s": r.wall_time_s})
    return res
