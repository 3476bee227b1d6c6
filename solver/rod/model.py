r"""Dimensionless parameters of a viscous thread and the catalogue of physics terms.

Units: length :math:`\ell = (\nu^2/g)^{1/3}`, time :math:`\tau = (\nu/g^2)^{1/3}`, density
:math:`\rho`; so :math:`\nu = g = \rho = 1`. A thread leaves a nozzle of radius ``a0`` at
height ``H`` with speed ``U0``; the flow rate is :math:`Q = \pi a_0^2 U_0`. Surface tension
enters through :math:`\hat\gamma = \gamma/(\rho\,\nu^{4/3} g^{1/3})` (units of the
tension per unit length). Section 1 of the physics notes gives the groups.

The equations (first-order form along the arc length :math:`s`, Eulerian, steady in a frame
rotating at :math:`\Omega e_z`; :math:`A = Q/U`, :math:`I = A^2/(4\pi)`, :math:`J = 2I`):

.. math::

    x' &= d, \qquad d' = \frac{\omega - \Omega e_z}{U}\times d, \\
    U' &= \frac{N\cdot d - \pi\hat\gamma a}{3A}, \qquad
    N' = A\,e_z + A\,\mathrm{acc}, \qquad M' = -d\times N, \\
    \omega' &= \frac{M - (M\cdot d)d}{3I} + \frac{(M\cdot d)\,d}{J},

with :math:`\mathrm{acc} = U U' d + U^2 d' + 2\Omega U\,e_z\times d + \Omega^2 e_z\times(e_z\times x)`
when inertia is on. Terms: ``gravity`` (the :math:`A e_z` in :math:`N'`), ``stretching``
(the axial law), ``bending`` and ``twist`` (the two parts of the :math:`\omega'` law),
``inertia`` (acc), ``surface_tension`` (the :math:`\pi\hat\gamma a` in the axial force).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

#: Every physics term a rod model knows. A case lists the ones it needs.
KNOWN_TERMS = ("gravity", "stretching", "bending", "twist", "inertia", "surface_tension")

#: Contact models at the belt/plate.
CONTACT_MODELS = ("glued", "moment_free")


def check_terms(terms, required=(), allowed=KNOWN_TERMS) -> tuple:
    """Validate a list of physics terms.

    Raises:
        ValueError: an unknown term, a term the model cannot assemble, or a required term
            missing (the model would otherwise be silently incomplete).
    """
    terms = tuple(terms)
    for t in terms:
        if t not in KNOWN_TERMS:
            raise ValueError(f"unknown physics term {t!r}; known terms: {', '.join(KNOWN_TERMS)}")
        if t not in allowed:
            raise ValueError(f"physics term {t!r} is not supported by this model (supported: {', '.join(allowed)})")
    for t in required:
        if t not in terms:
            raise ValueError(f"this model needs the physics term {t!r} (terms given: {', '.join(terms)})")
    if len(set(terms)) != len(terms):
        raise ValueError(f"physics terms listed twice: {terms}")
    return terms


@dataclass(frozen=True)
class Thread:
    """Dimensionless thread parameters (units nu = g = rho = 1).

    Attributes:
        H: nozzle height above the plate or belt.
        a0: nozzle radius.
        U0: exit speed at the nozzle.
        gamma: surface tension (0 when the term is off).
        terms: the physics terms assembled.
        contact: ``"glued"`` (u = 0 and omega = 0 at contact) or ``"moment_free"``
            (u = 0 and M = 0 at contact).
    """

    H: float
    a0: float
    U0: float
    gamma: float = 0.0
    terms: tuple = ("gravity", "stretching", "bending", "twist")
    contact: str = "glued"

    @property
    def Q(self) -> float:
        """Volume flow rate pi a0^2 U0."""
        return math.pi * self.a0**2 * self.U0

    def has(self, term: str) -> bool:
        """Whether ``term`` is assembled."""
        return term in self.terms

    def with_(self, **kw) -> Thread:
        """A copy with some fields changed."""
        return replace(self, **kw)
