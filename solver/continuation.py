r"""Parameter continuation for problems solved by :class:`solver.snes.SNESSolver`.

Two methods:

* **natural** continuation: step the parameter, re-solve from the previous solution; a
  failed step is halved (down to ``min_step``) before giving up;
* **pseudo-arclength** (Keller): the parameter :math:`p` becomes an unknown and the
  corrector solves :math:`F(y, p) = 0` together with
  :math:`\langle t_y, y - y_0\rangle + t_p (p - p_0) = \Delta s`, by block elimination
  (bordering) with the PETSc Jacobian: :math:`J z_1 = -F`, :math:`J z_2 = -F_p`,
  :math:`\delta p = -(g + \langle t_y, z_1\rangle)/(t_p + \langle t_y, z_2\rangle)`,
  :math:`\delta y = z_1 + \delta p\, z_2`. :math:`F_p` is a forward difference (the
  parameters continued here enter the residual linearly or smoothly). The inner product is
  weighted, :math:`\langle a, b\rangle = a\cdot b / n`, so the state and the parameter weigh
  alike (``state_weight`` < 1 measures the step mostly in the parameter). It follows
  curves through folds in :math:`p`.

A problem plugs in through a small adapter with ``get_param``, ``set_param``, ``vector``
(the live PETSc solution vector), ``solver`` (an :class:`~solver.snes.SNESSolver`) and
``accept(info)`` (turn a converged state into a result, raising if it is not physical).
"""
from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from petsc4py import PETSc

from solver.errors import SolveError

log = logging.getLogger(__name__)


class Continuable(Protocol):
    """What a problem provides to be continued."""

    solver: object

    def get_param(self) -> float:
        """The continued parameter's current value."""

    def set_param(self, p: float) -> None:
        """Set the continued parameter (a Constant of the compiled forms)."""

    def vector(self) -> PETSc.Vec:
        """The live PETSc solution vector."""

    def accept(self, info):
        """Turn a converged state into a result; raise SolveError if it is not physical."""


def natural_step(prob: Continuable, p_target: float, *, min_fraction: float = 1.0 / 256,
                 on_substep: Callable | None = None, previous: tuple | None = None):
    """Move from the current converged state to ``p_target``, halving failed steps.

    ``previous = (p_prev, x_prev)``, a converged neighbour, turns the first try's initial
    guess into the secant extrapolation (fewer Newton iterations along a smooth curve).

    Returns:
        (result, number of Newton iterations spent).

    Raises:
        SolveError: when even a step of ``min_fraction`` of the distance fails; the last
            converged state and parameter are restored.
    """
    p0 = prob.get_param()
    frac, done, total_its = 1.0, 0.0, 0
    last_err = None
    result = None
    while done < 1.0 - 1e-14:
        f = min(frac, 1.0 - done)
        p_try = p0 + (done + f) * (p_target - p0)
        keep = prob.vector().copy()
        if previous is not None and done == 0.0 and previous[0] != p0:
            # secant predictor x + (x - x_prev) (p_try - p0)/(p0 - p_prev)
            dx = keep.copy()
            dx.axpy(-1.0, previous[1])
            prob.vector().axpy((p_try - p0) / (p0 - previous[0]), dx)
            dx.destroy()
        prob.set_param(p_try)
        try:
            info = prob.solver.solve(raise_on_failure=True)
            total_its += info.iterations
            result = prob.accept(info)
        except SolveError as e:
            last_err = e
            keep.copy(prob.vector())
            prob.set_param(p0 + done * (p_target - p0))
            frac = f / 2.0
            log.debug("continuation: step to p=%.6g failed (%s); halving", p_try, e.reason)
            if frac < min_fraction:
                raise SolveError(f"continuation stalled at p={p0 + done * (p_target - p0):.6g} "
                                 f"on the way to {p_target:.6g} (step halved to {f:.3g} of the distance)",
                                 last_err.reason, last_err.residual, last_err.iterations) from None
            continue
        finally:
            keep.destroy()
        done += f
        if on_substep is not None:
            on_substep(prob.get_param(), result)
        if info.iterations <= 4:
            frac = min(1.0, 2.0 * f)
    return result, total_its


@dataclass
class ArclengthOptions:
    """Step control of pseudo-arclength continuation."""

    ds: float = 0.05
    ds_min: float = 1e-5
    ds_max: float = 0.2
    max_newton: int = 12
    tol: float = 1e-9
    fd_eps: float = 1e-7
    state_weight: float = 1.0


class Arclength:
    """Pseudo-arclength continuation of ``prob`` in its parameter.

    Args:
        prob: the problem (converged at its current parameter).
        options: step control.
    """

    def __init__(self, prob: Continuable, options: ArclengthOptions | None = None):
        self.prob = prob
        self.opt = options or ArclengthOptions()
        s = prob.solver
        self.ksp = PETSc.KSP().create(s.A.getComm())
        self.ksp.setOptionsPrefix(s.prefix + "arc_")
        self._arc_opts = {"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "mumps",
                          "mat_mumps_icntl_14": 200}
        self._configure()
        v = prob.vector()
        self.n = v.getSize()
        self.F = v.duplicate()
        self.Fp = v.duplicate()
        self.z1 = v.duplicate()
        self.z2 = v.duplicate()
        self.ty = None
        self.tp = 0.0

    def _configure(self):
        """(Re)configure the bordering KSP; options are removed again after reading them."""
        opts = PETSc.Options()
        pre = self.prob.solver.prefix + "arc_"
        for k, v in self._arc_opts.items():
            opts[pre + k] = v
        self.ksp.setOperators(self.prob.solver.A)
        self.ksp.setFromOptions()
        for k in self._arc_opts:
            opts.delValue(pre + k)

    def _dot(self, a, b) -> float:
        return self.opt.state_weight * a.dot(b) / self.n

    def _residual(self, x, out):
        self.prob.solver._residual(None, x, out)

    def initial_tangent(self, direction: float = 1.0) -> None:
        """Tangent at the current point from a linear solve: J t_y = -F_p t_p."""
        x = self.prob.vector()
        p = self.prob.get_param()
        self._assemble(x, p)
        self.ksp.solve(self.Fp, self.z2)
        self.z2.scale(-1.0)
        nrm = math.sqrt(self._dot(self.z2, self.z2) + 1.0)
        self.ty = self.z2.copy()
        self.ty.scale(direction / nrm)
        self.tp = direction / nrm

    def _assemble(self, x, p):
        s = self.prob.solver
        self.prob.set_param(p + self.opt.fd_eps)
        self._residual(x, self.Fp)
        self.prob.set_param(p)
        self._residual(x, self.F)
        self.Fp.axpy(-1.0, self.F)
        self.Fp.scale(1.0 / self.opt.fd_eps)
        s._jacobian(None, x, s.A, s.A)
        # reset: a failed MUMPS factorisation otherwise leaves the PC failed for good
        self.ksp.reset()
        self._configure()

    def step(self, ds: float):
        """One predictor-corrector step of length ``ds``; returns (result, iterations).

        Raises:
            SolveError: the corrector did not converge (the state is restored).
        """
        prob, opt = self.prob, self.opt
        x0 = prob.vector().copy()
        p0 = prob.get_param()
        x = prob.vector()
        x.axpy(ds, self.ty)
        p = p0 + ds * self.tp
        try:
            for it in range(1, opt.max_newton + 1):
                self._assemble(x, p)
                dx = x.copy()
                dx.axpy(-1.0, x0)
                g = self._dot(self.ty, dx) + self.tp * (p - p0) - ds
                dx.destroy()
                self.F.scale(-1.0)
                self.ksp.solve(self.F, self.z1)
                self.Fp.scale(-1.0)
                self.ksp.solve(self.Fp, self.z2)
                denom = self.tp + self._dot(self.ty, self.z2)
                dp = -(g + self._dot(self.ty, self.z1)) / denom
                x.axpy(1.0, self.z1)
                x.axpy(dp, self.z2)
                p += dp
                stepn = math.sqrt(self._dot(self.z1, self.z1)) + abs(dp)
                if not np.isfinite(stepn):
                    break
                if stepn < opt.tol * (1.0 + math.sqrt(self._dot(x, x))):
                    prob.set_param(p)
                    x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
                    res = prob.accept(_Info(it))
                    # secant tangent for the next predictor
                    t = x.copy()
                    t.axpy(-1.0, x0)
                    tp = p - p0
                    nrm = math.sqrt(self._dot(t, t) + tp * tp)
                    t.scale(1.0 / nrm)
                    self.ty.destroy()
                    self.ty, self.tp = t, tp / nrm
                    return res, it
        except SolveError:
            pass
        x0.copy(prob.vector())
        prob.set_param(p0)
        raise SolveError(f"pseudo-arclength corrector failed from p={p0:.6g} with ds={ds:.3g}",
                         "DIVERGED_ARCLENGTH", float("nan"), opt.max_newton)

    def run(self, n_steps: int, stop: Callable[[float], bool], callback: Callable | None = None):
        """Take up to ``n_steps`` steps, adapting ds, until ``stop(p)`` is true."""
        opt = self.opt
        ds = opt.ds
        out = []
        for _ in range(n_steps):
            try:
                res, its = self.step(ds)
            except SolveError:
                ds /= 2.0
                if ds < opt.ds_min:
                    raise
                continue
            out.append(res)
            if callback is not None:
                callback(self.prob.get_param(), res)
            if stop(self.prob.get_param()):
                break
            if its <= 3:
                ds = min(opt.ds_max, 1.5 * ds)
        return out


@dataclass
class _Info:
    iterations: int
    converged: bool = True
    reason: str = "CONVERGED_ARCLENGTH"
    residual: float = 0.0
    wall_time_s: float = 0.0
