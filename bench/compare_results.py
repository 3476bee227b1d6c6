"""Compare the numbers of two results folders (e.g. the same case on dolfinx 0.5.2 and 0.9).

    python bench/compare_results.py OUT_A OUT_B [--rtol 1e-9] [--atol 1e-12]

Every JSON and CSV file present in both folders (recursively) is read; each numeric
quantity (a JSON key path with list indices dropped, or a CSV column) is compared entry by
entry. Printed per quantity: the largest relative difference |a - b| / max(|a|, |b|) and the
largest absolute one. An entry agrees when |a - b| <= atol + rtol max(|a|, |b|) (atol covers
quantities that are round-off by nature: residuals, power-balance errors, eigenvalue parts
that vanish). Timings, dates, versions and commits are skipped; solver diagnostics that are
round-off by nature (residuals, errors of identities) are shown but not judged. Exit status: 0 when all
entries agree, 1 when some do not (listed), 2 on bad input.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import re
import sys
from pathlib import Path

#: Quantities that differ between any two runs by design (clock, provenance).
SKIP = re.compile(r"(^|\.)(wall_time_s|timings_s|.*_time_s|.*_wall_s|cpu_time.*|build_and_jit_s|date|commit|versions?|"
                  r"host|python|elapsed.*)(\.|$)")
#: Solver diagnostics whose values are round-off by nature (Newton residuals, the error of
#: an identity, a spread that is zero in exact arithmetic): shown, not judged.
DIAGNOSTIC = re.compile(r"(residual|relative_error|_spread|errors?$|error_est)")


def _numbers_json(obj, key: str, out: dict) -> None:
    """Flatten numbers of a JSON object into ``out[key path] = [values]`` (lists pooled)."""
    if isinstance(obj, bool):
        out.setdefault(key, []).append(float(obj))
    elif isinstance(obj, (int, float)):
        out.setdefault(key, []).append(float(obj))
    elif isinstance(obj, dict):
        for k, v in obj.items():
            _numbers_json(v, f"{key}.{k}" if key else str(k), out)
    elif isinstance(obj, list):
        for v in obj:
            _numbers_json(v, key, out)


def _numbers_csv(path: Path) -> dict:
    """Numeric columns of a CSV file (a column with any non-number is skipped)."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        return {}
    head, body = rows[0], rows[1:]
    out = {}
    for j, name in enumerate(head):
        vals = []
        for r in body:
            try:
                vals.append(float(r[j]))
            except (ValueError, IndexError):
                break
        else:
            out[name] = vals
    return out


def read_numbers(folder: Path) -> dict:
    """``{file: {quantity: [values]}}`` for every JSON and CSV file under ``folder``."""
    found = {}
    for p in sorted(folder.rglob("*")):
        rel = str(p.relative_to(folder))
        if p.suffix == ".json":
            nums: dict = {}
            _numbers_json(json.loads(p.read_text()), "", nums)
            found[rel] = nums
        elif p.suffix == ".csv":
            found[rel] = _numbers_csv(p)
    return found


def compare(a: dict, b: dict, rtol: float, atol: float):
    """Rows ``(file, quantity, n, max_rel, max_abs, ok, note)`` for the quantities in both."""
    rows = []
    for f in sorted(set(a) | set(b)):
        if f not in a or f not in b:
            rows.append((f, "*", 0, math.inf, math.inf, False, "file only in " + ("B" if f not in a else "A")))
            continue
        for q in sorted(set(a[f]) | set(b[f])):
            if SKIP.search(q):
                continue
            va, vb = a[f].get(q), b[f].get(q)
            if va is None or vb is None:
                rows.append((f, q, 0, math.inf, math.inf, False, "quantity only in " + ("B" if va is None else "A")))
                continue
            if len(va) != len(vb):
                rows.append((f, q, 0, math.inf, math.inf, False, f"{len(va)} vs {len(vb)} values"))
                continue
            rel = dif = 0.0
            ok = True
            for x, y in zip(va, vb):
                if math.isnan(x) and math.isnan(y):
                    continue
                d = abs(x - y)
                m = max(abs(x), abs(y))
                dif = max(dif, d)
                rel = max(rel, d / m if m > 0 else 0.0)
                ok = ok and d <= atol + rtol * m
            diag = bool(DIAGNOSTIC.search(q))
            rows.append((f, q, len(va), rel, dif, ok or diag, "diagnostic, not judged" if diag and not ok else ""))
    return rows


def main(argv=None) -> int:
    """Command line: print the comparison table; exit 1 if some quantity disagrees."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--rtol", type=float, default=1e-9, help="relative tolerance (default 1e-9)")
    ap.add_argument("--atol", type=float, default=1e-12, help="absolute tolerance (default 1e-12)")
    ap.add_argument("--all", action="store_true", help="print every quantity, not only the 25 largest")
    args = ap.parse_args(argv)
    for d in (args.a, args.b):
        if not d.is_dir():
            print(f"compare_results: not a folder: {d}", file=sys.stderr)
            return 2
    rows = compare(read_numbers(args.a), read_numbers(args.b), args.rtol, args.atol)
    rows.sort(key=lambda r: -r[3])
    shown = rows if args.all else rows[:25]
    print(f"{'file':34s} {'quantity':40s} {'n':>6s} {'max rel diff':>12s} {'max abs diff':>12s}")
    for f, q, n, rel, dif, ok, note in shown:
        print(f"{f:34s} {q:40s} {n:6d} {rel:12.2e} {dif:12.2e} {'' if ok else 'DIFFERS'} {note}")
    if len(rows) > len(shown):
        print(f"... {len(rows) - len(shown)} more quantities, all with smaller relative differences")
    bad = [r for r in rows if not r[5]]
    agree = max((r[3] for r in rows if r[5]), default=0.0)
    print(f"{len(rows)} quantities; {len(rows) - len(bad)} agree to rtol {args.rtol:g} / atol {args.atol:g}"
          f" (largest relative difference among them {agree:.2e}); {len(bad)} differ")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
