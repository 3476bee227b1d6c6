r"""Starts and checkpoints of the belt scene: functions of a :class:`~.simulation.BeltSimulation`.

A run starts from the steady coil (the belt ramped up from rest), from the steady dragged
thread, from another run's final state (the belt ramped from its speed), or continues from
its own checkpoint. The simulation binds these as its methods (``sim.start_coiling(...)``).
"""
from __future__ import annotations

import numpy as np

from solver.rod.scenes.belt.options import BeltEvent


def load(sim, table16L: np.ndarray, sigma: np.ndarray, perturbation: float) -> None:
    """Load (x, d, U, N, M, w, L) nodal columns (section of the flux Q, nothing laid); perturb; restart."""
    b = sim.bvp
    m = len(sigma)
    tab = np.column_stack([table16L, 1.0 / table16L[:, sim.i["U"]], np.zeros((m, 2))])   # A_hat, Vl, Ll
    b.set_values(sigma, tab)
    vals = sim.nodal()
    if perturbation:
        perturb(sim, vals, perturbation)
    sim.t = sim.t0 = 0.0
    new_records(sim, vals)
    sim.contact.h = 0.0
    sim.contact.set_mode("laying")
    sim._restart(0.0, vals, consistent=None)


def new_records(sim, vals) -> None:
    """Empty records (contact series, trace, events, pattern) from the state vals at sim.t0."""
    sim.recorder.reset(sim.t0)
    sim.detector.reset(sim.t0)
    sim.events = []
    sim.retries = 0
    sim.recorder.start(sim, vals)


def start_coiling(sim, coil_problem, perturbation: float = 1e-3, ramp: float = 2.0) -> None:
    """Start from the steady coil (its lab-frame shape and rates at t = 0), perturbed.

    The belt is started from rest over ``ramp`` coiling periods (a smooth C2 ramp): the
    glued contact forbids a jump of the belt speed.
    """
    sim.belt.set_ramp(0.0, ramp * sim.T_c, 0.0, 0.0)
    vals = coil_problem.bvp.values()
    names = coil_problem.bvp.names
    cols = [vals[:, names.index(nm)] for nm in sim.bvp.names[:16]] + [vals[:, names.index("L")]]
    load(sim, np.column_stack(cols), coil_problem.bvp.sigma, perturbation)


def start_dragged(sim, dragged, perturbation: float = 1e-3) -> None:
    """Start from the steady dragged thread at this belt speed, perturbed out of plane."""
    sim.belt.set_ramp(0.0, 0.0, sim.V, 0.0)
    load(sim, dragged.bvp.values(), dragged.bvp.sigma, perturbation)


def perturb(sim, vals: np.ndarray, amplitude: float) -> None:
    r"""A smooth generic perturbation of the shape that keeps the contact consistent.

    The tangent is turned about the vertical by the angle :math:`\epsilon\sigma^2`,
    :math:`\delta d = \epsilon\sigma^2\, e_z\times d` (unit to first order), and the
    centreline integrated from it, so that :math:`x' = Ld` still holds. Heights and
    vertical slopes do not change: the contact stays on the belt, tangent to it, with
    the vertical curvature it had; only the contact's horizontal position moves, by
    about ``amplitude`` :math:`R_c`.
    """
    i, geom = sim.i, sim.geom
    L = vals[0, i["L"]]
    d = vals[:, geom.d_cols]
    turn = np.cross(np.array([0.0, 0.0, 1.0])[None, :], d)
    eps = 3.0 * amplitude * sim.R_c / L
    dd = eps * (sim.bvp.sigma**2)[:, None] * turn
    vals[:, geom.d_cols] += dd
    vals[:, geom.x_cols] += L * geom.P.collocation_integral(dd)


def start_state(sim, ck, ramp: float = 1.0, perturbation: float = 0.0) -> None:
    """Start a new run (new records) from the final state of another run, e.g. at another V.

    The belt speed goes from that run's V to this one's over ``ramp`` coiling periods.
    The state keeps its contact mode; with ``perturbation`` (in R_c) a laying contact is
    kicked as a fresh start is, so that a state left on an unstable steady thread does not
    stay there forever.
    """
    y = np.asarray(ck["y"])
    if y.size != sim.bvp.ndofs:
        raise ValueError(f"the state has {y.size} unknowns, this mesh {sim.bvp.ndofs}: another mesh")
    t = float(ck["t"])
    V_prev = float(np.asarray(ck["belt"])[4])
    sim.t = sim.t0 = t
    sim.belt.set_ramp(t, ramp * sim.T_c if abs(V_prev - sim.V) > 0 else 0.0, V_prev, t)
    sim.contact.restore(ck)
    vals = sim.nodal(y)
    if perturbation and sim.contact.mode == "laying":
        perturb(sim, vals, perturbation)
    new_records(sim, vals)
    sim._restart(t, vals, dt=max(1e-3 * sim.T_c, min(float(ck["dt"]), 0.01 * sim.T_c)), consistent=None)


def checkpoint(sim) -> dict:
    """Everything needed to continue the run (numpy arrays and scalars).

    The TS history is not saved: a resumed run restarts BDF at order 1 from the state
    (its steps differ from an uninterrupted run's by the integration tolerance).
    """
    ck = {"y": sim.integ.y.getArray().copy(), "t": sim.t, "t0": sim.t0, "dt": sim.integ.dt,
          "V": sim.V, "belt": sim.belt.state(), "retries": float(sim.retries),
          "stats": np.array([sim.integ.stats.steps, sim.integ.stats.rejected]),
          "events": np.array([e.row() for e in sim.events]).reshape(-1, 8)}
    ck.update(sim.contact.state())
    ck.update(sim.recorder.state())
    ck.update(sim.detector.state())
    return ck


def start_checkpoint(sim, ck) -> None:
    """Continue an interrupted run from :meth:`checkpoint` data (TS restarts at order 1)."""
    if abs(float(ck["V"]) - sim.V) > 1e-12 * max(1.0, abs(sim.V)):
        raise ValueError(f"the checkpoint is of a run at V = {float(ck['V'])}, not {sim.V}")
    sim.t, sim.t0 = float(ck["t"]), float(ck["t0"])
    bs = np.asarray(ck["belt"])
    sim.belt.set_ramp(*bs[:4])
    sim.retries = int(float(ck["retries"]))
    sim.contact.restore(ck)
    sim.recorder.restore(ck)
    sim.detector.restore(ck)
    sim.events = [BeltEvent.from_row(r) for r in np.asarray(ck["events"]).reshape(-1, 8)]
    y = np.asarray(ck["y"])
    sim._restart(sim.t, sim.nodal(y), dt=float(ck["dt"]), consistent=None)
    sim.integ.stats.steps, sim.integ.stats.rejected = (int(v) for v in np.asarray(ck["stats"]))
    # the last recorded contact point is the state itself: drop it (run() records it again)
    for k in sim.recorder.contact:
        sim.recorder.contact[k].pop()
    sim.detector._ycum.pop()
