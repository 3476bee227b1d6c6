"""Results folders: what --out may replace, the lock, leftovers of dead runs, permissions, signals.

In-process tests of :mod:`solver.framework.results` with a stand-in for a case's run (writing a few
files), then subprocess runs of real cases: refusals (exit 2, one line, nothing touched),
two concurrent runs into one folder, an unwritable folder, and SIGINT/SIGTERM/SIGKILL
followed by a rerun that resumes to the same numbers and leaves no stale folders; a run
started with SIGINT ignored (a background job) keeps it ignored and stops on SIGTERM.
"""
from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import ENV, ROOT, case_process, error_lines, run_case

from solver.case import Terminated
from solver.errors import ParameterError, SolveError
from solver.framework import registry
from solver.framework.results import MARKER, OutputError, ResultsFolder, check_destination, read_csv, remove_stale

registry.discover()


def _write(folder: Path, case="steady_coiling", overwrite=False, files=("summary.json", "sub/profile.csv")):
    with ResultsFolder(folder, case, overwrite=overwrite) as tmp:
        for f in files:
            (tmp / f).parent.mkdir(parents=True, exist_ok=True)
            (tmp / f).write_text("{}")
    return folder


def _leftovers(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith("."))


# -- what may be replaced ------------------------------------------------------------------------------

def test_same_case_folder_is_replaced_and_marked(tmp_path):
    out = _write(tmp_path / "r")
    m = json.loads((out / MARKER).read_text())
    assert m == {"case": "steady_coiling", "files": ["sub/", "sub/profile.csv", "summary.json"]}
    _write(out, files=("summary.json",))
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "summary.json"]
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize("setup,needle", [
    (lambda p: (p.mkdir(), (p / "thesis.tex").write_text("mine")), "not a results folder"),
    (lambda p: p.write_text("a file"), "is a file"),
    (lambda p: os.symlink(ROOT / "README.md", p), "is a link"),
    (lambda p: _write(p, case="gm_orbit"), "results of case gm_orbit"),
    (lambda p: (_write(p), (p / "notes.txt").write_text("mine")), "'notes.txt', which no run wrote"),
    (lambda p: (p.mkdir(), _write(p / "inner", case="gm_sweep")), "not a results folder"),
])
def test_anything_else_is_refused_unless_overwrite(tmp_path, setup, needle):
    out = tmp_path / "r"
    setup(out)
    before = sorted(str(q) for q in tmp_path.rglob("*"))
    with pytest.raises(OutputError, match=needle) as e:
        check_destination(out, "steady_coiling")
    assert "--overwrite" in str(e.value) and "--out" in str(e.value)
    with pytest.raises(OutputError):
        _write(out)
    assert sorted(str(q) for q in tmp_path.rglob("*")) == before        # nothing touched
    _write(out, overwrite=True)
    assert read_marker_case(out) == "steady_coiling"
    assert (ROOT / "README.md").is_file()                                  # a link is replaced, not followed
    assert _leftovers(tmp_path) == []


def read_marker_case(folder):
    return json.loads((folder / MARKER).read_text())["case"]


def test_empty_folder_is_used(tmp_path):
    (tmp_path / "r").mkdir()
    _write(tmp_path / "r")
    assert read_marker_case(tmp_path / "r") == "steady_coiling"


@pytest.mark.parametrize("given", ["", " ", ".", "..", "../..", "/", "{root}", "{root}/solver", "{home}"])
def test_protected_folders_are_refused_even_with_overwrite(tmp_path, monkeypatch, given):
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    given = given.format(root=ROOT, home=Path.home())
    for overwrite in (False, True):
        with pytest.raises(OutputError, match="--out"):
            check_destination(given, "steady_coiling", overwrite)
    assert work.is_dir()


def test_a_failed_run_leaves_the_old_folder_and_nothing_else(tmp_path):
    out = _write(tmp_path / "r")
    with pytest.raises(RuntimeError):
        with ResultsFolder(out, "steady_coiling") as tmp:
            (tmp / "half.csv").write_text("x")
            raise RuntimeError("solve failed")
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "sub", "summary.json"]
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002])
def test_files_and_folders_honour_the_umask(tmp_path, mask):
    from solver.framework.results import write_csv, write_json
    old = os.umask(mask)
    try:
        with ResultsFolder(tmp_path / "r", "steady_coiling") as tmp:
            write_json(tmp / "summary.json", {"a": 1})
            write_csv(tmp / "t.csv", ["x"], [[1.0]])
            (tmp / "sub").mkdir()
    finally:
        os.umask(old)
    mode = lambda p: stat.S_IMODE(p.stat().st_mode)  # noqa: E731
    out = tmp_path / "r"
    assert mode(out) == 0o777 & ~mask and mode(out / "sub") == 0o777 & ~mask
    for f in ("summary.json", "t.csv", MARKER):
        assert mode(out / f) == 0o666 & ~mask, f


# -- lock and leftovers --------------------------------------------------------------------------------

def test_a_second_run_into_the_same_folder_is_refused_with_the_pid(tmp_path):
    out = tmp_path / "r"
    with ResultsFolder(out, "uc_curve", resumable=True) as tmp:
        (tmp / "a").write_text("1")
        with pytest.raises(OutputError, match=f"in use by another run \\(PID {os.getpid()}\\)"):
            with ResultsFolder(out, "uc_curve", resumable=True):
                pass
        assert (tmp / "a").exists()
    assert (out / "a").exists() and _leftovers(tmp_path) == []


def test_stale_partial_folders_of_dead_processes_are_removed(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    live = str(os.getpid())
    for name in (f".r.partial-{dead}-abc", f".r.old-{dead}-xyz", f".r.partial-{live}-def", ".r.partial-nopid",
                 f".other.partial-{dead}-q"):
        (tmp_path / name).mkdir()
    removed = remove_stale(tmp_path / "r")
    assert sorted(p.name for p in removed) == [f".r.old-{dead}-xyz", f".r.partial-{dead}-abc"]
    _write(tmp_path / "r")
    assert _leftovers(tmp_path) == sorted([f".r.partial-{live}-def", ".r.partial-nopid", f".other.partial-{dead}-q"])


def test_an_unwritable_place_is_one_line(tmp_path, monkeypatch):
    import tempfile

    def denied(*a, **k):
        raise PermissionError(13, "Permission denied")
    monkeypatch.setattr(tempfile, "mkdtemp", denied)
    with pytest.raises(OutputError, match="--out .*cannot write there \\(Permission denied\\)"):
        _write(tmp_path / "r")
    assert _leftovers(tmp_path) == []
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="is a file, not a folder"):
        with ResultsFolder(tmp_path / "file" / "r", "steady_coiling"):
            pass


# -- what a run that does not succeed leaves behind ----------------------------------------------------

def _fail_in(out: Path, exc: BaseException, resumable=True) -> Path | None:
    folder = ResultsFolder(out, "uc_curve", resumable=resumable)
    with pytest.raises(type(exc)):
        with folder as tmp:
            (tmp / "half.csv").write_text("x")
            if folder.resume_dir is not None:
                (folder.resume_dir / "meta.json").write_text("{}")
            raise exc
    return folder.resume_dir


@pytest.mark.parametrize("exc", [SolveError("no coil", reason="DIVERGED_DTOL"), ParameterError("bad"),
                                 MemoryError(), RuntimeError("a bug")], ids=lambda e: type(e).__name__)
def test_a_failed_resumable_run_removes_its_resume_folder(tmp_path, exc):
    resume = _fail_in(tmp_path / "r", exc)
    assert not resume.exists() and not (tmp_path / "r").exists()
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize("exc", [KeyboardInterrupt(), Terminated()], ids=["SIGINT", "SIGTERM"])
def test_an_interrupted_resumable_run_keeps_its_resume_folder(tmp_path, exc):
    resume = _fail_in(tmp_path / "r", exc)
    assert (resume / "meta.json").is_file() and not (tmp_path / "r").exists()
    assert _leftovers(tmp_path) == [".r.resume"]


def test_a_failed_run_after_an_interrupted_one_removes_the_resume_folder(tmp_path):
    _fail_in(tmp_path / "r", KeyboardInterrupt())
    _fail_in(tmp_path / "r", SolveError("no coil"))
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize("exc", [SolveError("no coil"), KeyboardInterrupt(), Terminated()],
                         ids=["failed", "SIGINT", "SIGTERM"])
def test_the_parents_a_run_created_are_removed_unless_it_succeeds(tmp_path, exc):
    (tmp_path / "old").mkdir()
    out = tmp_path / "old" / "new" / "deep" / "res"
    _fail_in(out, exc, resumable=False)
    assert list(tmp_path.iterdir()) == [tmp_path / "old"] and list((tmp_path / "old").iterdir()) == []
    _write(out)                                        # a successful run keeps them
    assert (out / MARKER).is_file()


def test_the_parents_of_a_kept_resume_folder_stay(tmp_path):
    out = tmp_path / "new" / "res"
    _fail_in(out, KeyboardInterrupt())
    assert _leftovers(out.parent) == [".res.resume"]
    _fail_in(out, SolveError("no coil"))               # made by the first run, not this one
    assert list(tmp_path.iterdir()) == [tmp_path / "new"] and _leftovers(out.parent) == []


def test_a_refused_run_removes_the_parents_it_made(tmp_path, monkeypatch):
    import tempfile

    def denied(*a, **k):
        raise PermissionError(13, "Permission denied")
    monkeypatch.setattr(tempfile, "mkdtemp", denied)
    with pytest.raises(OutputError, match="cannot write there"):
        _write(tmp_path / "new" / "deep" / "r")
    assert list(tmp_path.iterdir()) == []


RESUMABLE = [n for n in registry.names() if registry.get(n).resumable]


def _saves_then(exc):
    def run(p, ctx):
        assert ctx.resume_dir is not None
        (ctx.resume_dir / "item-000000.pkl").write_bytes(b"done")
        (ctx.out / "half.csv").write_text("x")
        raise exc
    return run


@pytest.mark.parametrize("name", RESUMABLE)
def test_every_resumable_case_removes_its_resume_folder_when_it_fails(tmp_path, runner, capsys, name):
    out = tmp_path / "new" / "res"
    for exc in (SolveError("no coil", reason="DIVERGED_DTOL", residual=1.0, iterations=3), ParameterError("bad H")):
        assert runner(name, _saves_then(exc), "--out", out) == 2
        err = capsys.readouterr().err
        assert len(error_lines(err)) == 1 and str(exc) in err
        assert list(tmp_path.iterdir()) == [], name
    assert runner(name, _saves_then(KeyboardInterrupt()), "--out", out) == 130
    assert "run it again to resume" in capsys.readouterr().err
    assert (out.parent / ".res.resume" / "item-000000.pkl").is_file() and _leftovers(out.parent) == [".res.resume"]
    assert runner(name, _saves_then(Terminated()), "--out", out) == 143
    assert _leftovers(out.parent) == [".res.resume"]


@pytest.mark.slow
def test_cli_failed_sweep_leaves_nothing(tmp_path):
    # the runs of the report: no coil below H ~ 0.13, the sweep fails at its first point
    (tmp_path / "old").mkdir()
    for args, out in ((["uc_curve", "--H-min", "0.05", "--H-max", "0.5", "--points", "5"], "uc"),
                      (["steady_coiling", "--H", "0.1"], "old/new/deep/res")):
        p = run_case(*args, "--no-progress", out=out, cwd=tmp_path, timeout=300)
        assert p.returncode == 2, p.stderr
        lines = error_lines(p.stderr)
        assert len(lines) == 1 and "no steady coiling found" in lines[0] and "Traceback" not in p.stderr
        assert sorted(q.name for q in tmp_path.iterdir()) == ["old"], args
        assert list((tmp_path / "old").iterdir()) == [], args


# -- the command line ----------------------------------------------------------------------------------

@pytest.mark.parametrize("what", ["foreign", "file", "dot", "dotdot", "empty", "other_case"])
def test_cli_refuses_without_touching_anything(tmp_path, what):
    work = tmp_path / "w"
    work.mkdir()
    (work / "keep.txt").write_text("mine")
    target = {"foreign": "thesis", "file": "keep.txt", "dot": ".", "dotdot": "..", "empty": "",
              "other_case": "res"}[what]
    if what == "foreign":
        (work / "thesis").mkdir()
        (work / "thesis" / "thesis.tex").write_text("mine")
    if what == "other_case":
        _write(work / "res", case="uc_curve")
    before = sorted((str(q), q.stat().st_mtime_ns) for q in tmp_path.rglob("*"))
    p = run_case("gm_orbit", "--no-plots", out=target, cwd=work, timeout=120)
    assert p.returncode == 2, (p.stdout, p.stderr)
    lines = error_lines(p.stderr)
    assert len(lines) == 1 and "--out" in lines[0] and "Traceback" not in p.stderr
    assert sorted((str(q), q.stat().st_mtime_ns) for q in tmp_path.rglob("*")) == before


def test_cli_overwrite_replaces_a_foreign_folder(tmp_path):
    (tmp_path / "thesis").mkdir()
    (tmp_path / "thesis" / "thesis.tex").write_text("mine")
    p = run_case("gm_orbit", "--no-plots", "--overwrite", out=tmp_path / "thesis", timeout=120)
    assert p.returncode == 0, p.stderr
    assert not (tmp_path / "thesis" / "thesis.tex").exists() and (tmp_path / "thesis" / "summary.json").exists()
    p = run_case("gm_orbit", "--no-plots", out=tmp_path / "thesis", timeout=120)   # now ours: replaced
    assert p.returncode == 0, p.stderr
    assert _leftovers(tmp_path) == []


_NOBODY = {"user": 65534, "group": 65534, "extra_groups": []}


def _nobody_runs_the_cli() -> bool:
    """Whether user nobody can start this interpreter and import the CLI from this checkout.

    Not in a root whose checkout and venv are under /root (mode 0700): there the exec of
    the venv's python fails with PermissionError.
    """
    try:
        p = subprocess.run([sys.executable, "-c", "import solver.case"], cwd="/", env=ENV,
                           capture_output=True, timeout=120, **_NOBODY)
    except PermissionError:
        return False
    return p.returncode == 0


def _without_dac_override():
    """A preexec_fn: root without the capabilities that override file permissions.

    CAP_DAC_OVERRIDE and CAP_DAC_READ_SEARCH leave the bounding set, so the exec'd process
    (still uid 0, the owner of the checkout under /root) gets the kernel's own EACCES on a
    folder of mode 0555, as any user would.
    """
    import ctypes
    libc = ctypes.CDLL(None, use_errno=True)
    pr_capbset_drop, cap_dac_override, cap_dac_read_search = 24, 1, 2

    def drop():
        for cap in (cap_dac_override, cap_dac_read_search):
            if libc.prctl(pr_capbset_drop, cap, 0, 0, 0) != 0:
                raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP)")
    return drop


def test_cli_unwritable_folder_is_one_line(tmp_path):
    # a folder this run may not write into, really (the kernel's EACCES, nothing patched):
    # as a user, a folder of mode 0555; as root, who ignores permissions, the run is made
    # user nobody when nobody can run the CLI from this checkout, else it is root without
    # the capabilities that override permissions (the CI roots: the checkout is in /root)
    import shutil
    import tempfile
    how, kw = "as this user", {}
    if os.geteuid() == 0:
        if _nobody_runs_the_cli():
            how, kw = "as nobody", _NOBODY
        else:
            how, kw = "as root without CAP_DAC_OVERRIDE", {"preexec_fn": _without_dac_override()}
    base = Path(tempfile.mkdtemp(prefix="threads-ro-"))
    ro = base / "ro"
    try:
        base.chmod(0o755)
        ro.mkdir()
        ro.chmod(0o555)
        try:
            p = run_case("steady_coiling", out=ro / "res", timeout=120, **kw)
        except subprocess.TimeoutExpired:
            raise
        except subprocess.SubprocessError as e:      # prctl refused (no CAP_SETPCAP)
            pytest.skip(f"cannot make a folder unwritable for root here: {e}")
        assert p.returncode == 2, (how, p.stderr)
        lines = error_lines(p.stderr)
        assert len(lines) == 1 and "cannot write there (Permission denied)" in lines[0], (how, p.stderr)
        assert "Traceback" not in p.stderr, (how, p.stderr)
        assert list(ro.iterdir()) == [], how
    finally:
        if ro.exists():
            ro.chmod(0o755)
        shutil.rmtree(base)


def _wait_for(cond, timeout=120.0, what="condition"):
    t0 = time.time()
    while not cond():
        if time.time() - t0 > timeout:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


UC = ["uc_curve", "--cells", "20", "--points", "240", "--H-max", "1.6", "--no-plots", "--no-progress"]


def _resume_rows(folder: Path) -> int:
    try:
        return len(json.loads((folder / "meta.json").read_text())["rows"])
    except (OSError, ValueError, KeyError):
        return 0


@pytest.mark.slow
def test_two_concurrent_runs_into_one_folder(tmp_path):
    with case_process(*UC, "--out", "uc", cwd=tmp_path) as first:
        _wait_for(lambda: _resume_rows(tmp_path / ".uc.resume") >= 2, what="the first run to start its sweep")
        # the first run is held (SIGSTOP) while the second tries: on a fast machine it could
        # otherwise finish its 240 points before the second has imported dolfinx
        first.send_signal(signal.SIGSTOP)
        try:
            p = run_case(*UC, out="uc", cwd=tmp_path, timeout=120)
        finally:
            first.send_signal(signal.SIGCONT)
        assert p.returncode == 2
        lines = error_lines(p.stderr)
        assert len(lines) == 1 and f"in use by another run (PID {first.pid})" in lines[0], p.stderr
        assert first.poll() is None                     # the first run goes on undisturbed
        _, err = first.communicate(timeout=300)
        assert first.returncode == 0, err
    assert len(read_csv(tmp_path / "uc" / "uc_curve.csv")["H"]) == 240
    assert _leftovers(tmp_path) == []


@pytest.mark.slow
def test_a_background_run_keeps_sigint_ignored_and_stops_on_sigterm(tmp_path):
    # `cmd &` in a script starts the run with SIGINT ignored: it stays ignored (solver.case's
    # docstring), and SIGTERM stops the run cleanly
    resume = tmp_path / ".uc.resume"
    with case_process(*UC, "--out", "uc", cwd=tmp_path,
                      preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) as p:
        _wait_for(lambda: _resume_rows(resume) >= 30, what="30 points")
        p.send_signal(signal.SIGINT)
        n = _resume_rows(resume)
        _wait_for(lambda: _resume_rows(resume) >= n + 10 or p.poll() is not None, what="10 more points")
        assert p.poll() is None, p.communicate()[1]
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=120)
    assert p.returncode == 143, err
    assert "terminated; no results written" in err and "Traceback" not in err, err
    assert _leftovers(tmp_path) == [".uc.resume"]


@pytest.mark.slow
def test_interrupted_runs_resume_to_the_same_numbers_and_leave_nothing(tmp_path):
    ref = run_case(*UC, out=tmp_path / "ref", timeout=300)
    assert ref.returncode == 0, ref.stderr
    want = read_csv(tmp_path / "ref" / "uc_curve.csv")
    for sig, rc in ((signal.SIGINT, 130), (signal.SIGTERM, 143), (signal.SIGKILL, -signal.SIGKILL)):
        work = tmp_path / sig.name
        work.mkdir()
        with case_process(*UC, "--out", "uc", cwd=work) as p:
            _wait_for(lambda w=work: _resume_rows(w / ".uc.resume") >= 30, what="30 points")
            p.send_signal(sig)
            _, err = p.communicate(timeout=120)
        assert p.returncode == rc, err
        assert not (work / "uc").exists()
        if sig != signal.SIGKILL:
            assert "Traceback" not in err and len(error_lines(err)) == 1, err
            assert _leftovers(work) == [".uc.resume"]         # only what the rerun needs
        again = run_case(*UC, out="uc", cwd=work, timeout=300)
        assert again.returncode == 0, again.stderr
        got = read_csv(work / "uc" / "uc_curve.csv")
        # the rerun continues from the saved state: the same branch to Newton's accuracy
        for c in ("H", "Omega_c", "R_c", "U_c", "L"):
            np.testing.assert_allclose(got[c], want[c], rtol=1e-9, atol=0, err_msg=f"{sig.name}: {c}")
        assert _leftovers(work) == [], sig.name
