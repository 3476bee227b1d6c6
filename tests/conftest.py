"""Shared test set-up: the project root on sys.path, off-screen plotting, quiet JIT; the slow marker enforced.

A test that is not marked ``slow`` fails when its set-up and call take longer than
``slow_threshold_s`` seconds (ini option, default 15 s; the environment variable
``THREADS_SLOW_THRESHOLD_S`` overrides it, e.g. on a loaded machine), so that
``pytest -m "not slow"`` stays fast.
"""
import dataclasses
import logging
import os
import signal
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
# stdlib distutils silences cffi's build chatter in the JIT; Python >= 3.12 has none.
if sys.version_info < (3, 12):
    os.environ.setdefault("SETUPTOOLS_USE_DISTUTILS", "stdlib")
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")


def pytest_addoption(parser):
    parser.addini("slow_threshold_s", "an unmarked test taking longer than this (set-up + call, seconds) fails",
                  default="15")


def _threshold(config) -> float:
    return float(os.environ.get("THREADS_SLOW_THRESHOLD_S") or config.getini("slow_threshold_s"))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    if call.when == "setup":
        item._threads_setup_s = call.duration
        return
    if call.when != "call" or not rep.passed or item.get_closest_marker("slow") is not None:
        return
    took = getattr(item, "_threads_setup_s", 0.0) + call.duration
    limit = _threshold(item.config)
    if took > limit:
        rep.outcome = "failed"
        rep.longrepr = (f"{item.nodeid} took {took:.1f} s (set-up and call) but is not marked "
                        f"@pytest.mark.slow (threshold {limit:g} s)")


@pytest.fixture
def runner(monkeypatch):
    """``runner(name, fake, *args)``: the command line's ``main([name, *args])`` in process, with the case's
    ``run`` replaced by ``fake(params, ctx)``; the logging and SIGTERM handler it installs are restored."""
    from solver import case
    from solver.framework import registry
    registry.discover()
    root = logging.getLogger()
    handlers, level, sigterm = list(root.handlers), root.level, signal.getsignal(signal.SIGTERM)

    def run(name, fake, *args):
        monkeypatch.setitem(registry._CASES, name, dataclasses.replace(registry.get(name), run=fake))
        return case.main([name, "--no-progress", *map(str, args)])
    yield run
    root.handlers[:] = handlers
    root.setLevel(level)
    signal.signal(signal.SIGTERM, sigterm)
