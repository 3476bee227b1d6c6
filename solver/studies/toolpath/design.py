"""The designer for tool paths: the feed rate of each move that lays a wanted stitch.

For every move of a tool path, at its fall height (its coil's U_c and R_c), the belt
speeds at which the GM lays the wanted pattern *and nothing else* are the pattern's clean
windows of V/U_c (:func:`solver.studies.stitch_design.clean_windows`, on the up and down sweeps of
the table ``stitch`` already builds: the pattern of both sweeps, no coexisting attractor,
cut at the FE rod's onset of meandering). Along a path the uniqueness matters more than on
a belt: every corner, arc and speed change disturbs the thread, and a disturbed thread may
settle on any attractor of that speed; inside a clean window only the wanted one exists.

A move's speed is kept when it lies inside a window (at least ``margin`` in V/U_c from its
edges), else it is moved to the nearest such point. With a wanted width, the speed is the
one where the pattern's width (GM orbit, times R_c) equals it, in a clean window, nearest
to the move's speed (Brent's method on refined orbits, as ``stitch --design`` does for
wavelengths). The designed path is then laid by the GM (:func:`~solver.studies.toolpath.laying.lay`)
to check move by move that the stitch is laid (a move too short to settle says so), and
written as G-code with an explicit feed rate on every G1/G2/G3 line (:func:`rewrite_gcode`).
``G0`` moves keep the machine's rapid rate (a G0 takes no feed rate): they are reported,
not changed.

The windows are the belt's; on an arc of radius rho the stitch's frequency moves by
O(v/rho) (translated coiling) or O((v/rho)^2) (symmetric patterns), README "Tool paths".
"""
from __future__ import annotations

import logging
import math
import re
from dataclasses import replace

import numpy as np

from solver.errors import SolveError
from solver.studies.toolpath.geometry import ToolPath
from solver.studies.toolpath.laying import Setup, coil_at, lay

log = logging.getLogger(__name__)

#: patterns a path can be designed for (those with a clean window on the GM's sweeps)
WANTS = ("translated_coiling", "alternating_loops", "meanders")
#: distance kept from a window's edges, in V/U_c (the GM table's grid step)
MARGIN_V = 0.005


def windows_v(table, want: str, margin: float = MARGIN_V) -> list[tuple[float, float]]:
    """The clean windows of ``want`` in V/U_c, shrunk by ``margin`` on both sides (empty ones dropped)."""
    from solver.studies.stitch_design import clean_windows
    out = []
    for lo, hi in clean_windows(table, want):
        a, b = lo + margin if lo > 0 else max(lo, 1e-3), hi - margin
        if b > a:
            out.append((a, b))
    return out


def width_speeds(table, want: str, width: float, wins) -> list[float]:
    """V/U_c inside ``wins`` where the pattern's width equals ``width`` (units R_c), refined on orbits."""
    from scipy.optimize import brentq

    pats, _, W = table.grid("up")
    v = table.v

    def F(q):
        st = table.orbit_at(q, "up")
        if st is None or st.pattern != want:
            raise SolveError(f"no {want} orbit at v={q:g}", "wrong_pattern")
        return st.width - width

    roots = []
    for lo, hi in wins:
        grid = np.concatenate([[lo], v[(v > lo) & (v < hi)], [hi]])
        Wg = np.interp(grid, v, W)
        f = Wg - width
        for k in range(grid.size - 1):
            if not (np.isfinite(f[k]) and np.isfinite(f[k + 1])) or f[k] * f[k + 1] > 0:
                continue
            try:
                roots.append(float(brentq(F, grid[k], grid[k + 1], xtol=1e-10, rtol=1e-10)))
            except (SolveError, ValueError) as e:
                log.warning("path design: width root in [%g, %g] not refined: %s", grid[k], grid[k + 1], e)
    return roots


def _nearest_inside(v: float, wins) -> float:
    best = None
    for lo, hi in wins:
        q = min(max(v, lo), hi)
        if best is None or abs(q - v) < abs(best - v):
            best = q
    return best


def design(path: ToolPath, setup: Setup, table, want: str, width_si: float | None = None,
           margin: float = MARGIN_V, check: bool = True) -> dict:
    """Feed rates for every move of ``path`` that lay ``want`` (module docstring).

    Args:
        path: the tool path (SI).
        setup: the thread (as for :func:`~solver.studies.toolpath.laying.lay`).
        table: the GM's sweeps (:class:`solver.studies.stitch_table.GMTable`).
        want: one of :data:`WANTS`.
        width_si: the wanted width across the path, m (None: any).
        margin: distance kept from the windows' edges, V/U_c.
        check: lay the designed path with the GM and report what each move lays.

    Returns:
        dict: ``moves`` (per move: windows in m/s and in the file's feed unit, the chosen
        speed, whether it changed, the stitch predicted there), ``path`` (the designed
        ToolPath), ``found`` (every move designed), ``laid`` (the check's records) and
        ``statement``.
    """
    if want not in WANTS:
        raise ValueError(f"want must be one of {', '.join(WANTS)}, got {want!r}")
    sc = setup.scales
    wins = windows_v(table, want, margin)
    moves, new = [], []
    for i, mv in enumerate(path.moves):
        H = mv.height if mv.height is not None else setup.default_height
        c = coil_at(setup, H, f" (move {i})")
        U, R = c.U_c * sc.speed, c.R_c * sc.length
        v0 = mv.speed / U
        per_min = 60.0 / mv.unit
        rec = {"index": i, "line": mv.line, "source": mv.source, "height_si": H, "U_c_si": U, "R_c_si": R,
               "speed_si": mv.speed, "V_over_U_c": v0,
               "windows_V_si": [[lo * U, hi * U] for lo, hi in wins],
               "feed_ranges": [[lo * U * per_min, hi * U * per_min] for lo, hi in wins],
               "feed_unit": "in/min" if abs(mv.unit - 25.4e-3) < 1e-12 else "mm/min"}
        target = None
        if width_si is not None:
            roots = width_speeds(table, want, width_si / R, wins)
            rec["width_speeds_si"] = [q * U for q in roots]
            if roots:
                target = min(roots, key=lambda q: abs(q - v0))
            else:
                rec["note"] = (f"no speed lays {want} {1e3 * width_si:.4g} mm wide at this height (its widths in "
                               f"the clean windows: {_widths(table, want, wins, R)})")
        elif wins:
            target = _nearest_inside(v0, wins)
        else:
            rec["note"] = f"{want} has no clean window on the GM's sweeps"
        if mv.source == "G0" and target is not None:
            rec["note"] = ("a G0 move keeps the machine's rapid rate (a G0 takes no feed rate): make it a G1 to "
                           "design it")
            target = None
        if target is None:
            rec.update(designed=False, chosen_speed_si=mv.speed, changed=False)
            new.append(mv)
        else:
            changed = abs(target - v0) > 1e-12
            V = target * U if changed else mv.speed
            rec.update(designed=True, chosen_speed_si=V, chosen_V_over_U_c=V / U, changed=changed,
                       chosen_feed=V * per_min)
            new.append(replace(mv, speed=V))
        moves.append(rec)
    designed = ToolPath(new, path.source + " (designed)", [], path.z_before_first_move)
    out = {"want": want, "width_si": width_si, "windows_V_over_U_c": [list(w) for w in wins],
           "margin_V_over_U_c": margin, "moves": moves, "path": designed, "found": all(m["designed"] for m in moves)}
    if check:
        res = lay(designed, setup)
        res.pop("laid")
        for m, s in zip(moves, res["segments"]):
            m["laid"] = {k: s[k] for k in ("pattern", "settled", "period_si", "wavelength_si", "width_si",
                                           "settle_si")}
            m["lays_wanted"] = s["pattern"] == want
        out["laid"] = {k: res[k] for k in ("corners", "laid_length_si", "duration_si")}
    n_ok = sum(m["designed"] for m in moves)
    n_laid = sum(bool(m.get("lays_wanted")) for m in moves)
    what = want + ("" if width_si is None else f" {1e3 * width_si:.4g} mm wide")
    short = check and n_laid < len(moves)
    out["statement"] = (f"{n_ok} of {len(moves)} moves designed for {what}"
                        + (f"; the GM along the designed path lays it on {n_laid} of them" if check else "")
                        + (" (the others are too short to settle, or cannot be designed)" if short else ""))
    return out


def _widths(table, want, wins, R) -> str:
    pats, _, W = table.grid("up")
    sel = np.zeros(table.v.size, bool)
    for lo, hi in wins:
        sel |= (table.v >= lo) & (table.v <= hi)
    sel &= np.isfinite(W)
    if not np.any(sel):
        return "none"
    return f"{1e3 * W[sel].min() * R:.4g} to {1e3 * W[sel].max() * R:.4g} mm"


# -- writing G-code --------------------------------------------------------------------------------

_F = re.compile(r"[Ff]\s*[-+]?(?:\d+\.?\d*|\.\d+)")


def _split_comment(line: str) -> tuple[str, str]:
    """(code, comment) of a G-code line: the comment starts at the first ';' or '('."""
    cut = [i for i in (line.find(";"), line.find("(")) if i >= 0]
    i = min(cut) if cut else len(line)
    return line[:i], line[i:]


def rewrite_gcode(text: str, path: ToolPath, designed: ToolPath) -> str:
    """The G-code ``text`` with the designed feed rate written on every line that makes a G1/G2/G3 move.

    Every such line gets its own ``F`` (replaced, or added before its comment), the designed
    one or its original, since F is modal and a changed F would otherwise carry over. Other
    lines are kept as they are.
    """
    feeds = {}
    for a, b in zip(path.moves, designed.moves):
        if a.line and a.source != "G0":
            feeds[a.line] = b.speed * 60.0 / a.unit
    out = []
    for k, line in enumerate(text.splitlines(), start=1):
        if k in feeds:
            code, comment = _split_comment(line)
            word = f"F{feeds[k]:.9g}"
            if _F.search(code):
                code = _F.sub(word, code, count=1)
            else:
                code = code.rstrip() + " " + word + (" " if comment else "")
            line = code + comment
        out.append(line)
    return "\n".join(out) + "\n"


def to_gcode(designed: ToolPath, header: str = "") -> str:
    """G-code of a path that came from no file (a built-in path): G21 G90, one G1/G2/G3 per move, in mm."""
    lines = [f"; {header}" if header else "; designed tool path", "G21 G90 G17"]
    pos = (0.0, 0.0)   # a path starts where the nozzle is: the origin
    height = None
    for mv in designed.moves:
        if mv.height is not None and mv.height != height:
            lines.append(f"G0 Z{1e3 * mv.height:.6g}")
            height = mv.height
        if math.hypot(mv.start[0] - pos[0], mv.start[1] - pos[1]) > 1e-12:
            lines.append(f"G1 X{1e3 * mv.start[0]:.6f} Y{1e3 * mv.start[1]:.6f} F{mv.speed * 6e4:.9g}")
        F = f"F{mv.speed * 6e4:.9g}"
        if mv.kind == "arc":
            g = "G3" if mv.sweep > 0 else "G2"
            i, j = mv.center[0] - mv.start[0], mv.center[1] - mv.start[1]
            lines.append(f"{g} X{1e3 * mv.end[0]:.6f} Y{1e3 * mv.end[1]:.6f} I{1e3 * i:.6f} J{1e3 * j:.6f} {F}")
        else:
            lines.append(f"G1 X{1e3 * mv.end[0]:.6f} Y{1e3 * mv.end[1]:.6f} {F}")
        pos = mv.end
    return "\n".join(lines) + "\n"


# -- what ``stitch --path`` runs ----------------------------------------------------------------------

def read_path_arg(arg: str, rapid: float | None = None, flag: str = "--path") -> ToolPath:
    """A G-code file, or a built-in path spec (``line:...``, ``circle:...``, ``zigzag:...``) if no such file."""
    from pathlib import Path

    from solver.studies.toolpath.builtin import build
    from solver.studies.toolpath.gcode import read_gcode

    if re.match(r"^\s*[A-Za-z]+\s*:", arg) and not Path(arg).exists():
        return build(arg)      # a spec (an unknown kind is refused by name)
    return read_gcode(arg, rapid=rapid, flag=flag)


def design_report(path_arg: str, want: str, width_si: float | None, setup: Setup, table, folder,
                  rapid: float | None = None) -> dict:
    """Design ``path_arg`` for ``want`` and write ``designed.gcode`` and ``path_design.csv`` into ``folder``.

    Returns:
        the ``path_design`` part of the summary: the statement, the windows, per move the
        feed ranges, the chosen feed and what the GM lays there.
    """
    from pathlib import Path

    from solver.framework.results import write_columns, write_text_atomic

    tp = read_path_arg(path_arg, rapid)
    res = design(tp, setup, table, want, width_si)
    folder = Path(folder)
    if Path(path_arg).is_file():
        text = rewrite_gcode(Path(path_arg).read_text(), tp, res["path"])
    else:
        text = to_gcode(res["path"], f"{path_arg}, designed for {want}")
    write_text_atomic(folder / "designed.gcode", text)
    rows = res["moves"]
    nan = float("nan")
    write_columns(folder / "path_design.csv", {
        "index": [m["index"] for m in rows], "line": [m["line"] for m in rows],
        "height_si": [m["height_si"] for m in rows], "U_c_si": [m["U_c_si"] for m in rows],
        "speed_si": [m["speed_si"] for m in rows], "chosen_speed_si": [m["chosen_speed_si"] for m in rows],
        "window_lo_si": [m["windows_V_si"][0][0] if m["windows_V_si"] else nan for m in rows],
        "window_hi_si": [m["windows_V_si"][-1][1] if m["windows_V_si"] else nan for m in rows],
        "changed": [m["changed"] for m in rows], "pattern_laid": [m.get("laid", {}).get("pattern", "") for m in rows],
        "width_laid_si": [nan if m.get("laid", {}).get("width_si") is None else m["laid"]["width_si"] for m in rows]})
    out = {k: v for k, v in res.items() if k != "path"}
    out.update(source=tp.source, file="designed.gcode", reader_warnings=tp.warnings)
    return out


def check_path_design(p) -> None:
    """The rules of ``stitch --path FILE|SPEC --want PATTERN [--width-si W] [--rapid V]``.

    Raises:
        ParameterError: a missing partner (--path, --want), a belt option given too
            (--V-si, --design and its options), an unreadable path, a missing height.
    """
    from solver.framework.params import ParameterError, given
    from solver.studies.toolpath.run import check_heights

    g = given(p)
    if p.path is None:
        which = next(n for n in ("want", "width_si", "rapid") if n in g)
        raise ParameterError(f"--{which.replace('_', '-')} is used only with --path FILE|SPEC (a tool path to design)")
    if p.want is None:
        raise ParameterError(f"--path needs --want (one of {', '.join(WANTS)}): the stitch every move should lay")
    for name in ("V_si", "design", "wavelength_si", "V_si_range", "design_height", "H_si_range", "H_points",
                 "simulate"):
        if name in g:
            raise ParameterError(f"--{name.replace('_', '-')} and --path contradict each other: --path designs the "
                                 "feed rate of every move of a tool path (--V-si, --design are for a belt)")
    check_heights(p, read_path_arg(p.path, p.rapid))


def run_path_design(p, ctx) -> tuple[dict, dict]:
    """What ``stitch --path`` runs: the GM table, the design of every move, its check along the path.

    Writes ``designed.gcode``, ``path_design.csv`` and ``speeds.csv`` (the GM's patterns against
    speed at the first move's height, for ``stitch``'s picture of them) into ``ctx.out``.

    Returns:
        (the summary, the thread's record for ``params.json``).
    """
    import time

    from solver.studies.stitch_run import _write_speeds
    from solver.studies.stitch_table import GMTable
    from solver.studies.toolpath.run import setup_of

    t0 = time.perf_counter()
    tp = read_path_arg(p.path, p.rapid)
    setup, record = setup_of(p, ctx, tp)
    bar = None
    if ctx.progress:
        from tqdm import tqdm
        bar = tqdm(total=2 * p.gm_points, desc="GM sweeps", unit="orbit", leave=False)
    table = GMTable(setup.law, p.gm_points, p.h, progress=bar.update if bar else None)
    if bar:
        bar.close()
    t_gm = time.perf_counter() - t0
    rep = design_report(p.path, p.want, p.width_si, setup, table, ctx.out, p.rapid)
    first = tp.moves[0].height if tp.moves[0].height is not None else setup.default_height
    coil = coil_at(setup, first)
    _write_speeds(ctx.out, table, coil, setup.scales)
    sc = setup.scales
    out = {"path_design": rep, "pattern": None, "U_c_si": coil.U_c * sc.speed, "R_c": coil.R_c, "U_c": coil.U_c,
           "H_si": coil.H * sc.length, "coil_si": coil.si(sc), "V_si": None,
           "warnings": list(rep.get("reader_warnings", [])), "gm_intervals": table.intervals,
           "params": {**_as_dict(p), **record}, "law": setup.law.describe(),
           "timings_s": {"gm_sweeps": t_gm, "total": time.perf_counter() - t0}}
    if not rep["found"]:
        out["warnings"].append("some moves could not be designed: " + rep["statement"])
    return out, record


def _as_dict(p) -> dict:
    from solver.framework.params import as_dict
    return as_dict(p)


def path_design_text(s: dict) -> str:
    """The lines ``stitch --path`` prints: the statement, then per move its window and chosen feed (up to 12)."""
    d = s["path_design"]
    src = d["source"] if d["source"].startswith("--") else f"--path {d['source']}"
    lines = [f"stitch {src} --want {d['want']}: {d['statement']}; written to {d['file']}"]
    for m in d["moves"][:12]:
        rng = ", ".join(f"{lo:.5g}..{hi:.5g}" for lo, hi in m["feed_ranges"]) or "none"
        what = (f"F {m['chosen_feed']:.5g} {m['feed_unit']}" + (" (changed)" if m["changed"] else " (kept)")
                if m["designed"] else f"not designed: {m.get('note', '')}")
        laid = m.get("laid", {})
        lines.append(f"  move {m['index']}" + (f" (line {m['line']})" if m["line"] else "")
                     + f": window F {rng} {m['feed_unit']}; {what}"
                     + (f"; lays {laid['pattern']}" if laid else ""))
    if len(d["moves"]) > 12:
        lines.append(f"  ... {len(d['moves']) - 12} more moves (summary.json, path_design.csv)")
    for w in s.get("warnings", []):
        lines.append(f"  warning: {w}")
    return "\n".join(lines)
