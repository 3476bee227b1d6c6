"""The parameter block shared by ``stitch`` and ``stitch_map``, and its cross-field rules.

The thread is given as in the other rod cases (:mod:`solver.rod.parameters`): in SI with
``--nu``, ``--H-si``, ``--a0-si``, ``--Q-si`` (``--g``, ``--gamma-si``, ``--rho``), or
dimensionless (``--H``, ``--a0``, ``--U0`` or ``--Q``, ``--gamma``) with ``--nu`` setting the
SI scales of the answer. The viscosity has a default (1e-2 m^2/s, with the default
dimensionless thread: the project's default case), but SI thread input must name its
``--nu``: a flow rate and a nozzle in metres are never combined with a viscosity the user
did not give. ``--inertia`` and ``--contact`` are not options here: the coil that sets the
GM's scales is the seed's (quasi-static, glued contact), and inertia is reported as a
thin-ice check instead (:mod:`solver.studies.stitch`).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar

from solver.framework import params as P
from solver.framework.params import POSITIVE, ParameterError, Range, exclusive, param
from solver.gm.cli import LawParams
from solver.rod.parameters import DiscParams, ThreadParams, check_thread_params, si_given

#: Thread fields the stitch cases leave out (the seed's coil).
NOT_USED = ("inertia", "contact")
NOT_USED_WHY = "the coil is the seed's quasi-static glued one (inertia is a reported check: --inertia-check)"


@dataclass(frozen=True)
class StitchBase(ThreadParams, DiscParams, LawParams):
    """Fluid, nozzle, mesh and GM settings of the stitch cases."""

    unused_fields: ClassVar[tuple[str, ...]] = NOT_USED
    unused_why: ClassVar[str] = NOT_USED_WHY

    nu: float | None = param(1e-2, "kinematic viscosity (sets the SI scales; SI thread input must give it)",
                             "m^2/s", range=POSITIVE, optional=True)
    gm_points: int = param(201, "values of V/U_c in [0, 1] on the GM's up and down sweeps (step 1/(points-1))",
                           range=Range(11, 100001, False, False))
    plots: bool = param(True, "write the PNG pictures")


def check_base(p) -> None:
    """The thread's rules (:func:`solver.rod.parameters.check_thread_params`), SI input with its own --nu, the law.

    Raises:
        ParameterError: naming the flags concerned.
    """
    from solver.gm.cli import law_from
    exclusive(p, "b", "kappa_table", why="the table replaces the seed's fit")
    law_from(p)
    g = P.given(p)
    if si_given(p) and "nu" not in g:
        si = [k for k in ("H_si", "a0_si", "Q_si") if k not in P.unused(type(p))]
        raise ParameterError("SI input needs " + ", ".join(map(P.flag, ("nu", *si))) + " together; missing --nu "
                             "(the default viscosity is not combined with a thread given in metres)")
    if "g" in g and "nu" not in g:
        raise ParameterError("--g is used only with --nu (it sets the SI scales with the viscosity)")
    check_thread_params(p)


def with_height(p, H_si: float):
    """A copy of ``p`` at the height ``H_si`` [m] (``--H-si``, or ``--H`` for a dimensionless thread), given."""
    from solver.framework.units import Scales

    values = {f.name: getattr(p, f.name) for f in dataclasses.fields(p)}
    if si_given(p):
        name, values["H_si"] = "H_si", float(H_si)
    else:
        name, values["H"] = "H", float(H_si) / Scales(p.nu, p.g).length
    return P.make(type(p), values, P.given(p) | {name})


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
