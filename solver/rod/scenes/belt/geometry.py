r"""The hanging thread's shape from its nodal values: what the contact model and the records need.

Everything here works on the nodal table of the belt scene's unknowns
(:meth:`solver.rod.fem.FirstOrderBVP.values`: rows the mesh nodes sorted by
:math:`\sigma = s/L`, columns the components) through the piecewise-polynomial interpolant
of the finite-element fields (:class:`solver.rod.fem.NodalInterpolant`), without dolfinx,
so it is cheap enough to call at every step and at every iterate of an event location:

* the lowest interior local minimum of the height (the touchdown indicator), found on
  fixed samples and refined by Newton on :math:`z' = 0`;
* the seed's contact variables (physics notes, section 6);
* the hanging volume;
* the operations of a cut: the remap of the part above a point onto the whole mesh, the
  centreline rebuilt from the tangent so that the collocation constraint :math:`x' = Ld`
  holds exactly, and the press that makes the vertical curvature at the contact vanish
  inside the finite-element space.
"""
from __future__ import annotations

import numpy as np


class ThreadGeometry:
    """Shape queries and remaps on the nodal table of the belt scene.

    Args:
        sigma: the sorted mesh nodes (all dofs of one component), in [0, 1].
        degree: the element degree.
        index: component name -> column.
        area_scale: Q/U0 (the section is ``area_scale`` times the scaled unknown ``A``).
        samples_per_cell: the fixed samples of the height per cell.
    """

    def __init__(self, sigma: np.ndarray, degree: int, index: dict, area_scale: float, samples_per_cell: int = 8):
        from solver.rod.fem import NodalInterpolant

        self.sigma = np.asarray(sigma, dtype=float)
        self.P = NodalInterpolant(self.sigma, degree)
        self.k = int(degree)
        self.i = index
        self.area_scale = float(area_scale)
        pts = np.unique(np.concatenate([np.linspace(0.0, 1.0, samples_per_cell * self.P.n_cells + 1), self.sigma]))
        self._zs = self.P.sampler(pts)
        self._zs_d = self.P.sampler(pts, derivative=True)
        self._end_slope = self.P.sampler([1.0], derivative=True)
        self._integrate = self.P.quadrature()
        self.last_cell = float(1.0 - self.P.bounds[-2])
        self.d_cols = [index["d0"], index["d1"], index["d2"]]
        self.x_cols = [index["x0"], index["x1"], index["x2"]]

    # -- scalar measures ------------------------------------------------------------------------
    def area(self, vals: np.ndarray) -> np.ndarray:
        """The section A at the nodes."""
        return self.area_scale * vals[:, self.i["A"]]

    def hanging_volume(self, vals: np.ndarray) -> float:
        """The volume of the hanging thread, the integral of A ds."""
        return float(vals[0, self.i["L"]] * self._integrate(self.area(vals)))

    def lowest_point(self, vals: np.ndarray) -> tuple[float, float]:
        """(z, sigma) of the lowest sample of the whole thread, the contact included."""
        zs = self._zs(vals[:, self.i["x2"]])
        j = int(np.argmin(zs))
        return float(zs[j]), float(self._zs.points[j])

    def lowest_minimum(self, vals: np.ndarray, h: float = 0.0) -> tuple[float, float]:
        """The touchdown indicator: (z - h, sigma) at the lowest interior local minimum of z.

        Interior local minima are located on the fixed samples (a sample lower than both
        neighbours, or a sign change of z' between two samples) and refined by Newton's
        method on z' = 0 inside their bracket; the contact end is not an interior minimum
        (there z rises upstream from the belt). Without an interior minimum the indicator is
        the height of the nozzle above the belt: nothing is about to touch.
        """
        z = vals[:, self.i["x2"]]
        zs = self._zs(z)
        dz = self._zs_d(z)
        pts = self._zs.points
        # brackets [j, j + 1] of samples where z' goes from negative to non-negative
        brk = np.nonzero((dz[:-1] < 0.0) & (dz[1:] >= 0.0))[0]
        brk = brk[brk + 1 < len(pts) - 1]              # not the last interval: the contact
        if brk.size == 0:
            return float(z[0] - h), 0.0
        best = (np.inf, 0.0)
        # refine the lowest few candidates (the sample values order them to the sampling error)
        for j in brk[np.argsort(np.minimum(zs[brk], zs[brk + 1]))[:3]]:
            zm, sm = self._refine(z, float(pts[j]), float(pts[j + 1]))
            if zm < best[0]:
                best = (zm, sm)
        return float(best[0] - h), float(best[1])

    def _refine(self, z: np.ndarray, lo: float, hi: float) -> tuple[float, float]:
        """The minimum of z in [lo, hi], where z' changes sign from - to +: safeguarded Newton on z'."""
        P = self.P
        col = z[:, None]

        def dz(s):
            return float(P(col, [s], derivative=True)[0, 0])

        a, b = lo, hi
        fa, fb = dz(a), dz(b)
        s = a - fa * (b - a) / (fb - fa) if fb != fa else 0.5 * (a + b)
        for _ in range(30):
            fs = dz(s)
            if fs < 0.0:
                a, fa = s, fs
            else:
                b, fb = s, fs
            h = 1e-7 * (hi - lo)
            d2 = (dz(min(s + h, hi)) - dz(max(s - h, lo))) / (min(s + h, hi) - max(s - h, lo))
            step = fs / d2 if d2 > 0.0 else np.inf
            s_new = s - step
            if not (a < s_new < b):
                s_new = 0.5 * (a + b)
            if abs(s_new - s) < 1e-14 or b - a < 1e-14:
                s = s_new
                break
            s = s_new
        return float(P(col, [s])[0, 0]), float(s)

    def contact_state(self, vals: np.ndarray, rates: np.ndarray | None, U0: float) -> dict:
        """The seed's contact variables (physics notes section 6) of a nodal state.

        theta is the angle of t = -d(L) from e_x, phi = theta - psi, kappa the signed
        curvature of the deposited trace at the contact (with the glued contact, the
        thread's in-plane curvature there: kappa = -e_z . (d x d')), kappa_z the vertical
        curvature, U_contact the laying speed W(L) - dL/dt (``rates``: the nodal rates of
        the unknowns, or None: then W(L)).
        """
        i = self.i
        last = vals[-1]
        x, y = float(last[i["x0"]]), float(last[i["x1"]])
        L = float(last[i["L"]])
        d = last[self.d_cols]
        dd = self._end_slope(vals[:, self.d_cols])[0] / L
        theta = float(np.arctan2(-d[1], -d[0]))
        psi = float(np.arctan2(y, x))
        phi = float((theta - psi + np.pi) % (2 * np.pi) - np.pi)
        W = float(last[i["U"]] * U0)
        Lt = float(rates[-1, i["L"]]) if rates is not None else 0.0
        return {"x": x, "y": y, "r": float(np.hypot(x, y)), "psi": psi, "theta": theta, "phi": phi,
                "kappa": float(-(d[0] * dd[1] - d[1] * dd[0])), "kappa_z": float(dd[2]), "U_contact": W - Lt,
                "L": L}

    def vertical_curvature(self, vals: np.ndarray) -> float:
        """d_z' at the contact (per unit arc length)."""
        return float(self._end_slope(vals[:, [self.i["d2"]]])[0, 0] / vals[-1, self.i["L"]])

    def tangent_defect(self, vals: np.ndarray) -> float:
        """The largest | |d| - 1 | over the nodes."""
        return float(np.max(np.abs(np.linalg.norm(vals[:, self.d_cols], axis=1) - 1.0)))

    # -- a cut ------------------------------------------------------------------------------------
    def piece(self, vals: np.ndarray, sigma_cut: float, n: int = 41) -> np.ndarray:
        """The nodal interpolant at n points from the contact (sigma = 1) back up to sigma_cut."""
        return self.P(vals, np.linspace(1.0, sigma_cut, n))

    def piece_volume(self, vals: np.ndarray, sigma_cut: float) -> float:
        """The volume of the thread below sigma_cut."""
        L = vals[0, self.i["L"]]
        return float(L * self.P.integral(self.area(vals)[:, None], sigma_cut, 1.0)[0])

    def remap(self, vals: np.ndarray, sigma_cut: float) -> np.ndarray:
        """The state of the thread above sigma_cut, on the whole mesh (sigma' = sigma / sigma_cut).

        The tangent is interpolated and normalised again at the nodes (the interpolant of a
        unit vector is off unit length by the interpolation error, which repeated cuts would
        accumulate).
        """
        new = self.P(vals, self.sigma * sigma_cut)
        new[:, self.i["L"]] = vals[0, self.i["L"]] * sigma_cut
        d = new[:, self.d_cols]
        new[:, self.d_cols] = d / np.linalg.norm(d, axis=1)[:, None]
        return new

    def make_consistent(self, vals: np.ndarray, h: float = 0.0) -> float:
        r"""Rebuild the centreline from the tangent so that :math:`x' = Ld` holds exactly; returns the L change.

        :math:`x' = Ld` ties differential unknowns to each other; a state interpolated onto
        a new mesh satisfies it only to the interpolation error, and the DAE would then
        need an impulsive correction. The centreline is rebuilt with the discrete
        antiderivative of the collocation (:meth:`NodalInterpolant.collocation_integral`)
        from the nozzle, and L rescaled so that the contact is at the height h.
        """
        I = self.P.collocation_integral(vals[:, self.d_cols])
        x0 = vals[0, self.x_cols].copy()
        L_old = float(vals[0, self.i["L"]])
        L = (h - x0[2]) / I[-1, 2]
        vals[:, self.x_cols] = x0[None, :] + L * I
        vals[:, self.i["L"]] = L
        return float(L - L_old)

    def press(self, vals: np.ndarray) -> float:
        r"""Make the vertical curvature at the contact vanish inside the finite-element space.

        A laying glued contact has :math:`d_z = 0` and :math:`d_z' = 0` at :math:`s = L`
        (:math:`\omega(L) = 0` makes :math:`d'(L)` horizontal). The correction
        :math:`\delta d_z = -d_z'(1)\,(\sigma - 1)(\sigma - \sigma_a)/(1 - \sigma_a)` on the
        last cell :math:`[\sigma_a, 1]` is a quadratic, so it is exactly in the space of any
        degree >= 2, vanishes at both ends of the cell and cancels the slope of :math:`d_z`
        at the contact. The horizontal components are then rescaled at every node of the
        cell so that :math:`|d| = 1` again, and the centreline must be rebuilt afterwards
        (:meth:`make_consistent`). Returns the largest change of :math:`d_z`.
        """
        i, k = self.i, self.k
        a = float(self.P.bounds[-2])
        slope = float(self._end_slope(vals[:, [i["d2"]]])[0, 0])
        rows = slice(len(self.sigma) - k - 1, len(self.sigma))
        s = self.sigma[rows]
        phi = (s - 1.0) * (s - a) / (1.0 - a)
        d = vals[rows][:, self.d_cols]
        d[:, 2] -= slope * phi
        hor = np.hypot(d[:, 0], d[:, 1])
        scale = np.sqrt(np.clip(1.0 - d[:, 2] ** 2, 0.0, None)) / np.maximum(hor, 1e-300)
        d[:, 0] *= scale
        d[:, 1] *= scale
        block = vals[rows]
        block[:, self.d_cols] = d
        vals[rows] = block
        return float(np.max(np.abs(slope * phi)))
