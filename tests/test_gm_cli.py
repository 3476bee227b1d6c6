"""The gm_* cases from the command line: outputs, keys, failure paths (subprocess smoke tests)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import helpers
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def run_case(*args, timeout=120):
    p = helpers.run_case(*args, "--no-progress", timeout=timeout)
    return p.returncode, p.stdout, p.stderr


def test_gm_orbit_outputs(tmp_path):
    out = tmp_path / "o"
    rc, so, se = run_case("gm_orbit", "--v", "0.3", "--out", str(out))
    assert rc == 0, se
    s = json.loads((out / "summary.json").read_text())
    for k in ("pattern", "period", "multipliers", "stable", "period_over_coil", "symmetric", "winding"):
        assert k in s
    # from the perturbed v = 0 coil the thread settles on alternating loops at v = 0.3
    # (translated coiling is stable there too: hysteresis)
    assert s["pattern"] == "alternating_loops" and s["symmetric"] and s["stable"]
    assert s["period"] == pytest.approx(2 * math.pi * s["period_over_coil"], rel=1e-14)
    assert 3.0 < s["period_over_coil"] < 3.5
    for f in ("orbit.csv", "trace.csv", "orbit.png", "params.json"):
        assert (out / f).is_file()
    from solver.framework.results import read_csv
    orb = read_csv(out / "orbit.csv")
    # one period: the orbit closes on itself
    assert abs(orb["x"][-1] - orb["x"][0]) < 1e-9 and abs(orb["y"][-1] - orb["y"][0]) < 1e-9


def test_gm_orbit_straight_at_v1(tmp_path):
    rc, so, se = run_case("gm_orbit", "--v", "1", "--out", str(tmp_path / "s"), "--no-plots")
    assert rc == 0, se
    s = json.loads((tmp_path / "s" / "summary.json").read_text())
    assert s["pattern"] == "straight" and s["period"] is None
    # the fixed point: on the x axis, tangent -e_x
    x, y, th = s["fixed_point"]
    assert abs(y) < 1e-6 and abs(abs(th) - math.pi) < 1e-6


#: gm_orbit's refusals: each message and the inputs that must draw it
ORBIT_REFUSALS = {
    "--v must be in [0, 1]": [["--v", "1.5"], ["--v", "-0.1"]],
    "--b must be in (0, 1)": [["--b", "1"], ["--b", "0"]],
    "expected a number": [["--v", "abc"], ["--b", "x"]],
    "no such file": [["--kappa-table", "/nonexistent.csv"]],
    "go together": [["--start-x", "1.0"]],
}


@pytest.mark.parametrize("args,msg", [(args, msg) for msg, inputs in ORBIT_REFUSALS.items() for args in inputs])
def test_gm_orbit_bad_input(tmp_path, args, msg):
    out = tmp_path / "bad"
    rc, so, se = run_case("gm_orbit", *args, "--out", str(out))
    assert rc == 2
    assert "Traceback" not in se and len(se.strip().splitlines()) == 1
    assert msg in se
    assert not out.exists()


def test_gm_orbit_from_a_given_start_reaches_the_w_pattern(tmp_path):
    out = tmp_path / "w"
    rc, so, se = run_case("gm_orbit", "--v", "0.6", "--start-x", "-1", "--start-y", "0.4",
                          "--start-theta", "0.3", "--out", str(out), "--no-plots")
    assert rc == 0, se
    s = json.loads((out / "summary.json").read_text())
    # coexisting with the meanders that the default start reaches at this v
    assert s["pattern"] == "W_pattern" and not s["symmetric"] and abs(s["winding"]) == 1
    assert s["stable"] and 2.0 < s["period_over_coil"] < 2.2


def test_gm_orbit_ramp_reaches_translated_coiling(tmp_path):
    out = tmp_path / "r"
    rc, so, se = run_case("gm_orbit", "--v", "0.3", "--ramp", "30", "--out", str(out), "--no-plots")
    assert rc == 0, se
    s = json.loads((out / "summary.json").read_text())
    # raised quasi-statically from v = 0 the coil stays a coil (stable up to v = 0.3253)
    assert s["pattern"] == "translated_coiling" and s["winding"] in (1, -1)


def test_gm_sweep_bad_range(tmp_path):
    rc, so, se = run_case("gm_sweep", "--v-min", "0.6", "--v-max", "0.4", "--out", str(tmp_path / "x"))
    assert rc == 2 and "--v-min must be below --v-max" in se and "Traceback" not in se


def test_gm_orbit_with_a_table_law(tmp_path):
    from solver.gm.curvature import seed_law
    law = seed_law()
    rr, pp = np.meshgrid(np.linspace(0.05, 2.5, 30), np.linspace(-math.pi, math.pi, 48, endpoint=False))
    tab = tmp_path / "kappa.csv"
    from solver.framework.results import write_columns
    write_columns(tab, dict(r=rr.ravel(), phi=pp.ravel(), kappa=law(rr, pp).ravel()))
    rc, so, se = run_case("gm_orbit", "--v", "0.2", "--kappa-table", str(tab), "--out", str(tmp_path / "t"),
                          "--no-plots")
    assert rc == 0, se
    rc2, _, se2 = run_case("gm_orbit", "--v", "0.2", "--out", str(tmp_path / "u"), "--no-plots")
    a = json.loads((tmp_path / "t" / "summary.json").read_text())
    b = json.loads((tmp_path / "u" / "summary.json").read_text())
    assert a["law"]["code"] == 1 and b["law"]["code"] == 0
    # the table samples the seed law: same orbit to the fit's accuracy (rms ~1e-4)
    assert a["pattern"] == b["pattern"] == "translated_coiling"
    assert a["period"] == pytest.approx(b["period"], rel=1e-3)


def test_gm_sweep_small(tmp_path):
    out = tmp_path / "sw"
    rc, so, se = run_case("gm_sweep", "--points", "21", "--out", str(out))
    assert rc == 0, se
    iv = json.loads((out / "intervals.json").read_text())
    assert set(iv) >= {"up", "down"}
    for key in ("up", "down"):
        for pat, lo, hi in iv[key]:
            assert isinstance(pat, str) and 0 <= lo <= hi <= 1
    assert iv["up"][0][0] == "steady_coiling" and iv["up"][-1][0] == "straight"
    for f in ("sweep_up.csv", "sweep_down.csv", "hysteresis.png", "summary.json"):
        assert (out / f).is_file()


@pytest.mark.slow
def test_gm_bifurcation_outputs(tmp_path):
    out = tmp_path / "bf"
    rc, so, se = run_case("gm_bifurcation", "--out", str(out), timeout=300)
    assert rc == 0, se
    bifs = json.loads((out / "bifurcations.json").read_text())
    assert isinstance(bifs, list) and bifs
    for b in bifs:
        assert {"type", "v", "branch"} <= set(b)
        assert b["type"] in ("fold", "period_doubling", "torus", "symmetry_breaking")
    from solver.framework.results import read_csv
    br = read_csv(out / "branches.csv")
    for c in ("v", "period", "amplitude", "mu1_re", "mu2_re", "stable", "branch"):
        assert c in br
    assert "W_pattern" in set(br["branch"].tolist())
    assert (out / "bifurcation_diagram.png").is_file()


def test_gm_sweep_resumes_after_an_interruption(tmp_path, monkeypatch):
    import solver.gm.analysis as A
    from cases.gm_sweep import GMSweepParams, run
    from solver.framework.registry import RunContext
    from solver.framework.results import read_csv
    p = GMSweepParams(points=15, plots=False)
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    run(p, RunContext(out=fresh, petsc_options={}, progress=False, resume_dir=tmp_path / "r0"))
    # interrupt during the down sweep (the 20th orbit), then start again
    real = A.find_orbit
    count = iter(range(1, 1000))

    def flaky(*a, **k):
        if next(count) == 20:
            raise KeyboardInterrupt
        return real(*a, **k)
    monkeypatch.setattr(A, "find_orbit", flaky)
    out = tmp_path / "again"
    out.mkdir()
    resume = tmp_path / "r1"
    with pytest.raises(KeyboardInterrupt):
        run(p, RunContext(out=out, petsc_options={}, progress=False, resume_dir=resume))
    monkeypatch.setattr(A, "find_orbit", real)
    s = run(p, RunContext(out=out, petsc_options={}, progress=False, resume_dir=resume))
    assert s["resumed_values"] == 19
    a = json.loads((fresh / "intervals.json").read_text())
    b = json.loads((out / "intervals.json").read_text())
    assert a == b
    for f in ("sweep_up.csv", "sweep_down.csv"):
        ca, cb = read_csv(fresh / f), read_csv(out / f)
        # the resumed sweep restarts from the saved state: same orbits to Newton accuracy
        np.testing.assert_allclose(ca["period"], cb["period"], rtol=1e-9, equal_nan=True)
