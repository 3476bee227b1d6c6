r"""Boundary conditions of the rod, each a small named function (like the physics terms).

A condition returns the rows it contributes: the nozzle conditions are Dirichlet values at
:math:`\sigma = 0`; the contact conditions are ``name -> g`` with :math:`g = 0` imposed at
:math:`\sigma = 1` through the constant test function of component ``name`` (see
:class:`solver.rod.fem.FirstOrderBVP`). Which component carries which row is bookkeeping
only (each row needs one carrier without a nozzle condition): the no-slip rows ride on the
force components, the rotational rows on the moment components, ``z = 0`` on the free
length, the phase condition on the coiling rate.

Contact models (physics notes, sections 3 and 5):

* :func:`plate` ``glued``: no slip :math:`u = 0` and no rotation :math:`\omega = 0` of the
  laid thread (as in DVR: then :math:`|\kappa(L)| = 1/R`); ``moment_free``:
  :math:`u = 0` and :math:`M = 0` (a smooth, elastica-like touchdown);
* :func:`belt`: glued on a belt moving at :math:`V e_x`: :math:`u = V e_x`, :math:`\omega = 0`;
* :func:`touchdown` :math:`z(L) = 0` and, in the rotating frame, :func:`phase`
  :math:`y(L) = 0` (the coil is invariant under rotation about :math:`e_z`).

The tangency :math:`d\cdot e_z = 0` at the contact is not imposed: the vertical no-slip row
already implies it, and imposing it again makes the Jacobian singular.
"""
from __future__ import annotations

#: Contact models of the plate.
PLATE_CONTACTS = ("glued", "moment_free")


def nozzle(c) -> dict:
    """Dirichlet values at the nozzle: x = (0, 0, H), d = -e_z, U = U0 (scaled 1), omega = 0."""
    return {"x0": 0.0, "x1": 0.0, "x2": c.H, "d0": 0.0, "d1": 0.0, "d2": -1.0,
            "U": 1.0, "w0": 0.0, "w1": 0.0, "w2": 0.0}


def no_slip(R, c, wall_velocity=None) -> dict:
    """u(L) = wall velocity (0 for a plate), scaled by U0, on the force components."""
    slip = R.u if wall_velocity is None else R.u - wall_velocity
    return {f"N{i}": slip[i] / c.U0 for i in range(3)}


def no_rotation(R) -> dict:
    """omega(L) = 0 on the moment components (the laid thread is glued)."""
    return {f"M{i}": R.w[i] for i in range(3)}


def moment_free(R) -> dict:
    """M(L) = 0 (scaled) on the moment components."""
    return {f"M{i}": R.M_hat[i] for i in range(3)}


def blended_rotation(R, blend) -> dict:
    r"""The rotational rows :math:`(1-\lambda)\,\omega + \lambda\,\hat M = 0`.

    :math:`\lambda = 0` is the glued contact and :math:`\lambda = 1` the moment-free one
    (``blend`` is a Constant): continuing in :math:`\lambda` carries a glued coil onto the
    moment-free coil of the same branch, so that the two contact models are compared on one
    state.
    """
    return {f"M{i}": (1.0 - blend) * R.w[i] + blend * R.M_hat[i] for i in range(3)}


def touchdown(R) -> dict:
    """z(L) = 0 on the free length."""
    return {"L": R.x[2]}


def phase(R) -> dict:
    """y(L) = 0 on the coiling rate (fixes the rotation of the coil about e_z)."""
    return {"Om": R.x[1]}


def plate(R, c, blend) -> dict:
    """All contact rows of the coil on a fixed plate (rotating frame; see :func:`blended_rotation`)."""
    return {**no_slip(R, c), **blended_rotation(R, blend), **touchdown(R), **phase(R)}


def belt(R, c, V, Vy=0.0) -> dict:
    """All contact rows of the thread glued on a belt moving at ``V e_x + Vy e_y`` (lab frame).

    A belt moves along e_x (Vy = 0); a substrate under a nozzle that follows a tool path moves
    in any direction of the plane (both Constants).
    """
    import ufl
    return {**no_slip(R, c, ufl.as_vector([V, Vy, 0.0])), **no_rotation(R), **touchdown(R)}


def check_plate_contact(name: str) -> str:
    """Raise ``ValueError`` unless ``name`` is a plate contact model."""
    if name not in PLATE_CONTACTS:
        raise ValueError(f"contact must be one of {', '.join(PLATE_CONTACTS)}, got {name!r}")
    return name
