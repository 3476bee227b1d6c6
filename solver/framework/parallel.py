"""Parallel sweeps over independent items: local processes or MPI ranks, resumable per item.

A sweep is a list of items (fall heights, (H, V) points of a phase diagram, ...) and a
picklable worker function ``fn(item, cache) -> result``, each item independent of the
others. :func:`run_items` computes them

* serially, in this process;
* on ``workers`` local processes (``multiprocessing``, spawn start method: each process
  builds its own PETSc objects), items handed out one at a time as processes become free;
* on the ranks of an MPI job (``mpirun -n K python -m solver.case ...``): items handed out
  one at a time as ranks become free (rank 0 computes items too, its dispatcher a thread;
  round-robin when MPI lacks ``THREAD_MULTIPLE``), each rank working on ``MPI.COMM_SELF``
  meshes. Any number of ranks works with any number of items, including ranks that get none.

Items of very different costs (the heights of a phase diagram) are thus shared as the
ranks or processes become free; :meth:`Sweep.load_balance` gives each one's busy time.

``cache`` is a dict that lives as long as the process (serial run, pool process or MPI
rank) during one sweep: a worker keeps its meshes and solvers there to reuse them for its
next item. Exceptions of the types in ``catch`` are recorded as the item's error (the
sweep goes on); any other exception stops the sweep.

Results come back to the root (rank 0, or the calling process) in item order. Each
finished item is saved at once (atomically, one file per item) in ``resume_dir`` if one is
given, so an interrupted sweep started again with the same ``fingerprint`` (typically the
case's parameters) computes only the items still missing; a different fingerprint starts
afresh. Progress is shown on the root. :func:`run_case_items` is the same for a case's
sweep: its parameters, PETSc options, resume folder and progress bar from its run context.

MPI and PETSc. PETSc's initialisation is collective over ``COMM_WORLD``: a rank that
starts PETSc alone waits for the others forever. :func:`world` therefore initialises
PETSc (and SLEPc) on every rank as soon as it finds it is running under ``mpirun``.
"""
from __future__ import annotations

import functools
import json
import os
import pickle
import signal
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

_TAG = 7301
_TAG_WORK = 7302
_POLL_S = 0.02
#: ``run_items(comm=WORLD)``: the communicator of :func:`world` (``comm=None``: no MPI).
WORLD = object()
_LAUNCHER_VARS = ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_RANK", "MPI_LOCALNRANKS")
_WORLD: tuple | None = None


def world() -> tuple[Any, int, int]:
    """The MPI job as (comm, rank, size); (None, 0, 1) when not started by an MPI launcher.

    mpi4py is imported only when a launcher's environment variables are present, so a
    plain run does not pay for MPI. With more than one rank, PETSc and SLEPc are
    initialised here, on every rank together (see the module docstring).
    """
    global _WORLD
    if _WORLD is not None:
        return _WORLD
    if not any(k in os.environ for k in _LAUNCHER_VARS):
        _WORLD = (None, 0, 1)
        return _WORLD
    from mpi4py import MPI
    comm = MPI.COMM_WORLD
    if comm.Get_size() > 1:
        import petsc4py.PETSc  # noqa: F401  (collective initialisation)
        try:
            import slepc4py.SLEPc  # noqa: F401
        except ImportError:       # pragma: no cover  (slepc4py is a dependency of the belt cases)
            pass
    _WORLD = (comm if comm.Get_size() > 1 else None, comm.Get_rank(), comm.Get_size())
    return _WORLD


def gentle_barrier(comm) -> None:
    """Wait for every rank of ``comm`` without spinning (MPI's own barrier busy-waits).

    Ranks that finish early (no work, or not the root) wait here, sleeping, until the root
    has written the results; on an oversubscribed machine a spinning rank would slow the
    others down.
    """
    if comm is None or comm.Get_size() == 1:
        return
    req = comm.Ibarrier()
    while not req.Test():
        time.sleep(_POLL_S)


@dataclass
class Outcome:
    """One item of a sweep, done.

    Attributes:
        index: position of the item in the list.
        item: the item.
        result: what the worker returned (None if it failed).
        error: the message of a caught exception, else None.
        worker: the process (0..workers-1) or MPI rank that computed it.
        wall_time_s: time spent on it.
        resumed: loaded from the resume folder of an earlier run.
    """

    index: int
    item: Any
    result: Any = None
    error: str | None = None
    worker: int = 0
    wall_time_s: float = 0.0
    resumed: bool = False


@dataclass
class Sweep:
    """The outcomes of a sweep (on the root), in item order, and how it was run."""

    outcomes: list[Outcome]
    layout: str
    workers: int
    resumed: int = 0
    wall_time_s: float = 0.0
    failed: list[Outcome] = field(default_factory=list)

    def load_balance(self) -> dict:
        """Busy time and items of each worker (process or rank) in this run (resumed items left out).

        ``efficiency`` is the busy time of all workers over workers x wall time (1: none
        was ever idle); ``imbalance`` the largest busy time over the mean.
        """
        per = {w: {"items": 0, "busy_s": 0.0} for w in range(self.workers)}
        for o in self.outcomes:
            if o.resumed:
                continue
            d = per.setdefault(o.worker, {"items": 0, "busy_s": 0.0})
            d["items"] += 1
            d["busy_s"] += o.wall_time_s
        busy = [d["busy_s"] for d in per.values()]
        total = sum(busy)
        mean = total / len(busy) if busy else 0.0
        return {"workers": {str(w): d for w, d in sorted(per.items())}, "busy_s": total,
                "wall_time_s": self.wall_time_s,
                "efficiency": total / (len(busy) * self.wall_time_s) if busy and self.wall_time_s > 0 else None,
                "imbalance": max(busy) / mean if mean > 0 else None}


def _compute(fn, index, item, cache, catch, worker) -> Outcome:
    t0 = time.perf_counter()
    try:
        res, err = fn(item, cache), None
    except catch as e:     # noqa: B030  (a tuple of exception types, given by the caller)
        res, err = None, str(e) or type(e).__name__
    return Outcome(index, item, res, err, worker, time.perf_counter() - t0)


# ---------------------------------------------------------------------------------------
# resume folder: meta.json (fingerprint) and one pickle per finished item


def _item_file(folder: Path, index: int) -> Path:
    return folder / f"item-{index:06d}.pkl"


def _save(folder: Path | None, o: Outcome) -> None:
    if folder is None:
        return
    from solver.framework.results import write_bytes_atomic
    write_bytes_atomic(_item_file(folder, o.index), pickle.dumps(o))


def _load(folder: Path | None, items: Sequence, fingerprint) -> dict[int, Outcome]:
    """Finished items of an earlier run with the same fingerprint (the folder is reset otherwise)."""
    if folder is None:
        return {}
    from solver.framework.results import write_json
    folder.mkdir(parents=True, exist_ok=True)
    fp = json.loads(json.dumps(fingerprint, default=str))
    meta = folder / "meta.json"
    try:
        same = json.loads(meta.read_text()).get("fingerprint") == fp
    except (OSError, ValueError, AttributeError):
        same = False
    if not same:
        for f in folder.glob("item-*.pkl"):
            f.unlink()
        write_json(meta, {"fingerprint": fp})
        return {}
    done = {}
    for f in sorted(folder.glob("item-*.pkl")):
        try:
            o = pickle.loads(f.read_bytes())
        except Exception:          # noqa: BLE001  (a file cut by a crash: compute the item again)
            continue
        if (isinstance(o, Outcome) and 0 <= o.index < len(items)
                and pickle.dumps(o.item) == pickle.dumps(items[o.index])):
            o.resumed = True
            done[o.index] = o
    return done


# ---------------------------------------------------------------------------------------
# local processes

_CHILD: dict = {}


def _child_init(ids) -> None:
    # Ctrl-C is the parent's to handle: it terminates the pool
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _CHILD["id"] = ids.get()
    _CHILD["cache"] = {}


def _child_call(task) -> Outcome:
    fn, index, item, catch = task
    return _compute(fn, index, item, _CHILD["cache"], catch, _CHILD["id"])


def _bar(total, initial, progress, desc):
    from tqdm import tqdm
    return tqdm(total=total, initial=initial, disable=not progress, desc=desc, unit="item", leave=False)


def run_items(fn: Callable[[Any, dict], Any], items: Sequence, *, workers: int = 1,
              resume_dir: Path | None = None, fingerprint=None, catch: tuple = (),
              progress: bool = False, desc: str = "items", comm=WORLD) -> Sweep | None:
    """Compute ``fn(item, cache)`` for every item, in parallel (see the module docstring).

    Args:
        fn: a picklable function (module level, or a ``functools.partial`` of one).
        items: the items (picklable).
        workers: local processes when not under MPI (1: serial).
        resume_dir: where finished items are kept between interrupted runs.
        fingerprint: JSON-able identity of the sweep (the case's parameters).
        catch: exception types recorded as an item's error instead of stopping the sweep.
        progress: show a progress bar (on the root).
        desc: the progress bar's label.
        comm: the MPI communicator (default: :func:`world`'s; None: this process only).

    Returns:
        the :class:`Sweep` on the root; None on the other MPI ranks.
    """
    items = list(items)
    catch = tuple(catch)
    if comm is WORLD:
        comm = world()[0]
    rank = comm.Get_rank() if comm is not None else 0
    size = comm.Get_size() if comm is not None else 1
    t0 = time.perf_counter()
    done = _load(resume_dir, items, fingerprint) if rank == 0 else {}
    pending = [i for i in range(len(items)) if i not in done]
    if size > 1:
        pending = comm.bcast(pending, root=0)
        layout, nw = f"mpi ({size} ranks)", size
        new = _run_mpi(fn, items, pending, comm, resume_dir, catch, progress, desc, len(done))
        if rank != 0:
            return None
    else:
        nw = max(1, min(workers, len(pending)))
        bar = _bar(len(items), len(done), progress, desc)
        try:
            if nw > 1:
                layout = f"processes ({nw} workers)"
                new = _run_pool(fn, items, pending, nw, resume_dir, catch, bar)
            else:
                layout = "serial"
                cache: dict = {}
                new = []
                for i in pending:
                    o = _compute(fn, i, items[i], cache, catch, 0)
                    _save(resume_dir, o)
                    new.append(o)
                    bar.update(1)
        finally:
            bar.close()
    allout = {**done, **{o.index: o for o in new}}
    outcomes = [allout[i] for i in range(len(items))]
    return Sweep(outcomes, layout, nw, resumed=len(done), wall_time_s=time.perf_counter() - t0,
                 failed=[o for o in outcomes if o.error is not None])


def run_case_items(compute: Callable, items: Sequence, params: dict, ctx, *, workers: int = 1,
                   desc: str = "items") -> Sweep | None:
    """:func:`run_items` for a case: ``compute(item, cache, params=..., petsc_options=...)`` per item.

    The case's parameters ``params`` (JSON-ready) and PETSc options are handed to every item
    and make the sweep's fingerprint; the resume folder and the progress bar are the run
    context's (:class:`solver.framework.registry.RunContext`). A :class:`~solver.errors.SolveError`
    or ``ValueError`` of one item is recorded as its error, and the sweep goes on.
    """
    from solver.errors import SolveError

    return run_items(functools.partial(compute, params=params, petsc_options=ctx.petsc_options), items,
                     workers=workers, resume_dir=ctx.resume_dir,
                     fingerprint={"params": params, "petsc": ctx.petsc_options},
                     catch=(SolveError, ValueError), progress=ctx.progress, desc=desc)


def _run_pool(fn, items, pending, nw, resume_dir, catch, bar) -> list[Outcome]:
    import multiprocessing as mp
    ctx = mp.get_context("spawn")
    ids = ctx.Queue()
    for w in range(nw):
        ids.put(w)
    pool = ctx.Pool(nw, initializer=_child_init, initargs=(ids,))
    new = []
    try:
        for o in pool.imap_unordered(_child_call, [(fn, i, items[i], catch) for i in pending]):
            _save(resume_dir, o)
            new.append(o)
            bar.update(1)
        pool.close()
        pool.join()
    except BaseException:
        _stop_pool(pool)
        raise
    return new


def _stop_pool(pool, wait_s: float = 10.0) -> None:
    """Stop a pool on an interrupt: kill its workers outright, then terminate it, waiting at most ``wait_s``.

    ``Pool.terminate`` (and a ``join`` after it) can wait for ever for a worker that was
    interrupted while it held the pool's result queue (measured: SIGTERM during
    ``phase_diagram --workers 2`` left the parent blocked in a futex, its workers gone).
    Killing the workers first frees the queue; the terminate runs in a daemon thread so that
    the interrupt is never lost to a hung clean-up.
    """
    import threading

    for proc in list(getattr(pool, "_pool", None) or []):
        try:
            proc.kill()
        except (OSError, AttributeError, ValueError):
            pass
    t = threading.Thread(target=pool.terminate, daemon=True)
    t.start()
    t.join(wait_s)


def _run_mpi(fn, items, pending, comm, resume_dir, catch, progress, desc, n_done) -> list[Outcome]:
    """Items handed out one at a time as ranks become free; rank 0 works too.

    Rank 0's dispatcher is a thread: it answers every other rank's request (which brings
    the outcome of that rank's last item) with the next pending item, or with None once none
    is left, while rank 0's main thread computes items from the same queue. This needs MPI's
    ``THREAD_MULTIPLE`` (the main thread's PETSc solves call MPI on their own communicator
    meanwhile); without it the items are dealt round-robin (:func:`_run_mpi_static`). Every
    wait polls and sleeps: a blocking MPI receive would spin a core the computing ranks need.
    """
    from mpi4py import MPI
    if MPI.Query_thread() < MPI.THREAD_MULTIPLE:
        return _run_mpi_static(fn, items, pending, comm, resume_dir, catch, progress, desc, n_done)
    rank, size = comm.Get_rank(), comm.Get_size()
    cache: dict = {}
    if rank != 0:
        last = None
        while True:
            comm.send(last, dest=0, tag=_TAG)
            req = comm.irecv(source=0, tag=_TAG_WORK)
            while True:
                done, i = req.test()
                if done:
                    break
                time.sleep(_POLL_S)
            if i is None:
                return []
            last = _compute(fn, i, items[i], cache, catch, rank)
            _save(resume_dir, last)

    import collections
    import threading

    queue = collections.deque(pending)
    lock = threading.Lock()
    received: list[Outcome] = []
    bar = _bar(len(items), n_done, progress, desc)

    def next_item():
        with lock:
            return queue.popleft() if queue else None

    def dispatch():
        stopped = 0
        st = MPI.Status()
        while stopped < size - 1:
            if not comm.iprobe(source=MPI.ANY_SOURCE, tag=_TAG, status=st):
                time.sleep(_POLL_S)
                continue
            src = st.Get_source()
            o = comm.recv(source=src, tag=_TAG)
            if o is not None:
                received.append(o)
                bar.update(1)
            i = next_item()
            comm.send(i, dest=src, tag=_TAG_WORK)
            stopped += i is None

    th = threading.Thread(target=dispatch, name="run_items-dispatch", daemon=True)
    th.start()
    ours: list[Outcome] = []
    try:
        while (i := next_item()) is not None:
            o = _compute(fn, i, items[i], cache, catch, 0)
            _save(resume_dir, o)
            ours.append(o)
            bar.update(1)
        while th.is_alive():
            th.join(_POLL_S * 5)
    finally:
        bar.close()
    return ours + received


def _run_mpi_static(fn, items, pending, comm, resume_dir, catch, progress, desc, n_done) -> list[Outcome]:
    """Round-robin over the ranks; results sent to rank 0 as they finish."""
    from mpi4py import MPI
    rank, size = comm.Get_rank(), comm.Get_size()
    mine = pending[rank::size]
    cache: dict = {}
    if rank != 0:
        reqs = []
        for i in mine:
            o = _compute(fn, i, items[i], cache, catch, rank)
            _save(resume_dir, o)
            reqs.append(comm.isend(o, dest=0, tag=_TAG))
        # rank 0 receives between its own items: wait without spinning a core meanwhile
        while not MPI.Request.Testall(reqs):
            time.sleep(_POLL_S)
        return []
    expected = len(pending) - len(mine)
    received: list[Outcome] = []
    ours: list[Outcome] = []
    bar = _bar(len(items), n_done, progress, desc)

    def receive(block: bool) -> None:
        while len(received) < expected:
            if comm.iprobe(source=MPI.ANY_SOURCE, tag=_TAG):
                received.append(comm.recv(source=MPI.ANY_SOURCE, tag=_TAG))
                bar.update(1)
            elif block:
                time.sleep(_POLL_S)     # a blocking recv would spin a core the other ranks need
            else:
                return

    try:
        for i in mine:
            o = _compute(fn, i, items[i], cache, catch, 0)
            _save(resume_dir, o)
            ours.append(o)
            bar.update(1)
            receive(block=False)
        receive(block=True)
    finally:
        bar.close()
    return ours + received
