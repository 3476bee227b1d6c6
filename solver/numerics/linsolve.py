r"""Direct solvers for the Newton matrices of :class:`~solver.numerics.timestepping.TSIntegrator`.

Both are PETSc preconditioners of type ``python`` (with ``ksp_type preonly`` they are the
solve): PETSc calls ``setUp`` when the operator's state changed (a new Jacobian) and
``apply`` for every Newton update.

* :class:`SparseLU` factorises the **true nonzeros** of the matrix with PETSc's LU. dolfinx
  builds the pattern of a blocked (vector) space from the dofmap, full in the components:
  on the 20-field rod that pattern holds 240k entries at 40 P3 cells, of which 60k are
  nonzero (a component equation involves a few fields). The factorisation of the
  compressed matrix costs half of that of the full pattern (docs/timestepping.md). The
  compressed pattern is the union of the nonzeros seen so far (and the diagonal): when a
  matrix has a nonzero outside it (a Constant switched on a term, a field left zero),
  the pattern is grown and the symbolic factorisation redone, so no entry is ever dropped.
* :class:`CondensedPC` is the block solver of :mod:`solver.numerics.condensed` (static
  condensation of the cell-interior nodes, band LU of the vertex system).

:class:`MatrixReader` reads a sequential AIJ or BAIJ matrix's values without copying them
(PETSc's ``MatSeqAIJGetArrayRead`` / ``MatSeqBAIJGetArray`` through ctypes; BAIJ stores
dense column-major blocks, which dolfinx fills several times faster than AIJ's rows), in
the order of its scalar CSR pattern; where the C functions cannot be reached it falls back
on ``Mat.getValuesCSR`` (a copy).
"""
from __future__ import annotations

import ctypes
import functools
import time

import numpy as np
from petsc4py import PETSc


@functools.lru_cache(maxsize=1)
def _libpetsc():
    """PETSc's C library as loaded by petsc4py (its symbols are the extension's dependencies), or None."""
    try:
        lib = ctypes.CDLL(PETSc.__file__)
        for name in ("MatSeqAIJGetArrayRead", "MatSeqAIJRestoreArrayRead", "MatSeqBAIJGetArray",
                     "MatSeqBAIJRestoreArray"):
            getattr(lib, name).restype = ctypes.c_int
        return lib
    except (OSError, AttributeError):
        return None


def _raw_values(A, get: str, restore: str, n: int):
    """The n values of ``A`` in place (libpetsc's ``get``/``restore`` pair), or None if refused."""
    lib = _libpetsc()
    p = ctypes.POINTER(ctypes.c_double)()
    if getattr(lib, get)(ctypes.c_void_p(A.handle), ctypes.byref(p)) != 0:
        return None
    arr = np.ctypeslib.as_array(p, shape=(n,))
    getattr(lib, restore)(ctypes.c_void_p(A.handle), ctypes.byref(p))
    return arr


def python_pc(ctx, A) -> PETSc.PC:
    """A set-up PETSc PC of type python with the context ``ctx`` (a :class:`SparseLU`, ...) on ``A``."""
    pc = PETSc.PC().create()
    pc.setOperators(A, A)
    pc.setType("python")
    pc.setPythonContext(ctx)
    pc.setUp()
    return pc


class MatrixReader:
    """Fast read access to the values of a sequential AIJ or BAIJ PETSc matrix (module docstring).

    Args:
        A: the matrix (assembled); its pattern must not change afterwards.

    Attributes:
        indptr, indices: the scalar CSR pattern (sorted columns).
        csr_index: position in :meth:`source` of each CSR entry.
    """

    def __init__(self, A):
        self.kind = A.getType()
        self.indptr, self.indices, v = (np.asarray(a) for a in A.getValuesCSR())
        self.nnz = len(self.indices)
        self.n = len(self.indptr) - 1
        self._raw = None
        self.csr_index = np.arange(self.nnz)
        lib = _libpetsc()
        if lib is None or PETSc.ScalarType is not np.float64:
            return
        if self.kind == "seqaij":
            raw = self._raw_aij(A)
            if raw is not None and raw.shape == v.shape and np.array_equal(raw, v):
                self._raw = self._raw_aij
        elif self.kind == "seqbaij":
            bs = A.getBlockSize()
            bi, bj = (np.asarray(a) for a in A.getRowIJ(compressed=True))
            rows = np.repeat(np.arange(self.n), np.diff(self.indptr))
            brow, bcol = rows // bs, self.indices // bs
            # block number of each scalar entry: its block row's blocks are sorted by column
            start = bi[brow]
            kblock = np.empty(self.nnz, dtype=np.int64)
            for I in range(len(bi) - 1):
                lo, hi = self.indptr[I * bs], self.indptr[min((I + 1) * bs, self.n)]
                kblock[lo:hi] = start[lo:hi] + np.searchsorted(bj[bi[I]:bi[I + 1]], bcol[lo:hi])
            index = kblock * bs * bs + (self.indices % bs) * bs + rows % bs     # column-major blocks
            self._nblock_values = len(bj) * bs * bs
            raw = self._raw_baij(A)
            if raw is not None and np.array_equal(raw[index], v):
                self._raw = self._raw_baij
                self.csr_index = index

    def _raw_aij(self, A):
        return _raw_values(A, "MatSeqAIJGetArrayRead", "MatSeqAIJRestoreArrayRead", self.nnz)

    def _raw_baij(self, A):
        return _raw_values(A, "MatSeqBAIJGetArray", "MatSeqBAIJRestoreArray", self._nblock_values)

    @property
    def zero_copy(self) -> bool:
        """Whether the values are read in place (else copied by ``getValuesCSR``)."""
        return self._raw is not None

    def source(self, A) -> np.ndarray:
        """The matrix's values, a view valid until the matrix is next modified.

        Entry k of the CSR pattern is ``source(A)[csr_index[k]]``.
        """
        if self._raw is not None:
            return self._raw(A)
        return np.asarray(A.getValuesCSR()[2])

    def csr_values(self, A) -> np.ndarray:
        """The values in the order of the CSR pattern (a copy)."""
        return self.source(A)[self.csr_index]


class _Timed:
    """Counters of a python PC: factorisations and solves, and their CPU time."""

    def __init__(self):
        self.factorizations = 0
        self.solves = 0
        self.cpu_factor = 0.0
        self.cpu_solve = 0.0
        self.pattern_builds = 0

    def counters(self) -> dict:
        return {"factorizations": self.factorizations, "solves": self.solves, "cpu_factor": self.cpu_factor,
                "cpu_solve": self.cpu_solve, "pattern_builds": self.pattern_builds}


class SparseLU(_Timed):
    """Python PC context: PETSc's LU on the compressed pattern of the operator (module docstring).

    With ``compress=False`` it is PETSc's LU of the operator itself (as ``pc_type lu``),
    with its cost counted.

    Args:
        ordering: PETSc's fill-reducing ordering of the factorisation (``qmd``: quotient
            minimum degree, which eliminates the cell-interior nodes first; PETSc's LU does
            not pivot, so the ordering matters for stability as well as fill).
        solver_type: PETSc's factorisation package (``petsc``, its own).
    """

    def __init__(self, ordering: str = "qmd", solver_type: str = "petsc", compress: bool = True):
        super().__init__()
        self.ordering, self.solver_type, self.compress = ordering, solver_type, compress
        self.reader = None
        self._keep = None          # CSR positions kept, sorted
        self._C = self._ksp = None

    def _build(self, A, src):
        """(Re)build the compressed pattern: the union of the old one, the nonzeros of ``src`` and the diagonal."""
        r = self.reader
        vals = src[r.csr_index]
        keep = vals != 0.0
        rows = np.repeat(np.arange(r.n), np.diff(r.indptr))
        keep |= rows == r.indices
        if self._keep is not None:
            keep[self._keep] = True
        self._keep = np.flatnonzero(keep)
        self._take = r.csr_index[self._keep]
        counts = np.bincount(rows[self._keep], minlength=r.n)
        self._cip = np.concatenate([[0], np.cumsum(counts)]).astype(PETSc.IntType)
        self._cix = r.indices[self._keep].astype(PETSc.IntType)
        self._cv = np.ascontiguousarray(src[self._take], dtype=PETSc.ScalarType)
        self.destroy()
        comm = A.getComm()
        self._C = PETSc.Mat().createAIJWithArrays((r.n, r.n), (self._cip, self._cix, self._cv), comm=comm)
        self._C.assemble()
        self._ksp = self._lu_ksp(self._C)
        self.pattern_builds += 1

    def _lu_ksp(self, M):
        ksp = PETSc.KSP().create(M.getComm())
        ksp.setOperators(M)
        ksp.setType("preonly")
        pc = ksp.getPC()
        pc.setType("lu")
        pc.setFactorSolverType(self.solver_type)
        pc.setFactorOrdering(self.ordering)
        return ksp

    @property
    def nnz(self) -> int:
        """Entries of the compressed pattern."""
        return 0 if self._keep is None else len(self._keep)

    def setUp(self, pc):  # noqa: N802 (petsc4py's name)
        """Factorise the operator's values (PETSc calls it for a new operator state)."""
        t0 = time.process_time()
        _, P = pc.getOperators()
        if not self.compress:                       # PETSc's LU of the operator itself
            if self._ksp is None:
                self._ksp = self._lu_ksp(P)
            self._ksp.getPC().setUp()
            self.factorizations += 1
            self.cpu_factor += time.process_time() - t0
            return
        if self.reader is None:
            self.reader = MatrixReader(P)
        src = self.reader.source(P)
        if self._C is None:
            self._build(P, src)
        else:
            np.take(src, self._take, out=self._cv)
            # a nonzero outside the pattern: grow it (the kept values are a subset of all)
            if int((self._cv != 0.0).sum()) != int((src != 0.0).sum()):
                self._build(P, src)
            else:
                self._C.assemble()           # the values changed in place: a new state, refactorise
        self._ksp.getPC().setUp()
        self.factorizations += 1
        self.cpu_factor += time.process_time() - t0

    def apply(self, pc, x, y):
        """The solve: y = A^-1 x."""
        t0 = time.process_time()
        self._ksp.solve(x, y)
        self.solves += 1
        self.cpu_solve += time.process_time() - t0

    def destroy(self, pc=None):
        """Free the compressed matrix and its solver."""
        if self._ksp is not None:
            self._ksp.destroy()
        if self._C is not None:
            self._C.destroy()
        self._ksp = self._C = None


class CondensedPC(_Timed):
    """Python PC context: the static condensation solver of :mod:`solver.numerics.condensed`.

    Args:
        layout: the dof layout (:meth:`~solver.numerics.condensed.IntervalLayout.from_space`).
    """

    def __init__(self, layout):
        super().__init__()
        self.layout = layout
        self.reader = None
        self.lu = None

    def setUp(self, pc):  # noqa: N802
        """Factorise the operator's values (PETSc calls it for a new operator state)."""
        from solver.numerics.condensed import CondensedLU
        t0 = time.process_time()
        _, P = pc.getOperators()
        if self.reader is None:
            self.reader = MatrixReader(P)
            self.lu = CondensedLU(self.layout, self.reader.indptr, self.reader.indices)
            self.lu.compose(self.reader.csr_index)
        self.lu.factor_source(self.reader.source(P))
        self.factorizations += 1
        self.cpu_factor += time.process_time() - t0

    def apply(self, pc, x, y):
        """The solve: y = A^-1 x."""
        t0 = time.process_time()
        self.lu.solve(x.getArray(readonly=True), out=y.getArray())
        self.solves += 1
        self.cpu_solve += time.process_time() - t0
