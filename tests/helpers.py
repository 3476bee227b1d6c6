"""Helpers shared by the test files: running a case as a subprocess, fitted convergence orders."""
from __future__ import annotations

import os
import shutil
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


def run_case(*args, out=None, timeout: float = 900, prefix=(), cwd=ROOT, **kw) -> subprocess.CompletedProcess:
    """Run ``python -m solver.case ARGS [--out OUT]`` and capture its output (text).

    Args:
        args: the case name and its flags.
        out: the results folder (appended as ``--out``), or None.
        timeout: seconds before the run is killed (and the test fails).
        prefix: a launcher, e.g. the result of :func:`mpirun`.
        cwd: the working folder.
        kw: passed to :func:`subprocess.run` (e.g. ``preexec_fn``).
    """
    cmd = [*prefix, *case_command(*args, *(("--out", out) if out is not None else ()))]
    return subprocess.run(cmd, cwd=cwd, env=ENV, capture_output=True, text=True, timeout=timeout, **kw)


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
