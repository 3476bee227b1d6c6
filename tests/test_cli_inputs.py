"""Every flag of every case fed bad values; contradictory inputs; --help of every case; run-time estimates.

The bad values are generated from the parameter dataclasses (inf, NaN, '', a non-number, a
malformed list, a negative number or a number above the range where the range forbids it),
so a flag added later is covered without editing this file. Parsing is in-process
(:func:`solver.case.parse_case_args`, which also runs the cases' cross-field checks and the
--out check); a few subprocess runs check the exit status, the single line and that no
folder is written.
"""
from __future__ import annotations

import math
import re

import pytest
from helpers import error_lines, run_case

from solver.case import estimate_warning, parse_case_args
from solver.errors import ParameterError
from solver.framework import params as P
from solver.framework import registry

registry.discover()
CASES = registry.names()


def _bad_values(f) -> list[str]:
    t = P.field_type(f)
    rng = f.metadata.get("range")
    if t is bool:
        return ["inf"]                                   # a switch given a value
    if t is str:
        return ["", "bogus-choice"] if f.metadata.get("choices") else [""]
    vals = ["inf", "nan", "-inf", "abc"]
    if t in (int, float):
        vals += ["", "1,2"]
        if t is int:
            vals.append("1.5")
    else:                                                # a list of numbers
        vals += ["1,,2", "1;2", "0.5,inf", "nan,0.5"]
        if not f.metadata.get("allow_empty"):
            vals.append("")
    if rng is not None:
        if not rng.contains(-1.0):
            vals.append("-1")
        if t in (int, float) and not rng.contains(-1e-3):
            vals.append("-1e-3")                         # argparse alone would take it for a flag
        if math.isfinite(rng.hi):
            vals.append(repr(rng.hi * 10 + 1))
        if math.isfinite(rng.lo) and rng.lo_open:
            vals.append(repr(rng.lo))
    return vals


def _names(msg: str, flag: str) -> bool:
    """Whether ``msg`` names ``flag`` itself (``--H``, not only ``--H-si``)."""
    return re.search(re.escape(flag) + r"(?![-\w])", msg) is not None


BAD = [(c, f.name, v) for c in CASES for f in P.spec(registry.get(c).params) for v in _bad_values(f)]


@pytest.mark.parametrize("case,name,value", BAD, ids=[f"{c}-{n}-{v!r}" for c, n, v in BAD])
def test_every_flag_rejects_bad_values(tmp_path, case, name, value):
    spec = registry.get(case)
    with pytest.raises(ParameterError) as e:
        parse_case_args(spec, [P.flag(name), value, "--out", str(tmp_path / "res")])
    msg = str(e.value)
    assert "\n" not in msg
    assert _names(msg, P.flag(name)), msg
    assert not (tmp_path / "res").exists()


@pytest.mark.parametrize("case", CASES)
def test_defaults_parse(tmp_path, case):
    """The defaults are valid (so the rejections above are about the value, not the case)."""
    prm, ns, petsc = parse_case_args(registry.get(case), ["--out", str(tmp_path / "res")])
    assert P.given(prm) == frozenset() and petsc == {}


def test_lists_of_numbers():
    spec = registry.get("dragged_sweep")
    prm, _, _ = parse_case_args(spec, ["--profiles-at", " 0.6, 1.5 ", "--meanders-at", "", "--out", "/tmp/x/y"])
    assert prm.profiles_at == (0.6, 1.5) and prm.meanders_at == ()
    assert P.given(prm) == {"profiles_at", "meanders_at"}


def _rod_cases():
    from solver.rod.parameters import ThreadParams
    return [c for c in CASES if issubclass(registry.get(c).params, ThreadParams)]


SI = ["--nu", "1e-2", "--H-si", "0.0174", "--a0-si", "6.5e-4", "--Q-si", "1.84e-9"]


def _contradictions():
    out = []
    for c in _rod_cases():
        names = {f.name for f in P.spec(registry.get(c).params)}
        si = [a for a in SI if a != "--H-si" and a != "0.0174"] if "H_si" not in names else SI
        for flag, partner in (("--a0", "--a0-si"), ("--U0", "--Q-si"), ("--Q", "--Q-si"),
                              ("--gamma", "--gamma-si"), ("--H", "--H-si")):
            if flag[2:].replace("-", "_") in names:
                # the value equals the default: given is what counts, not the value
                value = {"--a0": "0.03", "--U0": "0.003", "--Q": "1e-5", "--gamma": "0", "--H": "0.8"}[flag]
                out.append((c, [*si, flag, value], [flag, partner]))
        out += [(c, ["--U0", "0.003", "--Q", "1e-5"], ["--U0", "--Q"]),
                (c, ["--gamma-si", "0.02"], ["--gamma-si", "--nu"]),
                (c, ["--rho", "900"], ["--rho", "--gamma-si"]),
                (c, ["--g", "9.8"], ["--g", "--nu"])]
        if "H" not in names:
            out.append((c, ["--H", "5"], ["--H", "--H-min", "--H-max"]))
            out.append((c, ["--H-si", "0.02"], ["--H-si", "--H-min"]))
        if "V_si" in names:
            out.append((c, ["--nu", "1e-2", "--V", "1.2", "--V-si", "0.05"], ["--V", "--V-si"]))
    for c in ("gm_orbit", "gm_sweep", "gm_bifurcation"):
        out.append((c, ["--b", "0.3", "--kappa-table", "k.csv"], ["--b", "--kappa-table"]))
    out.append(("gm_orbit", ["--perturbation", "0.05", "--start-x", "1", "--start-y", "0", "--start-theta", "0"],
                ["--perturbation", "--start-x"]))
    out.append(("uc_curve", ["--inertia", "--no-arclength"], ["--no-arclength", "--inertia"]))
    return out


CONTRA = _contradictions()


@pytest.mark.parametrize("case,args,needles", CONTRA, ids=[f"{c}-{' '.join(a)}" for c, a, _ in CONTRA])
def test_contradictory_inputs_name_both_flags(tmp_path, case, args, needles):
    with pytest.raises(ParameterError) as e:
        parse_case_args(registry.get(case), [*args, "--out", str(tmp_path / "res")])
    for n in needles:
        assert _names(str(e.value), n), str(e.value)


def test_consistent_inputs_are_accepted_and_used(tmp_path):
    """SI with --gamma-si assembles surface tension; --nu alone records the SI equivalents; --Q sets U0."""
    from solver.framework.units import Scales
    from solver.rod.parameters import thread_from
    spec = registry.get("steady_coiling")
    out = ["--out", str(tmp_path / "r")]
    prm, _, _ = parse_case_args(spec, [*SI, "--gamma-si", "0.02", "--rho", "1200", *out])
    th, rec = thread_from(prm)
    sc = Scales(1e-2, 9.81)
    assert th.gamma == pytest.approx(0.02 / sc.tension(1200.0), rel=1e-14) and "surface_tension" in th.terms
    assert th.H == pytest.approx(0.0174 / sc.length, rel=1e-14)
    prm, _, _ = parse_case_args(spec, ["--nu", "1e-2", "--g", "9.81", *out])
    th, rec = thread_from(prm)
    assert th.H == 0.8 and rec["si"]["H_m"] == pytest.approx(0.8 * sc.length)
    prm, _, _ = parse_case_args(spec, ["--Q", "1e-5", *out])
    assert thread_from(prm)[0].U0 == pytest.approx(1e-5 / (math.pi * 0.03**2), rel=1e-14)


def test_sweeps_record_no_thread_height(tmp_path):
    """uc_curve sweeps H: its parameters and record carry no H that was not used."""
    from solver.rod.parameters import thread_from
    prm, _, _ = parse_case_args(registry.get("uc_curve"), ["--out", str(tmp_path / "r")])
    assert "H" not in P.as_dict(prm) and "H_si" not in P.as_dict(prm)
    assert "H" not in thread_from(prm)[1]["dimensionless"]


@pytest.mark.parametrize("args,flag,rng", [
    (["--V", "1e6"], "--V", "(0, 30000]"),                          # the default thread: U0 = 0.003
    (["--V", "30001"], "--V", "(0, 30000]"),
    (["--V", "2e7", "--U0", "1"], "--V", "(0, 1e+07]"),
    (["--V-si", "1e6", "--nu", "1"], "--V-si", "m/s"),
])
def test_dragged_thread_refuses_a_belt_speed_beyond_the_solver_reach(tmp_path, args, flag, rng):
    with pytest.raises(ParameterError) as e:
        parse_case_args(registry.get("dragged_thread"), [*args, "--out", str(tmp_path / "r")])
    msg = str(e.value)
    assert _names(msg, flag) and rng in msg and "draw ratio" in msg, msg


@pytest.mark.parametrize("args", [[], ["--V", "224"], ["--V", "30000"], ["--V", "1e-6"], ["--V", "1e6", "--U0", "1"],
                                  ["--V-si", "100", "--nu", "1"]])
def test_dragged_thread_keeps_the_belt_speeds_that_work(tmp_path, args):
    # 224: the reach of the continuation on the default mesh at the default thread (measured)
    parse_case_args(registry.get("dragged_thread"), [*args, "--out", str(tmp_path / "r")])


def test_dragged_thread_huge_speed_is_one_line_without_a_solve(tmp_path):
    p = run_case("dragged_thread", "--V", "1e6", out=tmp_path / "res", timeout=60)
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    lines = error_lines(p.stderr)
    assert len(lines) == 1 and "--V must be in (0, 30000]" in lines[0], p.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("case", CASES)
def test_help_of_every_case(case):
    p = run_case(case, "--help", timeout=60)
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr
    assert "--out" in p.stdout and "--overwrite" in p.stdout and "replaced" in p.stdout
    for f in P.spec(registry.get(case).params):
        assert P.flag(f.name) in p.stdout


@pytest.mark.parametrize("args,needle", [
    (["dragged_sweep", "--profiles-at", "inf"], "--profiles-at"),
    (["dragged_sweep", "--meanders-at", "abc"], "--meanders-at"),
    (["dragged_sweep", "--meanders-at", "5"], "--meanders-at"),
    (["onset_map", "--H", "1.0"], "--H"),
    (["steady_coiling", "--H", "1", *SI], "--H-si"),
    (["steady_coiling", "--plots", "nan"], "--plots"),
])
def test_bad_input_subprocess_one_line_exit_2_no_folder(tmp_path, args, needle):
    out = tmp_path / "res"
    p = run_case(*args, out=out, timeout=120)
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr
    lines = error_lines(p.stderr)
    assert len(lines) == 1 and needle in lines[0], p.stderr
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("case,args", [("uc_curve", ["--points", "100000"]), ("gm_sweep", ["--points", "100001"]),
                                       ("steady_coiling", ["--cells", "900000"]),
                                       ("onset_map", ["--points", "5000"])])
def test_absurd_sizes_are_warned_about_with_an_estimate(tmp_path, case, args):
    spec = registry.get(case)
    prm, _, _ = parse_case_args(spec, [*args, "--out", str(tmp_path / "r")])
    w = estimate_warning(spec, prm)
    assert w is not None and "estimated to take about" in w and ("h" in w.split("about")[1] or "days" in w)
    prm, _, _ = parse_case_args(spec, ["--out", str(tmp_path / "r")])
    assert estimate_warning(spec, prm) is None       # the defaults run in minutes


# -- sizes that do not fit in memory -------------------------------------------------------------------

ROD_CASES = [c for c in CASES if any(f.name == "cells" for f in P.spec(registry.get(c).params))]


def _need(case, *args, petsc=None):
    from solver.framework import memory
    spec = registry.get(case)
    prm = P.make(spec.params, dict(args), [k for k, _ in args])
    return memory.need_of(prm, petsc or {})


def test_rod_nonzeros_are_the_jacobian_s():
    from solver.rod.model import Thread
    from solver.rod.parameters import rod_nonzeros
    from solver.rod.problem import Discretisation
    from solver.rod.scenes.dragged import DraggedThread
    from solver.rod.scenes.steady import SteadyCoiling
    th = Thread(H=0.8, a0=0.03, U0=0.003)
    for prob, n in ((SteadyCoiling(th, Discretisation(n_cells=30)), 18),
                    (DraggedThread(th, 1.2, Discretisation(n_cells=30)), 17)):
        assert prob.bvp.n == n
        assert int(prob.solver.A.getInfo()["nz_allocated"]) == rod_nonzeros(30, 3, n)


@pytest.mark.parametrize("case", ROD_CASES)
def test_every_rod_case_has_a_memory_estimate(case):
    small, big = _need(case), _need(case, ("cells", 100000), ("degree", 6))
    assert small is not None and small.flags == ("--cells", "--degree")
    assert small.at_least < small.about < 1e9 and big.about > 50 * small.about
    assert "--cells 100000 --degree 6" == big.sizes


def test_a_size_that_cannot_fit_is_refused_with_its_need():
    from solver.framework import memory
    need = _need("steady_coiling", ("cells", 60000))
    why = memory.refusal(need, (6e9, "address space left under the limit of 6 GB"))
    assert why is not None and "--cells 60000 --degree 3" in why and "reduce --cells or --degree" in why
    assert re.search(r"needs at least 6\.\d+ GB of memory \(about 1\d\.\d GB\)", why), why
    assert memory.refusal(need, (20e9, "memory available on this machine")) is None
    # an iterative solver needs no factor: the lower bound is the matrix alone
    assert memory.refusal(_need("steady_coiling", ("cells", 60000), petsc={"pc_type": "jacobi"}),
                          (6e9, "")) is None
    # more nonzeros than 32-bit indices address, on any machine
    why = memory.refusal(_need("steady_coiling", ("cells", 1000000)), (math.inf, ""))
    assert why is not None and "nonzeros, more than PETSc's indices address" in why and "--cells" in why


def test_out_of_memory_is_recognised():
    from petsc4py import PETSc

    from solver.errors import SolveError
    from solver.framework import memory
    assert memory.exhausted(MemoryError())
    assert memory.exhausted(PETSc.Error(55))
    assert memory.exhausted(RuntimeError("Failed to successfully call PETSc function 'MatXIJSetPreallocation'. "
                                         "PETSc error code is: 55, Out of memory"))
    assert memory.exhausted(SolveError("time step from t=1 failed in PETSc TS (error code 55; last step 0.1)"))
    for e in (RuntimeError("Failed ... PETSc error code is: 63, Argument out of range"), PETSc.Error(76),
              SolveError("no coil"), SolveError("failed in PETSc TS (error code 550)"), ValueError("x"),
              KeyboardInterrupt()):
        assert not memory.exhausted(e), e


def _raises(exc):
    def run(p, ctx):
        (ctx.out / "half.csv").write_text("x")
        raise exc
    return run


@pytest.mark.parametrize("exc", ["MemoryError", "PETSc55", "dolfinx55", "allocation", "TS55"])
@pytest.mark.parametrize("case", ["steady_coiling", "dragged_thread", "uc_curve", "belt"])
def test_running_out_of_memory_is_one_line_naming_the_sizes(tmp_path, runner, capsys, case, exc):
    from petsc4py import PETSc

    from solver.errors import SolveError
    e = {"MemoryError": MemoryError(), "PETSc55": PETSc.Error(55),
         "dolfinx55": RuntimeError("Failed to successfully call PETSc function 'MatXIJSetPreallocation'. "
                                   "PETSc error code is: 55, Out of memory"),
         "allocation": SolveError("could not allocate the Newton system (x); reduce --cells or --degree",
                                  "ALLOCATION_FAILED"),
         "TS55": SolveError("time step from t=0.5 failed in PETSc TS (error code 55; last step 0.01, 0 rejected "
                            "attempts)", "-1")}[exc]
    assert runner(case, _raises(e), "--cells", "300", "--out", tmp_path / "new" / "r") == 2
    err = capsys.readouterr().err
    lines = error_lines(err)
    assert len(lines) == 1 and "Traceback" not in err, err
    assert "out of memory with --cells 300 --degree 3 (this size needs about" in lines[0], err
    assert "reduce --cells or --degree" in lines[0]
    assert list(tmp_path.iterdir()) == []


def test_other_errors_are_not_taken_for_memory(tmp_path, runner):
    with pytest.raises(ZeroDivisionError):
        runner("steady_coiling", _raises(ZeroDivisionError()), "--out", tmp_path / "r")
    assert list(tmp_path.iterdir()) == []


def _address_space(limit: int):
    import resource
    return lambda: resource.setrlimit(resource.RLIMIT_AS, (limit, limit))


@pytest.mark.parametrize("args", [["steady_coiling", "--cells", "1000000"], ["uc_curve", "--cells", "1000000"],
                                  ["dragged_thread", "--cells", "1000000"], ["belt", "--cells", "100000"]])
def test_a_size_beyond_the_memory_is_refused_before_anything_runs(tmp_path, args):
    # under a 6 GB address-space limit (prlimit --as=6000000000), as a user with a quota would run
    p = run_case(*args, out=tmp_path / "res", timeout=60, preexec_fn=_address_space(6_000_000_000))
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    lines = error_lines(p.stderr)
    assert len(lines) == 1 and f"--cells {args[2]} --degree 3 needs at least" in lines[0], p.stderr
    assert "GB address space left under the limit of 6 GB" in lines[0] and "about" in lines[0]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
@pytest.mark.parametrize("case", ["steady_coiling", "uc_curve"])
def test_running_out_of_memory_for_real_is_one_line(tmp_path, case):
    # 10,000 P3 cells need about 2.3 GB: under a 1.5 GB address space PETSc's LU runs out
    p = run_case(case, "--cells", "10000", "--no-progress", out=tmp_path / "new" / "res", timeout=300,
                 preexec_fn=_address_space(1_500_000_000))
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    lines = error_lines(p.stderr)
    assert len(lines) == 1 and "out of memory with --cells 10000 --degree 3 (this size needs about" in lines[0], \
        p.stderr
    assert list(tmp_path.iterdir()) == []
