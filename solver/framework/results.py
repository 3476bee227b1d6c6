"""Results folders: written atomically, marked, locked, never replacing what they did not write.

A case writes into a temporary sibling folder ``.<name>.partial-<pid>-<random>``; only when
it finishes is that folder renamed to its final name, so an interrupted or failed run never
leaves a half-written results folder. Single files are also written through a temporary
file and ``os.replace``, with the permissions a plain ``open()`` would give (the umask).
A resumable run's ``.<name>.resume`` folder is kept only when the run is interrupted
(``KeyboardInterrupt``); a run that fails removes it, and removes the parent folders of
the output it created.

What may be replaced. A finished results folder holds a small hidden marker,
:data:`MARKER`, naming the case and listing the files the run wrote. A later run of the
same case may replace such a folder (that is what re-running a case means). Anything else
is refused (:func:`check_destination`) unless the caller passes ``overwrite=True``: an
existing folder of other content (including a folder that merely holds other results
folders, or a results folder with files added since), a regular file, a link, or a
results folder of another case. Never replaced, even with ``overwrite``: the working
folder, the project, the home folder, or any folder containing one of them.

Concurrency. A run holds an exclusive ``fcntl`` lock on ``.<name>.lock`` next to the
output from start to end: a second run into the same folder is refused at once, with the
PID of the first. Under the lock, partial and replaced folders left by runs that died
(SIGKILL, power loss) are removed; their owner's PID is part of their name.

MPI. Under ``mpirun`` only rank 0 locks, creates and renames the folder; the other ranks
get a private scratch folder (removed at the end) and learn from rank 0 whether the
folder could be opened.
"""
from __future__ import annotations

import contextlib
import csv
import errno
import fcntl
import io
import json
import math
import os
import re
import shutil
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np

from solver.framework.params import ParameterError

#: The marker file of a finished results folder (JSON: case, files).
MARKER = ".threads-results.json"

#: How many entries of an existing folder are examined before it is refused as too large
#: to be a results folder (a guard against walking a whole disk).
_MAX_ENTRIES = 20000

_ROOT = Path(__file__).resolve().parents[2]


class OutputError(ParameterError):
    """The results folder cannot be used (refused, locked, or not writable).

    Attributes:
        quiet: already reported by another MPI rank (rank 0); print nothing.
    """

    def __init__(self, message: str, quiet: bool = False):
        super().__init__(message)
        self.quiet = quiet


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _readable(path: Path, directory: bool = False) -> None:
    """Give ``path`` the permissions ``open()``/``mkdir()`` would (mkstemp/mkdtemp give 0600/0700)."""
    os.chmod(path, (0o777 if directory else 0o666) & ~_umask())


def _jsonable(o):
    if isinstance(o, (np.floating,)):
        o = float(o)
    if isinstance(o, float) and not math.isfinite(o):
        return None if math.isnan(o) else ("inf" if o > 0 else "-inf")
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.bool_,)):
        return bool(o)
    if isinstance(o, np.ndarray):
        return [_jsonable(v) for v in o.tolist()]
    if isinstance(o, Mapping):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, Path):
        return str(o)
    return o


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        _readable(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder."""
    write_bytes_atomic(path, text.encode())


def write_json(path: Path, data) -> None:
    """Write ``data`` as indented JSON (numpy scalars and arrays converted)."""
    write_text_atomic(path, json.dumps(_jsonable(data), indent=2) + "\n")


def write_csv(path: Path, columns: Sequence[str], rows: Iterable[Sequence]) -> None:
    """Write a CSV table with a header row."""
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(columns)
    for r in rows:
        w.writerow([f"{v:.12g}" if isinstance(v, (float, np.floating)) else v for v in r])
    write_text_atomic(path, buf.getvalue())


def write_columns(path: Path, data: Mapping[str, np.ndarray]) -> None:
    """Write equal-length 1D arrays as CSV columns."""
    cols = list(data)
    arrs = [np.asarray(data[c]) for c in cols]
    write_csv(path, cols, zip(*arrs))


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """Read a CSV written by :func:`write_csv` into float columns (non-numbers kept as str)."""
    with open(path) as fh:
        r = csv.reader(fh)
        header = next(r)
        rows = list(r)
    out = {}
    for j, c in enumerate(header):
        col = [row[j] for row in rows]
        try:
            out[c] = np.array([float(v) for v in col])
        except ValueError:
            out[c] = np.array(col, dtype=object)
    return out


# ---------------------------------------------------------------------------------------
# what --out may point at


def _protected() -> list[Path]:
    """Folders that are never replaced, nor any folder containing one of them."""
    out = [Path.cwd().resolve(), _ROOT, Path.home().resolve()]
    # the project's own source folders (packages, tests, docs, git, venv)
    with contextlib.suppress(OSError):
        for e in os.scandir(_ROOT):
            if e.is_dir(follow_symlinks=False) and (
                    e.name in (".git", ".venv", "docs", "tests", "bench")
                    or os.path.exists(os.path.join(e.path, "__init__.py"))):
                out.append(Path(e.path))
    return out


def read_marker(folder: Path) -> dict | None:
    """The marker of a results folder (``{"case": ..., "files": [...]}``), or None."""
    try:
        m = json.loads((Path(folder) / MARKER).read_text())
    except (OSError, ValueError):
        return None
    return m if isinstance(m, dict) and isinstance(m.get("case"), str) else None


def _entries(folder: Path) -> list[str]:
    """Relative paths of everything under ``folder`` (folders end with '/'), bounded."""
    out = []
    for dirpath, dirnames, filenames in os.walk(folder):
        rel = os.path.relpath(dirpath, folder)
        pre = "" if rel == "." else rel + "/"
        out += [pre + d + "/" for d in dirnames] + [pre + f for f in filenames]
        if len(out) > _MAX_ENTRIES:
            break
    return out


def check_destination(out, case: str, overwrite: bool = False) -> Path:
    """Decide whether a run of ``case`` may write its results folder at ``out``.

    Returns:
        the absolute path of the results folder (links are not followed).

    Raises:
        OutputError: ``out`` is empty, protected, or holds something that is not a results
            folder of ``case`` (unless ``overwrite``); one line naming ``--out``.
    """
    text = str(out)
    if not text.strip():
        raise OutputError("--out is empty: give the results folder, e.g. --out out/run1")
    path = Path(os.path.abspath(text))
    real = path.resolve()
    for prot in _protected():
        if real == prot or real in prot.parents:
            what = "the working folder" if prot == Path.cwd().resolve() else str(prot)
            raise OutputError(f"--out {text} would replace {'' if real == prot else 'a folder containing '}"
                              f"{what}; refused even with --overwrite")
    if not os.path.lexists(path):
        return path
    hint = "choose another --out, or pass --overwrite to replace it"
    if path.is_symlink() or not path.is_dir():
        if overwrite:
            return path
        kind = "a link" if path.is_symlink() else "a file"
        raise OutputError(f"--out {text} is {kind}, not a results folder of {case}; {hint}")
    entries = _entries(path)
    if not entries:
        return path
    if overwrite:
        return path
    marker = read_marker(path)
    if marker is None:
        shown = sorted(entries)[0].rstrip("/")
        raise OutputError(f"--out {text} exists and is not a results folder (it holds {shown!r}"
                          f"{f' and {len(entries) - 1} more' if len(entries) > 1 else ''}); {hint}")
    if marker["case"] != case:
        raise OutputError(f"--out {text} holds results of case {marker['case']}, not {case}; {hint}")
    extra = sorted(set(entries) - set(marker.get("files", [])) - {MARKER})
    if extra:
        raise OutputError(f"--out {text} is a results folder of {case} but holds {extra[0].rstrip('/')!r}, "
                          f"which no run wrote; {hint}")
    return path


# ---------------------------------------------------------------------------------------
# the lock and the leftovers of dead runs


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    # a killed process whose parent has not reaped it yet is a zombie: dead for our purpose
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return True
    return state not in ("Z", "X")


class _Lock:
    """An exclusive, non-blocking ``fcntl`` lock on a file holding the owner's PID."""

    def __init__(self, path: Path, label: str):
        self.path = path
        self.label = label
        self.fd: int | None = None

    def acquire(self) -> None:
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as e:
                os.close(fd)
                if e.errno not in (errno.EAGAIN, errno.EACCES):
                    raise
                raise OutputError(f"--out {self.label} is in use by another run "
                                  f"(PID {self._owner()}); wait for it to finish or choose another --out") from None
            # the previous holder may have removed the file between our open and lock
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self.fd = fd

    def _owner(self) -> str:
        try:
            return self.path.read_text().strip() or "unknown"
        except OSError:
            return "unknown"

    def release(self) -> None:
        if self.fd is None:
            return
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)
        os.close(self.fd)
        self.fd = None


def remove_stale(final: Path) -> list[Path]:
    """Remove the partial and replaced folders of ``final`` whose owning process is dead.

    Only names of the form ``.<name>.partial-<pid>-*`` and ``.<name>.old-<pid>-*`` are
    considered; the caller holds the lock of ``final``.

    Returns:
        the paths removed.
    """
    pat = re.compile(r"^\." + re.escape(final.name) + r"\.(partial|old)-(\d+)-")
    removed = []
    with contextlib.suppress(FileNotFoundError):
        for e in os.scandir(final.parent):
            m = pat.match(e.name)
            if m and not _pid_alive(int(m.group(2))):
                p = Path(e.path)
                if p.is_dir() and not p.is_symlink():
                    shutil.rmtree(p, ignore_errors=True)
                else:
                    with contextlib.suppress(FileNotFoundError):
                        p.unlink()
                removed.append(p)
    return removed


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()


class ResultsFolder:
    """Context manager: a temporary folder renamed to ``final`` on success.

    On an exception the temporary folder is removed and ``final`` is left as it was. See
    the module docstring for what ``final`` may be, the lock and the MPI behaviour.

    Args:
        final: the results folder.
        case: the name of the case (recorded in the marker; decides what may be replaced).
        overwrite: replace whatever ``final`` is (never a protected folder).
        resumable: keep a ``.<name>.resume`` folder next to ``final`` for an interrupted
            run to continue from; see :attr:`resume_dir`. It is removed when the run
            succeeds and when it fails (any exception but ``KeyboardInterrupt``, which
            SIGINT and the runner's SIGTERM handler raise): only an interrupted run keeps it.
        comm: an MPI communicator; only its rank 0 touches ``final``.

    The parent folders of ``final`` that do not exist are created on entry; those this run
    created are removed again (when empty) if it does not succeed, so a failed run leaves
    the file system as it found it. An interrupted resumable run keeps them: they hold its
    resume folder.
    """

    def __init__(self, final: Path, case: str = "unnamed", *, overwrite: bool = False,
                 resumable: bool = False, comm=None):
        self.given = str(final)
        # an empty or protected name is refused on entry (check_destination)
        self.final = Path(os.path.abspath(self.given or "."))
        self.case = case
        self.overwrite = overwrite
        self.comm = comm
        self.root = comm is None or comm.Get_rank() == 0
        self.resume_dir: Path | None = self._sibling("resume") if resumable else None
        self.tmp: Path | None = None
        self._lock = _Lock(self._sibling("lock"), self.given)
        #: the parent folders of ``final`` this run created, outermost first
        self._made: list[Path] = []

    def _cannot(self, e: OSError) -> OutputError:
        why = e.strerror or str(e)
        for up in self.final.parents:
            if os.path.lexists(up):
                if not up.is_dir():
                    why = f"{up} is a file, not a folder"
                break
        return OutputError(f"--out {self.given}: cannot write there ({why})")

    def _sibling(self, what: str) -> Path:
        return self.final.parent / f".{self.final.name}.{what}"

    def _make_parents(self) -> None:
        """Create the missing parent folders of ``final``, remembering the ones this run made."""
        missing = []
        for up in self.final.parents:
            if os.path.lexists(up):
                break
            missing.append(up)
        for up in reversed(missing):
            try:
                os.mkdir(up)
            except FileExistsError:     # made meanwhile by someone else: not ours to remove
                continue
            self._made.append(up)

    def _remove_parents(self) -> None:
        """Remove the parent folders this run created, innermost first, as long as they are empty."""
        for up in reversed(self._made):
            try:
                os.rmdir(up)
            except OSError:             # not empty (a kept resume folder, another run's files): keep it
                break
        self._made = []

    def _open(self) -> Path:
        check_destination(self.given, self.case, self.overwrite)
        try:
            self._make_parents()
            self._lock.acquire()
        except OSError as e:
            self._remove_parents()
            raise self._cannot(e) from None
        except BaseException:
            self._remove_parents()
            raise
        try:
            # again under the lock: another run may have written it meanwhile
            check_destination(self.given, self.case, self.overwrite)
            remove_stale(self.final)
            tmp = Path(tempfile.mkdtemp(dir=self.final.parent, prefix=f".{self.final.name}.partial-{os.getpid()}-"))
            if self.resume_dir is not None:
                self.resume_dir.mkdir(exist_ok=True)
        except OSError as e:
            self._lock.release()
            self._remove_parents()
            raise self._cannot(e) from None
        except BaseException:
            self._lock.release()
            self._remove_parents()
            raise
        return tmp

    def __enter__(self) -> Path:
        if self.root:
            err = None
            try:
                self.tmp = self._open()
            except OutputError as e:
                err = e
            if self.comm is not None and self.comm.Get_size() > 1:
                self.comm.bcast(None if err is None else str(err), root=0)
            if err is not None:
                raise err
        else:
            msg = self.comm.bcast(None, root=0)
            if msg is not None:
                raise OutputError(msg, quiet=True)
            self.tmp = Path(tempfile.mkdtemp(prefix=f"threads-rank{self.comm.Get_rank()}-"))
        return self.tmp

    def _finish(self) -> None:
        files = sorted(_entries(self.tmp))
        write_json(self.tmp / MARKER, {"case": self.case, "files": files})
        _readable(self.tmp, directory=True)
        try:
            check_destination(self.given, self.case, self.overwrite)
        except OutputError as e:
            kept = self.final.parent / f"{self.final.name}.kept-{os.getpid()}"
            os.replace(self.tmp, kept)
            raise OutputError(f"{e} (it changed during the run; the results are kept in {kept})") from None
        if os.path.lexists(self.final):
            old = Path(tempfile.mkdtemp(dir=self.final.parent, prefix=f".{self.final.name}.old-{os.getpid()}-"))
            os.rmdir(old)
            os.replace(self.final, old)
            os.replace(self.tmp, self.final)
            _remove(old)
        else:
            os.replace(self.tmp, self.final)
        if self.resume_dir is not None:
            shutil.rmtree(self.resume_dir, ignore_errors=True)

    def __exit__(self, exc_type, exc, tb):
        assert self.tmp is not None
        if not self.root:
            shutil.rmtree(self.tmp, ignore_errors=True)
            return False
        done = False
        interrupted = exc_type is not None and issubclass(exc_type, KeyboardInterrupt)
        try:
            if exc_type is not None:
                shutil.rmtree(self.tmp, ignore_errors=True)
                return False
            try:
                self._finish()
            except BaseException as e:
                shutil.rmtree(self.tmp, ignore_errors=True)     # nothing if it was renamed into place
                interrupted = isinstance(e, KeyboardInterrupt)
                if isinstance(e, OSError):
                    raise self._cannot(e) from None
                raise
            done = True
        finally:
            if not done and not interrupted and self.resume_dir is not None:
                # a failed run cannot be resumed into success: nothing of it is left behind
                shutil.rmtree(self.resume_dir, ignore_errors=True)
            self._lock.release()
            if not done:
                self._remove_parents()
        return False
