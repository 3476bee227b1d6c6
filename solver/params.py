"""Declarative case parameters.

A case's parameters are a frozen dataclass whose fields are made with :func:`param`: the
default, the unit, a one-line help and the valid range are written once, next to the field.
The command line (:mod:`solver.case`) is generated from these fields and every value is
checked against its range before anything runs, so that bad input fails with one line that
names the parameter and its range.
"""
from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any


class ParameterError(ValueError):
    """A parameter value outside its valid range, or of the wrong type."""


@dataclass(frozen=True)
class Range:
    """A real interval; ``lo_open``/``hi_open`` exclude the end points."""

    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = True
    hi_open: bool = True

    def contains(self, v: float) -> bool:
        """Whether the finite number ``v`` lies in the interval."""
        if not math.isfinite(v):
            return False
        if v < self.lo or (self.lo_open and v == self.lo):
            return False
        if v > self.hi or (self.hi_open and v == self.hi):
            return False
        return True

    def __str__(self) -> str:
        left = "(" if self.lo_open else "["
        right = ")" if self.hi_open else "]"
        lo = "-inf" if self.lo == -math.inf else f"{self.lo:g}"
        hi = "inf" if self.hi == math.inf else f"{self.hi:g}"
        return f"{left}{lo}, {hi}{right}"


POSITIVE = Range(0.0, math.inf, True, True)
NONNEGATIVE = Range(0.0, math.inf, False, True)
UNIT_INTERVAL = Range(0.0, 1.0, False, False)


def param(default: Any, help: str, unit: str = "", *, range: Range | None = None,
          choices: Sequence[Any] | None = None, optional: bool = False):
    """Make a dataclass field carrying help, unit and valid range.

    Args:
        default: the default value (``None`` allowed when ``optional``).
        help: one-line description shown by ``--help``.
        unit: the unit, e.g. ``"(nu^2/g)^(1/3)"`` or ``"m^2/s"``; empty for pure numbers.
        range: valid interval for numbers (checked by :func:`validate`).
        choices: valid values for strings.
        optional: ``None`` means "not given" (e.g. a dimensional alternative).
    """
    return dataclasses.field(default=default, metadata=dict(
        help=help, unit=unit, range=range, choices=tuple(choices) if choices else None,
        optional=optional))


def spec(cls) -> list[dataclasses.Field]:
    """The fields of a parameter dataclass, in declaration order."""
    return list(dataclasses.fields(cls))


_TYPES = {"float": float, "int": int, "str": str, "bool": bool}


def field_type(f: dataclasses.Field) -> type:
    """The Python type (bool, int, float or str) of a parameter field.

    Works with string annotations (``from __future__ import annotations``), including
    ``Optional[float]``.
    """
    if isinstance(f.type, type):
        return f.type
    name = re.sub(r"^Optional\[(.*)\]$", r"\1", str(f.type).strip())
    name = re.sub(r"\s*\|\s*None$", "", name)
    if name not in _TYPES:
        raise TypeError(f"parameter {f.name}: unsupported type {f.type!r}")
    return _TYPES[name]


def check_value(f: dataclasses.Field, v: Any) -> None:
    """Raise :class:`ParameterError` if ``v`` is not valid for field ``f``."""
    md = f.metadata
    name = "--" + f.name.replace("_", "-")
    if v is None:
        if md.get("optional"):
            return
        raise ParameterError(f"{name} is required")
    t = field_type(f)
    if t in (int, float) and not isinstance(v, bool):
        rng: Range | None = md.get("range")
        if rng is not None and not rng.contains(float(v)):
            unit = f" {md['unit']}" if md.get("unit") else ""
            raise ParameterError(f"{name} must be in {rng}{unit}, got {v!r}")
    if md.get("choices") and v not in md["choices"]:
        raise ParameterError(f"{name} must be one of {', '.join(map(str, md['choices']))}, got {v!r}")


def validate(p) -> None:
    """Check every field of a parameter instance against its declared range."""
    for f in spec(type(p)):
        check_value(f, getattr(p, f.name))


def as_dict(p) -> dict:
    """Parameters as a JSON-ready dict."""
    return dataclasses.asdict(p)
