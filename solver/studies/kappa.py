r"""The curvature law :math:`\kappa(r, \phi)` measured on belt runs (seed eq. 3, Fig. 3).

The geometrical model (physics notes section 7) closes the kinematics of the contact point
with the curvature :math:`\kappa` of the deposited trace at the contact, taken as a function
of the contact's polar position :math:`r` (distance from the nozzle's vertical) and of
:math:`\phi = \theta - \psi`, the angle from the radial direction to the trace tangent
:math:`\mathbf t = -\mathbf d_3(L)`. The seed fits DVR runs of translated coiling
(H = 0.6, 0 < V/U_c < 0.4) with, lengths in units of the steady-coiling radius R_c,

.. math::

    \kappa = \sqrt r\,(1 + A(\phi)\,r)\sin\phi, \qquad
    A(\phi) = \frac{b^2\cos\phi}{1 - b\cos\phi}, \qquad b = 0.715 .

This module measures the same law on our own rod, from the contact-point time series that a
``belt`` run writes (``contact.csv``: t, r, phi, kappa, ... in the rod's units, one row per
time step), in three parts:

* :func:`trace_curvature`: the signed curvature of a planar curve from its samples, used on
  the laid trace (``trace.csv``) to cross-check the run's own ``kappa`` column;
* :func:`fit_b`: the least-squares fit of b, its standard error, the residual and the
  collapse statistic of the seed's Fig. 3;
* :func:`table_law`: a tabulated law (the seed law plus a low-order correction, fitted
  together), written on a grid as the CSV that ``gm_orbit --kappa-table`` reads.

:func:`fit_runs` does all three for a list of :class:`BeltRun`; :func:`fit_folders` reads the
runs from ``belt`` results folders first.

Sampling, weights. Only the periodic part of each run is used (``t >= measure_from``). The
time steps are not uniform, so each sample is weighted by its share of the time window
(trapezoid rule): the fit minimises the time average of the squared residual, not an average
over steps that an adaptive integrator crowds where the motion is fast. Each run's weights
sum to one, so that every belt speed counts equally however long it was measured.

Uncertainty of b. The samples of one run are neither independent nor few: a periodic orbit
sampled a thousand times per period holds little more information than one period, and the
residuals of a law fitted to deterministic simulations are mostly systematic. The reported
standard error is the cluster-robust ("sandwich") estimate of the weighted least squares,

.. math::

    \sigma_b^2 = \frac{K}{K - 1}\,\frac{\sum_k g_k^2}{H^2}, \qquad
    g_k = \sum_{i \in k} w_i\,J_i\,e_i, \qquad H = \sum_i w_i J_i^2,

(:math:`e_i` the residuals, :math:`J_i = \partial\kappa/\partial b`), computed with two
clusterings, and the larger of the two is reported:

* blocks of one period of the pattern in each run: honest for noise whose correlation time is
  shorter than a period, however finely it is sampled;
* whole runs (with at least three runs): honest when the residuals are systematic and differ
  from one belt speed to the next (the law's own error), since the periods of one run then
  repeat one another. With fewer than three runs this part is not estimated (a warning says
  so).

The estimate counting every sample as independent is also returned
(:attr:`BFit.uncertainty_iid`), only to show how wrong it would be.
"""
from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from solver.gm.curvature import SEED_B, CurvatureLaw, fit_table, seed_law

#: columns of a belt run's contact.csv that the fit reads
CONTACT_COLUMNS = ("t", "r", "phi", "kappa")
#: columns of trace.csv used by the curvature cross-check
TRACE_COLUMNS = ("t_laid", "x", "y")
#: fewest samples a run must have in its periodic window
MIN_SAMPLES = 20
#: coiling periods after a contact event (touchdown, roll, stick, unstick) left out of the fit
EVENT_GAP = 0.05
#: powers of r of the tabulated law's correction (sqrt(r) at the axis, as the seed's law)
TABLE_EXPONENTS = (0.5, 1.5)
#: relative ridge penalty of the correction's coefficients (scale: the mean diagonal of the
#: weighted normal matrix): keeps combinations the data do not constrain near zero
TABLE_RIDGE = 1e-5
#: grid on which the tabulated law is written: 0 < r <= TABLE_R_MAX, phi over the circle
TABLE_R_MAX = 3.0
TABLE_NR = 30
TABLE_NPHI = 48
#: the file of a kappa_fit folder that holds the tabulated law (gm_check reads it; so does
#: ``gm_orbit --kappa-table``)
TABLE_FILE = "kappa_table.csv"
#: samples where sqrt(r) |1 + A r| is below this are left out of the collapse statistic
#: (the rescaled curvature divides by it)
COLLAPSE_MIN_SCALE = 0.05


# ---------------------------------------------------------------------------------------
# curvature of a sampled planar curve


def trace_curvature(x, y) -> np.ndarray:
    r"""Signed curvature at every sample of a planar curve traversed in sample order.

    The circle through three consecutive points (Menger curvature,
    :math:`2\,(\mathbf a \times \mathbf b) / (|\mathbf a|\,|\mathbf b|\,|\mathbf a + \mathbf b|)`
    with :math:`\mathbf a, \mathbf b` the two chords) has the curvature of the curve at the
    mean arc length of the three points, to second order in the spacing, whatever the spacing:
    each value is therefore placed at that mean (arc length measured along the chords) and
    interpolated linearly back to the samples (extrapolated linearly at the two ends).

    Exact (to round-off) on circles for any spacing, since the three-point circle is the
    circle itself; second-order accurate on any smooth curve, uniform spacing or not (tests:
    ellipse, clothoid). Positive when the curve turns counter-clockwise (the seed's sign:
    steady coiling at V = 0 has kappa R_c = +1). Consecutive repeated points are merged.

    Args:
        x, y: coordinates of at least three distinct points, in curve order.

    Returns:
        curvature at each sample (1/length), same length as ``x``.

    Raises:
        ValueError: fewer than three distinct points, non-finite input, or three
            consecutive points on a line with a reversal (a cusp: no tangent).
    """
    x, y = np.asarray(x, float).ravel(), np.asarray(y, float).ravel()
    if x.size != y.size or not np.all(np.isfinite(x)) or not np.all(np.isfinite(y)):
        raise ValueError("trace_curvature: x and y must be finite and of equal length")
    if x.size < 3:
        raise ValueError("trace_curvature: need at least three points")
    step = np.hypot(np.diff(x), np.diff(y))
    scale = max(float(np.max(np.abs(x))), float(np.max(np.abs(y))), 1e-300)
    keep = np.concatenate([[True], step > 1e-13 * scale])
    # each sample maps to the last distinct point at or before it
    owner = np.cumsum(keep) - 1
    xd, yd = x[keep], y[keep]
    if xd.size < 3:
        raise ValueError("trace_curvature: need at least three distinct points")
    dx, dy = np.diff(xd), np.diff(yd)
    a = np.hypot(dx, dy)
    s = np.concatenate([[0.0], np.cumsum(a)])
    c = np.hypot(xd[2:] - xd[:-2], yd[2:] - yd[:-2])
    if np.any(c <= 1e-13 * scale):
        raise ValueError("trace_curvature: the curve turns back on itself (a cusp)")
    k = 2.0 * (dx[:-1] * dy[1:] - dy[:-1] * dx[1:]) / (a[:-1] * a[1:] * c)
    sc = (s[:-2] + s[1:-1] + s[2:]) / 3.0
    out = _interp_linear(s, sc, k)
    return out[owner]


def _interp_linear(xq, xp, fp) -> np.ndarray:
    """Piecewise-linear interpolation of (xp, fp) at xq, extrapolated linearly past the ends."""
    if xp.size == 1:
        return np.full(xq.shape, fp[0])
    out = np.interp(xq, xp, fp)
    lo, hi = xq < xp[0], xq > xp[-1]
    out[lo] = fp[0] + (xq[lo] - xp[0]) * (fp[1] - fp[0]) / (xp[1] - xp[0])
    out[hi] = fp[-1] + (xq[hi] - xp[-1]) * (fp[-1] - fp[-2]) / (xp[-1] - xp[-2])
    return out


# ---------------------------------------------------------------------------------------
# the seed's law as a function of b


def seed_form(r, phi, b: float):
    r"""The seed's law and its derivative in b, at arrays (r, phi) in units of R_c.

    Returns:
        (kappa, dkappa/db, sqrt(r) (1 + A r)): the last is the scale the seed's Fig. 3
        divides by (:math:`\kappa / (\sqrt r (1 + A r)) = \sin\phi` on the law).
    """
    r, phi = np.asarray(r, float), np.asarray(phi, float)
    c, s = np.cos(phi), np.sin(phi)
    d = 1.0 - b * c
    A = b * b * c / d
    sr = np.sqrt(r)
    scale = sr * (1.0 + A * r)
    dA = b * c * (2.0 - b * c) / (d * d)
    return scale * s, sr * r * s * dA, scale


# ---------------------------------------------------------------------------------------
# samples and the fit of b


@dataclass
class Samples:
    """Contact-point samples in units of R_c, with their weights and clusters.

    Attributes:
        r, phi, kappa: r / R_c, phi, kappa R_c.
        weight: share of the time window of each sample (each run's weights sum to 1).
        run: index of the run each sample comes from.
        block: index of the period block (unique over all runs).
        t: time of each sample (rod units), for the tables.
    """

    r: np.ndarray
    phi: np.ndarray
    kappa: np.ndarray
    weight: np.ndarray
    run: np.ndarray
    block: np.ndarray
    t: np.ndarray

    @property
    def size(self) -> int:
        """Number of samples."""
        return int(self.r.size)


@dataclass
class BFit:
    """The least-squares fit of b (module docstring for the uncertainty).

    Attributes:
        b: the fitted constant.
        uncertainty: its standard error: the larger of the block and run estimates.
        uncertainty_blocks: cluster-robust standard error, clusters = one period of a run.
        uncertainty_runs: the same with clusters = runs (NaN with fewer than three runs).
        uncertainty_iid: what counting every sample as independent would claim.
        rms: weighted RMS residual, units 1/R_c.
        rms_relative: ``rms`` over the weighted RMS of kappa.
        newton_step: the Gauss-Newton step left at b (the first-order condition; round-off).
        blocks, runs: numbers of clusters of each kind.
    """

    b: float
    uncertainty: float
    uncertainty_blocks: float
    uncertainty_runs: float
    uncertainty_iid: float
    rms: float
    rms_relative: float
    newton_step: float
    blocks: int
    runs: int


def _sandwich(J, e, w, labels) -> float:
    """Cluster-robust standard error of a one-parameter weighted least-squares fit."""
    H = float(np.sum(w * J * J))
    _, inv = np.unique(labels, return_inverse=True)
    g = np.bincount(inv, weights=w * J * e)
    K = g.size
    if K < 2 or H <= 0.0:
        return math.nan
    return math.sqrt(K / (K - 1) * float(np.sum(g * g))) / H


def _objective(sm: Samples, b: float) -> float:
    k, _, _ = seed_form(sm.r, sm.phi, b)
    return float(np.sum(sm.weight * (sm.kappa - k) ** 2))


def _minimise_b(objective, b_grid: int = 199) -> float:
    """Minimise a function of b over (0, 1): a scan on ``b_grid`` interior points, then Brent's method.

    The scan guards against a non-convex objective; Brent's method refines the best bracket.

    Raises:
        ValueError: the best b is at an end of (0, 1) (the data do not determine it).
    """
    from scipy.optimize import minimize_scalar
    grid = np.linspace(0.0, 1.0, b_grid + 2)[1:-1]
    vals = np.array([objective(b) for b in grid])
    j = int(np.argmin(vals))
    if j == 0 or j == grid.size - 1:
        raise ValueError(f"the best b lies at the end of (0, 1) (b = {grid[j]:.3g}): the seed's law "
                         "does not fit these runs")
    res = minimize_scalar(objective, bounds=(grid[j - 1], grid[j + 1]), method="bounded",
                          options=dict(xatol=1e-10))
    return float(res.x)


def fit_b(sm: Samples, b_grid: int = 199) -> BFit:
    """Fit b in (0, 1) by weighted least squares: a grid scan, Brent's method, Gauss-Newton.

    The objective need not be convex in b, so it is scanned on ``b_grid`` interior points of
    (0, 1) first; the best bracket is refined by Brent's method, then by Gauss-Newton steps
    until the step is below 1e-14.

    Raises:
        ValueError: no samples, or the data do not determine b (the best b is at an end of
            (0, 1), or the law does not depend on b at these samples: all at phi = pi/2).
    """
    if sm.size == 0:
        raise ValueError("fit_b: no samples")
    b = _minimise_b(lambda b: _objective(sm, b), b_grid)
    w = sm.weight
    # Gauss-Newton polish: Brent's tolerance is on b; this brings the first-order
    # condition sum w J e = 0 to round-off (the last step is reported)
    for _ in range(4):
        k, J, _ = seed_form(sm.r, sm.phi, b)
        e = sm.kappa - k
        H = float(np.sum(w * J * J))
        if not H > 0.0:
            raise ValueError("the law does not depend on b at these samples (phi = pi/2 everywhere?)")
        step = float(np.sum(w * J * e)) / H
        if not 0.0 < b + step < 1.0:
            break
        b += step
        if abs(step) < 1e-14:
            break
    k, J, _ = seed_form(sm.r, sm.phi, b)
    e = sm.kappa - k
    step = float(np.sum(w * J * e)) / float(np.sum(w * J * J))
    wsum = float(np.sum(w))
    rms = math.sqrt(float(np.sum(w * e * e)) / wsum)
    krms = math.sqrt(float(np.sum(w * sm.kappa ** 2)) / wsum)
    s_blocks = _sandwich(J, e, w, sm.block)
    n_runs = int(np.unique(sm.run).size)
    s_runs = _sandwich(J, e, w, sm.run) if n_runs >= 3 else math.nan
    s_iid = _sandwich(J, e, w, np.arange(sm.size))
    # the larger of the two honest estimates (a NaN one, e.g. too few runs, does not count)
    s = float(np.nanmax([s_blocks, s_runs])) if np.isfinite([s_blocks, s_runs]).any() else math.nan
    return BFit(b, s, s_blocks, s_runs, s_iid, rms, rms / krms if krms > 0 else math.nan, step,
                int(np.unique(sm.block).size), n_runs)


def collapse(sm: Samples, b: float):
    r"""The seed's Fig. 3: :math:`\kappa / (\sqrt r\,(1 + A r))` against :math:`\phi`.

    Returns:
        (y, used, rms): the rescaled curvature at every sample (NaN where the scale
        :math:`\sqrt r\,|1 + A r|` is below :data:`COLLAPSE_MIN_SCALE`), the mask of the
        samples used, and the weighted RMS of :math:`y - \sin\phi` over them (0 on the law).
    """
    _, _, scale = seed_form(sm.r, sm.phi, b)
    used = np.abs(scale) >= COLLAPSE_MIN_SCALE
    y = np.full(sm.size, np.nan)
    y[used] = sm.kappa[used] / scale[used]
    w = sm.weight[used]
    d = y[used] - np.sin(sm.phi[used])
    rms = math.sqrt(float(np.sum(w * d * d)) / float(np.sum(w))) if np.any(used) else math.nan
    return y, used, rms


# ---------------------------------------------------------------------------------------
# the tabulated law


@dataclass
class TableLaw:
    """A tabulated law and what it is worth.

    Attributes:
        law: the series law the GM will use (``fit_table`` of the grid, the reader's basis).
        b: b' of the seed law the correction is added to (fitted with it).
        r, phi, kappa: the grid written to the CSV (flattened).
        correction: coefficients of the correction r^p sin(n phi), shape (len(p), modes).
        rms: weighted RMS residual of the table on the samples (1/R_c).
        projection_rms: RMS over the grid of the reader's refit minus the intended values
            (seed law with b' plus the correction): the table's interpolation error.
        projection_max: the largest such difference on the grid.
        trusted: the box of (r, phi) the samples cover (weighted 1 % to 99 % quantiles),
            and its mirror image phi -> -phi by the odd symmetry.
        correction_max_inside, correction_max_outside: the largest |table - seed law(b')|
            on the grid inside and outside the trusted box.
    """

    law: CurvatureLaw
    b: float
    r: np.ndarray
    phi: np.ndarray
    kappa: np.ndarray
    correction: np.ndarray
    rms: float
    projection_rms: float
    projection_max: float
    trusted: dict
    correction_max_inside: float
    correction_max_outside: float


def _weighted_quantile(x, w, q) -> float:
    order = np.argsort(x)
    cw = np.cumsum(w[order])
    return float(np.interp(q * cw[-1], cw, x[order]))


def _correction_basis(r, phi, modes: int) -> np.ndarray:
    cols = [np.asarray(r, float) ** p * np.sin(n * np.asarray(phi, float))
            for p in TABLE_EXPONENTS for n in range(1, modes + 1)]
    return np.column_stack(cols) if cols else np.zeros((np.size(r), 0))


def table_law(sm: Samples, modes: int = 4) -> TableLaw:
    r"""The tabulated law: the seed's law plus a low-order correction, fitted together.

    The law is :math:`\kappa_{b'}(r, \phi) + \sum_{p \in \{1/2, 3/2\}} \sum_{n=1}^{N}
    c_{pn} r^p \sin n\phi` (odd in phi, vanishing at the axis), fitted to the samples by
    weighted least squares in b' and c together (variable projection: for each b' the
    coefficients c solve a linear problem, with a small ridge penalty :data:`TABLE_RIDGE` so
    that combinations the samples do not constrain stay near zero; b' minimises what is left).
    Fitting b' with the correction, not taking b from the plain fit, matters: the plain fit of
    b absorbs part of any departure from the seed's form, and the difference of two seed laws
    is not a low-order series. The law is then sampled on the grid
    0 < r <= :data:`TABLE_R_MAX`, phi in [-pi, pi), and projected with
    :func:`solver.gm.curvature.fit_table` (the very fit ``--kappa-table`` applies to the CSV,
    with its default basis); the grid values written are those of the projected law, so that
    the GM reading the CSV uses exactly this law.

    Where to trust it: inside the box of (r, phi) the samples cover (and its mirror image).
    Outside it is the seed law with b' plus the correction's extrapolation, which the low order
    and the ridge keep smooth but not right; ``correction_max_outside`` says how far it then is
    from the seed's form. Beyond r = TABLE_R_MAX the series is extrapolated by its powers of r.

    Args:
        modes: N, 0 to 12 (0: the projected seed law with the plain fit's b).
    """
    if not (isinstance(modes, int) and not isinstance(modes, bool) and 0 <= modes <= 12):
        raise ValueError(f"table_law: modes must be an integer in [0, 12], got {modes!r}")
    W = sm.weight
    B = _correction_basis(sm.r, sm.phi, modes)
    if B.shape[1]:
        N = B.T @ (W[:, None] * B)
        N += TABLE_RIDGE * float(np.trace(N)) / B.shape[1] * np.eye(B.shape[1])
        cho = np.linalg.cholesky(N)

        def solve(b):
            e = sm.kappa - seed_form(sm.r, sm.phi, b)[0]
            rhs = B.T @ (W * e)
            c = np.linalg.solve(cho.T, np.linalg.solve(cho, rhs))
            # the minimum of the regularised objective for this b
            return float(np.sum(W * e * e) - rhs @ c), c

        b = _minimise_b(lambda b: solve(b)[0])
        coef = solve(b)[1]
    else:
        b, coef = _minimise_b(lambda b: _objective(sm, b)), np.zeros(0)
    rr, pp = np.meshgrid(np.linspace(TABLE_R_MAX / TABLE_NR, TABLE_R_MAX, TABLE_NR),
                         np.linspace(-np.pi, np.pi, TABLE_NPHI, endpoint=False), indexing="ij")
    rr, pp = rr.ravel(), pp.ravel()
    base = seed_law(b)(rr, pp)
    want = base + _correction_basis(rr, pp, modes) @ coef
    law = fit_table(rr, pp, want, name=f"kappa_fit table (b={b:.6g}, {modes} modes)")
    kap = law(rr, pp)
    w = sm.weight
    rms = math.sqrt(float(np.sum(w * (sm.kappa - law(sm.r, sm.phi)) ** 2)) / float(np.sum(w)))
    ap = np.abs(sm.phi)
    box = dict(r=[_weighted_quantile(sm.r, w, 0.01), _weighted_quantile(sm.r, w, 0.99)],
               phi=[_weighted_quantile(sm.phi, w, 0.01), _weighted_quantile(sm.phi, w, 0.99)],
               abs_phi=[_weighted_quantile(ap, w, 0.01), _weighted_quantile(ap, w, 0.99)])
    inside = ((rr >= box["r"][0]) & (rr <= box["r"][1])
              & (np.abs(pp) >= box["abs_phi"][0]) & (np.abs(pp) <= box["abs_phi"][1]))
    corr = np.abs(kap - base)
    return TableLaw(law, b, rr, pp, kap, coef.reshape(len(TABLE_EXPONENTS), modes), rms,
                    math.sqrt(float(np.mean((kap - want) ** 2))), float(np.max(np.abs(kap - want))),
                    box, float(corr[inside].max()) if np.any(inside) else math.nan,
                    float(corr[~inside].max()) if np.any(~inside) else math.nan)


# ---------------------------------------------------------------------------------------
# belt runs


@dataclass
class BeltRun:
    """One belt run, as the fit needs it (rod units; see ``belt``'s results folder).

    Attributes:
        V_over_U_c, R_c, U_c, Omega_c: the run's belt speed ratio and steady-coiling scales.
        pattern: the pattern the run classified.
        period: the full period of the pattern (rod time units); NaN if unknown.
        measure_from: the time from which the orbit is periodic.
        thread: H, a0, U0 of the thread.
        t, r, phi, kappa: the contact time series (contact.csv).
        trace: (t_laid, x, y) of the laid thread in the belt frame, or None.
        source: where it was read from (a folder, or "" for a run made in memory).
        note: why the trace is not used (a trace.csv that cannot serve the cross-check).
    """

    V_over_U_c: float
    R_c: float
    U_c: float
    Omega_c: float
    pattern: str
    period: float
    measure_from: float
    thread: dict
    t: np.ndarray
    r: np.ndarray
    phi: np.ndarray
    kappa: np.ndarray
    trace: tuple | None = None
    source: str = ""
    note: str = ""
    #: the samples of a laying contact away from contact events (None: all)
    laying: np.ndarray | None = None

    def window(self) -> np.ndarray:
        """Mask of the samples in the periodic window ``t >= measure_from`` where the contact lays.

        The law is the laying contact's: a stuck contact (a material point carried by the
        belt after a touchdown or a stick) and the instants right after a contact event
        (:data:`EVENT_GAP` coiling periods, the new contact's start) are left out.
        """
        m = self.t >= self.measure_from
        return m if self.laying is None else m & self.laying

    def block_time(self) -> float:
        """Length of the uncertainty blocks: the pattern's period, else the coiling period."""
        if math.isfinite(self.period) and self.period > 0:
            return self.period
        return 2 * math.pi / self.Omega_c


def _number(summ: dict, key: str, where: str, positive: bool = False) -> float:
    if key not in summ:
        raise ValueError(f"{where}: summary.json has no {key!r}")
    v = summ[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or (positive and v <= 0):
        raise ValueError(f"{where}: summary.json {key!r} must be a finite{' positive' if positive else ''} "
                         f"number, got {v!r}")
    return float(v)


def folder_case(folder: Path) -> str | None:
    """The case that wrote a results folder: its marker, else summary.json's "case", else None."""
    from solver.framework.results import read_marker
    m = read_marker(folder)
    if m is not None:
        return m["case"]
    try:
        s = json.loads((Path(folder) / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    return s.get("case") if isinstance(s, dict) and isinstance(s.get("case"), str) else None


def read_summary(folder: Path, case: str) -> dict:
    """summary.json of a results folder written by ``case``.

    Raises:
        ValueError: no such folder, no or invalid summary.json, or another case's folder
            (one line, starting with the folder).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"{folder}: no such folder")
    try:
        summ = json.loads((folder / "summary.json").read_text())
    except FileNotFoundError:
        raise ValueError(f"{folder}: not a results folder (no summary.json)") from None
    except (OSError, ValueError) as e:
        raise ValueError(f"{folder}: summary.json is not readable JSON ({e})") from None
    if not isinstance(summ, dict):
        raise ValueError(f"{folder}: summary.json is not a JSON object")
    got = folder_case(folder)
    if got is None:
        raise ValueError(f"{folder}: no case recorded (no results marker, no \"case\" in summary.json); "
                         f"expected a results folder of {case}")
    if got != case:
        raise ValueError(f"{folder}: holds results of case {got}, not {case}")
    return summ


def _columns(path: Path, need: Sequence[str], where: str, optional: Sequence[str] = ()) -> dict:
    from solver.framework.results import read_csv
    if not path.is_file():
        raise ValueError(f"{where}: no {path.name}")
    try:
        cols = read_csv(path)
    except (OSError, StopIteration, IndexError, csv.Error) as e:
        raise ValueError(f"{where}: {path.name} is not a readable CSV table ({e})") from None
    miss = [c for c in need if c not in cols]
    if miss:
        raise ValueError(f"{where}: {path.name} has no column {', '.join(miss)}")
    out = {}
    for c in (*need, *(o for o in optional if o in cols)):
        a = cols[c]
        if a.dtype == object or not np.all(np.isfinite(a)):
            raise ValueError(f"{where}: {path.name} column {c} must hold finite numbers")
        out[c] = np.asarray(a, float)
    return out


def read_belt_run(folder) -> BeltRun:
    """Read a ``belt`` results folder (summary.json, contact.csv, optional trace.csv).

    Raises:
        ValueError: a missing folder, file, key or column, another case's folder, or too
            few samples in the periodic window (one line, starting with the folder).
    """
    folder = Path(folder)
    where = str(folder)
    summ = read_summary(folder, "belt")
    R_c = _number(summ, "R_c", where, positive=True)
    U_c = _number(summ, "U_c", where, positive=True)
    Om = _number(summ, "Omega_c", where, positive=True)
    vr = _number(summ, "V_over_U_c", where)
    if summ.get("measure_from") is None:
        raise ValueError(f"{where}: summary.json has no measure_from (the run never became periodic: "
                         f"pattern {summ.get('pattern')!r})")
    t0 = _number(summ, "measure_from", where)
    per = summ.get("period")
    per = float(per) if isinstance(per, (int, float)) and not isinstance(per, bool) else math.nan
    prm = summ.get("params") if isinstance(summ.get("params"), dict) else {}
    dim = prm.get("dimensionless") if isinstance(prm.get("dimensionless"), dict) else {}
    thread = {k: dim.get(k, prm.get(k)) for k in ("H", "a0", "U0")}
    if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in thread.values()):
        raise ValueError(f"{where}: summary.json params must give H, a0 and U0, got {thread}")
    c = _columns(folder / "contact.csv", CONTACT_COLUMNS, where, optional=("laying",))
    if np.any(np.diff(c["t"]) < 0):
        raise ValueError(f"{where}: contact.csv times must not decrease")
    # a contact event (a touchdown's cut, a roll) records the contact before and after it at
    # the same instant: the record after it is the one the run goes on from
    keep = np.append(np.diff(c["t"]) > 0, True)
    c = {k: v[keep] for k, v in c.items()}
    if np.any(c["r"] < 0):
        raise ValueError(f"{where}: contact.csv has r < 0")
    laying = _laying_mask(folder, c, 2 * math.pi / Om, where)
    n = int(np.sum((c["t"] >= t0) & (laying if laying is not None else True)))
    if n < MIN_SAMPLES:
        raise ValueError(f"{where}: {n} contact samples after measure_from = {t0:g}, need at least {MIN_SAMPLES}")
    trace, note = None, ""
    if (folder / "trace.csv").is_file():
        # the trace only cross-checks the kappa column: one that cannot serve is reported, not fatal
        try:
            tr = _columns(folder / "trace.csv", TRACE_COLUMNS, where)
            trace = (tr["t_laid"], tr["x"], tr["y"])
        except ValueError as e:
            note = f"{e}: no trace cross-check"
    return BeltRun(vr, R_c, U_c, Om, str(summ.get("pattern", "")), per, t0, thread,
                   c["t"], c["r"], c["phi"], c["kappa"], trace, where, note, laying)


def _laying_mask(folder: Path, c: dict, T_c: float, where: str) -> np.ndarray | None:
    """Samples where the contact lays, EVENT_GAP T_c clear of every event (None: no laying column)."""
    from solver.framework.results import read_csv
    lay = c.get("laying")
    if lay is None:
        return None
    m = np.asarray(lay) > 0.5
    ev = folder / "events.csv"
    if ev.is_file():
        try:
            te = np.atleast_1d(np.asarray(read_csv(ev).get("t", []), float))
        except (OSError, ValueError, StopIteration, IndexError) as e:
            raise ValueError(f"{where}: events.csv cannot be read ({e})") from None
        for t_e in te:
            m &= ~((c["t"] >= t_e) & (c["t"] < t_e + EVENT_GAP * T_c))
    return m


def _trapezoid_weights(t: np.ndarray) -> np.ndarray:
    w = np.empty_like(t)
    dt = np.diff(t)
    w[0], w[-1] = dt[0] / 2, dt[-1] / 2
    w[1:-1] = (dt[:-1] + dt[1:]) / 2
    return w / w.sum()


def samples_of(runs: Sequence[BeltRun]) -> Samples:
    """The periodic windows of the runs in units of R_c, weighted and blocked (module docstring)."""
    parts = []
    nb = 0
    for j, run in enumerate(runs):
        m = run.window()
        t = run.t[m]
        tb = run.block_time()
        n_blocks = max(1, int(math.floor((t[-1] - t[0]) / tb + 0.5)))
        blk = np.minimum(((t - t[0]) / tb).astype(int), n_blocks - 1)
        parts.append((run.r[m] / run.R_c, run.phi[m], run.kappa[m] * run.R_c, _trapezoid_weights(t),
                      np.full(t.size, j), blk + nb, t))
        nb += n_blocks
    return Samples(*(np.concatenate([p[i] for p in parts]) for i in range(7)))


def trace_check(run: BeltRun) -> dict | None:
    """The run's kappa column against the curvature of its laid trace (units 1/R_c).

    The trace point laid at time t carries the contact's curvature at t (the glued trace is
    advected rigidly), so the curvature of trace.csv, interpolated in laying time, is compared
    with contact.csv's kappa over the periodic window. None without a trace.
    """
    if run.trace is None:
        return None
    tl, x, y = run.trace
    order = np.argsort(tl, kind="stable")
    tl, x, y = tl[order], x[order], y[order]
    try:
        kt = trace_curvature(x, y)
    except ValueError as e:
        return dict(error=str(e))
    m = run.window() & (run.t >= tl[0]) & (run.t <= tl[-1])
    if not np.any(m):
        return None
    d = (np.interp(run.t[m], tl, kt) - run.kappa[m]) * run.R_c
    w = _trapezoid_weights(run.t[m]) if m.sum() > 1 else np.ones(1)
    k = run.kappa[m] * run.R_c
    return dict(rms_difference=math.sqrt(float(np.sum(w * d * d))), max_difference=float(np.max(np.abs(d))),
                rms_kappa=math.sqrt(float(np.sum(w * k * k))), samples=int(m.sum()))


# ---------------------------------------------------------------------------------------
# everything at once


@dataclass
class KappaFit:
    """The fit of a set of belt runs: b, the collapse, the table, and per-run details."""

    runs: list
    samples: Samples
    fit: BFit
    seed_rms: float
    collapse_y: np.ndarray
    collapse_used: np.ndarray
    collapse_rms: float
    table: TableLaw
    b_per_run: list
    trace_checks: list
    thread: dict
    R_c: float
    U_c: float
    Omega_c: float
    warnings: list = field(default_factory=list)


def _same(vals, rel: float = 1e-6) -> bool:
    v = np.asarray(vals, float)
    return bool(np.all(np.abs(v - v[0]) <= rel * np.abs(v[0])))


def fit_runs(runs: Sequence[BeltRun], table_modes: int = 4) -> KappaFit:
    """Fit b, the collapse and the tabulated law to belt runs of one thread.

    Raises:
        ValueError: no runs, runs of different threads (H, a0, U0, or R_c, U_c differing by
            more than 1e-6 relative), or a fit that the data do not determine.
    """
    runs = list(runs)
    if not runs:
        raise ValueError("no belt runs to fit")
    for key in ("H", "a0", "U0"):
        if not _same([r.thread[key] for r in runs]):
            vals = ", ".join(f"{r.thread[key]:g}" for r in runs)
            raise ValueError(f"the runs are of different threads ({key} = {vals}); fit one thread at a time")
    for key in ("R_c", "U_c", "Omega_c"):
        if not _same([getattr(r, key) for r in runs]):
            raise ValueError(f"the runs disagree on {key} ({', '.join(f'{getattr(r, key):.8g}' for r in runs)}) "
                             "for the same thread")
    warnings = []
    other = sorted({r.pattern for r in runs if r.pattern != "translated_coiling"})
    if other:
        warnings.append(f"runs of pattern {', '.join(other)} are fitted too; the seed fits translated coiling only")
    if len(runs) < 3:
        warnings.append(f"{len(runs)} run(s): the spread of b between belt speeds is not estimated "
                        "(b_uncertainty holds the scatter between periods only)")
    sm = samples_of(runs)
    fit = fit_b(sm)
    per_run = []
    for run in runs:
        one = samples_of([run])
        try:
            per_run.append(fit_b(one).b)
        except ValueError:
            per_run.append(math.nan)
    y, used, crms = collapse(sm, fit.b)
    k_seed, _, _ = seed_form(sm.r, sm.phi, SEED_B)
    seed_rms = math.sqrt(float(np.sum(sm.weight * (sm.kappa - k_seed) ** 2)) / float(np.sum(sm.weight)))
    checks = [trace_check(r) for r in runs]
    warnings += [r.note for r in runs if r.note]
    for r, c in zip(runs, checks):
        if c is not None and "error" in c:
            warnings.append(f"{r.source or 'a run'}: no trace cross-check ({c['error']})")
        elif c is not None and c["rms_difference"] > 0.05 * c["rms_kappa"]:
            warnings.append(f"{r.source or 'a run'}: the kappa column differs from the laid trace's curvature "
                            f"by {c['rms_difference'] / c['rms_kappa']:.1%} (RMS)")
    tab = table_law(sm, table_modes)
    r0 = runs[0]
    return KappaFit(runs, sm, fit, seed_rms, y, used, crms, tab, per_run, checks, dict(r0.thread),
                    r0.R_c, r0.U_c, r0.Omega_c, warnings)


def fit_folders(paths: Sequence, table_modes: int = 4) -> KappaFit:
    """:func:`fit_runs` on ``belt`` results folders (read with :func:`read_belt_run`)."""
    return fit_runs([read_belt_run(p) for p in paths], table_modes)
