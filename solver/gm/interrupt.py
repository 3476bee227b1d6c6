"""Ctrl-C (SIGINT) and SIGTERM around the compiled kernels of the GM.

Python's default SIGINT handler raises KeyboardInterrupt in whatever Python code runs
next, and so does the command line's SIGTERM handler (``Terminated``). When that is the
code numba runs to box a kernel's result (tuples, arrays), the exception is set while the
kernel returns normally, and the call fails with ``SystemError: CPUDispatcher(...)
returned a result with an exception set`` instead of a clean KeyboardInterrupt (the
command line then prints a traceback, not its "interrupted"/"terminated" line with exit
status 130/143).

Inside :func:`deferred` the handlers of SIGINT and SIGTERM only record the signal;
:func:`check` runs the recorded signal's own handler (which raises) at the safe points the
solvers call it from (between kernel calls: per sweep value, Newton iteration, integration
chunk and continuation step), and leaving the block runs it if a signal came after the
last check.
"""
from __future__ import annotations

import functools
import signal
import threading
from contextlib import contextmanager

#: The signals whose Python handlers are deferred.
SIGNALS = (signal.SIGINT, signal.SIGTERM)

_state: dict = {"active": False, "pending": [], "handlers": {}}


def _record(signum, frame):
    if signum not in _state["pending"]:
        _state["pending"].append(signum)


def _take_pending() -> list:
    pending = _state["pending"]
    _state["pending"] = []
    return pending


def _deliver(pending, handlers) -> None:
    # in arrival order; a handler that raises (both of ours do) ends the delivery
    for signum in pending:
        handlers[signum](signum, None)


def check() -> None:
    """Run the handler of a signal that arrived inside :func:`deferred` (it raises)."""
    if _state["pending"]:
        _deliver(_take_pending(), _state["handlers"])


@contextmanager
def deferred():
    """Defer SIGINT and SIGTERM to the next :func:`check` (re-entrant; main thread only).

    Only Python-level handlers are deferred (Python's default SIGINT handler, the command
    line's SIGTERM handler): an ignored signal (SIGINT of a background job started by a
    script), a signal at its default action and a handler installed in C are left alone.
    A signal recorded when the block ends, normally or by another exception, has its
    handler run then.
    """
    if _state["active"] or threading.current_thread() is not threading.main_thread():
        yield
        return
    handlers = {s: h for s in SIGNALS if callable(h := signal.getsignal(s))}
    if not handlers:
        yield
        return
    _state.update(active=True, pending=[], handlers=handlers)
    for s in handlers:
        signal.signal(s, _record)
    try:
        yield
    except BaseException:
        _restore(handlers)
        pending = _take_pending()
        if pending:
            try:
                _deliver(pending, handlers)
            except BaseException as e:
                raise e from None
        raise
    _restore(handlers)
    _deliver(_take_pending(), handlers)


def _restore(handlers) -> None:
    for s, h in handlers.items():
        signal.signal(s, h)
    _state.update(active=False, handlers={})


def interruptible(fn):
    """Run ``fn`` inside :func:`deferred` (a decorator for the GM's entry points)."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with deferred():
            return fn(*args, **kwargs)
    return wrapper
