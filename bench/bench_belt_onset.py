"""The belt scene below the meander onset: its own spectrum, the linear growth, the saturated meanders.

Run from the project root: ``PYTHONPATH=. .venv/bin/python bench/bench_belt_onset.py [--cells 24] [--quick]``.

Issue "A belt run that never falls over", item 7 (the contact that "drifted sideways by
0.6 R_c in 12 T_c" from the dragged thread at 0.97 V_c). At H = 1, a0 = U0 = 0.05, on one
mesh for everything (the spatial error cancels):

1. **Spectrum.** The belt scene's own pencil (area mass form, laid counters, contact
   laying; ``A = dF/dy``, ``B = -dF/dy_t`` at the steady dragged thread, both symmetry
   families, dense QZ) against :class:`~solver.rod.scenes.stability.MeanderStability`'s
   (flux form). Reported: the leading eigenvalues of each family, how many eigenvalues are
   zero (|lambda| < 1e-8), the relative distance of the two leading out-of-plane pairs,
   and the largest in-plane eigenvalue of each form.
2. **Growth.** Belt runs from the dragged thread at 0.97 V_c (kick 1e-3 R_c) at several
   tolerances: the rate of the contact's lateral position fitted on its linear range
   (2 T_c until 1e-2 R_c off the line) against the leading eigenvalue, and against the
   BDF3 image of the eigenvalue at the mean step of that range (the measured rate is that
   image: the error control does not limit steps while the perturbation is far below
   tol R_c). Also the largest in-plane motion and the mean lateral position (no drift).
3. **Saturation.** Runs to the measured pattern at 0.9 ... 0.995 V_c: the pattern, its
   frequency against omega_c and against the linear Im(lambda), the lateral half-range,
   and the two scalings of a supercritical Hopf bifurcation.

Writes ``bench/results/belt_onset_*.csv``.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from solver.framework.results import write_csv
from solver.numerics.eigen import growth_rate
from solver.rod.model import Thread
from solver.rod.problem import Discretisation
from solver.rod.scenes import belt_io
from solver.rod.scenes.belt import BeltOptions

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "results"
TH = Thread(H=1.0, a0=0.05, U0=0.05)


def contact(sim) -> dict:
    """The contact series: ``sim.recorder.contact`` (rewritten scene) or ``sim.contact``."""
    rec = getattr(sim, "recorder", None)
    c = rec.contact if rec is not None else sim.contact
    return {k: np.asarray(v) for k, v in c.items()}


def family_rows(bvp, comps) -> np.ndarray:
    idx = np.arange(bvp.ndofs).reshape(-1, bvp.n)
    return np.sort(idx[:, [bvp.index[nm] for nm in comps if nm in bvp.index]].ravel())


def dense_families(F, u, ut, bcs, bvp) -> dict:
    """All finite eigenvalues of each symmetry family of the pencil of F at the loaded state (ut = 0)."""
    from solver.numerics.eigen import assemble_pencil, dense_spectrum, sub_pencil
    from solver.rod.scenes.stability import OUT_OF_PLANE

    ut.x.array[:] = 0.0
    A, B = assemble_pencil(F, u, ut, bcs)
    out = {}
    for fam, comps in (("out", OUT_OF_PLANE), ("in", [nm for nm in bvp.names if nm not in OUT_OF_PLANE])):
        As, Bs = sub_pencil(A, B, family_rows(bvp, comps))
        out[fam] = dense_spectrum(As, Bs)
        As.destroy()
        Bs.destroy()
    A.destroy()
    B.destroy()
    return out


def spectrum(ref, stab, V: float) -> list[dict]:
    """Part 1: the belt scene's pencil (laying and stuck contact) and the stability's, at V."""
    from solver.rod.scenes.belt import BeltSimulation
    from solver.rod.scenes.dragged import solve_dragged

    sim = BeltSimulation(TH, ref.disc, V, ref.result)
    drag, _ = solve_dragged(TH, V, ref.disc)
    sim.start_dragged(drag, 0.0)
    stab.steady_solve(V)
    sets = {"stability (flux)": dense_families(stab.F, stab.bvp.u, stab.ut, stab.bvp.bcs, stab.bvp)}
    for mode in ("laying", "stuck"):
        sim.set_mode(mode)
        sets[f"belt (area, laid, {mode})"] = dense_families(sim.qs.F, sim.bvp.u, sim.rod.ut, sim.bvp.bcs, sim.bvp)
    lead = sets["stability (flux)"]["out"][0]
    rows = []
    for name, s in sets.items():
        o, i = s["out"], s["in"]
        lo = o[np.argmin(np.abs(o - lead))]
        rows.append({"pencil": name, "leading_out": f"{o[0]:.6f}", "out_zero": int(np.sum(np.abs(o) < 1e-8)),
                     "leading_out_vs_stability": float(abs(lo - lead) / abs(lead)),
                     "largest_in": f"{i[0]:.6f}", "in_zero": int(np.sum(np.abs(i) < 1e-8)),
                     "leading_in_nonzero": f"{i[np.abs(i) >= 1e-8][0]:.6f}",
                     "in_positive": int(np.sum(i.real > 1e-8))})
    return rows


def bdf3_image(lam: complex, h: float) -> complex:
    """The per-step growth of a mode under BDF3 with constant step h, as a rate."""
    r = np.roots([11 / 6 - lam * h, -3.0, 1.5, -1 / 3])
    z = r[np.argmax(np.abs(r))]
    g = np.log(z) / h
    return complex(g.real, abs(g.imag))


def growth(ref, lam: complex, V: float, tols) -> list[dict]:
    """Part 2: the fitted linear growth at several tolerances."""
    rows = []
    for tol in tols:
        t0w = time.perf_counter()
        sim, run = belt_io.run_belt(ref, V, options=BeltOptions(tol=tol, order=3, straight_tol=1e-12),
                                    start="dragged", perturbation=1e-3, t_max=9 * ref.T_c)
        wall = time.perf_counter() - t0w
        c = contact(sim)
        t, x, y = c["t"], c["x"] / ref.R_c, c["y"] / ref.R_c
        t0 = 2 * ref.T_c
        off = np.nonzero((t > t0) & (np.abs(y) > 1e-2))[0]
        t1 = t[off[0]] if off.size else t[-1]
        fit = growth_rate(t, y, t0, t1)
        sel = (t >= t0) & (t <= t1)
        h = float(np.mean(np.diff(t[sel])))
        img = bdf3_image(lam, h)
        rows.append({"tol": tol, "steps": run.steps, "wall_s": round(wall, 2), "window_Tc": f"2-{t1 / ref.T_c:.2f}",
                     "mean_step_over_Tc": h / ref.T_c, "fit": f"{fit:.5f}", "eigenvalue": f"{lam:.5f}",
                     "re_error": fit.real / lam.real - 1, "im_error": fit.imag / lam.imag - 1,
                     "bdf3_image_re_error": img.real / lam.real - 1, "fit_vs_image_re": fit.real / img.real - 1,
                     "x_range_over_Rc": float(np.ptp(x[t <= t1])),
                     "mean_y_over_range": float(np.mean(y[sel]) / np.ptp(y[sel]))})
    return rows


def saturation(ref, stab, V_c: float, omega_c: float, factors, tol: float = 1e-6) -> list[dict]:
    """Part 3: the measured pattern below V_c, its frequency and amplitude."""
    rows = []
    for f in factors:
        V = f * V_c
        stab.steady_solve(V)
        lam = stab.spectrum().leading("out", oscillatory=True)
        t0w = time.perf_counter()
        sim, run = belt_io.run_belt(ref, V, options=BeltOptions(tol=tol, order=3), start="dragged",
                                    perturbation=1e-3, t_max=300 * ref.T_c)
        wall = time.perf_counter() - t0w
        c = contact(sim)
        per = run.period if np.isfinite(run.period) else ref.T_c
        last = c["t"] >= c["t"][-1] - per
        amp = 0.5 * float(np.ptp(c["y"][last])) / ref.R_c
        om = 2 * np.pi / run.period if np.isfinite(run.period) else np.nan
        rows.append({"V_over_Vc": f, "pattern": run.pattern, "periodic_from_Tc": (run.measure_from - sim.t0) / ref.T_c,
                     "Re_lambda": lam.real, "Im_lambda_over_omega_c": lam.imag / omega_c,
                     "omega_over_omega_c": om / omega_c, "amplitude_over_Rc": amp,
                     "freq_slope": (1 - om / omega_c) / (1 - f), "amp_over_sqrt": amp / np.sqrt(1 - f),
                     "events": len(sim.events), "steps": run.steps, "wall_s": round(wall, 1)})
    return rows


def save(name: str, rows: list[dict]) -> None:
    write_csv(OUT / name, list(rows[0]), [list(r.values()) for r in rows])


def show(title: str, rows: list[dict]) -> None:
    print(f"\n{title}")
    keys = list(rows[0])
    print("  " + " | ".join(keys))
    for r in rows:
        print("  " + " | ".join(f"{r[k]:.4g}" if isinstance(r[k], float) else str(r[k]) for k in keys))


def main():
    from solver.rod.scenes.onset import onset
    from solver.rod.scenes.stability import MeanderStability

    ap = argparse.ArgumentParser()
    ap.add_argument("--cells", type=int, default=24)
    ap.add_argument("--quick", action="store_true", help="fewer settings (a smoke run of the script)")
    args = ap.parse_args()
    disc = Discretisation(n_cells=args.cells, degree=3)
    ref = belt_io.prepare(TH, disc)
    stab = MeanderStability(TH, disc)
    o = onset(stab, 1.0 * ref.U_c, 0.93 * ref.U_c, points=3, tol=1e-10)
    print(f"H = 1, {args.cells} P3 cells: V_c = {o.V_c:.8f} = {o.V_c / ref.U_c:.5f} U_c, omega_c = {o.omega_c:.6f} "
          f"= {o.omega_c / ref.Omega_c:.5f} Omega_c, T_c = {ref.T_c:.4f}, R_c = {ref.R_c:.5f}")
    OUT.mkdir(parents=True, exist_ok=True)
    V = 0.97 * o.V_c
    rows = spectrum(ref, stab, V)
    show("1. spectrum at 0.97 V_c (dense QZ)", rows)
    save("belt_onset_spectrum.csv", rows)
    stab.steady_solve(V)
    lam = stab.spectrum().leading("out", oscillatory=True)
    rows = growth(ref, lam, V, (1e-5, 1e-8) if args.quick else (1e-5, 1e-6, 1e-7, 1e-8))
    show(f"2. linear growth at 0.97 V_c (eigenvalue {lam:.6f})", rows)
    save("belt_onset_growth.csv", rows)
    rows = saturation(ref, stab, o.V_c, o.omega_c, (0.95, 0.99) if args.quick else (0.9, 0.95, 0.97, 0.99, 0.995))
    show("3. saturation (tol 1e-6)", rows)
    save("belt_onset_saturation.csv", rows)


if __name__ == "__main__":
    main()
