r"""Reference solver for steady coiling: the rod equations as a two-point BVP for ``solve_bvp``.

This module is the independent cross-check of the finite-element solver
(:mod:`solver.rod.scenes.steady`): it solves the same strong form with scipy's collocation
solver, sharing only the parameter object :class:`solver.rod.model.Thread`.

Equations (units :math:`\nu = g = \rho = 1`; frame rotating at :math:`\Omega e_z` about the
nozzle axis, in which the shape is steady; :math:`s \in [0, L]` is arc length from the nozzle,
solved on :math:`\sigma = s/L \in [0, 1]` so that :math:`dY/d\sigma = L\,F(Y;\Omega)`).
State :math:`Y = (x, d, U, N, M, \omega)` (16), unknown scalars :math:`p = (\Omega, L)`;
:math:`A = Q/U`, :math:`I = A^2/(4\pi)`, :math:`J = 2I`:

.. math::

    x' &= d, \qquad d' = U^{-1}(\omega - \Omega e_z)\times d, \qquad
    U' = \frac{N\cdot d - \pi\gamma a}{3A}, \\
    N' &= A e_z + A\,\mathrm{acc}, \qquad M' = -d\times N, \qquad
    \omega' = \frac{M - (M\cdot d)d}{3I} + \frac{(M\cdot d)d}{J},

with :math:`\mathrm{acc} = UU'd + U^2 d' + 2\Omega U e_z\times d + \Omega^2 e_z\times(e_z\times x)`
only for the ``inertia`` term and the :math:`\pi\gamma a` only for ``surface_tension``.
Boundary conditions (18 = 16 + 2): at the nozzle :math:`x = (0,0,H)`, :math:`d = -e_z`,
:math:`U = U_0`, :math:`\omega = 0`; at the contact :math:`z = 0`, no-slip
:math:`U d + \Omega e_z\times x = 0`, phase :math:`y = 0` and either :math:`\omega = 0`
(``contact="glued"``) or :math:`M = 0` (``"moment_free"``). Physics notes, sections 2-3;
the model follows Ribe, Proc. R. Soc. A 460, 3223 (2004) and Brun et al., PRL 114, 174501
(2015).

Method. ``scipy.integrate.solve_bvp`` (4th-order Lobatto IIIA collocation with residual
control, Kierzenka & Shampine, ACM TOMS 27, 299, 2001) with the analytic Jacobians
:func:`rhs_jac` and :func:`bc_jac`. The unknowns span many orders of magnitude
(:math:`M \sim 10^{-9}`, :math:`\omega \sim 10`), while ``solve_bvp`` measures the
collocation residual as :math:`|r|/(1 + |f|)` and the boundary residual absolutely. The
solve therefore runs on scaled unknowns :math:`Z = Y/S`, with one constant scale per
vector group (x, d, U, N, M, omega) taken from the starting guess, so ``tol`` is a
relative tolerance for every field. Sign conventions: :math:`e_z` up, gravity
:math:`-A e_z`; :math:`N` is the force exerted on the part :math:`[0, s]` by the part below,
so that :math:`N\cdot d > 0` is tension.

Starting point (:func:`crude_guess`): the exact tension-free vertical thread (physics
notes, section 4) as the stem, ending in a helical heel that tilts from vertical to
horizontal while winding half a turn clockwise onto the coil circle, so that the guess meets
the no-slip and (roughly) the glued conditions at the contact; :math:`\omega`, :math:`M` and
:math:`N` are derived from that shape through the kinematic and constitutive laws. When
Newton fails from there, :func:`solve` continues in :math:`H` from a height where it works
(glued contact) or blends the contact conditions from glued to moment-free.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_bvp
from scipy.optimize import brentq

from solver.rod.model import CONTACT_MODELS, Thread, check_terms

log = logging.getLogger(__name__)

#: Layout of the state vector Y (16 rows).
IX, ID, IU, IN, IM, IW = slice(0, 3), slice(3, 6), 6, slice(7, 10), slice(10, 13), slice(13, 16)
NSTATE = 16
NPARAM = 2  # (Omega, L)
#: Groups sharing one scale, so that rotations about e_z leave the scaling unchanged.
_GROUPS = (slice(0, 3), slice(3, 6), slice(6, 7), slice(7, 10), slice(10, 13), slice(13, 16))

_EZ = np.array([0.0, 0.0, 1.0])

#: The thread of docs/bvp_reference.md and of the tests: stretched 5x (H = 0.5) to 30x
#: (H = 1.4) before the coil, with R_c/a(L) from 2.8 to 7.5.
REFERENCE_THREAD = Thread(H=1.0, a0=0.03, U0=0.005)


# ---------------------------------------------------------------------------------------
# small vectorised helpers: arrays of 3-vectors have shape (3, m)

def _cross(a, b):
    return np.stack((a[1] * b[2] - a[2] * b[1],
                     a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]))


def _skew(a):
    """The cross-product matrices of the columns of ``a``, shape (3, 3, m): ``[:, :, k] @ b = a_k x b``."""
    z = np.zeros_like(a[0])
    return np.array([[z, -a[2], a[1]],
                     [a[2], z, -a[0]],
                     [-a[1], a[0], z]])


def _ez_cross(a):
    """e_z x a for a (3, m)."""
    return np.stack((-a[1], a[0], np.zeros_like(a[0])))


_SKEW_EZ = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # [e_z]_x
_PH = np.diag([1.0, 1.0, 0.0])  # projection on the horizontal plane


def _check(thread: Thread) -> None:
    check_terms(thread.terms, required=("gravity", "stretching", "bending", "twist"))
    if thread.contact not in CONTACT_MODELS:
        raise ValueError(f"unknown contact model {thread.contact!r}; known: {', '.join(CONTACT_MODELS)}")
    if not (thread.H > 0 and thread.a0 > 0 and thread.U0 > 0):
        raise ValueError(f"need H, a0, U0 > 0, got {thread}")
    if thread.gamma and not thread.has("surface_tension"):
        raise ValueError("gamma != 0 but the term 'surface_tension' is not assembled")


# ---------------------------------------------------------------------------------------
# the ODE system

def _rates(Y, Omega, thread: Thread):
    """F(Y; Omega) = dY/ds and the intermediate quantities the Jacobian reuses."""
    Q = thread.Q
    x, d, U, N, M, w = Y[IX], Y[ID], Y[IU], Y[IN], Y[IM], Y[IW]
    A = Q / U
    wr = w - Omega * _EZ[:, None]           # spin relative to the rotating frame
    dd = _cross(wr, d) / U
    Nd = np.einsum("im,im->m", N, d)
    dU = Nd / (3.0 * A)
    if thread.has("surface_tension") and thread.gamma:
        dU = dU - thread.gamma * np.sqrt(math.pi * U / Q) / 3.0
    dN = np.zeros_like(N)
    dN[2] = A
    if thread.has("inertia"):
        acc = (U * dU) * d + U**2 * dd + 2.0 * Omega * U * _ez_cross(d) - Omega**2 * (_PH @ x)
        dN = dN + A * acc
    dM = _cross(N, d)                       # = -d x N
    Md = np.einsum("im,im->m", M, d)
    c = 4.0 * math.pi * U**2 / Q**2         # 1/I = 4 pi/A^2
    dw = c * (M / 3.0 + Md * d / 6.0)       # M_perp/(3I) + (M.d)d/(2I)
    F = np.concatenate((d, dd, dU[None], dN, dM, dw))
    return F, dict(A=A, wr=wr, dd=dd, Nd=Nd, dU=dU, Md=Md, c=c)


def rhs(sigma, Y, p, thread: Thread):
    """dY/dsigma = L F(Y; Omega) for ``solve_bvp`` (vectorised: Y has shape (16, m)).

    Args:
        sigma: mesh points in [0, 1] (unused: the system is autonomous).
        Y: states, shape (16, m) or (16,).
        p: (Omega, L).
        thread: the parameters.
    """
    Y = np.asarray(Y, dtype=float)
    one = Y.ndim == 1
    Y2 = Y[:, None] if one else Y
    F, _ = _rates(Y2, p[0], thread)
    F = p[1] * F
    return F[:, 0] if one else F


def rhs_jac(sigma, Y, p, thread: Thread):
    """Analytic Jacobians of :func:`rhs`: (df/dY of shape (16, 16, m), df/dp of shape (16, 2, m))."""
    Y = np.asarray(Y, dtype=float)
    Omega, L = p[0], p[1]
    Q = thread.Q
    m = Y.shape[1]
    x, d, U, N, M = Y[IX], Y[ID], Y[IU], Y[IN], Y[IM]
    F, k = _rates(Y, Omega, thread)
    wr, dd, dU, Md, c = k["wr"], k["dd"], k["dU"], k["Md"], k["c"]
    J = np.zeros((NSTATE, NSTATE, m))
    Jp = np.zeros((NSTATE, NPARAM, m))
    eye = np.eye(3)[:, :, None]
    # x' = d
    J[IX, ID] = eye
    # d' = (wr x d)/U
    J[ID, ID] = _skew(wr) / U
    J[ID, IW] = -_skew(d) / U
    J[ID, IU] = -dd / U
    dd_dOm = -_ez_cross(d) / U
    Jp[ID, 0] = dd_dOm
    # U' = U (N.d)/(3Q) [- gamma sqrt(pi U/Q)/3]
    J[IU, IN] = U * d / (3.0 * Q)
    J[IU, ID] = U * N / (3.0 * Q)
    J[IU, IU] = k["Nd"] / (3.0 * Q)
    if thread.has("surface_tension") and thread.gamma:
        J[IU, IU] -= thread.gamma * math.sqrt(math.pi / Q) / (6.0 * np.sqrt(U))
    # N' = A e_z (+ A acc)
    J[IN.start + 2, IU] = -Q / U**2
    if thread.has("inertia"):
        # A acc = Q U' d + Q U d' + 2 Omega Q e_z x d - (Q/U) Omega^2 P x
        dUrow = J[IU, :]                                     # dU'/dY, (16, m)
        ddrows = J[ID, :]                                    # dd'/dY, (3, 16, m)
        Jacc = Q * d[:, None, :] * dUrow[None] + Q * U * ddrows
        Jacc[:, ID] += Q * dU * eye + 2.0 * Omega * Q * _SKEW_EZ[:, :, None]
        Jacc[:, IU] += Q * dd + (Q / U**2) * Omega**2 * (_PH @ x)
        Jacc[:, IX] += -(Q / U) * Omega**2 * _PH[:, :, None]
        J[IN] += Jacc
        Jp[IN, 0] = Q * U * dd_dOm + 2.0 * Q * _ez_cross(d) - 2.0 * (Q / U) * Omega * (_PH @ x)
    # M' = N x d
    J[IM, ID] = _skew(N)
    J[IM, IN] = -_skew(d)
    # w' = c U^2-scaled (M/3 + (M.d) d/6), c = 4 pi U^2/Q^2
    J[IW, IM] = c * (eye / 3.0 + np.einsum("im,jm->ijm", d, d) / 6.0)
    J[IW, ID] = c / 6.0 * (Md * eye + np.einsum("im,jm->ijm", d, M))
    J[IW, IU] = 2.0 * F[IW] / U
    J *= L
    Jp[:, 0] *= L
    Jp[:, 1] = F
    return J, Jp


def bc(ya, yb, p, thread: Thread):
    """The 18 boundary residuals (10 at the nozzle, 8 at the contact)."""
    Omega = p[0]
    r = np.empty(NSTATE + NPARAM)
    r[0:3] = ya[IX] - (0.0, 0.0, thread.H)
    r[3:6] = ya[ID] - (0.0, 0.0, -1.0)
    r[6] = ya[IU] - thread.U0
    r[7:10] = ya[IW]
    r[10] = yb[2]                                                # z = 0
    r[11:14] = yb[IU] * yb[ID] + Omega * np.array([-yb[1], yb[0], 0.0])   # u = 0
    r[14:17] = yb[IW] if thread.contact == "glued" else yb[IM]
    r[17] = yb[1]                                                # phase: y(L) = 0
    return r


def bc_jac(ya, yb, p, thread: Thread):
    """Jacobians of :func:`bc`: (d/dya (18, 16), d/dyb (18, 16), d/dp (18, 2))."""
    Omega = p[0]
    Ja = np.zeros((NSTATE + NPARAM, NSTATE))
    Jb = np.zeros((NSTATE + NPARAM, NSTATE))
    Jp = np.zeros((NSTATE + NPARAM, NPARAM))
    Ja[0:3, IX] = np.eye(3)
    Ja[3:6, ID] = np.eye(3)
    Ja[6, IU] = 1.0
    Ja[7:10, IW] = np.eye(3)
    Jb[10, 2] = 1.0
    Jb[11:14, ID] = yb[IU] * np.eye(3)
    Jb[11:14, IU] = yb[ID]
    Jb[11:14, IX] = Omega * _SKEW_EZ
    Jp[11:14, 0] = (-yb[1], yb[0], 0.0)
    Jb[14:17, IW if thread.contact == "glued" else IM] = np.eye(3)
    Jb[17, 1] = 1.0
    return Ja, Jb, Jp


# ---------------------------------------------------------------------------------------
# the crude guess

def free_fall_speed(L: float, U0: float) -> float:
    r"""End speed U_L of the tension-free vertical thread of length L (physics notes, section 4).

    Solves :math:`L = \sqrt{6U_L}\,(\pi/2 - \arcsin\sqrt{U_0/U_L})` for :math:`U_L > U_0`.
    """
    if L <= 0 or U0 <= 0:
        raise ValueError(f"need L > 0 and U0 > 0, got L={L}, U0={U0}")

    def length(UL):
        return math.sqrt(6.0 * UL) * (0.5 * math.pi - math.asin(min(1.0, math.sqrt(U0 / UL)))) - L

    hi = U0 + 2.0 * L**2 / (3.0 * math.pi**2) + L * math.sqrt(U0)
    while length(hi) < 0:
        hi *= 2.0
    return brentq(length, U0, hi, xtol=1e-17, rtol=1e-15, maxiter=300)


def _free_fall_profile(s, U0: float, U_L: float):
    """U(s) and U'(s) of the tension-free vertical thread with end speed U_L."""
    c = math.sqrt(6.0 * U_L)
    th = math.asin(math.sqrt(U0 / U_L)) + np.asarray(s) / c
    return U_L * np.sin(th) ** 2, U_L * np.sin(2.0 * th) / c


def coil_estimates(thread: Thread, c_omega: float = 0.48):
    r"""Rough (Omega, R, U_1) of the coil from the gravitational-regime scaling.

    :math:`U_1` is the free-fall speed over the height H, :math:`a_1 = \sqrt{Q/(\pi U_1)}`
    and :math:`\Omega = c_\Omega (Q^3/a_1^8)^{1/4}` (Ribe 2004), :math:`R = U_1/\Omega`.
    The prefactor ``c_omega`` was fitted to converged solutions (see docs/bvp_reference.md).
    """
    U1 = free_fall_speed(thread.H, thread.U0)
    a1 = math.sqrt(thread.Q / (math.pi * U1))
    Omega = c_omega * (thread.Q**3 / a1**8) ** 0.25
    return Omega, U1 / Omega, U1


def _smootherstep(u):
    return u**3 * (10.0 - 15.0 * u + 6.0 * u**2)


def crude_guess(thread: Thread, sigma=None, R=None, Omega=None, heel_turns: float = 0.5,
                n_dense: int = 4001):
    r"""A starting point (Y, p) for :func:`solve`: a vertical stem with a helical heel.

    Shape (rotating frame, contact at (R, 0, 0), laid clockwise seen from above):

    * heel, the last arc length ``l_h = 2 pi R heel_turns``: tangent
      :math:`d = -\cos\theta\,e_z - \sin\theta\,e_\phi(\phi)` with the tilt
      :math:`\theta = (\pi/2)(3t^2 - 2t^3)` going from vertical to horizontal
      (:math:`t = 0 \to 1`) and the azimuth :math:`\phi = (L - s)/R`, so the heel ends
      tangent to the coil circle with curvature 1/R in the horizontal plane;
    * stem: from the nozzle (0, 0, H) down to the top of the heel, with the horizontal
      offset blended in by a smootherstep (zero slope and curvature at both ends, so
      :math:`\omega(0) = 0` and the stem joins the heel with a vertical tangent).

    Fields: U is the tension-free vertical solution (physics notes, section 4) for the
    total length L, with end speed :math:`U_L`; :math:`\Omega = U_L/R` (no-slip). Then
    :math:`\omega = \Omega(e_z - d_z d) + U d\times d'` (zero at both ends, as the glued
    BCs require), :math:`M = 3I\omega'_\perp + J(\omega'\cdot d)d` and
    :math:`N = 3AU'd + d\times M'` follow by differentiating on a dense mesh.

    Args:
        thread: the parameters.
        sigma: mesh in [0, 1] (default: 201 points graded toward the contact).
        R, Omega: coil radius and rate; defaults from :func:`coil_estimates`. Given one,
            the other follows from U_L = Omega R.
        heel_turns: number of turns of the heel helix.
        n_dense: points of the dense construction mesh.

    Returns:
        (Y, p): states of shape (16, len(sigma)) and p = (Omega, L).
    """
    _check(thread)
    H, Q = thread.H, thread.Q
    Om_est, R_est, U1 = coil_estimates(thread)
    if R is None:
        R = U1 / Omega if Omega is not None else R_est
    lh = 2.0 * math.pi * R * heel_turns
    # heel, integrated back from the contact point
    t = np.linspace(0.0, 1.0, n_dense)
    th = 0.5 * math.pi * (3 * t**2 - 2 * t**3)
    phi = (1.0 - t) * lh / R
    dh = np.stack((-np.sin(th) * -np.sin(phi), -np.sin(th) * np.cos(phi), -np.cos(th)))
    seg = 0.5 * (dh[:, 1:] + dh[:, :-1]) * (lh / (n_dense - 1))
    xh = np.concatenate((np.zeros((3, 1)), np.cumsum(seg, axis=1)), axis=1)
    xh = xh - xh[:, -1:] + np.array([[R], [0.0], [0.0]])
    if xh[2, 0] >= H:
        raise ValueError(f"heel ({xh[2, 0]:.3g} high) does not fit under H = {H}: lower heel_turns")
    # stem, parametrised by depth, then by arc length
    u = np.linspace(0.0, 1.0, n_dense)
    b = _smootherstep(u)
    db = 30.0 * u**2 * (1.0 - u) ** 2
    xs = np.stack((xh[0, 0] * b, xh[1, 0] * b, H - u * (H - xh[2, 0])))
    ds = np.stack((xh[0, 0] * db, xh[1, 0] * db, np.full_like(u, xh[2, 0] - H)))
    ds /= np.linalg.norm(ds, axis=0)
    ls = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(xs, axis=1), axis=0))))
    s_dense = np.concatenate((ls, ls[-1] + t[1:] * lh))
    x_dense = np.concatenate((xs, xh[:, 1:]), axis=1)
    d_dense = np.concatenate((ds, dh[:, 1:]), axis=1)
    L = s_dense[-1]
    # uniform arc-length resampling for the derivatives
    n = 2 * n_dense
    s = np.linspace(0.0, L, n)
    x = np.stack([np.interp(s, s_dense, xi) for xi in x_dense])
    d = np.stack([np.interp(s, s_dense, di) for di in d_dense])
    d /= np.linalg.norm(d, axis=0)
    grad = lambda f: np.gradient(f, s, axis=-1, edge_order=2)  # noqa: E731
    U_L = free_fall_speed(L, thread.U0)
    U, dU = _free_fall_profile(s, thread.U0, U_L)
    Omega = U_L / R
    dd = grad(d)
    w = Omega * (_EZ[:, None] - d[2] * d) + U * _cross(d, dd)
    dw = grad(w)
    A = Q / U
    I = A**2 / (4.0 * math.pi)
    dwd = np.einsum("im,im->m", dw, d)
    M = 3.0 * I * (dw - dwd * d) + 2.0 * I * dwd * d
    N = 3.0 * A * dU * d + _cross(d, grad(M))
    Yd = np.concatenate((x, d, U[None], N, M, w))
    if sigma is None:
        sigma = default_mesh(201)
    Y = np.stack([np.interp(np.asarray(sigma) * L, s, yi) for yi in Yd])
    return Y, np.array([Omega, L])


def default_mesh(n: int, heel: float = 0.15):
    """N points on [0, 1], half of them uniform on the heel [1 - heel, 1], half on the stem.

    (A power-law grading toward sigma = 1 would make the last intervals so small that
    solve_bvp's residual estimate there is swamped by round-off and its refinement runs away.)
    """
    n2 = max(2, n // 2)
    n1 = max(2, n - n2 + 1)
    return np.concatenate((np.linspace(0.0, 1.0 - heel, n1), np.linspace(1.0 - heel, 1.0, n2)[1:]))


# ---------------------------------------------------------------------------------------
# scaled problem handed to solve_bvp

class _Scaled:
    """The BVP in scaled unknowns Z = Y/S, q = p/Sp (see the module docstring)."""

    def __init__(self, thread: Thread, Y, p, blend=None):
        self.thread = thread
        self.blend = blend
        S = np.empty(NSTATE)
        for g in _GROUPS:
            v = np.max(np.linalg.norm(Y[g], axis=0))
            S[g] = v if v > 0 else 1.0
        S[ID] = 1.0
        S[IX] = max(S[0], thread.H)
        self.S = S
        self.Sp = np.abs(np.asarray(p, dtype=float))
        Sm = S[IW] if thread.contact == "glued" else S[IM]
        self.Sbc = np.concatenate((S[IX], S[ID], S[IU:IU + 1], S[IW], S[2:3], S[IU] * np.ones(3),
                                   Sm, S[1:2]))

    def fun(self, sigma, Z, q):
        return rhs(sigma, Z * self.S[:, None], q * self.Sp, self.thread) / self.S[:, None]

    def fun_jac(self, sigma, Z, q):
        J, Jp = rhs_jac(sigma, Z * self.S[:, None], q * self.Sp, self.thread)
        J *= self.S[None, :, None] / self.S[:, None, None]
        Jp *= self.Sp[None, :, None] / self.S[:, None, None]
        return J, Jp

    def bc(self, za, zb, q):
        r = bc(za * self.S, zb * self.S, q * self.Sp, self.thread) / self.Sbc
        if self.blend is not None:      # contact rows (1 - lam) omega/S_omega + lam M/S_M
            lam = self.blend
            r[14:17] = (1.0 - lam) * zb[IW] + lam * zb[IM]
        return r

    def bc_jac(self, za, zb, q):
        Ja, Jb, Jp = bc_jac(za * self.S, zb * self.S, q * self.Sp, self.thread)
        r = 1.0 / self.Sbc[:, None]
        Ja, Jb, Jp = Ja * self.S * r, Jb * self.S * r, Jp * self.Sp * r
        if self.blend is not None:
            Jb[14:17] = 0.0
            Jb[14:17, IW] = (1.0 - self.blend) * np.eye(3)
            Jb[14:17, IM] = self.blend * np.eye(3)
        return Ja, Jb, Jp


@dataclass
class CoilSolution:
    """A steady coil from :func:`solve` (fields like scipy's ``BVPResult``).

    Attributes:
        thread: the parameters solved for.
        Omega: coiling rate Omega_c.
        L: thread length from nozzle to contact.
        R: coil radius, the radial distance of the contact point.
        U_c: contact speed R Omega (equal to U(L) at convergence).
        sigma: mesh s/L, shape (m,).
        Y: states on the mesh, shape (16, m).
        converged: solve_bvp's success flag, and the solution is a coil (Omega > 0,
            0 < R < H, U > 0 everywhere).
        niter: Jacobian evaluations of the final solve_bvp call, summed over its mesh
            refinements (solve_bvp reports no Newton count; it reuses a Jacobian for up to
            a few Newton steps, so this is a lower bound on the steps).
        nodes: final number of mesh nodes.
        wall_time: seconds (for the whole call, including any continuation).
        message: solve_bvp's message (and the continuation path when one was used).
        tol: solve_bvp tolerance used.
        max_rms_residual: largest relative collocation residual on the final mesh.
        sol: the C1 cubic interpolant in sigma of the scaled states (use :meth:`Y_at`).
    """

    thread: Thread
    Omega: float
    L: float
    R: float
    U_c: float
    sigma: np.ndarray
    Y: np.ndarray
    converged: bool
    niter: int
    nodes: int
    wall_time: float
    message: str
    tol: float
    max_rms_residual: float
    sol: object = field(default=None, repr=False)
    scale: np.ndarray = field(default=None, repr=False)

    @property
    def p(self) -> np.ndarray:
        """(Omega, L), the parameter vector of the BVP."""
        return np.array([self.Omega, self.L])

    @property
    def s(self) -> np.ndarray:
        """Arc length on the mesh."""
        return self.sigma * self.L

    def Y_at(self, sigma) -> np.ndarray:
        """States at arbitrary sigma (solve_bvp's cubic interpolant)."""
        return self.sol(np.asarray(sigma)) * self.scale[:, None]

    @property
    def a(self) -> np.ndarray:
        """Thread radius a = sqrt(Q/(pi U)) on the mesh."""
        return np.sqrt(self.thread.Q / (math.pi * self.Y[IU]))

    @property
    def a_c(self) -> float:
        """Thread radius at the contact."""
        return float(self.a[-1])

    def a_of_z(self, z):
        """Radius a as a function of height z (z decreases monotonically along the thread)."""
        zz = self.Y[2]
        return np.interp(z, zz[::-1], self.a[::-1])

    @property
    def curvature(self) -> np.ndarray:
        """|d'| = |(omega - Omega e_z) x d| / U on the mesh."""
        k = _cross(self.Y[IW] - self.Omega * _EZ[:, None], self.Y[ID]) / self.Y[IU]
        return np.linalg.norm(k, axis=0)

    @property
    def axial_moment_invariant(self) -> np.ndarray:
        """(M + x x N) . e_z, constant along s when inertia is off."""
        return self.Y[12] + _cross(self.Y[IX], self.Y[IN])[2]

    def summary(self) -> dict:
        """The scalars, for tables and JSON."""
        return dict(H=self.thread.H, a0=self.thread.a0, U0=self.thread.U0, contact=self.thread.contact,
                    Omega=self.Omega, R=self.R, U_c=self.U_c, L=self.L, a_c=self.a_c,
                    converged=self.converged, niter=self.niter, nodes=self.nodes,
                    wall_time=self.wall_time, tol=self.tol)


def _bvp(thread: Thread, sigma, Y, p, tol, max_nodes, scale=None, blend=None):
    """One solve_bvp call on the scaled problem; returns (raw result, scaling, Newton count)."""
    pb = _Scaled(thread, Y, p, blend)
    if scale is not None:
        pb.S, pb.Sp, pb.Sbc = scale
    count = [0]

    def fun_jac(sg, Z, q):
        count[0] += 1
        return pb.fun_jac(sg, Z, q)

    with np.errstate(all="ignore"):
        r = solve_bvp(pb.fun, pb.bc, sigma, Y / pb.S[:, None], p=np.asarray(p) / pb.Sp,
                      fun_jac=fun_jac, bc_jac=pb.bc_jac, tol=tol, max_nodes=max_nodes, bc_tol=tol)
    return r, pb, count[0]


def _result(thread, r, pb, niter, t0, tol, message) -> CoilSolution:
    Y = r.y * pb.S[:, None]
    p = r.p * pb.Sp
    R = float(np.hypot(Y[0, -1], Y[1, -1]))
    ok = bool(r.success) and bool(np.all(np.isfinite(Y))) and Y[IU].min() > 0
    rmax = float(np.max(r.rms_residuals)) if r.rms_residuals.size else math.nan
    return CoilSolution(thread=thread, Omega=float(p[0]), L=float(p[1]), R=R, U_c=R * float(p[0]),
                        sigma=r.x, Y=Y, converged=ok, niter=niter, nodes=r.x.size,
                        wall_time=time.perf_counter() - t0, message=message or r.message, tol=tol,
                        max_rms_residual=rmax,
                        sol=r.sol, scale=pb.S.copy())


# ---------------------------------------------------------------------------------------
# solves, restarts and continuation

def _as_start(thread: Thread, guess, sigma):
    """(sigma, Y, p) from None (crude guess), a CoilSolution, or a (sigma, Y, p) tuple.

    A CoilSolution for another height is moved to ``thread.H`` by :func:`_move_to_H`.
    ``sigma`` (if not None) is the mesh to restart on.
    """
    if guess is None:
        sg = default_mesh(301) if sigma is None else np.asarray(sigma, dtype=float)
        Y, p = crude_guess(thread, sg)
        return sg, Y, p
    if isinstance(guess, CoilSolution):
        sg = guess.sigma if sigma is None else np.asarray(sigma, dtype=float)
        Y = guess.Y if sigma is None else guess.Y_at(sg)
        return _move_to_H(sg, Y, guess.p, guess.thread.H, thread.H)
    sg, Y, p = guess
    if sigma is not None:
        Y = np.stack([np.interp(sigma, sg, yi) for yi in Y])
        sg = np.asarray(sigma, dtype=float)
    return np.asarray(sg, dtype=float), np.asarray(Y, dtype=float), np.asarray(p, dtype=float)


def _move_to_H(sigma, Y, p, H_old, H_new):
    """Predictor for a change of height: lift the thread by (H_new - H_old)(1 - sigma).

    The heel (sigma near 1) barely moves, the stem is stretched; L grows by the change.
    """
    Y = Y.copy()
    dH = H_new - H_old
    Y[2] += dH * (1.0 - sigma)
    return sigma, Y, np.array([p[0], p[1] + dH])


def _plausible(res: CoilSolution) -> bool:
    """Reject a converged solve on a non-physical branch (Omega <= 0, a coil wider than H)."""
    return res.converged and res.Omega > 0 and 0 < res.R < res.thread.H and res.L > 0 \
        and bool(np.all(res.Y[IU] > 0))


def _attempt(thread, sigma, Y, p, tol, max_nodes, t0, message="", blend=None):
    r, pb, n = _bvp(thread, sigma, Y, p, tol, max_nodes, blend=blend)
    res = _result(thread, r, pb, n, t0, tol, message)
    res.converged = _plausible(res)
    return res


def solve(thread: Thread, guess=None, tol: float = 1e-6, nodes=None, max_nodes: int = 50000,
          continuation: bool = True, path_tol: float = 1e-4, path_max_nodes: int = 4000,
          check: bool = True) -> CoilSolution:
    """Solve for the steady coil.

    Recipe: (1) Newton (solve_bvp) from the start at the loose ``path_tol`` with at most
    ``path_max_nodes`` nodes (a diverging Newton shows up as runaway mesh refinement, so
    the cap makes failures cheap); (2) if that fails and ``continuation`` is on:

    * glued contact: find the nearest anchor height H_a on the ladder H * 1.5^(+-k), 1.0
      where the crude guess converges, then continue in H from H_a to H with the predictor
      :func:`_move_to_H` on a coarse mesh at ``path_tol``, growing the step by 1.5 on
      success and halving it on failure;
    * moment-free contact: solve the glued coil (as above), then blend the contact
      conditions from omega(L) = 0 to M(L) = 0 (:func:`_contact_homotopy`);

    (3) polish at ``tol``, restarting from the loose solution on its own mesh. The crude
    guess is a glued coil in the gravitational regime (H >> R); it converges directly for
    glued contact at all the heights 0.3..2 tried (a0 = 0.02..0.05, U0 = 0.002..0.01), but
    the moment-free coil (R about half the glued one) often needs the homotopy.

    Args:
        thread: parameters.
        guess: None (crude guess), a :class:`CoilSolution` (restart, possibly from another H),
            or a tuple (sigma, Y, p).
        tol: solve_bvp tolerance on the relative collocation residual (also used for the BCs,
            which are scaled too).
        nodes: restart mesh: an int (graded mesh of that size), an array, or None (the
            guess's own mesh; 301 graded nodes for the crude guess).
        max_nodes: solve_bvp's limit for the final solve.
        continuation: allow the homotopy in H when the direct solve fails.
        path_tol, path_max_nodes: tolerance and node cap of the loose solves.
        check: raise :class:`solver.errors.SolveError` if the solve fails (else return the
            unconverged result with ``converged=False``).
    """
    _check(thread)
    t0 = time.perf_counter()
    sigma = default_mesh(nodes) if isinstance(nodes, (int, np.integer)) else nodes
    sg, Y, p = _as_start(thread, guess, sigma)
    loose = max(tol, path_tol)
    res = _attempt(thread, sg, Y, p, loose, path_max_nodes, t0)
    path = ""
    if not res.converged and continuation:
        if thread.contact == "moment_free":
            log.info("direct solve failed (%s): homotopy from the glued contact", res.message)
            res, path = _contact_homotopy(thread, loose, path_max_nodes, t0)
        else:
            log.info("direct solve failed (%s): continuation in H", res.message)
            res, path = _continuation_in_H(thread, loose, path_max_nodes, t0)
    if res.converged and tol < loose:
        res = _attempt(thread, res.sigma, res.Y, res.p, tol, max_nodes, t0)
    if path:
        res.message = f"{res.message} ({path})"
    res.wall_time = time.perf_counter() - t0
    if check and not res.converged:
        from solver.errors import SolveError
        raise SolveError(f"steady coil not found for {thread}: {res.message}", reason=res.message,
                         residual=res.max_rms_residual, iterations=res.niter)
    return res


def _continuation_in_H(thread, path_tol, path_max_nodes, t0, coarse=151):
    """Loose solution at thread.H, continued in H from an anchor height where the crude guess works.

    Anchors are tried nearest first: H * 1.5^k and H / 1.5^k for k = 1..5 (and 1.0).
    """
    H = thread.H
    ladder = sorted({H * 1.5**k for k in range(1, 6)} | {H / 1.5**k for k in range(1, 6)} | {1.0},
                    key=lambda h: abs(math.log(h / H)))
    res = None
    for Ha in ladder:
        th_a = thread.with_(H=Ha)
        sg = default_mesh(301)
        try:
            Y, p = crude_guess(th_a, sg)
        except ValueError:      # heel taller than the thread
            continue
        res = _attempt(th_a, sg, Y, p, path_tol, path_max_nodes, t0)
        if res.converged:
            break
    if res is None or not res.converged:
        return _failed(res, "no anchor height on the ladder converged from the crude guess"), ""
    path = [res.thread.H]
    step = 0.25 * min(H, res.thread.H)
    cur = res
    while abs(cur.thread.H - H) > 1e-12 * H:
        Hn = cur.thread.H + math.copysign(min(step, abs(H - cur.thread.H)), H - cur.thread.H)
        th_n = thread.with_(H=Hn)
        sg, Y, p = _as_start(th_n, cur, default_mesh(coarse))
        nxt = _attempt(th_n, sg, Y, p, path_tol, path_max_nodes, t0)
        if nxt.converged:
            cur = nxt
            path.append(Hn)
            step *= 1.5
        else:
            step *= 0.5
            if step < 1e-3 * H:
                return _failed(nxt, f"continuation in H stalled at H={cur.thread.H:.6g}"), ""
    return cur, "continuation in H along " + ", ".join(f"{h:.4g}" for h in path)


def _contact_homotopy(thread, path_tol, path_max_nodes, t0):
    """Moment-free coil reached from the glued one.

    The three contact rows are blended, (1 - lam) omega(L)/S_omega + lam M(L)/S_M = 0, and
    lam goes from 0 (glued) to 1 (moment-free) with step control (start 0.25, x1.5 / x0.5).
    """
    glued = solve(thread.with_(contact="glued"), tol=path_tol, path_tol=path_tol,
                  path_max_nodes=path_max_nodes, check=False)
    if not glued.converged:
        return _failed(glued, "glued start of the contact homotopy failed"), ""
    cur, lam, step, lams = glued, 0.0, 0.25, []
    while lam < 1.0:
        ln = min(1.0, lam + step)
        nxt = _attempt(glued.thread, cur.sigma, cur.Y, cur.p, path_tol, path_max_nodes, t0, blend=ln)
        if nxt.converged:
            cur, lam = nxt, ln
            lams.append(ln)
            step *= 1.5
        else:
            step *= 0.5
            if step < 1e-3:
                return _failed(nxt, f"contact homotopy stalled at lambda={lam:.4g}"), ""
    res = _attempt(thread, cur.sigma, cur.Y, cur.p, path_tol, path_max_nodes, t0)
    note = f"; glued: {glued.message}" if "(" in glued.message else ""
    return res, ("homotopy glued -> moment-free contact, lambda = "
                 + ", ".join(f"{v:.3g}" for v in lams) + note)


def _failed(res, why):
    res.converged = False
    res.message = f"{why}; last solve_bvp: {res.message}"
    return res


def continue_in_H(thread: Thread, H_values, start=None, tol: float = 1e-6, nodes=101,
                  max_nodes: int = 50000, check: bool = True):
    """Solutions along the heights ``H_values``, each restarted from the previous one.

    Each restart moves the previous solution to the new height (:func:`_move_to_H`) and
    interpolates it onto a fresh ``nodes`` mesh (coarse by default, letting solve_bvp's
    own refinement rebuild the heel resolution), with no further continuation.

    Args:
        thread: parameters (its H is ignored).
        H_values: heights in order.
        start: a solution to start from (default: :func:`solve` at ``H_values[0]``).
        tol, max_nodes, check: as in :func:`solve`.
        nodes: restart mesh size (int) or array.

    Returns:
        list of :class:`CoilSolution` (``wall_time`` of each is its own restart).
    """
    out = []
    prev = start
    for H in H_values:
        th = thread.with_(H=float(H))
        if prev is None:
            prev = solve(th, tol=tol, max_nodes=max_nodes, check=check)
        else:
            prev = solve(th, guess=prev, tol=tol, nodes=nodes, max_nodes=max_nodes,
                         continuation=False, check=check)
        out.append(prev)
    return out


if __name__ == "__main__":
    # the numbers of docs/bvp_reference.md
    from solver.reference.bvp_report import report
    report()
