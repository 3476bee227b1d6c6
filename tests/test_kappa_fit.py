"""The kappa_fit case on synthetic belt folders (made with the GM): outputs, the fit, the trace check, bad input."""
from __future__ import annotations

import json
import shutil

import helpers
import kappa_synthetic as ks
import numpy as np
import pytest

from solver.case import parse_case_args
from solver.errors import ParameterError
from solver.framework import registry
from solver.framework.results import read_csv, write_columns, write_json

PNG = b"\x89PNG\r\n\x1a\n"
registry.discover()


@pytest.fixture(scope="module")
def orbs():
    return ks.orbits(0.715)


@pytest.fixture(scope="module")
def exact(tmp_path_factory, orbs):
    """Four noise-free synthetic belt runs (b = 0.715) and the kappa_fit folder made from them."""
    root = tmp_path_factory.mktemp("exact")
    paths = ks.make_runs(root / "runs", orbs=orbs)
    out = root / "kf"
    p = helpers.run_case("kappa_fit", "--runs", ",".join(map(str, paths)), "--no-progress", out=out, timeout=300)
    assert p.returncode == 0, p.stderr
    return paths, out


def test_kappa_fit_outputs(exact):
    paths, out = exact
    s = json.loads((out / "summary.json").read_text())
    for k in ("b", "b_uncertainty", "fit_rms_residual", "samples", "R_c", "U_c", "V_over_U_c", "collapse_rms",
              "b_uncertainty_blocks", "b_uncertainty_runs", "runs", "table"):
        assert k in s, k
    # the CSV holds 12 digits: b and the residual to that round-off; the 30 transient rows
    # before measure_from (kappa R_c = 12.5) are not used
    assert abs(s["b"] - 0.715) < 1e-9 and s["fit_rms_residual"] < 1e-9 and s["collapse_rms"] < 1e-9
    assert s["samples"] == 4 * (6 * 300 + 1)
    assert s["R_c"] == ks.R_C and s["U_c"] == ks.U_C and s["V_over_U_c"] == list(ks.VS) and s["H"] == 0.6
    assert s["warnings"] == [] and s["pictures"] == ["collapse.png", "samples_plane.png"]
    for run in s["runs"]:
        c = run["trace_check"]
        # the laid trace's curvature (second-order estimator, 300 uneven points per loop) is
        # the kappa column to 1e-5 (v = 0.08) .. 2e-4 (v = 0.3, the tightest loops) RMS
        assert c["samples"] == 6 * 300 + 1 and c["rms_difference"] < 1e-3 * c["rms_kappa"]
        assert abs(run["b"] - 0.715) < 1e-9
    for f in ("samples.csv", "kappa_table.csv", "params.json", "collapse.png", "samples_plane.png"):
        assert (out / f).is_file(), f
    for f in ("collapse.png", "samples_plane.png"):
        assert (out / f).read_bytes()[:8] == PNG
    tab = read_csv(out / "kappa_table.csv")
    assert set(tab) == {"r", "phi", "kappa"} and tab["r"].size == 30 * 48
    sm = read_csv(out / "samples.csv")
    assert np.max(np.abs(sm["kappa_fit"] - sm["kappa"])) < 1e-9
    t = s["table"]
    assert t["interpolation_max"] < 3e-4 and t["rms_residual"] < 1e-4
    assert 0.2 < t["trusted"]["r"][0] < t["trusted"]["r"][1] < 2.0


def test_kappa_fit_replots(exact, tmp_path):
    """`python -m postprocess` redraws the pictures from the folder's files alone."""
    import subprocess
    import sys
    folder = tmp_path / "kf"
    shutil.copytree(exact[1], folder)
    for png in folder.glob("*.png"):
        png.unlink()
    p = subprocess.run([sys.executable, "-m", "postprocess", str(folder)], cwd=helpers.ROOT, env=helpers.ENV,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert (folder / "collapse.png").read_bytes()[:8] == PNG and (folder / "samples_plane.png").is_file()


def test_kappa_fit_noisy_runs(tmp_path, orbs):
    """White noise of 0.05 on kappa R_c: b within three standard errors, and the residual is the noise."""
    paths = ks.make_runs(tmp_path / "runs", sigma=0.05, seed=7, orbs=orbs)
    out = tmp_path / "kf"
    p = helpers.run_case("kappa_fit", "--runs", ",".join(map(str, paths)), "--no-plots", "--no-progress", out=out)
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    assert abs(s["b"] - 0.715) < 3 * s["b_uncertainty"] and 0 < s["b_uncertainty"] < 0.01
    assert s["fit_rms_residual"] == pytest.approx(0.05, rel=0.1)
    assert s["pictures"] == []


def test_a_trace_that_cannot_serve_is_reported_not_fatal(exact, tmp_path):
    from solver.studies.kappa import fit_folders
    bad = tmp_path / "bad"
    shutil.copytree(exact[0][0], bad)
    tr = read_csv(bad / "trace.csv")
    tr["t"] = tr.pop("t_laid")
    write_columns(bad / "trace.csv", tr)
    fit = fit_folders([bad, *exact[0][1:]])
    assert fit.trace_checks[0] is None and fit.trace_checks[1]["samples"] > 0
    assert len(fit.warnings) == 1 and "trace.csv has no column t_laid: no trace cross-check" in fit.warnings[0]
    assert abs(fit.fit.b - 0.715) < 1e-9


def test_a_contact_event_recorded_twice_at_one_instant_is_read_once(exact, tmp_path):
    """The scene records the contact before and after a cut at the same time: the record after it is kept."""
    from solver.studies.kappa import fit_folders
    twice = tmp_path / "twice"
    shutil.copytree(exact[0][0], twice)
    c = read_csv(twice / "contact.csv")
    k = len(c["t"]) // 2
    dup = {key: np.insert(np.asarray(v), k, np.asarray(v)[k]) for key, v in c.items()}
    dup["kappa"][k] = 99.0          # the record before the event: dropped
    write_columns(twice / "contact.csv", dup)
    fit = fit_folders([twice, *exact[0][1:]])
    assert abs(fit.fit.b - 0.715) < 1e-9


# ---------------------------------------------------------------------------------------
# bad input


def _break(paths, how, tmp_path):
    """A copy of the first synthetic folder broken in one way; returns the --runs value."""
    bad = tmp_path / "bad"
    shutil.copytree(paths[0], bad)
    if how == "missing":
        return str(tmp_path / "nowhere")
    if how == "foreign":
        (bad / ".threads-results.json").write_text(json.dumps(dict(case="gm_orbit", files=[])))
    elif how == "no_summary":
        (bad / "summary.json").unlink()
        (bad / ".threads-results.json").unlink()
    elif how == "no_column":
        c = read_csv(bad / "contact.csv")
        c.pop("kappa")
        write_columns(bad / "contact.csv", c)
    elif how == "backwards":
        c = read_csv(bad / "contact.csv")
        c["t"][5], c["t"][6] = c["t"][6], c["t"][5]
        write_columns(bad / "contact.csv", c)
    elif how == "late":
        s = json.loads((bad / "summary.json").read_text())
        s["measure_from"] = 1e6
        write_json(bad / "summary.json", s)
    elif how == "no_R_c":
        s = json.loads((bad / "summary.json").read_text())
        s.pop("R_c")
        write_json(bad / "summary.json", s)
    return f"{bad},{paths[1]}"


@pytest.mark.parametrize("how,msg", [
    ("missing", "no such folder"),
    ("foreign", "holds results of case gm_orbit, not belt"),
    ("no_summary", "no summary.json"),
    ("no_column", "contact.csv has no column kappa"),
    ("backwards", "contact.csv times must not decrease"),
    ("late", "need at least 20"),
    ("no_R_c", "has no 'R_c'"),
])
def test_kappa_fit_refuses_bad_folders(exact, tmp_path, how, msg):
    runs = _break(exact[0], how, tmp_path)
    with pytest.raises(ParameterError) as e:
        parse_case_args(registry.get("kappa_fit"), ["--runs", runs, "--out", str(tmp_path / "res")])
    assert msg in str(e.value) and str(e.value).startswith("--runs") and "\n" not in str(e.value)


@pytest.mark.parametrize("runs,msg", [("{a},,{b}", "empty entry"), ("{a},{a}", "is given twice")])
def test_kappa_fit_refuses_bad_lists(exact, tmp_path, runs, msg):
    a, b = exact[0][:2]
    with pytest.raises(ParameterError, match=msg):
        parse_case_args(registry.get("kappa_fit"), ["--runs", runs.format(a=a, b=b), "--out", str(tmp_path / "r")])


def test_kappa_fit_errors_at_run_time_leave_no_folder(exact, tmp_path):
    """Runs of two threads, and simulation flags with --runs: exit 2, one line, no results folder."""
    other = tmp_path / "other"
    shutil.copytree(exact[0][0], other)
    s = json.loads((other / "summary.json").read_text())
    s["params"]["H"] = 1.0
    write_json(other / "summary.json", s)
    for args, msg in ((["--runs", f"{other},{exact[0][1]}"], "different threads (H = 1, 0.6)"),
                      (["--runs", str(exact[0][1]), "--H", "0.7"], "--runs and --H are alternatives"),
                      (["--v-list", "0.1,0.5"], "--v-list: each belt speed must be in (0, 0.4]")):
        out = tmp_path / "res"
        p = helpers.run_case("kappa_fit", *args, "--no-progress", out=out)
        assert p.returncode == 2 and "Traceback" not in p.stderr
        assert len(helpers.error_lines(p.stderr)) == 1 and msg in p.stderr, p.stderr
        # nothing left behind: no folder, no partial folder, no lock
        assert not out.exists() and [q.name for q in tmp_path.iterdir()] == ["other"]
