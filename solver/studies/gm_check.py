"""The geometrical model checked against the rod it models: the study behind ``gm_check``.

Sources of pattern thresholds in v = V/U_c, side by side:

* ``seed``, ``fitted``, ``table``: the GM (:mod:`solver.gm`) with the seed's law (b = 0.715),
  the seed's law with the b of a ``kappa_fit`` folder, and that folder's tabulated law
  (:func:`read_kappa_fit`). Each gets the bifurcation diagram and the quasi-static sweeps up
  and down of ``gm_bifurcation`` and ``gm_sweep`` (:func:`gm_source`).
* ``rod``: the pattern intervals of a ``belt_ramp`` folder (:func:`read_ramp`), and its
  transitions located by bisection (``transitions.json``) when the folder has them.

:func:`transitions` places a pattern change half-way between the last value of one
pattern and the first of the next (the rod's refined transitions are used as located
instead: :func:`refined_transitions`); :func:`table_rows` lines up the transitions and the
bifurcations of every source; :func:`compare` runs it all.
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from solver.framework.params import ParameterError
from solver.gm.cli import LawParams, law_from
from solver.gm.curvature import SEED_B, seed_law
from solver.studies.kappa import TABLE_FILE, read_summary

#: the sources in table order, and what a source that was not run says in its column
SOURCES = ("seed", "fitted", "table", "rod")
ABSENT = dict(fitted="not run (no --kappa-fit)", table="not run (no --kappa-fit)", rod="absent (no --ramp)")
#: bifurcation labels as the seed's Fig. 5c (and gm_bifurcation's picture)
LABELS = dict(fold="FP", period_doubling="PD", torus="TR", symmetry_breaking="SB")
#: relative agreement required between the H of the folders and --H
H_RTOL = 1e-6


def _H_of(summ: dict):
    prm = summ.get("params") if isinstance(summ.get("params"), dict) else {}
    dim = prm.get("dimensionless") if isinstance(prm.get("dimensionless"), dict) else {}
    for v in (summ.get("H"), dim.get("H"), prm.get("H")):
        if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
            return float(v)
    return None


def read_kappa_fit(folder: str) -> dict:
    """b, H and the tabulated law of a kappa_fit folder (``ParameterError`` naming ``--kappa-fit``)."""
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
    out = dict(intervals={k: [[e[0], float(e[1]), float(e[2])] for e in iv[k]] for k in ("up", "down")},
               H=_H_of(summ), folder=str(folder))
    tr = Path(folder) / "transitions.json"
    if tr.is_file():
        try:
            out["transitions"] = refined_transitions(json.loads(tr.read_text()))
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise ParameterError(f"--ramp {folder}: transitions.json is not readable ({e})") from None
    return out


def refined_transitions(tr: dict) -> list[dict]:
    """The located transitions of a belt_ramp's ``transitions.json`` as :func:`transitions` rows.

    ``v`` is the located value (the middle of the final bracket); ``after`` and ``before`` are
    the bracket's ends in sweep order; an unresolved bracket is kept, its name marked.
    """
    out = []
    for d in ("up", "down"):
        seen: dict = {}
        for t in tr.get(d, []):
            name = f"{t['from']} -> {t['to']}"
            k = seen[name] = seen.get(name, 0) + 1
            after, before = (t["lo"], t["hi"]) if d == "up" else (t["hi"], t["lo"])
            out.append(dict(direction=d, name=name if k == 1 else f"{name} #{k}", v=float(t["V_over_U_c"]),
                            after=float(after), before=float(before), resolved=bool(t["resolved"])))
    return out


def inputs(kappa_fit: str | None, ramp: str | None,
           H: float | None) -> tuple[dict | None, dict | None, float | None]:
    """The inputs of ``--kappa-fit`` and ``--ramp`` (None: not given) and the H they share with ``--H``."""
    kf = read_kappa_fit(kappa_fit) if kappa_fit is not None else None
    rp = read_ramp(ramp) if ramp is not None else None
    Hs = [(flag, d["H"]) for flag, d in (("--kappa-fit", kf), ("--ramp", rp)) if d is not None and d["H"] is not None]
    if H is not None:
        Hs.insert(0, ("--H", H))
    for flag, H_k in Hs[1:]:
        if abs(H_k - Hs[0][1]) > H_RTOL * abs(Hs[0][1]):
            raise ParameterError(f"{flag}: H = {H_k:g} there, but {Hs[0][0]} gives H = {Hs[0][1]:g}; "
                                 "compare runs of one thread")
    return kf, rp, (Hs[0][1] if Hs else None)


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


def gm_source(law, points: int, h: float, tick=None) -> dict:
    """Diagram and sweeps of one law, as gm_bifurcation and gm_sweep make them (``points`` values of v)."""
    from solver.gm.analysis import diagram, down_start, intervals, sweep
    t0 = time.perf_counter()
    dg = diagram(law, h=h)
    bifs = [b.as_dict() for b in sorted(dg.bifurcations, key=lambda b: (b.branch, b.v))]
    vs = np.linspace(0.0, 1.0, points)
    up = sweep(vs, law, None, h=h, progress=tick)
    # the down sweep starts as gm_sweep's does: from the last up orbit, kicked off the axis
    down = sweep(vs[::-1], law, down_start(up[-1].row()), h=h, progress=tick)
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
        found = src["transitions"] if src.get("transitions") is not None else transitions(src["intervals"])
        items = [("transition", t) for t in found]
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


def compare(kf: dict | None, rp: dict | None, points: int, h: float,
            progress: bool = False) -> tuple[dict, dict, list]:
    """Run the GM with each law, add the rod's intervals, and line up their thresholds.

    Args:
        kf, rp: the inputs of :func:`inputs` (None: not given).
        points: values of v in [0, 1] in each direction of the GM sweeps.
        h: RK4 step of the shooting mesh.
        progress: show a progress bar.

    Returns:
        (sources by key, what each source that was not run says, the rows of :func:`table_rows`).
    """
    laws = [("seed", seed_law(SEED_B))]
    if kf is not None:
        laws += [("fitted", seed_law(kf["b"])), ("table", kf["law"])]
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=2 * points * len(laws), desc="gm_check sweeps", unit="v", leave=False)
    sources = {}
    for key, law in laws:
        sources[key] = gm_source(law, points, h, bar.update if bar is not None else None)
    if bar is not None:
        bar.close()
    if kf is not None:
        sources["fitted"].update(b=kf["b"], b_uncertainty=kf["b_uncertainty"], folder=kf["folder"])
        sources["table"].update(table=kf["table"], folder=kf["folder"])
    if rp is not None:
        sources["rod"] = dict(intervals=rp["intervals"], folder=rp["folder"], transitions=rp.get("transitions"))
    notes = {k: ABSENT[k] for k in SOURCES if k not in sources}
    return sources, notes, table_rows(sources)
