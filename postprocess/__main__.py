"""``python -m postprocess FOLDER...``: (re)draw the pictures of results folders from their files.

Exit status: 0 when every picture was drawn; 1 when some could not be (each is named, with
the reason, on stderr and in the folder's summary.json ``warnings``); 2 for a folder that
no known case wrote, or bad usage (one line on stderr).
"""
from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from postprocess.folders import CASES, UnknownFolder, plot_folder


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        sys.exit(2)


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    ap = _Parser(prog="python -m postprocess", description="(Re)draw the pictures of results folders from their files.")
    ap.add_argument("folders", nargs="*", type=Path, help="results folders")
    ap.add_argument("--case", choices=sorted(CASES), help="the case that wrote the folders (default: from the folder)")
    ap.add_argument("--list", action="store_true", help="list the known cases and their pictures")
    ns = ap.parse_args(argv)
    if ns.list:
        for name, spec in CASES.items():
            print(f"{name:16s} {', '.join([p for p, _ in spec.plots] + list(spec.renders))}")
        return 0
    if not ns.folders:
        ap.error("give a results folder (or --list)")
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    status = 0
    for folder in ns.folders:
        try:
            res = plot_folder(folder, ns.case)
        except UnknownFolder as e:
            print(f"{ap.prog}: error: {e}", file=sys.stderr)
            return 2
        print(f"{folder}: {res['case']}: {', '.join(res['pictures']) or 'no pictures'}")
        if any(" not rendered: " in w or " not drawn: " in w for w in res["warnings"]):
            status = 1
    return status


if __name__ == "__main__":
    sys.exit(main())
