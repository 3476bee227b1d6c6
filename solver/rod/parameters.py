"""Parameter blocks shared by the rod cases, their cross-field rules and their conversion.

A case's parameter dataclass inherits the blocks it needs: :class:`ThreadParams` (the
thread, dimensionless or SI), :class:`DiscParams` (mesh and element) and, for the belt
cases, :class:`OnsetSearchParams` (the search for the onset of meandering), and for the
sweeps over heights run in parallel :class:`HeightSweepParams`. Dimensionless
values are in units (nu^2/g)^(1/3) for lengths and (nu g)^(1/3) for speeds.

Rules for inputs that could contradict each other (each broken rule is a one-line error
naming both flags; nothing is resolved silently):

* SI input: any of ``--H-si``, ``--a0-si``, ``--Q-si`` switches to SI input, which then
  needs all of them and ``--nu``; the dimensionless ``--H``, ``--a0``, ``--U0``, ``--Q``
  and ``--gamma`` may not be given with it (surface tension is then ``--gamma-si``).
* ``--U0`` and ``--Q`` are alternatives (U0 = Q/(pi a0^2)).
* ``--gamma-si`` needs SI input; ``--rho`` is used only with ``--gamma-si``; ``--g`` only
  with ``--nu``.
* ``--nu`` alone with dimensionless input is allowed: the SI equivalents are recorded.
* A case that sweeps H (its parameter class lists ``H`` in ``unused_fields``) has no
  ``--H``/``--H-si``; its SI set is ``--nu``, ``--a0-si``, ``--Q-si``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from solver.framework import params as P
from solver.framework.memory import Need
from solver.framework.params import NONNEGATIVE, POSITIVE, ParameterError, Range, param
from solver.framework.units import Scales, to_dimensionless
from solver.rod.model import CONTACT_MODELS, Thread

LEN = "(nu^2/g)^(1/3)"
SPEED = "(nu g)^(1/3)"

#: Fall heights the dragged-thread solver is validated for (the seed works at 0.5..1.4).
H_RANGE = Range(0.2, 2.0, False, False)

_SI_THREAD = ("H_si", "a0_si", "Q_si")
_DIMENSIONLESS_THREAD = ("H", "a0", "U0", "Q", "gamma")


@dataclass(frozen=True)
class ThreadParams:
    """The thread: nozzle, flow, fluid; dimensionless or SI."""

    H: float = param(0.8, "fall height (nozzle to plate)", LEN, range=POSITIVE)
    a0: float = param(0.03, "nozzle radius", LEN, range=POSITIVE)
    U0: float = param(0.003, "exit speed at the nozzle", SPEED, range=POSITIVE)
    Q: float | None = param(None, "flow rate, instead of --U0 (U0 = Q/(pi a0^2))", "l^3/tau",
                            range=POSITIVE, optional=True)
    gamma: float = param(0.0, "surface tension (0: term not assembled)", "rho nu^(4/3) g^(1/3)",
                         range=NONNEGATIVE)
    inertia: bool = param(False, "assemble the inertia term (rotating-frame acceleration)")
    contact: str = param("glued", "contact model: glued (u=0, omega=0) or moment_free (u=0, M=0)",
                         choices=CONTACT_MODELS)
    nu: float | None = param(None, "kinematic viscosity (SI input; alone: the SI equivalents are recorded)",
                             "m^2/s", range=POSITIVE, optional=True)
    g: float = param(9.81, "gravity (with --nu)", "m/s^2", range=POSITIVE)
    H_si: float | None = param(None, "fall height (SI input)", "m", range=POSITIVE, optional=True)
    a0_si: float | None = param(None, "nozzle radius (SI input)", "m", range=POSITIVE, optional=True)
    Q_si: float | None = param(None, "flow rate (SI input)", "m^3/s", range=POSITIVE, optional=True)
    gamma_si: float = param(0.0, "surface tension (SI input)", "N/m", range=NONNEGATIVE)
    rho: float = param(1000.0, "density (only with --gamma-si)", "kg/m^3", range=POSITIVE)


#: Peak memory of a steady-coiling run per nonzero of its Jacobian, and the rest of the
#: process (Python, dolfinx, the compiled forms), measured (VmHWM, -snes_max_it 1, 18
#: components): 55, 47, 45, 43 bytes per nonzero at degree 1, 2, 3, 6 (2,500..20,000 cells;
#: 2.26 GB at 10,000 P3 cells, 4.40 GB at 20,000), on top of 110 MB. The Jacobian itself
#: takes 12 bytes per nonzero (value and column index), and its LU factor (the default
#: direct solver) at least as much again.
BYTES_PER_NONZERO = 48.0
BASE_BYTES = 110e6


def rod_nonzeros(cells: int, degree: int, components: int) -> int:
    """Nonzeros of the Jacobian of a rod problem: ``components`` continuous P_k fields on ``cells`` cells.

    A dof at an interior vertex couples with the 2k + 1 nodes of its two cells, one at an
    end vertex with k + 1, one inside a cell with that cell's k + 1; every pair of components
    couples (checked: 4,860,324 for 1,000 P3 cells of the 18 steady-coiling components).
    """
    C, k = int(cells), int(degree)
    per_component = (C - 1) * (2 * k + 1) + 2 * (k + 1) + C * (k - 1) * (k + 1)
    return components**2 * per_component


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

    def memory_need(self, petsc_options=None) -> Need:
        """The memory of one rod Newton system at these sizes (:mod:`solver.framework.memory`).

        ``about``: the measured peak of steady coiling (18 components), :data:`BASE_BYTES` +
        :data:`BYTES_PER_NONZERO` per Jacobian nonzero; a case that holds several systems
        (a reference solve, an eigenproblem, time stepping) needs more. ``at_least``: the
        Jacobian of the smallest rod scene (17 components, 12 bytes per nonzero) and, with
        the default direct solver, its LU factor without any fill-in (as much again).
        """
        opts = petsc_options or {}
        direct = opts.get("pc_type", "lu") in ("lu", "cholesky")
        nnz = rod_nonzeros(self.cells, self.degree, 18)
        least = rod_nonzeros(self.cells, self.degree, 17)
        return Need(sizes=f"--cells {self.cells} --degree {self.degree}", flags=("--cells", "--degree"),
                    about=BASE_BYTES + BYTES_PER_NONZERO * nnz, at_least=(24.0 if direct else 12.0) * least,
                    nonzeros=least)


@dataclass(frozen=True)
class OnsetSearchParams:
    """The search for the onset of meandering: a belt-speed scan, then Brent's method."""

    V_hi_over_Uc: float = param(2.0, "first (stable) belt speed of the scan, units of U_c", range=POSITIVE)
    V_lo_over_Uc: float = param(0.5, "last belt speed of the scan, units of U_c", range=POSITIVE)
    scan_points: int = param(10, "log-spaced belt speeds in the scan", range=Range(3, 1000, False, False))
    nev: int = param(30, "eigenvalues computed per symmetry family", range=Range(4, 500, False, False))
    target: float = param(0.0, "shift of the shift-and-invert spectral transformation", "(g^2/nu)^(1/3)")
    tol: float = param(1e-8, "relative tolerance on V_c", range=Range(0, 1e-2, True, False))


@dataclass(frozen=True)
class BeltThreadParams(ThreadParams, DiscParams):
    """The thread and mesh of the time-dependent belt cases: by default the seed's H = 1, a0 = U0 = 0.05."""

    H: float = param(1.0, "fall height (nozzle to belt)", LEN, range=Range(0.2, 2.0, False, False))
    a0: float = param(0.05, "nozzle radius", LEN, range=Range(0, 1, True, False))
    U0: float = param(0.05, "exit speed at the nozzle", SPEED, range=Range(0, 10, True, False))
    cells: int = param(40, "number of cells on the arc length", range=Range(4, 1e5, False, False))


@dataclass(frozen=True)
class BeltStepParams:
    """Time stepping of belt runs at a sequence of belt speeds (ramps), and what is measured at each."""

    wait_periods: float = param(25.0, "longest run at one speed, in coiling periods", range=Range(1, 1e4, False, False))
    ramp_periods: float = param(1.0, "change of belt speed between speeds, in coiling periods",
                                range=Range(0, 100, False, False))
    perturbation: float = param(1e-3, "kick at each speed, in R_c", range=Range(0, 0.1, False, False))
    tol: float = param(1e-5, "relative local error tolerance of the time steps", range=Range(1e-10, 1e-2, False, False))
    order: int = param(3, "BDF order", range=Range(1, 5, False, False))
    measure_periods: int = param(2, "periods recorded once periodic, at each speed", range=Range(1, 100, False, False))


@dataclass(frozen=True)
class RampParams(BeltStepParams, BeltThreadParams):
    """Quasi-static belt ramps with each change of pattern located by bisection (belt_ramp, phase_diagram)."""

    # 24 cells: the patterns and frequencies of 40 cells to 1e-4 at 2.6 times less cost
    cells: int = param(24, "number of cells on the arc length", range=Range(4, 1e5, False, False))
    wait_periods: float = param(40.0, "longest run at one speed, in coiling periods", range=Range(1, 1e4, False, False))
    v_min: float = param(0.0, "lowest belt speed, in U_c", range=Range(0, 3, False, True))
    refine_tol: float = param(0.025, "error in U_c to which each change of pattern is located by bisection (its "
                              "final bracket at most twice as wide; 0: the grid's brackets)",
                              range=Range(0, 1, False, False))


@dataclass(frozen=True)
class HeightSweepParams:
    """A sweep over the fall heights --H-min..--H-max (no --H, --H-si), the heights shared out to workers."""

    unused_fields: ClassVar[tuple[str, ...]] = ("H", "H_si")
    unused_why: ClassVar[str] = "the fall height is swept from --H-min to --H-max (dimensionless)"

    H_min: float = param(0.5, "first fall height", LEN, range=H_RANGE)
    H_max: float = param(1.4, "last fall height", LEN, range=H_RANGE)
    workers: int = param(1, "local worker processes (not with mpirun, which gives one worker per rank)",
                         range=Range(1, 1024, False, False))
    plots: bool = param(True, "write the PNG pictures")


def check_belt_params(p) -> None:
    """Cross-field rules of the time-dependent belt cases: the dragged-thread rules, no inertia."""
    check_dragged_params(p)
    if p.inertia:
        raise ParameterError("--inertia: the belt simulation is quasi-static (inertia-free), as the seed's")


def check_height_range(p) -> None:
    """--H-min below --H-max."""
    if not p.H_max > p.H_min:
        raise ParameterError(f"--H-max must be greater than --H-min, got H_min={p.H_min}, H_max={p.H_max}")


def check_height_sweep(p, n_heights: int) -> None:
    """Cross-field rules of a sweep over --H-min..--H-max in parallel: ordered ends, --workers or mpirun."""
    if n_heights > 1 or "H_max" in P.given(p):
        check_height_range(p)
    from solver.framework import parallel
    ranks = parallel.world()[2]
    if ranks > 1 and "workers" in P.given(p):
        raise ParameterError(f"--workers and mpirun are alternatives: under mpirun each of the {ranks} ranks "
                             "is one worker")


def _si_fields(p) -> tuple[str, ...]:
    """The SI thread fields that the case of ``p`` uses."""
    skip = set(P.unused(type(p)))
    return tuple(k for k in _SI_THREAD if k not in skip)


def si_given(p) -> bool:
    """Whether any SI thread input was given."""
    return any(getattr(p, k) is not None for k in _si_fields(p))


def check_thread_params(p) -> None:
    """Cross-field rules of the thread block (see the module docstring).

    Raises:
        ParameterError: naming the flags that contradict each other or are missing.
    """
    given = P.given(p)
    if si_given(p):
        missing = [k for k in ("nu", *_si_fields(p)) if getattr(p, k) is None]
        if missing:
            need = ", ".join(P.flag(k) for k in ("nu", *_si_fields(p)))
            raise ParameterError(f"SI input needs {need} together; missing " + ", ".join(map(P.flag, missing)))
        clash = [k for k in _DIMENSIONLESS_THREAD if k in given]
        if clash:
            k = clash[0]
            si = {"H": "H_si", "a0": "a0_si", "U0": "Q_si", "Q": "Q_si", "gamma": "gamma_si"}[k]
            sis = ", ".join(map(P.flag, _si_fields(p)))
            raise ParameterError(f"{P.flag(k)} and {P.flag(si)} are alternatives: with SI input ({sis}) the "
                                 f"dimensionless {P.flag(k)} is not used; give {P.flag(si)} only")
    else:
        if "gamma_si" in given:
            raise ParameterError("--gamma-si is SI input: it needs --nu and "
                                 + ", ".join(map(P.flag, _si_fields(p)))
                                 + " (with dimensionless input give --gamma)")
    P.exclusive(p, "U0", "Q", why="U0 = Q/(pi a0^2)")
    if "rho" in given and "gamma_si" not in given:
        raise ParameterError("--rho is used only with --gamma-si (the SI surface tension); "
                             "give both or neither")
    if "g" in given and p.nu is None:
        raise ParameterError("--g is used only with --nu (SI input or the SI equivalents)")


def check_dragged_params(p) -> None:
    """Cross-field rules shared by the belt cases (dragged thread, meander onset, ...)."""
    check_thread_params(p)
    if p.contact != "glued":
        raise ParameterError("--contact: the belt contact of the dragged thread is glued (no slip, no rotation); "
                             f"got {p.contact!r}")
    if getattr(p, "V_si", None) is not None:
        if p.nu is None:
            raise ParameterError("--V-si needs --nu (the speed scale is (nu g)^(1/3))")
        P.exclusive(p, "V", "V_si")


#: The largest draw ratio V/U0 (belt speed over exit speed) a steady dragged thread is solved
#: for. The continuation in V from the free-fall speed ends where the residual's round-off floor
#: reaches the acceptance threshold of :mod:`solver.numerics.snes`: the draw ratio it reaches is
#: independent of H, a0 and U0 and falls as the mesh is refined near the contact (measured:
#: V/U0 = 6e4..7.5e4 on the default 80 P3 graded mesh at H = 0.2..2, a0 = 0.01..0.1,
#: U0 = 3e-4..1, i.e. V = 180..225 at the default thread; 3e5 with inertia; 3.6e5 on the
#: uniform 80 P3 mesh; at most 2.5e6 on coarse uniform meshes of 20..30 P2 cells). No mesh
#: reaches 1e7 (a thread that would arrive 3,000 times thinner than it left the nozzle):
#: beyond it a speed is refused; below it a speed beyond the reach of the mesh in use ends in
#: the continuation's SolveError, naming the speed reached. No lower bound: the continuation
#: down in V stops at V = 2e-5..1e-3 depending on H and U0 (V/U0 = 1e-3..2e-2), on every mesh
#: alike, with that SolveError.
MAX_DRAW_RATIO = 1e7


def check_draw_ratio(p) -> None:
    """``--V`` (or ``--V-si``) at most :data:`MAX_DRAW_RATIO` times the thread's exit speed U0.

    Raises:
        ParameterError: naming the flag given and its range for this thread.
    """
    th, _ = thread_from(p)
    hi = MAX_DRAW_RATIO * th.U0
    if getattr(p, "V_si", None) is not None:
        scale = Scales(p.nu, p.g).speed
        name, value, rng, unit = "--V-si", p.V_si, Range(0.0, hi * scale, True, False), " m/s"
        V = p.V_si / scale
    else:
        name, value, rng, unit = "--V", p.V, Range(0.0, hi, True, False), ""
        V = p.V
    if not V <= hi * (1 + 1e-6):     # the bound as printed (6 digits) is accepted
        raise ParameterError(f"{name} must be in {rng}{unit} for this thread, got {value:g} (at most "
                             f"{MAX_DRAW_RATIO:g} times its exit speed U0 = {th.U0:g}: no mesh reaches a steady "
                             "dragged thread at a larger draw ratio V/U0)")


def check_onset_params(p) -> None:
    """Cross-field rules of a case with an :class:`OnsetSearchParams` block."""
    check_dragged_params(p)
    if p.inertia:
        raise ParameterError("--inertia: the meander stability is quasi-static (inertia-free), as in the seed")
    if not p.V_hi_over_Uc > p.V_lo_over_Uc:
        raise ParameterError("--V-hi-over-Uc must exceed --V-lo-over-Uc, got "
                             f"{p.V_hi_over_Uc} and {p.V_lo_over_Uc}")


def thread_from(p, base_terms=("gravity", "stretching", "bending", "twist")) -> tuple[Thread, dict]:
    """The dimensionless :class:`Thread` and a record of the inputs (dimensional and not).

    For a case that does not use ``H`` (a sweep in H), the thread's H is a placeholder
    that the case replaces, and the record leaves H out.
    """
    check_thread_params(p)
    record: dict = {}
    skip = set(P.unused(type(p)))
    if si_given(p):
        sc = Scales(p.nu, p.g)
        H_si = p.H_si if p.H_si is not None else p.H * sc.length
        d = to_dimensionless(p.nu, p.g, H_si, p.a0_si, p.Q_si, p.gamma_si, p.rho)
        H, a0, U0, gamma = d["H"], d["a0"], d["U0"], d["gamma"]
        record["si"] = {"nu_m2_s": p.nu, "g_m_s2": p.g, "H_m": p.H_si, "a0_m": p.a0_si,
                        "Q_m3_s": p.Q_si, "gamma_N_m": p.gamma_si, "rho_kg_m3": p.rho}
        record["scales"] = {k: v for k, v in d.items() if k.endswith(("_m", "_s", "_m_s", "_m3_s"))}
    else:
        H, a0, gamma = p.H, p.a0, p.gamma
        U0 = p.Q / (math.pi * a0**2) if p.Q is not None else p.U0
        if p.nu is not None:
            sc = Scales(p.nu, p.g)
            record["si"] = {"nu_m2_s": p.nu, "g_m_s2": p.g, "H_m": H * sc.length, "a0_m": a0 * sc.length,
                            "Q_m3_s": math.pi * a0**2 * U0 * sc.flow_rate}
    if "H" in skip and "si" in record:
        record["si"].pop("H_m", None)
    terms = tuple(base_terms) + (("inertia",) if p.inertia else ()) + (("surface_tension",) if gamma > 0 else ())
    th = Thread(H=H, a0=a0, U0=U0, gamma=gamma, terms=terms, contact=p.contact)
    dimless = {"H": H, "a0": a0, "U0": U0, "Q": th.Q, "gamma": gamma}
    record["dimensionless"] = {k: v for k, v in dimless.items() if k not in skip}
    record["terms"] = list(terms)
    record["contact"] = p.contact
    return th, record


def disc_from(p):
    """The :class:`~solver.rod.scenes.steady.Discretisation` of the parameters."""
    from solver.rod.problem import Discretisation
    return Discretisation(n_cells=int(p.cells), degree=int(p.degree), beta=p.grading, delta=p.grading_width,
                          beta0=p.grading_nozzle, delta0=p.grading_nozzle_width)
