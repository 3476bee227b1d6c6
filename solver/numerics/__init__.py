"""Numerical engines that know nothing of rods.

Newton (PETSc SNES), natural and pseudo-arclength continuation, generalised eigenpencils
(SLEPc), implicit time stepping with error control (PETSc TS), and the shims that let the
same code run on dolfinx 0.5.2 and 0.9.
"""
