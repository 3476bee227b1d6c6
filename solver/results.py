"""Results folders written atomically.

A case writes into a temporary sibling folder; only when it finishes is the folder renamed
to its final name, so an interrupted or failed run never leaves a half-written results
folder. Single files are also written through a temporary file and ``os.replace``.
"""
from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import shutil
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np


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


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_json(path: Path, data) -> None:
    """Write ``data`` as indented JSON (numpy scalars and arrays converted)."""
    write_text_atomic(path, json.dumps(_jsonable(data), indent=2) + "\n")


def write_csv(path: Path, columns: Sequence[str], rows: Iterable[Sequence]) -> None:
    """Write a CSV table with a header row."""
    import io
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


class ResultsFolder:
    """Context manager: a temporary folder renamed to ``final`` on success.

    On an exception the temporary folder is removed and ``final`` is left as it was.
    """

    def __init__(self, final: Path):
        self.final = Path(final).resolve()
        self.tmp: Path | None = None

    def __enter__(self) -> Path:
        self.final.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = Path(tempfile.mkdtemp(dir=self.final.parent, prefix=f".{self.final.name}.partial-"))
        return self.tmp

    def __exit__(self, exc_type, exc, tb):
        assert self.tmp is not None
        if exc_type is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            return False
        if self.final.exists():
            old = self.final.with_name(f".{self.final.name}.old-{os.getpid()}")
            os.replace(self.final, old)
            os.replace(self.tmp, self.final)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(self.tmp, self.final)
        os.chmod(self.final, 0o755)
        return False
