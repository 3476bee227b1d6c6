"""Command-line entry point: ``python -m solver.case <case> [parameters] [PETSc options]``.

Examples::

    python -m solver.case --list
    python -m solver.case steady_coiling --help
    python -m solver.case steady_coiling --H 1.0 --out out/h1 -snes_monitor

Every parameter of a case is a ``--name value`` flag generated from the case's parameter
dataclass (see :mod:`solver.framework.params`); lists of numbers are written ``0.3,0.6``.
Single-dash options with an underscore (``-snes_rtol 1e-12``, ``-snes_monitor``) are passed
to PETSc. Exit status: 0 on success; 2 on bad input, on a size that cannot fit in memory
(refused before anything is built, or the run ran out of memory: one line naming the size
flags and the memory they need, see :mod:`solver.framework.memory`), on a results folder
that may not be written, or on a solve that failed (one line on stderr, no traceback, nothing left behind:
no results folder, no resume folder, none of the parent folders of ``--out`` the run
created); 1 when a time-dependent run could not go on (its results folder is written all the
same, with ``status: failed``, the reason and what it recorded up to then); 130 on Ctrl-C and
143 on SIGTERM (no results written; a resumable case keeps its
resume folder ``.<out>.resume`` and continues from where it stopped when run again). A run
started in the background by a script (``cmd &`` in a shell without job control) inherits
SIGINT ignored, as the shell intends (the terminal's Ctrl-C is not for it), and leaves it
ignored: stop such a run with SIGTERM (``kill PID``), which takes the same clean path.

Results folder (``--out``, default ``out/<case>``): an existing results folder of the same
case is replaced; anything else is refused unless ``--overwrite`` is given (see
:mod:`solver.framework.results`). Two runs into one folder at the same time: the second is refused.
Under ``mpirun`` only rank 0 writes the folder and prints.
"""
from __future__ import annotations

import argparse
import contextlib
import logging
import math
import os
import re
import signal
import sys
import time
from pathlib import Path

from solver.errors import ParameterError, SolveError
from solver.framework import memory, parallel, registry
from solver.framework import params as P
from solver.framework.results import OutputError, ResultsFolder, check_destination

_PETSC_OPT = re.compile(r"^-[A-Za-z][A-Za-z0-9]*_[A-Za-z0-9_]*$")
_NUMBER = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")

#: Runs estimated longer than this get a warning with the estimate before they start.
LONG_RUN_S = 600.0

OUT_HELP = ("results folder (default out/%s). An existing results folder of this case is replaced; "
            "any other existing file or folder is refused unless --overwrite is given")


class Terminated(KeyboardInterrupt):
    """SIGTERM, turned into an exception so that temporary folders are cleaned up."""


class _OneLineParser(argparse.ArgumentParser):
    """argparse that reports errors on one line and exits with status 2."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        # argparse takes "-1e-3" for an option (its matcher knows -1 and -.5 only): negative
        # numbers in exponent form are values too, so that the range check names the flag
        self._negative_number_matcher = _NUMBER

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


def _where(f) -> str:
    rng = f.metadata.get("range")
    return f" in {rng}" if rng else ""


def _number_type(f, t):
    def conv(text: str):
        try:
            v = t(text)
        except ValueError:
            kind = "an integer" if t is int else "a number"
            raise argparse.ArgumentTypeError(f"expected {kind}{_where(f)}, got {text!r}") from None
        if t is float and not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"expected a finite number{_where(f)}, got {text!r}")
        return v

    conv.__name__ = P.flag(f.name)
    return conv


def _list_type(f):
    def conv(text: str):
        try:
            return P.parse_numbers(text, allow_empty=bool(f.metadata.get("allow_empty")))
        except ValueError as e:
            raise argparse.ArgumentTypeError(f"{e} (entries{_where(f)})") from None

    conv.__name__ = P.flag(f.name)
    return conv


def _text_type(f):
    def conv(text: str):
        if not text.strip():
            raise argparse.ArgumentTypeError("expected a non-empty value, got ''")
        return text

    conv.__name__ = P.flag(f.name)
    return conv


def _help(f) -> str:
    md = f.metadata
    unit = f" [{md['unit']}]" if md.get("unit") else ""
    rng = f" Range {md['range']}." if md.get("range") else ""
    if f.default is None:
        default = " Default: not given."
    elif isinstance(f.default, bool):
        default = f" Default: {P.flag(f.name) if f.default else '--no-' + P.flag(f.name)[2:]}."
    else:
        default = f" Default: {P.format_value(f.default)}."
    # argparse %-formats help texts: a literal % must be doubled
    return f"{md.get('help', '')}{unit}.{rng}{default}".replace("%", "%%")


def build_parser(spec: registry.CaseSpec) -> argparse.ArgumentParser:
    """An argparse parser generated from the case's parameter dataclass.

    No flag has an argparse default (they are SUPPRESSed), so the namespace holds exactly
    the flags the user gave; :func:`parse_case_args` fills in the dataclass defaults.
    """
    ap = _OneLineParser(prog=f"python -m solver.case {spec.name}", description=spec.summary.replace("%", "%%"),
                        allow_abbrev=False, argument_default=argparse.SUPPRESS)
    for f in P.spec(spec.params):
        t = P.field_type(f)
        kw = dict(dest=f.name, help=_help(f))
        if t is bool:
            ap.add_argument(P.flag(f.name), action=argparse.BooleanOptionalAction, **kw)
        elif t in (int, float):
            ap.add_argument(P.flag(f.name), type=_number_type(f, t), metavar="X", **kw)
        elif t is tuple:
            ap.add_argument(P.flag(f.name), type=_list_type(f), metavar="X,Y,...", **kw)
        else:
            choices = f.metadata.get("choices")
            ap.add_argument(P.flag(f.name), type=None if choices else _text_type(f), choices=choices,
                            metavar="{" + ",".join(choices) + "}" if choices else "S", **kw)
    ap.add_argument("--out", help=OUT_HELP % spec.name)
    ap.add_argument("--overwrite", action="store_true",
                    help="replace the --out folder or file whatever it holds (never the working folder "
                         "or a folder containing it)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bars")
    ap.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    return ap


def _unknown(spec, argv: list[str], tok: str) -> ParameterError:
    flag = tok.split("=", 1)[0]
    if flag in [P.flag(n) for n in P.unused(spec.params)]:
        why = getattr(spec.params, "unused_why", "")
        return ParameterError(f"{flag} is not a parameter of {spec.name}" + (f": {why}" if why else ""))
    if tok.startswith("-"):
        valid = ", ".join(P.flag(f.name) for f in P.spec(spec.params))
        return ParameterError(f"unknown parameter {tok} for case {spec.name} (valid: {valid}, --out, --overwrite)")
    k = argv.index(tok)
    after = f" after {argv[k - 1]}" if k > 0 else ""
    return ParameterError(f"unexpected value {tok!r}{after} (a switch takes no value; values follow --name)")


def parse_case_args(spec: registry.CaseSpec, argv: list[str]):
    """Parse and validate the arguments of one case, including its results folder.

    Returns:
        (params instance, argparse namespace, PETSc options dict); the namespace has
        ``out`` (as given), ``out_path`` (absolute), ``overwrite``, ``no_progress`` and
        ``verbose``.

    Raises:
        ParameterError: on any bad, unknown or contradictory parameter, or an ``--out``
            that may not be written.
    """
    argv, petsc = split_petsc_options(argv)
    ap = build_parser(spec)
    ns, unknown = ap.parse_known_args(argv)
    if unknown:
        raise _unknown(spec, argv, unknown[0])
    names = [f.name for f in P.spec(spec.params)]
    given = [n for n in names if hasattr(ns, n)]
    prm = P.make(spec.params, {n: getattr(ns, n) for n in given}, given)
    P.validate(prm)
    if spec.check is not None:
        spec.check(prm)
    ns.out = getattr(ns, "out", str(Path("out") / spec.name))
    ns.overwrite = getattr(ns, "overwrite", False)
    ns.no_progress = getattr(ns, "no_progress", False)
    ns.verbose = getattr(ns, "verbose", False)
    ns.out_path = check_destination(ns.out, spec.name, ns.overwrite)
    return prm, ns, petsc


def _list_cases() -> str:
    lines = ["available cases:"]
    for n in registry.names():
        s = registry.get(n)
        lines.append(f"  {n:18s} {s.summary}")
    return "\n".join(lines)


def _duration(s: float) -> str:
    if s < 120:
        return f"{s:.0f} s"
    if s < 7200:
        return f"{s / 60:.0f} min"
    if s < 2 * 86400:
        return f"{s / 3600:.1f} h"
    return f"{s / 86400:.1f} days"


def estimate_warning(spec: registry.CaseSpec, prm, ranks: int = 1) -> str | None:
    """A warning line when the case's cost estimate exceeds :data:`LONG_RUN_S`, else None."""
    if spec.cost is None:
        return None
    est = spec.cost(prm) / (ranks if spec.parallel else 1)
    if est <= LONG_RUN_S:
        return None
    again = "; run it again to resume" if spec.resumable else ""
    return (f"warning: this run is estimated to take about {_duration(est)} on a 2-core machine "
            f"(check the sizes you gave); Ctrl-C stops it{again}")


_OWN_LOGGERS = ("solver", "cases", "meshes", "postprocess")


def _own_or_warning(record: logging.LogRecord) -> bool:
    return record.levelno >= logging.WARNING or record.name.split(".")[0] in _OWN_LOGGERS


def _configure_logging(verbose: bool) -> None:
    """The project's own messages, and warnings of any library, on stderr.

    cffi lowers the root logger's threshold while the form compiler builds a form, and
    setuptools then logs every compiler command (``gcc ...``) through the root logger at
    INFO: the root handler lets through only warnings and the project's own records.
    """
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s"))
    handler.addFilter(_own_or_warning)
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(logging.WARNING)
    for pkg in _OWN_LOGGERS:
        logging.getLogger(pkg).setLevel(logging.DEBUG if verbose else logging.INFO)


def _terminate(signum, frame):
    raise Terminated()


def main(argv: list[str] | None = None) -> int:
    """Run one case from the command line; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    # setuptools' own distutils logs the compiler commands of a form build: child processes
    # (--workers) use the standard library's, which does not (read at interpreter start-up).
    # Python >= 3.12 has no distutils of its own: there the setting makes setuptools, and
    # with it cffi's build of a form in a child, fail ("No module named 'distutils'").
    if sys.version_info < (3, 12):
        os.environ.setdefault("SETUPTOOLS_USE_DISTUTILS", "stdlib")
    registry.discover()
    if not argv or argv[0] in ("--list", "-l"):
        print(_list_cases())
        return 0
    if argv[0] in ("-h", "--help"):
        print(__doc__.strip())
        print()
        print(_list_cases())
        return 0
    comm, rank, size = parallel.world()
    try:
        return _run(argv, rank, size, comm)
    finally:
        parallel.gentle_barrier(comm)


def _run(argv: list[str], rank: int, size: int, comm) -> int:
    name, rest = argv[0], argv[1:]
    prog = f"solver.case {name}"

    def error(msg: str) -> None:
        # the ranks of an MPI job see the same input: rank 0 speaks for all
        if rank == 0:
            print(f"{prog}: error: {msg}", file=sys.stderr)

    try:
        spec = registry.get(name)
    except KeyError as e:
        error(e.args[0])
        return 2
    try:
        prm, ns, petsc = parse_case_args(spec, rest)
    except ParameterError as e:
        error(str(e))
        return 2
    need = memory.need_of(prm, petsc)
    avail = memory.available()
    refused = memory.refusal(need, avail) if rank == 0 else None
    if size > 1:
        refused = comm.bcast(refused, root=0)     # all ranks stop together, or none
    if refused:
        error(refused)
        return 2
    _configure_logging(ns.verbose)
    if rank == 0:
        warn = estimate_warning(spec, prm, size)
        if warn:
            print(warn, file=sys.stderr)
        if size > 1 and not spec.parallel:
            print(f"warning: {name} runs on one rank; the other {size - 1} MPI ranks stay idle", file=sys.stderr)
    signal.signal(signal.SIGTERM, _terminate)
    t0 = time.perf_counter()
    works = rank == 0 or spec.parallel
    summary = None
    folder = ResultsFolder(ns.out, spec.name, overwrite=ns.overwrite, resumable=spec.resumable,
                           comm=comm if size > 1 else None)
    try:
        with folder as tmp:
            if works:
                ctx = registry.RunContext(out=tmp, petsc_options=petsc, progress=not ns.no_progress and rank == 0,
                                          resume_dir=folder.resume_dir)
                with contextlib.ExitStack() as stack:
                    if rank != 0:
                        # the other ranks of a parallel case work silently: rank 0 reports
                        stack.enter_context(contextlib.redirect_stdout(stack.enter_context(open(os.devnull, "w"))))
                    summary = spec.run(prm, ctx)
    except (ParameterError, SolveError) as e:
        if isinstance(e, OutputError) and e.quiet:
            return 2
        where = f" (MPI rank {rank})" if rank != 0 else ""
        if isinstance(e, SolveError) and (e.reason == "ALLOCATION_FAILED" or memory.exhausted(e)):
            print(f"{prog}: error: {memory.message(need, avail)}{where}", file=sys.stderr)
            return 2
        extra = ""
        if isinstance(e, SolveError) and e.reason:
            extra = f" [reason {e.reason}, residual {e.residual:.3e}, {e.iterations} iterations]"
        print(f"{prog}: error: {e}{extra}{where}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        if rank == 0:
            resume = "; run it again to resume" if spec.resumable else ""
            print(f"{prog}: {'terminated' if isinstance(e, Terminated) else 'interrupted'}; "
                  f"no results written{resume}", file=sys.stderr)
        return 143 if isinstance(e, Terminated) else 130
    except Exception as e:
        if not memory.exhausted(e):
            raise
        where = f" (MPI rank {rank})" if rank != 0 else ""
        print(f"{prog}: error: {memory.message(need, avail)}{where}", file=sys.stderr)
        return 2
    if rank == 0:
        print(f"results: {ns.out}  ({time.perf_counter() - t0:.2f} s)")
    if isinstance(summary, dict) and summary.get("status") == "failed":
        # a run that could not go on is a result: its folder is written (status, reason, what
        # it recorded), and the exit status says it failed
        if rank == 0:
            print(f"{prog}: error: the run failed: {summary.get('reason', '')}; what it recorded is in {ns.out}",
                  file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
