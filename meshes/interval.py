r"""Interval meshes of the unit arc-length coordinate :math:`\sigma = s/L \in [0, 1]`.

The contact end :math:`\sigma = 1` carries the bending boundary layer (the heel), thin when
the nozzle is small, so nodes are graded toward it. The node density is

.. math:: \rho(\sigma) = 1 + \beta\, e^{-(1-\sigma)/\delta} + \beta_0\, e^{-\sigma/\delta_0},

(``beta`` = how many times denser the mesh is at the contact than far from it, ``delta`` =
width of the refined zone as a fraction of the length; ``beta0``, ``delta0`` the same at the
nozzle, where the thread accelerates many-fold over a short length); nodes equidistribute
:math:`\int \rho\,d\sigma`. ``beta = beta0 = 0`` gives a uniform mesh.
"""
from __future__ import annotations

import numpy as np


def graded_nodes(n_cells: int, beta: float = 0.0, delta: float = 0.1, beta0: float = 0.0,
                 delta0: float = 0.1) -> np.ndarray:
    """Nodes 0 = sigma_0 < ... < sigma_n = 1 graded toward the contact (and the nozzle).

    Args:
        n_cells: number of cells (>= 1).
        beta: refinement factor at the contact sigma = 1 (>= 0; 0 = none).
        delta: width of the refined zone there, fraction of the length (> 0).
        beta0: refinement factor at the nozzle sigma = 0 (>= 0; 0 = none).
        delta0: width of the refined zone at the nozzle (> 0).
    """
    if n_cells < 1:
        raise ValueError(f"n_cells must be >= 1, got {n_cells}")
    if beta < 0 or delta <= 0 or beta0 < 0 or delta0 <= 0:
        raise ValueError(f"need beta, beta0 >= 0 and delta, delta0 > 0, got {beta}, {delta}, {beta0}, {delta0}")
    t = np.linspace(0.0, 1.0, n_cells + 1)
    if beta == 0.0 and beta0 == 0.0:
        return t

    def cum(s):
        return (s + beta * delta * (np.exp(-(1.0 - s) / delta) - np.exp(-1.0 / delta))
                + beta0 * delta0 * (1.0 - np.exp(-s / delta0)))

    total = cum(1.0)
    target = t * total
    # cum is increasing and convex: Newton from the uniform guess, safeguarded by bisection.
    lo, hi = np.zeros_like(t), np.ones_like(t)
    s = t.copy()
    for _ in range(60):
        f = cum(s) - target
        lo = np.where(f < 0, s, lo)
        hi = np.where(f > 0, s, hi)
        step = f / (1.0 + beta * np.exp(-(1.0 - s) / delta) + beta0 * np.exp(-s / delta0))
        s_new = s - step
        bad = (s_new <= lo) | (s_new >= hi)
        s = np.where(bad, 0.5 * (lo + hi), s_new)
        if np.max(np.abs(f)) < 1e-15:
            break
    s[0], s[-1] = 0.0, 1.0
    return s


def interval_mesh(nodes: np.ndarray, comm=None):
    """A dolfinx interval mesh with the given node coordinates (serial, one per process).

    Each rod solve is small, so every process owns a whole mesh on ``MPI.COMM_SELF`` (sweeps
    distribute parameters over ranks instead of cells).
    """
    import ufl
    from dolfinx import mesh as dmesh
    from mpi4py import MPI

    from solver.numerics.fem_compat import element

    comm = MPI.COMM_SELF if comm is None else comm
    nodes = np.asarray(nodes, dtype=np.float64)
    cells = np.stack([np.arange(len(nodes) - 1), np.arange(1, len(nodes))], axis=1).astype(np.int64)
    domain = ufl.Mesh(element("Lagrange", "interval", 1, shape=(1,)))
    return dmesh.create_mesh(comm, cells, nodes.reshape(-1, 1), domain)
