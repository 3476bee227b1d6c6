r"""A first-order two-point boundary-value problem on :math:`\sigma\in[0,1]` with dolfinx.

Every unknown :math:`y_i` (the rod's states and its global scalars) is a continuous
:math:`P_k` field; the block of all :math:`n` components is one vector element. The state
equations :math:`y_i' = F_i(y)` are tested with the *derivatives* :math:`v_i'` of
:math:`P_k` test functions,

.. math:: \sum_i \int_0^1 \big(y_i' - F_i(y)\big)\,v_i'\,d\sigma
          + \sum_{j\in\mathcal C} g_j\big(y(1)\big)\,v_j(1) = 0,

which is a Petrov-Galerkin method with the discontinuous :math:`P_{k-1}` test space (the
derivatives of continuous :math:`P_k` functions are exactly that space). With a
:math:`k`-point Gauss rule per cell it is Gauss-Legendre collocation: nodal values converge
at order :math:`2k`, the fields in between at order :math:`k+1`. The constant test function
of each component gives no equation from the integral, so it carries one boundary
condition: components fixed at the nozzle :math:`\sigma = 0` get a strong (Dirichlet) row,
the others one contact condition :math:`g_j = 0` at :math:`\sigma = 1` (set
:math:`\mathcal C`). A global scalar unknown (an eigenvalue, a free length) is a field with
:math:`F_i = 0`: the discrete equations keep it constant, and one condition fixes its value.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

NOZZLE, CONTACT = 1, 2


class FirstOrderBVP:
    """Mixed P_k discretisation of ``y' = F(y)`` on [0, 1] with two-point conditions.

    Args:
        nodes: mesh nodes in [0, 1] (see :mod:`meshes.interval`).
        degree: polynomial degree k >= 1.
        names: component names (their order is the block layout).
        quadrature_degree: per-cell quadrature degree; default ``2k - 1`` (k Gauss points:
            collocation).
    """

    def __init__(self, nodes: np.ndarray, degree: int, names: Sequence[str],
                 quadrature_degree: int | None = None):
        import ufl
        from dolfinx import fem
        from dolfinx import mesh as dmesh

        from meshes.interval import interval_mesh
        from solver.numerics.fem_compat import element, functionspace

        if degree < 1:
            raise ValueError(f"element degree must be >= 1, got {degree}")
        self.names = list(names)
        self.n = len(self.names)
        self.index = {nm: i for i, nm in enumerate(self.names)}
        self.degree = degree
        self.nodes = np.asarray(nodes, dtype=float)
        self.mesh = interval_mesh(self.nodes)
        el = element("Lagrange", "interval", degree, shape=(self.n,))
        self.V = functionspace(self.mesh, el)
        self.u = fem.Function(self.V)
        self.v = ufl.TestFunction(self.V)
        fdim = 0
        left = dmesh.locate_entities_boundary(self.mesh, fdim, lambda x: np.isclose(x[0], 0.0))
        right = dmesh.locate_entities_boundary(self.mesh, fdim, lambda x: np.isclose(x[0], 1.0))
        facets = np.concatenate([left, right]).astype(np.int32)
        values = np.concatenate([np.full(len(left), NOZZLE), np.full(len(right), CONTACT)]).astype(np.int32)
        order = np.argsort(facets)
        self.tags = dmesh.meshtags(self.mesh, fdim, facets[order], values[order])
        self.left_facets = left
        self.qdeg = 2 * degree - 1 if quadrature_degree is None else quadrature_degree
        self.dx = ufl.Measure("dx", domain=self.mesh, metadata={"quadrature_degree": self.qdeg})
        self.ds = ufl.Measure("ds", domain=self.mesh, subdomain_data=self.tags)
        coords = self.V.tabulate_dof_coordinates()[:, 0]
        self._order = np.argsort(coords, kind="stable")
        self._inverse = np.empty_like(self._order)
        self._inverse[self._order] = np.arange(len(self._order))
        #: the mesh's dof coordinates, sorted: the rows of :meth:`values`
        self.sigma = coords[self._order]
        self.solver = None
        self.ut = None
        self._compiled: dict = {}
        self._sigma_expr = ufl.SpatialCoordinate(self.mesh)[0]

    # -- fields ---------------------------------------------------------------------------
    def __getitem__(self, name: str):
        """The UFL component of the unknown called ``name``."""
        return self.u[self.index[name]]

    def time_derivative(self):
        r"""The Function holding :math:`\partial_t y` at fixed :math:`\sigma` (created once).

        A residual that uses it is linear in it; :meth:`compile` then also builds the form
        :math:`\partial F/\partial\dot y` (for a time integrator's Jacobian and the pencil
        of a linear stability problem).
        """
        if self.ut is None:
            from dolfinx import fem
            self.ut = fem.Function(self.V)
        return self.ut

    @property
    def vec(self):
        """The PETSc vector of the unknowns (the live solution)."""
        from solver.numerics.fem_compat import petsc_vec
        return petsc_vec(self.u)

    def constant(self, value: float):
        """A dolfinx Constant on this mesh (changing it needs no recompilation)."""
        from dolfinx import fem
        from petsc4py import PETSc
        return fem.Constant(self.mesh, PETSc.ScalarType(value))

    def residual(self, rhs: Mapping[str, object], dirichlet: Mapping[str, object],
                 contact: Mapping[str, object]):
        """Build the residual form.

        Args:
            rhs: ``name -> F_name(y)`` (UFL), the derivative d y_name / d sigma; every
                component must appear (use 0 for global scalars).
            dirichlet: ``name -> value`` (float or Constant) imposed at sigma = 0.
            contact: ``name -> g`` (UFL): the condition ``g = 0`` at sigma = 1, carried by
                the constant test function of component ``name``.

        Raises:
            ValueError: when the conditions do not pair one-to-one with the components.
        """
        import ufl
        from dolfinx import fem

        missing = [nm for nm in self.names if nm not in rhs]
        if missing:
            raise ValueError(f"no equation for components {missing}")
        both = set(dirichlet) & set(contact)
        if both:
            raise ValueError(f"components with two boundary conditions: {sorted(both)}")
        free = set(self.names) - set(dirichlet) - set(contact)
        extra = (set(dirichlet) | set(contact)) - set(self.names)
        if free or extra:
            raise ValueError(f"boundary conditions do not match the components: without one "
                             f"{sorted(free)}, unknown {sorted(extra)}")
        u, v = self.u, self.v
        F = 0
        for nm, i in self.index.items():
            F += (u[i].dx(0) - rhs[nm]) * v[i].dx(0) * self.dx
        for nm, g in contact.items():
            F += g * v[self.index[nm]] * self.ds(CONTACT)
        self.F_ufl = F
        self.J_ufl = ufl.derivative(F, u, ufl.TrialFunction(self.V))
        self.bcs = []
        for nm, val in dirichlet.items():
            sub = self.V.sub(self.index[nm])
            dofs = fem.locate_dofs_topological(sub, 0, self.left_facets)
            if not isinstance(val, fem.Constant):
                val = self.constant(float(val))
            self.bcs.append(fem.dirichletbc(val, dofs, sub))
        return F

    def compile(self, options=None, global_options=None):
        """JIT-compile residual and Jacobian and set up the SNES solver."""
        from dolfinx import fem

        from solver.numerics.snes import SNESSolver

        self.F_form = fem.form(self.F_ufl)
        self.J_form = fem.form(self.J_ufl)
        self.solver = SNESSolver(self.F_form, self.J_form, self.u, self.bcs, options, global_options)
        return self.solver

    def rate_jacobian(self):
        r"""The UFL form :math:`\partial F/\partial\dot y` (``None`` without a time derivative)."""
        import ufl
        if self.ut is None:
            return None
        return ufl.derivative(self.F_ufl, self.ut, ufl.TrialFunction(self.V))

    # -- state in and out -------------------------------------------------------------------
    def values(self) -> np.ndarray:
        """Nodal values, shape (number of dofs per component, n), sorted by sigma."""
        return self.to_nodal(self.u.x.array)

    def to_nodal(self, dofs: np.ndarray) -> np.ndarray:
        """A dof vector (any Function on this space, real or complex) in the layout of :meth:`values`."""
        return np.asarray(dofs).reshape(-1, self.n)[self._order].copy()

    def from_nodal(self, arr: np.ndarray) -> np.ndarray:
        """The dof vector of nodal values given in the layout of :meth:`values`."""
        return np.asarray(arr)[self._inverse].ravel()

    def set_values(self, sigma: np.ndarray, table: np.ndarray) -> None:
        """Set the state by interpolating a table ``table[m, n]`` given at ``sigma[m]``."""
        sigma = np.asarray(sigma)
        table = np.asarray(table)
        arr = np.empty((len(self.sigma), self.n))
        for i in range(self.n):
            arr[:, i] = np.interp(self.sigma, sigma, table[:, i])
        self.u.x.array[:] = self.from_nodal(arr)

    def set_nodal(self, arr: np.ndarray) -> None:
        """Set the state from nodal values in the layout of :meth:`values`."""
        self.u.x.array[:] = self.from_nodal(arr)

    def component(self, name: str) -> np.ndarray:
        """Nodal values of one component, sorted by sigma."""
        return self.values()[:, self.index[name]]

    def evaluate(self, exprs: Mapping[str, object], points_per_cell: int | None = None):
        """Evaluate UFL expressions at points of every cell.

        Returns:
            (sigma, {name: array}) with the cells' shared end points not repeated;
            vector expressions give arrays of shape (m, dim).
        """
        m = points_per_cell or (self.degree + 1)
        X = np.linspace(0.0, 1.0, m).reshape(-1, 1)
        ncell = self.mesh.topology.index_map(1).size_local
        cells = np.arange(ncell, dtype=np.int32)
        xs = self._expression(self._sigma_expr, X, m).eval(self.mesh, cells).reshape(ncell, m)
        order = np.argsort(xs[:, 0])
        keep = np.ones((ncell, m), dtype=bool)
        keep[:, -1] = False
        keep[order[-1], -1] = True
        sig = xs[order][keep[order]]
        out = {}
        for nm, e in exprs.items():
            val = self._expression(e, X, m).eval(self.mesh, cells)
            size = val.shape[1] // m
            val = val.reshape(ncell, m, size)[order][keep[order]]
            out[nm] = val[:, 0] if size == 1 else val
        return sig, out

    def _expression(self, e, X, m):
        """A compiled dolfinx Expression of ``e`` at ``m`` points per cell, cached by identity.

        The cache keeps the UFL object alive, so its id cannot be reused by another one.
        """
        from solver.numerics.fem_compat import Expression
        key = ("expr", id(e), m)
        hit = self._compiled.get(key)
        if hit is None:
            hit = self._compiled[key] = (e, Expression(e, X))
        return hit[1]

    def integrate(self, expr, quadrature_degree: int | None = None) -> float:
        """Integral over [0, 1] of a scalar UFL expression (compiled once per expression)."""
        import ufl
        from dolfinx import fem
        q = quadrature_degree or max(2 * self.degree + 4, self.qdeg)
        key = ("form", id(expr), q)
        hit = self._compiled.get(key)
        if hit is None:
            dxq = ufl.Measure("dx", domain=self.mesh, metadata={"quadrature_degree": q})
            hit = (expr, fem.form(expr * dxq))
            self._compiled[key] = hit
        return float(fem.assemble_scalar(hit[1]))

    def at_contact(self, expr) -> float:
        """Value of a scalar UFL expression at sigma = 1."""
        return float(self.evaluate({"e": expr}, 2)[1]["e"][-1])

    @property
    def ndofs(self) -> int:
        """Total number of unknowns."""
        return self.u.x.array.size


class NodalInterpolant:
    r"""The piecewise-polynomial interpolant of nodal values on a :class:`FirstOrderBVP` mesh.

    The sorted dof coordinates of a degree-k Lagrange space on an interval mesh are the cell
    ends and the k - 1 interior nodes of each cell, so cell ``c`` holds nodes
    ``k c .. k c + k`` of :attr:`FirstOrderBVP.sigma`. This evaluates the finite-element
    functions (and their first derivative in :math:`\sigma`) from the nodal table
    (:meth:`FirstOrderBVP.values`) at any points, without going through dolfinx: the time
    loop of the belt scene needs it at every step (events, contact curvature, remapping).
    """

    def __init__(self, sigma: np.ndarray, degree: int):
        self.k = int(degree)
        self.sigma = np.asarray(sigma, dtype=float)
        n = len(self.sigma) - 1
        if n % self.k:
            raise ValueError(f"{len(self.sigma)} nodes do not make cells of degree {self.k}")
        self.n_cells = n // self.k
        self.cell_nodes = np.stack([self.sigma[self.k * c: self.k * c + self.k + 1] for c in range(self.n_cells)])
        self.bounds = self.cell_nodes[:, 0].tolist() + [1.0]
        self.bounds = np.asarray(self.bounds)

    def _cells(self, pts: np.ndarray) -> np.ndarray:
        return np.clip(np.searchsorted(self.bounds, pts, side="right") - 1, 0, self.n_cells - 1)

    def _weights(self, pts: np.ndarray, derivative: bool):
        """Lagrange weights (and their derivatives) of the points in their cells."""
        c = self._cells(pts)
        nodes = self.cell_nodes[c]                                    # (m, k+1)
        diff = pts[:, None] - nodes                                   # (m, k+1)
        m, kp = nodes.shape
        W = np.ones((m, kp))
        D = np.zeros((m, kp))
        for j in range(kp):
            for i in range(kp):
                if i == j:
                    continue
                den = nodes[:, j] - nodes[:, i]
                if derivative:
                    # d/dx prod_i (x - x_i)/(x_j - x_i): product rule, term by term
                    term = np.ones(m) / den
                    for i2 in range(kp):
                        if i2 not in (i, j):
                            term = term * diff[:, i2] / (nodes[:, j] - nodes[:, i2])
                    D[:, j] += term
                W[:, j] *= diff[:, i] / den
        return c, W, D

    def sampler(self, pts, derivative: bool = False):
        """A fixed set of points with precomputed weights: ``sampler(values)`` evaluates fast."""
        pts = np.atleast_1d(np.asarray(pts, dtype=float))
        c, W, D = self._weights(pts, derivative)
        idx = self.k * c[:, None] + np.arange(self.k + 1)[None, :]
        w = D if derivative else W

        def evaluate(values):
            return np.einsum("mj,mj...->m...", w, np.asarray(values)[idx])
        evaluate.points = pts
        return evaluate

    def __call__(self, values: np.ndarray, pts, derivative: bool = False) -> np.ndarray:
        """Values (or sigma-derivatives) at ``pts`` of the interpolant of ``values`` (nodes x components)."""
        pts = np.atleast_1d(np.asarray(pts, dtype=float))
        c, W, D = self._weights(pts, derivative)
        idx = self.k * c[:, None] + np.arange(self.k + 1)[None, :]
        vals = np.asarray(values)[idx]                                # (m, k+1, ...)
        w = D if derivative else W
        return np.einsum("mj,mj...->m...", w, vals)

    def integrate_to_nodes(self, values: np.ndarray) -> np.ndarray:
        r"""The integrals :math:`\int_0^{\sigma_j}` of the interpolant, at every node (Gauss, exact)."""
        values = np.asarray(values, dtype=float)
        gx, gw = np.polynomial.legendre.leggauss(self.k + 1)
        out = np.zeros_like(values)
        total = np.zeros(values.shape[1:])
        for c in range(self.n_cells):
            a = self.cell_nodes[c, 0]
            for j in range(1, self.k + 1):
                b = self.cell_nodes[c, j]
                pts = a + 0.5 * (b - a) * (gx + 1.0)
                part = 0.5 * (b - a) * np.einsum("g,g...->...", gw, self(values, pts))
                out[self.k * c + j] = total + part
            total = out[self.k * c + self.k]
        return out

    def quadrature(self):
        """A fast exact integral over [0, 1]: ``quadrature()(values)`` (Gauss, k + 1 points per cell)."""
        gx, gw = np.polynomial.legendre.leggauss(self.k + 1)
        a, b = self.bounds[:-1, None], self.bounds[1:, None]
        pts = (a + 0.5 * (b - a) * (gx[None, :] + 1.0)).ravel()
        wts = (0.5 * (b - a) * gw[None, :]).ravel()
        sample = self.sampler(pts)

        def integrate(values):
            return np.einsum("g,g...->...", wts, sample(values))
        return integrate

    def integral(self, values: np.ndarray, a: float, b: float) -> np.ndarray:
        r"""The integral :math:`\int_a^b` of the interpolant (exact: Gauss on each cell piece)."""
        values = np.asarray(values, dtype=float)
        gx, gw = np.polynomial.legendre.leggauss(self.k + 1)
        lo, hi = (a, b) if a <= b else (b, a)
        total = np.zeros(values.shape[1:])
        for c in range(self._cells(np.array([lo]))[0], self._cells(np.array([hi]))[0] + 1):
            x0, x1 = max(lo, self.bounds[c]), min(hi, self.bounds[c + 1])
            if x1 <= x0:
                continue
            pts = x0 + 0.5 * (x1 - x0) * (gx + 1.0)
            total = total + 0.5 * (x1 - x0) * np.einsum("g,g...->...", gw, self(values, pts))
        return total if a <= b else -total

    def collocation_integral(self, values: np.ndarray) -> np.ndarray:
        r"""At every node, :math:`\int_0^{\sigma_j} q`, q the collocation projection of ``values``.

        q is piecewise :math:`P_{k-1}`, interpolating the interpolant of ``values`` at the k
        Gauss points of each cell.

        This is the discrete antiderivative the collocation equations define: a field X with
        :math:`X' = f` collocated at the Gauss points (:class:`FirstOrderBVP`) has exactly
        ``X(0) + collocation_integral(f)`` at the nodes. Used to make the centreline consistent
        with the tangent, :math:`x' = L d`, after a state is remapped.
        """
        values = np.asarray(values, dtype=float)
        k = self.k
        gx, _ = np.polynomial.legendre.leggauss(k)
        out = np.zeros_like(values)
        total = np.zeros(values.shape[1:])
        for c in range(self.n_cells):
            a, b = self.bounds[c], self.bounds[c + 1]
            g = a + 0.5 * (b - a) * (gx + 1.0)
            fg = self(values, g)                                       # (k, ...)
            # q through the k Gauss values (Lagrange basis on g); its integral from a to each node
            nodes = self.cell_nodes[c]
            for j in range(1, k + 1):
                x = nodes[j]
                # integrate the Lagrange basis polynomials exactly with a (k)-point Gauss rule on [a, x]
                hx, hw = np.polynomial.legendre.leggauss(k)
                pts = a + 0.5 * (x - a) * (hx + 1.0)
                basis = np.ones((len(pts), k))
                for m in range(k):
                    for n in range(k):
                        if n != m:
                            basis[:, m] *= (pts - g[n]) / (g[m] - g[n])
                wts = 0.5 * (x - a) * hw @ basis                       # (k,)
                out[k * c + j] = total + np.einsum("m,m...->...", wts, fg)
            total = out[k * c + k]
        return out
