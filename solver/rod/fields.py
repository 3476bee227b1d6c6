r"""The rod's fields as UFL expressions, in the frame a scene needs.

The sixteen states of every rod scene are the components ``x0..x2`` (centreline),
``d0..d2`` (unit tangent), ``U`` (axial speed, scaled by :math:`U_0`), ``N0..N2`` (force on
the part above, scaled by :math:`Q`), ``M0..M2`` (moment, scaled by :math:`Q a_0`) and
``w0..w2`` (angular velocity of the sections) of a :class:`~solver.rod.fem.FirstOrderBVP`,
plus the scene's global scalars (the free length ``L`` always; the coiling rate ``Om`` in the
rotating frame; the flux deviation ``q`` of the quasi-static dynamics).

:func:`rod_fields` turns them into physical quantities: :math:`A = Q/U` (or
:math:`Q(1+q)/U`), :math:`a`, :math:`I = A^2/4\pi`, :math:`J = 2I`, and the two
frame-dependent ones, the tangent's derivative :math:`d'` and the lab velocity :math:`u`:

* ``rotating`` (steady in the frame turning at :math:`\Omega e_z`):
  :math:`d' = ((\omega - \Omega e_z)/U)\times d`, :math:`u = U d + \Omega e_z\times x`;
* ``lab`` (steady): :math:`d' = (\omega/U)\times d`, :math:`u = U d`;
* ``lab`` with time derivatives at fixed arc length (the quasi-static dynamics of
  :mod:`solver.rod.quasistatic`): :math:`d' = (\omega\times d - d_t)/U`,
  :math:`u = U d + x_t`.
"""
from __future__ import annotations

import math
from types import SimpleNamespace

#: The sixteen rod states, in block order.
STATE = ("x0", "x1", "x2", "d0", "d1", "d2", "U", "N0", "N1", "N2", "M0", "M1", "M2", "w0", "w1", "w2")

FRAMES = ("rotating", "lab")


def constants(bvp, thread, **extra) -> SimpleNamespace:
    """The thread's parameters as dolfinx Constants (changed later without recompiling).

    ``H, U0, a0, gamma`` from ``thread``, plus the scene's own (``extra``: name -> value).
    """
    c = SimpleNamespace(H=bvp.constant(thread.H), U0=bvp.constant(thread.U0), a0=bvp.constant(thread.a0),
                        gamma=bvp.constant(thread.gamma))
    for k, v in extra.items():
        setattr(c, k, bvp.constant(v))
    return c


def set_thread_constants(c, thread) -> None:
    """Load H, U0, a0, gamma of ``thread`` into the constants ``c``."""
    for k in ("H", "U0", "a0", "gamma"):
        getattr(c, k).value = getattr(thread, k)


def rod_fields(bvp, c, frame: str, rates=None, flux=None, area=None) -> SimpleNamespace:
    r"""The physical fields of the rod in ``frame`` (see the module docstring).

    Args:
        bvp: the discretisation; its components include :data:`STATE` and ``L`` (and ``Om``
            in the rotating frame).
        c: the constants (:func:`constants`).
        frame: ``"rotating"`` or ``"lab"``.
        rates: ``{"x": x_t, "d": d_t}`` at fixed arc length (lab frame only): the unsteady
            terms of the quasi-static dynamics.
        flux: the flux deviation :math:`q` (UFL scalar): :math:`A = Q(1+q)/U`.
        area: the scaled section :math:`\hat A` (UFL scalar): :math:`A = (Q/U_0)\hat A`
            (then the speed is an instantaneous, algebraic unknown).

    Returns:
        a namespace with ``x, d, U, N, M, w, Om, L, ez, A, a, I, J, gamma, pi, Q, scales,
        dd`` (the tangent's derivative d') and ``u`` (the lab velocity).
    """
    import ufl

    if frame not in FRAMES:
        raise ValueError(f"unknown frame {frame!r}; frames: {', '.join(FRAMES)}")
    if rates is not None and frame != "lab":
        raise ValueError("time derivatives are taken in the lab frame")
    b = bvp
    Q = math.pi * c.a0**2 * c.U0
    Nsc, Msc = Q, Q * c.a0
    vec = ufl.as_vector
    x = vec([b["x0"], b["x1"], b["x2"]])
    d = vec([b["d0"], b["d1"], b["d2"]])
    U = c.U0 * b["U"]
    N = Nsc * vec([b["N0"], b["N1"], b["N2"]])
    M = Msc * vec([b["M0"], b["M1"], b["M2"]])
    w = vec([b["w0"], b["w1"], b["w2"]])
    ez = ufl.as_vector([0.0, 0.0, 1.0])
    if area is not None:
        A = Q / c.U0 * area
    else:
        A = Q / U if flux is None else Q * (1.0 + flux) / U
    R = SimpleNamespace(x=x, d=d, U=U, N=N, M=M, w=w, L=b["L"], ez=ez, A=A, a=ufl.sqrt(A / math.pi),
                        I=A**2 / (4 * math.pi), J=A**2 / (2 * math.pi), gamma=c.gamma, pi=math.pi, Q=Q,
                        scales=(c.U0, Nsc, Msc), M_hat=vec([b["M0"], b["M1"], b["M2"]]))
    if frame == "rotating":
        R.Om = b["Om"]
        R.dd = ufl.cross((w - R.Om * ez) / U, d)
        R.u = U * d + R.Om * ufl.cross(ez, x)
    else:
        R.Om = 0.0
        R.dd = ufl.cross(w / U, d)
        R.u = U * d
        if rates is not None:
            R.dd = R.dd - rates["d"] / U
            R.u = R.u + rates["x"]
    return R
