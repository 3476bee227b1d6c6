"""Parameters shared by the GM cases (``gm_orbit``, ``gm_sweep``, ``gm_bifurcation``).

The curvature law is the seed's fit with parameter ``--b`` unless ``--kappa-table`` names a
CSV file with columns ``r, phi, kappa`` (e.g. contact-point samples from our own
finite-element runs), which is then fitted by :func:`solver.gm.curvature.fit_table`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from solver.framework.params import ParameterError, Range, param
from solver.gm.curvature import SEED_B, CurvatureLaw, fit_table, seed_law

OPEN_UNIT = Range(0.0, 1.0, True, True)


@dataclass(frozen=True)
class LawParams:
    """The curvature law and the integration mesh."""

    b: float = param(SEED_B, "constant b of the seed's curvature fit A(phi) = b^2 cos(phi)/(1 - b cos(phi))",
                     range=OPEN_UNIT)
    kappa_table: str | None = param(None, "CSV with columns r, phi, kappa to fit the curvature law to "
                                       "(replaces the seed's fit)", optional=True)
    h: float = param(0.01, "RK4 step of the shooting mesh", "R_c (arc length)",
                     range=Range(1e-4, 0.1, False, False))


def law_from(p: LawParams) -> CurvatureLaw:
    """The curvature law a case asks for.

    Raises:
        ParameterError: an unreadable or malformed table (one line).
    """
    if not p.kappa_table:
        return seed_law(p.b)
    path = Path(p.kappa_table)
    if not path.is_file():
        raise ParameterError(f"--kappa-table: no such file {path}")
    try:
        from solver.framework.results import read_csv
        cols = read_csv(path)
        r, phi, k = (np.asarray(cols[c], float) for c in ("r", "phi", "kappa"))
    except (KeyError, ValueError, TypeError, StopIteration) as e:
        raise ParameterError(f"--kappa-table {path}: need numeric columns r, phi, kappa ({e})") from None
    try:
        law = fit_table(r, phi, k, name=f"table {path.name}")
    except ValueError as e:
        raise ParameterError(f"--kappa-table {path}: {e}") from None
    if not math.isfinite(law.fit_rms):
        raise ParameterError(f"--kappa-table {path}: the fit failed")
    return law
