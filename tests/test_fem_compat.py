"""The dolfinx version layer (solver.numerics.fem_compat): the same behaviour on dolfinx 0.5 and 0.9.

Each test pins down one thing that is spelled differently in the two versions, with a value
known in closed form, so a wrong mapping (a dropped ``alpha``, another Lagrange variant, a
vector that does not share memory) fails here rather than as a small drift in the physics.
"""
import numpy as np
import pytest

ufl = pytest.importorskip("ufl")
fc = pytest.importorskip("solver.numerics.fem_compat")
from dolfinx import fem  # noqa: E402
from dolfinx import mesh as dmesh  # noqa: E402
from petsc4py import PETSc  # noqa: E402

from meshes.interval import interval_mesh  # noqa: E402


def _space(nodes, degree=3, n=2):
    msh = interval_mesh(np.asarray(nodes, dtype=float))
    return msh, fc.functionspace(msh, fc.element("Lagrange", "interval", degree, shape=(n,)))


def test_version_and_api_agree():
    # lower-case fem.functionspace arrived in dolfinx 0.7; LEGACY must follow the API
    assert fc.LEGACY == (fc.DOLFINX_VERSION[:2] < (0, 7))


def test_mesh_keeps_the_given_nodes():
    nodes = np.array([0.0, 0.1, 0.35, 0.7, 1.0])
    msh = interval_mesh(nodes)
    assert msh.topology.index_map(1).size_local == len(nodes) - 1
    assert msh.geometry.x.shape[0] == len(nodes)
    np.testing.assert_allclose(np.sort(msh.geometry.x[:, 0]), nodes, rtol=0, atol=1e-15)


def test_p3_dofs_are_gll_points_in_both_versions():
    # Same space, same nodes: the nodal values written to results are comparable across
    # versions only if both use GLL-warped Lagrange nodes (end points and 1/2 -+ 1/(2 sqrt 5)).
    msh, V = _space([0.0, 0.5, 1.0], degree=3, n=2)
    x = np.unique(np.round(V.tabulate_dof_coordinates()[:, 0], 14))
    g = 0.5 / np.sqrt(5.0)
    expect = np.sort(np.concatenate([[0.0, 0.5, 1.0], 0.25 + 0.5 * np.array([-g, g]), 0.75 + 0.5 * np.array([-g, g])]))
    np.testing.assert_allclose(x, expect, rtol=0, atol=1e-13)
    assert V.dofmap.index_map.size_local * V.dofmap.index_map_bs == 2 * 7


def test_scalar_element_and_petsc_vec_shares_memory():
    msh = interval_mesh(np.linspace(0.0, 1.0, 5))
    V = fc.functionspace(msh, fc.element("Lagrange", "interval", 2))
    u = fem.Function(V)
    vec = fc.petsc_vec(u)
    assert vec.getSize() == 9
    vec.set(2.5)
    assert np.all(u.x.array == 2.5)
    u.x.array[:] = np.arange(9.0)
    np.testing.assert_array_equal(vec.getArray(), np.arange(9.0))


def _poisson(g0=0.3):
    """-u'' = 2 on [0, 1], u(0) = g0 (strong), u'(1) = 1 (natural): u = g0 + 3 x - x^2 (in P2)."""
    msh = interval_mesh(np.linspace(0.0, 1.0, 7))
    V = fc.functionspace(msh, fc.element("Lagrange", "interval", 2))
    u, v = fem.Function(V), ufl.TestFunction(V)
    left = dmesh.locate_entities_boundary(msh, 0, lambda x: np.isclose(x[0], 0.0))
    dofs = fem.locate_dofs_topological(V, 0, left)
    bc = fem.dirichletbc(fem.Constant(msh, PETSc.ScalarType(g0)), dofs, V)
    ds = ufl.Measure("ds", domain=msh)
    F = ufl.inner(u.dx(0), v.dx(0)) * ufl.dx - 2.0 * v * ufl.dx - 1.0 * v * ds
    x = ufl.SpatialCoordinate(msh)[0]
    exact = g0 + 3.0 * x - x**2
    return msh, V, u, F, bc, dofs, exact


def _residual(u, F, J, bcs):
    """SNES-style residual (:func:`fem_compat.assemble_residual`): rows of bcs hold x - g."""
    b = fc.petsc.create_vector(F)
    fc.assemble_residual(b, F, J, bcs, fc.petsc_vec(u))
    return b


def test_assembly_helpers_with_alpha():
    g0 = 0.3
    msh, V, u, Fu, bc, dofs, exact = _poisson(g0)
    F = fem.form(Fu)
    J = fem.form(ufl.derivative(Fu, u, ufl.TrialFunction(V)))
    # at u = 0 the Dirichlet row is x - g = -g0: alpha reached set_bc with its sign
    b = _residual(u, F, J, [bc])
    np.testing.assert_allclose(b.getArray()[dofs], -g0, rtol=1e-14)
    # one Newton step (linear problem) lands on the exact quadratic solution
    A = fc.petsc.create_matrix(J)
    fc.petsc.assemble_matrix(A, J, bcs=[bc])
    A.assemble()
    ksp = PETSc.KSP().create(msh.comm)
    ksp.setOperators(A)
    ksp.setType("preonly")
    ksp.getPC().setType("lu")
    dx = b.duplicate()
    ksp.solve(b, dx)
    fc.petsc_vec(u).axpy(-1.0, dx)
    err = fem.assemble_scalar(fem.form((u - exact) ** 2 * ufl.dx))
    assert err < 1e-26
    assert np.linalg.norm(_residual(u, F, J, [bc]).getArray()) < 1e-13
    # the matrix form of assemble_matrix: Dirichlet rows get the requested diagonal
    M = fc.petsc.assemble_matrix(J, bcs=[bc], diagonal=4.0)
    M.assemble()
    assert M.getValue(int(dofs[0]), int(dofs[0])) == 4.0
    for obj in (ksp, A, M, b, dx):
        obj.destroy()


def test_expression_eval_takes_the_mesh():
    nodes = np.array([0.0, 0.2, 0.6, 1.0])
    msh = interval_mesh(nodes)
    X = np.array([[0.0], [0.5], [1.0]])
    x = ufl.SpatialCoordinate(msh)[0]
    cells = np.arange(msh.topology.index_map(1).size_local, dtype=np.int32)
    vals = fc.Expression(ufl.as_vector([x, x**2]), X).eval(msh, cells)
    assert vals.shape == (3, 3 * 2)
    pts = vals.reshape(3, 3, 2)
    left = np.sort(pts[:, 0, 0])
    np.testing.assert_allclose(left, nodes[:-1], atol=1e-15)
    np.testing.assert_allclose(pts[..., 1], pts[..., 0] ** 2, rtol=1e-14)
    np.testing.assert_allclose(pts[:, 1, 0], 0.5 * (pts[:, 0, 0] + pts[:, 2, 0]), rtol=1e-14)


def test_boundary_vertices_and_tagged_ds():
    msh = interval_mesh(np.linspace(0.0, 1.0, 9))
    left = dmesh.locate_entities_boundary(msh, 0, lambda x: np.isclose(x[0], 0.0))
    right = dmesh.locate_entities_boundary(msh, 0, lambda x: np.isclose(x[0], 1.0))
    assert len(left) == 1 and len(right) == 1
    facets = np.array(sorted([left[0], right[0]]), dtype=np.int32)
    values = np.where(facets == left[0], 1, 2).astype(np.int32)
    tags = dmesh.meshtags(msh, 0, facets, values)
    ds = ufl.Measure("ds", domain=msh, subdomain_data=tags)
    x = ufl.SpatialCoordinate(msh)[0]
    assert abs(fem.assemble_scalar(fem.form((1.0 + x) * ds(1))) - 1.0) < 1e-14
    assert abs(fem.assemble_scalar(fem.form((1.0 + x) * ds(2))) - 2.0) < 1e-14


def test_matrix_outlives_its_mesh():
    # dolfinx 0.9 frees a mesh's MPI communicator with the mesh; a matrix used afterwards
    # (a pencil returned from a function) crashed in MatCreateVecs before fem_compat made the
    # PETSc objects hold their mesh.
    import gc

    def mass_matrix():
        msh = interval_mesh(np.linspace(0.0, 1.0, 6))
        V = fc.functionspace(msh, fc.element("Lagrange", "interval", 1))
        return fc.petsc.assemble_matrix(fem.form(ufl.TrialFunction(V) * ufl.TestFunction(V) * ufl.dx))

    M = mass_matrix()
    gc.collect()
    M.assemble()
    x, y = M.createVecs()
    x.set(1.0)
    M.mult(x, y)
    assert abs(y.sum() - 1.0) < 1e-14        # the entries of the mass matrix sum to |[0, 1]|
    for obj in (M, x, y):
        obj.destroy()


class _Stop(KeyboardInterrupt):
    """Stands for the command line's ``Terminated`` (SIGTERM), a KeyboardInterrupt."""


@pytest.mark.parametrize("exc", [KeyboardInterrupt, _Stop, SystemExit])
def test_an_interrupt_in_a_petsc_callback_leaves_as_itself(exc):
    # petsc4py 3.18 re-raises a callback's exception; 3.22 raises PETSc.Error(-1) from it,
    # which turned Ctrl-C/SIGTERM during an assembly into a traceback with exit status 1
    snes = PETSc.SNES().create(comm=PETSc.COMM_SELF)
    b = PETSc.Vec().createSeq(1)
    x = b.duplicate()

    def residual(snes, x, r):
        raise exc("in the callback")
    snes.setFunction(residual, b)
    with pytest.raises(exc, match="in the callback") as info:
        with fc.petsc_callbacks():
            snes.solve(None, x)
    assert type(info.value) is exc and info.value.__cause__ is None
    assert info.value.__context__ is None or info.value.__suppress_context__   # no PETSc error shown

    def wrong(snes, x, r):
        raise ValueError("a bug")
    snes.setFunction(wrong, b)
    with pytest.raises((ValueError, PETSc.Error)):       # as petsc4py gives it (3.18: itself)
        with fc.petsc_callbacks():
            snes.solve(None, x)
    with fc.petsc_callbacks():                           # nothing raised: nothing happens
        pass
    for obj in (snes, b, x):
        obj.destroy()


def _decay():
    # u' + u = 0 (P1 on [0, 1]), and u - 1 = 0 for Newton
    msh = interval_mesh(np.linspace(0.0, 1.0, 5))
    V = fc.functionspace(msh, fc.element("Lagrange", "interval", 1))
    u, ut, v = fem.Function(V), fem.Function(V), ufl.TestFunction(V)
    u.x.array[:] = 1.0
    return u, ut, v


def test_an_interrupt_during_a_newton_solve_or_a_time_step_is_not_a_solve_failure():
    from solver.numerics.snes import SNESSolver
    from solver.numerics.timestepping import TSIntegrator
    u, ut, v = _decay()
    F = (u - 1.0) * v * ufl.dx
    s = SNESSolver(fem.form(F), fem.form(ufl.derivative(F, u)), u, [])

    def residual(snes, x, r):
        raise _Stop()
    s.snes.setFunction(residual, s.b)
    with pytest.raises(_Stop):
        s.solve()

    def at_time(t):          # called by the TS residual callback before each assembly
        raise _Stop()
    integ = TSIntegrator((ut + u) * v * ufl.dx, u, ut, [], at_time=at_time)
    with pytest.raises(_Stop):   # not SolveError ("time step ... failed in PETSc TS")
        integ.step()
