r"""The quasi-static dynamics of a thread on a moving belt: the residual :math:`F(y, \dot y) = 0`.

**Dynamics.** Inertia off (the seed's quasi-static limit; physics notes, section 6): at each
instant the balances of section 2 fix the velocity and angular velocity from the current
shape and radius (a linear problem in the rates), and the shape moves with that velocity.
Arc length :math:`s\in[0, L(t)]` from the nozzle labels the centreline :math:`x(s,t)`,
:math:`d = x_s`. Let :math:`W(s,t)` be the speed of the material relative to this
parametrisation; the material velocity is

.. math:: u = x_t|_s + W d .

The arc-length constraint :math:`|x_s| = 1` holds in time iff :math:`W_s = d\cdot u_s = e`
(the axial strain rate), with :math:`W(0) = U_0` because the nozzle point is fixed; the
shear-rigid kinematics :math:`u_s = \omega\times d + e\,d` then reads

.. math:: d_t|_s + W d_s = \omega\times d ,

i.e. :math:`d_s = (\omega\times d - d_t)/W`, which reduces to the steady
:math:`d' = (\omega/U)\times d` when :math:`d_t = 0` (then :math:`W = U`). Mass: a material
element of length :math:`\ell` and section :math:`A` keeps :math:`A\ell`, so
:math:`A_t + (AW)_s = 0`. We write :math:`AW = Q(1+q)`: the flux deviation :math:`q`
obeys :math:`q_s = -A_t/Q`, :math:`q(0) = 0`. The force and moment balances and the
constitutive laws are those of the steady problem with :math:`U\to W` and :math:`A = Q(1+q)/W`.

**Unknowns and conditions.** The 16 fields of :mod:`solver.rod.scenes.dragged` with :math:`U`
read as :math:`W`, the free length :math:`L(t)` and :math:`q`: 18. Nozzle (11, strong):
:math:`x = (0,0,H)`, :math:`d = -e_z`, :math:`W = U_0`, :math:`\omega = 0`, :math:`q = 0`.
Belt (7): :math:`z(L) = 0`, the horizontal no slip :math:`u_{x,y}(L) = (W d + x_t)_{x,y} = (V, 0)`,
the tangency :math:`d_z(L) = 0`, glued :math:`\omega(L) = 0`. The steady state is the one of
:mod:`solver.rod.scenes.dragged` (with :math:`q = 0`).

**Tangency, not the vertical no slip.** With :math:`z(L(t), t) = 0` imposed, the vertical
no slip is :math:`u_z(L) = (W(L) - \dot L)\,d_z(L) = 0`: the time derivative of the
contact constraint. While material is laid (:math:`W(L) > \dot L`) it is the tangency, the
row used. The vertical no slip itself (the row of :func:`solver.rod.conditions.belt`, still
used by the steady scene) gives the pencil one spurious finite eigenvalue, real and
positive, that grows with the mesh (+40, +80, +128, +242 on 8, 12, 16, 24 P3 cells at
H = 1, a0 = U0 = 0.05, V = 0.128, in-plane family; both mass forms): the discrete
image of an infinite eigenvalue with the wrong sign. Shift-and-invert about 0 never saw
it, but a backward-Euler step shorter than 2/lambda amplified it (16 cells, dt = 0.004:
the flux deviation grew from 1e-11 to 8e-4 in 35 steps and Newton failed). With the
tangency the finite spectrum is that of the other rows (the out-of-plane family and the
meander onset are unchanged).

**Moving domain.** On :math:`\sigma = s/L(t)` the time derivative at fixed :math:`s` is
:math:`f_t|_s = f_t|_\sigma - \sigma (L_t/L) f_\sigma`. Writing the collocation residual as
:math:`F(y, \dot y)` with :math:`\dot y = y_t|_\sigma` (linear in :math:`\dot y`) and
linearising about the steady state :math:`\bar y` (:math:`\dot{\bar y} = 0`), a perturbation
:math:`y = \bar y + \epsilon\phi e^{\lambda t}` gives the generalised eigenproblem

.. math:: A\phi = \lambda B\phi,\qquad A = \partial_y F(\bar y, 0),\quad B = -\partial_{\dot y}F(\bar y, 0).

Dirichlet rows are identity rows in :math:`A` and zero rows in :math:`B`; the algebraic
rows (e.g. :math:`x' = Ld`, the force balance) have no :math:`B` part, so the pencil has
many infinite eigenvalues; shift-and-invert (SLEPc, MUMPS) maps them to zero.

This module builds that residual once, composing the rod core
(:class:`solver.rod.problem.RodProblem`, lab frame with time derivatives and the flux
field, the glued belt contact of :mod:`solver.rod.conditions`). With :math:`\dot y = 0`
it is the steady dragged thread of :mod:`solver.rod.scenes.dragged` plus :math:`q = 0`. It is used
by the linear stability (:mod:`solver.rod.scenes.stability`: the pencil at a steady state) and by
the time-dependent belt scene (:mod:`solver.rod.scenes.belt`: time integration).
"""
from __future__ import annotations

from solver.rod import conditions
from solver.rod.fields import STATE as RODSTATE
from solver.rod.model import Thread, check_terms
from solver.rod.problem import Discretisation, RodProblem
from solver.rod.terms import state_equations

#: Components: the 16 rod states (U read as the speed W of the material relative to the
#: arc-length parametrisation), the free length and the flux deviation.
STATE = [*RODSTATE, "L", "q"]
#: The same with the scaled section :math:`\hat A = A U_0/Q` in place of the flux deviation
#: (``mass="area"``): mass is carried by a differential unknown and the speed is algebraic.
AREA_STATE = [*RODSTATE, "L", "A"]
MASS_FORMS = ("flux", "area")
#: The quasi-static dynamics has no inertia (the seed's limit).
ALLOWED_TERMS = ("gravity", "stretching", "bending", "twist", "surface_tension")


#: With ``laid=True`` two global scalars count what the belt has received since t = 0: the
#: laid volume (over Q, so in units of time) and the laid length, carried by rows
#: :math:`\dot V_l = A(L)(W(L) - \dot L)/Q` and :math:`\dot L_l = W(L) - \dot L` (the laying
#: speed). They do not feed back on the thread. The belt scene also switches the contact
#: between two modes (the Constant ``stuck``, 0 or 1; see :mod:`solver.rod.scenes.belt.contact`):
#: laying, with the rows :math:`z(L) = h` and :math:`d_z(L) = d_{z,c}` (the tangency; with the
#: vertical no-slip it replaces, equivalent while material is laid, but regular when the
#: laying speed vanishes), and stuck, with the rows :math:`\dot L = W(L)` (no material passes
#: the contact, which is then a material point moving with the belt) and :math:`z(L) = h`
#: (the vertical no-slip follows). The contact height ``h`` and slope ``dz`` are Constants
#: (0 but after a flat heel is laid, when the new contact keeps the slope it had).
LAID = ["Vl", "Ll"]


class QuasiStaticRod:
    r"""The compiled residual :math:`F(y, \dot y)` of the quasi-static thread on a belt.

    Args:
        thread: the thread (gravity, stretching, bending, twist; surface tension allowed).
        disc: mesh and element.
        V: belt speed (a Constant: :attr:`c`.V).
        petsc_options: PETSc options of the Newton solver (steady solves, time steps).
        laid: also integrate the laid volume and length (:data:`LAID`; the time-dependent
            scene does, the linear stability must not: they add neutral modes).
        mass: ``"flux"`` (unknown q, :math:`AW = Q(1+q)`, :math:`q' = -LA_t/Q`, q(0) = 0)
            or ``"area"`` (unknown :math:`\hat A`,
            :math:`(\hat A\hat W)' = -L\hat A_t/U_0`, :math:`\hat A(0) = 1`): the same
            dynamics, but with the area form the speed W is instantaneous (algebraic), so a
            time integrator can restart from a state whose rates are not consistent (a new
            contact after a touchdown, a belt started at t = 0); the linear stability uses
            the flux form.

    Attributes:
        rod: the :class:`~solver.rod.problem.RodProblem` (``rod.ut`` is :math:`\dot y`).
        F: the residual form (UFL).
    """

    def __init__(self, thread: Thread, disc: Discretisation, V: float = 1.0, petsc_options=None,
                 laid: bool = False, mass: str = "flux"):
        check_terms(thread.terms, required=("gravity", "stretching", "bending", "twist"), allowed=ALLOWED_TERMS)
        if thread.contact != "glued":
            raise ValueError(f"the belt contact is glued; contact={thread.contact!r} is not supported")
        if mass not in MASS_FORMS:
            raise ValueError(f"mass must be one of {', '.join(MASS_FORMS)}, got {mass!r}")
        names = (STATE if mass == "flux" else AREA_STATE) + (LAID if laid else [])
        consts = {"V": float(V), "stuck": 0.0, "h": 0.0, "dz": 0.0}
        rod = self.rod = RodProblem(thread, disc, names, "lab", extra_constants=consts,
                                    time_dependent=True, flux="q" if mass == "flux" else None,
                                    area="A" if mass == "area" else None)
        R, c, b = rod.R, rod.c, rod.bvp
        L = R.L
        U = R.U
        rhs = state_equations(R, thread.terms)
        rhs["L"] = 0.0 * L
        if mass == "flux":
            q = b["q"]
            U_t = c.U0 * rod.at_fixed_s("U")
            A_t = R.Q * rod.at_fixed_s("q") / U - R.Q * (1.0 + q) * U_t / U**2
            rhs["q"] = -L * A_t / R.Q
            dirichlet = {**conditions.nozzle(c), "q": 0.0}
        else:
            Ah, Uh = b["A"], b["U"]
            # (A_hat U_hat)' = -L A_hat_t / U0, with U_hat' from the axial law (rhs["U"])
            rhs["A"] = -(L * rod.at_fixed_s("A") / c.U0 + Ah * rhs["U"]) / Uh
            dirichlet = {**conditions.nozzle(c), "A": 1.0}
        contact = conditions.belt(R, c, c.V)
        # the tangency d_z(L) = 0 on the vertical no slip's carrier (module docstring)
        contact["N2"] = R.d[2]
        if laid:
            ut, i = rod.ut, b.index
            laying = U - ut[i["L"]]                      # W(L) - dL/dt
            for nm in LAID:
                rhs[nm] = 0.0 * b[nm]
            contact["Vl"] = ut[i["Vl"]] - R.A * laying / R.Q
            contact["Ll"] = ut[i["Ll"]] - laying
            height = R.x[2] - c.h
            contact["L"] = (1.0 - c.stuck) * height + c.stuck * laying / c.U0
            contact["N2"] = (1.0 - c.stuck) * (R.d[2] - c.dz) + c.stuck * height
        rod.assemble(rhs, dirichlet, contact, petsc_options)
        self.F = rod.F
        self.bvp, self.c, self.ut, self.solver = b, c, rod.ut, rod.solver

    def set_V(self, V: float) -> None:
        """Change the belt speed (no recompilation)."""
        self.c.V.value = float(V)

    def set_thread(self, thread: Thread) -> None:
        """New H, a0, U0, gamma (no recompilation)."""
        self.rod.set_thread(thread)
