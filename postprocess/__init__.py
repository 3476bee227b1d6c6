"""Pictures made from results folders (the solvers never plot).

One entry for the cases: :func:`plot_folder` (``postprocess.plot_folder(out, "steady_coiling",
draw=p.plots)`` at the end of ``run``, after the CSV/JSON files are written); the same from
the shell: ``python -m postprocess FOLDER``. The contract (which files each case's pictures
are made from) is in :mod:`postprocess.folders`; the 3D renders run in a child process
(:mod:`postprocess.render`).
"""
from postprocess.folders import CASES, UnknownFolder, identify, plot_folder

__all__ = ["CASES", "UnknownFolder", "identify", "plot_folder"]
