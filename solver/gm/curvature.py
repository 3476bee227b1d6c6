r"""Curvature laws :math:`\kappa(r, \phi)` for the geometrical model.

The geometrical model closes the kinematics of the contact point with a law for the
curvature of the trace at the contact point as a function of the polar coordinates of
that point: its distance :math:`r` to the nozzle axis and the angle :math:`\phi` between
the tangent and the radial direction. A law is evaluated inside compiled kernels
(:mod:`solver.gm.kernels`), so it is described by data: an integer ``code`` and a float
parameter vector ``params``.

Laws available:

* :func:`seed_law` (code 0): the seed's fit (Brun et al., PRL 114, 174501 (2015), eq. 3),
  :math:`\kappa = \sqrt{r}\,(1 + A(\phi) r)\sin\phi`,
  :math:`A(\phi) = b^2\cos\phi / (1 - b\cos\phi)`, default ``b = 0.715``.
* :func:`series_law` (code 1): a separable series
  :math:`\kappa = \sum_i r^{p_i}\,[a_{i0} + \sum_{n\ge1} a_{in}\cos n\phi + b_{in}\sin n\phi]`
  with user exponents :math:`p_i` (default 1/2, 3/2, 5/2, 7/2, to keep the seed's
  :math:`\sqrt r` behaviour at the axis). :func:`fit_table` fits it to a table
  :math:`(r_k, \phi_k, \kappa_k)` by linear least squares, and :func:`fit_function` to any
  Python callable (sampled on a grid), e.g. a law fitted to our own finite-element runs.

The mirror symmetry :math:`y \to -y` of the belt problem holds only for laws odd in
:math:`\phi`; the fits keep the sine terms only unless ``odd=False``.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

SEED_B = 0.715  #: the seed's fitted constant b

CODE_SEED = 0
CODE_SERIES = 1


@dataclass(frozen=True)
class CurvatureLaw:
    """A curvature law as data for the compiled kernels.

    Attributes:
        code: which formula (``CODE_SEED`` or ``CODE_SERIES``).
        params: its parameters (float64 vector; layout documented in the builders).
        name: a short label written into results.
        odd: whether kappa(r, -phi) = -kappa(r, phi) (the mirror symmetry y -> -y).
        fit_rms: root-mean-square residual of a fit (0 for closed forms).
    """

    code: int
    params: np.ndarray = field(repr=False)
    name: str = ""
    odd: bool = True
    fit_rms: float = 0.0

    def __call__(self, r, phi):
        """Evaluate kappa at arrays (r, phi) (broadcast)."""
        return self.evaluate(r, phi)[0]

    def evaluate(self, r, phi):
        """Kappa and its partial derivatives (kappa, dkappa/dr, dkappa/dphi) at arrays."""
        from solver.gm import kernels
        r, phi = np.broadcast_arrays(np.asarray(r, float), np.asarray(phi, float))
        out = np.empty((3,) + r.shape)
        kernels.kappa_array(self.code, self.params, r.ravel(), phi.ravel(), out.reshape(3, -1))
        return out[0], out[1], out[2]

    def describe(self) -> dict:
        """JSON-ready description."""
        return dict(name=self.name, code=self.code, params=[float(p) for p in self.params],
                    odd=self.odd, fit_rms=self.fit_rms)


def seed_law(b: float = SEED_B) -> CurvatureLaw:
    """The seed's fit; ``b`` must lie in (0, 1) so that 1 - b cos(phi) never vanishes."""
    if not (isinstance(b, (int, float)) and math.isfinite(b) and 0.0 < b < 1.0):
        raise ValueError(f"b must be in (0, 1), got {b!r}")
    return CurvatureLaw(CODE_SEED, np.array([float(b)]), name=f"seed(b={b:g})")


def series_law(exponents: Sequence[float], cos_coef: np.ndarray, sin_coef: np.ndarray,
               name: str = "series", fit_rms: float = 0.0) -> CurvatureLaw:
    """A separable series law.

    Args:
        exponents: powers p_i of r, one per row.
        cos_coef: (n_exp, n_four + 1) coefficients a_in of cos(n phi), n = 0..n_four.
        sin_coef: (n_exp, n_four + 1) coefficients b_in of sin(n phi) (column 0 unused).

    The parameter vector is ``[n_exp, n_four, p_0..p_{n_exp-1}, a (row-major), b (row-major)]``.
    """
    p = np.asarray(exponents, float)
    a = np.atleast_2d(np.asarray(cos_coef, float))
    bb = np.atleast_2d(np.asarray(sin_coef, float))
    if a.shape != bb.shape or a.shape[0] != p.size:
        raise ValueError("series_law: coefficient shapes must be (len(exponents), n_four + 1)")
    if np.any(p < 0.5):
        # kappa must vanish at the axis (no curvature without deflection), and the Jacobian
        # singularity must stay integrable along orbits crossing r = 0.
        raise ValueError("series_law: exponents must be >= 1/2")
    odd = bool(np.all(a == 0.0))
    params = np.concatenate([[p.size, a.shape[1] - 1], p, a.ravel(), bb.ravel()])
    return CurvatureLaw(CODE_SERIES, params, name=name, odd=odd, fit_rms=fit_rms)


def fit_table(r, phi, kappa, exponents=(0.5, 1.5, 2.5, 3.5), n_four: int = 12,
              odd: bool = True, name: str = "table fit") -> CurvatureLaw:
    """Least-squares fit of a :func:`series_law` to scattered samples (r_k, phi_k, kappa_k)."""
    r, phi, kappa = (np.asarray(a, float).ravel() for a in (r, phi, kappa))
    if not (r.size == phi.size == kappa.size) or r.size == 0:
        raise ValueError("fit_table: r, phi, kappa must be non-empty and of equal length")
    if np.any(r < 0) or not np.all(np.isfinite(np.concatenate([r, phi, kappa]))):
        raise ValueError("fit_table: need finite samples with r >= 0")
    p = np.asarray(exponents, float)
    cols, slots = [], []
    for i, pi in enumerate(p):
        rp = r ** pi
        for n in range(n_four + 1):
            if not odd:
                cols.append(rp * np.cos(n * phi))
                slots.append(("a", i, n))
            if n > 0:
                cols.append(rp * np.sin(n * phi))
                slots.append(("b", i, n))
    B = np.column_stack(cols)
    if B.shape[1] > r.size:
        raise ValueError(f"fit_table: {r.size} samples for {B.shape[1]} coefficients")
    c, *_ = np.linalg.lstsq(B, kappa, rcond=None)
    rms = float(np.sqrt(np.mean((B @ c - kappa) ** 2)))
    a = np.zeros((p.size, n_four + 1))
    bb = np.zeros((p.size, n_four + 1))
    for (kind, i, n), ci in zip(slots, c):
        (a if kind == "a" else bb)[i, n] = ci
    return series_law(p, a, bb, name=name, fit_rms=rms)


def fit_function(func: Callable, r_max: float = 2.5, n_r: int = 40, n_phi: int = 64,
                 name: str | None = None, **kw) -> CurvatureLaw:
    """Fit a :func:`series_law` to a vectorised Python callable ``func(r, phi)``.

    The callable is sampled on a tensor grid 0 < r <= r_max, 0 <= phi < 2 pi; the fit
    residual is kept in ``fit_rms`` so that the caller can judge it.
    """
    rr, pp = np.meshgrid(np.linspace(r_max / n_r, r_max, n_r),
                         np.linspace(0, 2 * np.pi, n_phi, endpoint=False), indexing="ij")
    kk = np.asarray(func(rr, pp), float)
    if kk.shape != rr.shape:
        kk = np.broadcast_to(kk, rr.shape)
    return fit_table(rr, pp, kk, name=name or getattr(func, "__name__", "function fit"), **kw)
