"""The substrate under the nozzle: the belt's speed in time (a ramp, then constant)."""
from __future__ import annotations

import numpy as np


class BeltSpeed:
    """The belt's speed in time: a C2 smoothstep from V0 to V over ``tau`` from ``t_start``, then V.

    The scene asks its substrate (``BeltSimulation.belt``) for ``velocity(t)`` and
    ``displacement(t)`` in the plane and ``ramp_end``: another object with these (a tool
    path's motion) can take the belt's place.
    """

    def __init__(self, V: float):
        self.V = float(V)
        self.set_ramp(0.0, 0.0, self.V, 0.0)

    def set_ramp(self, t_start: float, tau: float, V0: float, t0: float) -> None:
        """Ramp from V0 at t_start over tau; positions counted from t0."""
        self.t_start, self.tau, self.V0, self.t0 = float(t_start), float(tau), float(V0), float(t0)

    @property
    def ramp_end(self) -> float:
        """When the belt reaches its speed."""
        return self.t_start + self.tau

    def speed(self, t: float) -> float:
        """The belt speed at t."""
        if self.tau <= 0.0 or t >= self.t_start + self.tau:
            return self.V
        x = max(0.0, (t - self.t_start) / self.tau)
        return self.V0 + (self.V - self.V0) * x**3 * (10.0 - 15.0 * x + 6.0 * x**2)

    def position(self, t: float) -> float:
        """How far the belt has moved since t0 (the integral of its speed)."""
        if self.tau <= 0.0:
            return self.V * (t - self.t0)
        x = min(max(0.0, (t - self.t_start) / self.tau), 1.0)
        F = x**4 * (2.5 - 3.0 * x + x**2)               # the integral of the smoothstep, F(1) = 1/2
        return self.V0 * (t - self.t0) + (self.V - self.V0) * (self.tau * F + max(0.0, t - self.t_start - self.tau))

    def velocity(self, t: float) -> tuple[float, float]:
        """The substrate's velocity in the plane: (speed, 0)."""
        return self.speed(t), 0.0

    def displacement(self, t: float) -> tuple[float, float]:
        """How far the substrate has moved since t0: (position, 0)."""
        return self.position(t), 0.0

    def state(self) -> np.ndarray:
        """For a checkpoint."""
        return np.array([self.t_start, self.tau, self.V0, self.t0, self.V])
