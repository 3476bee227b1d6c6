"""Compilation options of the GM kernels: numba, compiled once and cached on disk.

numba looks for a cache directory in this order: ``NUMBA_CACHE_DIR`` if set, the
``__pycache__`` folder next to the sources (a normal checkout), the user's cache
(``~/.cache/numba``, or ``$XDG_CACHE_HOME/numba``). In a read-only checkout without a
writable home it finds none, and ``cache=True`` then fails at import. This module
checks the same places first and, if none can be written, points numba to a folder in
the temporary directory (``threads-numba-<uid>``); only if that fails too are the
kernels compiled in every process (correct, but each process pays the cold start).
"""
from __future__ import annotations

import os
import tempfile

from numba.core import config


def writable(path: str) -> bool:
    """Whether ``path`` exists or can be created, and a file can be written in it."""
    try:
        os.makedirs(path, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
        return True
    except OSError:
        return False


def _numba_finds_one() -> bool:
    if config.CACHE_DIR:
        return writable(config.CACHE_DIR)
    if writable(os.path.join(os.path.dirname(os.path.abspath(__file__)), "__pycache__")):
        return True
    from numba.misc.appdirs import AppDirs
    return writable(AppDirs(appname="numba", appauthor=False).user_cache_dir)


def cache_location() -> bool:
    """Make sure numba has a writable cache; returns False if there is none at all."""
    if _numba_finds_one():
        return True
    uid = os.getuid() if hasattr(os, "getuid") else 0
    fallback = os.path.join(tempfile.gettempdir(), f"threads-numba-{uid}")
    if writable(fallback):
        config.CACHE_DIR = fallback
        return True
    return False


#: keyword arguments of every ``@njit`` in the GM. Of the fast-math flags only "contract"
#: (fused multiply-adds, each rounded once: at least as accurate) is allowed; no
#: reassociation and no assumptions on NaN or infinity.
JIT = dict(cache=cache_location(), nogil=True, fastmath={"contract"})
