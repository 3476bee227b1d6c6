"""Synthetic ``belt`` results folders for the curvature-law tests, made with the geometrical model.

A translated-coiling orbit of the GM with the seed's law at a given b is a contact-point
history whose curvature is known exactly (theta' = kappa(r, phi)), so it stands for a belt
run: it is integrated on a non-uniform mesh (the belt run's adaptive steps), scaled to rod
units with a chosen R_c and U_c, and written in the ``belt`` folder format (summary.json,
contact.csv, trace.csv, the results marker). Noise can be added to the kappa column, white
or correlated in time (Ornstein-Uhlenbeck).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from solver.framework.results import MARKER, write_columns, write_json
from solver.gm.analysis import sweep
from solver.gm.curvature import seed_law
from solver.gm.model import GM
from solver.gm.orbits import flow

#: the steady-coiling scales of the synthetic thread (rod units)
R_C, U_C = 0.25, 0.8
THREAD = dict(H=0.6, a0=0.05, U0=0.05)
#: belt speed ratios of translated coiling used by default (reached by a ramp from v = 0)
VS = (0.08, 0.16, 0.24, 0.3)


def orbits(b: float, vs=VS) -> list:
    """Translated-coiling orbits of the GM at the speeds ``vs`` (ramped up from v = 0)."""
    recs = sweep(np.array(vs, float), seed_law(b))
    assert all(r.pattern == "translated_coiling" for r in recs), [r.pattern for r in recs]
    return [r.orbit for r in recs]


def history(orb, b: float, periods: int, steps: int, jitter: float, rng, dtau=None) -> dict:
    """The orbit over ``periods`` periods on a random non-uniform mesh (GM units: R_c, s = U_c t).

    Args:
        steps: steps per period (mean).
        jitter: relative spread of the step sizes (0: uniform).
        dtau: the mesh itself (relative steps over the whole history), instead of a random one.
    """
    if dtau is None:
        dtau = 1.0 + jitter * rng.uniform(-1.0, 1.0, periods * steps)
    dtau = np.asarray(dtau, float) / np.sum(dtau)
    n = dtau.size
    traj = np.empty((n + 1, 3))
    flow(GM(orb.v, seed_law(b)), orb.u0, orb.T * periods, dtau, traj=traj)
    s = orb.T * periods * np.concatenate([[0.0], np.cumsum(dtau)])
    x, y, th = traj.T
    r = np.hypot(x, y)
    psi = np.arctan2(y, x)
    phi = np.angle(np.exp(1j * (th - psi)))
    return dict(s=s, x=x, y=y, r=r, psi=psi, theta=th, phi=phi, kappa=seed_law(b)(r, phi), T=orb.T)


def noise(t, sigma: float, tau: float, rng) -> np.ndarray:
    """Gaussian noise of standard deviation ``sigma``: white (tau = 0) or OU with correlation time tau."""
    if tau <= 0:
        return sigma * rng.standard_normal(t.size)
    out = np.empty(t.size)
    out[0] = sigma * rng.standard_normal()
    rho = np.exp(-np.diff(t) / tau)
    xi = rng.standard_normal(t.size - 1)
    for i in range(t.size - 1):
        out[i + 1] = rho[i] * out[i] + math.sqrt(1.0 - rho[i] ** 2) * sigma * xi[i]
    return out


def belt_run(v: float, h: dict, kappa=None):
    """A :class:`solver.studies.kappa.BeltRun` in memory from a GM history (``kappa``: replaces h's, units 1/R_c)."""
    from solver.studies.kappa import BeltRun
    t = h["s"] * R_C / U_C
    k = h["kappa"] if kappa is None else kappa
    return BeltRun(v, R_C, U_C, U_C / R_C, "translated_coiling", h["T"] * R_C / U_C, float(t[0]), dict(THREAD),
                   t, h["r"] * R_C, h["phi"], k / R_C)


def write_folder(folder: Path, v: float, h: dict, kappa_noise=None, case: str = "belt",
                 transient: int = 30) -> Path:
    """Write one synthetic belt folder from a GM history ``h`` at belt speed ratio ``v``.

    ``transient`` rows before ``measure_from`` carry a wrong curvature (they must be ignored).
    The trace is the GM's exact trace in the belt frame, q = r(s) - v s e_x (times R_c).
    """
    folder = Path(folder)
    folder.mkdir(parents=True)
    t = h["s"] * R_C / U_C
    kap = h["kappa"] / R_C + (0.0 if kappa_noise is None else kappa_noise / R_C)
    dt0 = t[1] - t[0]
    tt = np.concatenate([t[0] - dt0 * np.arange(transient, 0, -1), t])

    def col(a, fill):
        return np.concatenate([np.full(transient, fill), a])

    contact = dict(t=tt, x=col(h["x"] * R_C, R_C), y=col(h["y"] * R_C, 0.0), r=col(h["r"] * R_C, R_C),
                   psi=col(h["psi"], 0.0), theta=col(h["theta"], 1.0), phi=col(h["phi"], 1.0),
                   kappa=col(kap, 50.0), kappa_z=np.full(tt.size, 3.0), U_contact=np.full(tt.size, U_C),
                   L=np.full(tt.size, 1.7))
    write_columns(folder / "contact.csv", contact)
    write_columns(folder / "trace.csv", dict(t_laid=t, x=(h["x"] - v * h["s"]) * R_C, y=h["y"] * R_C,
                                             a=np.full(t.size, 0.01)))
    T = h["T"] * R_C / U_C
    summ = dict(case=case, R_c=R_C, U_c=U_C, Omega_c=U_C / R_C, V=v * U_C, V_over_U_c=v,
                pattern="translated_coiling", period=T, measure_from=float(t[0]), params=dict(THREAD))
    write_json(folder / "summary.json", summ)
    (folder / MARKER).write_text(json.dumps(dict(case=case, files=["summary.json", "contact.csv", "trace.csv"])))
    return folder


def make_runs(root: Path, b: float = 0.715, vs=VS, periods: int = 6, steps: int = 300, jitter: float = 0.6,
              sigma: float = 0.0, tau: float = 0.0, seed: int = 0, orbs=None) -> list:
    """Synthetic belt folders ``root/v<k>`` at the speeds ``vs``; returns their paths.

    Args:
        sigma: standard deviation of the noise on kappa R_c.
        tau: its correlation time (rod units; 0: white).
        orbs: the GM orbits (from :func:`orbits`), to avoid recomputing them.
    """
    rng = np.random.default_rng(seed)
    orbs = orbs if orbs is not None else orbits(b, vs)
    out = []
    for k, (v, orb) in enumerate(zip(vs, orbs)):
        h = history(orb, b, periods, steps, jitter, rng)
        t = h["s"] * R_C / U_C
        nz = noise(t, sigma, tau, rng) if sigma > 0 else None
        out.append(write_folder(Path(root) / f"v{k}", v, h, nz))
    return out
