"""The command line: case list, help, bad input (exit 2, one line, no results), smoke runs."""
import json

import pytest
from helpers import error_lines, run_case


def run(*args, timeout=300):
    p = run_case(*args, timeout=timeout)
    return p.returncode, p.stdout, p.stderr


def test_list_and_help():
    rc, out, _ = run("--list")
    assert rc == 0 and "steady_coiling" in out and "uc_curve" in out
    rc, out, _ = run("steady_coiling", "--help")
    assert rc == 0
    for flag, unit in (("--H", "(nu^2/g)^(1/3)"), ("--a0", "(nu^2/g)^(1/3)"), ("--U0", "(nu g)^(1/3)"),
                       ("--nu", "m^2/s"), ("--Q-si", "m^3/s"), ("--contact", "")):
        assert flag in out and unit in out


BAD = [
    (["steady_coiling", "--H", "0"], "--H"), (["steady_coiling", "--H", "-1"], "--H"),
    (["steady_coiling", "--H", "abc"], "--H"), (["steady_coiling", "--Q", "0"], "--Q"),
    (["steady_coiling", "--a0", "-0.1"], "--a0"), (["steady_coiling", "--nu", "0"], "--nu"),
    pytest.param(["steady_coiling", "--nu", "1e-2"], None, marks=pytest.mark.slow),   # a full solve
    (["steady_coiling", "--H", "nan"], "--H"),
    (["steady_coiling", "--contact", "sticky"], "--contact"),
    (["steady_coiling", "--no-such-parameter", "3"], "--no-such-parameter"),
    (["no_such_case"], "no_such_case"),
    (["steady_coiling", "--H-si", "0.02"], "--nu"),
    (["uc_curve", "--H-min", "1.0", "--H-max", "0.5"], "--H-max"),
    pytest.param(["steady_coiling", "--H", "0.1", "--no-plots"], "H=0.1",    # below the onset of coiling:
                 marks=pytest.mark.slow),                                    # the homotopy gives up
]


@pytest.mark.parametrize("args,needle", BAD)
def test_bad_input_one_line_exit_2_no_results(tmp_path, args, needle):
    out = tmp_path / "res"
    rc, stdout, stderr = run(*args, "--out", str(out))
    if args == ["steady_coiling", "--nu", "1e-2"]:
        # --nu alone is valid: dimensionless input, the SI equivalents are recorded.
        assert rc == 0, stderr
        return
    assert rc == 2, (rc, stderr)
    assert "Traceback" not in stderr
    lines = error_lines(stderr)
    assert len(lines) == 1, stderr
    assert needle in lines[0]
    assert not out.exists()
    assert not list(tmp_path.glob(".res.partial-*"))


@pytest.mark.slow
def test_steady_coiling_smoke(tmp_path):
    out = tmp_path / "sc"
    rc, stdout, stderr = run("steady_coiling", "--out", str(out), "-snes_monitor")
    assert rc == 0, stderr
    assert "SNES Function norm" in stdout  # PETSc options pass through
    s = json.loads((out / "summary.json").read_text())
    for k in ("Omega_c", "R_c", "U_c", "L", "a_contact", "kappa_contact", "converged", "newton_iterations",
              "wall_time_s", "params", "power_balance"):
        assert k in s
    assert s["converged"] and s["power_balance"]["relative_error"] < 1e-8
    assert abs(s["U_c"] - s["R_c"] * s["Omega_c"]) < 1e-14
    for f in ("params.json", "profile.csv", "thread.vtu", "thread.xdmf", "thread.png", "radius_profile.png"):
        assert (out / f).stat().st_size > 0, f
    header = (out / "profile.csv").read_text().splitlines()[0].split(",")
    for c in ("s", "x", "y", "z", "a", "U", "tension", "M_x", "M_y", "M_z", "curvature"):
        assert c in header


def test_si_input_matches_dimensionless(tmp_path):
    """nu = 1e-2 m^2/s, g = 9.81: l = 2.1687 cm; the SI thread equals the dimensionless one."""
    from solver.framework.units import Scales
    sc = Scales(1e-2, 9.81)
    H, a0, U0 = 0.8, 0.03, 0.003
    Q = 3.141592653589793 * a0**2 * U0
    rc, _, err = run("steady_coiling", "--nu", "1e-2", "--H-si", repr(H * sc.length), "--a0-si",
                     repr(a0 * sc.length), "--Q-si", repr(Q * sc.flow_rate), "--no-plots",
                     "--no-compare-contact", "--out", str(tmp_path / "si"))
    assert rc == 0, err
    s = json.loads((tmp_path / "si" / "summary.json").read_text())
    assert s["params"]["dimensionless"]["U0"] == pytest.approx(U0, rel=1e-12)
    assert s["U_c"] == pytest.approx(0.0525412622, rel=1e-8)


def test_uc_curve_smoke_and_resume(tmp_path, monkeypatch):
    """uc_curve writes the CSV; an interrupted sweep resumes from its last converged point."""
    import numpy as np

    import cases.uc_curve as uc
    import solver.numerics.continuation as cont
    from solver.case import parse_case_args
    from solver.framework import registry
    from solver.framework.results import ResultsFolder, read_csv

    registry.discover()
    spec = registry.get("uc_curve")
    prm, ns, _ = parse_case_args(spec, ["--points", "5", "--no-plots", "--cells", "40", "--out", str(tmp_path / "uc")])
    resume = tmp_path / ".uc.resume"
    real = cont.natural_step
    calls = {"n": 0}

    def flaky(*a, **k):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(cont, "natural_step", flaky)
    with pytest.raises(KeyboardInterrupt):
        with ResultsFolder(tmp_path / "uc") as tmp:
            uc.run(prm, registry.RunContext(out=tmp, petsc_options={}, progress=False, resume_dir=resume))
    assert not (tmp_path / "uc").exists()
    assert len(json.loads((resume / "meta.json").read_text())["rows"]) == 3
    monkeypatch.setattr(cont, "natural_step", real)
    with ResultsFolder(tmp_path / "uc") as tmp:
        s = uc.run(prm, registry.RunContext(out=tmp, petsc_options={}, progress=False, resume_dir=resume))
    d = read_csv(tmp_path / "uc" / "uc_curve.csv")
    np.testing.assert_allclose(d["H"], np.linspace(0.5, 1.4, 5))
    assert s["points"] == 5 and np.all(np.diff(d["U_c"]) > 0)
    assert np.all(d["U_c"] < d["free_fall_speed"])


def test_the_cli_leaves_its_child_processes_a_working_setuptools(monkeypatch, capsys):
    """The pool processes of --workers build forms with cffi, which needs setuptools.

    The CLI set SETUPTOOLS_USE_DISTUTILS=stdlib for them on every Python; on Python >= 3.12
    (Debian 13) there is no stdlib distutils, setuptools failed to import in the children and
    a form compiled there failed (onset_map --workers 2 with a cold JIT cache).
    """
    import os
    import subprocess
    import sys

    from solver import case
    monkeypatch.delenv("SETUPTOOLS_USE_DISTUTILS", raising=False)
    assert case.main(["--list"]) == 0
    capsys.readouterr()
    p = subprocess.run([sys.executable, "-c", "import setuptools"], env=dict(os.environ),
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, (os.environ.get("SETUPTOOLS_USE_DISTUTILS"), p.stderr)


@pytest.mark.slow
def test_a_cold_form_compilation_prints_no_build_lines(tmp_path):
    """The first run of a form compiles it (cffi/setuptools): no gcc or build_ext lines reach the user."""
    import subprocess

    from helpers import ENV, ROOT, case_command
    env = {k: v for k, v in ENV.items() if k != "SETUPTOOLS_USE_DISTUTILS"}
    env["XDG_CACHE_HOME"] = str(tmp_path / "cache")          # an empty JIT cache
    p = subprocess.run(case_command("steady_coiling", "--cells", "10", "--no-plots", "--no-compare-contact",
                                    "--out", tmp_path / "r"), cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=600)
    assert p.returncode == 0, p.stderr
    assert any((tmp_path / "cache").rglob("*.so"))               # it did compile
    for noise in ("gcc", "build_ext", "building '"):
        assert noise not in p.stdout + p.stderr
