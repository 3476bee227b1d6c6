"""The parallel sweep utility (solver.framework.parallel) and onset_map under mpirun.

Serial and process runs of :func:`solver.framework.parallel.run_items` in-process; an MPI job with
more ranks than items; per-item resume after an interruption; onset_map with
``mpirun -n 3`` and 1 or 2 heights (the case that hung with a rank that had no work).
"""
from __future__ import annotations

import functools
import json
import math
import textwrap

import numpy as np
import pytest
from helpers import ENV, mpirun, run_case

from solver.errors import SolveError
from solver.framework import parallel
from solver.framework.results import read_csv


def square(item, cache, offset=0.0):
    """A sweep worker: item^2 + offset; counts its calls in the process's cache; fails on 13."""
    cache["calls"] = cache.get("calls", 0) + 1
    if item == 13:
        raise SolveError("thirteen does not converge")
    return {"value": item * item + offset, "calls_here": cache["calls"]}


def stop_at(item, cache, at):
    if item == at:
        raise KeyboardInterrupt
    return square(item, cache)


def test_serial_run_keeps_order_cache_and_errors():
    sw = parallel.run_items(functools.partial(square, offset=0.5), [3, 13, 1, 2], catch=(SolveError,))
    assert sw.layout == "serial" and sw.workers == 1
    assert [o.index for o in sw.outcomes] == [0, 1, 2, 3]
    assert [o.result["value"] if o.result else None for o in sw.outcomes] == [9.5, None, 1.5, 4.5]
    assert [o.result["calls_here"] for o in sw.outcomes if o.result] == [1, 3, 4]     # one cache for all
    assert [o.error for o in sw.failed] == ["thirteen does not converge"]
    with pytest.raises(SolveError):
        parallel.run_items(square, [13])               # not in catch: the sweep stops


def test_processes_compute_the_same_and_name_their_worker():
    items = list(range(7))
    serial = parallel.run_items(square, items)
    sw = parallel.run_items(square, items, workers=3)
    assert sw.layout == "processes (3 workers)"
    assert [o.result["value"] for o in sw.outcomes] == [o.result["value"] for o in serial.outcomes]
    assert {o.worker for o in sw.outcomes} <= {0, 1, 2}
    # each process reused its cache: the calls it counted add up to the items
    last = {}
    for o in sw.outcomes:
        last[o.worker] = max(last.get(o.worker, 0), o.result["calls_here"])
    assert sum(last.values()) == len(items)
    assert parallel.run_items(square, [2], workers=4).layout == "serial"   # one item: no pool


def test_an_interrupted_sweep_resumes_per_item(tmp_path):
    items = [0.5, 1.5, 2.5, 3.5]
    fp = {"params": {"a": 1}}
    with pytest.raises(KeyboardInterrupt):
        parallel.run_items(functools.partial(stop_at, at=2.5), items, resume_dir=tmp_path, fingerprint=fp)
    assert sorted(p.name for p in tmp_path.glob("item-*.pkl")) == ["item-000000.pkl", "item-000001.pkl"]
    (tmp_path / "item-000001.pkl").write_bytes(b"cut by a crash")     # a damaged file is computed again
    sw = parallel.run_items(square, items, resume_dir=tmp_path, fingerprint=fp)
    assert sw.resumed == 1 and [o.resumed for o in sw.outcomes] == [True, False, False, False]
    assert [o.result["value"] for o in sw.outcomes] == [x * x for x in items]
    # other parameters: nothing is reused
    sw = parallel.run_items(square, items, resume_dir=tmp_path, fingerprint={"params": {"a": 2}})
    assert sw.resumed == 0
    # other items at the same positions: not reused either
    sw = parallel.run_items(square, [9.0, 1.5], resume_dir=tmp_path, fingerprint={"params": {"a": 2}})
    assert sw.resumed == 1 and sw.outcomes[0].result["value"] == 81.0


MPI_SCRIPT = textwrap.dedent('''
    import json, sys
    from solver.framework import parallel

    def work(item, cache):
        cache["n"] = cache.get("n", 0) + 1
        return item * 10

    comm, rank, size = parallel.world()
    report = {"size": size}
    for n in (1, 2, 0):
        sw = parallel.run_items(work, list(range(n)), resume_dir=None)
        if rank == 0:
            report[str(n)] = [[o.index, o.result, o.worker] for o in sw.outcomes] + [sw.layout]
        else:
            assert sw is None
    # resume under MPI: item 0 saved by an earlier run, only items 1..4 computed now
    folder = sys.argv[1]
    if rank == 0:
        parallel.run_items(work, [0], resume_dir=__import__("pathlib").Path(folder), fingerprint="f", comm=None)
    comm.Barrier()
    sw = parallel.run_items(work, list(range(5)), resume_dir=__import__("pathlib").Path(folder), fingerprint="f")
    if rank == 0:
        report["resumed"] = sw.resumed
        report["values"] = [o.result for o in sw.outcomes]
        print("REPORT " + json.dumps(report))
''')


def _run_under_mpi(ranks: int, text: str, path, *args) -> list[str]:
    """Run the script ``text`` (written to ``path``) on ``ranks`` MPI ranks; its REPORT lines (skip without mpirun)."""
    import subprocess
    import sys
    prefix = mpirun(ranks)
    if prefix is None:
        pytest.skip("no mpirun")
    path.write_text(text)
    p = subprocess.run([*prefix, sys.executable, str(path), *map(str, args)], env=ENV, capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    return [ln for ln in p.stdout.splitlines() if ln.startswith("REPORT ")]


def test_mpi_with_more_ranks_than_items(tmp_path):
    reports = _run_under_mpi(3, MPI_SCRIPT, tmp_path / "sweep.py", tmp_path / "resume")
    assert len(reports) == 1                            # rank 0 only
    r = json.loads(reports[0][7:])
    assert r["size"] == 3
    # handed out as ranks become free: any rank may compute any item, each item once, in item order
    assert [x[:2] for x in r["1"][:-1]] == [[0, 0]] and r["1"][-1] == "mpi (3 ranks)"
    assert [x[:2] for x in r["2"][:-1]] == [[0, 0], [1, 10]] and {x[2] for x in r["2"][:-1]} <= {0, 1, 2}
    assert r["0"] == ["mpi (3 ranks)"]
    assert r["resumed"] == 1 and r["values"] == [0, 10, 20, 30, 40]


UNEVEN_SCRIPT = textwrap.dedent('''
    import json, time
    from solver.framework import parallel

    def work(item, cache):
        time.sleep(item)
        return item

    comm, rank, size = parallel.world()
    # one long item first, then short ones: dealt round-robin, rank 0 would get the long one and
    # half the short ones (busy 1.5 + 5 x 0.15 s against 0.75 s)
    sw = parallel.run_items(work, [1.5] + [0.15] * 10)
    if rank == 0:
        print("REPORT " + json.dumps({"load": sw.load_balance(), "workers": [o.worker for o in sw.outcomes],
                                      "values": [o.result for o in sw.outcomes], "wall": sw.wall_time_s}))
''')


def test_mpi_hands_out_items_as_ranks_become_free(tmp_path):
    r = json.loads(_run_under_mpi(2, UNEVEN_SCRIPT, tmp_path / "uneven.py")[0][7:])
    assert r["values"] == [1.5] + [0.15] * 10
    long_worker = r["workers"][0]
    # the rank with the long item did at most one short one besides; the other did the rest
    assert r["workers"].count(long_worker) <= 2
    load = r["load"]
    assert set(load["workers"]) == {"0", "1"}
    busy = [w["busy_s"] for w in load["workers"].values()]
    assert sum(w["items"] for w in load["workers"].values()) == 11
    assert max(busy) < 1.5 + 0.15 + 0.1 and min(busy) > 1.0, load
    assert load["imbalance"] < 1.2 and r["wall"] < 2.2


def test_load_balance_of_a_pool():
    sw = parallel.run_items(square, list(range(6)), workers=2)
    lb = sw.load_balance()
    assert sum(w["items"] for w in lb["workers"].values()) == 6 and set(lb["workers"]) <= {"0", "1"}
    assert lb["busy_s"] >= 0 and (lb["efficiency"] is None or 0 <= lb["efficiency"] <= 1.0 + 1e-9)


OM = ["onset_map", "--H-min", "0.6", "--H-max", "1.0", "--cells", "20", "--scan-points", "6", "--no-plots",
      "--no-progress"]


@pytest.mark.slow
def test_onset_map_mpi_3_ranks_with_1_and_2_heights(tmp_path):
    prefix = mpirun(3)
    if prefix is None:
        pytest.skip("no mpirun")
    serial = run_case(*OM, "--points", "2", out=tmp_path / "serial", timeout=600)
    assert serial.returncode == 0, serial.stderr
    want = read_csv(tmp_path / "serial" / "onset_map.csv")
    for n in (1, 2):
        out = tmp_path / f"mpi{n}"
        p = run_case(*OM, "--points", str(n), out=out, prefix=prefix, timeout=600)
        assert p.returncode == 0, p.stderr
        results = [ln for ln in p.stdout.splitlines() if ln.startswith("results:")]
        assert len(results) == 1 and results[0].startswith(f"results: {out} "), p.stdout
        assert sum(ln.startswith("onset map:") for ln in p.stdout.splitlines()) == 1
        s = json.loads((out / "summary.json").read_text())
        assert s["parallel"] == "mpi (3 ranks)" and s["converged"]
        got = read_csv(out / "onset_map.csv")
        assert len(got["H"]) == n
        k = [0] if n == 1 else [0, 1]
        # the same heights as the serial run (H_min, and H_max for 2 points): the same V_c
        np.testing.assert_allclose(got["H"], want["H"][k] if n == 2 else [0.6], rtol=0)
        if n == 2:
            np.testing.assert_allclose(got["V_c"], want["V_c"], rtol=1e-7)
            assert sorted(got["worker"]) == [0, 1]
        else:
            assert math.isclose(got["V_c"][0], want["V_c"][0], rel_tol=1e-7)
        assert sorted(q.name for q in tmp_path.iterdir() if q.name.startswith(".")) == []


def test_onset_map_workers_under_mpirun_is_an_error(tmp_path):
    prefix = mpirun(2)
    if prefix is None:
        pytest.skip("no mpirun")
    p = run_case("onset_map", "--workers", "2", out=tmp_path / "r", prefix=prefix, timeout=120)
    assert p.returncode == 2
    # mpirun adds its own banner about the exit status; ours is one line, from rank 0 only
    lines = [ln for ln in p.stderr.splitlines() if ln.startswith("solver.case")]
    assert len(lines) == 1 and "--workers" in lines[0] and "mpirun" in lines[0], p.stderr
    assert not (tmp_path / "r").exists()


@pytest.mark.slow
def test_onset_map_killed_then_resumed_gives_the_same_map(tmp_path):
    import signal
    import time

    from helpers import case_process
    args = [*OM, "--points", "3"]
    fresh = run_case(*args, out=tmp_path / "fresh", timeout=600)
    assert fresh.returncode == 0, fresh.stderr
    work = tmp_path / "w"
    work.mkdir()
    with case_process(*args, "--out", "m", cwd=work) as p:
        t0 = time.time()
        while not list((work / ".m.resume").glob("item-*.pkl")):
            assert time.time() - t0 < 300 and p.poll() is None, "no height finished"
            time.sleep(0.05)
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=60)
    again = run_case(*args, out="m", cwd=work, timeout=600)
    assert again.returncode == 0, again.stderr
    s = json.loads((work / "m" / "summary.json").read_text())
    assert 1 <= s["resumed_heights"] < 3
    a, b = read_csv(tmp_path / "fresh" / "onset_map.csv"), read_csv(work / "m" / "onset_map.csv")
    for c in ("H", "U_c", "V_c", "omega_c"):
        np.testing.assert_allclose(b[c], a[c], rtol=1e-9, err_msg=c)
    assert sorted(q.name for q in work.iterdir()) == ["m"]          # no partial, resume or lock left


@pytest.mark.slow
def test_sigterm_during_a_worker_pool_exits_143_promptly(tmp_path):
    """SIGTERM while two local workers compute: exit 143 within a minute, no folder, the resume folder kept.

    (A parent blocked for ever in the pool's clean-up, its workers gone, was seen once.)
    """
    import time

    from helpers import terminate_when
    args = ["phase_diagram", "--H-min", "0.8", "--H-max", "1.0", "--H-points", "2", "--v-min", "0.3", "--v-max",
            "1.1", "--v-points", "3", "--cells", "16", "--wait-periods", "12", "--workers", "2", "--no-progress",
            "--out", str(tmp_path / "pd")]
    t0 = time.time()
    # 8 s after the sweep starts: the workers are in their first belt runs
    rc, err = terminate_when(args, (tmp_path / ".pd.resume" / "meta.json").exists, wait=300, delay=8.0)
    assert time.time() - t0 < 300 + 8 + 60
    assert rc == 143, err
    assert "terminated" in err and not (tmp_path / "pd").exists() and (tmp_path / ".pd.resume").is_dir()
