"""Parameters shared by the rod cases (thread, fluid in SI, discretisation) and their conversion.

A case's parameter dataclass inherits :class:`ThreadParams` (dimensionless or SI thread
description) and :class:`DiscParams` (mesh and element). Dimensionless values are in units
(nu^2/g)^(1/3) for lengths and (nu g)^(1/3) for speeds; any SI value given (``--H-si``,
``--a0-si``, ``--Q-si``) switches to SI input, which then needs ``--nu``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from solver.params import NONNEGATIVE, POSITIVE, ParameterError, Range, param
from solver.rod.model import CONTACT_MODELS, Thread
from solver.units import to_dimensionless

LEN = "(nu^2/g)^(1/3)"
SPEED = "(nu g)^(1/3)"


@dataclass(frozen=True)
class ThreadParams:
    """The thread: nozzle, flow, fluid; dimensionless or SI."""

    H: float = param(0.8, "fall height (nozzle to plate)", LEN, range=POSITIVE)
    a0: float = param(0.03, "nozzle radius", LEN, range=POSITIVE)
    U0: float = param(0.003, "exit speed at the nozzle", SPEED, range=POSITIVE)
    Q: float | None = param(None, "flow rate (overrides U0: U0 = Q/(pi a0^2))", "l^3/tau",
                               range=POSITIVE, optional=True)
    gamma: float = param(0.0, "surface tension (0: term not assembled)", "rho nu^(4/3) g^(1/3)",
                         range=NONNEGATIVE)
    inertia: bool = param(False, "assemble the inertia term (rotating-frame acceleration)")
    contact: str = param("glued", "contact model: glued (u=0, omega=0) or moment_free (u=0, M=0)",
                         choices=CONTACT_MODELS)
    nu: float | None = param(None, "kinematic viscosity (SI input)", "m^2/s", range=POSITIVE, optional=True)
    g: float = param(9.81, "gravity (SI input)", "m/s^2", range=POSITIVE)
    H_si: float | None = param(None, "fall height (SI input)", "m", range=POSITIVE, optional=True)
    a0_si: float | None = param(None, "nozzle radius (SI input)", "m", range=POSITIVE, optional=True)
    Q_si: float | None = param(None, "flow rate (SI input)", "m^3/s", range=POSITIVE, optional=True)
    gamma_si: float = param(0.0, "surface tension (SI input)", "N/m", range=NONNEGATIVE)
    rho: float = param(1000.0, "density (SI input, only with gamma_si)", "kg/m^3", range=POSITIVE)


@dataclass(frozen=True)
class DiscParams:
    """Mesh and element."""

    cells: int = param(80, "number of cells on the arc length", range=Range(2, 1e6, False, False))
    degree: int = param(3, "Lagrange degree k of every field (nodal order 2k)", range=Range(1, 6, False, False))
    grading: float = param(8.0, "mesh refinement factor at the contact (0 = uniform)",
                           range=Range(0, 1e3, False, False))
    grading_width: float = param(0.15, "width of the refined zone, fraction of the length",
                                 range=Range(0, 1, True, False))
    grading_nozzle: float = param(4.0, "mesh refinement factor at the nozzle, where the thread accelerates (0 = none)",
                                  range=Range(0, 1e3, False, False))
    grading_nozzle_width: float = param(0.1, "width of the nozzle's refined zone, fraction of the length",
                                        range=Range(0, 1, True, False))


def si_given(p) -> bool:
    """Whether any SI thread input was given."""
    return any(getattr(p, k) is not None for k in ("H_si", "a0_si", "Q_si"))


def check_thread_params(p) -> None:
    """Cross-field checks (ParameterError naming the parameter)."""
    if si_given(p):
        missing = [k for k in ("nu", "H_si", "a0_si", "Q_si") if getattr(p, k) is None]
        if missing:
            raise ParameterError("SI input needs --nu, --H-si, --a0-si and --Q-si together; missing "
                                 + ", ".join("--" + m.replace("_", "-") for m in missing))


def thread_from(p, base_terms=("gravity", "stretching", "bending", "twist")) -> tuple[Thread, dict]:
    """The dimensionless :class:`Thread` and a record of the inputs (dimensional and not)."""
    check_thread_params(p)
    record: dict = {}
    if si_given(p):
        d = to_dimensionless(p.nu, p.g, p.H_si, p.a0_si, p.Q_si, p.gamma_si, p.rho)
        H, a0, U0, gamma = d["H"], d["a0"], d["U0"], d["gamma"]
        record["si"] = {"nu_m2_s": p.nu, "g_m_s2": p.g, "H_m": p.H_si, "a0_m": p.a0_si,
                        "Q_m3_s": p.Q_si, "gamma_N_m": p.gamma_si, "rho_kg_m3": p.rho}
        record["scales"] = {k: v for k, v in d.items() if k.endswith(("_m", "_s", "_m_s", "_m3_s"))}
    else:
        H, a0, gamma = p.H, p.a0, p.gamma
        U0 = p.Q / (math.pi * a0**2) if p.Q is not None else p.U0
        if p.nu is not None:
            from solver.units import Scales
            sc = Scales(p.nu, p.g)
            record["si"] = {"nu_m2_s": p.nu, "g_m_s2": p.g, "H_m": H * sc.length, "a0_m": a0 * sc.length,
                            "Q_m3_s": math.pi * a0**2 * U0 * sc.flow_rate}
    terms = tuple(base_terms) + (("inertia",) if p.inertia else ()) + (("surface_tension",) if gamma > 0 else ())
    th = Thread(H=H, a0=a0, U0=U0, gamma=gamma, terms=terms, contact=p.contact)
    record["dimensionless"] = {"H": H, "a0": a0, "U0": U0, "Q": th.Q, "gamma": gamma}
    record["terms"] = list(terms)
    record["contact"] = p.contact
    return th, record


def disc_from(p):
    """The :class:`~solver.rod.steady.Discretisation` of the parameters."""
    from solver.rod.steady import Discretisation
    return Discretisation(n_cells=int(p.cells), degree=int(p.degree), beta=p.grading, delta=p.grading_width,
                          beta0=p.grading_nozzle, delta0=p.grading_nozzle_width)
