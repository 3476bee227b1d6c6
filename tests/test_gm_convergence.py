"""Convergence tests of the GM Newton solvers, multiple shooting, thresholds, interrupts."""
from __future__ import annotations

import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import child_preexec

from solver.errors import SolveError
from solver.gm import continuation as C
from solver.gm import orbits as O
from solver.gm.model import GM

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def coil():
    """Translated coiling at v = 0.2 (winding 1, far from the axis: uniform mesh)."""
    orb, _ = O.find_orbit(GM(0.2), [1.0, 0.05, math.pi / 2])
    assert not orb.sym and orb.winding == 1
    return orb


def _inflated_shoot(factor):
    """The shooting map with its derivatives multiplied by ``factor`` (a wrong Jacobian)."""
    real = O.shoot

    def shoot(*a, **k):
        G, Y, uT, uv = real(*a, **k)
        return G, factor * Y, factor * uT, factor * uv
    return shoot


def test_refine_rejects_small_steps_with_a_large_residual(coil, monkeypatch):
    # A Jacobian 1e12 too large makes every Newton step ~1e-12 of the residual: below
    # the step tolerance from the first iteration on, while the orbit guess (0.01 off)
    # does not close. Accepting on the step alone would report this guess as converged.
    u = coil.u0 + np.array([0.01, 0.0, 0.0])
    monkeypatch.setattr(O, "shoot", _inflated_shoot(1e12))
    with pytest.raises(SolveError) as e:
        O.refine(GM(0.2), u, coil.T, False, coil.m, N=O.mesh_steps(coil.T, False))
    assert e.value.residual > 1e-4


def test_refine_residual_of_the_returned_orbit_is_small(coil):
    orb = O.refine(GM(0.2), coil.u0 + 1e-3, coil.T * 1.001, False, coil.m)
    G = O.shoot(GM(0.2), orb.u0, orb.T, False, orb.m, orb.N)[0]
    assert orb.converged and orb.residual <= O.RESIDUAL_TOL
    assert np.linalg.norm(G) <= O.RESIDUAL_TOL


def test_newton_converged_needs_both():
    assert O.newton_converged(True, 1e-12)
    assert not O.newton_converged(True, 1e-3)   # small step, large residual
    assert not O.newton_converged(False, 1e-15)
    assert not O.newton_converged(True, float("nan"))


def test_continuation_corrector_rejects_small_steps_with_a_large_residual(coil, monkeypatch):
    cont = C.Continuation(GM(0.2), classify=False)
    first, st = cont._start(coil, None)
    Xp = first.X + 0.02 * first.tx
    # the genuine corrector converges from this predictor ...
    good = cont._correct(Xp, first.tx, st)
    assert good is not None
    res = C.newton_step(cont.model, good[0], Xp, cont._row(first.tx), st)[0]
    assert res <= O.RESIDUAL_TOL
    # ... one whose steps are 1e-12 of the true ones stagnates at a residual ~1e-2 while
    # its steps are below tol: it must report no point, not a converged one
    real = C.newton_step

    def tiny_steps(*a, **k):
        r, d, t, M = real(*a, **k)
        return r, 1e-12 * d, t, M
    monkeypatch.setattr(C, "newton_step", tiny_steps)
    assert cont._correct(Xp, first.tx, st) is None
    # a branch walked with it keeps only points that solve the equations (the step
    # control shrinks the step until the predictor itself has a residual below the
    # tolerance): whatever it accepts has a small residual
    cont.max_points = 12
    br = cont.run(coil, "coil")
    for p in br.points[1:]:
        m = (p.X.size - 2) // 3
        mesh = O.segment_mesh(p.orbit.N, m)  # the point's own mesh (its cuts are kept)
        assert mesh.dtau.size == p.orbit.N.size
        S = p.X[:3 * m].reshape(m, 3)
        G = O.shoot_segments(cont.model, S, p.orbit.T, p.v, False, coil.m, mesh)[0]
        assert np.linalg.norm(G) <= O.RESIDUAL_TOL


def test_branch_start_must_solve_the_equations(coil):
    # a branch switched to at a bifurcation starts on the located point, without a
    # Newton correction (it is singular there): a start that does not solve the
    # equations on the new mesh is refused, not continued
    import dataclasses
    off = dataclasses.replace(coil, u0=coil.u0 + np.array([0.0, 1e-2, 0.0]))
    cont = C.Continuation(GM(0.2), classify=False)
    with pytest.raises(SolveError, match="does not solve"):
        cont.run(off, "off", tangent0=[0.0, 1.0, 0.0, 0.0, 0.0])
    # a seed is corrected at its v on the continuation mesh: 1e-2 off is no problem
    br = cont.run(off, "seed")
    assert any(p.v == 0.2 for p in br.points) and len(br.points) > 3


@pytest.mark.parametrize("m", [1, 3, 7])
def test_multiple_shooting_is_single_shooting_on_the_same_mesh(coil, m):
    # the segments integrate the same RK4 steps: the residual of the converged orbit stays
    # at round-off and the product of the segment Jacobians is the monodromy
    mesh = O.segment_mesh(O.mesh_steps(coil.T, False), m)
    nodes = np.concatenate([[0.0], np.cumsum(mesh.dtau)])
    np.testing.assert_allclose(nodes[mesh.bounds], np.arange(m + 1) / m, atol=1e-14)
    traj = np.empty((mesh.dtau.size + 1, 3))
    z = O.flow(GM(0.2), coil.u0, coil.T, mesh.dtau, traj=traj)
    X = traj[mesh.bounds[:-1]]
    G, Y, uT, uv = O.shoot_segments(GM(0.2), X, coil.T, 0.2, False, coil.m, mesh)
    assert np.max(np.abs(G)) < 1e-9
    M = np.eye(3)
    for y in Y:
        M = y @ M
    np.testing.assert_allclose(M, z[3:12].reshape(3, 3), atol=1e-10 * np.max(np.abs(M)))
    np.testing.assert_allclose(M, coil.Y, atol=1e-8 * np.max(np.abs(M)))


def test_condensed_newton_step_solves_the_bordered_system(coil):
    # the compiled step against a dense solve of the assembled (3m + 2) system
    cont = C.Continuation(GM(0.2), classify=False, segment_length=1.0)
    first, st = cont._start(coil, None)
    rng = np.random.default_rng(1)
    Xp = first.X + 0.01 * first.tx
    X = Xp + 1e-3 * rng.standard_normal(Xp.size)
    row = cont._row(first.tx)
    res, d, t, M = C.newton_step(cont.model, X, Xp, row, st)
    F, J, M2 = cont._F(X, st)
    A = np.vstack([J, row])
    d2 = np.linalg.solve(A, -np.concatenate([F, [row @ (X - Xp)]]))
    t2 = np.linalg.solve(A, np.concatenate([np.zeros(F.size), [1.0]]))
    np.testing.assert_allclose(d, d2, atol=1e-9 * np.max(np.abs(d2)))
    np.testing.assert_allclose(t, t2, atol=1e-9 * np.max(np.abs(t2)))
    np.testing.assert_allclose(M, M2, atol=1e-12 * np.max(np.abs(M2)))
    assert res == pytest.approx(np.linalg.norm(F), rel=1e-12)


def _wait_for(path: Path, proc, timeout=60.0):
    t0 = time.monotonic()
    while not path.exists():
        assert proc.poll() is None, proc.communicate()[1]
        assert time.monotonic() - t0 < timeout
        time.sleep(0.005)


def _signal_during_gm_sweep(tmp_path, sig, rc, said):
    for i, delay in enumerate((0.0, 0.05, 0.2, 0.5, 1.0, 1.6)):
        out = tmp_path / f"sweep{i}"
        p = subprocess.Popen([sys.executable, "-m", "solver.case", "gm_sweep", "--points", "401",
                              "--no-plots", "--no-progress", "--out", str(out)], cwd=ROOT,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             preexec_fn=child_preexec())
        # the resume file is written when the sweep starts computing
        _wait_for(tmp_path / f".sweep{i}.resume" / "sweep_state.jsonl", p)
        time.sleep(delay)
        p.send_signal(sig)
        _, err = p.communicate(timeout=120)
        assert p.returncode == rc, (delay, err)
        assert f"{said}; no results written" in err and "Traceback" not in err, err
        assert not out.exists()


@pytest.mark.slow
def test_sigint_during_gm_sweep_exits_130_without_results(tmp_path):
    # SIGINT used to land in numba's boxing of a kernel result now and then (2 of 5 tries):
    # SystemError and a traceback. Now it is deferred to the next safe point.
    _signal_during_gm_sweep(tmp_path, signal.SIGINT, 130, "interrupted")


@pytest.mark.slow
def test_sigterm_during_gm_sweep_exits_143_without_results(tmp_path):
    # the command line's SIGTERM handler raises too: the same SystemError (3 of 12 tries,
    # twice with exit status 1) until it was deferred like SIGINT
    _signal_during_gm_sweep(tmp_path, signal.SIGTERM, 143, "terminated")


def test_deferred_signals_run_their_handlers_at_the_next_check():
    import os

    from solver.gm import interrupt

    class Stop(Exception):
        pass

    def stop(signum, frame):
        raise Stop(signum)

    steps = []
    old = signal.signal(signal.SIGTERM, stop)
    # Python's own SIGINT handler, as in a terminal (a test run started in the background
    # inherits SIGINT ignored)
    old_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(Stop):
            with interrupt.deferred():
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.01)                 # a Python handler would have run by now
                steps.append("after the signal")
                interrupt.check()
                steps.append("after check")
        assert steps == ["after the signal"]
        assert signal.getsignal(signal.SIGTERM) is stop
        # Python's SIGINT handler: deferred to the end of the block when no check comes
        with pytest.raises(KeyboardInterrupt):
            with interrupt.deferred():
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.01)
                steps.append("block ends")
        assert steps[-1] == "block ends" and signal.getsignal(signal.SIGINT) is signal.default_int_handler
        # a signal that is ignored stays ignored
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        with interrupt.deferred():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.01)
            interrupt.check()
        assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGTERM, old)
        signal.signal(signal.SIGINT, old_int)


@pytest.mark.slow
def test_kernels_compile_and_cache_without_a_writable_checkout_or_home(tmp_path):
    # a checkout whose __pycache__ cannot be created (a file of that name stands in for a
    # read-only tree: the tests run as root, for whom permissions do not stop a write) and
    # a home that cannot be written: numba would find no cache and fail at import; the
    # kernels go to the temporary directory instead, and a second process loads them
    import os
    import shutil
    src = tmp_path / "checkout"
    for d in ("solver", "cases"):
        shutil.copytree(ROOT / d, src / d, ignore=shutil.ignore_patterns("__pycache__"))
    (src / "solver" / "gm" / "__pycache__").write_text("not a folder")
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = dict(os.environ, HOME="/proc/no-home", XDG_CACHE_HOME="/proc/no-home", TMPDIR=str(tmp))
    env.pop("NUMBA_CACHE_DIR", None)
    code = ("import time; t = time.perf_counter(); from solver.gm.orbits import find_orbit; "
            "from solver.gm.model import GM; o, _ = find_orbit(GM(0.3), [1.0, 0.05, 1.5708]); "
            "print(o.T, time.perf_counter() - t)")
    runs = []
    for _ in range(2):
        p = subprocess.run([sys.executable, "-c", code], cwd=src, env=env, capture_output=True,
                           text=True, timeout=600)
        assert p.returncode == 0, p.stderr
        runs.append([float(x) for x in p.stdout.split()])
    assert runs[0][0] == runs[1][0]
    cache = tmp / f"threads-numba-{os.getuid()}"
    assert any(cache.rglob("*.nbi")), "nothing cached"
    # the second process loads the kernels instead of compiling them (compiling takes
    # seconds; loading and the orbit a fraction of a second)
    assert runs[1][1] < 0.5 * runs[0][1], runs
