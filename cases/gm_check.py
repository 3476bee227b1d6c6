"""The geometrical model checked against the rod it models: thresholds side by side.

The GM (seed eqs. 4-6, :mod:`solver.gm.model`) is run with up to three curvature laws:

* ``seed``: the seed's law with b = 0.715 (always);
* ``fitted``: the seed's law with the b fitted to our rod (``--kappa-fit DIR``, a
  ``kappa_fit`` results folder: its ``b``);
* ``table``: the tabulated law of the same folder (its ``kappa_table.csv``, read exactly as
  ``gm_orbit --kappa-table`` reads it).

For each law: the bifurcation diagram (:func:`solver.gm.analysis.diagram`, the code and
defaults of ``gm_bifurcation``: folds FP, period doublings PD, tori TR, symmetry breaking SB)
and the quasi-static sweeps up and down in v = V/U_c (:func:`solver.gm.analysis.sweep`, the
protocol and defaults of ``gm_sweep``). Next to them, the rod's own pattern intervals from a
``belt_ramp`` results folder (``--ramp DIR``, its ``intervals.json`` in gm_sweep's format).
Without ``--kappa-fit`` only the seed's law is run; without ``--ramp`` the rod's column says
it is absent. ``--H``, when given, must be the H of the folders (they must agree with each
other in any case); the GM itself does not depend on H (lengths in R_c, speeds in U_c).

The transitions of a sweep are placed half-way between the last value of one pattern and
the first of the next (resolution: half the sweep's step).

Writes ``thresholds.csv`` (kind, direction, name, then v for each source: ``v_seed``,
``v_fitted``, ``v_table``, ``v_rod``; a source not run says so in its column), the same
table and every source's intervals, bifurcations and law in ``summary.json``, ``params.json``
and ``gm_check.png`` (the intervals of each source side by side against v).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from postprocess import plot_folder
from solver.framework import registry
from solver.framework.params import POSITIVE, ParameterError, Range, as_dict, param
from solver.gm.cli import LawParams
from solver.gm.interrupt import interruptible

#: the sources in table order, and what a source that was not run says in its column
SOURCES = ("seed", "fitted", "table", "rod")
ABSENT = dict(fitted="not run (no --kappa-fit)", table="not run (no --kappa-fit)", rod="absent (no --ramp)")
#: bifurcation labels as the seed's Fig. 5c (and gm_bifurcation's picture)
LABELS = dict(fold="FP", period_doubling="PD", torus="TR", symmetry_breaking="SB")
#: relative agreement required between the H of the folders and --H
H_RTOL = 1e-6


@dataclass(frozen=True)
class GMCheckParams(LawParams):
    """Parameters of ``gm_check``."""

    unused_fields: ClassVar[tuple[str, ...]] = ("b", "kappa_table")
    unused_why: ClassVar[str] = ("gm_check runs the seed's b = 0.715 and, with --kappa-fit, the fitted b and the "
                                 "tabulated law of that folder")

    H: float | None = param(None, "fall height of the compared rod runs (checked against the folders)",
                            "(nu^2/g)^(1/3)", range=POSITIVE, optional=True)
    kappa_fit: str | None = param(None, "kappa_fit results folder: adds its fitted b and its tabulated law",
                                  optional=True)
    ramp: str | None = param(None, "belt_ramp results folder: adds the rod's own pattern intervals", optional=True)
    points: int = param(201, "values of v in [0, 1] in each direction of the GM sweeps",
                        range=Range(2, 100001, False, False))
    plots: bool = param(True, "write the PNG picture")


def _H_of(summ: dict):
    prm = summ.get("params") if isinstance(summ.get("params"), dict) else {}
    dim = prm.get("dimensionless") if isinstance(prm.get("dimensionless"), dict) else {}
    for v in (summ.get("H"), dim.get("H"), prm.get("H")):
        if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
            return float(v)
    return None


def read_kappa_fit(folder: str) -> dict:
    """b, H and the tabulated law of a kappa_fit folder (``ParameterError`` naming ``--kappa-fit``)."""
    from solver.gm.cli import law_from
    from solver.studies.kappa import TABLE_FILE, read_summary
    try:
        summ = read_summary(Path(folder), "kappa_fit")
    except ValueError as e:
        raise ParameterError(f"--kappa-fit {e}") from None
    b = summ.get("b")
    if isinstance(b, bool) or not isinstance(b, (int, float)) or not 0.0 < b < 1.0:
        raise ParameterError(f"--kappa-fit {folder}: summary.json b must be a number in (0, 1), got {b!r}")
    table = Path(folder) / TABLE_FILE
    if not table.is_file():
        raise ParameterError(f"--kappa-fit {folder}: no {TABLE_FILE}")
    try:
        law = law_from(LawParams(kappa_table=str(table)))
    except ParameterError as e:
        raise ParameterError(f"--kappa-fit {folder}: {e}") from None
    return dict(b=float(b), b_uncertainty=summ.get("b_uncertainty"), H=_H_of(summ), law=law, folder=str(folder),
                table=str(table))


def read_ramp(folder: str) -> dict:
    """The intervals and H of a belt_ramp folder (``ParameterError`` naming ``--ramp``)."""
    import json

    from solver.studies.kappa import read_summary
    try:
        summ = read_summary(Path(folder), "belt_ramp")
    except ValueError as e:
        raise ParameterError(f"--ramp {e}") from None
    path = Path(folder) / "intervals.json"
    try:
        iv = json.loads(path.read_text())
    except FileNotFoundError:
        raise ParameterError(f"--ramp {folder}: no intervals.json") from None
    except (OSError, ValueError) as e:
        raise ParameterError(f"--ramp {folder}: intervals.json is not readable JSON ({e})") from None
    ok = isinstance(iv, dict) and all(isinstance(iv.get(k), list) for k in ("up", "down"))
    ok = ok and all(isinstance(e, list) and len(e) == 3 and isinstance(e[0], str)
                    and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                            for x in e[1:]) and e[1] <= e[2]
                    for k in ("up", "down") for e in iv[k])
    if not ok:
        raise ParameterError(f"--ramp {folder}: intervals.json must be {{\"up\": [[pattern, v_lo, v_hi], ...], "
                             "\"down\": [...]}} with v_lo <= v_hi")
    return dict(intervals={k: [[e[0], float(e[1]), float(e[2])] for e in iv[k]] for k in ("up", "down")},
                H=_H_of(summ), folder=str(folder))


def inputs(p: GMCheckParams) -> tuple[dict | None, dict | None, float | None]:
    """The kappa_fit and ramp inputs and the H they share (checked against --H)."""
    kf = read_kappa_fit(p.kappa_fit) if p.kappa_fit is not None else None
    rp = read_ramp(p.ramp) if p.ramp is not None else None
    Hs = [(flag, d["H"]) for flag, d in (("--kappa-fit", kf), ("--ramp", rp)) if d is not None and d["H"] is not None]
    if p.H is not None:
        Hs.insert(0, ("--H", p.H))
    for flag, H in Hs[1:]:
        if abs(H - Hs[0][1]) > H_RTOL * abs(Hs[0][1]):
            raise ParameterError(f"{flag}: H = {H:g} there, but {Hs[0][0]} gives H = {Hs[0][1]:g}; "
                                 "compare runs of one thread")
    return kf, rp, (Hs[0][1] if Hs else None)


def check(p: GMCheckParams) -> None:
    """The folders are readable results of the right cases and agree on H."""
    inputs(p)


def cost(p: GMCheckParams) -> float:
    """Rough run time [s]: per closed-form law 4 s (diagram) + 2.5 ms per sweep value; the table law ~7x.

    Measured on the 2-core machine at load 3-5: seed law alone 2.5-4 s (21 values), all three
    laws 44 s (201 values), of which the tabulated law (a 48-term series, evaluated by the
    GM's kernels term by term) takes about 35 s.
    """
    one = 4.0 + 2 * p.points * 0.0025
    return 2.0 + one * (0.01 / p.h) * (1 + (1 + 7) * (p.kappa_fit is not None))


def transitions(iv: dict) -> list[dict]:
    """Pattern changes of sweep intervals: direction, name, v (midway), and the bracketing values."""
    out = []
    for d in ("up", "down"):
        ivs = sorted(iv[d], key=lambda e: e[1])
        pairs = list(zip(ivs[:-1], ivs[1:]))
        if d == "down":
            pairs = pairs[::-1]   # in sweep order: from high v to low v
        seen: dict = {}
        for a, b in pairs:
            name = f"{a[0]} -> {b[0]}" if d == "up" else f"{b[0]} -> {a[0]}"
            k = seen[name] = seen.get(name, 0) + 1
            out.append(dict(direction=d, name=name if k == 1 else f"{name} #{k}", v=(a[2] + b[1]) / 2,
                            after=a[2], before=b[1]))
    return out


def bifurcation_rows(bifs: list) -> list[dict]:
    """Bifurcations named by label and branch (numbered in v when a branch has several of a kind)."""
    out, seen = [], {}
    for b in sorted(bifs, key=lambda b: (b["branch"], b["type"], b["v"])):
        name = f"{LABELS.get(b['type'], b['type'])} {b['branch']}"
        k = seen[name] = seen.get(name, 0) + 1
        out.append(dict(direction="", name=name if k == 1 else f"{name} #{k}", v=b["v"], type=b["type"],
                        branch=b["branch"]))
    return out


def gm_source(law, p: GMCheckParams, tick=None) -> dict:
    """Diagram and sweeps of one law, as gm_bifurcation and gm_sweep make them."""
    from cases.gm_sweep import _down_start, _Row
    from solver.gm.analysis import diagram, intervals, sweep
    t0 = time.perf_counter()
    dg = diagram(law, h=p.h)
    bifs = [b.as_dict() for b in sorted(dg.bifurcations, key=lambda b: (b.branch, b.v))]
    vs = np.linspace(0.0, 1.0, p.points)
    up = sweep(vs, law, None, h=p.h, progress=tick)
    # the down sweep starts as gm_sweep's does: from the last up orbit, kicked off the axis
    last = up[-1]
    down = sweep(vs[::-1], law, _down_start(_Row(last.v, last.pattern, last.row())), h=p.h, progress=tick)
    iv = dict(up=intervals(up), down=intervals(down[::-1]))
    return dict(law=law.describe(), bifurcations=bifs, intervals=iv, failed_v=[r.v for r in up + down
                                                                                if r.pattern == "none"],
                wall_time_s=time.perf_counter() - t0)


def table_rows(sources: dict) -> list[dict]:
    """One row per threshold met by any source; each source's v (None: not met; text: not run)."""
    rows: dict = {}
    for key, src in sources.items():
        if "intervals" not in src:
            continue
        items = [("transition", t) for t in transitions(src["intervals"])]
        items += [("bifurcation", b) for b in bifurcation_rows(src.get("bifurcations", []))]
        for kind, it in items:
            row = rows.setdefault((kind, it["direction"], it["name"]),
                                  dict(kind=kind, direction=it["direction"], name=it["name"]))
            row[f"v_{key}"] = it["v"]
    out = []
    for row in sorted(rows.values(), key=lambda r: (r["kind"] != "bifurcation", r["direction"],
                                                    min(r.get(f"v_{k}", math.inf) for k in SOURCES), r["name"])):
        for key in SOURCES:
            col = f"v_{key}"
            if key not in sources or "intervals" not in sources[key]:
                row[col] = ABSENT[key]
            elif key == "rod" and row["kind"] == "bifurcation":
                row[col] = "n/a (the rod gives intervals only)"
            else:
                row.setdefault(col, None)
        out.append(row)
    return out


@interruptible
def run(p: GMCheckParams, ctx: registry.RunContext) -> dict:
    """Run the GM with each law, read the rod's intervals, write the table and the picture."""
    from solver.framework.results import write_csv, write_json
    from solver.gm.curvature import SEED_B, seed_law
    kf, rp, H = inputs(p)
    laws = [("seed", seed_law(SEED_B))]
    if kf is not None:
        laws += [("fitted", seed_law(kf["b"])), ("table", kf["law"])]
    bar = None
    if ctx.progress:
        from tqdm import tqdm
        bar = tqdm(total=2 * p.points * len(laws), desc="gm_check sweeps", unit="v", leave=False)
    t0 = time.perf_counter()
    sources = {}
    for key, law in laws:
        sources[key] = gm_source(law, p, bar.update if bar is not None else None)
    if bar is not None:
        bar.close()
    if kf is not None:
        sources["fitted"].update(b=kf["b"], b_uncertainty=kf["b_uncertainty"], folder=kf["folder"])
        sources["table"].update(table=kf["table"], folder=kf["folder"])
    if rp is not None:
        sources["rod"] = dict(intervals=rp["intervals"], folder=rp["folder"])
    notes = {k: ABSENT[k] for k in SOURCES if k not in sources}
    rows = table_rows(sources)
    cols = ["kind", "direction", "name"] + [f"v_{k}" for k in SOURCES]
    write_csv(ctx.out / "thresholds.csv", cols, ([r[c] for c in cols] for r in rows))
    write_json(ctx.out / "params.json", as_dict(p))
    summary = dict(case="gm_check", H=H, sources=sources, absent=notes, thresholds=rows,
                   resolution=dict(gm_sweep_step=1.0 / (p.points - 1),
                                   note="a transition is placed half-way between the last v of one pattern and "
                                        "the first of the next; bifurcations are located to |dv| < 1e-11"),
                   wall_time_s=time.perf_counter() - t0, params=as_dict(p),
                   files=["thresholds.csv", "params.json"])
    return plot_folder(ctx.out, "gm_check", summary, draw=p.plots)


registry.register("gm_check", "geometrical model vs the rod: thresholds with the seed's b, the fitted b and the "
                  "tabulated law, next to the rod's belt_ramp intervals", GMCheckParams, run,
                  terms=("geometrical_model",), check=check, cost=cost)
