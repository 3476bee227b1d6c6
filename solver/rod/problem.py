r"""The rod core: one discrete rod problem, composed by every rod scene.

A scene (steady coiling, the dragged thread, the quasi-static dynamics) builds a
:class:`RodProblem` and composes it from small named pieces, as PyElastica composes forcing
and boundary conditions on a rod:

* the mesh and element (:class:`Discretisation`, :class:`~solver.rod.fem.FirstOrderBVP`);
* the fields in the scene's frame (:func:`solver.rod.fields.rod_fields`);
* the state equations, the sum of the physics terms it names
  (:func:`solver.rod.terms.state_equations`);
* the nozzle and contact conditions (:mod:`solver.rod.conditions`);
* its own global scalars (eigenvalue, free length, ...) with their rows.

:meth:`RodProblem.assemble` compiles the residual and Jacobian once; parameters are
Constants changed between solves. :meth:`RodProblem.solve` runs Newton (PETSc SNES), then the
scene's physical check, and raises :class:`~solver.errors.SolveError` on any failure with the
last converged state restored. The diagnostics shared by the scenes live here too: the power
identity of physics notes section 2, the invariant :math:`(M + x\times N)\cdot e_z` (constant
along the thread when the body force is vertical and the frame rotates about
:math:`e_z`), profiles along the thread, and values at the contact.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from meshes.interval import graded_nodes
from solver.errors import SolveError
from solver.rod.fem import FirstOrderBVP
from solver.rod.fields import constants, rod_fields, set_thread_constants
from solver.rod.model import Thread
from solver.rod.terms import collect


@dataclass
class Discretisation:
    """Mesh and element of a rod solve.

    Attributes:
        n_cells: number of cells on sigma in [0, 1].
        degree: Lagrange degree k (nodal order 2k).
        beta: mesh refinement factor at the contact (0 = none).
        delta: width of the refined zone as a fraction of the length.
        beta0: mesh refinement factor at the nozzle, where the thread accelerates (0 = none).
        delta0: width of the refined zone at the nozzle.
    """

    n_cells: int = 80
    degree: int = 3
    beta: float = 8.0
    delta: float = 0.15
    beta0: float = 4.0
    delta0: float = 0.1

    def nodes(self) -> np.ndarray:
        """The graded mesh nodes on [0, 1]."""
        return graded_nodes(self.n_cells, self.beta, self.delta, self.beta0, self.delta0)


@dataclass(kw_only=True)
class SolveRecord:
    """How a rod solve went, shared by every scene's result (keyword-only fields)."""

    converged: bool
    reason: str
    newton_iterations: int
    residual: float
    wall_time_s: float
    ndofs: int
    power_balance: dict = field(default_factory=dict)
    invariant_spread: float = float("nan")

    def summary(self) -> dict:
        """The scalars as a dict."""
        return dict(self.__dict__)


class RodProblem:
    r"""One rod scene's discrete problem, compiled once.

    Args:
        thread: dimensionless parameters and the physics terms to assemble.
        disc: mesh and element.
        names: the components (:data:`~solver.rod.fields.STATE` plus the scene's scalars).
        frame: ``"rotating"`` or ``"lab"`` (see :func:`~solver.rod.fields.rod_fields`).
        extra_constants: the scene's own Constants (name -> initial value), e.g. the belt
            speed; they join ``H, U0, a0, gamma`` in :attr:`c`.
        time_dependent: the residual may use :math:`\dot y` (:attr:`ut`): the lab-frame
            rates :math:`x_t, d_t` at fixed arc length are built for the fields.
        flux: name of the flux-deviation component :math:`q` (``A = Q(1+q)/U``), if any.
        area: name of the section component :math:`\hat A` (``A = Q\hat A/U_0``), if any.
    """

    def __init__(self, thread: Thread, disc: Discretisation, names, frame: str, *, extra_constants=None,
                 time_dependent: bool = False, flux: str | None = None, area: str | None = None):
        import ufl

        self.thread = thread
        self.disc = disc
        self.frame = frame
        self.bvp = b = FirstOrderBVP(disc.nodes(), disc.degree, names)
        self.c = constants(b, thread, **(extra_constants or {}))
        self.ut = None
        rates = None
        if time_dependent:
            self.ut = b.time_derivative()
            sigma = ufl.SpatialCoordinate(b.mesh)[0]
            L, Lt = b["L"], self.ut[b.index["L"]]

            def at_fixed_s(nm):
                # f_t|_s = f_t|_sigma - sigma (L_t/L) f_sigma on the moving domain s = sigma L(t)
                i = b.index[nm]
                return self.ut[i] - sigma * (Lt / L) * b.u[i].dx(0)

            self.at_fixed_s = at_fixed_s
            vec = ufl.as_vector
            rates = {"x": vec([at_fixed_s(f"x{k}") for k in range(3)]),
                     "d": vec([at_fixed_s(f"d{k}") for k in range(3)])}
        self.R = rod_fields(b, self.c, frame, rates=rates, flux=b[flux] if flux else None,
                            area=b[area] if area else None)
        self.solver = None
        self.check: Callable[[], str] | None = None
        self._diag = None

    # -- assembly ---------------------------------------------------------------------------
    def assemble(self, rhs: dict, dirichlet: dict, contact: dict, petsc_options=None) -> None:
        """Build the residual of ``y' = rhs`` with the given conditions and compile it (SNES)."""
        self.F = self.bvp.residual(rhs, dirichlet, contact)
        self.solver = self.bvp.compile(options=None, global_options=petsc_options)

    # -- parameters --------------------------------------------------------------------------
    def set_thread(self, thread: Thread) -> None:
        """New H, a0, U0, gamma without recompiling (the terms and contact are compiled in)."""
        if thread.terms != self.thread.terms or thread.contact != self.thread.contact:
            raise ValueError("the physics terms and the contact model are compiled in; build a new problem")
        self.thread = thread
        set_thread_constants(self.c, thread)

    def parameter(self, get: Callable[[], float], set_: Callable[[float], None],
                  accept: Callable | None = None) -> Parameter:
        """A continuation adapter (:class:`solver.numerics.continuation.Continuable`) for one parameter."""
        return Parameter(self, get, set_, accept)

    # -- state -------------------------------------------------------------------------------
    @property
    def vector(self):
        """The live PETSc solution vector."""
        return self.bvp.vec

    def state(self) -> np.ndarray:
        """Nodal values (a copy), for restarts."""
        return self.bvp.values()

    @property
    def ndofs(self) -> int:
        """Number of unknowns."""
        return self.bvp.ndofs

    # -- solve -------------------------------------------------------------------------------
    def newton(self, raise_on_failure: bool = True):
        """Newton from the current state; the physical check of the scene on convergence.

        Returns:
            the SNES info (``converged`` False when the state is not physical and
            ``raise_on_failure`` is False).

        Raises:
            SolveError: SNES did not converge, or converged onto a non-physical state (the
                last converged state is restored).
        """
        keep = self.bvp.u.x.array.copy()
        info = self.solver.solve(raise_on_failure=raise_on_failure)
        if info.converged and self.check is not None:
            bad = self.check()
            if bad:
                self.bvp.u.x.array[:] = keep
                if raise_on_failure:
                    raise SolveError(f"Newton converged to a non-physical state ({bad})", info.reason,
                                     info.residual, info.iterations)
                info.converged = False
                info.reason = f"NONPHYSICAL ({bad})"
        return info

    def require_physical(self, info) -> None:
        """Raise :class:`SolveError` if the scene's check rejects the current state."""
        bad = self.check() if self.check is not None else ""
        if bad:
            raise SolveError(f"non-physical state ({bad})", "NONPHYSICAL", info.residual, info.iterations)

    # -- diagnostics --------------------------------------------------------------------------
    def _diagnostics(self) -> dict:
        """UFL expressions of the diagnostics, built once so that their compiled forms are reused."""
        if self._diag is not None:
            return self._diag
        import ufl
        R, b, th = self.R, self.bvp, self.thread
        L = b["L"]
        dU = R.U.dx(0) / L
        dw = R.w.dx(0) / L
        wd = ufl.dot(dw, R.d)
        wperp = dw - wd * R.d
        diss = 3 * R.A * dU**2 + 3 * R.I * ufl.dot(wperp, wperp) + R.J * wd**2
        if th.has("surface_tension"):
            diss = diss + math.pi * R.gamma * R.a * dU
        f = -R.A * R.ez
        if th.has("inertia"):
            f = f - collect(R, ("inertia",), "force")
        self._diag = {"dissipation": diss * L, "body": ufl.dot(f, R.u) * L,
                      "flux": ufl.dot(R.N, R.u) + ufl.dot(R.M, R.w),
                      "invariant": ufl.dot(R.M + ufl.cross(R.x, R.N), R.ez),
                      "kappa": _norm(R.dd)}
        return self._diag

    def power_balance(self) -> dict:
        r"""Power identity: :math:`\int (f - A\,\mathrm{acc})\cdot u\,ds + [N\cdot u + M\cdot\omega]_0^L = D`.

        The strain rates are the finite-element derivatives of :math:`U` and :math:`\omega`
        (not the constitutive law), so the identity holds only to discretisation error.
        With time derivatives, :math:`u` is the instantaneous lab velocity.
        """
        dg, b = self._diagnostics(), self.bvp
        D = b.integrate(dg["dissipation"])
        P_body = b.integrate(dg["body"])
        _, ends = b.evaluate({"flux": dg["flux"]}, 2)
        P_ends = float(ends["flux"][-1] - ends["flux"][0])
        inp = P_body + P_ends
        return {"input": inp, "dissipation": D, "body_force": P_body, "boundary": P_ends,
                "relative_error": abs(inp - D) / abs(D)}

    def invariant_spread(self) -> float:
        """Relative spread of (M + x x N).e_z along the thread (0 for the exact solution)."""
        _, v = self.bvp.evaluate({"e": self._diagnostics()["invariant"]})
        scale = float(np.max(np.abs(v["e"]))) + 1e-300
        return float(np.ptp(v["e"]) / scale)

    def contact_curvature(self) -> float:
        """|d'| at the contact."""
        return self.bvp.at_contact(self._diagnostics()["kappa"])

    def profiles(self, points_per_cell: int | None = None) -> dict:
        """Profiles along the thread: s, x, y, z, a, U, tension, force, moment, curvature, omega."""
        import ufl
        R, b = self.R, self.bvp
        sig, v = b.evaluate({"x": R.x, "U": R.U, "N": R.N, "M": R.M, "w": R.w, "A": R.A,
                             "kappa": _norm(R.dd), "tension": ufl.dot(R.N, R.d),
                             "twist_moment": ufl.dot(R.M, R.d), "L": b["L"]}, points_per_cell)
        L = v["L"][0]
        a = np.sqrt(v["A"] / math.pi)
        return {"s": sig * L, "x": v["x"][:, 0], "y": v["x"][:, 1], "z": v["x"][:, 2], "a": a,
                "U": v["U"], "tension": v["tension"], "N_x": v["N"][:, 0], "N_y": v["N"][:, 1],
                "N_z": v["N"][:, 2], "M_x": v["M"][:, 0], "M_y": v["M"][:, 1], "M_z": v["M"][:, 2],
                "twist_moment": v["twist_moment"], "curvature": v["kappa"],
                "omega_x": v["w"][:, 0], "omega_y": v["w"][:, 1], "omega_z": v["w"][:, 2]}

    def record(self, info, **diagnostics) -> dict:
        """The keyword arguments of a :class:`SolveRecord` for ``info`` (diagnostics on success)."""
        ok = info.converged
        return dict(converged=ok, reason=info.reason, newton_iterations=info.iterations,
                    residual=info.residual, wall_time_s=info.wall_time_s, ndofs=self.ndofs,
                    power_balance=self.power_balance() if ok else {},
                    invariant_spread=self.invariant_spread() if ok else float("nan"), **diagnostics)


class Parameter:
    """One parameter of a :class:`RodProblem` seen by the continuation engine.

    Args:
        rod: the problem (its solver and live vector are used).
        get, set_: read and write the parameter (e.g. a Constant's value).
        accept: turns a converged SNES info into the scene's result, raising
            :class:`SolveError` if it is not physical (default: the rod's check).
    """

    def __init__(self, rod: RodProblem, get, set_, accept=None):
        self.rod = rod
        self.solver = rod.solver
        self._get, self._set, self._accept = get, set_, accept

    def get_param(self) -> float:
        """The parameter's value."""
        return float(self._get())

    def set_param(self, p: float) -> None:
        """Set the parameter."""
        self._set(float(p))

    def vector(self):
        """The live PETSc solution vector."""
        return self.rod.vector

    def solve(self):
        """Newton with the scene's check (raises :class:`SolveError`)."""
        return self.rod.newton()

    def accept(self, info):
        """The result of a converged state (raises :class:`SolveError` if not physical)."""
        if self._accept is not None:
            return self._accept(info)
        self.rod.require_physical(info)
        return info


def _norm(v):
    import ufl
    return ufl.sqrt(ufl.dot(v, v))
