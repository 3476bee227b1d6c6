r"""From a nozzle and a belt in SI units to the stitch it lays: prediction and design (issue 12).

This module holds the FE side (the coil, :func:`solve_coil`, :func:`coil_curve`), the
thin-ice checks and the forward prediction (:func:`predict`, :func:`report`). The GM side
is :mod:`solver.studies.stitch_table`, the inverse question :mod:`solver.studies.stitch_design`,
and a whole ``stitch`` run (forward or design, its tables and its checks)
:mod:`solver.studies.stitch_run`.

The chain, for a Newtonian fluid of kinematic viscosity :math:`\nu` under gravity :math:`g`,
fed at the flow rate :math:`Q` from a nozzle of radius :math:`a_0` at the height :math:`H^*`
above a belt moving at :math:`V^*`:

1. SI to dimensionless (physics notes, section 1; :mod:`solver.framework.units`): lengths in
   :math:`\ell = (\nu^2/g)^{1/3}`, times in :math:`\tau = (\nu/g^2)^{1/3}`,
   :math:`H = H^*/\ell`, :math:`V = V^*\tau/\ell`.
2. Steady coiling on a fixed plate, by the FE rod (:mod:`solver.rod.scenes.steady`; quasi-static,
   glued contact): :math:`U_c, R_c, \Omega_c` at one height, or :math:`U_c(H)` over a grid of
   heights by natural continuation (:func:`coil_curve`).
3. The geometrical model (seed eqs. 4-6, :mod:`solver.gm`) at :math:`v = V/U_c`. Its lengths
   are in :math:`R_c` and its arc length is :math:`s = U_c t`. The orbit a belt reaches when
   it *speeds up* is the up-sweep's: a quasi-static sweep on a grid of v
   (:class:`~solver.studies.stitch_table.GMTable`), whose last orbit at or below v is carried to v itself
   (:meth:`~solver.studies.stitch_table.GMTable.orbit_at`). The down sweep and a multi-start search give the other
   attracting orbits at v (hysteresis, coexisting patterns).
4. Back to SI: an orbit of period :math:`T` (arc length, units :math:`R_c`) and lateral extent
   :math:`w` (:math:`\max y - \min y`, units :math:`R_c`) lays a stitch of period
   :math:`T R_c/U_c\,\tau`, wavelength :math:`V^*\times` period :math:`= v T R_c\,\ell` and
   width :math:`w R_c\,\ell` (:func:`~solver.studies.stitch_table.stitch_si`). At :math:`v = 0`
   the coil is laid in place (wavelength 0, width :math:`2R_c`); for :math:`v \ge 1` the thread
   is dragged straight (no period, width 0): the GM has the straight pattern at :math:`v = 1`
   only.

Thin ice: each prediction carries the criteria below, their values and a warning when one
is crossed (:func:`thin_ice`). The thresholds come from the FE comparisons tabulated at
the end of this docstring.

* Inertia (the seed's model and the GM are quasi-static). Criterion: the ratio of the
  inertial force to the viscous bending force in the coil, per unit volume
  :math:`(U_c^2/R_c) / (\nu a_c^2 U_c/R_c^4) = U_c R_c^3/(\nu a_c^2)` (viscous against
  inertial coiling). It orders the measured changes better than the
  Froude number :math:`U_c^2/(g R_c)` does. Above 5e-3 the inertial coil's :math:`R_c`
  differs by a few %. ``stitch`` also solves the coil with inertia at that one height and
  reports the change of :math:`U_c, R_c, \Omega_c` and the stitch predicted with the
  inertial scales; more than 2 % is a warning (a stitch's wavelength scales with
  :math:`R_c`).
* Surface tension (the GM's curvature law was fitted without it). Criterion: the inverse
  capillary number at the contact, :math:`\gamma/(\rho\nu U_c)`; above 1e-3 the coil
  changes by a few %. With :math:`\gamma` given, the FE includes the term and ``stitch``
  reports the change against the same thread without it; without :math:`\gamma`, the
  surface tension at which the criterion reaches 1e-3 is reported.
* Nozzle too close: below some height no steady coil exists. Going down in H the FE coil
  shrinks until its branch folds back, and just before the fold its radius falls below
  the thread's: a coil with :math:`R_c < a_c` counts as none (:func:`coil_exists`).
  ``stitch`` then stops with an error (exit 2 naming ``--H-si``); ``stitch_map`` marks
  those heights ``no_coil``. A coil only a few thread radii wide, :math:`R_c/a_c < 2`, is a
  warning: the slender-thread description of both the FE and the GM is rough there.
* The geometrical model alone: its curvature law was fitted at :math:`H = 0.6`,
  :math:`0 < V/U_c < 0.4` (translated coiling, seed Fig. 4); every prediction says where it
  stands from there. Near :math:`v = 1` the FE rod's onset of meandering lies at
  :math:`V_c/U_c = 0.968..0.990` (``meander_onset``, 0.5 <= H <= 1.4), not at the GM's 1.
* Several attracting patterns: past the alternating loops' fold (v = 0.555) both the
  W-pattern and the meanders attract, and which one a speeding-up belt reaches depends on
  how it speeds up (the up sweep lands on the meanders with steps of 0.005 in v, on the
  W-pattern with steps of 0.01). Every coexisting pattern is listed with a warning.

FE comparisons behind the thresholds (P3, 60 cells, glued contact; dimensionless H, a0,
U0; relative change of the coil when the term is switched on):

=====  ======  =======  =================  ===========  ===========
H      a0      U0       U_c R_c^3/a_c^2    dU_c         dR_c
=====  ======  =======  =================  ===========  ===========
0.014  2.3e-4  5.5e-4   6.8e-5             0.00 %       +0.02 %
0.3    0.05    0.05     2.2e-3             +0.02 %      +0.43 %
0.2    0.01    0.01     2.7e-3             +0.05 %      +0.97 %
0.5    0.03    0.003    7.0e-3             +0.27 %      +3.7 %
0.5    0.05    0.05     1.6e-2             +0.01 %      +4.0 %
0.8    0.03    0.003    4.2e-2             +0.77 %      +33 %
1.0    0.05    0.05     9.4e-2             -0.32 %      +47 %
1.2    0.03    0.003    0.21               -3.7 %       +35 %
=====  ======  =======  =================  ===========  ===========

Surface tension (same threads; gamma in units rho nu^(4/3) g^(1/3)): gamma/U_c =
7.3e-4, 1.2e-3, 1.6e-3, 1.9e-3 changed U_c by -0.7, -2.7, -0.7, -4.9 %; 4.6e-3, 7.3e-3,
7.6e-3, 1.2e-2, 1.6e-2 by -4.7, -7.1, -6.2, -25, -7.0 %; 1.9e-2 to 0.16 by -41 to -61 %.
R_c changes less (below a tenth of the U_c change at the small ratios).
"""
from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from solver.errors import SolveError
from solver.framework.units import Scales
from solver.studies.stitch_table import GMTable, Stitch

log = logging.getLogger(__name__)

#: Patterns a design can ask for: those with a wavelength on the belt.
DESIGN_PATTERNS = ("translated_coiling", "alternating_loops", "W_pattern", "meanders")

#: Thin-ice thresholds (module docstring).
INERTIA_RATIO_WARN = 5e-3
CAPILLARY_RATIO_WARN = 1e-3
FE_CHANGE_WARN = 0.02
SLENDER_WARN = 2.0
#: Where the seed fitted the GM's curvature law (seed Fig. 4).
GM_FIT_H = 0.6
GM_FIT_V = (0.0, 0.4)
#: The FE rod's onset of meandering, V_c/U_c over 0.5 <= H <= 1.4 (``meander_onset``, README).
FE_ONSET = (0.968, 0.990)


@dataclass(frozen=True)
class Coil:
    """A steady coil in the units of the physics notes (nu = g = 1).

    Attributes:
        H: fall height.
        U_c, R_c, Omega_c: laying speed, coil radius and angular frequency (U_c = R_c Omega_c).
        L: length of the hanging thread.
        a_contact: thread radius at the contact.
    """

    H: float
    U_c: float
    R_c: float
    Omega_c: float
    L: float
    a_contact: float

    @classmethod
    def of(cls, H: float, res) -> Coil:
        """The coil of a :class:`~solver.rod.scenes.steady.SteadyResult` at height ``H``."""
        return cls(float(H), res.U_c, res.R_c, res.Omega_c, res.L, res.a_contact)

    def si(self, sc: Scales) -> dict:
        """The coil in SI units."""
        return dict(H_si=self.H * sc.length, U_c_si=self.U_c * sc.speed, R_c_si=self.R_c * sc.length,
                    Omega_c_si=self.Omega_c / sc.time, coil_period_si=2 * math.pi / self.Omega_c * sc.time,
                    L_si=self.L * sc.length, a_contact_si=self.a_contact * sc.length)


# -- the coil, one height or a grid of heights ---------------------------------------------------

def solve_coil(thread, disc, petsc_options=None) -> tuple[object, Coil]:
    """Build and solve the steady coil of ``thread`` (no initial guess needed).

    Returns:
        (the SteadyCoiling problem, its :class:`Coil`).

    Raises:
        SolveError: no steady coil found (the message says so and names H).
    """
    from solver.rod.scenes.steady import SteadyCoiling, solve_robust

    prob = SteadyCoiling(thread, disc, petsc_options)
    res, _ = solve_robust(prob)
    coil = Coil.of(thread.H, res)
    if not coil_exists(coil):
        raise SolveError(f"no coil at H = {thread.H:.4g}: the steady solution's coil radius R_c = {coil.R_c:.3g} is "
                         f"smaller than the thread's radius a_c = {coil.a_contact:.3g} there (the nozzle is too close "
                         "to the belt for a coil)", "coil_narrower_than_thread")
    return prob, coil


def coil_exists(coil: Coil) -> bool:
    """A coil at least as wide as the thread it is made of (R_c >= a_c).

    Going down in height, the FE coil shrinks until its branch folds back; just before the
    fold its radius falls below the thread's (measured: R_c/a_c = 0.66-0.70 at the last
    heights before the fold, for two nozzles). Such a "coil" would be narrower than the
    thread itself: the thread piles up instead, so these heights count as having no coil.
    """
    return coil.R_c >= coil.a_contact


@dataclass
class CoilCurve:
    """Coils over a grid of heights; None where no coil was found.

    Attributes:
        H: the heights (increasing).
        coils: a :class:`Coil` or None per height.
        failure: why the continuation stopped (empty if every height has a coil).
        newton_iterations: total over the curve.
    """

    H: np.ndarray
    coils: list
    failure: str = ""
    newton_iterations: int = 0

    def column(self, name: str) -> np.ndarray:
        """One field of the coils as an array (NaN where there is none)."""
        return np.array([getattr(c, name) if c is not None else np.nan for c in self.coils])


def coil_curve(thread, disc, heights: Sequence[float], petsc_options=None,
               progress: Callable[[], None] | None = None) -> CoilCurve:
    """U_c(H), R_c(H), ... over increasing ``heights`` by natural continuation, from the top down.

    The top height is solved without an initial guess, then each lower one starts from the
    secant prediction of the two above (:func:`solver.numerics.continuation.natural_step`). Going
    down, the coil shrinks until the branch folds back (no coil below): the first height
    whose coil is narrower than the thread (:func:`coil_exists`) or whose step fails even
    when halved twice ends the curve, and it and all lower heights get None.

    Raises:
        SolveError: no coil even at the top height.
    """
    from solver.numerics.continuation import natural_step

    H = np.asarray(heights, float)
    coils: list = [None] * H.size
    prob, top = solve_coil(thread.with_(H=float(H[-1])), disc, petsc_options)
    coils[-1] = top
    if progress:
        progress()
    prev, failure, its = None, "", 0
    for k in range(H.size - 2, -1, -1):
        here = (prob.get_param(), prob.vector().copy())
        try:
            # a failed step near the fold costs two 50-iteration Newton solves: give up early
            r, n = natural_step(prob, float(H[k]), previous=prev, min_fraction=0.25)
        except SolveError as e:
            here[1].destroy()
            failure = f"no coil found below H = {H[k + 1]:.6g} (continuation down to {H[k]:.6g}: {e})"
            break
        its += n
        if prev is not None:
            prev[1].destroy()
        prev = here
        c = Coil.of(H[k], r)
        if not coil_exists(c):
            failure = (f"no coil below H = {H[k + 1]:.6g}: at H = {H[k]:.6g} the coil would be narrower than the "
                       f"thread (R_c/a_c = {c.R_c / c.a_contact:.3g})")
            break
        coils[k] = c
        if progress:
            progress()
    if prev is not None:
        prev[1].destroy()
    return CoilCurve(H, coils, failure, its)


def compare_terms(thread, disc, base: Coil, petsc_options=None, *, add=(), drop=()) -> dict:
    """The same coil solved with physics terms added or dropped: the relative changes.

    Returns:
        U_c, R_c, Omega_c of the other coil and their relative changes, or ``error``.
    """
    terms = tuple(t for t in thread.terms if t not in drop) + tuple(add)
    other = thread.with_(terms=terms, gamma=0.0 if "surface_tension" in drop else thread.gamma)
    try:
        _, c = solve_coil(other, disc, petsc_options)
    except SolveError as e:
        return {"terms": list(terms), "error": str(e)}
    rel = {k: (getattr(c, k) - getattr(base, k)) / getattr(base, k) for k in ("U_c", "R_c", "Omega_c")}
    return {"terms": list(terms), "coil": c, "U_c": c.U_c, "R_c": c.R_c, "Omega_c": c.Omega_c,
            "relative_change": rel, "largest_relative_change": max(abs(x) for x in rel.values())}


# -- groups and thin ice ---------------------------------------------------------------------------

def groups(thread, sc: Scales, gamma_si: float, rho: float) -> dict:
    """The dimensionless groups of the physics notes, section 1 (Pi3 only with gamma)."""
    Q_si = thread.Q * sc.flow_rate
    d = 2 * thread.a0 * sc.length
    out = {"H": thread.H, "a0": thread.a0, "U0": thread.U0, "Q": thread.Q, "gamma": thread.gamma,
           "Pi1": (sc.nu**5 / (sc.g * Q_si**3)) ** 0.2, "Pi2": (sc.nu * Q_si / (sc.g * d**4)) ** 0.25}
    if gamma_si > 0:
        out["Pi3"] = gamma_si * d**2 / (rho * sc.nu * Q_si)
    return out


def inertia_ratio(coil) -> float:
    """U_c R_c^3/(nu a_c^2): inertial over viscous bending force in the coil (arrays allowed)."""
    return np.asarray(coil.U_c) * np.asarray(coil.R_c) ** 3 / np.asarray(coil.a_contact) ** 2


def thin_ice(coil: Coil, v: float, sc: Scales, *, gamma: float = 0.0, rho: float = 1000.0,
             inertia_fe: dict | None = None, capillary_fe: dict | None = None) -> tuple[dict, list]:
    """The thin-ice criteria of one setting and the warnings they raise (module docstring).

    Args:
        coil: the (inertia-free) coil.
        v: V/U_c.
        sc: SI scales.
        gamma: dimensionless surface tension of the thread (0: not given).
        rho: density (SI), for the surface tension.
        inertia_fe: :func:`compare_terms` with inertia added (None: not computed).
        capillary_fe: :func:`compare_terms` with surface tension dropped (None: not computed).

    Returns:
        (criteria dict, list of warning lines).
    """
    warns = []
    I_V = float(inertia_ratio(coil))
    inertia = {"criterion": "U_c R_c^3/(nu a_c^2): inertial over viscous bending force in the coil",
               "inertia_to_viscous": I_V, "inertia_to_gravity": coil.U_c**2 / coil.R_c,
               "threshold": INERTIA_RATIO_WARN, "fe_threshold": FE_CHANGE_WARN}
    big_fe = False
    if inertia_fe is not None:
        inertia["fe_with_inertia"] = {k: v_ for k, v_ in inertia_fe.items() if k != "coil"}
        big_fe = inertia_fe.get("largest_relative_change", 0.0) > FE_CHANGE_WARN
        if "error" in inertia_fe:
            warns.append(f"inertia check: the coil with inertia was not found ({inertia_fe['error']})")
    inertia["significant"] = bool(I_V > INERTIA_RATIO_WARN or big_fe)
    if inertia["significant"]:
        msg = (f"inertia not negligible: U_c R_c^3/(nu a_c^2) = {I_V:.3g} (threshold {INERTIA_RATIO_WARN:g})")
        if inertia_fe is not None and "relative_change" in inertia_fe:
            rc = inertia_fe["relative_change"]
            msg += (f"; with inertia the FE coil changes by U_c {100 * rc['U_c']:+.1f} %, R_c {100 * rc['R_c']:+.1f} %,"
                    f" Omega_c {100 * rc['Omega_c']:+.1f} %")
        warns.append(msg + " (the GM and the seed's model are quasi-static)")
    cap = {"criterion": "gamma/(rho nu U_c): inverse capillary number at the contact",
           "threshold": CAPILLARY_RATIO_WARN, "given": gamma > 0}
    mu_U = rho * sc.nu * coil.U_c * sc.speed
    if gamma > 0:
        ratio = gamma / coil.U_c
        cap["capillary_to_viscous"] = ratio
        big_fe = False
        if capillary_fe is not None:
            cap["fe_without_surface_tension"] = {k: v_ for k, v_ in capillary_fe.items() if k != "coil"}
            big_fe = capillary_fe.get("largest_relative_change", 0.0) > FE_CHANGE_WARN
        cap["significant"] = bool(ratio > CAPILLARY_RATIO_WARN or big_fe)
        if cap["significant"]:
            msg = f"surface tension matters: gamma/(rho nu U_c) = {ratio:.3g} (threshold {CAPILLARY_RATIO_WARN:g})"
            if capillary_fe is not None and "relative_change" in capillary_fe:
                rc = capillary_fe["relative_change"]
                msg += (f"; the FE coil includes it (without it: U_c {100 * rc['U_c']:+.1f} %,"
                        f" R_c {100 * rc['R_c']:+.1f} %)")
            warns.append(msg + ", but the GM's curvature law was fitted without it")
    else:
        g_crit = CAPILLARY_RATIO_WARN * mu_U
        cap["gamma_si_at_threshold"] = g_crit
        cap["rho_assumed_kg_m3"] = rho
        cap["significant"] = None
        warns.append(f"surface tension not given, left out: it changes the coil by a few % once gamma exceeds "
                     f"about {g_crit:.2g} N/m (gamma/(rho nu U_c) = {CAPILLARY_RATIO_WARN:g}, rho = {rho:g} kg/m^3;"
                     " most liquids: 0.02-0.07 N/m); give --gamma-si")
    slender = coil.R_c / coil.a_contact
    nozzle = {"criterion": "R_c/a_c: coil radius over thread radius at the contact", "R_c_over_a_c": slender,
              "threshold": SLENDER_WARN, "coil_exists": True}
    if slender < SLENDER_WARN:
        warns.append(f"the coil is only {slender:.3g} thread radii wide (R_c/a_c < {SLENDER_WARN:g}): the nozzle is "
                     "close to the belt for a slender coil; FE and GM are rough here"
                     + (" (the coil is narrower than the thread)" if slender < 1 else ""))
    inside_v = GM_FIT_V[0] <= v <= GM_FIT_V[1]
    gm = {"fit": {"H": GM_FIT_H, "V_over_U_c": list(GM_FIT_V)}, "H": coil.H, "V_over_U_c": v,
          "fe_onset_of_meandering_V_over_U_c": list(FE_ONSET)}
    where = (f"H = {coil.H:.3g} (fit: {GM_FIT_H:g}), V/U_c = {v:.3g} ({'inside' if inside_v else 'outside'} the fit's "
             f"{GM_FIT_V[0]:g}..{GM_FIT_V[1]:g})")
    warns.append("the pattern, period and width come from the geometrical model alone (no belt simulation), whose "
                 f"curvature law was fitted at H = {GM_FIT_H:g}, {GM_FIT_V[0]:g} < V/U_c < {GM_FIT_V[1]:g}: "
                 f"here {where}")
    if 0.95 <= v <= 1.05:
        warns.append(f"near the onset of meandering: the GM lays straight from V/U_c = 1, the FE rod already from "
                     f"V_c/U_c = {FE_ONSET[0]:g}..{FE_ONSET[1]:g} (meander_onset, 0.5 <= H <= 1.4)")
    return {"inertia": inertia, "surface_tension": cap, "nozzle_height": nozzle, "geometrical_model": gm}, warns


# -- a forward prediction ----------------------------------------------------------------------------

@dataclass
class Prediction:
    """The stitch at one setting: the primary pattern and the others that coexist there.

    Attributes:
        coil: the coil that sets the scales.
        V: dimensionless belt speed.
        primary: the pattern reached by a belt that speeds up to V.
        coexisting: the other attracting patterns at V (slowing down, other starts).
        hysteresis: the up/down window around V (:meth:`GMTable.hysteresis`), or None.
        windows: the v ranges of the attractors neither sweep meets (:meth:`GMTable.other_windows`).
    """

    coil: Coil
    V: float
    primary: Stitch
    coexisting: list
    hysteresis: dict | None
    windows: list = field(default_factory=list)

    @property
    def v(self) -> float:
        """V/U_c."""
        return self.V / self.coil.U_c


def predict(table: GMTable, coil: Coil, V: float, multistart: bool = True) -> Prediction:
    """The stitch laid at belt speed ``V`` under ``coil`` (module docstring, steps 3-4).

    Raises:
        SolveError: the GM found no attracting orbit along the up sweep.
    """
    v = V / coil.U_c
    primary = table.orbit_at(v, "up")
    if primary is None:
        raise SolveError(f"the GM's up sweep has no orbit below V/U_c = {v:g}", "no_orbit")
    others = []
    if v < 1.0:
        cands = []
        try:
            d = table.orbit_at(v, "down")
            if d is not None:
                cands.append(d)
        except SolveError as e:
            log.warning("no orbit at v=%g along the down sweep: %s", v, e)
        if multistart:
            cands += table.attractors_at(v)
        seen = {primary.key()}
        for c in cands:
            stable = not c.multipliers_abs or max(c.multipliers_abs) < 1.0
            if c.key() not in seen and stable:
                seen.add(c.key())
                others.append(c)
    return Prediction(coil, V, primary, others, table.hysteresis(v), table.other_windows())


def report(pred: Prediction, sc: Scales) -> dict:
    """The prediction as JSON-ready numbers, SI and dimensionless (the summary's core keys)."""
    c, p = pred.coil, pred.primary
    si = p.si(c, sc)
    hyst = None
    if pred.hysteresis is not None:
        h = pred.hysteresis
        hyst = {**h, "V_si": [x * c.U_c * sc.speed for x in h["v"]]}
    return {
        "pattern": p.pattern,
        "U_c_si": c.U_c * sc.speed,
        "V_si": pred.V * sc.speed,
        "V_over_U_c": pred.v,
        "period_si": si["period_si"],
        "wavelength_si": si["wavelength_si"],
        "width_si": si["width_si"],
        "frequency_si": None if si["period_si"] in (None, 0.0) else 1.0 / si["period_si"],
        "coexisting_patterns": [o.si(c, sc) for o in pred.coexisting],
        "hysteresis": hyst,
        "other_branches": [{**w, "V_si": [x * c.U_c * sc.speed for x in w["v"]]} for w in pred.windows],
        "Omega_c": c.Omega_c, "R_c": c.R_c, "U_c": c.U_c, "V": pred.V,
        "coil_si": c.si(sc),
        "gm": {"v": pred.v, "period_R_c": p.T, "wavelength_R_c": p.wavelength, "width_R_c": p.width,
               "period_over_coil": None if p.T is None else p.T / (2 * math.pi),
               "multipliers_abs": p.multipliers_abs, "reached_by": p.reached_by,
               "coexisting": [{"pattern": o.pattern, "period_R_c": o.T, "width_R_c": o.width,
                               "reached_by": o.reached_by} for o in pred.coexisting]},
    }

