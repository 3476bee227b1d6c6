"""gm_check: the GM's thresholds with the seed's law are gm_bifurcation's and gm_sweep's; the table's agree to
its interpolation error; the rod's column; bad input."""
from __future__ import annotations

import json

import helpers
import kappa_synthetic as ks
import pytest

from solver.case import parse_case_args
from solver.errors import ParameterError
from solver.framework import registry
from solver.framework.results import MARKER, read_csv, write_json

registry.discover()

#: the rod's intervals of a synthetic belt_ramp folder (in gm_sweep's format, v = V/U_c)
RAMP = {"up": [["translated_coiling", 0.0, 0.3], ["alternating_loops", 0.34, 0.54], ["meanders", 0.58, 0.98],
               ["straight", 1.02, 1.2]],
        "down": [["translated_coiling", 0.0, 0.26], ["alternating_loops", 0.3, 0.54], ["meanders", 0.58, 0.98],
                 ["straight", 1.02, 1.2]]}


def _ramp_folder(path, H=0.6, intervals=RAMP, case="belt_ramp"):
    path.mkdir(parents=True)
    write_json(path / "summary.json", dict(case=case, params=dict(H=H, a0=0.05, U0=0.05), intervals=intervals))
    write_json(path / "intervals.json", intervals)
    (path / MARKER).write_text(json.dumps(dict(case=case, files=["summary.json", "intervals.json"])))
    return path


def _run(*args, out, timeout=600):
    p = helpers.run_case(*args, "--no-progress", out=out, timeout=timeout)
    assert p.returncode == 0, p.stderr
    return json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def seed_runs(tmp_path_factory):
    """gm_check (seed law, with a rod ramp), gm_bifurcation and gm_sweep, same defaults, 21 sweep values."""
    root = tmp_path_factory.mktemp("gmc")
    ramp = _ramp_folder(root / "ramp")
    chk = _run("gm_check", "--points", "21", "--ramp", ramp, "--H", "0.6", out=root / "check")
    _run("gm_bifurcation", "--no-plots", out=root / "bif")
    _run("gm_sweep", "--points", "21", "--no-plots", out=root / "sweep")
    return root, chk


@pytest.mark.slow
def test_seed_law_reproduces_gm_bifurcation_and_gm_sweep_exactly(seed_runs):
    root, chk = seed_runs
    seed = chk["sources"]["seed"]
    bifs = json.loads((root / "bif" / "bifurcations.json").read_text())
    # the same code path with the same defaults: identical numbers, not merely close ones
    assert seed["bifurcations"] == bifs and len(bifs) >= 8
    assert seed["intervals"] == json.loads((root / "sweep" / "intervals.json").read_text())
    assert seed["law"]["params"] == [0.715]
    tab = read_csv(root / "check" / "thresholds.csv")
    rows = {n: v for k, n, v in zip(tab["kind"], tab["name"], tab["v_seed"]) if k == "bifurcation"}
    for b in bifs:
        label = {"fold": "FP", "period_doubling": "PD", "torus": "TR", "symmetry_breaking": "SB"}[b["type"]]
        hits = [v for n, v in rows.items() if n.split(" #")[0] == f"{label} {b['branch']}"]
        # the CSV keeps 12 digits
        assert any(abs(float(v) - b["v"]) < 1e-11 for v in hits), (b, hits)


@pytest.mark.slow
def test_rod_column_and_absent_sources(seed_runs):
    root, chk = seed_runs
    tab = read_csv(root / "check" / "thresholds.csv")
    assert list(tab) == ["kind", "direction", "name", "v_seed", "v_fitted", "v_table", "v_rod"]
    assert set(tab["v_fitted"]) == set(tab["v_table"]) == {"not run (no --kappa-fit)"}
    rod = {(d, n): v for k, d, n, v in zip(tab["kind"], tab["direction"], tab["name"], tab["v_rod"])
           if k == "transition"}
    # half-way between the last value of one pattern and the first of the next
    assert float(rod[("up", "translated_coiling -> alternating_loops")]) == pytest.approx(0.32, abs=1e-12)
    assert float(rod[("down", "alternating_loops -> translated_coiling")]) == pytest.approx(0.28, abs=1e-12)
    assert float(rod[("up", "meanders -> straight")]) == pytest.approx(1.0, abs=1e-12)
    assert {v for k, v in zip(tab["kind"], tab["v_rod"]) if k == "bifurcation"} == \
        {"n/a (the rod gives intervals only)"}
    assert chk["H"] == 0.6 and set(chk["absent"]) == {"fitted", "table"}
    assert chk["sources"]["rod"]["intervals"] == RAMP and chk["pictures"] == ["gm_check.png"]
    assert (root / "check" / "gm_check.png").read_bytes()[:4] == b"\x89PNG"


def test_transitions_and_the_absent_rod_column():
    from solver.studies.gm_check import table_rows, transitions
    iv = {"up": [["a", 0.0, 0.2], ["b", 0.25, 0.4], ["a", 0.45, 0.5], ["b", 0.55, 0.6]],
          "down": [["a", 0.0, 0.1], ["b", 0.15, 0.6]]}
    tr = transitions(iv)
    assert [(t["direction"], t["name"]) for t in tr] == [("up", "a -> b"), ("up", "b -> a"), ("up", "a -> b #2"),
                                                          ("down", "b -> a")]
    assert [t["v"] for t in tr] == pytest.approx([0.225, 0.425, 0.525, 0.125], abs=1e-15)
    rows = table_rows({"seed": {"intervals": iv, "bifurcations": [{"type": "fold", "v": 0.3, "branch": "b"}]}})
    assert rows[0]["name"] == "FP b" and rows[0]["v_seed"] == 0.3
    assert all(r["v_rod"] == "absent (no --ramp)" and r["v_table"] == "not run (no --kappa-fit)" for r in rows)


def test_refined_rod_transitions_replace_the_midpoints(tmp_path):
    """A belt_ramp folder with transitions.json: the rod's column gives the located values."""
    from solver.studies.gm_check import read_ramp, table_rows
    ramp = _ramp_folder(tmp_path / "ramp")
    write_json(ramp / "transitions.json", {"up": [
        {"from": "translated_coiling", "to": "alternating_loops", "V_over_U_c": 0.3275, "lo": 0.32, "hi": 0.335,
         "resolved": True}], "down": [
        {"from": "alternating_loops", "to": "translated_coiling", "V_over_U_c": 0.2712, "lo": 0.26, "hi": 0.2825,
         "resolved": True}], "tolerance": 0.025})
    rp = read_ramp(str(ramp))
    assert [(t["direction"], t["name"], t["after"], t["before"]) for t in rp["transitions"]] == [
        ("up", "translated_coiling -> alternating_loops", 0.32, 0.335),
        ("down", "alternating_loops -> translated_coiling", 0.2825, 0.26)]
    rows = table_rows({"seed": {"intervals": {"up": [], "down": []}},
                       "rod": {"intervals": rp["intervals"], "transitions": rp["transitions"]}})
    got = {(r["direction"], r["name"]): r["v_rod"] for r in rows}
    assert got == {("up", "translated_coiling -> alternating_loops"): 0.3275,
                   ("down", "alternating_loops -> translated_coiling"): 0.2712}
    (ramp / "transitions.json").write_text("{not json")
    with pytest.raises(ParameterError, match="transitions.json"):
        read_ramp(str(ramp))


@pytest.mark.slow
def test_table_of_the_seed_law_reproduces_the_thresholds_to_its_interpolation_error(tmp_path):
    """kappa_fit of exact b = 0.715 runs: the fitted b gives the same thresholds, the table within 3e-5.

    The table is the seed's law projected on gm_orbit --kappa-table's basis (sine modes up to
    12): its error is 2e-4 at most (5e-5 RMS) on r <= 3, which moves the thresholds by 9e-6
    at most (measured: the symmetry breaking of the alternating loops; the others 1e-6 to
    6e-6).
    """
    paths = ks.make_runs(tmp_path / "runs")
    _run("kappa_fit", "--runs", ",".join(map(str, paths)), "--no-plots", out=tmp_path / "kf")
    chk = _run("gm_check", "--kappa-fit", tmp_path / "kf", "--points", "3", "--no-plots", out=tmp_path / "c")
    src = chk["sources"]
    assert abs(src["fitted"]["b"] - 0.715) < 1e-9 and src["table"]["law"]["code"] == 1
    seed = {(b["type"], b["branch"]): b["v"] for b in src["seed"]["bifurcations"]}
    for key in ("fitted", "table"):
        other = {(b["type"], b["branch"]): b["v"] for b in src[key]["bifurcations"]}
        assert set(other) == set(seed), key
        tol = 1e-9 if key == "fitted" else 3e-5
        worst = max(abs(other[k] - seed[k]) for k in seed)
        assert worst < tol, (key, worst)
        assert src[key]["intervals"] == src["seed"]["intervals"]
    assert chk["absent"] == {"rod": "absent (no --ramp)"}


# ---------------------------------------------------------------------------------------
# bad input


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("bad")
    belt = ks.make_runs(root / "runs", vs=ks.VS[:1], periods=2, steps=50)[0]
    ramp = _ramp_folder(root / "ramp")
    kf = root / "kf"
    kf.mkdir()
    # a kappa_fit summary without its table
    write_json(kf / "summary.json", dict(case="kappa_fit", b=0.72, H=0.6))
    _ramp_folder(root / "badiv", intervals={"up": [["meanders", 0.5]], "down": []})
    return dict(belt=belt, ramp=ramp, kf=kf, root=root)


@pytest.mark.parametrize("args,msg", [
    (["--kappa-fit", "{root}/nowhere"], "--kappa-fit {root}/nowhere: no such folder"),
    (["--kappa-fit", "{belt}"], "holds results of case belt, not kappa_fit"),
    (["--kappa-fit", "{kf}"], "no kappa_table.csv"),
    (["--ramp", "{kf}"], "--ramp {kf}: holds results of case kappa_fit, not belt_ramp"),
    (["--ramp", "{root}/nowhere"], "no such folder"),
    (["--ramp", "{root}/badiv"], "intervals.json must be"),
    (["--ramp", "{ramp}", "--H", "1.0"], "--ramp: H = 0.6 there, but --H gives H = 1"),
    (["--b", "0.7"], "--b is not a parameter of gm_check"),
])
def test_gm_check_refuses_bad_input(folders, tmp_path, args, msg):
    argv = [a.format(**folders) for a in args]
    with pytest.raises(ParameterError) as e:
        parse_case_args(registry.get("gm_check"), [*argv, "--out", str(tmp_path / "res")])
    assert msg.format(**folders) in str(e.value) and "\n" not in str(e.value)


def test_gm_check_bad_input_exits_2_without_a_folder(folders, tmp_path):
    out = tmp_path / "res"
    p = helpers.run_case("gm_check", "--ramp", folders["belt"], "--no-progress", out=out)
    assert p.returncode == 2 and "Traceback" not in p.stderr and len(helpers.error_lines(p.stderr)) == 1
    assert "holds results of case belt, not belt_ramp" in p.stderr and not out.exists()
