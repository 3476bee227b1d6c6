"""Quasi-static ramps with every change of pattern located by bisection (generic over the system).

The seed's protocol: the control parameter v (the belt speed V/U_c) is stepped along a
grid, each run starting from the final state of the previous one. Where two consecutive
grid speeds give different patterns, the transition between them is located by bisection
to ``tol``: the final bracket is at most ``2 tol`` wide and the transition is reported at
its middle, so that it lies within ``tol`` of the reported value. Each bisection run starting from the state on the side
the ramp comes from: for an up ramp the state at the lower end of the bracket, for a down
ramp the state at the upper end. When the middle run gives the pattern of that side, it
becomes the new near end (and its state the state the next bisection run starts from);
otherwise it is the new far end. A third pattern in the middle (a window between the two,
such as the W-pattern between the alternating loops and the meanders on the way up) splits
the bracket in two, each refined in turn: the near part from the near state, the far part
from the state of the middle run. Refinement runs are side branches: the grid ramp goes on
from its own grid states, so a ramp with refinement names the same patterns at the grid
speeds as one without.

Everything is written against a callable ``run_at(v, state) -> (pattern, new_state, row)``
(``state`` None: the system's standard start), so that the logic is tested on synthetic
systems with a known switch and hysteresis (tests/test_transitions.py) and run on the rod
(:func:`solver.studies.ramp.belt_run_at`). A run whose outcome is not ``usable`` (the rod:
``failed``, or ``not_periodic``) cannot bracket a transition: a grid ramp compares each
speed with the last usable one, and a bisection that meets one stops there, its transition
reported as unresolved with the bracket it had. A failed run gives no state (``new_state``
None): the ramp goes on from the last state it has.

:class:`Journal` makes any ``run_at`` resumable: every outcome (and state) is saved as it
comes, and a run started again replays the saved outcomes in order (the driver is
deterministic given its outcomes) and computes only what is missing, to the same result.
"""
from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: the outcome of one run: (pattern, state to go on from (None: none), row to record)
RunAt = Callable[[float, Any], tuple[str, Any, dict]]

#: the default tolerance on a located transition (in v): the largest distance from the reported
#: value (the middle of the final bracket) to either end of that bracket
TOL = 0.025


def _eq(a: str, b: str) -> bool:
    return a == b


def _always(p: str) -> bool:
    return True


@dataclass
class Point:
    """A run of a ramp: its speed, pattern and final state (None when it has none)."""

    v: float
    pattern: str
    state: Any = None


@dataclass
class Transition:
    """A change of pattern met in one direction, and where it is.

    Attributes:
        direction: ``up`` or ``down``.
        from_pattern: the pattern the ramp leaves.
        to_pattern: the pattern it goes into.
        lo, hi: the bracket (lo < hi): the last speed of one pattern and the first of the other.
        resolved: the bracket is at most twice the tolerance wide.
        reason: why an unresolved bracket was not narrowed further.
        runs: bisection runs spent on it.
    """

    direction: str
    from_pattern: str
    to_pattern: str
    lo: float
    hi: float
    resolved: bool
    reason: str = ""
    runs: int = 0

    @property
    def v(self) -> float:
        """The located transition: the middle of the bracket."""
        return 0.5 * (self.lo + self.hi)

    @property
    def width(self) -> float:
        """The bracket's width."""
        return self.hi - self.lo

    def as_dict(self) -> dict:
        """JSON-ready."""
        return {"direction": self.direction, "from": self.from_pattern, "to": self.to_pattern,
                "V_over_U_c": self.v, "lo": self.lo, "hi": self.hi, "width": self.width,
                "resolved": self.resolved, "reason": self.reason, "runs": self.runs}


@dataclass
class Run:
    """One run of a ramp as recorded: grid or refinement, its speed, pattern and row.

    ``attempt`` 0 is the run at a new speed; 1, 2, ... continue it at the same speed from
    its own final state (``extend``), and the last attempt is the speed's outcome.
    """

    kind: str
    direction: str
    v: float
    pattern: str
    row: dict
    attempt: int = 0


def _attempts(run_at: RunAt, v: float, state, kind: str, direction: str, usable, extend: int, record):
    """Run at v from ``state``; an unusable outcome that gave a state is continued up to ``extend`` times."""
    pat, st, row = run_at(v, state)
    record(Run(kind, direction, v, pat, row, 0))
    k = 0
    while not usable(pat) and st is not None and k < extend:
        k += 1
        pat, st2, row = run_at(v, st)
        record(Run(kind, direction, v, pat, row, k))
        st = st2 if st2 is not None else st
    return pat, st, row


@dataclass
class RampResult:
    """A ramp done: every run in order, the transitions met, where it ended.

    Attributes:
        direction: ``up`` or ``down``.
        runs: grid and refinement runs, in the order they were run.
        transitions: the changes of pattern, in ramp order.
        end: the last grid speed, its outcome and the state the ramp has there (that of
            the last run that gave one): where a ramp in the other direction starts.
    """

    direction: str
    runs: list[Run] = field(default_factory=list)
    transitions: list[Transition] = field(default_factory=list)
    end: Point | None = None

    @property
    def grid(self) -> list[Run]:
        """The runs at the grid speeds, in ramp order."""
        return [r for r in self.runs if r.kind == "grid"]


def refine(run_at: RunAt, near: Point, far: Point, *, tol: float = TOL, direction: str = "up",
           same: Callable[[str, str], bool] = _eq, usable: Callable[[str], bool] = _always,
           on_run: Callable[[Run], None] | None = None, max_depth: int = 8,
           extend: int = 0, known: dict | None = None) -> tuple[list[Transition], list[Run]]:
    """Locate the transitions between ``near`` (the side the ramp comes from, with its state) and ``far``.

    Args:
        run_at: the system (module docstring).
        near: the last point of the near pattern; its state starts the bisection runs.
        far: the first point of the other pattern (its state is not used).
        tol: the largest half-width of a final bracket (the error of the located transition).
        direction: recorded in the transitions and runs.
        same: whether two outcomes name the same pattern.
        usable: whether an outcome can bracket a transition.
        on_run: called with each bisection run as it ends.
        max_depth: how many windows within windows are followed.
        extend: how many times an unusable outcome that gave a state is continued at the same
            speed from that state (a slow transient near a threshold) before it stops the bisection.
        known: unusable outcomes already run, ``{(round(v, 9), id(start state)): pattern}``:
            a bisection run that would repeat one (the same speed from the same state, e.g. a
            failed grid speed in the middle of its bracket) is not run again.

    Returns:
        (the transitions in ramp order, the bisection runs in the order they were run).
    """
    runs: list[Run] = []
    out: list[Transition] = []

    def record(r: Run) -> None:
        runs.append(r)
        if on_run is not None:
            on_run(r)

    def go(a: Point, b: Point, depth: int) -> None:
        n = 0
        while abs(b.v - a.v) > 2 * tol * (1 + 1e-9):
            m = 0.5 * (a.v + b.v)
            seen = (known or {}).get((round(m, 9), id(a.state)))
            if seen is not None:
                out.append(_transition(direction, a, b, False, f"{seen} at v = {m:.6g} (run before)", n))
                return
            k0 = len(runs)
            pat, st, _ = _attempts(run_at, m, a.state, "refine", direction, usable, extend, record)
            n += len(runs) - k0
            if not usable(pat):
                out.append(_transition(direction, a, b, False, f"{pat} at v = {m:.6g}", n))
                return
            if same(pat, a.pattern):
                a = Point(m, a.pattern, st)
            elif same(pat, b.pattern):
                b = Point(m, b.pattern, None)
            elif depth >= max_depth:
                out.append(_transition(direction, a, b, False, f"a window of {pat} at v = {m:.6g} "
                                       f"(more than {max_depth} nested windows)", n))
                return
            else:
                # a third pattern between them: a -> pat in (a, m), then pat -> b in (m, b)
                mid = Point(m, pat, st)
                k = len(out)
                go(a, Point(m, pat, None), depth + 1)
                if len(out) > k:
                    out[k].runs += n
                go(mid, b, depth + 1)
                return
        out.append(_transition(direction, a, b, True, "", n))

    go(near, far, 0)
    return out, runs


def _transition(direction: str, a: Point, b: Point, resolved: bool, reason: str, runs: int) -> Transition:
    lo, hi = sorted((a.v, b.v))
    return Transition(direction, a.pattern, b.pattern, lo, hi, resolved, reason, runs)


def ramp(run_at: RunAt, speeds: Sequence[float], *, direction: str, start: Point | None = None,
         tol: float | None = TOL, same: Callable[[str, str], bool] = _eq,
         usable: Callable[[str], bool] = _always, on_run: Callable[[Run], None] | None = None,
         extend: int = 0) -> RampResult:
    """A quasi-static ramp over ``speeds`` (in ramp order), each change of pattern refined to ``tol``.

    Args:
        run_at: the system (module docstring).
        speeds: the grid speeds, in the order they are run.
        direction: ``up`` or ``down`` (recorded; the bracket's near side is the previous speed).
        start: a point already run that the ramp goes on from (the down ramp: the up ramp's
            last), compared with the first speed; None: the first speed from the standard start.
        tol: the tolerance of the refinement (None or 0: no refinement, the brackets are
            the grid's).
        same, usable, extend: as in :func:`refine` (grid runs are extended the same way).
        on_run: called with every run (grid and refinement) as it ends.

    Returns:
        The :class:`RampResult`.
    """
    res = RampResult(direction)
    state = start.state if start is not None else None
    prev = start if start is not None and usable(start.pattern) else None

    def record(r: Run) -> None:
        res.runs.append(r)
        if on_run is not None:
            on_run(r)

    known: dict = {}
    for v in speeds:
        start_id = id(state)
        pat, st, _ = _attempts(run_at, float(v), state, "grid", direction, usable, extend, record)
        if not usable(pat):
            known[(round(float(v), 9), start_id)] = pat
        if st is not None:
            state = st
        if not usable(pat):
            continue
        here = Point(float(v), pat, state)
        if prev is not None and not same(prev.pattern, pat):
            if tol:
                found, _ = refine(run_at, prev, here, tol=tol, direction=direction, same=same, usable=usable,
                                  on_run=record, extend=extend, known=known)
            else:
                found = [_transition(direction, prev, here, abs(here.v - prev.v) <= 1e-12, "not refined", 0)]
            res.transitions += found
        prev = here
    if res.runs:
        last = res.grid[-1]      # the last attempt at the last grid speed
        res.end = Point(last.v, last.pattern, state)
    else:
        res.end = start
    return res


def bisection_runs(width: float, tol: float) -> int:
    """Bisection runs needed to bring a bracket of ``width`` down to ``2 tol`` (with no window in it)."""
    if not tol or width <= 2 * tol * (1 + 1e-9):
        return 0
    return int(math.ceil(math.log2(width / (2 * tol)) - 1e-9))


# ---------------------------------------------------------------------------------------
# resumable runs


class Journal:
    """``run_at`` made resumable: each outcome saved as it comes, replayed in order when run again.

    The states are kept by ``save_state(path, state)`` / ``load_state(path)`` (one file per
    run that has one), the outcomes in ``journal.json`` with ``meta`` (what identifies the
    computation: a journal of another one is discarded). Replay checks that the calls come
    with the same speed and the same start (the state of which earlier run, or the standard
    start); a different call ends the replay and everything after it is computed again.
    States are handed out as :class:`Saved` handles and read from disk only when a real run
    needs them.
    """

    def __init__(self, folder: Path | None, meta: dict, run_at: RunAt, *, save_state, load_state,
                 state_ext: str = "npz"):
        self.folder = None if folder is None else Path(folder)
        self.meta = json.loads(json.dumps(meta, default=str))
        self._run_at = run_at
        self._save_state, self._load_state = save_state, load_state
        self._ext = state_ext
        self.entries: list[dict] = []
        self.replayed = 0
        self._pos = 0
        if self.folder is not None:
            self.entries = self._read()

    def _read(self) -> list[dict]:
        try:
            d = json.loads((self.folder / "journal.json").read_text())
        except (OSError, ValueError):
            return []
        if d.get("meta") != self.meta:
            return []
        return list(d.get("entries", []))

    def _write(self) -> None:
        from solver.framework.results import write_text_atomic
        self.folder.mkdir(parents=True, exist_ok=True)
        write_text_atomic(self.folder / "journal.json", json.dumps({"meta": self.meta, "entries": self.entries},
                                                                   default=_plain))

    def _state_path(self, k: int) -> Path:
        return self.folder / f"state-{k:05d}.{self._ext}"

    def __call__(self, v: float, state) -> tuple[str, Any, dict]:
        """``run_at(v, state)``: the saved outcome when replaying, else a real run, saved."""
        src = state.index if isinstance(state, Saved) else (None if state is None else -2)
        k = self._pos
        if k < len(self.entries):
            e = self.entries[k]
            if e["v"] == float(v) and e["source"] == src and src != -2:
                self._pos += 1
                self.replayed += 1
                st = Saved(k, self) if e["has_state"] else None
                return e["pattern"], st, e["row"]
            del self.entries[k:]          # a different computation from here on
        real = state.load() if isinstance(state, Saved) else state
        pat, st, row = self._run_at(float(v), real)
        e = {"v": float(v), "source": src, "pattern": pat, "row": row, "has_state": st is not None}
        handle = None
        if st is not None:
            handle = Saved(k, self, st)
            if self.folder is not None:
                self.folder.mkdir(parents=True, exist_ok=True)
                self._save_state(self._state_path(k), st)
        self.entries.append(e)
        self._pos += 1
        if self.folder is not None:
            self._write()
        return pat, handle, row


class Saved:
    """A state of a journaled run: in memory when just computed, else read from the journal's folder."""

    def __init__(self, index: int, journal: Journal, state=None):
        self.index = index
        self._journal = journal
        self._state = state

    def load(self):
        """The state itself."""
        if self._state is None:
            self._state = self._journal._load_state(self._journal._state_path(self.index))
        return self._state


def _plain(o):
    import numpy as np
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o))
