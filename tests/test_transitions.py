"""The transition refinement of quasi-static ramps (solver/studies/transitions.py) on synthetic systems.

The systems have known switches: a two-state system with hysteresis (A -> B at v_up on the
way up, B -> A at v_down < v_up on the way down), a window of a third pattern on the way up
narrower than the grid step, and runs that fail inside a bracket. The refinement must find
each switch to the stated tolerance, with every bisection run started from a state of the
side the ramp comes from (a bisection started from the other side would find v_down on the
way up).
"""
from __future__ import annotations

import numpy as np
import pytest

from solver.studies.transitions import TOL, Journal, Point, bisection_runs, ramp, refine

GRID = np.linspace(0.0, 1.1, 16)   # the phase diagram's speeds (step 0.0733)


class Hysteretic:
    """A below v_up when coming from A, B above v_down when coming from B; the state is the pattern."""

    def __init__(self, v_up: float, v_down: float, fail: tuple[float, float] | None = None):
        self.v_up, self.v_down, self.fail = v_up, v_down, fail
        self.calls: list[tuple[float, str | None]] = []

    def __call__(self, v, state):
        self.calls.append((v, state))
        if self.fail is not None and self.fail[0] <= v <= self.fail[1]:
            return "failed", None, {"v": v, "pattern": "failed"}
        s = state or "A"
        if s == "A":
            new = "B" if v >= self.v_up else "A"
        else:
            new = "A" if v <= self.v_down else "B"
        return new, new, {"v": v, "pattern": new}


class Window:
    """A, then a window of W in [w_lo, w_hi) reached only from A, then M; from M straight back to A below m_down."""

    def __init__(self, w_lo=0.60, w_hi=0.64, m_down=0.45):
        self.w_lo, self.w_hi, self.m_down = w_lo, w_hi, m_down
        self.starts: list[tuple[float, str | None]] = []

    def __call__(self, v, state):
        self.starts.append((v, state))
        s = state or "A"
        if s in ("A", "W"):
            new = "A" if v < self.w_lo else ("W" if v < self.w_hi else "M")
        else:
            new = "M" if v > self.m_down else "A"
        return new, new, {"v": v}


def _up_down(system, tol=TOL, usable=lambda p: p != "failed"):
    up = ramp(system, GRID, direction="up", tol=tol, usable=usable)
    down = ramp(system, GRID[-2::-1], direction="down", start=up.end, tol=tol, usable=usable)
    return up, down


@pytest.mark.parametrize("v_up,v_down", [(0.437, 0.283), (0.5, 0.5), (0.9001, 0.05), (0.2934, 0.2933)])
def test_hysteresis_located_to_the_tolerance_in_both_directions(v_up, v_down):
    sysm = Hysteretic(v_up, v_down)
    up, down = _up_down(sysm)
    assert [(t.from_pattern, t.to_pattern) for t in up.transitions] == [("A", "B")]
    assert [(t.from_pattern, t.to_pattern) for t in down.transitions] == [("B", "A")]
    tu, td = up.transitions[0], down.transitions[0]
    for t, true in ((tu, v_up), (td, v_down)):
        assert t.resolved and t.width <= 2 * TOL + 1e-12
        # the switch lies in the final bracket (A up to and excluding v_up: lo < v_up <= hi)
        assert t.lo - 1e-12 <= true <= t.hi + 1e-12
        assert abs(t.v - true) <= TOL + 1e-12
        assert t.runs <= bisection_runs(GRID[1] - GRID[0], TOL)
    # the grid ramp is the ramp without refinement: the same patterns at the grid speeds
    plain_up, plain_down = _up_down(Hysteretic(v_up, v_down), tol=None)
    assert [r.pattern for r in up.grid] == [r.pattern for r in plain_up.grid]
    assert [r.pattern for r in down.grid] == [r.pattern for r in plain_down.grid]
    assert [r.v for r in down.grid] == pytest.approx(list(GRID[-2::-1]))


def test_bisection_runs_start_from_the_near_side():
    """Up: every bisection run starts from an A state (the lower end); down: from a B state."""
    sysm = Hysteretic(0.437, 0.283)
    up = ramp(sysm, GRID, direction="up", tol=TOL)
    # one call per run, in the order recorded
    assert len(sysm.calls) == len(up.runs) and [c[0] for c in sysm.calls] == [r.v for r in up.runs]
    bis = [c for c, r in zip(sysm.calls, up.runs) if r.kind == "refine"]
    assert bis and all(s == "A" for _, s in bis)
    sysm.calls.clear()
    down = ramp(sysm, GRID[-2::-1], direction="down", start=up.end, tol=TOL)
    bis = [c for c, r in zip(sysm.calls, down.runs) if r.kind == "refine"]
    assert bis and all(s == "B" for _, s in bis)


def test_starting_from_the_far_side_would_find_the_other_threshold():
    """The protocol matters: bisecting the up bracket from the B state finds v_down's side, not v_up."""
    sysm = Hysteretic(0.437, 0.283)
    lo, hi = 0.3, 0.5
    right, _ = refine(sysm, Point(lo, "A", "A"), Point(hi, "B", None), tol=TOL)
    wrong, _ = refine(sysm, Point(hi, "B", "B"), Point(lo, "A", None), tol=TOL)
    assert abs(right[0].v - 0.437) <= TOL
    # from B the whole bracket (above v_down) stays B: the 'transition' is pinned at the bracket's end
    assert wrong[0].v < 0.33 and abs(wrong[0].v - 0.437) > TOL


@pytest.mark.parametrize("seed", range(5))
def test_random_switches_within_tolerance(seed):
    rng = np.random.default_rng(seed)
    for _ in range(20):
        v_up = float(rng.uniform(0.01, 1.09))
        v_down = float(rng.uniform(0.005, v_up))
        for tol in (0.025, 0.01):
            up, down = _up_down(Hysteretic(v_up, v_down), tol=tol)
            assert abs(up.transitions[0].v - v_up) <= tol + 1e-12
            assert abs(down.transitions[0].v - v_down) <= tol + 1e-12


def test_a_window_narrower_than_the_grid_step_is_found_on_the_way_up_only():
    sysm = Window(0.60, 0.64, 0.45)
    up, down = _up_down(sysm)
    # the grid alone sees A (0.587) then M (0.660): the bisection finds the W between them
    assert [r.pattern for r in up.grid if 0.58 < r.v < 0.67] == ["A", "M"]
    got = [(t.from_pattern, t.to_pattern) for t in up.transitions]
    assert got == [("A", "W"), ("W", "M")]
    a_w, w_m = up.transitions
    assert abs(a_w.v - 0.60) <= TOL and abs(w_m.v - 0.64) <= TOL
    assert a_w.resolved and w_m.resolved and a_w.hi <= w_m.lo + 1e-12
    # finer: the W -> M part is bisected from the W state of the middle run
    fine = Window(0.60, 0.64, 0.45)
    up_fine = ramp(fine, GRID, direction="up", tol=0.005)
    assert [(t.from_pattern, t.to_pattern) for t in up_fine.transitions] == [("A", "W"), ("W", "M")]
    assert all(abs(t.v - x) <= 0.005 for t, x in zip(up_fine.transitions, (0.60, 0.64)))
    assert any(s == "W" for _, s in fine.starts)
    # down: M straight into A at 0.45, no W
    assert [(t.from_pattern, t.to_pattern) for t in down.transitions] == [("M", "A")]
    assert abs(down.transitions[0].v - 0.45) <= TOL


def test_a_failed_run_leaves_the_transition_unresolved_with_its_bracket():
    # grid: 0.293 A, 0.367 fails, 0.44 B (v_up = 0.36): the bracket (0.293, 0.44), middle 0.367 fails again
    sysm = Hysteretic(0.36, 0.1, fail=(0.34, 0.38))
    up = ramp(sysm, GRID, direction="up", tol=TOL, usable=lambda p: p != "failed")
    assert [r.pattern for r in up.grid][:7] == ["A"] * 5 + ["failed", "B"]
    (t,) = up.transitions
    assert not t.resolved and "failed" in t.reason
    assert t.lo == pytest.approx(GRID[4]) and t.hi == pytest.approx(GRID[6])
    # the ramp went on from the last good state: the run after the failure started from A
    assert sysm.calls[6] == (pytest.approx(GRID[6]), "A")
    # the bracket's middle is the failed grid speed, from the same state: not run again
    assert "run before" in t.reason and len(sysm.calls) == len(up.runs)
    assert sum(1 for v, _ in sysm.calls if abs(v - GRID[5]) < 1e-9) == 1


def test_equivalent_patterns_are_not_refined():
    def system(v, state):
        p = "steady_coiling" if v == 0 else "translated_coiling"
        return p, p, {}

    same = lambda a, b: {a, b} <= {"steady_coiling", "translated_coiling"} or a == b   # noqa: E731
    r = ramp(system, GRID[:4], direction="up", tol=TOL, same=same)
    assert r.transitions == [] and len(r.runs) == 4


class Interrupt(Exception):
    pass


def test_journal_resumes_to_the_same_result(tmp_path):
    """Interrupted after 9 runs and started again: 9 replayed, the rest computed, the same transitions."""
    def save(path, st):
        path.write_text(st)

    def load(path):
        return path.read_text()

    def full(system, folder):
        j = Journal(folder, {"case": "t"}, system, save_state=save, load_state=load, state_ext="txt")
        up = ramp(j, GRID, direction="up", tol=TOL)
        down = ramp(j, GRID[-2::-1], direction="down", start=up.end, tol=TOL)
        return j, up, down

    _, ref_up, ref_down = full(Window(), None)
    total = len(ref_up.runs) + len(ref_down.runs)

    calls = {"n": 0}
    inner = Window()

    def failing(v, st):
        calls["n"] += 1
        if calls["n"] > 9:
            raise Interrupt
        return inner(v, st)

    with pytest.raises(Interrupt):
        full(failing, tmp_path / "j")
    again = Window()
    j, up, down = full(again, tmp_path / "j")
    assert j.replayed == 9 and len(again.starts) == total - 9
    for a, b in ((up, ref_up), (down, ref_down)):
        assert [t.as_dict() for t in a.transitions] == [t.as_dict() for t in b.transitions]
        assert [(r.kind, r.v, r.pattern) for r in a.runs] == [(r.kind, r.v, r.pattern) for r in b.runs]
    # a journal of another computation is not replayed
    other = Window()
    j2 = Journal(tmp_path / "j", {"case": "other"}, other, save_state=save, load_state=load, state_ext="txt")
    ramp(j2, GRID[:3], direction="up")
    assert j2.replayed == 0 and len(other.starts) == 3


class Slow:
    """A -> B at v_up; within 0.06 of v_up a run does not settle at once (not_periodic) but does when continued."""

    def __init__(self, v_up=0.5):
        self.v_up = v_up

    def __call__(self, v, state):
        if isinstance(state, tuple):          # continued at the same speed: settles
            return state[1], state[1], {}
        s = state or "A"
        new = "B" if v >= self.v_up else s
        if abs(v - self.v_up) < 0.06:
            return "not_periodic", ("pending", new), {}
        return new, new, {}


def test_a_slow_run_is_continued_at_its_speed():
    usable = lambda p: p != "not_periodic"      # noqa: E731
    plain = ramp(Slow(), GRID, direction="up", tol=TOL, usable=usable)
    (t,) = plain.transitions
    assert not t.resolved and "not_periodic" in t.reason
    ext = ramp(Slow(), GRID, direction="up", tol=TOL, usable=usable, extend=1)
    (t,) = ext.transitions
    assert t.resolved and abs(t.v - 0.5) <= TOL
    cont = [r for r in ext.runs if r.attempt == 1]
    assert cont and all(r.pattern in ("A", "B") for r in cont)
    # every not_periodic run was followed by its continuation at the same speed
    for a, b in zip(ext.runs[:-1], ext.runs[1:]):
        if a.pattern == "not_periodic":
            assert b.attempt == a.attempt + 1 and b.v == a.v and b.kind == a.kind
