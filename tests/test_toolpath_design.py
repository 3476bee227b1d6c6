"""The designer for tool paths (:mod:`solver.studies.toolpath.design`): feed rates that lay a wanted stitch.

The GM table has 101 values of v (steps of 0.01; the windows' edges move by half a step
against stitch's 201) and the coil 30 P3 cells, to stay cheap.
"""
import math
from pathlib import Path

import pytest

from solver.studies.toolpath.builtin import build
from solver.studies.toolpath.design import design, rewrite_gcode, to_gcode
from solver.studies.toolpath.gcode import parse_gcode, read_gcode

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "docs" / "examples" / "toolpath_demo.gcode"


@pytest.fixture(scope="module")
def setup_table():
    from solver.framework.units import Scales, to_dimensionless
    from solver.gm.curvature import seed_law
    from solver.rod.model import Thread
    from solver.rod.problem import Discretisation
    from solver.studies.stitch_table import GMTable
    from solver.studies.toolpath.laying import Setup

    d = to_dimensionless(1e-2, 9.81, 0.0217, 1.08e-3, 8.5e-8)
    th = Thread(H=d["H"], a0=d["a0"], U0=d["U0"], gamma=0.0, terms=("gravity", "stretching", "bending", "twist"),
                contact="glued")
    disc = Discretisation(n_cells=30, degree=3, beta=8.0, delta=0.15, beta0=4.0, delta0=0.1)
    return Setup(th, Scales(1e-2), 0.0217, disc, law=seed_law()), GMTable(seed_law(), 101)


def test_alternating_loops_on_every_move_of_the_demo(setup_table):
    """Every move's speed ends inside the clean window of alternating loops (kept when it already was),
    and the GM along the designed path lays alternating loops on every move."""
    setup, table = setup_table
    p = read_gcode(DEMO)
    r = design(p, setup, table, "alternating_loops")
    assert r["found"] and len(r["moves"]) == 4
    (lo, hi), = r["windows_V_over_U_c"]
    for m, mv in zip(r["moves"], p.moves):
        assert lo - 1e-12 <= m["chosen_V_over_U_c"] <= hi + 1e-12
        inside = lo <= m["V_over_U_c"] <= hi
        assert m["changed"] == (not inside)
        if inside:
            assert m["chosen_speed_si"] == mv.speed
        f_lo, f_hi = m["feed_ranges"][0]
        assert f_lo * (1 - 1e-12) <= m["chosen_feed"] <= f_hi * (1 + 1e-12)
        assert m["laid"]["pattern"] == "alternating_loops" and m["lays_wanted"]


def test_a_wanted_width_is_laid(setup_table):
    """With --width-si the designed moves lay exactly that width: the GM check's width (its refined
    orbit at the chosen speed) equals the wanted one to 1e-7 relative (Brent on refined orbits to
    1e-10 in v; the widths are the same 4000-point samples)."""
    setup, table = setup_table
    p = build("line:length=0.15,speed=0.028")
    r = design(p, setup, table, "alternating_loops", width_si=0.004)
    m = r["moves"][0]
    assert m["designed"] and m["lays_wanted"]
    assert m["laid"]["width_si"] == pytest.approx(0.004, rel=1e-7)
    r2 = design(p, setup, table, "alternating_loops", width_si=0.02)
    assert not r2["found"] and "no speed lays alternating_loops 20 mm wide" in r2["moves"][0]["note"]


def test_rewritten_gcode_reads_back_with_the_designed_feeds(setup_table):
    """The rewritten file keeps every line but the feed rates, and reads back as the designed path:
    same geometry (1e-12 m), speeds to 1e-8 relative (feeds written with 9 digits)."""
    setup, table = setup_table
    text = DEMO.read_text()
    p = parse_gcode(text)
    r = design(p, setup, table, "translated_coiling", check=False)
    new = rewrite_gcode(text, p, r["path"])
    assert len(new.splitlines()) == len(text.splitlines())
    for a, b in zip(text.splitlines(), new.splitlines()):
        assert a.split(";")[1:] == b.split(";")[1:]          # comments kept
    q = parse_gcode(new)
    for a, b in zip(q.moves, r["path"].moves):
        assert a.start == pytest.approx(b.start, abs=1e-12) and a.end == pytest.approx(b.end, abs=1e-12)
        assert a.speed == pytest.approx(b.speed, rel=1e-8)


def test_builtin_paths_written_as_gcode_read_back():
    p = build("circle:radius=0.02,speed=0.03,turns=1.5,sense=cw")
    q = parse_gcode(to_gcode(p))
    assert [m.kind for m in q.moves] == ["arc", "arc"]
    for a, b in zip(p.moves, q.moves):
        assert a.sweep == pytest.approx(b.sweep, rel=1e-9) and a.length == pytest.approx(b.length, rel=1e-6)
        assert a.speed == pytest.approx(b.speed, rel=1e-8)
    z = build("zigzag:corner=60,leg=0.01,legs=4,speed=0.02,angle=15")
    qz = parse_gcode(to_gcode(z))
    assert len(qz.moves) == 4
    assert qz.moves[-1].end == pytest.approx(z.moves[-1].end, abs=1e-9)
    assert math.isclose(qz.length, z.length, rel_tol=1e-6)


THREAD = ["--nu", "1e-2", "--a0-si", "1.08e-3", "--Q-si", "8.5e-8"]


def test_stitch_path_from_the_command_line(tmp_path):
    """``stitch --path FILE --want meanders``: designed.gcode (every move at a feed inside the window),
    path_design.csv and the summary's path_design; exit 0 even where a move cannot settle."""
    import json

    from helpers import run_case
    out = tmp_path / "sd"
    p = run_case("stitch", "--path", DEMO, "--want", "meanders", *THREAD, "--gm-points", 41, "--cells", 30,
                 "--no-plots", "--no-progress", out=out, timeout=300)
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    d = s["path_design"]
    assert d["want"] == "meanders" and d["found"] and len(d["moves"]) == 4
    q = read_gcode(out / "designed.gcode")
    for m, mv in zip(d["moves"], q.moves):
        lo, hi = m["windows_V_si"][0]
        assert lo * (1 - 1e-8) <= mv.speed <= hi * (1 + 1e-8)
    assert (out / "path_design.csv").stat().st_size > 0 and "designed for meanders" in p.stdout


@pytest.mark.parametrize("args,needle", [
    (["--want", "meanders"], "--want is used only with --path"),
    (["--path", str(DEMO)], "--path needs --want"),
    (["--path", str(DEMO), "--want", "meanders", "--V-si", "0.01"], "--V-si and --path contradict"),
    (["--path", str(DEMO), "--want", "W_pattern"], "argument --want: invalid choice"),
    (["--path", "/no/such.gcode", "--want", "meanders"], "no such file"),
    (["--path", "line:length=0.1,speed=0.01", "--want", "meanders"], "--H-si"),
])
def test_stitch_path_bad_input(tmp_path, args, needle):
    from helpers import error_lines, run_case
    out = tmp_path / "res"
    p = run_case("stitch", *args, *THREAD, "--no-progress", out=out, timeout=120)
    assert p.returncode == 2, (p.returncode, p.stderr)
    lines = error_lines(p.stderr)
    assert len(lines) == 1 and needle in lines[0], p.stderr
    assert not out.exists()
