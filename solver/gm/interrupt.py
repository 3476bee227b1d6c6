"""Ctrl-C (SIGINT) around the compiled kernels of the GM.

Python's default SIGINT handler raises KeyboardInterrupt in whatever Python code runs
next. When that is the code numba runs to box a kernel's result (tuples, arrays), the
exception is set while the kernel returns normally, and the call fails with
``SystemError: CPUDispatcher(...) returned a result with an exception set`` instead of a
clean KeyboardInterrupt (the command line then prints a traceback, not its
"interrupted" line with exit status 130).

Inside :func:`deferred` the handler only records the signal; :func:`check` raises
KeyboardInterrupt at the safe points the solvers call it from (between kernel calls: per
sweep value, Newton iteration, integration chunk and continuation step), and leaving the
block raises it if a signal came after the last check.
"""
from __future__ import annotations

import functools
import signal
import threading
from contextlib import contextmanager

_state = {"active": False, "pending": False}


def _record(signum, frame):
    _state["pending"] = True


def _take_pending() -> bool:
    pending = _state["pending"]
    _state["pending"] = False
    return pending


def check() -> None:
    """Raise KeyboardInterrupt if SIGINT arrived inside :func:`deferred`."""
    if _take_pending():
        raise KeyboardInterrupt


@contextmanager
def deferred():
    """Defer SIGINT to the next :func:`check` (re-entrant; main thread only).

    Only Python's default handler is replaced: an ignored SIGINT (a background job) or a
    handler installed by the caller is left alone. A signal recorded when the block ends,
    normally or by another exception, raises KeyboardInterrupt then.
    """
    if (_state["active"] or threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler):
        yield
        return
    _state["active"] = True
    _state["pending"] = False
    signal.signal(signal.SIGINT, _record)
    try:
        yield
    except BaseException:
        _restore()
        if _take_pending():
            raise KeyboardInterrupt from None
        raise
    _restore()
    check()


def _restore() -> None:
    signal.signal(signal.SIGINT, signal.default_int_handler)
    _state["active"] = False


def interruptible(fn):
    """Run ``fn`` inside :func:`deferred` (a decorator for the GM's entry points)."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with deferred():
            return fn(*args, **kwargs)
    return wrapper
