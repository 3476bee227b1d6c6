"""A belt run from parameters to results: the driver shared by the belt cases, and its files.

:func:`prepare` solves the steady coil (the scales U_c, Omega_c, R_c and the standard start)
once; :func:`run_belt` builds a :class:`~solver.rod.scenes.belt.BeltSimulation` at one belt speed,
starts it (from the coil, from the dragged thread, or from another run's final state), runs
it with checkpoints, and returns the simulation, its outcome and the summary;
:func:`write_belt_folder` writes a results folder from them. ``belt``, ``belt_ramp``,
``kappa_fit`` and ``phase_diagram`` all go through these three, so a pattern is measured
and named the same way everywhere.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from solver.framework.results import write_bytes_atomic, write_columns, write_json

#: start kinds of a run
STARTS = ("coiling", "dragged", "state")


@dataclass
class CoilReference:
    """The steady coil of the thread: the scales of a belt run and its standard start."""

    problem: object
    result: object
    thread: object
    disc: object
    wall_time_s: float

    @property
    def U_c(self) -> float:
        """The steady coiling speed."""
        return float(self.result.U_c)

    @property
    def Omega_c(self) -> float:
        """The coiling frequency."""
        return float(self.result.Omega_c)

    @property
    def R_c(self) -> float:
        """The coil radius."""
        return float(self.result.R_c)

    @property
    def T_c(self) -> float:
        """The coiling period 2 pi/Omega_c."""
        return 2 * math.pi / self.Omega_c


def prepare(thread, disc, petsc_options=None) -> CoilReference:
    """Solve the steady coil of ``thread`` (raises SolveError when there is none)."""
    from solver.rod.scenes.steady import solve_steady

    t0 = time.perf_counter()
    prob, res = solve_steady(thread, disc, petsc_options)
    return CoilReference(prob, res, thread, disc, time.perf_counter() - t0)


def default_ramp(V_over_Uc: float) -> float:
    """The belt's start-up ramp in coiling periods: max(1, 2 V/U_c).

    Measured at H = 1: one period suffices up to 0.8 U_c; faster belts need a gentler
    start (at 1.1 U_c one period ends in a touchdown chain, 2.2 periods do not).
    """
    return max(1.0, 2.0 * V_over_Uc)


def save_checkpoint(path: Path, ck: dict, meta: dict) -> None:
    """Write a checkpoint (npz, atomically) with a JSON record of the run it belongs to."""
    import io
    import json

    buf = io.BytesIO()
    np.savez(buf, meta=np.array(json.dumps(meta, sort_keys=True, default=str)), **ck)
    write_bytes_atomic(Path(path), buf.getvalue())


def load_checkpoint(path: Path) -> tuple[dict, dict]:
    """(checkpoint arrays, meta record) of a checkpoint file."""
    import json

    with np.load(path, allow_pickle=False) as z:
        ck = {k: z[k] for k in z.files if k != "meta"}
        meta = json.loads(str(z["meta"])) if "meta" in z.files else {}
    return ck, meta


def run_belt(ref: CoilReference, V: float, *, options=None, start: str = "coiling", state: dict | None = None,
             perturbation: float = 1e-3, ramp: float | None = None, t_max: float, progress=None,
             checkpoint_path: Path | None = None, checkpoint_meta: dict | None = None, resume: dict | None = None,
             petsc_options=None):
    """Run the thread of ``ref`` on a belt at speed V until its pattern is measured or ``t_max``.

    Args:
        ref: the steady coil (:func:`prepare`).
        V: belt speed.
        options: :class:`~solver.rod.scenes.belt.BeltOptions`.
        start: ``coiling`` (the steady coil, perturbed, the belt ramped up from rest),
            ``dragged`` (the steady dragged thread at V, perturbed) or ``state`` (``state``:
            another run's final checkpoint, the belt ramped from its speed to V).
        perturbation: size of the generic perturbation (in R_c).
        ramp: the belt's ramp in coiling periods (None: :func:`default_ramp`).
        t_max: the longest simulated time of this run (from its start).
        progress: called with the simulated time since the start after each step.
        checkpoint_path: where to write a checkpoint every coiling period (resumable).
        checkpoint_meta: what identifies the run in its checkpoint.
        resume: an interrupted run's checkpoint to continue (instead of starting).

    Returns:
        (simulation, BeltRun).
    """
    from solver.rod.scenes.belt import BeltSimulation

    sim = BeltSimulation(ref.thread, ref.disc, V, ref.result, options, petsc_options)
    r = default_ramp(V / ref.U_c) if ramp is None else ramp
    if resume is not None:
        sim.start_checkpoint(resume)
    elif start == "coiling":
        sim.start_coiling(ref.problem, perturbation, ramp=r)
    elif start == "dragged":
        from solver.rod.scenes.dragged import solve_dragged
        drag, _ = solve_dragged(ref.thread, V, ref.disc, petsc_options)
        sim.start_dragged(drag, perturbation)
    elif start == "state":
        sim.start_state(state, ramp=r, perturbation=perturbation)
    else:
        raise ValueError(f"start must be one of {STARTS}, got {start!r}")
    t_start = sim.t0
    ck_fn = None
    if checkpoint_path is not None:
        def ck_fn(ck):
            save_checkpoint(checkpoint_path, ck, checkpoint_meta or {})
    prog = None if progress is None else (lambda t: progress(t - t_start))
    run = sim.run(t_start + t_max, progress=prog, checkpoint=ck_fn, checkpoint_every=ref.T_c)
    return sim, run


def belt_summary(sim, run, ref: CoilReference) -> dict:
    """The summary of a belt run: status, pattern, period, sizes, events, checks and cost."""
    c = {k: np.asarray(v) for k, v in sim.recorder.contact.items()}
    periodic = bool(run.periodic) and run.pattern not in ("not_periodic", "other", "failed")
    period = float(run.period) if np.isfinite(run.period) and run.status != "failed" else None
    m = sim.measured()
    if run.pattern == "straight":
        half_width = 0.0
    elif m["t"].size and run.status != "failed":
        half_width = 0.5 * float(np.ptp(m["y"]))
    else:
        half_width = float("nan")
    sel = m["t"]
    if sel.size > 1:
        w = np.diff(sel)
        Uc_mean = float(np.sum(0.5 * (m["U_contact"][1:] + m["U_contact"][:-1]) * w) / np.sum(w))
    else:
        Uc_mean = float(c["U_contact"][-1]) if c["U_contact"].size else float("nan")
    n_periods = (sim.t - sim.t0) / ref.T_c
    rec = sim.recorder
    out = {"status": run.status, "pattern": run.pattern, "periodic": periodic, "reason": run.reason,
           "period": period, "frequency_over_Omega_c": (2 * math.pi / period / ref.Omega_c) if period else None,
           "wavelength": sim.V * period if period else None,
           "amplitude_over_R_c": half_width / ref.R_c,
           "U_contact_mean_over_U_c": Uc_mean / ref.U_c,
           "V": sim.V, "V_over_U_c": sim.V / ref.U_c, "U_c": ref.U_c, "Omega_c": ref.Omega_c, "R_c": ref.R_c,
           "T_c": ref.T_c, "simulated_time": float(sim.t - sim.t0), "steps": int(run.steps),
           "rejected_steps": int(run.rejected_steps), "retries": int(run.retries),
           "touchdowns": run.touchdowns, "rolls": run.rolls, "sticks": run.sticks,
           "events": dict(run.events),
           "touchdowns_per_period": run.touchdowns / max(n_periods, 1e-300),
           "mass_balance": float(run.mass_balance),
           "power_balance": float(run.power_balance), "max_penetration": float(run.max_penetration),
           "max_penetration_over_R_c": float(run.max_penetration) / ref.R_c,
           "max_tangent_defect": float(rec.max_tangent_defect),
           "max_press_over_R_c": float(rec.max_press) / ref.R_c,
           "event_remap_error": float(rec.max_remap_error),
           "return_distance": float(run.return_distance), "periods_measured": sim.n_measured if period else 0,
           "measure_from": None if not np.isfinite(run.measure_from) else float(run.measure_from - sim.t0),
           "signature": run.signature, "decay_rate": sim.detector.decay_rate,
           "laid_length": float(sim.nodal()[0, sim.i["Ll"]]), "belt_travel": float(sim.belt.position(sim.t)),
           "wall_time_s": float(run.wall_time_s),
           "wall_time_per_coiling_period_s": float(run.wall_time_s) / max(n_periods, 1e-300),
           "integrator": run.stats}
    return out


def snapshot_table(sim, vals) -> dict:
    """The hanging thread of a nodal state: s, x, y, z, a, U (nodes in arc-length order)."""
    i = sim.i
    L = vals[0, i["L"]]
    return {"s": sim.bvp.sigma * L, "x": vals[:, i["x0"]], "y": vals[:, i["x1"]], "z": vals[:, i["x2"]],
            "a": np.sqrt(sim.geom.area(vals) / math.pi), "U": vals[:, i["U"]] * sim.thread.U0}


def radius_profile(sim, ref: CoilReference) -> dict | None:
    """The time-averaged a(z) over the measured periods against steady coiling's, on the same heights."""
    acc = sim.recorder.radius_average
    prof = ref.problem.profiles()
    if acc.get("z") is None or acc["w"] <= 0:
        return None
    z = acc["z"]
    o = np.argsort(prof["z"])
    a_coil = np.interp(z, prof["z"][o], prof["a"][o])
    return {"z": z, "a_mean": acc["sum"] / acc["w"], "a_steady_coiling": a_coil}


def write_thread_series(out: Path, sim, name: str = "thread") -> list[str]:
    """The hanging thread at every snapshot as an XDMF time series (HDF5 heavy data).

    The mesh is the reference line (s, 0, 0) of the first snapshot; the point data
    ``position`` is the centreline and ``displacement`` = position - reference, so that
    ParaView's "Warp By Vector" (displacement, scale 1) shows the thread as it moves. Also
    radius ``a`` and speed ``U``.
    """
    import meshio

    snaps = sim.recorder.snapshots
    if not snaps:
        return []
    n = snaps[0][1].shape[0]
    s0 = snapshot_table(sim, snaps[0][1])["s"]
    ref_pts = np.column_stack([s0, np.zeros(n), np.zeros(n)])
    cells = [("line", np.column_stack([np.arange(n - 1), np.arange(1, n)]))]
    import contextlib

    # meshio writes the heavy data (.h5) relative to the working folder: write from the folder
    with contextlib.chdir(Path(out)), meshio.xdmf.TimeSeriesWriter(f"{name}.xdmf") as w:
        w.write_points_cells(ref_pts, cells)
        for t, vals in snaps:
            tab = snapshot_table(sim, vals)
            pos = np.column_stack([tab["x"], tab["y"], tab["z"]])
            w.write_data(float(t), point_data={"position": pos, "displacement": pos - ref_pts, "a": tab["a"],
                                               "U": tab["U"], "s": tab["s"]})
    return [f"{name}.xdmf", f"{name}.h5"]


def write_belt_folder(out: Path, sim, run, ref: CoilReference, summary: dict, ck_meta: dict) -> list[str]:
    """contact.csv, trace.csv, snapshot.csv, radius_profile.csv, events.csv, thread.xdmf, checkpoint.npz."""
    out = Path(out)
    c = {k: np.asarray(v) for k, v in sim.recorder.contact.items()}
    cols = ("x", "y", "r", "psi", "theta", "phi", "kappa", "kappa_z", "U_contact", "L", "laying")
    write_columns(out / "contact.csv", {"t": c["t"] - sim.t0, **{k: c[k] for k in cols}})
    tr = {k: np.asarray(v) for k, v in sim.recorder.trace.items()}
    write_columns(out / "trace.csv", {"t_laid": tr["t_laid"] - sim.t0, "x": tr["x"], "y": tr["y"], "a": tr["a"],
                                      "event": tr["event"]})
    write_columns(out / "snapshot.csv", snapshot_table(sim, sim.nodal()))
    ev = sim.events
    write_columns(out / "events.csv", {"kind": np.array([e.kind for e in ev], dtype=object),
                                       "t": np.array([e.t - sim.t0 for e in ev]),
                                       "s": np.array([e.s for e in ev]),
                                       "L_before": np.array([e.L_before for e in ev]),
                                       "laid_length": np.array([e.laid_length for e in ev]),
                                       "laid_volume": np.array([e.laid_volume for e in ev]),
                                       "hanging_volume_change": np.array([e.hanging_volume_change for e in ev]),
                                       "press": np.array([e.press for e in ev])})
    files = ["contact.csv", "trace.csv", "snapshot.csv", "events.csv"]
    rp = radius_profile(sim, ref)
    if rp is not None:
        write_columns(out / "radius_profile.csv", rp)
        files.append("radius_profile.csv")
        summary["radius_profile_max_relative_difference"] = float(np.max(np.abs(rp["a_mean"] / rp["a_steady_coiling"]
                                                                               - 1)))
    files += write_thread_series(out, sim)
    save_checkpoint(out / "checkpoint.npz", sim.checkpoint(), ck_meta)
    files.append("checkpoint.npz")
    return files


def write_case_folder(out: Path, sim, run, ref: CoilReference, params: dict, ck_meta: dict, *, draw: bool = True,
                      extra: dict | None = None) -> dict:
    """A complete ``belt`` results folder (summary, files, pictures) of one run; returns the summary.

    Used by the ``belt`` case for its folder and by the sweeps for the folder of each run.
    """
    from postprocess import plot_folder

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary = belt_summary(sim, run, ref)
    summary.update(params=params, coil_solve_s=ref.wall_time_s, **(extra or {}))
    write_json(out / "params.json", params)
    files = write_belt_folder(out, sim, run, ref, summary, ck_meta)
    return plot_folder(out, "belt", {**summary, "files": sorted(["summary.json", "params.json", *files])}, draw=draw)


# -- the belt case's parameters and report -------------------------------------------------------------

def belt_speed(p, U_c: float) -> float:
    """The dimensionless belt speed from --V-over-Uc, --V or --V-si (default 0.15 U_c)."""
    if p.V_si is not None:
        from solver.framework.units import Scales
        return p.V_si / Scales(p.nu, p.g).speed
    if p.V is not None:
        return p.V
    return (0.15 if p.V_over_Uc is None else p.V_over_Uc) * U_c


def options_from(p):
    """The :class:`~solver.rod.scenes.belt.BeltOptions` of a case's parameters."""
    from solver.rod.scenes.belt import BeltOptions
    return BeltOptions(tol=p.tol, order=p.order, return_tol=p.return_tol, measure_periods=p.measure_periods)


def checkpoint_meta(meta: dict) -> dict:
    """The checkpoint's record: the parameters, without the ones that do not change the run."""
    import json
    prm = dict(meta["params"])
    for k in ("plots", "periods"):
        prm.pop(k, None)
    return json.loads(json.dumps({**meta, "params": prm}, sort_keys=True, default=str))


MESH_KEYS = ("cells", "degree", "grading", "grading_width", "grading_nozzle", "grading_nozzle_width")


def restart_state(folder: Path, p, record: dict) -> dict:
    """The final state of the belt run in ``folder``, checked to be of this thread and mesh.

    Raises:
        ParameterError: naming ``--restart``, when the thread or the mesh differ.
    """
    from solver.errors import ParameterError

    state, smeta = load_checkpoint(Path(folder) / "checkpoint.npz")
    prev = smeta.get("params", {}).get("dimensionless", {})
    mine = record["dimensionless"]
    if any(abs(prev.get(k, mine[k]) - mine[k]) > 1e-12 * max(1.0, abs(mine[k])) for k in ("H", "a0", "U0")):
        raise ParameterError(f"--restart {folder}: that run's thread (H, a0, U0 = {prev.get('H')}, "
                             f"{prev.get('a0')}, {prev.get('U0')}) is not this one")
    if any(smeta.get("params", {}).get(k) != getattr(p, k) for k in MESH_KEYS):
        raise ParameterError(f"--restart {folder}: that run's mesh differs (give the same --cells, --degree, "
                             "--grading)")
    return state


def _fmt(v, f=".5g"):
    return "-" if v is None else format(v, f)


def report(s: dict) -> None:
    """Print the run's outcome in a few lines."""
    ev = s.get("events", {})
    lines = [f"belt, V = {s['V']:.6g} = {s['V_over_U_c']:.4g} U_c  (U_c = {s['U_c']:.6g}, Omega_c = "
             f"{s['Omega_c']:.6g}, R_c = {s['R_c']:.5g})",
             f"  {s['status']}: {s['pattern']}" + ("" if not s["reason"] else f"  ({s['reason']})"),
             f"  period {_fmt(s['period'])}  frequency/Omega_c {_fmt(s['frequency_over_Omega_c'])}  wavelength "
             f"{_fmt(s['wavelength'])}  amplitude/R_c {_fmt(s['amplitude_over_R_c'], '.4g')}  U_contact/U_c "
             f"{_fmt(s['U_contact_mean_over_U_c'], '.4g')}",
             f"  {s['simulated_time']:.4g} time units ({s['simulated_time'] / s['T_c']:.3g} coiling periods) in "
             f"{s['steps']} steps ({s['rejected_steps']} rejected, {s['retries']} retried), {s['wall_time_s']:.2f} s "
             f"wall ({s['wall_time_per_coiling_period_s']:.3f} s per coiling period)",
             "  events: " + (", ".join(f"{n} {k}s" for k, n in sorted(ev.items())) or "none") +
             f"; checks: mass {s['mass_balance']:.1e}, power {s['power_balance']:.1e}, penetration "
             f"{s['max_penetration_over_R_c']:.1e} R_c"]
    print("\n".join(lines))
