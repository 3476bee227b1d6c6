"""Memory: what a run of a given size needs, what this machine has, and running out of it.

A parameter class may describe the memory its sizes need by a method
``memory_need(self, petsc_options)`` returning a :class:`Need` (the rod cases do, through
:class:`solver.rod.parameters.DiscParams`: the sizes are ``--cells`` and ``--degree``).
The command line (:mod:`solver.case`) then

* refuses, before anything is built, a size that certainly cannot run here
  (:func:`refusal`): one whose matrix needs more nonzeros than PETSc's indices address
  (2^31 - 1 with 32-bit indices), or whose lower bound :attr:`Need.at_least` exceeds the
  memory this process can still get (:func:`available`);
* turns running out of memory during the run (:func:`exhausted`: ``MemoryError``, PETSc
  error code 55, a failed ``PetscMalloc``) into one line naming the sizes, with the
  estimate :attr:`Need.about` and what was available.

What a process can get (:func:`available`) is the smallest of: the memory the kernel
reports available (``MemAvailable`` plus free swap in ``/proc/meminfo``); the address-space
limit (``ulimit -v``, ``prlimit --as``) less the address space already mapped (``VmSize``);
a cgroup v2 memory limit (``memory.max`` less ``memory.current``).
"""
from __future__ import annotations

import contextlib
import math
import re
import resource
from dataclasses import dataclass
from pathlib import Path

#: Nonzeros one matrix may hold with PETSc's 32-bit indices (its row offsets are PetscInt).
INDEX_LIMIT_32 = 2**31 - 1


@dataclass(frozen=True)
class Need:
    """The memory one process of a run of given sizes needs (each --workers process or MPI rank its own).

    Attributes:
        sizes: the size flags as given, e.g. ``"--cells 1000000 --degree 3"``.
        flags: the flags that set the size, e.g. ``("--cells", "--degree")``.
        about: the expected peak [bytes] (an estimate; see the parameter class).
        at_least: a lower bound [bytes]: the run cannot start with less.
        nonzeros: nonzeros of the largest matrix (checked against PETSc's index range), or 0.
    """

    sizes: str
    flags: tuple[str, ...]
    about: float
    at_least: float
    nonzeros: int = 0

    @property
    def reduce(self) -> str:
        """``"reduce --cells or --degree"``."""
        return "reduce " + " or ".join(self.flags) if self.flags else "reduce the problem size"


def gigabytes(b: float) -> str:
    """A size in bytes as ``"2.3 GB"`` (``"120 MB"`` below 1 GB)."""
    if b >= 1e9:
        return f"{b / 1e9:.3g} GB"
    return f"{b / 1e6:.3g} MB"


def _kib(text: str, key: str) -> float | None:
    for ln in text.splitlines():
        if ln.startswith(key + ":"):
            with contextlib.suppress(ValueError, IndexError):
                return float(ln.split()[1]) * 1024.0
    return None


def available() -> tuple[float, str]:
    """The memory this process can still get [bytes], and what limits it (see the module docstring).

    Returns ``(inf, "")`` when nothing can be read.
    """
    best, why = math.inf, ""
    with contextlib.suppress(OSError):
        info = Path("/proc/meminfo").read_text()
        avail = _kib(info, "MemAvailable")
        if avail is not None:
            best, why = avail + (_kib(info, "SwapFree") or 0.0), "memory available on this machine"
    with contextlib.suppress(OSError, ValueError):
        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
        if soft != resource.RLIM_INFINITY:
            used = _kib(Path("/proc/self/status").read_text(), "VmSize") or 0.0
            if soft - used < best:
                best, why = max(soft - used, 0.0), f"address space left under the limit of {gigabytes(soft)}"
    with contextlib.suppress(OSError, ValueError):
        cg = Path("/sys/fs/cgroup")
        top = (cg / "memory.max").read_text().strip()
        if top != "max":
            left = float(top) - float((cg / "memory.current").read_text())
            if left < best:
                best, why = max(left, 0.0), f"memory left under the cgroup limit of {gigabytes(float(top))}"
    return best, why


def need_of(prm, petsc_options: dict | None = None) -> Need | None:
    """The :class:`Need` of a parameter instance (its ``memory_need(petsc_options)``), or None."""
    fn = getattr(prm, "memory_need", None)
    return fn(dict(petsc_options or {})) if callable(fn) else None


def index_limit() -> int:
    """Nonzeros a PETSc matrix may hold (2^31 - 1 with 32-bit indices)."""
    try:
        import numpy as np
        from petsc4py import PETSc
        return int(np.iinfo(PETSc.IntType).max)
    except Exception:       # noqa: BLE001  (no PETSc: assume the common 32-bit build)
        return INDEX_LIMIT_32


def refusal(need: Need | None, avail: tuple[float, str] | None = None) -> str | None:
    """Why a run of this size certainly cannot run here (one line), or None."""
    if need is None:
        return None
    have, why = available() if avail is None else avail
    if need.at_least > have:
        return (f"{need.sizes} needs at least {gigabytes(need.at_least)} of memory (about "
                f"{gigabytes(need.about)}), more than the {gigabytes(have)} {why}; {need.reduce}")
    limit = index_limit()
    if need.nonzeros > limit:
        return (f"{need.sizes} is too large: its matrix would have {need.nonzeros:.3g} nonzeros, more than "
                f"PETSc's indices address ({limit:.3g}); {need.reduce}")
    return None


def exhausted(e: BaseException) -> bool:
    """Whether an exception means the process ran out of memory.

    ``MemoryError`` (Python, numpy, and ``std::bad_alloc`` of C++ code), PETSc's error code
    55 (``PETSC_ERR_MEM``) in petsc4py's ``PETSc.Error``, in the ``RuntimeError`` of
    dolfinx's C++ layer ("PETSc error code is: 55") or quoted by a ``SolveError`` ("error
    code 55"), and a PETSc error raised in ``PetscMalloc`` (PETSc 3.18 may report such a
    failure under another code, measured: 10).
    """
    if isinstance(e, MemoryError):
        return True
    if not isinstance(e, Exception):
        return False
    if getattr(e, "ierr", None) == 55:
        return True
    text = str(e)
    return bool(_OOM.search(text))


# "PETSc error code is: 55" (dolfinx), "error code 55" (petsc4py, and the solvers' SolveErrors
# that quote it), PETSc's "Out of memory", a traceback through PetscMalloc
_OOM = re.compile(r"error code (is: )?55\b|[Oo]ut of memory|PetscMalloc")


def message(need: Need | None, avail: tuple[float, str] | None = None) -> str:
    """The one-line report of a run that ran out of memory.

    Args:
        need: what the sizes need (None: a case without a memory estimate).
        avail: :func:`available` when the run started (default: now).
    """
    have, why = available() if avail is None else avail
    left = f"{gigabytes(have)} {why} at the start" if math.isfinite(have) else ""
    if need is None:
        return "out of memory" + (f" ({left})" if left else "") + "; reduce the problem size"
    left = f"; {left}" if left else ""
    return f"out of memory with {need.sizes} (this size needs about {gigabytes(need.about)}{left}); {need.reduce}"
