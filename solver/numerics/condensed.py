r"""A direct solver for the Jacobians of Lagrange systems on an interval mesh: static condensation.

The unknowns of a vector :math:`P_k` Lagrange space on a 1D mesh are nodes of ``bs``
components each: the cell ends (vertices) and :math:`k-1` interior nodes per cell. A form
integrated cell by cell (plus point terms at the mesh ends) couples an interior node only
with the nodes of its cell, and a vertex with the nodes of its two cells, so the Jacobian,
with the nodes in :math:`\sigma` order, is

* per cell :math:`c`: the interior block :math:`K_{ii}^c` (:math:`n_i = (k-1)\,bs` square),
  its coupling to the cell's two vertices :math:`K_{ib}^c` (:math:`n_i\times 2bs`) and the
  vertices' rows on the interior :math:`K_{bi}^c` (:math:`2bs\times n_i`);
* the vertices among themselves, block tridiagonal (``bs`` blocks).

**Factorisation.** The interior unknowns are eliminated cell by cell (static condensation,
all cells at once with numpy's batched LAPACK): :math:`X^c = (K_{ii}^c)^{-1}K_{ib}^c`, and
the vertex system :math:`S = K_{vv} - \sum_c K_{bi}^c X^c` is again block tridiagonal, of
:math:`(N+1)\,bs` unknowns; it is factorised as a band matrix (``kl = ku = 2 bs - 1``) by
LAPACK's ``dgbtrf``, with partial pivoting. The Dirichlet rows (identity rows and zero
columns, as dolfinx assembles them) and the point conditions at the last vertex are rows of
the vertex blocks: the banded LU with pivoting takes them as they are. The interior blocks
are factorised with partial pivoting too (LAPACK ``getrf`` inside ``numpy.linalg.inv``); an
interior block that is singular is reported (:class:`SingularBlock`), so the caller can fall
back on a general sparse LU.

**Solve.** :math:`y_i = (K_{ii})^{-1} r_i`, :math:`r_v \leftarrow r_v - K_{bi}y_i`,
:math:`x_v = S^{-1}r_v` (``dgbtrs``), :math:`x_i = y_i - X x_v`.

The layout (which dofs are which node's, in which cell) is taken from the dolfinx function
space (:meth:`IntervalLayout.from_space`); the matrix pattern is checked once against it
(a nonzero outside the cell structure, e.g. a global unknown coupled to every node, is
refused with ``ValueError``). The values are read from PETSc's CSR arrays through a gather
computed once.

Cost at 40 P3 cells, 20 components (2,420 unknowns; see docs/timestepping.md): the
flops of the dense blocks (about 12 M) against PETSc's sparse LU on dolfinx's pattern
(which is full in the components), with the LAPACK kernels on small dense blocks.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class SingularBlock(np.linalg.LinAlgError):
    """An interior block (or the condensed vertex system) is singular."""


@dataclass
class IntervalLayout:
    """Where the dofs of a blocked Lagrange space on an interval mesh sit.

    Attributes:
        bs: components per node (dofs of node ``p``: ``p*bs .. p*bs + bs - 1``).
        vertices: the vertex nodes in sigma order, ``N + 1``.
        interior: the interior nodes of each cell in sigma order, shape ``(N, k - 1)``.
    """

    bs: int
    vertices: np.ndarray
    interior: np.ndarray

    @property
    def n_cells(self) -> int:
        """Number of cells N."""
        return len(self.vertices) - 1

    @property
    def n(self) -> int:
        """Number of dofs."""
        return (len(self.vertices) + self.interior.size) * self.bs

    @classmethod
    def from_coordinates(cls, coords: np.ndarray, vertex_coords: np.ndarray, bs: int) -> IntervalLayout:
        """From the node coordinates (one per node) and the mesh vertices' coordinates.

        Every cell must hold the same number of interior nodes.
        """
        coords = np.asarray(coords, dtype=float)
        order = np.argsort(coords, kind="stable")
        xs = coords[order]
        vx = np.sort(np.asarray(vertex_coords, dtype=float))
        tol = 1e-12 * max(1.0, float(np.ptp(vx)))
        is_vertex = np.min(np.abs(xs[:, None] - vx[None, :]), axis=1) <= tol
        if is_vertex.sum() != len(vx) or not is_vertex[0] or not is_vertex[-1]:
            raise ValueError("the nodes do not match the mesh vertices")
        vpos = np.flatnonzero(is_vertex)
        gaps = np.diff(vpos) - 1
        if len(set(gaps.tolist())) != 1:
            raise ValueError("cells with different numbers of interior nodes")
        k1 = int(gaps[0])
        interior = np.array([order[vpos[c] + 1: vpos[c] + 1 + k1] for c in range(len(vpos) - 1)],
                            dtype=np.int64).reshape(len(vpos) - 1, k1)
        return cls(bs=int(bs), vertices=order[vpos].astype(np.int64), interior=interior)

    @classmethod
    def from_space(cls, V) -> IntervalLayout:
        """The layout of a dolfinx (blocked, scalar-per-component) Lagrange space on an interval mesh."""
        msh = V.mesh
        if msh.topology.dim != 1:
            raise ValueError("the condensed solver is for interval meshes")
        coords = V.tabulate_dof_coordinates()[:, 0]
        return cls.from_coordinates(coords, msh.geometry.x[:, 0], V.dofmap.index_map_bs)


def _band_index(nv: int, kl: int, ku: int, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Flat positions in LAPACK's band storage (``ab[kl + ku + i - j, j]``, ``2kl + ku + 1`` rows)."""
    return (kl + ku + rows - cols) * nv + cols


class CondensedLU:
    """Static condensation of the interior nodes and a band LU of the vertex system (module docstring).

    Args:
        layout: where the dofs are (:class:`IntervalLayout`).
        indptr, indices: the CSR pattern of the matrices that :meth:`factor` will get.
    """

    def __init__(self, layout: IntervalLayout, indptr: np.ndarray, indices: np.ndarray):
        from scipy.linalg import lapack

        self.layout = lay = layout
        bs, N = lay.bs, lay.n_cells
        k1 = lay.interior.shape[1]
        self.bs, self.N, self.ni = bs, N, k1 * bs
        n = lay.n
        indptr = np.asarray(indptr, dtype=np.int64)
        indices = np.asarray(indices, dtype=np.int64)
        if len(indptr) != n + 1:
            raise ValueError(f"matrix of {len(indptr) - 1} rows for a layout of {n} dofs")
        self.nnz = int(indptr[-1])
        self._pattern = (indptr.copy(), indices.copy())
        comp = np.arange(bs)
        # dof numbers: interior of each cell (N, ni), the two vertices of each cell (N, 2bs), all vertices (N+1, bs)
        I = (lay.interior[:, :, None] * bs + comp).reshape(N, self.ni)
        Vd = lay.vertices[:, None] * bs + comp                             # (N+1, bs)
        B = np.concatenate([Vd[:-1], Vd[1:]], axis=1)                       # (N, 2bs)
        self._I, self._Vd = I, Vd

        # position of (row, col) in the CSR data (nnz, a zero slot, when absent), found by searching
        # the sorted keys row * n + col; each nonzero must be found exactly once
        row_of = np.repeat(np.arange(n, dtype=np.int64), np.diff(indptr))
        keys = row_of * n + indices
        csr_pos = np.argsort(keys, kind="stable")
        keys = keys[csr_pos]
        csr_pos = np.append(csr_pos, self.nnz)
        covered = np.zeros(self.nnz + 1, dtype=np.int64)

        def where(rows, cols):
            rows, cols = np.broadcast_arrays(rows, cols)
            key = (rows * n + cols).ravel()
            p = np.searchsorted(keys, key)
            pc = np.minimum(p, len(keys) - 1)
            p = np.where((p < len(keys)) & (keys[pc] == key), p, len(keys))
            pos = csr_pos[p]
            np.add.at(covered, pos, 1)
            return pos.reshape(rows.shape)

        g_ii = where(I[:, :, None], I[:, None, :])                          # (N, ni, ni)
        g_ib = where(I[:, :, None], B[:, None, :])                          # (N, ni, 2bs)
        g_bi = where(B[:, :, None], I[:, None, :])                          # (N, 2bs, ni)
        g_d = where(Vd[:, :, None], Vd[:, None, :])                         # (N+1, bs, bs)
        g_u = where(Vd[:-1, :, None], Vd[1:, None, :])                      # (N, bs, bs)
        g_l = where(Vd[1:, :, None], Vd[:-1, None, :])                      # (N, bs, bs)
        if np.any(covered[:self.nnz] != 1):
            raise ValueError(f"{int(np.sum(covered[:self.nnz] == 0))} nonzeros of the matrix are outside the "
                             "cell structure of the layout (a coupling beyond a cell's nodes)")
        self._gather = np.concatenate([g.ravel() for g in (g_ii, g_ib, g_bi, g_d, g_u, g_l)])
        sizes = [N * self.ni * self.ni, N * self.ni * 2 * bs, N * 2 * bs * self.ni, (N + 1) * bs * bs,
                 N * bs * bs, N * bs * bs]
        self._splits = np.cumsum(sizes)[:-1]

        # the vertex system in band storage: vertex v's dofs are v*bs .. v*bs + bs - 1
        nv = (N + 1) * bs
        self.nv = nv
        self.kl = self.ku = 2 * bs - 1
        vloc = np.arange(N + 1)[:, None] * bs + comp                        # (N+1, bs)
        bd = _band_index(nv, self.kl, self.ku, vloc[:, :, None], vloc[:, None, :])
        bu = _band_index(nv, self.kl, self.ku, vloc[:-1, :, None], vloc[1:, None, :])
        bl = _band_index(nv, self.kl, self.ku, vloc[1:, :, None], vloc[:-1, None, :])
        self._band = np.concatenate([bd.ravel(), bu.ravel(), bl.ravel()])
        self._ab_shape = (2 * self.kl + self.ku + 1, nv)
        self._gbtrf, self._gbtrs = lapack.dgbtrf, lapack.dgbtrs
        self._factored = False

    @classmethod
    def from_petsc(cls, layout: IntervalLayout, A) -> CondensedLU:
        """For the pattern of the PETSc (sequential AIJ) matrix ``A``."""
        indptr, indices, _ = A.getValuesCSR()
        return cls(layout, indptr, indices)

    def same_pattern(self, indptr, indices) -> bool:
        """Whether a CSR pattern is the one this solver was built for."""
        ip, ix = self._pattern
        return len(indptr) == len(ip) and len(indices) == len(ix) and np.array_equal(indptr, ip) \
            and np.array_equal(indices, ix)

    def compose(self, csr_index: np.ndarray) -> None:
        """Read the values from another array from now on (:meth:`factor_source`).

        CSR entry k is its element ``csr_index[k]`` (e.g. a BAIJ matrix's blocks,
        :class:`~solver.numerics.linsolve.MatrixReader`).
        """
        csr_index = np.asarray(csr_index, dtype=np.int64)
        self._source_len = int(csr_index.max()) + 1 if len(csr_index) else 0
        ext = np.append(csr_index, self._source_len)
        self._source_gather = ext[self._gather]

    # -- factor and solve ------------------------------------------------------------------------
    def factor(self, data: np.ndarray) -> None:
        """Factorise the matrix with CSR values ``data`` (in the pattern given at construction).

        Raises:
            SingularBlock: an interior block or the vertex system is singular.
        """
        self._factor(data, self._gather)

    def factor_source(self, src: np.ndarray) -> None:
        """Factorise the matrix whose values are ``src`` in the order given to :meth:`compose`."""
        self._factor(src[:self._source_len], self._source_gather)

    def _factor(self, data: np.ndarray, gather: np.ndarray) -> None:
        N, ni, bs = self.N, self.ni, self.bs
        ext = np.empty(len(data) + 1)
        ext[:-1] = data
        ext[-1] = 0.0
        g = ext[gather]
        kii, kib, kbi, D, U, L = np.split(g, self._splits)
        kii = kii.reshape(N, ni, ni)
        kib = kib.reshape(N, ni, 2 * bs)
        kbi = kbi.reshape(N, 2 * bs, ni)
        D = D.reshape(N + 1, bs, bs)
        U = U.reshape(N, bs, bs)
        L = L.reshape(N, bs, bs)
        try:
            kinv = np.linalg.inv(kii)
        except np.linalg.LinAlgError:
            raise SingularBlock("a cell's interior block is singular") from None
        X = kinv @ kib                                                      # (N, ni, 2bs)
        S = kbi @ X                                                         # (N, 2bs, 2bs)
        D[:-1] -= S[:, :bs, :bs]
        D[1:] -= S[:, bs:, bs:]
        U -= S[:, :bs, bs:]
        L -= S[:, bs:, :bs]
        ab = np.zeros(self._ab_shape)
        ab.flat[self._band] = np.concatenate([D.ravel(), U.ravel(), L.ravel()])
        lu, piv, info = self._gbtrf(ab, self.kl, self.ku, overwrite_ab=1)
        if info != 0:
            raise SingularBlock(f"the condensed vertex system is singular (dgbtrf info {info})")
        self._kinv, self._X, self._kbi, self._lu, self._piv = kinv, X, kbi, lu, piv
        self._factored = True

    def solve(self, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """The solution x of A x = b (b and x are dof vectors)."""
        if not self._factored:
            raise RuntimeError("factor() first")
        bs = self.bs
        b = np.asarray(b)
        rI = b[self._I]                                                     # (N, ni)
        rv = b[self._Vd].copy()                                             # (N+1, bs)
        yI = np.einsum("cij,cj->ci", self._kinv, rI)
        w = np.einsum("cij,cj->ci", self._kbi, yI)                          # (N, 2bs)
        rv[:-1] -= w[:, :bs]
        rv[1:] -= w[:, bs:]
        xv, info = self._gbtrs(self._lu, self.kl, self.ku, rv.ravel(), self._piv)
        if info != 0:
            raise RuntimeError(f"dgbtrs info {info}")
        xv = xv.reshape(-1, bs)
        xpair = np.concatenate([xv[:-1], xv[1:]], axis=1)                   # (N, 2bs)
        xI = yI - np.einsum("cij,cj->ci", self._X, xpair)
        x = np.empty_like(b, dtype=float) if out is None else out
        x[self._I] = xI
        x[self._Vd] = xv
        return x
