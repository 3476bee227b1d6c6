"""The tables of docs/bvp_reference.md, from the reference solver (:mod:`solver.reference.bvp_reference`).

``python -m solver.reference.bvp_report`` (or ``python -m solver.reference.bvp_reference``)
prints them as markdown: the coil of the reference thread at four heights with both contact
models, the glued/moment-free difference of U_c, and the timings of a solve from the crude
guess, a warm restart and a continuation step in H.
"""
from __future__ import annotations

import math
import time

from solver.reference.bvp_reference import REFERENCE_THREAD, free_fall_speed, solve
from solver.rod.model import CONTACT_MODELS, Thread


def _timed(f, repeat=3):
    best, out = math.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        out = f()
        best = min(best, time.perf_counter() - t)
    return best, out


def report(heights=(0.5, 0.8, 1.0, 1.4), tol=1e-8, dH=0.1, coarse=51):
    """Print the tables of docs/bvp_reference.md (markdown)."""
    a0, U0 = REFERENCE_THREAD.a0, REFERENCE_THREAD.U0
    import platform
    import subprocess

    import scipy

    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True, check=False).stdout.strip()
    except OSError:
        commit = "?"
    print(f"machine: {platform.node()} {platform.machine()} {platform.processor() or ''}, "
          f"python {platform.python_version()}, scipy {scipy.__version__}, commit {commit}\n")
    print(f"a0 = {a0}, U0 = {U0}, tol = {tol:g}\n")
    print("| contact | H | Omega_c | R_c | U_c | L | a(L) | R_c/a(L) | U_L free fall | nodes |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    sols = {}
    for contact in CONTACT_MODELS:
        for H in heights:
            th = Thread(H=H, a0=a0, U0=U0, contact=contact)
            r = solve(th, tol=tol)
            sols[contact, H] = r
            print(f"| {contact} | {H} | {r.Omega:.8f} | {r.R:.8f} | {r.U_c:.8f} | {r.L:.8f} | "
                  f"{r.a_c:.8f} | {r.R / r.a_c:.3f} | {free_fall_speed(H, U0):.8f} | {r.nodes} |")
    print("\n| H | U_c glued | U_c moment-free | relative difference |\n|---|---|---|---|")
    for H in heights:
        g, m = sols["glued", H].U_c, sols["moment_free", H].U_c
        print(f"| {H} | {g:.8f} | {m:.8f} | {m / g - 1:+.4%} |")
    print(f"\nTimings (best of 3, seconds, tol = 1e-6, glued; restarts on {coarse} graded nodes):\n")
    print("| H | crude guess -> coil | warm restart (same H) | continuation step H -> H + "
          f"{dH} | nodes (final) |\n|---|---|---|---|---|")
    for H in heights:
        th = Thread(H=H, a0=a0, U0=U0)
        ref = sols["glued", H]
        t_crude, r = _timed(lambda th=th: solve(th, tol=1e-6))
        t_warm, _ = _timed(lambda th=th, ref=ref: solve(th, guess=ref, nodes=coarse, tol=1e-6, continuation=False))
        t_step, _ = _timed(lambda th=th, ref=ref, H=H: solve(th.with_(H=H + dH), guess=ref, nodes=coarse,
                                                             tol=1e-6, continuation=False))
        print(f"| {H} | {t_crude:.3f} | {t_warm:.3f} | {t_step:.3f} | {r.nodes} |")



if __name__ == "__main__":
    report()
