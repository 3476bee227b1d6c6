r"""The geometrical model (GM) of the fluid-mechanical sewing machine.

Brun, Audoly, Ribe, Eaves & Lister, "Liquid ropes: a geometrical model for thin viscous
jet instabilities", PRL 114, 174501 (2015), eqs. (1), (4)-(6). Lengths are scaled by the
steady-coiling radius :math:`R_c`, the arc length of the trace is :math:`s = U_c t` and the
only parameter is :math:`v = V/U_c \in [0, 1]`.

No-slip at the contact point (seed eq. 1): :math:`\mathbf r' = \mathbf t + v\,\mathbf e_x`,
the belt moving at :math:`+V\mathbf e_x`. With polar coordinates :math:`(r, \psi)` of the
contact point, :math:`\theta` the angle of the tangent from :math:`\mathbf e_x` and
:math:`\phi = \theta - \psi`:

.. math::

    r' = \cos(\theta - \psi) + v\cos\psi, \qquad
    r\,\psi' = \sin(\theta - \psi) - v\sin\psi, \qquad
    \theta' = \kappa(r, \theta - \psi).

The polar form is singular at :math:`r = 0`; the equivalent Cartesian form
:math:`x' = \cos\theta + v`, :math:`y' = \sin\theta`,
:math:`\theta' = \kappa(r, \theta - \operatorname{atan2}(y, x))` is regular and is the one
integrated (:mod:`solver.gm.kernels`). The trace on the belt at time ``t`` is
:math:`\mathbf q(s, t) = \mathbf r(s) + v\,(t - s)\,\mathbf e_x` (seed eq. 4).

Checks written into the tests: at :math:`v = 0` the circle :math:`r = 1`,
:math:`\phi = \pi/2` is an orbit (:math:`\kappa(1, \pi/2) = 1 = \sin\phi / r`) of period
:math:`2\pi`; the straight pattern :math:`\mathbf t = -\mathbf e_x`, :math:`\mathbf r' = 0`
exists only at :math:`v = 1`, where every point of the x axis with :math:`\theta = \pi` is
a fixed point (:math:`\sin\phi = 0` there), so for :math:`v \to 1^-` the meanders shrink
onto the axis point the drift selects, which is close to the origin: their orbits pass
within a small distance of :math:`r = 0`, where the Jacobian is :math:`O(r^{-1/2})`.

Symmetry: the mirror :math:`R: (x, y, \theta) \mapsto (x, -y, -\theta)` maps orbits to
orbits when :math:`\kappa` is odd in :math:`\phi`, and so does the shift
:math:`\theta \to \theta + 2\pi`. A *symmetric* orbit satisfies
:math:`u(s + T/2) = R\,u(s) + 2\pi k\,e_\theta`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from solver.gm import kernels
from solver.gm.curvature import CurvatureLaw, seed_law

#: linear part of the mirror map R
MIRROR = np.diag([1.0, -1.0, -1.0])


def check_v(v) -> float:
    """Validate the belt speed ratio v = V/U_c (a real number in [0, 1])."""
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
        raise ValueError(f"v must be a number in [0, 1], got {v!r}")
    v = float(v)
    if not (0.0 <= v <= 1.0):
        raise ValueError(f"v must be in [0, 1], got {v!r}")
    return v


@dataclass(frozen=True)
class GM:
    """One instance of the geometrical model: belt speed ratio ``v`` and curvature law."""

    v: float
    law: CurvatureLaw = field(default_factory=seed_law)

    def __post_init__(self):
        object.__setattr__(self, "v", check_v(self.v))

    def with_v(self, v: float) -> GM:
        """The same model at another v."""
        return GM(v, self.law)

    def rhs(self, u) -> np.ndarray:
        """Cartesian right-hand side at state u = (x, y, theta)."""
        f = np.empty(3)
        kernels.rhs(np.asarray(u, float), self.v, self.law.code, self.law.params, f)
        return f

    def jac(self, u) -> np.ndarray:
        """Jacobian df/du of the Cartesian form."""
        f = np.empty(3)
        J = np.empty((3, 3))
        kernels.rhs_jac(np.asarray(u, float), self.v, self.law.code, self.law.params, f, J)
        return J

    def rhs_polar(self, w) -> np.ndarray:
        """Polar right-hand side at w = (r, psi, theta), r > 0 (seed eqs. 5a-c)."""
        r, psi, th = (float(c) for c in w)
        if r <= 0.0:
            raise ValueError("the polar form is singular at r = 0; use the Cartesian form")
        phi = th - psi
        k = self.law(r, phi)
        return np.array([np.cos(phi) + self.v * np.cos(psi),
                         (np.sin(phi) - self.v * np.sin(psi)) / r,
                         float(k)])


def to_polar(u) -> np.ndarray:
    """(x, y, theta) -> (r, psi, theta)."""
    x, y, th = u
    return np.array([np.hypot(x, y), np.arctan2(y, x), th])


def from_polar(w) -> np.ndarray:
    """(r, psi, theta) -> (x, y, theta)."""
    r, psi, th = w
    return np.array([r * np.cos(psi), r * np.sin(psi), th])


def mirror(u, k: int = 0) -> np.ndarray:
    """The mirror image (x, -y, -theta + 2 pi k) of a state."""
    return np.array([u[0], -u[1], -u[2] + 2 * np.pi * k])


def trace(traj: np.ndarray, s: np.ndarray, v: float, t: float | None = None) -> np.ndarray:
    """Deposited trace q(s, t) = r(s) + v (t - s) e_x of a contact-point history.

    Args:
        traj: (n, >=2) contact-point positions r(s).
        s: (n,) arc lengths of the rows.
        v: belt speed ratio.
        t: observation time (in units R_c/U_c); default: the last s (the current contact).
    """
    t = s[-1] if t is None else t
    q = np.array(traj[:, :2], float, copy=True)
    q[:, 0] += v * (t - s)
    return q
