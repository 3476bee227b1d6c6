"""Smoke and contract tests of the dragged_sweep and onset_map cases (subprocesses)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from helpers import mpirun, run_case

from solver.framework.results import read_csv

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args, tmp, prefix=()):
    return run_case(*args, out=tmp, prefix=prefix)


@pytest.mark.slow
def test_dragged_sweep_branch(tmp_path):
    out = tmp_path / "sweep"
    p = _cli("dragged_sweep", "--cells", "30", "--V-max-over-Uc", "2", "--V-min-over-Uc", "0.5",
             "--profiles-at", "0.6,1.5", "--meanders-at", "0.9", "--meander-time", "40", "--no-progress", tmp=out)
    assert p.returncode == 0, p.stderr
    b = read_csv(out / "branch.csv")
    s = json.loads((out / "summary.json").read_text())
    for c in ("V", "V_over_U_c", "contact_x", "heel_angle", "tension_contact", "L"):
        assert c in b
    assert s["reached_V_min"] and b["V_over_U_c"][0] == pytest.approx(2.0)
    assert np.nanmax(b["power_relative_error"]) < 1e-5
    # the belt stops pulling a little above U_c, where the backward heel appears
    first = s["tension_sign_change_V_over_U_c"][0]
    assert 1.0 < first < 1.1
    assert s["backward_heel_appears_V_over_U_c"][0] == pytest.approx(first, abs=0.03)
    for f in ("branch.png", "radius_profiles.png", "profiles/V_over_Uc_0.6.csv", "profiles/steady_coiling.csv",
              "profiles/meander_V_over_Uc_0.9.csv"):
        assert (out / f).exists(), f
    # the seed's Fig. 2 claim, below V_c: the meandering thread arrives at about U_c (not at V)
    # and its time-averaged a(z) is that of steady coiling, unlike the (unstable) steady one
    m = s["meanders"][0]
    assert "error" not in m, m
    assert m["U_contact_mean_over_U_c"] == pytest.approx(1.0, abs=0.05)
    assert m["a_of_z_max_relative_deviation_from_coiling"] < 0.03
    assert m["y_amplitude_over_R_c"] > 0.1


def test_onset_map_bad_range(tmp_path):
    p = _cli("onset_map", "--H-min", "1.2", "--H-max", "0.6", tmp=tmp_path / "m")
    assert p.returncode == 2 and "--H-max" in p.stderr and "Traceback" not in p.stderr
    p = _cli("onset_map", "--H-min", "0.01", tmp=tmp_path / "m")
    assert p.returncode == 2 and "--H-min" in p.stderr


@pytest.mark.slow
def test_onset_map_processes_and_mpi_agree(tmp_path):
    args = ["onset_map", "--H-min", "0.6", "--H-max", "1.0", "--points", "2", "--cells", "20",
            "--scan-points", "6", "--no-progress", "--no-plots"]
    p = _cli(*args, "--workers", "2", tmp=tmp_path / "proc")
    assert p.returncode == 0, p.stderr
    a = read_csv(tmp_path / "proc" / "onset_map.csv")
    assert sorted(a["worker"]) == [0, 1]
    assert np.all(np.abs(a["V_c_over_U_c"] - 1) < 0.05)
    prefix = mpirun(2)
    if prefix is None:
        pytest.skip("no mpirun")
    p = _cli(*args, tmp=tmp_path / "mpi", prefix=prefix)
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "mpi" / "summary.json").read_text())
    assert s["parallel"] == "mpi (2 ranks)"
    m = read_csv(tmp_path / "mpi" / "onset_map.csv")
    assert np.allclose(m["V_c"], a["V_c"], rtol=1e-7)
    assert not list(tmp_path.glob(".mpi.partial-*"))
