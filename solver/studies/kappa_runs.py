"""The belt runs a curvature fit is made of, when ``kappa_fit`` simulates them itself.

:func:`belt_runs` runs the time-dependent belt scene (:mod:`solver.rod.scenes.belt_io`) from
one steady coil at each of a list of belt speeds V/U_c, writes each run as a ``belt``
results folder, and keeps those that settled onto translated coiling: the only pattern the
seed's law is fitted on (:mod:`solver.studies.kappa`).
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path


def belt_runs(thread, disc, speeds: Sequence[float], folder: Path, params: dict, *, tol: float,
              measure_periods: int, periods: float, petsc_options=None,
              progress: bool = False) -> tuple[list[Path], list[str]]:
    """Belt runs of ``thread`` at the belt speeds ``speeds`` (V/U_c), each in ``folder/v<V/U_c>``.

    Args:
        thread, disc: the thread and the mesh of every run.
        speeds: belt speeds in units of the coil's U_c.
        folder: where the run folders go.
        params: the parameters recorded in each run's folder (its V and V_over_Uc are added).
        tol: relative local error tolerance of the time steps.
        measure_periods: periods measured once periodic.
        periods: longest run, in coiling periods.
        petsc_options: PETSc options of the solves.
        progress: show a progress bar.

    Returns:
        (the folders of the runs that laid translated coiling, warnings about the others).

    Raises:
        SolveError: no run settled onto translated coiling.
    """
    from tqdm import tqdm

    from solver.errors import SolveError
    from solver.rod.scenes import belt_io
    from solver.rod.scenes.belt import BeltOptions

    ref = belt_io.prepare(thread, disc, petsc_options)
    folders, warnings = [], []
    bar = tqdm(total=len(speeds), disable=not progress, desc="kappa_fit runs", unit="run")
    for v in speeds:
        try:
            sim, run = belt_io.run_belt(ref, v * ref.U_c, options=BeltOptions(tol=tol, order=3,
                                                                              measure_periods=measure_periods),
                                        t_max=periods * ref.T_c, petsc_options=petsc_options)
        except SolveError as e:
            # one run that cannot go on is left out of the fit (said so), the others still fit
            warnings.append(f"V/U_c = {v:g}: the belt run stopped ({e}): left out of the fit")
            bar.update(1)
            continue
        out = folder / f"v{v:.4f}"
        prm = {**params, "V": v * ref.U_c, "V_over_Uc": v}
        belt_io.write_case_folder(out, sim, run, ref, prm, {"case": "belt", "params": prm}, draw=False)
        bar.update(1)
        if run.pattern != "translated_coiling":
            warnings.append(f"V/U_c = {v:g}: the run settled onto {run.pattern!r} ({run.reason}), not translated "
                            "coiling: left out of the fit")
            continue
        folders.append(out)
    bar.close()
    if not folders:
        raise SolveError("kappa_fit: no run settled onto translated coiling (" + "; ".join(warnings) + ")")
    return folders, warnings
