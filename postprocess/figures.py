"""What every matplotlib picture of the project shares: units, reading a folder, saving.

The pictures are drawn with the Agg backend (no display needed; it cannot fail for lack of
an OpenGL library, unlike the 3D renders of :mod:`postprocess.render`).
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path

#: Unit of lengths, speeds, frequencies and times (physics notes, section 1).
LEN = "(nu^2/g)^(1/3)"
SPEED = "(nu g)^(1/3)"
FREQ = "(g^2/nu)^(1/3)"
TIME = "(nu/g^2)^(1/3)"


def round_125(x: float, up: bool = True) -> float:
    """The nearest number 1, 2 or 5 times a power of ten at or above ``x`` (or at or below it)."""
    p = 10.0 ** math.floor(math.log10(x))
    steps = [m * p for m in (0.5, 1.0, 2.0, 5.0, 10.0)]
    return min(v for v in steps if v >= x) if up else max(v for v in steps if v <= x)


def pyplot():
    """matplotlib.pyplot on the Agg backend."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def summary(folder: Path) -> dict:
    """The folder's summary.json."""
    return json.loads((Path(folder) / "summary.json").read_text())


def load(folder: Path, *tables: str):
    """The folder (as a Path), its summary.json, then each CSV table named (paths in the folder)."""
    from solver.framework.results import read_csv
    folder = Path(folder)
    return (folder, summary(folder), *(read_csv(folder / t) for t in tables))


def thread_inputs(summ: dict) -> dict:
    """Dimensionless H, a0, U0 of a rod result (SI inputs are converted in ``params.dimensionless``)."""
    prm = summ.get("params", {})
    th = {**{k: prm.get(k) for k in ("H", "a0", "U0")}, **prm.get("dimensionless", {})}
    return {k: float("nan") if v is None else v for k, v in th.items()}


def axes_style(ax, xlabel: str, ylabel: str | None = None, legend: bool = False, title: str | None = None):
    """Labels, a light grid, and the legend when asked."""
    ax.set_xlabel(xlabel)
    if ylabel is not None:
        ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    if legend:
        ax.legend(fontsize=8)
    if title is not None:
        ax.set_title(title, fontsize=9)


def save(fig, path: Path, suptitle: str | None = None, dpi: int = 120, tight: bool = True) -> Path:
    """Lay out, write ``path`` through a temporary file (never a half-written PNG), close.

    ``tight`` False keeps the caller's placement of the axes.
    """
    plt = pyplot()
    path = Path(path)
    if suptitle:
        fig.suptitle(suptitle, fontsize=9)
    if tight:
        fig.tight_layout()
    try:
        return write_atomically(path, lambda tmp: fig.savefig(tmp, dpi=dpi))
    finally:
        plt.close(fig)


def write_atomically(path: Path, write) -> Path:
    """``write(tmp)`` to a temporary file beside ``path``, then renamed onto it (never a half-written file)."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path
