"""Exceptions that the command line turns into a one-line message and exit status 2."""
from __future__ import annotations


class ParameterError(ValueError):
    """A parameter value outside its valid range, or of the wrong type."""


class SolveError(RuntimeError):
    """A nonlinear or eigen solve that did not converge.

    Attributes:
        reason: the solver's own reason (e.g. PETSc's SNES converged reason name).
        residual: the last residual norm.
        iterations: iterations done.
    """

    def __init__(self, message: str, reason: str = "", residual: float = float("nan"),
                 iterations: int = 0):
        super().__init__(message)
        self.reason = reason
        self.residual = residual
        self.iterations = iterations
