"""Reading the nozzle's moves from G-code (a printer's or a CNC tool path).

The subset read (RS-274/NGC and RepRap conventions):

* Motion: ``G1`` lines with ``X``, ``Y`` at the feed rate ``F`` (modal, per minute in the
  file's length unit); ``G2`` (clockwise) and ``G3`` (counter-clockwise) arcs in the XY
  plane with the centre offset ``I``, ``J`` (incremental, or absolute after ``G90.1``) or
  the radius ``R`` (> 0: the short way round, < 0: the long way; a full circle needs
  ``I``, ``J``); ``G0`` at the rate given by ``--rapid`` (refused without it). The motion
  command is modal: a line with only coordinates repeats the last one.
* Modes: ``G20`` (inches) / ``G21`` (mm, the default), ``G90`` (absolute, the default) /
  ``G91`` (relative), ``G90.1`` / ``G91.1`` (arc centres absolute / incremental, the
  default), ``G17`` (the XY plane, the default), ``G94`` (feed per minute, the default),
  ``G54`` (the default work coordinates), ``G92 X.. Y..`` (renames the current position:
  later absolute coordinates are shifted accordingly).
* Heights: ``Z`` is the nozzle's height above the substrate, i.e. the fall height. A Z
  change (a ``Z``-only move, or a ``Z`` on a line with ``X``/``Y``) sets the height of that
  move and of those that follow; a Z-only move takes no time here (the nozzle is not
  modelled standing still). Z on an arc (a helix) is refused.
* Comments ``; ...`` and ``( ... )``, line numbers ``N..``, checksums ``*..``, ``%`` lines.
* Skipped, with ONE warning that lists them: words that do not move the nozzle in the
  plane: every line that starts with an ``M`` code (temperatures, fans, messages, ...),
  ``S``, ``T``, ``E`` (extrusion amounts), ``P`` outside a dwell, ``G4`` (dwell: the time
  standing still is not laid), ``G92 E..``, ``G40``, ``G49``, ``G61``, ``G64``, ``G80``
  and letters that are no axis (``D``, ``H``, ``L``, ``O``, ``Q``).
* Refused, with the line number and a one-line reason: any other ``G`` word (splines
  ``G5``, planes ``G18``/``G19``, homing ``G28``, probing, canned cycles, ...), other axes
  (``A B C U V W``), ``K`` (an arc offset along Z), inverse-time or per-revolution feed,
  a move before any feed rate, ``G0`` without ``--rapid``, an arc whose end is not on its
  circle, and a file without any move.

The nozzle starts at the origin (0, 0) of the file's coordinates, as a machine does after
homing; the first move leaves from there.
"""
from __future__ import annotations

import math
import re
from pathlib import Path

from solver.errors import ParameterError
from solver.studies.toolpath.geometry import Move, ToolPath

MM = 1e-3
INCH = 25.4e-3

_WORD = re.compile(r"([A-Za-z])([-+]?(?:\d+\.?\d*|\.\d+))")
_SKIP_G = {"4": "G4 (dwell)", "40": "G40", "49": "G49", "61": "G61", "64": "G64", "80": "G80"}
_MODES = {"17", "20", "21", "90", "91", "90.1", "91.1", "94", "54"}
_REASONS = {
    "5": "a cubic spline", "5.1": "a quadratic spline", "5.2": "a NURBS curve", "5.3": "a NURBS curve",
    "18": "a plane change to XZ (only arcs in the XY plane are read)",
    "19": "a plane change to YZ (only arcs in the XY plane are read)",
    "28": "a return to the machine's home along a path the machine defines",
    "30": "a return to a stored position along a path the machine defines",
    "29": "bed probing (the machine moves on its own)",
    "53": "a move in machine coordinates",
    "93": "inverse-time feed", "95": "feed per revolution",
    "33": "spindle-synchronised motion", "38.2": "probing", "38.3": "probing", "38.4": "probing",
    "38.5": "probing",
}
_SKIP_LETTERS = set("DHLOQ")
_AXES_REFUSED = set("ABCUVW")


class GCodeError(ParameterError):
    """A G-code file that cannot be read as a tool path (one line: file, line number, reason)."""

    def __init__(self, message: str, line: int | None = None):
        super().__init__(message)
        self.line = line


def _num(g: str) -> str:
    """A G number as written canonically: G01 -> 1, G90.10 -> 90.1."""
    x = float(g)
    return f"{x:g}"


def read_gcode(path, rapid: float | None = None, ignore_z: bool = False, flag: str = "--gcode") -> ToolPath:
    """The tool path of a G-code file.

    Args:
        path: the file.
        rapid: the speed of ``G0`` moves, m/s (None: ``G0`` is refused).
        ignore_z: skip the ``Z`` words (listed in the warning) instead of reading heights.
        flag: the option that named the file (for messages).

    Raises:
        GCodeError: the file does not exist or cannot be read, has no move, or holds a word
            outside the subset (message: the file, the line number and the reason).
    """
    p = Path(path)
    if not p.is_file():
        raise GCodeError(f"{flag} {path}: no such file" + (" (it is a folder)" if p.is_dir() else ""))
    try:
        text = p.read_text(encoding="utf-8", errors="strict")
    except (OSError, UnicodeDecodeError) as e:
        raise GCodeError(f"{flag} {path}: cannot be read as a text file ({type(e).__name__})") from None
    return parse_gcode(text, rapid=rapid, ignore_z=ignore_z, source=f"{flag} {path}")


def parse_gcode(text: str, rapid: float | None = None, ignore_z: bool = False, source: str = "G-code") -> ToolPath:
    """The tool path of G-code given as text (see the module docstring for the subset).

    Raises:
        GCodeError: as :func:`read_gcode`.
    """
    st = _State(rapid, ignore_z, source)
    for k, raw in enumerate(text.splitlines(), start=1):
        st.line(k, raw)
    if not st.moves:
        what = "only heights and modes" if st.saw_words else "no command"
        raise GCodeError(f"{source}: no move of the nozzle in the plane ({what}); a tool path needs at least one "
                         "G0, G1, G2 or G3 move in X, Y")
    warnings = []
    if st.skipped:
        items = ", ".join(f"{w} x{n} (first on line {ln})" if n > 1 else f"{w} (line {ln})"
                          for w, (n, ln) in st.skipped.items())
        warnings.append(f"{source}: skipped {sum(n for n, _ in st.skipped.values())} words that do not move the "
                        f"nozzle in the plane: {items}")
    return ToolPath(st.moves, source, warnings, st.z_first)


class _State:
    """The interpreter's modal state while reading."""

    def __init__(self, rapid, ignore_z, source):
        self.rapid = rapid
        self.ignore_z = ignore_z
        self.source = source
        self.unit = MM
        self.absolute = True
        self.arc_absolute = False
        self.motion: str | None = None
        self.feed: float | None = None       # m/s
        self.pos = [0.0, 0.0]                # physical position, m
        self.offset = [0.0, 0.0]             # physical minus programmed (G92)
        self.height: float | None = None     # m
        self.moves: list[Move] = []
        self.skipped: dict[str, list] = {}
        self.z_first: float | None = None
        self.saw_words = False

    def fail(self, k: int, msg: str):
        raise GCodeError(f"{self.source} line {k}: {msg}", k)

    def skip(self, word: str, k: int):
        rec = self.skipped.setdefault(word, [0, k])
        rec[0] += 1

    def line(self, k: int, raw: str):
        s = raw.split(";", 1)[0]
        while "(" in s:
            i = s.index("(")
            j = s.find(")", i)
            if j < 0:
                self.fail(k, "a comment opened with '(' is not closed on its line")
            s = s[:i] + " " + s[j + 1:]
        if ")" in s:
            self.fail(k, "a ')' without its '('")
        s = s.split("*", 1)[0].strip()
        if not s or s.startswith("%"):
            return
        body = re.sub(r"^[Nn]\s*\d+\s*", "", s)
        m = re.match(r"[Mm]\s*(\d+(?:\.\d+)?)", body)
        if m:
            # M codes never move the nozzle; their arguments may be free text (M117 messages)
            self.skip(f"M{_num(m.group(1))}", k)
            return
        compact = re.sub(r"\s+", "", body)
        words, pos = [], 0
        for mt in _WORD.finditer(compact):
            if mt.start() != pos:
                break
            words.append((mt.group(1).upper(), mt.group(2)))
            pos = mt.end()
        if pos != len(compact):
            self.fail(k, f"cannot read {compact[pos:pos + 12]!r} (a G-code word is a letter and a number)")
        self.saw_words = True
        self.words(k, words)

    def words(self, k: int, words):
        gs, vals = [], {}
        for letter, num in words:
            if letter == "G":
                gs.append(_num(num))
            elif letter == "N":
                continue
            elif letter in vals:
                self.fail(k, f"{letter} appears twice on one line")
            else:
                vals[letter] = float(num)
        motion = None
        set_pos = False
        for g in gs:
            if g in ("0", "1", "2", "3"):
                if motion is not None:
                    self.fail(k, f"two motion commands on one line (G{motion} and G{g})")
                motion = g
            elif g in _MODES:
                self.mode(g)
            elif g == "92":
                set_pos = True
            elif g in _SKIP_G:
                self.skip(_SKIP_G[g], k)
            else:
                why = _REASONS.get(g, "not in the subset read")
                self.fail(k, f"G{g} ({why}) is not supported: the nozzle's moves are read from G0, G1, G2 and G3 "
                             "in the XY plane")
        for a in sorted(set(vals) & _AXES_REFUSED):
            self.fail(k, f"axis {a} is not supported: only X, Y (the plane of the substrate) and Z (the height)")
        if set_pos:
            self.set_position(k, vals)
            return
        if "F" in vals:
            if not vals["F"] > 0:
                self.fail(k, f"feed rate F must be positive, got {vals['F']:g}")
            self.feed = vals["F"] * self.unit / 60.0
        if "G4" not in [f"G{g}" for g in gs] and "P" in vals:
            self.skip("P", k)
        for letter in ("E", "S", "T"):
            if letter in vals:
                self.skip(letter, k)
        for letter in sorted(set(vals) & _SKIP_LETTERS):
            self.skip(letter, k)
        if motion is not None:
            self.motion = motion
        axes = [a for a in ("X", "Y", "Z", "I", "J", "R", "K") if a in vals]
        if not axes:
            return
        if self.motion is None:
            self.fail(k, "coordinates without a motion command (G0, G1, G2 or G3) in effect")
        self.move(k, vals)

    def mode(self, g: str):
        """A modal G word: units (G20, G21), absolute or relative moves (G90, G91), arc centres (G90.1, G91.1)."""
        attr, value = {"20": ("unit", INCH), "21": ("unit", MM), "90": ("absolute", True), "91": ("absolute", False),
                       "90.1": ("arc_absolute", True), "91.1": ("arc_absolute", False)}.get(g, (None, None))
        if attr is not None:
            setattr(self, attr, value)

    def set_position(self, k: int, vals):
        if "Z" in vals:
            self.fail(k, "G92 Z is not supported: Z is the height above the substrate and cannot be renamed")
        if not ({"X", "Y"} & set(vals)):
            self.skip("G92 E" if "E" in vals else "G92", k)
            return
        for i, a in enumerate("XY"):
            if a in vals:
                self.offset[i] = self.pos[i] - vals[a] * self.unit

    def move(self, k: int, vals):
        g = self.motion
        arc = g in ("2", "3")
        for a in ("I", "J", "R"):
            if a in vals and not arc:
                self.fail(k, f"{a} is an arc word but G{g} is no arc (G2, G3)")
        if "K" in vals:
            self.fail(k, "K (an arc centre offset along Z) is not supported: arcs outside the XY plane are not read")
        start = tuple(self.pos)
        end = list(self.pos)
        for i, a in enumerate("XY"):
            if a in vals:
                x = vals[a] * self.unit
                end[i] = x + self.offset[i] if self.absolute else end[i] + x
        if "Z" in vals:
            if self.ignore_z:
                self.skip("Z", k)
            else:
                if arc:
                    self.fail(k, "Z on an arc (a helix) is not supported: arcs are read in the XY plane only")
                z = vals["Z"] * self.unit
                if not self.absolute:
                    if self.height is None:
                        self.fail(k, "a relative Z (G91) before any absolute Z: the height it changes is unknown")
                    z += self.height
                if not z > 0:
                    self.fail(k, f"Z = {z / self.unit:g} is not above the substrate (Z is the fall height, which "
                                 "must be positive)")
                self.height = z
                if not self.moves:
                    self.z_first = z
        moved = math.hypot(end[0] - start[0], end[1] - start[1]) > 1e-12
        if not (arc or moved):
            # a height change (or nothing): it takes no time here, so needs no speed
            return
        if g == "0":
            if self.rapid is None:
                self.fail(k, "G0 (a rapid move) needs its speed: give --rapid (m/s)")
            speed = self.rapid
        else:
            if self.feed is None:
                self.fail(k, f"a G{g} move with no feed rate: give F (per minute) on this or an earlier line")
            speed = self.feed
        if arc:
            mv = self.arc(k, g, start, tuple(end), vals, speed)
        else:
            mv = Move("line", start, tuple(end), speed, self.height, k, f"G{g}", unit=self.unit)
        self.moves.append(mv)
        self.pos = list(mv.end)

    def arc(self, k, g, start, end, vals, speed) -> Move:
        ccw = g == "3"
        has_ij = "I" in vals or "J" in vals
        if has_ij and "R" in vals:
            self.fail(k, "an arc takes I, J or R, not both")
        if not has_ij and "R" not in vals:
            self.fail(k, f"G{g} needs its centre (I, J) or its radius (R)")
        full = math.hypot(end[0] - start[0], end[1] - start[1]) <= 1e-9
        if has_ij:
            i, j = vals.get("I", 0.0) * self.unit, vals.get("J", 0.0) * self.unit
            c = (i + self.offset[0], j + self.offset[1]) if self.arc_absolute else (start[0] + i, start[1] + j)
            r0 = math.hypot(start[0] - c[0], start[1] - c[1])
            r1 = math.hypot(end[0] - c[0], end[1] - c[1])
            if r0 <= 1e-9:
                self.fail(k, "the arc's centre is its start point (radius 0)")
            if abs(r1 - r0) > max(2e-6, 1e-3 * r0):
                self.fail(k, f"the arc's end is not on its circle: its distances to the centre are "
                             f"{1e3 * r0:.6g} mm (start) and {1e3 * r1:.6g} mm (end)")
        else:
            R = vals["R"] * self.unit
            if full:
                self.fail(k, "an arc given by R cannot be a full circle (give I, J)")
            if R == 0:
                self.fail(k, "R = 0 is no arc")
            dx, dy = end[0] - start[0], end[1] - start[1]
            d = math.hypot(dx, dy)
            if d > 2 * abs(R) * (1 + 1e-6):
                self.fail(k, f"R = {abs(R) / self.unit:g} is too small for the chord of {d / self.unit:g} to its end")
            hh = math.sqrt(max(R * R - 0.25 * d * d, 0.0))
            nx, ny = -dy / d, dx / d
            side = (1.0 if ccw else -1.0) * (1.0 if R > 0 else -1.0)
            c = (0.5 * (start[0] + end[0]) + side * hh * nx, 0.5 * (start[1] + end[1]) + side * hh * ny)
        a0 = math.atan2(start[1] - c[1], start[0] - c[0])
        a1 = math.atan2(end[1] - c[1], end[0] - c[0])
        if full:
            sweep = 2 * math.pi if ccw else -2 * math.pi
        elif ccw:
            sweep = (a1 - a0) % (2 * math.pi)
        else:
            sweep = -((a0 - a1) % (2 * math.pi))
        # the end as the arc reaches it (on the circle through the start)
        r0 = math.hypot(start[0] - c[0], start[1] - c[1])
        end_on = (c[0] + r0 * math.cos(a0 + sweep), c[1] + r0 * math.sin(a0 + sweep))
        return Move("arc", start, end_on, speed, self.height, k, f"G{g}", center=c, sweep=sweep, unit=self.unit)
