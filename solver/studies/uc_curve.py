"""The coiling speed U_c(H) = R_c(H) Omega_c(H) by continuation of the steady coil in the fall height.

:func:`coil_speed_curve` is the study behind the ``uc_curve`` case. Each solve starts from
the previous one. Without inertia the curve is single-valued and natural continuation on
the H grid is used (:func:`solver.numerics.continuation.natural_step`: a failed step is
halved before giving up); with ``arclength`` pseudo-arclength continuation
(:class:`solver.numerics.continuation.Arclength`) follows the curve around its folds
(Ribe 2004: several coexisting coiling states over a range of H), each fold then located
to about 1e-12 (:func:`locate_folds`). Converged points are kept in a resume folder
(:class:`CurveResume`), so an interrupted curve continues where it stopped.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field

import numpy as np

from solver.errors import SolveError
from solver.framework.results import write_json

#: the columns of a point of the curve (``uc_curve.csv``)
COLUMNS = ["H", "Omega_c", "R_c", "U_c", "L", "free_fall_speed", "a_contact", "kappa_contact",
           "newton_iterations", "power_relative_error"]


@dataclass
class CoilSpeedCurve:
    """The points of the curve and how they were found.

    Attributes:
        rows: one row of :data:`COLUMNS` per point, in continuation order (H may go back and
            forth with arclength continuation).
        method: "natural" or "pseudo-arclength".
        folds_located: the folds in H located between the points around each turning point
            (arclength only).
        t_build: building and compiling the problem [s].
        t_sweep: the continuation [s].
    """

    rows: list
    method: str
    folds_located: list = field(default_factory=list)
    t_build: float = 0.0
    t_sweep: float = 0.0

    def column(self, name: str) -> np.ndarray:
        """One column of the curve."""
        j = COLUMNS.index(name)
        return np.array([r[j] for r in self.rows])


def _row(H, r, U0):
    from solver.reference.exact import free_fall_speed
    return [H, r.Omega_c, r.R_c, r.U_c, r.L, free_fall_speed(H, U0), r.a_contact, r.kappa_contact,
            r.newton_iterations, r.power_balance.get("relative_error", float("nan"))]


class CurveResume:
    """Converged points and the last state, kept between interrupted runs.

    The folder holds ``meta.json`` (the parameters and the rows) and ``state.npy`` (the
    nodal values of the last point). Rows saved under other parameters are ignored.

    Args:
        folder: the resume folder (None: nothing is kept).
        params: the parameters the rows belong to (JSON-ready).
    """

    def __init__(self, folder, params: dict):
        self.dir = folder
        self.params = params
        self.rows: list = []
        self.state = None
        if folder is None:
            return
        meta = folder / "meta.json"
        if meta.exists():
            try:
                m = json.loads(meta.read_text())
                if m.get("params") == json.loads(json.dumps(params)):
                    self.rows = m["rows"]
                    self.state = np.load(folder / "state.npy")
            except (OSError, ValueError, KeyError):
                self.rows, self.state = [], None
        folder.mkdir(parents=True, exist_ok=True)

    def save(self, rows, state):
        """Keep ``rows`` and the nodal values ``state`` of the last point (the state first, atomically)."""
        if self.dir is None:
            return
        np.save(self.dir / "state.tmp.npy", state)
        (self.dir / "state.tmp.npy").replace(self.dir / "state.npy")
        write_json(self.dir / "meta.json", {"params": self.params, "rows": rows})


def locate_folds(arc, rows, states) -> list[dict]:
    """Folds of the branch in H, located between the branch points around each turning point.

    A turning point of the rows (H rising then falling, or the reverse) is bracketed by its
    neighbours, whose states ``states`` keeps by row index; the continuation engine locates
    the extremum of H along the branch between them (Brent) to about 1e-12.
    """
    H = [r[0] for r in rows]
    out = []
    for i in range(1, len(H) - 1):
        if (H[i] - H[i - 1]) * (H[i + 1] - H[i]) < 0 and i - 1 in states and i + 1 in states:
            try:
                Hf, r = arc.locate_fold(states[i - 1], H[i - 1], states[i + 1], H[i + 1])
            except SolveError as e:
                out.append({"H": float("nan"), "near_H": H[i], "error": str(e)})
                continue
            out.append({"H": Hf, "Omega_c": r.Omega_c, "U_c": r.U_c, "R_c": r.R_c})
    return out


def coil_speed_curve(thread, disc, H_min: float, H_max: float, points: int, *, arclength: bool = False,
                     resume: CurveResume | None = None, petsc_options=None,
                     progress: bool = False) -> CoilSpeedCurve:
    """U_c, R_c, Omega_c, ... of ``thread`` from ``H_min`` to ``H_max``.

    Args:
        thread: the thread (its H is replaced by ``H_min``).
        disc: the mesh.
        points: heights of the grid (natural continuation) or target point count (arclength).
        arclength: pseudo-arclength continuation (needed with inertia: the curve has folds).
        resume: where converged points are kept (None: nowhere); its rows are continued.
        petsc_options: PETSc options of the solves.
        progress: show a progress bar.
    """
    from tqdm import tqdm

    # looked up at call time (an interrupted sweep is simulated by replacing natural_step)
    from solver.numerics.continuation import Arclength, ArclengthOptions, natural_step
    from solver.rod.scenes.steady import SteadyCoiling, solve_robust

    resume = resume if resume is not None else CurveResume(None, {})
    th = thread.with_(H=H_min)
    t0 = time.perf_counter()
    prob = SteadyCoiling(th, disc, petsc_options)
    t_build = time.perf_counter() - t0
    rows = list(resume.rows)
    t1 = time.perf_counter()
    if rows and resume.state is not None:
        prob.set_param(rows[-1][0])
        prob.bvp.set_nodal(resume.state)
        prob.solve()
    else:
        res, _ = solve_robust(prob)
        rows = [_row(H_min, res, th.U0)]
        resume.save(rows, prob.bvp.values())
    located = []
    bar = tqdm(total=points, initial=len(rows), disable=not progress, desc="uc_curve", unit="pt")

    states = {len(rows) - 1: prob.vector().copy()}

    def record_point(H, r):
        rows.append(_row(H, r, prob.thread.U0))
        resume.save(rows, prob.bvp.values())
        if arclength:
            states[len(rows) - 1] = prob.vector().copy()
        bar.update(1)

    if not arclength:
        grid = np.linspace(H_min, H_max, points)
        prev = None
        for H in grid[len(rows):]:
            here = (prob.get_param(), prob.vector().copy())
            r, _ = natural_step(prob, float(H), previous=prev)
            if prev is not None:
                prev[1].destroy()
            prev = here
            record_point(float(H), r)
    else:
        dH = (H_max - H_min) / (points - 1)
        arc = Arclength(prob, ArclengthOptions(ds=dH, ds_max=4 * dH, ds_min=1e-4 * dH, state_weight=0.25))
        direction = 1.0 if len(rows) < 2 or rows[-1][0] >= rows[-2][0] else -1.0
        arc.initial_tangent(direction)
        arc.run(20 * points, stop=lambda H: H >= H_max or H < H_min - 1e-12,
                callback=lambda H, r: record_point(H, r))
        located = locate_folds(arc, rows, states)
    bar.close()
    return CoilSpeedCurve(rows, "pseudo-arclength" if arclength else "natural", located, t_build,
                          time.perf_counter() - t1)
