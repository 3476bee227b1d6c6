"""Onset of meandering: linear stability of the steady dragged thread against the belt speed.

The quasi-static (inertia-free) dynamics of the thread (the shape moves with the velocity
field that the balances fix at each instant), linearised about the steady dragged thread
of :mod:`solver.rod.scenes.dragged`, is the generalised eigenproblem A phi = lambda B phi of
:mod:`solver.rod.scenes.stability` (derivation in its docstring), solved with SLEPc
(Krylov-Schur, shift-and-invert, MUMPS) separately for the out-of-plane (meandering) and
in-plane perturbations, which the y -> -y symmetry decouples.

The belt speed is scanned down from ``--V-hi-over-Uc`` to ``--V-lo-over-Uc`` times the
coiling speed U_c (steady-coiling solver at the same H, a0, U0; glued contact) until the
leading oscillatory out-of-plane pair crosses Re lambda = 0; Brent's method then locates
V_c to ``--tol`` (relative). Reports V_c, V_c/U_c, the onset frequency omega_c =
|Im lambda| and omega_c/Omega_c, and checks that the full (unsplit) pencil has the onset
eigenvalue with an eigenvector entirely out of plane.

Writes ``summary.json`` (V_c, U_c, V_c_over_U_c, omega_c, Omega_c, omega_over_Omega_c,
lambda at onset, d Re(lambda)/dV there, symmetry checks, timings), ``params.json``,
``scan.csv`` (leading eigenvalues of both families against V), ``scan_eigenvalues.csv``
(V, V_over_U_c, family, re, im: all eigenvalues computed in the scan), ``spectrum.csv`` (the
eigenvalues at V_c), ``mode.csv`` (the onset eigenvector along the thread), and
``growth.png``, ``spectrum.png``, ``mode.png``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from postprocess import plot_folder
from solver.framework import registry
from solver.framework.params import as_dict, param
from solver.framework.results import write_columns, write_csv, write_json
from solver.rod.parameters import (
    H_RANGE,
    LEN,
    DiscParams,
    OnsetSearchParams,
    ThreadParams,
    check_onset_params,
    disc_from,
    thread_from,
)


@dataclass(frozen=True)
class MeanderOnsetParams(OnsetSearchParams, ThreadParams, DiscParams):
    """Parameters of the onset computation."""

    H: float = param(0.8, "fall height (nozzle to belt)", LEN, range=H_RANGE)
    time_check: bool = param(True, "confirm by backward-Euler runs of a small out-of-plane perturbation at "
                                   "(1 -+ 3 %) V_c")
    plots: bool = param(True, "write the PNG pictures")


def cost(p: MeanderOnsetParams) -> float:
    """Rough run time [s]: about 0.4 s per steady+eigen solve at 80 P3 cells (about 15), 18 s for the time check."""
    scale = p.cells * p.degree / 240
    return 3.0 + scale * (0.4 * (p.scan_points + 5) * p.nev / 30 + (18.0 if p.time_check else 0.0))


def run(p: MeanderOnsetParams, ctx: registry.RunContext) -> dict:
    """Steady coiling for U_c and Omega_c, the V scan, V_c, and the spectrum and mode at V_c."""
    from solver.rod.scenes.onset import compute_onset, time_check
    from solver.rod.scenes.stability import MeanderStability

    th, record = thread_from(p)
    disc = disc_from(p)
    t0 = time.perf_counter()
    from solver.rod.scenes.steady import solve_steady
    _, sres = solve_steady(th, disc, ctx.petsc_options)
    U_c, Om_c = sres.U_c, sres.Omega_c
    t_coil = time.perf_counter() - t0
    bar = None
    if ctx.progress:
        from tqdm import tqdm
        bar = tqdm(desc="V scan", unit="solve", leave=False)
    stab = MeanderStability(th, disc, ctx.petsc_options, nev=p.nev, target=p.target)
    o = compute_onset(stab, U_c, p.V_hi_over_Uc, p.V_lo_over_Uc, p.scan_points, p.tol, Omega_c=Om_c,
                      progress=(lambda V, lam: bar.update(1)) if bar is not None else None)
    if bar is not None:
        bar.close()
    # the spectrum and the mode at V_c, and the slope of the growth rate there
    stab.steady_solve(o.V_c)
    sp = stab.spectrum(vectors=True)
    osc = [k for k, lam in enumerate(sp.out) if abs(lam.imag) > 1e-8 * (1 + abs(lam))]
    k_on = max(osc, key=lambda k: sp.out[k].real)
    lam_c = complex(sp.out[k_on])
    if lam_c.imag < 0:
        conj = [k for k in osc if abs(sp.out[k] - lam_c.conjugate()) < 1e-6 * abs(lam_c)]
        k_on = conj[0] if conj else k_on
        lam_c = complex(sp.out[k_on])
    mode = stab.mode_shape(sp.out_vectors[k_on])
    dV = 1e-3 * o.V_c
    slopes = []
    for Vs in (o.V_c + dV, o.V_c - dV):
        stab.steady_solve(Vs)
        slopes.append(stab.spectrum().leading("out", oscillatory=True).real)
    dRe_dV = (slopes[0] - slopes[1]) / (2 * dV)
    # symmetry: the full pencil at V_c
    stab.steady_solve(o.V_c)
    full = stab.full_spectrum(nev=2 * p.nev)
    j = int(np.argmin(np.abs(full.values - lam_c)))
    weight = stab.family_weight(full.vectors[j])
    coupling = stab.coupling()
    split_err, split_n = stab.split_check()
    tcheck = time_check(stab, o.V_c, Om_c) if p.time_check else None
    if tcheck is not None:
        stab.steady_solve(o.V_c)          # back to the onset state for the outputs below
    t_all = time.perf_counter() - t0
    out = ctx.out
    scan_rows = []
    for s in o.scan:
        lo, li = s["lead_out_osc"], s["lead_in"]
        scan_rows.append([s["V"], s["V"] / U_c, lo.real, abs(lo.imag), s["lead_out"].real, s["lead_out"].imag,
                          li.real, abs(li.imag)])
    scan_cols = ["V", "V_over_U_c", "re_out", "im_out", "re_out_any", "im_out_any", "re_in", "im_in"]
    write_csv(out / "scan.csv", scan_cols, scan_rows)
    # every computed eigenvalue of the scan (not only the leading ones): growth.png follows each mode
    write_csv(out / "scan_eigenvalues.csv", ["V", "V_over_U_c", "family", "re", "im"],
              [[s["V"], s["V"] / U_c, fam, lam.real, lam.imag] for s in o.scan for fam in ("out", "in")
               for lam in s[fam]])
    spec_rows = [["out", lam.real, lam.imag] for lam in sp.out] + [["in", lam.real, lam.imag] for lam in sp.inp]
    write_csv(out / "spectrum.csv", ["family", "re", "im"], spec_rows)
    steady = stab.steady.profiles(stab.disc.degree + 1)
    sig = mode["sigma"]
    L = stab.steady.bvp.values()[0, stab.steady.bvp.index["L"]]
    mode_cols = {"s": sig * L, "x": np.interp(sig * L, steady["s"], steady["x"]),
                 "z": np.interp(sig * L, steady["s"], steady["z"]),
                 "y_abs": np.abs(mode["x1"]), "y_phase": np.angle(mode["x1"]),
                 "dy_abs": np.abs(mode["d1"]), "N_y_re": mode["N1"].real, "N_y_im": mode["N1"].imag}
    write_columns(out / "mode.csv", mode_cols)
    summary = {
        "params": {**as_dict(p), **record},
        "V_c": o.V_c, "U_c": U_c, "V_c_over_U_c": o.V_c / U_c,
        "omega_c": abs(lam_c.imag), "Omega_c": Om_c, "omega_over_Omega_c": abs(lam_c.imag) / Om_c,
        "R_c": sres.R_c, "lambda_c": [lam_c.real, lam_c.imag], "dRe_lambda_dV_at_V_c": dRe_dV,
        "bracket": list(o.bracket), "evaluations": o.evaluations,
        "mode_out_of_plane_fraction_in_full_pencil": weight,
        "family_coupling_in_pencil": coupling, "full_spectrum_in_family_union_max_error": split_err,
        "full_spectrum_eigenvalues_compared": split_n,
        "contact_x_at_V_c": float(stab.steady.bvp.values()[-1, stab.steady.bvp.index["x0"]]),
        "time_check": tcheck,
        "converged": True,
        "method": "quasi-static linear stability, generalised eigenproblem (SLEPc Krylov-Schur, "
                  "shift-and-invert, MUMPS), out-of-plane family",
        "timings_s": {"steady_coiling": t_coil, "onset_search": o.wall_time_s, "total": t_all},
        "wall_time_s": t_all,
    }
    write_json(out / "params.json", summary["params"])
    summary["files"] = ["summary.json", "params.json", "scan.csv", "scan_eigenvalues.csv", "spectrum.csv", "mode.csv"]
    summary = plot_folder(out, "meander_onset", summary, draw=p.plots)
    print(f"meander onset H={th.H:g}: V_c = {o.V_c:.8g}, U_c = {U_c:.8g}, V_c/U_c = {o.V_c / U_c:.6f}")
    print(f"  omega_c = {abs(lam_c.imag):.6g}, Omega_c = {Om_c:.6g}, omega_c/Omega_c = {abs(lam_c.imag) / Om_c:.5f};"
          f" dRe(lambda)/dV = {dRe_dV:.4g}")
    if tcheck is not None:
        parts = [f"V/V_c={c['V_over_V_c']:.2f}: fitted {c['fitted_rate'][0]:+.4f}{c['fitted_rate'][1]:+.4f}i, "
                 f"eigen (BE image) {c['predicted_rate'][0]:+.4f}{c['predicted_rate'][1]:+.4f}i"
                 for c in tcheck["runs"]]
        print("  time-dependent check (backward Euler, generic perturbation): " + "; ".join(parts)
              + f"; confirms onset: {tcheck['confirms_onset']}")
    print(f"  onset mode out-of-plane fraction {weight:.12f}, family coupling {coupling:.1e};"
          f" {o.evaluations} steady+eigen solves, {t_all:.1f} s")
    return summary


registry.register("meander_onset", "onset of meandering: V_c from the linear stability of the dragged thread (SLEPc)",
                  MeanderOnsetParams, run, terms=("gravity", "stretching", "bending", "twist"),
                  check=check_onset_params, cost=cost)
