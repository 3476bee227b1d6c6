"""Finite-element and reduced-order solvers for thin viscous threads.

Sub-modules:

* :mod:`solver.framework.params`     declarative case parameters (units, defaults, valid ranges);
* :mod:`solver.framework.registry`   the registry of named cases;
* :mod:`solver.case`       the command-line entry point ``python -m solver.case``;
* :mod:`solver.framework.results`    atomic results folders (JSON, CSV);
* :mod:`solver.framework.units`      dimensional (SI) to dimensionless conversion;
* :mod:`solver.rod`        the 1D Cosserat viscous rod: physics terms, FE model, SNES;
* :mod:`solver.gm`         the geometrical model of the fluid-mechanical sewing machine.
"""
