"""The SI stitch predictor (``stitch``, ``stitch_map``, :mod:`solver.studies.stitch*`): units, lookups, design.

Runs are kept cheap: 30 P3 cells (U_c to about 1e-8 against 160 cells), GM sweeps on 41
or 101 values of v, no inertia check unless it is the point of the test.
"""
import json
import math

import numpy as np
import pytest
from helpers import error_lines, run_case

G = 9.81
#: honey-like (10 Pa s at 1420 kg/m^3) and silicone-oil-like (60,000 cSt): nu [m^2/s], a0 [m], Q [m^3/s], H [m], V [m/s]
FLUIDS = {"honey": (7e-3, 1e-3, 3e-8, 0.012, 5e-3), "silicone_oil": (0.06, 1.5e-3, 3e-8, 0.05, 0.028)}
CHEAP = ["--cells", "30", "--no-plots", "--no-progress"]


def run_here(case, args, out):
    """Run a case in this process (the compiled forms and kernels are shared between tests)."""
    from solver.case import parse_case_args
    from solver.framework import registry
    from solver.framework.results import ResultsFolder

    registry.discover()
    spec = registry.get(case)
    prm, _, petsc = parse_case_args(spec, [*map(str, args), "--out", str(out)])
    with ResultsFolder(out, case) as tmp:
        spec.run(prm, registry.RunContext(out=tmp, petsc_options=petsc, progress=False))
    return json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def table():
    from solver.gm.curvature import seed_law
    from solver.studies.stitch_table import GMTable
    return GMTable(seed_law(), 201)   # stitch's default grid, step 0.005


@pytest.mark.parametrize("fluid", sorted(FLUIDS))
def test_si_prediction_is_the_dimensionless_one_converted_by_hand(tmp_path, fluid):
    """SI in, SI out: equal to the dimensionless coil and GM orbit converted by hand.

    By hand: l = (nu^2/g)^(1/3), tau = (nu/g^2)^(1/3); H = H*/l, a0 = a0*/l,
    U0 = Q tau/(pi a0*^2 l) ... , V = V* tau/l. The coil is solved on the same mesh from the
    same guess and the GM orbit is refined by Newton shooting to a residual of 1e-11 from
    another start, so the two routes agree to about 1e-11; the tolerance is 1e-9 (1e-8 for
    the width, sampled here on 40,000 points a period). The summary's own SI numbers must
    equal its dimensionless ones converted, to round-off (1e-13).
    """
    from solver.gm.analysis import START
    from solver.gm.model import GM
    from solver.gm.orbits import find_orbit, orbit_trajectory
    from solver.rod.model import Thread
    from solver.rod.scenes.steady import Discretisation, solve_steady

    nu, a0_si, Q_si, H_si, V_si = FLUIDS[fluid]
    s = run_here("stitch", ["--nu", nu, "--a0-si", a0_si, "--Q-si", Q_si, "--H-si", H_si, "--V-si", V_si,
                            "--no-inertia-check", "--no-multistart", "--gm-points", 41, *CHEAP], tmp_path / fluid)
    ell, tau = (nu**2 / G) ** (1 / 3), (nu / G**2) ** (1 / 3)
    a0 = a0_si / ell
    U0 = Q_si * tau / ell**3 / (math.pi * a0**2)
    _, res = solve_steady(Thread(H=H_si / ell, a0=a0, U0=U0), Discretisation(n_cells=30, degree=3))
    v = V_si * tau / ell / res.U_c
    model = GM(v)
    orb, _ = find_orbit(model, START)
    _, traj = orbit_trajectory(model, orb, 1, points_per_period=40000)
    width = np.ptp(traj[:, 1])   # sampled: off by (T/40000)^2 kappa/8 < 1e-9 relative
    by_hand = {"U_c_si": res.U_c * ell / tau, "V_over_U_c": v, "period_si": orb.T * res.R_c / res.U_c * tau,
               "wavelength_si": V_si * orb.T * res.R_c / res.U_c * tau, "width_si": width * res.R_c * ell}
    for k, want in by_hand.items():
        assert s[k] == pytest.approx(want, rel=1e-8 if k == "width_si" else 1e-9), k
    assert s["pattern"] == ("translated_coiling" if fluid == "honey" else "meanders")
    # the summary's SI numbers are its own dimensionless ones, converted (round-off)
    gm, sc = s["gm"], s["scales"]
    assert s["period_si"] == pytest.approx(gm["period_R_c"] * s["R_c"] / s["U_c"] * sc["time_scale_s"], rel=1e-13)
    assert s["wavelength_si"] == pytest.approx(gm["wavelength_R_c"] * s["R_c"] * sc["length_scale_m"], rel=1e-13)
    assert s["width_si"] == pytest.approx(gm["width_R_c"] * s["R_c"] * sc["length_scale_m"], rel=1e-13)
    assert s["wavelength_si"] == pytest.approx(s["V_si"] * s["period_si"], rel=1e-13)
    assert s["U_c_si"] == pytest.approx(s["U_c"] * sc["speed_scale_m_s"], rel=1e-14)


def test_dimensionless_thread_with_nu_equals_its_si_form(tmp_path):
    """--H, --a0, --U0 with --nu give the stitch of the same thread in metres (to 1e-9: two FE solves, two GM runs)."""
    nu, H, a0, U0 = 1e-2, 0.8, 0.03, 0.003
    ell, tau = (nu**2 / G) ** (1 / 3), (nu / G**2) ** (1 / 3)
    common = ["--nu", nu, "--V-si", 0.01, "--no-inertia-check", "--no-multistart", "--gm-points", 41, *CHEAP]
    a = run_here("stitch", [*common, "--H", H, "--a0", a0, "--U0", U0], tmp_path / "a")
    b = run_here("stitch", [*common, "--H-si", repr(H * ell), "--a0-si", repr(a0 * ell),
                            "--Q-si", repr(math.pi * a0**2 * U0 * ell**3 / tau)], tmp_path / "b")
    assert a["pattern"] == b["pattern"] == "alternating_loops"
    for k in ("U_c_si", "V_over_U_c", "period_si", "wavelength_si", "width_si"):
        assert a[k] == pytest.approx(b[k], rel=1e-9), k
    assert a["params"]["si"]["H_m"] == pytest.approx(H * ell, rel=1e-14)


def test_lookup_interpolates_the_exact_orbits(table):
    """Between grid values (step 0.005) the looked-up period and width match the exact orbit to 1e-3.

    Linear interpolation errs by about h^2 T''/8 (measured below 2e-4 inside the runs);
    the boundaries are resolved to half a step.
    """
    for q in (0.103, 0.257, 0.414, 0.612, 0.873):
        st = table.orbit_at(q, "up")
        p, T, W = table.lookup(np.array([q]))
        assert p[0] == st.pattern
        assert T[0] == pytest.approx(st.T, rel=1e-3)
        assert W[0] == pytest.approx(st.width, rel=1e-3)
    p, T, W = table.lookup(np.array([0.0, 1.0, 1.7]))
    assert list(p) == ["steady_coiling", "straight", "straight"]
    assert T[0] == pytest.approx(2 * math.pi, rel=1e-9) and W[0] == pytest.approx(2.0, rel=1e-4)
    assert np.isnan(T[1]) and W[1] == 0.0


def test_coexisting_patterns_and_hysteresis(table):
    """The W-pattern coexists with the meanders (neither sweep of this grid meets it); at v = 0.3 the sweeps disagree.

    On a grid of step 0.005 the up sweep leaves the alternating loops (fold at 0.55514) for
    the meanders; on a grid of step 0.01 it lands on the W-pattern instead (measured): which
    of the two a belt reaches there depends on how it speeds up, hence the warning.
    """
    (w,) = [b for b in table.other_windows() if b["pattern"] == "W_pattern"]
    # the W-pattern's stable range is 0.55402..0.67349 (docs/gm.md): to the grid step 0.005
    assert abs(w["v"][0] - 0.554) < 0.005 and abs(w["v"][1] - 0.6735) < 0.005
    assert table.other_at(np.array([0.6, 0.7]))[0] == "W_pattern" and table.other_at(np.array([0.7]))[0] == ""
    h = table.hysteresis(0.3)
    assert h["up"] == "translated_coiling" and h["down"] == "alternating_loops"
    # translated coiling is stable up to 0.32534, alternating loops from 0.28866 (docs/gm.md)
    assert abs(h["v"][0] - 0.28866) < 0.005 and abs(h["v"][1] - 0.32534) < 0.005
    assert table.hysteresis(0.1) is None


@pytest.mark.slow
def test_design_hits_the_wavelength(tmp_path):
    """The forward prediction at the designed setting has the asked wavelength to 1 %.

    Fixed height (meanders, 8 mm), and a designed height (alternating loops, 15 mm, with a
    belt-speed range): each setting is fed back to ``stitch`` as a fresh forward run. The
    design refines its root on the same exact orbits to 1e-12, so the agreement is far
    better than the 1 % asked (measured 7e-14 at a fixed height).
    """
    fluid = ["--nu", 1e-2, "--a0-si", 1.08e-3, "--Q-si", 8.5e-8, "--gm-points", 101, "--no-inertia-check",
             "--no-multistart", *CHEAP]
    runs = [("meanders", 8e-3, ["--H-si", 0.0217]),
            ("alternating_loops", 15e-3, ["--design-height", "--H-si-range", "0.01,0.03", "--H-points", 6,
                                          "--V-si-range", "0.005,0.04"])]
    for k, (pattern, lam, extra) in enumerate(runs):
        d = run_here("stitch", [*fluid, "--design", pattern, "--wavelength-si", lam, *extra], tmp_path / f"d{k}")
        assert d["design"]["found"], d["design"]["statement"]
        st = d["design"]["setting"]
        assert st["clean"]
        f = run_here("stitch", [*fluid, "--H-si", repr(st["H_si"]), "--V-si", repr(st["V_si"])], tmp_path / f"f{k}")
        assert f["pattern"] == pattern
        assert abs(f["wavelength_si"] / lam - 1) < 0.01
        if "--V-si-range" in extra:
            assert 0.005 <= st["V_si"] <= 0.04


@pytest.mark.slow
def test_design_without_a_setting_says_so(tmp_path):
    """A wavelength no setting gives, and the W-pattern (never reached by speeding up): exit 0, found false.

    On the default grid (step 0.005) the up sweep never lays the W-pattern; on a grid of
    step 0.01 it does (see test_coexisting_patterns_and_hysteresis), so the default is used.
    """
    fluid = ["--nu", 1e-2, "--a0-si", 1.08e-3, "--Q-si", 8.5e-8, "--H-si", 0.0217, "--no-inertia-check", *CHEAP]
    d = run_here("stitch", [*fluid, "--design", "alternating_loops", "--wavelength-si", 0.5], tmp_path / "a")
    assert not d["design"]["found"] and d["pattern"] is None
    assert "no setting" in d["design"]["statement"] and "wavelengths" in d["design"]["statement"]
    d = run_here("stitch", [*fluid, "--design", "W_pattern", "--wavelength-si", 0.015], tmp_path / "w")
    assert not d["design"]["found"] and "never laid by a belt that speeds up" in d["design"]["statement"]


@pytest.mark.slow
def test_map_boundaries_agree_with_gm_sweep_through_uc_curve(tmp_path):
    """Pattern boundaries of the map = gm_sweep's intervals times uc_curve's U_c(H), to the map's grid.

    Three independent runs: ``gm_sweep`` (the GM alone), ``uc_curve`` (the FE alone, in
    dimensionless units) and ``stitch_map``. Along each row of the map, the pattern changes
    between two neighbouring belt speeds V_j < V_j+1; the GM boundary between those patterns
    lies in [hi, lo'] (the end of one interval, the start of the next, in v). Mapped through
    U_c(H) it must overlap [V_j, V_j+1]: agreement to the map's grid step in V and the
    sweep's step in v. The sequence of patterns along each row must be that of the intervals.
    """
    from solver.framework.results import read_csv

    nu, a0, Q = 1e-2, 1.08e-3, 8.5e-8
    ell, speed = (nu**2 / G) ** (1 / 3), (nu * G) ** (1 / 3)
    H_si = (0.012, 0.024)
    p = run_case("gm_sweep", "--points", 101, "--no-plots", "--no-progress", out=tmp_path / "gm")
    assert p.returncode == 0, p.stderr
    up = json.loads((tmp_path / "gm" / "intervals.json").read_text())["up"]
    p = run_case("uc_curve", "--nu", nu, "--a0-si", a0, "--Q-si", Q, "--H-min", H_si[0] / ell, "--H-max",
                 H_si[1] / ell, "--points", 3, "--cells", 30, "--no-plots", "--no-progress", out=tmp_path / "uc")
    assert p.returncode == 0, p.stderr
    uc = read_csv(tmp_path / "uc" / "uc_curve.csv")
    p = run_case("stitch_map", "--nu", nu, "--a0-si", a0, "--Q-si", Q, "--H-si-range", f"{H_si[0]},{H_si[1]}",
                 "--V-si-range", "0,0.06", "--H-points", 3, "--V-points", 121, "--gm-points", 101, *CHEAP,
                 out=tmp_path / "map")
    assert p.returncode == 0, p.stderr
    m = read_csv(tmp_path / "map" / "stitch_map.csv")
    seq = [iv[0] for iv in up]
    for i, H in enumerate(np.unique(m["H_si"])):
        row = np.isclose(m["H_si"], H)
        V, pats = m["V_si"][row], list(m["pattern"][row])
        Uc = uc["U_c"][i] * speed
        assert uc["H"][i] * ell == pytest.approx(H, rel=1e-12)
        changes = [j for j in range(len(V) - 1) if pats[j] != pats[j + 1]]
        names = [pats[0]] + [pats[j + 1] for j in changes]
        # the map's row shows the intervals' patterns in order (from v = 0 up to its end)
        assert names == seq[:len(names)], (names, seq)
        for j in changes:
            k = seq.index(pats[j])
            lo, hi = up[k][2] * Uc, up[k + 1][1] * Uc
            assert lo <= V[j + 1] + 1e-12 and V[j] - 1e-12 <= hi, (H, pats[j], pats[j + 1], V[j], V[j + 1], lo, hi)


BAD = [
    (["stitch", "--nu", "1e-2", "--H-si", "-0.02", "--a0-si", "1e-3", "--Q-si", "1e-8", "--V-si", "0.01"], "--H-si"),
    (["stitch", "--nu", "1e-2", "--H-si", "0.02", "--a0-si", "1e-3", "--Q-si", "1e-8", "--V-si", "-1"], "--V-si"),
    (["stitch", "--nu", "1e-2", "--H-si", "0.02", "--a0-si", "1e-3", "--V-si", "0.01"], "--Q-si"),
    (["stitch", "--nu", "1e-2", "--H-si", "0.02", "--V-si", "0.01"], "--a0-si"),
    (["stitch", "--H-si", "0.02", "--a0-si", "1e-3", "--Q-si", "1e-8", "--V-si", "0.01"], "--nu"),
    (["stitch_map", "--a0-si", "1e-3", "--Q-si", "1e-8"], "--nu"),
    (["stitch", "--g", "9.7"], "--nu"),
    (["stitch", "--design", "meanders", "--wavelength-si", "1e-3", "--design-height", "--H", "0.8",
      "--H-si-range", "0.01,0.03"], "--H"),
    (["stitch", "--nu", "1e-2", "--H", "0.8", "--a0-si", "1e-3", "--Q-si", "1e-8", "--V-si", "0.01"], "--H"),
    (["stitch", "--nu", "1e-2", "--H-si", "0.02", "--a0-si", "1e-3", "--Q-si", "1e-8", "--design", "spirals",
      "--wavelength-si", "1e-3"], "--design"),
    (["stitch", "--nu", "1e-2", "--H-si", "0.02", "--a0-si", "1e-3", "--Q-si", "1e-8", "--design", "straight",
      "--wavelength-si", "1e-3"], "--design"),
    (["stitch", "--nu", "1e-2", "--H-si", "0.02", "--a0-si", "1e-3", "--Q-si", "1e-8", "--design", "meanders"],
     "--wavelength-si"),
    (["stitch", "--nu", "1e-2", "--H-si", "0.02", "--a0-si", "1e-3", "--Q-si", "1e-8", "--V-si", "0.01",
      "--wavelength-si", "1e-3"], "--wavelength-si"),
    (["stitch", "--nu", "1e-2", "--H-si", "0.02", "--a0-si", "1e-3", "--Q-si", "1e-8", "--V-si", "0.01",
      "--design", "meanders", "--wavelength-si", "1e-3"], "--V-si"),
    (["stitch", "--nu", "1e-2", "--H-si", "0.02", "--a0-si", "1e-3", "--Q-si", "1e-8", "--design", "meanders",
      "--wavelength-si", "1e-3", "--V-si-range", "0.05,0.01"], "--V-si-range"),
    (["stitch", "--nu", "1e-2", "--a0-si", "1e-3", "--Q-si", "1e-8", "--design", "meanders",
      "--wavelength-si", "1e-3", "--design-height"], "--H-si-range"),
    (["stitch", "--nu", "1e-2", "--H-si", "0.02", "--a0-si", "1e-3", "--Q-si", "1e-8", "--design", "meanders",
      "--wavelength-si", "1e-3", "--design-height", "--H-si-range", "0.01,0.03"], "--H-si"),
    (["stitch_map", "--nu", "1e-2", "--a0-si", "1e-3", "--Q-si", "1e-8", "--H-si-range", "0.06,0.01",
      "--V-si-range", "0,0.05"], "--H-si-range"),
    (["stitch_map", "--nu", "1e-2", "--a0-si", "1e-3", "--Q-si", "1e-8", "--H-si-range", "0.01,0.02,0.03",
      "--V-si-range", "0,0.05"], "--H-si-range"),
    (["stitch_map", "--nu", "1e-2", "--a0-si", "1e-3", "--Q-si", "1e-8", "--H-si-range", "0.01,0.06",
      "--V-si-range", "0.02,0.02"], "--V-si-range"),
    (["stitch_map", "--nu", "1e-2", "--a0-si", "1e-3", "--Q-si", "1e-8", "--H-si-range", "-0.01,0.06",
      "--V-si-range", "0,0.05"], "--H-si-range"),
    (["stitch_map", "--nu", "1e-2", "--a0-si", "1e-3", "--Q-si", "1e-8", "--H-si", "0.02", "--H-si-range",
      "0.01,0.06", "--V-si-range", "0,0.05"], "--H-si"),
]


@pytest.mark.parametrize("args,needle", BAD)
def test_bad_input_one_line_exit_2_no_results(tmp_path, args, needle):
    out = tmp_path / "res"
    p = run_case(*args, "--out", out, timeout=120)
    assert p.returncode == 2, (p.returncode, p.stderr)
    assert "Traceback" not in p.stderr
    lines = error_lines(p.stderr)
    assert len(lines) == 1, p.stderr
    assert needle in lines[0], lines[0]
    assert not out.exists()
    assert not list(tmp_path.glob(".res.partial-*"))


@pytest.mark.slow
def test_nozzle_too_close_is_an_error_naming_the_height(tmp_path):
    """Below the lowest coil (the branch folds back near H = 0.25 for this nozzle): exit 2, no folder."""
    out = tmp_path / "res"
    p = run_case("stitch", "--nu", 1e-2, "--H-si", 0.004, "--a0-si", 1.08e-3, "--Q-si", 8.5e-8, "--V-si", 0.01,
                 "--no-inertia-check", *CHEAP, out=out)
    assert p.returncode == 2, p.stderr
    lines = error_lines(p.stderr)
    assert len(lines) == 1 and "--H-si" in lines[0] and "no steady coiling solution" in lines[0], p.stderr
    assert not out.exists()


def _replot(folder, pngs):
    """Draw a --no-plots folder with ``python -m postprocess``: the pictures appear, the results stay."""
    import subprocess
    import sys

    from helpers import ENV, ROOT

    before = json.loads((folder / "summary.json").read_text())
    assert before["pictures"] == [] and not list(folder.glob("*.png"))
    p = subprocess.run([sys.executable, "-m", "postprocess", str(folder)], cwd=ROOT, env=ENV, capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    after = json.loads((folder / "summary.json").read_text())
    assert after["pictures"] == pngs and after["warnings"] == before["warnings"]
    for png in pngs:
        assert (folder / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and (folder / png).stat().st_size > 2000
    keep = {k: v for k, v in after.items() if k != "pictures"}
    assert keep == {k: v for k, v in before.items() if k != "pictures"}


@pytest.mark.slow
def test_stitch_smoke_with_checks_and_pictures(tmp_path):
    """The contract's example: every file and key; the inertia check runs and raises its warning here.

    Run with --no-plots, then drawn by ``python -m postprocess FOLDER`` from the files alone.
    """
    out = tmp_path / "st"
    p = run_case("stitch", "--nu", "1e-2", "--H-si", "0.0217", "--a0-si", "1.08e-3", "--Q-si", "8.5e-8", "--V-si",
                 "0.028", "--cells", 30, "--gm-points", 101, "--no-progress", "--no-plots", out=out)
    assert p.returncode == 0, p.stderr
    _replot(out, ["stitch.png", "speeds.png"])
    s = json.loads((out / "summary.json").read_text())
    for k in ("pattern", "U_c_si", "V_over_U_c", "period_si", "wavelength_si", "width_si", "coexisting_patterns",
              "warnings", "Omega_c", "R_c", "groups", "scales", "thin_ice"):
        assert k in s, k
    for f in ("trace.csv", "orbit.csv", "speeds.csv", "params.json"):
        assert (out / f).stat().st_size > 0, f
    fe = s["thin_ice"]["inertia"]["fe_with_inertia"]
    # at H = 1 (a0 = 0.05, U0 = 0.05) inertia widens the coil by about 47 % (table in solver/studies/stitch.py)
    assert 0.3 < fe["relative_change"]["R_c"] < 0.7
    assert any(w.startswith("inertia not negligible") for w in s["warnings"])
    assert any("surface tension not given" in w for w in s["warnings"])


@pytest.mark.slow
def test_stitch_map_smoke(tmp_path):
    """The map's files, its CSV columns and its picture; the low heights have no coil."""
    out = tmp_path / "map"
    p = run_case("stitch_map", "--nu", "1e-2", "--a0-si", "1.08e-3", "--Q-si", "8.5e-8", "--H-si-range",
                 "0.004,0.03", "--V-si-range", "0,0.08", "--H-points", 8, "--V-points", 12, "--gm-points", 101,
                 "--no-progress", "--no-plots", out=out)
    assert p.returncode == 0, p.stderr
    _replot(out, ["stitch_map.png"])
    header = (out / "stitch_map.csv").read_text().splitlines()[0].split(",")
    for c in ("H_si", "V_si", "V_over_U_c", "pattern", "period_si", "wavelength_si", "width_si"):
        assert c in header
    s = json.loads((out / "summary.json").read_text())
    assert s["pattern_counts"]["no_coil"] == 12 and s["lowest_coil_H_si"] > 0.004
    assert any(w.startswith("nozzle too close") for w in s["warnings"])


@pytest.mark.slow
def test_simulate_confirms_the_prediction_with_the_belt_simulation(tmp_path):
    """--simulate: the FE belt run at the README's setting lays the predicted pattern, of similar size.

    The geometrical model and the rod are different models: the period and wavelength agree
    to about 1 % here (measured 0.5633 s against 0.5688 s), the width to about 10 %
    (4.18 mm against 4.63 mm); the tolerances are twice that.
    """
    p = run_case("stitch", "--nu", "1e-2", "--a0-si", "1.08e-3", "--Q-si", "8.5e-8", "--H-si", "0.0217",
                 "--V-si", "0.028", "--simulate", "--no-inertia-check", "--no-multistart", "--no-plots",
                 "--no-progress", out=tmp_path / "s", timeout=1200)
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "s" / "summary.json").read_text())
    sim = s["simulation"]
    assert sim["pattern"] == s["pattern"] == "alternating_loops" and sim["agrees_with_prediction"]
    assert abs(sim["period_si"] / s["period_si"] - 1) < 0.02
    assert abs(sim["wavelength_si"] / s["wavelength_si"] - 1) < 0.02
    assert abs(sim["width_si"] / s["width_si"] - 1) < 0.2
    assert not any("geometrical model alone" in w for w in s["warnings"])
    assert (tmp_path / "s" / "simulation" / "contact.csv").is_file()
