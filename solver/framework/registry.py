"""Registry of named cases.

A case module in the ``cases`` package calls :func:`register` at import time with its name,
its parameter dataclass, the physics terms it assembles and its ``run`` function. The
runner (:mod:`solver.case`) discovers the case modules by importing the ``cases`` package
(a plugin import, done once at start-up); :mod:`solver` itself never imports a case module
directly, so the generic code does not depend on any scene.
"""
from __future__ import annotations

import dataclasses
import importlib
import pkgutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

_CASES: dict[str, CaseSpec] = {}


@dataclass
class RunContext:
    """What a running case is given besides its parameters.

    Attributes:
        out: the results folder to write into (a temporary sibling of the final folder;
            it is renamed into place only when ``run`` returns normally).
        petsc_options: PETSc options from the command line, e.g. ``{"snes_monitor": ""}``.
        progress: show progress bars.
        resume_dir: a folder that survives an interrupted run (for resumable sweeps).
    """

    out: Path
    petsc_options: dict
    progress: bool = True
    resume_dir: Path | None = None


@dataclass(frozen=True)
class CaseSpec:
    """A registered case.

    Attributes:
        name: the case's name on the command line.
        summary: one line for ``--list``.
        params: the parameter dataclass.
        run: ``run(params, ctx) -> summary dict``.
        terms: the physics terms it assembles (documentation).
        check: cross-field rules, ``check(params)`` raising ParameterError.
        resumable: an interrupted run continues from ``ctx.resume_dir``.
        cost: ``cost(params) -> seconds``, a rough serial run-time estimate on this
            project's 2-core machine; the command line warns before a long run.
        parallel: ``run`` distributes its work over MPI ranks itself (with
            :mod:`solver.framework.parallel`); other cases run on rank 0 only under ``mpirun``.
    """

    name: str
    summary: str
    params: type
    run: Callable[[Any, RunContext], dict]
    terms: tuple = ()
    check: Callable[[Any], None] | None = None
    resumable: bool = False
    cost: Callable[[Any], float] | None = None
    parallel: bool = False


def register(name: str, summary: str, params: type, run: Callable, *, terms=(),
             check: Callable | None = None, resumable: bool = False, cost: Callable | None = None,
             parallel: bool = False) -> CaseSpec:
    """Register a case by name (called by case modules at import)."""
    if not dataclasses.is_dataclass(params):
        raise TypeError(f"case {name}: params must be a dataclass")
    spec = CaseSpec(name, summary, params, run, tuple(terms), check, resumable, cost, parallel)
    _CASES[name] = spec
    return spec


def discover(package: str = "cases") -> None:
    """Import every module of the case package so that it registers its cases."""
    pkg = importlib.import_module(package)
    for mod in pkgutil.iter_modules(pkg.__path__):
        if not mod.name.startswith("_"):
            importlib.import_module(f"{package}.{mod.name}")


def get(name: str) -> CaseSpec:
    """The case registered as ``name``; ``KeyError`` lists the valid names."""
    if name not in _CASES:
        raise KeyError(f"unknown case {name!r}; valid cases: {', '.join(sorted(_CASES))}")
    return _CASES[name]


def names() -> list[str]:
    """Names of all registered cases, sorted."""
    return sorted(_CASES)
