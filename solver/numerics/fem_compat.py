"""What differs between the dolfinx versions this project runs on, in one place.

Supported and tested: dolfinx 0.5.2 (Debian 12, UFL 2022.2, PETSc 3.18) and dolfinx 0.9.0
(Debian 13, basix/FFCx 0.9, UFL 2024.2, PETSc 3.22). The rest of the code is written against
the current API (the names below are dolfinx 0.9's); on an older dolfinx this module maps
them onto the old one. Everything not listed here (``fem.form``, ``fem.Function``,
``fem.Constant``, ``fem.dirichletbc``, ``fem.locate_dofs_topological``, ``mesh.create_mesh``,
``mesh.meshtags``, ``mesh.locate_entities_boundary``, ``fem.assemble_scalar``,
``Function.x.array``, SLEPc) is spelled the same in both and is used directly.

========================================  ===================================  ============================
here (dolfinx 0.9 name)                   dolfinx 0.9                          dolfinx 0.5
========================================  ===================================  ============================
``element(family, cell, k, shape)``       ``basix.ufl.element``                ``ufl.FiniteElement`` /
                                                                               ``VectorElement`` /
                                                                               ``TensorElement``
``functionspace(mesh, element)``          ``fem.functionspace``                ``fem.FunctionSpace``
``petsc_vec(u)``                          ``u.x.petsc_vec``                    ``u.vector``
``petsc.apply_lifting(..., alpha=)``      ``fem.petsc.apply_lifting``          ``scale=`` instead of ``alpha=``
``petsc.set_bc(b, bcs, x0, alpha)``       ``fem.petsc.set_bc``                 ``scale=`` instead of ``alpha=``
``Expression(e, X).eval(mesh, cells)``    ``fem.Expression``                   ``eval(cells)``
========================================  ===================================  ============================

A Ctrl-C or SIGTERM that arrives in a Python callback of a PETSc solve (residual, Jacobian,
monitor, convergence test) leaves ``with petsc_callbacks():`` as the KeyboardInterrupt
(or ``Terminated``) it is: petsc4py 3.18 re-raises it, petsc4py 3.22 raises
``PETSc.Error(-1)`` from it (measured: a traceback and exit status 1 instead of 143, and in
TS a reported step failure).

PETSc objects made from a form by ``petsc.create_*`` / ``petsc.assemble_*`` keep the form's
mesh alive: dolfinx 0.9 frees the mesh's duplicated MPI communicator with the mesh, and a
matrix used after that (an eigenproblem's pencil returned from a function) crashes inside
``MPI_Comm_dup`` (measured: SIGSEGV in ``EPSSolve``).

Both versions use the same Lagrange variant for P_k (GLL-warped nodes), so the discrete
spaces, the degrees of freedom and hence the numbers agree (checked in
``tests/test_fem_compat.py``).
"""
from __future__ import annotations

import contextlib
import types

import dolfinx
import numpy as np
import ufl
from dolfinx import fem as _fem
from dolfinx.fem import petsc as _petsc
from petsc4py import PETSc

#: (major, minor, patch) of the dolfinx in use.
DOLFINX_VERSION = tuple(int(p) for p in dolfinx.__version__.split(".")[:3] if p.isdigit())

#: True on the old (0.5-style) API: ``ufl.FiniteElement``, ``fem.FunctionSpace``,
#: ``Function.vector``. Decided by the API itself, not by the version number.
LEGACY = not hasattr(_fem, "functionspace")

if LEGACY:
    _CELLS = {"interval": ufl.interval, "triangle": ufl.triangle, "tetrahedron": ufl.tetrahedron,
              "quadrilateral": ufl.quadrilateral, "hexahedron": ufl.hexahedron}

    def element(family: str, cell: str, degree: int, shape: tuple[int, ...] | None = None):
        """A finite element (``basix.ufl.element`` of dolfinx 0.9, UFL elements on 0.5).

        Args:
            family: element family, e.g. ``"Lagrange"``, ``"DG"``.
            cell: cell name, e.g. ``"interval"``.
            degree: polynomial degree.
            shape: value shape: None (scalar), ``(n,)`` (n components), ``(m, n)``.
        """
        c = _CELLS[cell]
        if shape is None or shape == ():
            return ufl.FiniteElement(family, c, degree)
        if len(shape) == 1:
            return ufl.VectorElement(family, c, degree, dim=shape[0])
        return ufl.TensorElement(family, c, degree, shape=tuple(shape))

    def functionspace(msh, el):
        """The function space of ``el`` on ``msh`` (``fem.functionspace``)."""
        return _fem.FunctionSpace(msh, el)

    def petsc_vec(u):
        """The PETSc vector sharing the degrees of freedom of Function ``u`` (``u.x.petsc_vec``)."""
        return u.vector

    def _apply_lifting(b, a, bcs, x0=(), alpha=1.0):
        """``fem.petsc.apply_lifting`` with the 0.9 keyword ``alpha`` (0.5: ``scale``)."""
        _petsc.apply_lifting(b, a, bcs=bcs, x0=list(x0), scale=alpha)

    def _set_bc(b, bcs, x0=None, alpha=1.0):
        """``fem.petsc.set_bc`` with the 0.9 keyword ``alpha`` (0.5: ``scale``)."""
        _petsc.set_bc(b, bcs, x0, scale=alpha)

    _lifting, _bc = _apply_lifting, _set_bc

    class Expression(_fem.Expression):
        """``fem.Expression`` whose ``eval`` takes the mesh first, as in dolfinx 0.9."""

        def eval(self, msh, entities, values=None) -> np.ndarray:  # noqa: D102  (as the base)
            return super().eval(entities, values)

else:
    import basix.ufl

    def element(family: str, cell: str, degree: int, shape: tuple[int, ...] | None = None):
        """A finite element (``basix.ufl.element``); see the 0.5 branch for the arguments."""
        return basix.ufl.element(family, cell, degree, shape=shape)

    functionspace = _fem.functionspace

    def petsc_vec(u):
        """The PETSc vector sharing the degrees of freedom of Function ``u`` (``u.x.petsc_vec``)."""
        return u.x.petsc_vec

    _lifting, _bc = _petsc.apply_lifting, _petsc.set_bc
    Expression = _fem.Expression


def _owning(make):
    """``make(form, ...)`` whose new PETSc object holds a reference to the form's mesh."""
    def made(form, *args, **kwargs):
        obj = make(form, *args, **kwargs)
        msh = getattr(form, "mesh", None)
        if msh is not None and obj is not form:
            obj.setAttr("dolfinx_mesh", msh)   # released when the PETSc object is destroyed
        return obj
    made.__doc__ = make.__doc__
    return made


#: The assembly helpers of ``dolfinx.fem.petsc`` with dolfinx 0.9 signatures.
petsc = types.SimpleNamespace(
    create_vector=_owning(_petsc.create_vector), create_matrix=_owning(_petsc.create_matrix),
    assemble_vector=_owning(_petsc.assemble_vector), assemble_matrix=_owning(_petsc.assemble_matrix),
    apply_lifting=_lifting, set_bc=_bc)


@contextlib.contextmanager
def petsc_callbacks():
    """Around a PETSc solve with Python callbacks: an interrupt raised in one leaves as itself.

    A KeyboardInterrupt (Ctrl-C, or the command line's ``Terminated`` on SIGTERM) or a
    SystemExit raised in a callback comes out of the block as that exception, as petsc4py
    3.18 does it; petsc4py 3.22 wraps it in ``PETSc.Error`` (error code -1, the exception as
    ``__cause__``). Other exceptions of a callback are left as petsc4py gives them.
    """
    interrupt = None
    try:
        yield
    except PETSc.Error as e:
        cause = e.__cause__
        if cause is None or isinstance(cause, Exception):
            raise
        interrupt = cause
    if interrupt is not None:
        raise interrupt from None   # a traceback, if printed, does not show the PETSc error


def assemble_residual(b, F, J, bcs, x) -> None:
    """Assemble the Newton residual ``F`` into ``b`` at ``x`` with the Dirichlet rows of ``bcs``.

    The lifted form of nonlinear problems: b = F(x) - J (x - g) on the constrained rows'
    columns, then the constrained rows set to x - g (scaled by -1), so that Newton's update
    moves x onto g. ``J`` is the Jacobian form (for the lifting).
    """
    with b.localForm() as bl:
        bl.set(0.0)
    petsc.assemble_vector(b, F)
    petsc.apply_lifting(b, [J], bcs=[bcs], x0=[x], alpha=-1.0)
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    petsc.set_bc(b, bcs, x, -1.0)
