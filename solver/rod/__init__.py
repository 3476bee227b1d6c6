"""The slender viscous rod (Kirchhoff, shear-rigid, isotropic section), in units nu = g = rho = 1.

* :mod:`solver.rod.model`      dimensionless thread parameters and the physics-term list;
* :mod:`solver.reference.exact`      exact solutions (the vertical stretching thread);
* :mod:`solver.rod.terms`      each physics term as a UFL contribution;
* :mod:`solver.rod.scenes.steady`     the steady-coiling FE problem (dolfinx + PETSc SNES);
* :mod:`solver.reference.bvp_reference`  the same equations for scipy's ``solve_bvp`` (cross-check).
"""
