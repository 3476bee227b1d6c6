"""Quasi-static sweeps of the geometrical model: v = V/U_c up from v_min to v_max and back.

Each value starts from the orbit found at the previous one (a 1e-6 kick standing for
noise), settles onto the attractor, refines it by Newton shooting and computes its Floquet
multipliers (:func:`solver.gm.analysis.sweep`). The two directions differ where stable
orbits coexist (hysteresis, seed Fig. 5c).

Writes ``sweep_up.csv`` and ``sweep_down.csv`` (v, pattern, period, period/2pi, stable,
multipliers, symmetric, winding, amplitude), ``intervals.json``
(``{"up": [[pattern, v_lo, v_hi], ...], "down": [...]}``), ``summary.json`` and
``hysteresis.png``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from postprocess import plot_folder
from solver.framework import registry
from solver.framework.params import UNIT_INTERVAL, ParameterError, Range, as_dict, exclusive, param
from solver.gm.cli import LawParams
from solver.gm.interrupt import interruptible


@dataclass(frozen=True)
class GMSweepParams(LawParams):
    """Parameters of ``gm_sweep``."""

    v_min: float = param(0.0, "lowest v = V/U_c", range=UNIT_INTERVAL)
    v_max: float = param(1.0, "highest v = V/U_c", range=UNIT_INTERVAL)
    points: int = param(201, "values of v in each direction", range=Range(2, 100001, False, False))
    plots: bool = param(True, "write the PNG picture")


def check(p: GMSweepParams) -> None:
    """The curvature law is valid; v_min < v_max."""
    from solver.gm.cli import law_from
    exclusive(p, "b", "kappa_table", why="the table replaces the seed's fit")
    law_from(p)
    if not p.v_min < p.v_max:
        raise ParameterError(f"--v-min must be below --v-max, got {p.v_min:g} >= {p.v_max:g}")


def cost(p: GMSweepParams) -> float:
    """Rough run time [s]: about 15 ms per orbit (two per value of v) with the default RK4 step."""
    return 2.0 + 0.015 * 2 * p.points * (0.01 / p.h)


@dataclass
class _Row:
    """A finished sweep value (as saved for resuming): its v, pattern and table row."""

    v: float
    pattern: str
    data: dict


def _load_state(path, p) -> dict:
    """Rows saved by an interrupted run with the same parameters (else an empty dict).

    The file is JSON lines: a header with the parameters, then one line per finished
    value (direction, table row, state the next value starts from); a line cut by the
    interruption is ignored.
    """
    import json
    if not path.is_file():
        return {}
    st = dict(up=[], down=[], u_next=None)
    try:
        lines = path.read_text().splitlines()
        if not lines or json.loads(lines[0]).get("params") != json.loads(json.dumps(as_dict(p))):
            return {}  # another sweep: start afresh
    except (OSError, ValueError):
        return {}
    for line in lines[1:]:
        try:
            rec = json.loads(line)
        except ValueError:
            break
        st[rec["dir"]].append(rec["row"])
        st["u_next"] = rec["u_next"]
    return st


@interruptible
def run(p: GMSweepParams, ctx: registry.RunContext) -> dict:
    """Sweep up, then down from the last state, and write the results.

    Resumable: each finished value is saved in the resume folder, so an interrupted sweep
    started again with the same parameters continues where it stopped.
    """
    from solver.framework.results import write_columns, write_json
    from solver.gm.analysis import down_start, intervals, sweep
    from solver.gm.cli import law_from

    law = law_from(p)
    vs = np.linspace(p.v_min, p.v_max, p.points)
    state_file = ctx.resume_dir / "sweep_state.jsonl" if ctx.resume_dir is not None else None
    st = _load_state(state_file, p) if state_file is not None else {}
    rows = dict(up=[_Row(r["v"], r["pattern"], r) for r in st.get("up", [])],
                down=[_Row(r["v"], r["pattern"], r) for r in st.get("down", [])])
    u_next = np.array(st["u_next"], float) if st.get("u_next") else None
    resumed = sum(len(r) for r in rows.values())
    bar = None
    if ctx.progress:
        from tqdm import tqdm
        bar = tqdm(total=2 * p.points, initial=resumed, desc="gm_sweep", unit="v", leave=False)
    tick = bar.update if bar is not None else None

    if state_file is not None and not st:
        import json
        state_file.parent.mkdir(parents=True, exist_ok=True)
        state_file.write_text(json.dumps(dict(params=as_dict(p))) + "\n")

    def saver(key):
        def on_record(rec, u):
            rows[key].append(_Row(rec.v, rec.pattern, rec.row()))
            if state_file is not None:
                import json
                # numpy scalars as Python ones; NaN stays NaN (Python's json reads it back)
                line = json.dumps(dict(dir=key, row=rec.row(), u_next=list(map(float, u))),
                                  default=lambda o: o.item())
                with open(state_file, "a") as fh:  # append-only: O(1) per value
                    fh.write(line + "\n")
        return on_record

    t0 = time.perf_counter()
    n_up = len(rows["up"])
    if n_up < p.points:
        sweep(vs[n_up:], law, u_next, h=p.h, progress=tick, on_record=saver("up"))
    n_dn = len(rows["down"])
    if n_dn < p.points:
        # first down value: from the last up orbit; on resuming: from the saved state
        start = down_start(rows["up"][-1].data) if n_dn == 0 else np.array(st["u_next"], float)
        sweep(vs[::-1][n_dn:], law, start, h=p.h, progress=tick, on_record=saver("down"))
    wall = time.perf_counter() - t0
    if bar is not None:
        bar.close()
    up, down = rows["up"], rows["down"]
    for name, recs in (("sweep_up.csv", up), ("sweep_down.csv", sorted(down, key=lambda r: r.v))):
        data = [r.data for r in recs]
        write_columns(ctx.out / name, {k: [d[k] for d in data] for k in data[0]})
    iv = dict(up=intervals(up), down=intervals(down[::-1]))
    write_json(ctx.out / "intervals.json", iv)
    failed = [r.v for r in up + down if r.pattern == "none"]
    summary = dict(case="gm_sweep", law=law.describe(), params=as_dict(p), intervals=iv,
                   failed_v=failed, wall_time_s=wall, orbits=len(up) + len(down),
                   resumed_values=resumed)
    write_json(ctx.out / "params.json", as_dict(p))
    return plot_folder(ctx.out, "gm_sweep", summary, draw=p.plots)


registry.register("gm_sweep", "geometrical model: quasi-static sweeps of v up and down (patterns, hysteresis)",
                  GMSweepParams, run, terms=("geometrical_model",), check=check, resumable=True,
                  cost=cost)
