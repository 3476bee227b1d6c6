"""Declarative case parameters.

A case's parameters are a frozen dataclass whose fields are made with :func:`param`: the
default, the unit, a one-line help and the valid range are written once, next to the field.
The command line (:mod:`solver.case`) is generated from these fields and every value is
checked against its range before anything runs, so that bad input fails with one line that
names the parameter and its range.

Three kinds of value are supported: numbers (``float``, ``int``, with a :class:`Range`),
switches (``bool``), strings (optionally with ``choices``) and lists of numbers
(``tuple[float, ...]``, written ``0.3,0.6,0.9`` on the command line; every entry is checked
against the field's range).

Given or default. Cross-field rules ("--U0 and --Q are alternatives") need to know which
values the user actually gave, not only their values: :func:`given` answers that. The
command-line parser records the flags it saw (:func:`make`); for an instance built in
code, a field counts as given when its value differs from the default.

Fields a subclass inherits but does not use (a sweep over H does not use the thread's
``H``) are listed in the class attribute ``unused_fields``: they get no flag, are not
validated and are not recorded in ``params.json``; the class attribute ``unused_why``
says why, in the error a user gets for giving one.
"""
from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from solver.errors import ParameterError  # noqa: F401  (raised here; defined with the other errors)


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
          choices: Sequence[Any] | None = None, optional: bool = False, allow_empty: bool = False):
    """Make a dataclass field carrying help, unit and valid range.

    Args:
        default: the default value (``None`` allowed when ``optional``; a tuple for a list
            of numbers).
        help: one-line description shown by ``--help``.
        unit: the unit, e.g. ``"(nu^2/g)^(1/3)"`` or ``"m^2/s"``; empty for pure numbers.
        range: valid interval for numbers, or for every entry of a list (checked by
            :func:`validate`).
        choices: valid values for strings.
        optional: ``None`` means "not given" (e.g. a dimensional alternative).
        allow_empty: a list of numbers may be empty (``''`` on the command line).
    """
    return dataclasses.field(default=default, metadata=dict(
        help=help, unit=unit, range=range, choices=tuple(choices) if choices else None,
        optional=optional, allow_empty=allow_empty))


def flag(name: str) -> str:
    """The command-line flag of a field name: ``H_si`` -> ``--H-si``."""
    return "--" + name.replace("_", "-")


def unused(cls) -> tuple[str, ...]:
    """The inherited fields a parameter class does not use (its ``unused_fields``)."""
    return tuple(getattr(cls, "unused_fields", ()))


def spec(cls) -> list[dataclasses.Field]:
    """The fields of a parameter dataclass that the case uses, in declaration order."""
    skip = set(unused(cls))
    return [f for f in dataclasses.fields(cls) if f.name not in skip]


_TYPES = {"float": float, "int": int, "str": str, "bool": bool, "tuple[float, ...]": tuple}


def field_type(f: dataclasses.Field) -> type:
    """The Python type (bool, int, float, str, or tuple for a list of numbers) of a field.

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


def parse_numbers(text: str, *, allow_empty: bool = False) -> tuple[float, ...]:
    """A comma-separated list of finite numbers, e.g. ``"0.3, 0.6,0.9"``.

    Raises:
        ValueError: an empty list (unless ``allow_empty``), an empty entry, a non-number
            or a non-finite number; the message quotes the offending entry.
    """
    if not text.strip():
        if allow_empty:
            return ()
        raise ValueError("expected a comma-separated list of numbers, got an empty list")
    vals = []
    for tok in text.split(","):
        tok = tok.strip()
        if not tok:
            raise ValueError(f"empty entry in the list {text!r}")
        try:
            v = float(tok)
        except ValueError:
            raise ValueError(f"expected a comma-separated list of numbers, got {tok!r} in {text!r}") from None
        if not math.isfinite(v):
            raise ValueError(f"expected finite numbers, got {tok!r} in {text!r}")
        vals.append(v)
    return tuple(vals)


def format_value(v: Any) -> str:
    """A value as it is written on the command line (lists comma-separated)."""
    if isinstance(v, tuple):
        return ",".join(f"{x:g}" for x in v) if v else "''"
    return str(v)


def check_value(f: dataclasses.Field, v: Any) -> None:
    """Raise :class:`ParameterError` if ``v`` is not valid for field ``f``."""
    md = f.metadata
    name = flag(f.name)
    if v is None:
        if md.get("optional"):
            return
        raise ParameterError(f"{name} is required")
    t = field_type(f)
    rng: Range | None = md.get("range")
    unit = f" {md['unit']}" if md.get("unit") else ""
    if t in (int, float) and not isinstance(v, bool):
        if rng is not None and not rng.contains(float(v)):
            raise ParameterError(f"{name} must be in {rng}{unit}, got {v!r}")
    if t is tuple:
        if not v and not md.get("allow_empty"):
            raise ParameterError(f"{name} must list at least one number")
        for x in v:
            if not math.isfinite(float(x)) or (rng is not None and not rng.contains(float(x))):
                raise ParameterError(f"{name}: every entry must be in {rng or '(-inf, inf)'}{unit}, "
                                     f"got {format_value(tuple(v))}")
    if md.get("choices") and v not in md["choices"]:
        raise ParameterError(f"{name} must be one of {', '.join(map(str, md['choices']))}, got {v!r}")


def validate(p) -> None:
    """Check every used field of a parameter instance against its declared range."""
    for f in spec(type(p)):
        check_value(f, getattr(p, f.name))


def make(cls, values: dict, given_names) -> Any:
    """An instance of ``cls`` that remembers which of its fields the user gave.

    Args:
        cls: the parameter dataclass.
        values: field values (fields left out take their defaults).
        given_names: the names of the fields that were given explicitly.
    """
    p = cls(**values)
    # not a field: it must not enter comparisons, as_dict or params.json
    object.__setattr__(p, "_given", frozenset(given_names))
    return p


def given(p) -> frozenset[str]:
    """The used fields of ``p`` that were given explicitly.

    Recorded by :func:`make` (the command line); for an instance built otherwise, the
    fields whose value differs from the default.
    """
    names = {f.name for f in spec(type(p))}
    rec = p.__dict__.get("_given")
    if rec is not None:
        return frozenset(rec) & names
    out = set()
    for f in spec(type(p)):
        default = f.default if f.default is not dataclasses.MISSING else None
        if getattr(p, f.name) != default:
            out.add(f.name)
    return frozenset(out)


def exclusive(p, *names: str, why: str = "") -> None:
    """Raise :class:`ParameterError` if more than one of the fields ``names`` was given.

    Args:
        p: the parameter instance.
        names: fields that are alternatives to each other.
        why: the reason, appended to the message (e.g. ``"U0 = Q/(pi a0^2)"``).
    """
    both = [n for n in names if n in given(p)]
    if len(both) > 1:
        listed = " and ".join(flag(n) for n in both)
        raise ParameterError(f"{listed} are alternatives: give one" + (f" ({why})" if why else ""))


def as_dict(p) -> dict:
    """The used parameters as a JSON-ready dict (lists of numbers as lists)."""
    return {f.name: (list(v) if isinstance(v := getattr(p, f.name), tuple) else v) for f in spec(type(p))}
