"""The tool-path readers in process: the G-code subset, what is skipped, what is refused, built-in paths.

Geometry is exact arithmetic on the file's numbers (mm -> m, per minute -> per second), so
lengths, speeds and angles are compared to 1e-12 relative (round-off of a few operations).
"""
import math

import pytest

from solver.errors import ParameterError
from solver.studies.toolpath.builtin import build, parse_spec
from solver.studies.toolpath.gcode import GCodeError, parse_gcode, read_gcode
from solver.studies.toolpath.geometry import corners

REL = 1e-12


def test_lines_modal_feed_relative_and_comments():
    tp = parse_gcode("G21 G90 ; mm, absolute\nN10 G1 X10 Y0 F600 (10 mm/s)\nY10\nG91\nG1 X-10 *57\n%\n")
    assert [m.kind for m in tp.moves] == ["line"] * 3
    a, b, c = tp.moves
    assert a.start == (0.0, 0.0) and a.end == pytest.approx((0.01, 0.0), rel=REL)
    assert b.end == pytest.approx((0.01, 0.01), rel=REL)          # modal G1, Y only
    assert c.end == pytest.approx((0.0, 0.01), abs=1e-15)          # G91: X-10 from (10, 10)
    assert all(m.speed == pytest.approx(0.01, rel=REL) for m in tp.moves)   # F600 mm/min, modal
    assert [m.line for m in tp.moves] == [2, 3, 5]
    assert b.heading_start == pytest.approx(math.pi / 2, rel=REL)
    assert tp.warnings == [] and tp.z_before_first_move is None


def test_inches_and_feed_per_minute():
    tp = parse_gcode("G20\nG1 X1 F60\n")
    m = tp.moves[0]
    assert m.length == pytest.approx(0.0254, rel=REL) and m.speed == pytest.approx(0.0254, rel=REL)
    assert m.duration == pytest.approx(1.0, rel=REL)


def test_arcs_by_centre_radius_and_full_circles():
    tp = parse_gcode("G1 X10 F600\nG3 X0 Y10 I-10 J0\nG1 X0 Y0\nG2 X10 Y0 R10\nG2 X20 Y0 R-10\n"
                     "G2 X20 Y0 I5 J0\nG90.1\nG3 X30 Y10 I30 J0\n")
    q, r_minor, r_major, full, absc = tp.moves[1], tp.moves[3], tp.moves[4], tp.moves[5], tp.moves[6]
    # quarter circle about the origin, counter-clockwise
    assert q.kind == "arc" and q.center == pytest.approx((0.0, 0.0), abs=1e-15)
    assert q.sweep == pytest.approx(math.pi / 2, rel=REL) and q.length == pytest.approx(0.005 * math.pi, rel=REL)
    assert q.heading_start == pytest.approx(math.pi / 2, rel=REL) and q.heading_end == pytest.approx(math.pi, rel=REL)
    # R > 0: the short way (chord 10 mm, radius 10 mm: 60 degrees), clockwise: centre below the chord
    assert r_minor.sweep == pytest.approx(-math.pi / 3, rel=1e-12) and r_minor.center[1] < 0
    # R < 0: the long way round (300 degrees)
    assert r_major.sweep == pytest.approx(-5 * math.pi / 3, rel=1e-12)
    assert r_major.length == pytest.approx(0.01 * 5 * math.pi / 3, rel=1e-12)
    # end = start with I, J: a full clockwise circle of radius 5 mm
    assert full.sweep == pytest.approx(-2 * math.pi, rel=REL) and full.length == pytest.approx(0.01 * math.pi, rel=REL)
    # G90.1: I, J absolute; from (20, 0) about (30, 0) to (30, 10) counter-clockwise: from the angle pi
    # to pi/2 the long way, three quarters of a turn
    assert absc.center == pytest.approx((0.03, 0.0), rel=REL) and absc.sweep == pytest.approx(1.5 * math.pi, rel=1e-12)
    # positions along an arc stay on its circle and reach its end
    p = q.position([0.0, q.duration])
    assert p[-1] == pytest.approx(q.end, abs=1e-15)


def test_g0_needs_rapid():
    tp = parse_gcode("G0 X5\nG1 X10 F600\n", rapid=0.05)
    assert tp.moves[0].speed == 0.05 and tp.moves[1].speed == pytest.approx(0.01)
    with pytest.raises(GCodeError, match=r"line 1: G0 \(a rapid move\) needs its speed: give --rapid") as e:
        parse_gcode("G0 X5\nG1 X10 F600\n")
    assert e.value.line == 1


def test_heights_from_z():
    tp = parse_gcode("G0 Z20\nG1 X10 F600\nG1 Z15 X20\nG91\nG1 Z-5\nG1 X10\n")
    assert tp.z_before_first_move == pytest.approx(0.02)
    assert [m.height for m in tp.moves] == pytest.approx([0.02, 0.015, 0.010])
    assert parse_gcode("G1 X1 F60\nG1 Z5 X2\n").moves[0].height is None   # before any Z: the case's height
    # a Z-only move takes no time, so needs no speed (G0 without --rapid is fine there)
    assert len(parse_gcode("G0 Z20\nG1 X1 F60\n").moves) == 1
    with pytest.raises(GCodeError, match="line 2: Z = 0 is not above the substrate"):
        parse_gcode("G1 X1 F60\nG1 Z0\n")
    with pytest.raises(GCodeError, match="line 2: a relative Z"):
        parse_gcode("G91\nG1 Z1 X1 F60\n")
    skipped = parse_gcode("G1 Z20 X1 F60\nG1 Z15 X2\n", ignore_z=True)
    assert all(m.height is None for m in skipped.moves) and "Z x2" in skipped.warnings[0]


def test_words_that_do_not_move_are_skipped_with_one_warning():
    text = ("M104 S200 ; heat\nM117 Printing now\nT0\nG92 E0\nG1 X10 E1.5 F600\nG4 P100\nM106 S255\n"
            "G1 X20 E3.0\n")
    tp = parse_gcode(text)
    assert len(tp.moves) == 2 and tp.moves[1].end == pytest.approx((0.02, 0.0))
    assert len(tp.warnings) == 1
    w = tp.warnings[0]
    for word in ("M104 (line 1)", "M117 (line 2)", "T (line 3)", "G92 E (line 4)", "E x2 (first on line 5)",
                 "G4 (dwell) (line 6)", "M106 (line 7)"):
        assert word in w, (word, w)


def test_g92_renames_the_position():
    tp = parse_gcode("G1 X10 F600\nG92 X0 Y0\nG1 X5\n")
    assert tp.moves[1].start == pytest.approx((0.01, 0.0)) and tp.moves[1].end == pytest.approx((0.015, 0.0))


@pytest.mark.parametrize("text,line,needle", [
    ("G1 X1 F60\nG5 X2 Y2 I1 J1 P1 Q1\n", 2, "G5 (a cubic spline) is not supported"),
    ("G18\nG1 X1 F60\n", 1, "G18 (a plane change to XZ"),
    ("G1 X1 F60\nG19\n", 2, "G19 (a plane change to YZ"),
    ("G1 X1 F60\nG2 X2 I0.5 K1\n", 2, "K (an arc centre offset along Z)"),
    ("G1 X1 F60\nG2 X2 I0.5 Z3\n", 2, "Z on an arc (a helix)"),
    ("G1 X1 A5 F60\n", 1, "axis A is not supported"),
    ("G28\n", 1, "G28 (a return to the machine's home"),
    ("G93\n", 1, "G93 (inverse-time feed)"),
    ("G1 X1\n", 1, "a G1 move with no feed rate"),
    ("G2 X1 Y1 I1\n", 1, "a G2 move with no feed rate"),
    ("G1 X1 F60\nG3 X3 Y1 I1\n", 2, "the arc's end is not on its circle"),
    ("G1 X1 F60 (open\n", 1, "not closed"),
    ("G1 X1 F0\n", 1, "feed rate F must be positive"),
    ("X1 Y2\n", 1, "coordinates without a motion command"),
    ("G1 X1 F60\nG1 X2 I3\n", 2, "I is an arc word"),
    ("G1 G0 X2 F60\n", 1, "two motion commands"),
    ("G1 X1 X2 F60\n", 1, "X appears twice"),
    ("G1 X1 F60\nG1 X=2\n", 2, "cannot read"),
])
def test_refused_with_line_number_and_reason(text, line, needle):
    with pytest.raises(GCodeError) as e:
        parse_gcode(text, source="--gcode f.gcode")
    msg = str(e.value)
    assert msg.startswith(f"--gcode f.gcode line {line}: ") and needle in msg, msg
    assert "\n" not in msg and e.value.line == line
    assert isinstance(e.value, ParameterError)       # the command line's exit 2


def test_no_move_and_missing_file(tmp_path):
    with pytest.raises(GCodeError, match="no move of the nozzle in the plane"):
        parse_gcode("G21 G90\nG0 Z20\nM104 S200\n")
    with pytest.raises(GCodeError, match="no move of the nozzle in the plane .no command"):
        parse_gcode("; nothing\n\n")
    with pytest.raises(GCodeError, match=r"--gcode .*nothere.gcode: no such file"):
        read_gcode(tmp_path / "nothere.gcode")
    (tmp_path / "bin.gcode").write_bytes(b"\xff\xfe\x00G1")
    with pytest.raises(GCodeError, match="cannot be read as a text file"):
        read_gcode(tmp_path / "bin.gcode")


def test_builtin_paths():
    line = build("line:angle=30,length=0.2,speed=0.028")
    m = line.moves[0]
    assert m.end == pytest.approx((0.2 * math.cos(math.pi / 6), 0.1), rel=REL) and m.speed == 0.028
    circ = build("circle:radius=0.01,speed=0.02,turns=2.5,angle=90,sense=cw")
    assert [mv.kind for mv in circ.moves] == ["arc"] * 3
    assert circ.length == pytest.approx(2.5 * 2 * math.pi * 0.01, rel=REL)
    assert circ.moves[0].heading_start == pytest.approx(math.pi / 2, rel=REL) and circ.moves[0].sweep < 0
    assert circ.moves[0].start == pytest.approx((0.0, 0.0), abs=1e-15)
    assert circ.moves[-1].end == pytest.approx((0.02, 0.0), abs=1e-15)   # half a turn on: the far side
    zz = build("zigzag:corner=90,leg=0.02,legs=5,speed=0.03")
    cs = corners(zz)
    assert len(cs) == 4
    assert [round(math.degrees(c["turn"]), 9) for c in cs] == [-90.0, 90.0, -90.0, 90.0]   # right first
    assert zz.length == pytest.approx(0.1, rel=REL)


@pytest.mark.parametrize("spec,needle", [
    ("spiral:radius=1", "unknown path 'spiral'"),
    ("line:length=0.2", "line needs speed"),
    ("line:length=-1,speed=1", "length must be positive"),
    ("line:length=1,speed=1,colour=3", "line has no 'colour'"),
    ("circle:radius=1,speed=1,sense=up", "sense must be ccw or cw"),
    ("zigzag:corner=180,leg=1,speed=1", "corner (the change of heading"),
    ("zigzag:corner=90,leg=1,speed=1,legs=2.5", "legs must be a whole number"),
    ("line:length=a,speed=1", "length must be a number"),
])
def test_builtin_bad_specs(spec, needle):
    with pytest.raises(ParameterError) as e:
        parse_spec(spec)
    assert str(e.value).startswith(f"--path {spec}: ") and needle in str(e.value), str(e.value)
