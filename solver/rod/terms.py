r"""Physics terms of the steady rod, each a small function returning its UFL contribution.

A term receives the rod's fields ``R`` (a :class:`types.SimpleNamespace` with ``x, d, U, N,
M, w, Om`` as UFL vectors/scalars, the section ``A, a, I, J``, the unit vector ``ez`` and the
scalar parameters) and returns a dict of contributions to three slots:

* ``"force"``: per unit length, enters :math:`N' = \sum` (gravity: :math:`A e_z`, from
  :math:`N' + f = 0` with :math:`f = -A e_z`; inertia: :math:`A\,\mathrm{acc}`);
* ``"axial"``: the axial force law :math:`N\cdot d = \sum` (stretching: :math:`3AU'`;
  surface tension: :math:`\pi\gamma a`), solved for :math:`U'`;
* ``"rate"``: the angular-rate law :math:`\omega' = \sum` (bending:
  :math:`M_\perp/(3I)`; twist: :math:`(M\cdot d)\,d/J`).

Only the terms a case names are called; an unknown name is an error (see
:func:`solver.rod.model.check_terms`).
"""
from __future__ import annotations


def gravity(R):
    """Weight per unit length, moved to the left of N' = -f."""
    return {"force": R.A * R.ez}


def stretching(R):
    """Newtonian axial law N.d = 3 A U' (Trouton viscosity 3 mu); returns U' coefficient."""
    return {"axial_viscosity": 3.0 * R.A}


def surface_tension(R):
    """Capillary contribution pi gamma a to the axial force."""
    return {"axial_offset": R.pi * R.gamma * R.a}


def bending(R):
    """Bending rate omega'_perp = M_perp / (3 I)."""
    import ufl
    Md = ufl.dot(R.M, R.d)
    return {"rate": (R.M - Md * R.d) / (3.0 * R.I)}


def twist(R):
    """Twisting rate (omega'.d) d = (M.d) d / J, J = 2 I."""
    import ufl
    return {"rate": ufl.dot(R.M, R.d) * R.d / R.J}


def inertia(R):
    r"""Rate of change of momentum in the rotating frame.

    :math:`A[UU'd + U^2 d' + 2\Omega U e_z\times d + \Omega^2 e_z\times(e_z\times x)]`.
    """
    import ufl
    acc = (R.U * R.dU * R.d + R.U**2 * R.dd + 2.0 * R.Om * R.U * ufl.cross(R.ez, R.d)
           + R.Om**2 * ufl.cross(R.ez, ufl.cross(R.ez, R.x)))
    # R.inertia_factor (1 by default) lets a homotopy switch inertia on gradually.
    return {"force": getattr(R, "inertia_factor", 1.0) * R.A * acc}


#: name -> (function, the slots it contributes to). A term is only called for its own slots,
#: so a term may use quantities (like U', d' for inertia) built from the other slots.
TERMS = {"gravity": (gravity, ("force",)), "stretching": (stretching, ("axial_viscosity",)),
         "surface_tension": (surface_tension, ("axial_offset",)), "bending": (bending, ("rate",)),
         "twist": (twist, ("rate",)), "inertia": (inertia, ("force",))}


def collect(R, names, slot):
    """Sum of the contributions of the named terms to ``slot`` (None if none)."""
    total = None
    for nm in names:
        fn, slots = TERMS[nm]
        if slot not in slots:
            continue
        c = fn(R)[slot]
        total = c if total is None else total + c
    return total


def state_equations(R, terms) -> dict:
    """The 16 state equations dY/dsigma of the rod, shared by every scene.

    Args:
        R: the fields (:func:`solver.rod.fields.rod_fields`): its frame-specific tangent
            derivative ``R.dd`` is used as given; ``R.dU`` is set here (inertia needs it).
        terms: the physics terms assembled.

    Returns:
        dict ``name -> UFL`` for x0..x2, d0..d2, U, N0..N2, M0..M2, w0..w2 (scaled
        unknowns, on sigma = s/L: every equation carries the factor L).
    """
    import ufl
    Usc, Nsc, Msc = R.scales
    L, dd = R.L, R.dd
    offset = collect(R, terms, "axial_offset")
    dU = (ufl.dot(R.N, R.d) - (offset if offset is not None else 0)) / collect(R, terms, "axial_viscosity")
    R.dU = dU
    dN = collect(R, terms, "force")
    dM = -ufl.cross(R.d, R.N)
    dw = collect(R, terms, "rate")
    rhs = {"U": L * dU / Usc}
    for i in range(3):
        rhs[f"x{i}"] = L * R.d[i]
        rhs[f"d{i}"] = L * dd[i]
        rhs[f"N{i}"] = L * dN[i] / Nsc
        rhs[f"M{i}"] = L * dM[i] / Msc
        rhs[f"w{i}"] = L * dw[i]
    return rhs
