r"""Parameter continuation for problems solved by :class:`solver.numerics.snes.SNESSolver`.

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
(the live PETSc solution vector), ``solver`` (an :class:`~solver.numerics.snes.SNESSolver`, whose
public :meth:`~solver.numerics.snes.SNESSolver.residual` and :meth:`~solver.numerics.snes.SNESSolver.jacobian`
the bordering uses) and ``accept(info)`` (turn a converged state into a result, raising if it
is not physical); :meth:`solver.rod.problem.RodProblem.parameter` makes one for any
parameter of a rod scene.

On top of the two methods: :func:`continue_to` follows a branch by pseudo-arclength to the
first point where the parameter reaches a value (through folds), and
:meth:`Arclength.locate_fold` locates a fold (the turning point of the parameter) on the
branch by a secant iteration on the parameter component of the tangent.

A corrector step counts as converged only when its Newton update is small **and** the
residual at the new point is below the solver's acceptance threshold.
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
                 on_substep: Callable | None = None, previous: tuple | None = None,
                 max_step: float | None = None):
    """Move from the current converged state to ``p_target``, halving failed steps.

    ``previous = (p_prev, x_prev)``, a converged neighbour, turns the first try's initial
    guess into the secant extrapolation (fewer Newton iterations along a smooth curve).
    ``max_step`` caps the parameter change of one step (the whole distance at once by
    default); a step that converged in at most 4 Newton iterations doubles the next one.

    Returns:
        (result, number of Newton iterations spent).

    Raises:
        SolveError: when even a step of ``min_fraction`` of the distance fails; the last
            converged state and parameter are restored.
    """
    p0 = prob.get_param()
    cap = 1.0 if max_step is None or p_target == p0 else min(1.0, max_step / abs(p_target - p0))
    frac, done, total_its = cap, 0.0, 0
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
            frac = min(cap, 2.0 * f)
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

    def destroy(self) -> None:
        """Free the PETSc objects of the bordering."""
        for v in (self.F, self.Fp, self.z1, self.z2, self.ty):
            if v is not None:
                v.destroy()
        self.ksp.destroy()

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
        self.prob.solver.residual(x, out)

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
        s.jacobian(x)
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
                    self._residual(x, self.F)
                    rnorm = float(self.F.norm())
                    if not rnorm <= prob.solver.accept_atol:
                        break           # a small step but not a small residual: not converged
                    res = prob.accept(_Info(it, residual=rnorm))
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

    def tangent_at_current(self, towards=None) -> None:
        """Set the tangent from a linear solve at the current converged point.

        :math:`J t_y = -F_p t_p`, normalised; its orientation is that of ``towards``
        (a state vector the branch heads for) when given, else :math:`t_p > 0`.
        """
        x = self.prob.vector()
        self._assemble(x, self.prob.get_param())
        self.ksp.solve(self.Fp, self.z2)
        self.z2.scale(-1.0)
        nrm = math.sqrt(self._dot(self.z2, self.z2) + 1.0)
        sign = 1.0
        if towards is not None:
            d = _diff(towards, x)
            sign = 1.0 if self._dot(self.z2, d) >= 0 else -1.0
            d.destroy()
        if self.ty is not None:
            self.ty.destroy()
        self.ty = self.z2.copy()
        self.ty.scale(sign / nrm)
        self.tp = sign / nrm

    def locate_fold(self, x_a, p_a: float, x_b, p_b: float, rounds: int = 6, refine: float = 4.0):
        r"""Locate a fold of the parameter between two converged branch points ``a`` and ``b``.

        The turning point lies between them (the parameter rose and fell, or fell and rose).
        Each round re-walks the branch from the last point before the turn with steps
        ``refine`` times shorter (the ordinary predictor-corrector step, tangent from a
        linear solve at the start), until the parameter turns again; after ``rounds`` rounds
        the vertex of the parabola through the three points around the turn (in the
        arclength of the walk) gives the parameter at the fold. The parameter error of the
        extreme point falls as the square of the step, the parabola's as its cube.

        Returns:
            (parameter at the fold, the result at the extreme branch point). The live state
            is left at ``b`` with the tangent it had.
        """
        prob = self.prob
        ty_keep, tp_keep = self.ty.copy(), self.tp
        d = _diff(x_b, x_a)
        ds = math.sqrt(self._dot(d, d) + (p_b - p_a) ** 2) / refine
        d.destroy()
        start, p_start, target = x_a.copy(), p_a, x_b.copy()
        res = None
        p_fold = max(p_a, p_b)
        try:
            for _ in range(rounds):
                start.copy(prob.vector())
                prob.set_param(p_start)
                self.tangent_at_current(towards=target)
                pts = [(0.0, p_start, start.copy(), None)]
                arc = 0.0
                while True:
                    r, _ = self.step(ds)
                    arc += ds
                    pts.append((arc, prob.get_param(), prob.vector().copy(), r))
                    if len(pts) >= 3 and (pts[-1][1] - pts[-2][1]) * (pts[-2][1] - pts[-3][1]) < 0:
                        break
                    if len(pts) > 4 * refine + 8:
                        raise SolveError("fold location: the parameter did not turn where the branch did",
                                         "DIVERGED_FOLD")
                (s0, q0, _, _), (s1, q1, _, r1), (s2, q2, _, _) = pts[-3], pts[-2], pts[-1]
                # the vertex of the parabola through the three (arclength, parameter) points
                den = (s0 - s1) * (s0 - s2) * (s1 - s2)
                A = (s2 * (q1 - q0) + s1 * (q0 - q2) + s0 * (q2 - q1)) / den
                B = (s2**2 * (q0 - q1) + s1**2 * (q2 - q0) + s0**2 * (q1 - q2)) / den
                C = (s1 * s2 * (s1 - s2) * q0 + s2 * s0 * (s2 - s0) * q1 + s0 * s1 * (s0 - s1) * q2) / den
                p_fold = C - B * B / (4 * A) if A != 0 else q1
                res = r1 if r1 is not None else res
                # next round: from the point two steps before the last one, toward the last
                pts[-3][2].copy(start)
                p_start = pts[-3][1]
                prob.vector().copy(target)
                for q in pts:
                    q[2].destroy()
                ds /= refine
        finally:
            start.destroy()
            target.destroy()
            x_b.copy(prob.vector())
            prob.set_param(p_b)
            self.ty.destroy()
            self.ty, self.tp = ty_keep, tp_keep
        return p_fold, res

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


def continue_to(prob: Continuable, p_target: float, options: ArclengthOptions | None = None,
                max_steps: int = 2000):
    """Follow the branch of the converged state of ``prob`` to the first point at ``p_target``.

    Pseudo-arclength steps (through folds in the parameter) in the direction of the target;
    once a step crosses the target value, a natural step from the last point before the
    crossing lands on it exactly. On failure the starting state and parameter are restored.

    Returns:
        the result (``prob.accept``) at ``p_target``.

    Raises:
        SolveError: the branch turned away for good, or the steps fell below ``ds_min``.
    """
    p0 = prob.get_param()
    if p0 == p_target:
        info = prob.solver.solve()
        return prob.accept(info)
    start = prob.vector().copy()
    arc = Arclength(prob, options)
    direction = math.copysign(1.0, p_target - p0)
    arc.initial_tangent(direction)
    side = direction
    last = [start.copy(), p0]
    try:
        ds = arc.opt.ds
        for _ in range(max_steps):
            try:
                _, its = arc.step(ds)
            except SolveError:
                ds /= 2.0
                if ds < arc.opt.ds_min:
                    raise
                continue
            p = prob.get_param()
            if (p - p_target) * side >= 0:
                # crossed: back to the last point before the crossing, then a natural step
                last[0].copy(prob.vector())
                prob.set_param(last[1])
                res, _ = natural_step(prob, p_target, min_fraction=1.0 / 1024)
                return res
            if abs(p - p0) > 10.0 * abs(p_target - p0):
                raise SolveError(f"the branch turned away from {p_target:.6g} (parameter {p:.6g})",
                                 "DIVERGED_BRANCH_TURNED")
            prob.vector().copy(last[0])
            last[1] = p
            if its <= 3:
                ds = min(arc.opt.ds_max, 1.5 * ds)
        raise SolveError(f"the branch did not reach {p_target:.6g} in {max_steps} steps "
                         f"(parameter {prob.get_param():.6g})", "DIVERGED_MAX_STEPS")
    except SolveError:
        start.copy(prob.vector())
        prob.set_param(p0)
        raise
    finally:
        start.destroy()
        last[0].destroy()
        arc.destroy()


def _diff(a, b):
    out = a.copy()
    out.axpy(-1.0, b)
    return out


@dataclass
class _Info:
    iterations: int
    converged: bool = True
    reason: str = "CONVERGED_ARCLENGTH"
    residual: float = 0.0
    wall_time_s: float = 0.0
