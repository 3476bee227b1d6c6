"""Tests of the studies made of belt runs: belt_ramp (hysteresis) and phase_diagram (cases/belt_ramp.py,
cases/phase_diagram.py, solver/studies/ramp.py).

Small meshes and short waits: these check that a ramp names the patterns as independent runs
do, that the intervals are in gm_sweep's format, and that the diagram is the same serial,
resumed after an interruption, and under MPI.
"""
from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import mpirun, run_case, terminate_when

from solver.framework.results import read_csv
from solver.studies.ramp import intervals, schedule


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


PD = ["phase_diagram", "--H-min", "0.9", "--H-max", "1.0", "--H-points", "2", "--v-min", "0.1", "--v-max", "1.1",
      "--v-points", "2", "--cells", "16", "--wait-periods", "3", "--no-progress", "--no-plots"]


def _diagram(folder):
    d = read_csv(folder / "phase_diagram.csv")
    return [(h, v, p) for h, v, p in zip(d["H"], d["V_over_U_c"], d["pattern"])]


@pytest.mark.slow
def test_phase_diagram_resumes_and_runs_under_mpi(tmp_path):
    ref = run_case(*PD, out=tmp_path / "serial", timeout=1200)
    assert ref.returncode == 0, ref.stderr
    want = _diagram(tmp_path / "serial")
    assert len(want) == 4 and {h for h, _, _ in want} == {0.9, 1.0}
    # interrupted after the first height is done: the rerun computes only the other one
    work = tmp_path / "int"
    work.mkdir()
    rc, err = terminate_when([*PD, "--out", str(work / "pd")],
                             lambda: bool(list((work / ".pd.resume").glob("item-*.pkl"))), wait=900)
    assert rc == 143, err
    again = run_case(*PD, out=work / "pd", timeout=1200)
    assert again.returncode == 0, again.stderr
    s = json.loads((work / "pd" / "summary.json").read_text())
    assert s["resumed_heights"] >= 1
    got = _diagram(work / "pd")
    assert got == want
    prefix = mpirun(2)
    if prefix is None:
        pytest.skip("no mpirun")
    m = run_case(*PD, out=tmp_path / "mpi", prefix=prefix, timeout=1200)
    assert m.returncode == 0, m.stderr
    sm = json.loads((tmp_path / "mpi" / "summary.json").read_text())
    assert sm["parallel"] == "mpi (2 ranks)"
    assert _diagram(tmp_path / "mpi") == want
    d1, d2 = read_csv(tmp_path / "serial" / "phase_diagram.csv"), read_csv(tmp_path / "mpi" / "phase_diagram.csv")
    f1 = np.array([float(x) if x not in ("", "None") else np.nan for x in d1["amplitude_over_R_c"]])
    f2 = np.array([float(x) if x not in ("", "None") else np.nan for x in d2["amplitude_over_R_c"]])
    assert np.allclose(f1, f2, rtol=1e-8, equal_nan=True)
