r"""Dimensional (SI) inputs to the dimensionless groups of the physics notes, section 1.

Length :math:`\ell = (\nu^2/g)^{1/3}`, time :math:`\tau = (\nu/g^2)^{1/3}`, speed
:math:`\ell/\tau = (\nu g)^{1/3}`, flow rate :math:`\ell^3/\tau`. Surface tension is scaled
by :math:`\rho\,\ell^2/\tau^2 = \rho\,\nu^{4/3}g^{1/3}` (a force per unit length).
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Scales:
    """Reference scales of a fluid under gravity (SI)."""

    nu: float
    g: float = 9.81

    @property
    def length(self) -> float:
        """(nu^2/g)^(1/3), m."""
        return (self.nu**2 / self.g) ** (1.0 / 3.0)

    @property
    def time(self) -> float:
        """(nu/g^2)^(1/3), s."""
        return (self.nu / self.g**2) ** (1.0 / 3.0)

    @property
    def speed(self) -> float:
        """(nu g)^(1/3), m/s."""
        return (self.nu * self.g) ** (1.0 / 3.0)

    @property
    def flow_rate(self) -> float:
        """length^3/time, m^3/s."""
        return self.length**3 / self.time

    def tension(self, rho: float) -> float:
        """Rho nu^(4/3) g^(1/3), N/m."""
        return rho * self.nu ** (4.0 / 3.0) * self.g ** (1.0 / 3.0)


def to_dimensionless(nu: float, g: float, H: float, a0: float, Q: float,
                     gamma: float = 0.0, rho: float = 1000.0) -> dict:
    """Dimensionless H, a0, U0, Q, gamma from SI values.

    Args:
        nu: kinematic viscosity, m^2/s.
        g: gravity, m/s^2.
        H: fall height, m.
        a0: nozzle radius, m.
        Q: volume flow rate, m^3/s.
        gamma: surface tension, N/m.
        rho: density, kg/m^3 (only used with gamma).
    """
    sc = Scales(nu, g)
    Qd = Q / sc.flow_rate
    a0d = a0 / sc.length
    return {"H": H / sc.length, "a0": a0d, "Q": Qd, "U0": Qd / (math.pi * a0d**2),
            "gamma": gamma / sc.tension(rho) if gamma else 0.0,
            "length_scale_m": sc.length, "time_scale_s": sc.time, "speed_scale_m_s": sc.speed,
            "flow_rate_scale_m3_s": sc.flow_rate}
