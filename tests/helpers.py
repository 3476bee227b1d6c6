"""Helpers shared by the test files: running a case as a subprocess, fitted convergence orders."""
from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

#: The environment of a case run by a test: off-screen pictures, quiet JIT (stdlib distutils,
#: which exists only before Python 3.12: see conftest.py), the project importable.
ENV = {**os.environ, "MPLBACKEND": "Agg", "PYVISTA_OFF_SCREEN": "true", "PYTHONPATH": str(ROOT)}
if sys.version_info < (3, 12):
    ENV["SETUPTOOLS_USE_DISTUTILS"] = "stdlib"


def case_command(*args) -> list[str]:
    """The command line ``python -m solver.case ARGS`` of this interpreter."""
    return [sys.executable, "-m", "solver.case", *map(str, args)]


def child_preexec(then=None):
    """A ``preexec_fn`` for a case's subprocess: SIGINT back to its default action, then ``then()``.

    A shell without job control starts background commands with SIGINT ignored (``make test &``
    in a script, the CI's root suites), and an ignored signal stays ignored across exec;
    Python then installs no KeyboardInterrupt handler, and a child would not see the SIGINT
    a test sends it (it ran to completion, exit 0). The tests model a run in the foreground
    of a terminal, where Ctrl-C reaches it, whatever the test run itself inherited.

    Args:
        then: another ``preexec_fn`` to call afterwards (e.g. dropping privileges), or None.
    """
    def preexec():
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        if then is not None:
            then()
    return preexec


def run_case(*args, out=None, timeout: float = 900, prefix=(), cwd=ROOT, **kw) -> subprocess.CompletedProcess:
    """Run ``python -m solver.case ARGS [--out OUT]`` and capture its output (text).

    Args:
        args: the case name and its flags.
        out: the results folder (appended as ``--out``), or None.
        timeout: seconds before the run is killed (and the test fails).
        prefix: a launcher, e.g. the result of :func:`mpirun`.
        cwd: the working folder.
        kw: passed to :func:`subprocess.run`; a ``preexec_fn`` runs after :func:`child_preexec`'s.
    """
    cmd = [*prefix, *case_command(*args, *(("--out", out) if out is not None else ()))]
    return subprocess.run(cmd, cwd=cwd, env=ENV, capture_output=True, text=True, timeout=timeout,
                          preexec_fn=child_preexec(kw.pop("preexec_fn", None)), **kw)


@contextlib.contextmanager
def case_process(*args, cwd=ROOT, preexec_fn=None):
    """``python -m solver.case ARGS`` started in the background (stdout and stderr piped, text).

    Yields the :class:`subprocess.Popen`; on leaving the block a child that still runs is
    killed, whatever happened inside. ``preexec_fn`` replaces :func:`child_preexec`.
    """
    p = subprocess.Popen(case_command(*args), cwd=cwd, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, preexec_fn=preexec_fn or child_preexec())
    try:
        yield p
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


def terminate_when(args, ready, *, wait: float = 600, delay: float = 0.0, cwd=ROOT) -> tuple[int, str]:
    """Start ``python -m solver.case ARGS``, send it SIGTERM once ``ready()`` holds (then ``delay`` s).

    Returns (exit status, stderr). Fails the test when the run ends first or ``ready`` takes
    longer than ``wait`` seconds; the child is killed whatever happens.
    """
    import time
    with case_process(*args, cwd=cwd) as p:
        t0 = time.time()
        while not ready():
            assert p.poll() is None, p.communicate()
            assert time.time() - t0 < wait, f"not ready after {wait} s"
            time.sleep(0.1)
        time.sleep(delay)
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=120)
    return p.returncode, err


def mpirun(n: int) -> list[str] | None:
    """The ``mpirun`` prefix for ``n`` ranks (oversubscribed: the CI machine has 2 cores), or None."""
    exe = shutil.which("mpirun")
    if exe is None:
        return None
    root = ["--allow-run-as-root"] if os.geteuid() == 0 else []
    return [exe, *root, "--oversubscribe", "-n", str(n)]


def error_lines(stderr: str) -> list[str]:
    """The lines of stderr that are not warnings."""
    return [ln for ln in stderr.strip().splitlines() if ln.strip() and "warn" not in ln.lower()]


def fitted_order(h, err):
    """Least-squares slope of log err against log h."""
    return float(np.polyfit(np.log(h), np.log(err), 1)[0])
