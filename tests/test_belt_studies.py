"""Tests of the studies made of belt runs: belt_ramp (hysteresis) and phase_diagram (cases/belt_ramp.py,
cases/phase_diagram.py, solver/studies/ramp.py, solver/studies/phase.py).

Fast: the boundaries of a diagram made of synthetic ramps (a known switch with hysteresis at
every height) and its pictures. Slow, on the rod: a ramp names the patterns as independent
runs do and reproduces itself; a refined transition lies between its bracketing speeds,
whose runs have the two patterns; the diagram is the same serial, resumed after SIGTERM
(in the middle of a height), and under MPI.
"""
from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import mpirun, run_case, terminate_when

from solver.framework.results import read_csv, write_csv, write_json
from solver.studies import phase
from solver.studies.ramp import intervals, rod_same, rod_usable, schedule
from solver.studies.transitions import ramp


def test_schedule_and_intervals_in_gm_sweep_format():
    s = schedule(0.0, 0.3, 0.1)
    assert [v for _, v in s] == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.2, 0.1, 0.0])
    assert [d for d, _ in s] == ["up"] * 4 + ["down"] * 3
    with pytest.raises(ValueError):
        schedule(0.0, 0.25, 0.1)
    rows = [{"direction": d, "V_over_U_c": v, "pattern": p} for (d, v), p in
            zip(s, ["steady_coiling", "translated_coiling", "translated_coiling", "alternating_loops",
                    "alternating_loops", "translated_coiling", "steady_coiling"])]
    assert intervals(rows, "up") == [["steady_coiling", 0.0, 0.0], ["translated_coiling", 0.1, 0.2],
                                     ["alternating_loops", 0.3, 0.3]]
    # down: listed in increasing v, as gm_sweep's (hysteresis: the loops survive down to 0.2)
    assert intervals(rows, "down") == [["steady_coiling", 0.0, 0.0], ["translated_coiling", 0.1, 0.1],
                                       ["alternating_loops", 0.2, 0.3]]


@pytest.mark.slow
def test_a_ramp_step_too_fine_is_refused_before_its_schedule_is_built():
    # 1.2e7 speeds would be built (and the memory filled) before the first run: refused at once
    from solver.case import parse_case_args
    from solver.errors import ParameterError
    from solver.framework import registry
    registry.discover()
    with pytest.raises(ParameterError, match="--dv: at most 1000 speeds"):
        parse_case_args(registry.get("belt_ramp"), ["--dv", "1e-7"])
    with pytest.raises(ParameterError, match="--fine-dv"):
        parse_case_args(registry.get("belt_ramp"), ["--fine-window", "0.5,0.6", "--fine-dv", "1e-6"])


@pytest.mark.slow
def test_ramp_names_the_patterns_of_independent_runs(tmp_path):
    """A ramp 0 -> 0.15 -> 0 U_c at H = 1 against a belt run at 0.15 U_c from the standard start."""
    common = ["--cells", "20", "--no-progress", "--no-plots"]
    r = run_case("belt_ramp", "--v-max", "0.15", "--dv", "0.15", "--measure-periods", "3", "--wait-periods", "25",
                 *common, out=tmp_path / "ramp", timeout=1200)
    assert r.returncode == 0, r.stderr
    iv = json.loads((tmp_path / "ramp" / "intervals.json").read_text())
    assert set(iv) == {"up", "down"}
    assert iv["up"] == [["steady_coiling", 0.0, 0.0], ["translated_coiling", 0.15, 0.15]]
    assert iv["down"] == [["steady_coiling", 0.0, 0.0], ["translated_coiling", 0.15, 0.15]]
    ramp = read_csv(tmp_path / "ramp" / "ramp.csv")
    b = run_case("belt", "--V-over-Uc", "0.15", *common, out=tmp_path / "belt", timeout=1200)
    assert b.returncode == 0, b.stderr
    s = json.loads((tmp_path / "belt" / "summary.json").read_text())
    assert s["pattern"] == "translated_coiling"
    f_ramp = float(ramp["frequency_over_Omega_c"][(ramp["direction"] == "up") & (ramp["V_over_U_c"] == 0.15)][0])
    # the same attractor reached two ways: the frequency to the return tolerance (1e-3)
    assert abs(f_ramp / s["frequency_over_Omega_c"] - 1) < 2e-3, (f_ramp, s["frequency_over_Omega_c"])
    summ = json.loads((tmp_path / "ramp" / "summary.json").read_text())
    assert summ["radius_collapse"]["largest_relative_deviation"] < 0.05
    assert (tmp_path / "ramp" / "gm_intervals.json").is_file()


# ---------------------------------------------------------------------------------------
# the diagram's boundaries and pictures, from synthetic ramps


def _synthetic_heights(Hs, v_up, v_down, tol=0.025):
    """Ramps up and down at each H of a system with translated coiling below a switch and loops above."""
    out = []
    for H in Hs:
        up_at, down_at = v_up(H), v_down(H)

        def system(v, state, up_at=up_at, down_at=down_at):
            s = state or "translated_coiling"
            if s == "translated_coiling":
                new = "alternating_loops" if v >= up_at else ("steady_coiling" if v == 0 else s)
            else:
                new = "translated_coiling" if v <= down_at else s
            return new, new, {"V_over_U_c": v}

        grid = phase.speeds(0.0, 1.1, 16)
        up = ramp(system, grid, direction="up", tol=tol, same=rod_same, usable=rod_usable)
        dn = ramp(system, grid[-2::-1], direction="down", start=up.end, tol=tol, same=rod_same, usable=rod_usable)
        U_c = 0.1 * H ** 2
        rows = []
        for r in up.runs + dn.runs:
            rows.append({"H": H, "U_c": U_c, "Omega_c": 1.0, "R_c": 0.1, "V": r.v * U_c, "V_over_U_c": r.v,
                         "direction": r.direction, "kind": r.kind, "pattern": r.pattern, "wall_time_s": 1.0,
                         "worker": 0, "reason": ""})
        out.append({"H": H, "U_c": U_c, "rows": rows, "runs": len(rows), "replayed": 0,
                    "transitions": {"up": [t.as_dict() for t in up.transitions],
                                    "down": [t.as_dict() for t in dn.transitions]}})
    return out


def test_boundaries_of_synthetic_ramps_with_hysteresis(tmp_path):
    Hs = [round(x, 10) for x in np.linspace(0.5, 1.4, 10)]
    heights = _synthetic_heights(Hs, lambda H: 0.40 + 0.02 * H, lambda H: 0.30)
    b = phase.boundaries(heights[::-1], 0.025)         # any order of the heights
    assert set(b) == {"up", "down", "hysteresis", "tolerance"}
    (u,), (d,) = b["up"], b["down"]
    assert (u["from"], u["to"]) == ("translated_coiling", "alternating_loops")
    assert (d["from"], d["to"]) == ("alternating_loops", "translated_coiling")
    assert list(u["V_over_U_c"]) == ["0.5", "0.6", "0.7", "0.8", "0.9", "1", "1.1", "1.2", "1.3", "1.4"]
    for h, v in u["V_over_U_c"].items():
        assert abs(v - (0.40 + 0.02 * float(h))) <= 0.025
        lo, hi = u["bracket"][h]
        assert lo < 0.40 + 0.02 * float(h) <= hi
    assert all(abs(v - 0.30) <= 0.025 for v in d["V_over_U_c"].values())
    assert u["spread"] == pytest.approx(np.ptp(list(u["V_over_U_c"].values())))
    assert d["spread"] < 0.05 and u["heights"] == d["heights"] == 10 and not u["unresolved"]
    (hy,) = b["hysteresis"]
    assert hy["patterns"] == ["translated_coiling", "alternating_loops"]
    for h, w in hy["width"].items():
        assert abs(w - (0.10 + 0.02 * float(h))) <= 0.05
        assert hy["band"][h] == [d["V_over_U_c"][h], u["V_over_U_c"][h]]
    # steady coiling at V = 0 is translated coiling: no transition there
    assert all(t["from"] != "steady_coiling" and t["to"] != "steady_coiling" for t in b["up"] + b["down"])
    # the folder's pictures
    rows = [r for h in heights for r in h["rows"]]
    write_csv(tmp_path / "phase_diagram.csv", list(phase.COLUMNS), [[r.get(c) for c in phase.COLUMNS] for r in rows])
    write_json(tmp_path / "boundaries.json", b)
    from postprocess import plot_folder
    s = plot_folder(tmp_path, "phase_diagram", {"boundaries": b, "params": {}})
    assert s["pictures"] == ["phase_diagram_V.png", "phase_diagram_V_over_Uc.png"] and s["warnings"] == []
    for f in s["pictures"]:
        assert (tmp_path / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_unresolved_and_window_transitions_in_boundaries():
    heights = [{"H": 0.6, "transitions": {"up": [
        {"from": "alternating_loops", "to": "W_pattern", "V_over_U_c": 0.56, "lo": 0.55, "hi": 0.57,
         "resolved": True, "reason": ""},
        {"from": "W_pattern", "to": "meanders", "V_over_U_c": 0.66, "lo": 0.65, "hi": 0.67, "resolved": True,
         "reason": ""}], "down": []}},
        {"H": 0.7, "transitions": {"up": [
            {"from": "alternating_loops", "to": "meanders", "V_over_U_c": 0.6, "lo": 0.55, "hi": 0.65,
             "resolved": False, "reason": "failed at v = 0.6"}], "down": []}}]
    b = phase.boundaries(heights, 0.025)
    names = [(e["from"], e["to"]) for e in b["up"]]
    assert names == [("alternating_loops", "W_pattern"), ("alternating_loops", "meanders"), ("W_pattern", "meanders")]
    am = b["up"][1]
    assert am["mean"] is None and am["heights"] == 0 and am["unresolved"]["0.7"]["reason"] == "failed at v = 0.6"
    assert b["hysteresis"] == [] and b["down"] == []


# ---------------------------------------------------------------------------------------
# on the rod


@pytest.mark.slow
def test_ramp_refines_a_transition_between_its_bracketing_runs_and_reproduces_itself(tmp_path):
    """H = 1, 0.8 -> 1.1 -> 0.8 U_c: meanders and straight, each change located by bisection to 0.025."""
    args = ["belt_ramp", "--v-min", "0.8", "--v-max", "1.1", "--dv", "0.3", "--no-progress", "--no-plots"]
    r = run_case(*args, out=tmp_path / "a", timeout=1200)
    assert r.returncode == 0, r.stderr
    tr = json.loads((tmp_path / "a" / "transitions.json").read_text())
    ramp_csv = read_csv(tmp_path / "a" / "ramp.csv")
    grid = {(d, v): p for d, v, p, k in zip(ramp_csv["direction"], ramp_csv["V_over_U_c"], ramp_csv["pattern"],
                                              ramp_csv["kind"]) if k == "grid"}
    assert grid[("up", 0.8)] == "meanders" and grid[("up", 1.1)] == "straight"
    assert grid[("down", 0.8)] == "meanders"
    (down,) = tr["down"]
    assert (down["from"], down["to"]) == ("straight", "meanders") and down["resolved"]
    checked = 0
    for d in ("up", "down"):
        for t in tr[d]:
            assert 0.8 <= t["lo"] < t["V_over_U_c"] < t["hi"] <= 1.1
            if not t["resolved"]:
                continue
            assert t["hi"] - t["lo"] <= 2 * 0.025 + 1e-9
            # the runs at the two ends of the final bracket have the two patterns (from the near side)
            near, far = (t["lo"], t["hi"]) if d == "up" else (t["hi"], t["lo"])
            # (the speeds as the CSV writes them: 0.95, not the bisection's 0.9500000000000001)
            at = {round(float(v), 9): p for dd, v, p in zip(ramp_csv["direction"], ramp_csv["V_over_U_c"],
                                                            ramp_csv["pattern"]) if dd == d}
            assert at[round(near, 9)] == t["from"] and at[round(far, 9)] == t["to"], (t, at)
            checked += 1
    assert checked >= 1
    # run again: the same runs, the same patterns, the same numbers
    r2 = run_case(*args, out=tmp_path / "b", timeout=1200)
    assert r2.returncode == 0, r2.stderr
    again = read_csv(tmp_path / "b" / "ramp.csv")
    assert list(again["pattern"]) == list(ramp_csv["pattern"])
    assert list(again["V_over_U_c"]) == list(ramp_csv["V_over_U_c"])
    assert json.loads((tmp_path / "b" / "transitions.json").read_text()) == tr
    # and the down ramp's 0.8 (reached from the straight thread) is an independent run's attractor
    b = run_case("belt", "--V-over-Uc", "0.8", "--cells", "24", "--periods", "40", "--no-progress", "--no-plots",
                 out=tmp_path / "belt", timeout=1200)
    assert b.returncode == 0, b.stderr
    s = json.loads((tmp_path / "belt" / "summary.json").read_text())
    f = [float(x) for dd, v, x, k in zip(ramp_csv["direction"], ramp_csv["V_over_U_c"],
                                          ramp_csv["frequency_over_Omega_c"], ramp_csv["kind"])
         if dd == "down" and v == 0.8 and k == "grid"][0]
    assert s["pattern"] == "meanders" and abs(f / s["frequency_over_Omega_c"] - 1) < 2e-3


PD = ["phase_diagram", "--H-min", "0.9", "--H-max", "1.0", "--H-points", "2", "--v-min", "0.8", "--v-max", "1.1",
      "--v-points", "2", "--refine-tol", "0.04", "--no-progress", "--no-plots"]


def _diagram(folder):
    d = read_csv(folder / "phase_diagram.csv")
    return [(h, dd, k, v, p) for h, dd, k, v, p in zip(d["H"], d["direction"], d["kind"], d["V_over_U_c"],
                                                        d["pattern"])]


def _journal_runs(resume):
    n = 0
    for f in resume.glob("height-*/journal.json"):
        try:
            n = max(n, len(json.loads(f.read_text())["entries"]))
        except (OSError, ValueError, KeyError):
            pass
    return n


@pytest.mark.slow
def test_phase_diagram_resumes_and_runs_under_mpi(tmp_path):
    ref = run_case(*PD, out=tmp_path / "serial", timeout=1800)
    assert ref.returncode == 0, ref.stderr
    want = _diagram(tmp_path / "serial")
    assert {h for h, *_ in want} == {0.9, 1.0} and {d for _, d, *_ in want} == {"up", "down"}
    assert any(k == "refine" for _, _, k, _, _ in want)
    bnd = json.loads((tmp_path / "serial" / "boundaries.json").read_text())
    assert set(bnd) >= {"up", "down"} and bnd["down"]
    s = json.loads((tmp_path / "serial" / "summary.json").read_text())
    assert s["load_balance"]["workers"]["0"]["items"] == 2 and 0 < s["transition_time_share"] < 1
    # interrupted in the middle of the first height (3 runs done): the rerun replays them
    work = tmp_path / "int"
    work.mkdir()
    rc, err = terminate_when([*PD, "--out", str(work / "pd")], lambda: _journal_runs(work / ".pd.resume") >= 3,
                             wait=900)
    assert rc == 143, err
    # resumed with another number of workers (not part of the runs' identity): still replayed
    again = run_case(*PD, "--workers", "2", out=work / "pd", timeout=1800)
    assert again.returncode == 0, again.stderr
    s2 = json.loads((work / "pd" / "summary.json").read_text())
    assert s2["replayed_runs"] >= 3
    assert _diagram(work / "pd") == want
    assert json.loads((work / "pd" / "boundaries.json").read_text()) == bnd
    prefix = mpirun(2)
    if prefix is None:
        pytest.skip("no mpirun")
    m = run_case(*PD, out=tmp_path / "mpi", prefix=prefix, timeout=1800)
    assert m.returncode == 0, m.stderr
    sm = json.loads((tmp_path / "mpi" / "summary.json").read_text())
    assert sm["parallel"] == "mpi (2 ranks)" and set(sm["load_balance"]["workers"]) == {"0", "1"}
    assert _diagram(tmp_path / "mpi") == want
    assert json.loads((tmp_path / "mpi" / "boundaries.json").read_text()) == bnd
    d1, d2 = read_csv(tmp_path / "serial" / "phase_diagram.csv"), read_csv(tmp_path / "mpi" / "phase_diagram.csv")
    for col in ("amplitude_over_R_c", "frequency_over_Omega_c"):
        f1 = np.array([float(x) if x not in ("", "None") else np.nan for x in d1[col]])
        f2 = np.array([float(x) if x not in ("", "None") else np.nan for x in d2[col]])
        assert np.allclose(f1, f2, rtol=1e-8, equal_nan=True), col


def test_schedule_with_a_fine_window_on_the_way_up():
    s = schedule(0.0, 1.0, 0.25, True, (0.5, 0.6), 0.025)
    up = [v for d, v in s if d == "up"]
    assert up == pytest.approx([0.0, 0.25, 0.5, 0.525, 0.55, 0.575, 0.6, 0.75, 1.0])
    assert [v for d, v in s if d == "down"] == pytest.approx([0.75, 0.5, 0.25, 0.0])
    with pytest.raises(ValueError):
        schedule(0.0, 1.0, 0.25, True, (0.9, 1.1), 0.025)
