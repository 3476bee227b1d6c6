"""Command-line entry point: ``python -m solver.case <case> [parameters] [PETSc options]``.

Examples::

    python -m solver.case --list
    python -m solver.case steady_coiling --help
    python -m solver.case steady_coiling --H 1.0 --out out/h1 -snes_monitor

Every parameter of a case is a ``--name value`` flag generated from the case's parameter
dataclass (see :mod:`solver.params`). Single-dash options with an underscore (``-snes_rtol
1e-12``, ``-snes_monitor``) are passed to PETSc. Exit status: 0 on success; 2 on bad input
or on a solve that failed (one line on stderr, no traceback, no results folder written).
"""
from __future__ import annotations

import argparse
import logging
import math
import re
import sys
import time
from pathlib import Path

from solver import params as P
from solver import registry
from solver.errors import ParameterError, SolveError
from solver.results import ResultsFolder

_PETSC_OPT = re.compile(r"^-[A-Za-z][A-Za-z0-9]*_[A-Za-z0-9_]*$")
_NUMBER = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


class _OneLineParser(argparse.ArgumentParser):
    """argparse that reports errors on one line and exits with status 2."""

    def error(self, message):
        raise ParameterError(message)


def split_petsc_options(argv: list[str]) -> tuple[list[str], dict]:
    """Separate PETSc options (``-snes_type newtonls``) from the case's own flags."""
    rest, opts, i = [], {}, 0
    while i < len(argv):
        tok = argv[i]
        if _PETSC_OPT.match(tok):
            val = ""
            if i + 1 < len(argv) and (not argv[i + 1].startswith("-") or _NUMBER.match(argv[i + 1])):
                val = argv[i + 1]
                i += 1
            opts[tok[1:]] = val
        else:
            rest.append(tok)
        i += 1
    return rest, opts


def _number_type(f, t):
    rng = f.metadata.get("range")
    flag = "--" + f.name.replace("_", "-")

    def conv(text: str):
        try:
            v = t(text)
        except ValueError:
            kind = "an integer" if t is int else "a number"
            where = f" in {rng}" if rng else ""
            raise argparse.ArgumentTypeError(f"expected {kind}{where}, got {text!r}") from None
        if t is float and not math.isfinite(v):
            where = f" in {rng}" if rng else ""
            raise argparse.ArgumentTypeError(f"expected a finite number{where}, got {text!r}")
        return v

    conv.__name__ = flag
    return conv


def build_parser(spec: registry.CaseSpec) -> argparse.ArgumentParser:
    """An argparse parser generated from the case's parameter dataclass."""
    ap = _OneLineParser(prog=f"python -m solver.case {spec.name}", description=spec.summary,
                        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    for f in P.spec(spec.params):
        t = P.field_type(f)
        md = f.metadata
        flag = "--" + f.name.replace("_", "-")
        unit = f" [{md['unit']}]" if md.get("unit") else ""
        rng = f" range {md['range']}." if md.get("range") else ""
        help_ = f"{md.get('help', '')}{unit}.{rng}"
        if t is bool:
            ap.add_argument(flag, dest=f.name, action=argparse.BooleanOptionalAction,
                            default=f.default, help=help_)
        elif t in (int, float):
            ap.add_argument(flag, dest=f.name, type=_number_type(f, t), default=f.default,
                            help=help_, metavar="X")
        else:
            ap.add_argument(flag, dest=f.name, default=f.default, help=help_,
                            choices=md.get("choices"), metavar="S")
    ap.add_argument("--out", type=Path, default=Path("out") / spec.name,
                    help="results folder (written atomically)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bars")
    ap.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    return ap


def parse_case_args(spec: registry.CaseSpec, argv: list[str]):
    """Parse and validate the arguments of one case.

    Returns:
        (params instance, argparse namespace, PETSc options dict)

    Raises:
        ParameterError: on any bad or unknown parameter.
    """
    argv, petsc = split_petsc_options(argv)
    ap = build_parser(spec)
    ns, unknown = ap.parse_known_args(argv)
    if unknown:
        valid = ", ".join("--" + f.name.replace("_", "-") for f in P.spec(spec.params))
        raise ParameterError(f"unknown parameter {unknown[0]} for case {spec.name} (valid: {valid}, --out)")
    values = {f.name: getattr(ns, f.name) for f in P.spec(spec.params)}
    prm = spec.params(**values)
    P.validate(prm)
    if spec.check is not None:
        spec.check(prm)
    return prm, ns, petsc


def _list_cases() -> str:
    lines = ["available cases:"]
    for n in registry.names():
        s = registry.get(n)
        lines.append(f"  {n:18s} {s.summary}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run one case from the command line; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    registry.discover()
    if not argv or argv[0] in ("--list", "-l"):
        print(_list_cases())
        return 0
    if argv[0] in ("-h", "--help"):
        print(__doc__.strip())
        print()
        print(_list_cases())
        return 0
    name, rest = argv[0], argv[1:]
    prog = "solver.case"
    try:
        spec = registry.get(name)
    except KeyError as e:
        print(f"{prog}: error: {e.args[0]}", file=sys.stderr)
        return 2
    try:
        prm, ns, petsc = parse_case_args(spec, rest)
    except ParameterError as e:
        print(f"{prog} {name}: error: {e}", file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.DEBUG if ns.verbose else logging.INFO,
                        format="%(message)s")
    t0 = time.perf_counter()
    resume = Path(ns.out).resolve().with_name(f".{Path(ns.out).name}.resume") if spec.resumable else None
    try:
        with ResultsFolder(ns.out) as tmp:
            ctx = registry.RunContext(out=tmp, petsc_options=petsc, progress=not ns.no_progress,
                                      resume_dir=resume)
            spec.run(prm, ctx)
    except (ParameterError, SolveError) as e:
        extra = ""
        if isinstance(e, SolveError) and e.reason:
            extra = f" [reason {e.reason}, residual {e.residual:.3e}, {e.iterations} iterations]"
        print(f"{prog} {name}: error: {e}{extra}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog} {name}: interrupted; no results written", file=sys.stderr)
        return 130
    if resume is not None and resume.exists():
        import shutil
        shutil.rmtree(resume, ignore_errors=True)
    print(f"results: {Path(ns.out)}  ({time.perf_counter() - t0:.2f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
