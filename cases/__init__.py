"""Scenes: one module per case, each registering itself with :mod:`solver.framework.registry`.

Importing a case module only declares its parameters and registers its ``run`` function;
nothing is built or solved at import.
"""
