r"""Backward-Euler runs of the quasi-static dynamics from the steady dragged thread.

:class:`QuasiStaticStepper` takes backward-Euler steps of the nonlinear residual
:math:`F(y, (y - y^n)/\Delta t) = 0` (each step a Newton solve of the full problem, the
contact moving, :math:`L(t)` an unknown); :func:`simulate` runs it from the perturbed steady
dragged thread, with step halving on failure and a penetration monitor. They are the
independent time-domain check of the meander stability (:mod:`solver.rod.scenes.onset`,
``dragged_sweep``); the belt scene proper, with its contact model and error-controlled
steps, is :mod:`solver.rod.scenes.belt`.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from solver.errors import SolveError
from solver.rod.scenes.stability import MeanderStability


class QuasiStaticStepper:
    r"""Backward-Euler time stepping of the quasi-static dynamics, :math:`F(y, (y - y^n)/\Delta t) = 0`.

    The residual is the one of :class:`MeanderStability` with the time derivative replaced by
    a backward difference, so each step is a Newton solve of the full nonlinear problem (the
    contact moves, L(t) is an unknown). Small out-of-plane perturbations of the steady state
    then grow or decay at the rate whose backward-Euler image is
    :math:`\lambda_{\Delta t} = -\ln(1 - \lambda\Delta t)/\Delta t`: an independent check of
    the eigen-solve, and the issue's fallback for V_c.

    Args:
        stab: the stability problem, with its steady state loaded (:meth:`~MeanderStability.steady_solve`).
        dt: time step.
    """

    def __init__(self, stab: MeanderStability, dt: float, petsc_options=None):
        import ufl
        from dolfinx import fem

        from solver.numerics.snes import SNESSolver

        self.stab = stab
        b = stab.bvp
        self.u_old = fem.Function(b.V)
        self.dt = b.constant(dt)
        F = ufl.replace(stab.F, {stab.ut: (b.u - self.u_old) / self.dt})
        J = ufl.derivative(F, b.u, ufl.TrialFunction(b.V))
        self.solver = SNESSolver(fem.form(F), fem.form(J), b.u, b.bcs, None, petsc_options)
        self.steady = b.u.x.array.copy()

    def perturb(self, amplitude: float, vector: np.ndarray | None = None) -> None:
        r"""Add an out-of-plane perturbation to the steady state.

        Without ``vector``: a smooth generic one, a lateral tilt of the tangent
        :math:`\delta d_y = \sigma^2` with :math:`\delta y = L\sigma^3/3` (zero at the nozzle), scaled
        to ``amplitude`` in y at the contact. With ``vector`` (dofs of the out-of-plane family):
        its real part, scaled so that its largest entry is ``amplitude``.
        """
        b = self.stab.bvp
        arr = self.steady.copy()
        if vector is None:
            sig = b.V.tabulate_dof_coordinates()[:, 0]
            L = arr.reshape(-1, b.n)[0, b.index["L"]]
            blk = arr.reshape(-1, b.n)
            blk[:, b.index["d1"]] += amplitude * 3.0 / L * sig**2
            blk[:, b.index["x1"]] += amplitude * sig**3
            arr = blk.ravel()
        else:
            v = np.real(vector)
            arr[self.stab.rows["out"]] += amplitude * v / np.max(np.abs(v))
        b.u.x.array[:] = arr

    def observe(self) -> float:
        """Lateral position y of the contact point."""
        return float(self.stab.bvp.values()[-1, self.stab.bvp.index["x1"]])

    def run(self, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """``steps`` backward-Euler steps; returns (t, y_contact)."""
        b = self.stab.bvp
        dt = float(self.dt.value)
        t, y = [0.0], [self.observe()]
        for k in range(steps):
            self.u_old.x.array[:] = b.u.x.array
            self.solver.solve()
            t.append((k + 1) * dt)
            y.append(self.observe())
        return np.array(t), np.array(y)


@dataclass
class MeanderRun:
    """A nonlinear quasi-static run from the perturbed steady state (see :func:`simulate`)."""

    V: float
    t: np.ndarray
    x_contact: np.ndarray
    y_contact: np.ndarray
    U_contact: np.ndarray
    z: np.ndarray
    a_mean: np.ndarray
    U_contact_mean: float
    y_amplitude: float
    frequency: float
    steps: int
    rejected: int
    wall_time_s: float
    min_z: float = 0.0


def simulate(stab: MeanderStability, V: float, t_end: float, dt: float, amplitude: float = 1e-3,
             average_from: float = 0.5, nz: int = 60, penetration: float = 1e-3) -> MeanderRun:
    r"""Backward-Euler run of the nonlinear quasi-static dynamics at belt speed V.

    Starts from the steady dragged thread plus the generic out-of-plane tilt of
    :meth:`QuasiStaticStepper.perturb`; below V_c it grows into a finite-amplitude pattern.
    Newton starts each step from the secant extrapolation of the last two states; a failed
    step is retried with half the step (the previous state is kept); the step grows back
    after five good steps. Over the last ``1 - average_from`` of the run it
    time-averages the radius :math:`a(z) = \sqrt{A/\pi}`, :math:`A = Q(1+q)/W`, at fixed
    heights, and the arrival speed W(L) (the seed's Fig. 2: is a(z) that of steady
    coiling?). ``frequency`` is from the zero crossings of the contact's lateral position.
    ``min_z`` is the lowest point of the hanging thread over the run: the model has one
    contact point and does not keep the rest of the thread above the belt, so the run stops
    with an error once the thread dips below ``-penetration * H`` (a second touchdown).

    Raises:
        SolveError: the step had to be cut below dt/64, or the thread touched the belt a
            second time.
    """
    t_start = time.perf_counter()
    stab.steady_solve(V)
    ts = QuasiStaticStepper(stab, dt)
    ts.perturb(amplitude)
    b = stab.bvp
    i = b.index
    th = stab.thread
    t_end = float(t_end)
    zg = np.linspace(0.05 * th.H, 0.95 * th.H, nz)
    acc = np.zeros(nz)
    wsum, usum = 0.0, 0.0
    t, h, good, rejected = 0.0, dt, 0, 0
    T, X, Y, UL = [0.0], [], [], []
    zlow = [0.0]

    def record():
        v = b.values()
        zlow[0] = min(zlow[0], float(v[:-1, i["x2"]].min()))
        X.append(v[-1, i["x0"]])
        Y.append(v[-1, i["x1"]])
        UL.append(v[-1, i["U"]] * th.U0)
        return v

    record()
    prev, h_prev = None, None
    while t < t_end - 1e-9 * dt:
        h = min(h, t_end - t)
        ts.dt.value = h
        now = b.u.x.array.copy()
        ts.u_old.x.array[:] = now
        if prev is not None:
            # secant predictor: Newton starts from the extrapolated state
            b.u.x.array[:] = now + (h / h_prev) * (now - prev)
        info = ts.solver.solve(raise_on_failure=False)
        if not info.converged:
            b.u.x.array[:] = now
            rejected += 1
            h *= 0.5
            good = 0
            if h < dt / 64:
                b.u.x.array[:] = ts.steady
                raise SolveError(f"meander run at V={V:.5g}: Newton failed even with dt={h:.3g} at t={t:.4g} "
                                 f"(lowest point of the hanging thread so far z={zlow[0]:.3g}, lateral contact "
                                 f"position {Y[-1]:.3g})", info.reason, info.residual, info.iterations)
            continue
        t += h
        prev, h_prev = now, h
        T.append(t)
        v = record()
        if zlow[0] < -penetration * th.H:
            b.u.x.array[:] = ts.steady
            raise SolveError(f"meander run at V={V:.5g}: at t={t:.4g} the hanging thread dips through the belt "
                             f"(z={zlow[0]:.3g}): a second touchdown, outside the one-contact model",
                             "PENETRATION", float("nan"), 0)
        if t >= average_from * t_end:
            W = v[:, i["U"]] * th.U0
            A = th.Q * (1.0 + v[:, i["q"]]) / W
            z = v[:, i["x2"]]
            o = np.argsort(z)
            acc += h * np.interp(zg, z[o], np.sqrt(A[o] / np.pi))
            usum += h * UL[-1]
            wsum += h
        good += 1
        if good >= 5 and h < dt:
            h, good = min(2 * h, dt), 0
    b.u.x.array[:] = ts.steady
    T, Y = np.array(T), np.array(Y)
    late = T >= average_from * t_end
    yl = Y[late] - Y[late].mean()
    cross = np.nonzero(np.sign(yl[:-1]) * np.sign(yl[1:]) < 0)[0]
    Tl = T[late]
    freq = float(np.pi * (len(cross) - 1) / (Tl[cross[-1]] - Tl[cross[0]])) if len(cross) > 2 else float("nan")
    return MeanderRun(V, T, np.array(X), Y, np.array(UL), zg, acc / max(wsum, 1e-300), usum / max(wsum, 1e-300),
                      float(0.5 * np.ptp(Y[late])), freq, len(T) - 1, rejected, time.perf_counter() - t_start,
                      zlow[0])
