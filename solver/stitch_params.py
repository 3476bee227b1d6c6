"""The parameter block shared by ``stitch`` and ``stitch_map``, and its cross-field rules.

Both cases speak SI only: ``--nu``, ``--a0-si``, ``--Q-si`` (and ``--H-si`` where one height
is asked) with ``--g``, ``--gamma-si``, ``--rho`` as in :mod:`solver.rod.parameters`. The
dimensionless thread flags, ``--inertia`` and ``--contact`` are not theirs: the coil that
sets the GM's scales is the seed's (quasi-static, glued contact), and inertia is reported
as a thin-ice check instead (:mod:`solver.stitch`).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar

from solver import params as P
from solver.gm.cli import LawParams
from solver.params import ParameterError, Range, exclusive, param
from solver.rod.parameters import DiscParams, ThreadParams, check_thread_params, si_given

#: Thread fields the stitch cases leave out (SI input only; the seed's coil).
NOT_SI = ("H", "a0", "U0", "Q", "gamma", "inertia", "contact")


@dataclass(frozen=True)
class StitchBase(ThreadParams, DiscParams, LawParams):
    """Fluid, nozzle, mesh and GM settings of the stitch cases (SI input)."""

    unused_fields: ClassVar[tuple[str, ...]] = NOT_SI
    unused_why: ClassVar[str] = ("the stitch cases take SI input only (--nu, --H-si, --a0-si, --Q-si, --V-si); "
                                 "the coil is the seed's quasi-static glued one, inertia is a reported check")

    gm_points: int = param(201, "values of V/U_c in [0, 1] on the GM's up and down sweeps (step 1/(points-1))",
                           range=Range(11, 100001, False, False))
    plots: bool = param(True, "write the PNG pictures")


def check_base(p, what: str) -> None:
    """SI input is complete and consistent; the curvature law is valid.

    Args:
        p: the parameters (a :class:`StitchBase`).
        what: the SI flags the case needs, for the message when none was given.
    """
    from solver.gm.cli import law_from
    exclusive(p, "b", "kappa_table", why="the table replaces the seed's fit")
    law_from(p)
    if not si_given(p):
        raise ParameterError(f"this case takes SI input: give {what}")
    check_thread_params(p)


def with_height(p, H_si: float):
    """A copy of ``p`` with ``--H-si`` set (and counted as given), for a designed height."""
    values = {f.name: getattr(p, f.name) for f in dataclasses.fields(p)}
    values["H_si"] = float(H_si)
    return P.make(type(p), values, P.given(p) | {"H_si"})


def pair(p, name: str, unit: str) -> tuple[float, float] | None:
    """The range ``lo,hi`` given as ``--<name>`` (None if not given).

    Raises:
        ParameterError: not exactly two numbers, or lo >= hi.
    """
    val = getattr(p, name)
    if val is None:
        return None
    if len(val) != 2 or not val[0] < val[1]:
        raise ParameterError(f"{P.flag(name)} must be two numbers lo,hi with lo < hi ({unit}), got "
                             f"{P.format_value(tuple(val))}")
    return float(val[0]), float(val[1])
