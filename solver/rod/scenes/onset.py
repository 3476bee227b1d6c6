r"""The onset of meandering: where the steady dragged thread loses stability as V decreases.

:func:`onset` scans the belt speed down (log-spaced) until the leading oscillatory
out-of-plane eigenvalue of the meander stability model (:mod:`solver.rod.scenes.stability`)
crosses :math:`\mathrm{Re}\,\lambda = 0`, then locates :math:`V_c` by Brent's method;
:func:`compute_onset` does this for one thread with the scan expressed in units of the
coiling speed; :func:`time_check` confirms it independently by backward-Euler runs of the
nonlinear quasi-static dynamics (:class:`solver.rod.scenes.meander_run.QuasiStaticStepper`) just below
and above :math:`V_c`, comparing the fitted growth rate (:func:`fit_rate`) with the
eigenvalue's backward-Euler image (:func:`backward_euler_image`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from solver.errors import SolveError
from solver.rod.scenes.stability import MeanderStability


@dataclass
class Onset:
    """The critical belt speed and the onset frequency."""

    V_c: float
    omega_c: float
    lam_c: complex
    bracket: tuple
    scan: list
    evaluations: int
    wall_time_s: float
    found: bool


def onset(stab: MeanderStability, V_hi: float, V_lo: float, points: int = 12, tol: float = 1e-7,
          progress=None) -> Onset:
    r"""Scan V downward from ``V_hi`` (log-spaced), then locate :math:`V_c` by Brent's method.

    The function is :math:`g(V) = \mathrm{Re}\,\lambda` of the leading oscillatory
    out-of-plane eigenvalue. The scan stops at the first sign change (stable above,
    unstable below); :func:`scipy.optimize.brentq` refines it to ``tol`` relative. The
    returned ``scan`` holds every evaluation (Brent's marked ``refine``), by decreasing V.
    """
    from scipy.optimize import brentq

    t0 = time.perf_counter()
    Vs = np.geomspace(V_hi, V_lo, points)
    scan = []
    found = False
    state = {"n": 0}

    def at(V):
        stab.steady_solve(V)
        state["n"] += 1
        sp = stab.spectrum()
        return sp

    prev = None
    bracket = (float("nan"), float("nan"))
    for V in Vs:
        sp = at(V)
        lam = sp.leading("out", oscillatory=True)
        scan.append({"V": V, "lead_out": sp.leading("out"), "lead_out_osc": lam,
                     "lead_in": sp.leading("in"), "out": sp.out[:6], "in": sp.inp[:6]})
        if progress is not None:
            progress(V, lam)
        if prev is not None and prev[1].real < 0 <= lam.real:
            bracket = (V, prev[0])
            found = True
            break
        prev = (V, lam)
    if not found:
        return Onset(float("nan"), float("nan"), complex(np.nan), bracket, scan, state["n"],
                     time.perf_counter() - t0, False)
    last = {}

    def g(V):
        sp = at(V)
        lam = sp.leading("out", oscillatory=True)
        last[V] = lam
        scan.append({"V": V, "lead_out": sp.leading("out"), "lead_out_osc": lam,
                     "lead_in": sp.leading("in"), "out": sp.out[:6], "in": sp.inp[:6], "refine": True})
        return lam.real

    V_c = brentq(g, bracket[0], bracket[1], xtol=tol * bracket[0], rtol=1e-12, maxiter=60)
    lam_c = last.get(V_c)
    if lam_c is None:
        g(V_c)
        lam_c = last[V_c]
    uniq = {}
    for e in scan:                     # Brent re-evaluates the bracket's ends
        uniq.setdefault(e["V"], e)
    scan = sorted(uniq.values(), key=lambda e: -e["V"])
    return Onset(float(V_c), abs(lam_c.imag), lam_c, bracket, scan, state["n"],
                 time.perf_counter() - t0, True)



def compute_onset(stab: MeanderStability, U_c: float, V_hi_over_Uc: float, V_lo_over_Uc: float,
                  scan_points: int = 10, tol: float = 1e-8, Omega_c: float | None = None, progress=None) -> Onset:
    """The onset for the thread loaded in ``stab``, scanning ``V/U_c`` from ``V_hi_over_Uc`` down.

    With ``Omega_c``, the eigen-solves are made to reach well past the coiling frequency
    (the meanders' frequency is near it).

    Raises:
        SolveError: no crossing in the scanned range (the message says which side it stays on).
    """
    if Omega_c is not None:
        stab.min_radius = 2.0 * Omega_c
    o = onset(stab, V_hi_over_Uc * U_c, V_lo_over_Uc * U_c, points=scan_points, tol=tol, progress=progress)
    if not o.found:
        side = "stable" if all(np.real(s["lead_out_osc"]) < 0 for s in o.scan) else "unstable"
        raise SolveError(f"no onset found: the leading out-of-plane pair stays {side} for "
                         f"{V_lo_over_Uc:g} <= V/U_c <= {V_hi_over_Uc:g} (H={stab.thread.H:g}); widen the scan")
    return o


def time_check(stab: MeanderStability, V_c: float, Omega_c: float, margin: float = 0.03, periods: float = 5.0,
               steps_per_period: int = 60) -> dict:
    """Backward-Euler runs of a generic small out-of-plane perturbation just below and above V_c.

    The late-time rate of the contact's lateral position (linear prediction fit) is compared
    with the backward-Euler images of the out-of-plane eigenvalues (the nearest is reported):
    growth below V_c and decay above confirm the onset independently of the eigen-solver.
    """
    from solver.rod.scenes.meander_run import QuasiStaticStepper

    dt = 2 * np.pi / (Omega_c * steps_per_period)
    steps = int(periods * steps_per_period)
    runs = []
    for f in (1 - margin, 1 + margin):
        stab.steady_solve(f * V_c)
        sp = stab.spectrum()
        lam = sp.leading("out", oscillatory=True)
        ts = QuasiStaticStepper(stab, dt)
        ts.perturb(1e-6)
        t, y = ts.run(steps)
        n = len(t) // 2
        fit = fit_rate(t[n:], y[n:])
        # the eigenvalue whose backward-Euler image the late-time series follows
        images = [backward_euler_image(mu, dt) for mu in sp.out]
        k = int(np.argmin([abs(im - fit) for im in images]))
        pred = images[k]
        runs.append({"V_over_V_c": f, "V": f * V_c, "dt": dt, "steps": steps,
                     "fitted_rate": [fit.real, fit.imag], "predicted_rate": [pred.real, pred.imag],
                     "matched_eigenvalue": [sp.out[k].real, abs(sp.out[k].imag)],
                     "leading_oscillatory_eigenvalue": [lam.real, lam.imag],
                     "fit_relative_error": abs(images[k] - fit) / abs(fit),
                     "amplitude_ratio": float(np.max(np.abs(y[-n // 2:])) / np.max(np.abs(y[: n // 2])))})
        stab.bvp.u.x.array[:] = ts.steady
    ok = runs[0]["fitted_rate"][0] > 0 > runs[1]["fitted_rate"][0]
    return {"runs": runs, "confirms_onset": bool(ok)}


def fit_rate(t: np.ndarray, y: np.ndarray) -> complex:
    r"""The rate :math:`\lambda` of a series dominated by one real mode or one complex pair.

    Linear prediction :math:`y_{n+1} = a y_n + b y_{n-1}` by least squares; the roots
    :math:`z` of :math:`z^2 - az - b` give :math:`\lambda = \ln z/\Delta t` (the root of
    larger modulus; positive imaginary part for a pair).
    """
    dt = float(t[1] - t[0])
    Y = np.column_stack([y[1:-1], y[:-2]])
    a, b = np.linalg.lstsq(Y, y[2:], rcond=None)[0]
    z = np.roots([1.0, -a, -b]).astype(complex)
    z = z[np.argmax(np.abs(z))]
    lam = np.log(z) / dt
    return complex(lam.real, abs(lam.imag))


def backward_euler_image(lam: complex, dt: float) -> complex:
    """The per-step growth of a mode under backward Euler, as a rate."""
    z = 1.0 / (1.0 - lam * dt)
    r = np.log(z) / dt
    return complex(r.real, abs(r.imag))
