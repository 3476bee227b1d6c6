"""The ``path`` case: the command line's contract, bad input, SI numbers against ``stitch``, pictures.

FE coils are solved on 30 P3 cells (U_c to about 1e-8 against 160 cells, as in test_stitch.py).
"""
import json
import math
import subprocess
import sys

import pytest
from helpers import ENV, ROOT, error_lines, run_case

THREAD = ["--nu", "1e-2", "--H-si", "0.0217", "--a0-si", "1.08e-3", "--Q-si", "8.5e-8"]
CHEAP = ["--cells", "30", "--no-plots", "--no-progress"]
LINE = "; one straight move at 30 degrees, 28 mm/s\nG21\nG90\nG1 X173.205 Y100 F1680\n"


def run_here(args, out):
    """Run ``path`` in this process (the compiled forms and kernels are shared between tests)."""
    from solver.case import parse_case_args
    from solver.framework import registry
    from solver.framework.results import ResultsFolder

    registry.discover()
    spec = registry.get("path")
    prm, _, petsc = parse_case_args(spec, [*map(str, args), "--out", str(out)])
    with ResultsFolder(out, "path") as tmp:
        spec.run(prm, registry.RunContext(out=tmp, petsc_options=petsc, progress=False))
    return json.loads((out / "summary.json").read_text())


BAD = [
    ("G1 X1 F60\nG5 X2 Y2 I1 J1 P1 Q1\n", [], "line 2: G5 (a cubic spline) is not supported"),
    ("G21\nG1 X10\n", [], "line 2: a G1 move with no feed rate"),
    (None, [], "no such file"),
    ("G0 X10\nG1 X20 F600\n", [], "line 1: G0 (a rapid move) needs its speed: give --rapid"),
    ("G21 G90\nM104 S200\n", [], "no move of the nozzle"),
    ("G18\nG1 X1 F60\n", [], "line 1: G18 (a plane change to XZ"),
    (LINE, ["--path", "line:length=0.1,speed=0.01"], "--gcode and --path are alternatives"),
    (LINE, ["--rapid", "-1"], "--rapid must be in (0, inf)"),
]


BAD.append(("G21 G90\nG0 Z21.7\nG1 X20 F600\nG1 Z15 X40\n", ["--model", "rod"],
            "line 4: a change of the fall height (Z = 15 mm after 21.7 mm): --model rod lays at one height per run"))


@pytest.mark.parametrize("text,extra,needle", BAD)
def test_bad_gcode_one_line_exit_2_nothing_written(tmp_path, text, extra, needle):
    g = tmp_path / "p.gcode"
    if text is not None:
        g.write_text(text)
    out = tmp_path / "res"
    p = run_case("path", "--gcode", g, *THREAD, *extra, "--no-progress", out=out, timeout=120)
    assert p.returncode == 2, (p.returncode, p.stderr)
    assert "Traceback" not in p.stderr
    lines = error_lines(p.stderr)
    assert len(lines) == 1 and needle in lines[0], p.stderr
    assert not out.exists() and not list(tmp_path.glob(".res.partial-*"))


@pytest.mark.parametrize("args,needle", [
    (["--path", "line:length=0.1,speed=0.01", "--rapid", "0.1", *THREAD], "--rapid is used only with --gcode"),
    (["--path", "spiral:radius=1", *THREAD], "--path spiral:radius=1: unknown path 'spiral'"),
    (["--path", "line:length=0.1,speed=0.01", "--nu", "1e-2", "--a0-si", "1e-3", "--Q-si", "1e-8"],
     "SI input needs the fall height --H-si"),
    (["--path", "line:length=0.1,speed=0.01", "--model", "rod", "--blend", "0", *THREAD], "--blend must be in (0, 10]"),
])
def test_bad_arguments_one_line_exit_2(tmp_path, args, needle):
    out = tmp_path / "res"
    p = run_case("path", *args, "--no-progress", out=out, timeout=120)
    assert p.returncode == 2, (p.returncode, p.stderr)
    lines = error_lines(p.stderr)
    assert len(lines) == 1 and needle in lines[0], p.stderr
    assert not out.exists()


def test_zigzag_with_heights_in_si(tmp_path):
    """A G-code zigzag whose second half is lower: two coils, the records' SI numbers consistent.

    Per move: V/U_c = speed / U_c of its height, wavelength = speed x period, laid length =
    U_c x duration (exact relations, 1e-12 relative); the height change gives two coils, the
    lower one slower (U_c grows with the fall height); the corners are 90 degrees, alternating
    right and left as written; the file's Z before its first move stands in for --H-si.
    """
    g = tmp_path / "zz.gcode"
    g.write_text("G21 G90\nG0 Z21.7\nG1 X40 Y40 F1680\nG1 X80 Y0\nG1 Z15 X120 Y40\nG1 X160 Y0\n")
    s = run_here(["--gcode", g, "--nu", "1e-2", "--a0-si", "1.08e-3", "--Q-si", "8.5e-8", *CHEAP], tmp_path / "zz")
    segs = s["segments"]
    assert len(segs) == 4 and len(s["coils"]) == 2 and s["model"] == "gm"
    assert [x["height_si"] for x in segs] == pytest.approx([0.0217, 0.0217, 0.015, 0.015])
    assert segs[2]["U_c_si"] < segs[0]["U_c_si"]
    for x in segs:
        assert x["V_over_U_c"] == pytest.approx(x["speed_si"] / x["U_c_si"], rel=1e-12)
        assert x["laid_length_si"] == pytest.approx(x["U_c_si"] * x["length_si"] / x["speed_si"], rel=1e-12)
        if x["period_si"] is not None:
            assert x["wavelength_si"] == pytest.approx(x["speed_si"] * x["period_si"], rel=1e-12)
    assert [c["sense"] for c in s["corners"]] == ["right", "left", "right"]
    assert all(c["angle_deg"] == pytest.approx(90.0, abs=1e-9) for c in s["corners"])
    assert s["laid_length_si"] == pytest.approx(sum(x["laid_length_si"] for x in segs), rel=1e-12)
    for k in ("U_c_si", "laid_length_si", "wall_time_s", "params", "warnings"):
        assert k in s
    from solver.framework.results import read_csv
    tr = read_csv(tmp_path / "zz" / "trace.csv")
    assert set(tr) == {"t_s", "x_mm", "y_mm", "segment"} and tr["t_s"][-1] == pytest.approx(s["duration_si"])


def test_a_straight_move_lays_what_stitch_predicts(tmp_path):
    """The contract's one-move file and ``stitch`` at the same thread and speed: the same stitch.

    V/U_c = 0.4414 lies inside the alternating loops' window (0.325..0.550, no coexisting
    pattern), so both reach the same GM orbit: pattern equal, period, wavelength and width
    to 1e-8 relative (both Newton-refined to 1e-11 at the same v and h; the widths are
    sampled on the same 4000 points per period). Also: --path with the same line gives
    the same numbers as the file.
    """
    g = tmp_path / "line.gcode"
    g.write_text(LINE)
    s = run_here(["--gcode", g, *THREAD, *CHEAP], tmp_path / "p")
    seg = s["segments"][0]
    sys.path.insert(0, str(ROOT / "tests"))
    from test_stitch import run_here as stitch_here
    st = stitch_here("stitch", [*THREAD, "--V-si", 0.028, "--no-inertia-check", "--no-multistart", "--gm-points", 41,
                                *CHEAP], tmp_path / "st")
    assert seg["pattern"] == st["pattern"] == "alternating_loops"
    assert s["U_c_si"] == pytest.approx(st["U_c_si"], rel=1e-12)
    for k in ("period_si", "wavelength_si", "width_si"):
        assert seg[k] == pytest.approx(st[k], rel=1e-8), k
    b = run_here(["--path", "line:angle=30,length=0.2,speed=0.028", *THREAD, *CHEAP], tmp_path / "b")
    assert b["segments"][0]["pattern"] == seg["pattern"]
    for k in ("period_si", "width_si", "settle_si"):
        # the same line up to the file's 6 digits (173.205 mm for 200 cos 30 degrees)
        assert b["segments"][0][k] == pytest.approx(seg[k], rel=1e-6), k
    assert math.isclose(seg["length_si"], 0.2, rel_tol=1e-6)


@pytest.mark.slow
def test_contract_example_and_pictures_redrawn(tmp_path):
    """The contract's command as a subprocess, then its pictures redrawn from a --no-plots folder."""
    g = tmp_path / "line.gcode"
    g.write_text(LINE)
    out = tmp_path / "res"
    p = run_case("path", "--gcode", g, *THREAD, "--no-progress", "--frames", "12", out=out, timeout=600)
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["pictures"] == ["path.png", "path.svg", "laying.gif"]
    assert (out / "path.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "laying.gif").read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    assert b"<svg" in (out / "path.svg").read_bytes()[:2000]
    out2 = tmp_path / "np"
    p = run_case("path", "--gcode", g, *THREAD, "--no-progress", "--no-plots", "--frames", "12", out=out2, timeout=600)
    assert p.returncode == 0, p.stderr
    assert json.loads((out2 / "summary.json").read_text())["pictures"] == [] and not list(out2.glob("*.png"))
    r = subprocess.run([sys.executable, "-m", "postprocess", str(out2)], cwd=ROOT, env=ENV, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert json.loads((out2 / "summary.json").read_text())["pictures"] == ["path.png", "path.svg", "laying.gif"]
    assert (out2 / "laying.gif").stat().st_size > 10_000


@pytest.mark.slow
def test_rod_model_lays_a_corner_and_writes_its_folder(tmp_path):
    """``--model rod`` on a G-code corner at 0.15 U_c (24 P3 cells): the folder's contract, the rod's records.

    Per move: translated coiling, as the GM lays it on the same file (both in the coiling
    regime far from any threshold, 0.15 < 0.325); the laid length is the scene's counter,
    within 3 % of U_c times the duration (the rod lays at the contact's speed, which
    oscillates about U_c; measured 0.3 and 0.5 %; the first move also lays during the first half
    of the start-up ramp); the trace carries the thread's radius, below the
    nozzle's; the corner's overshoot and settling are measured; the 3D animation is drawn
    from thread.xdmf/h5.
    """
    g = tmp_path / "corner.gcode"
    g.write_text("; a right-angle corner at 9.5 mm/s\nG21 G90\nG1 X25 F570\nG1 Y25\n")
    out = tmp_path / "rod"
    p = run_case("path", "--gcode", g, *THREAD, "--model", "rod", "--cells", "24", "--frames", "6",
                 "--no-progress", out=out, timeout=900)
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["model"] == "rod" and s["rod"]["status"] == "ok" and s["rod"]["corners"] == "blend"
    for k in ("U_c_si", "segments", "corners", "laid_length_si", "wall_time_s"):
        assert k in s
    segs = s["segments"]
    assert [x["pattern"] for x in segs] == ["translated_coiling"] * 2
    rod = s["rod"]
    for i, x in enumerate(segs):
        for k in ("length_si", "speed_si", "V_over_U_c", "period_si", "wavelength_si", "width_si"):
            assert x[k] is not None and x[k] > 0, k
        # the first move's thread includes what the start-up ramp's first half lays before the path's time 0
        early = 0.5 * rod["ramp_T_c"] * rod["T_c_si"] if i == 0 else 0.0
        assert x["laid_length_si"] == pytest.approx(x["U_c_si"] * (x["duration_si"] + early), rel=0.03)
    c = s["corners"][0]
    assert c["angle_deg"] == pytest.approx(90.0) and c["sense"] == "left"
    for k in ("overshoot_si", "settle_si", "overshoot_over_R_c", "settle_over_R_c"):
        assert c[k] is not None and c[k] >= 0, k
    assert s["rod"]["wall_time_per_coiling_period_s"] > 0 and s["rod"]["coiling_periods"] > 10
    from solver.framework.results import read_csv
    tr = read_csv(out / "trace.csv")
    assert set(tr) == {"t_s", "x_mm", "y_mm", "segment", "a_mm"}
    assert 0 < tr["a_mm"].min() and tr["a_mm"].max() < 1.08
    for f in ("thread.xdmf", "thread.h5", "contact.csv"):
        assert (out / f).is_file() and f in s["files"]
    assert s["pictures"] == ["path.png", "path.svg", "laying.gif", "laying3d.gif"], s["warnings"]
    assert (out / "laying3d.gif").read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    gm = run_here(["--gcode", g, *THREAD, *CHEAP], tmp_path / "gm")
    assert [x["pattern"] for x in gm["segments"]] == [x["pattern"] for x in segs]
