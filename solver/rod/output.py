"""Writing rod solutions for ParaView (VTK and XDMF through meshio) and as CSV profiles."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from solver.framework.results import write_columns


def write_profile(out: Path, prof: dict, name: str = "profile") -> None:
    """``<name>.csv`` with one column per profile entry."""
    write_columns(Path(out) / f"{name}.csv", prof)


def write_thread_fields(out: Path, prof: dict, name: str = "thread") -> list[str]:
    """The centreline as a polyline with point data: ``<name>.vtu`` and ``<name>.xdmf``.

    Point data: radius a, speed U, tension, curvature, moment and angular velocity vectors.
    Returns the file names written.
    """
    import meshio

    pts = np.column_stack([prof["x"], prof["y"], prof["z"]])
    n = len(pts)
    cells = [("line", np.column_stack([np.arange(n - 1), np.arange(1, n)]))]
    data = {k: np.asarray(prof[k]) for k in ("s", "a", "U", "tension", "curvature") if k in prof}
    for vec, comps in (("moment", ("M_x", "M_y", "M_z")), ("force", ("N_x", "N_y", "N_z")),
                       ("omega", ("omega_x", "omega_y", "omega_z"))):
        if all(c in prof for c in comps):
            data[vec] = np.column_stack([prof[c] for c in comps])
    mesh = meshio.Mesh(pts, cells, point_data=data)
    files = []
    mesh.write(Path(out) / f"{name}.vtu")
    # XDMF with inline XML data: no HDF5 (h5py) dependency, one self-contained file.
    mesh.write(Path(out) / f"{name}.xdmf", data_format="XML")
    files += [f"{name}.vtu", f"{name}.xdmf"]
    return files
