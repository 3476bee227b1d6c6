"""Built-in tool paths, for trying a stitch without writing G-code (``--path SPEC``).

A spec is ``KIND:key=value,key=value,...`` with lengths in metres, speeds in m/s and angles
in degrees (counter-clockwise from +x); every path starts at the origin:

* ``line:length=L,speed=V[,angle=A]``: one straight move of length L heading A (default 0).
* ``circle:radius=R,speed=V[,turns=N][,angle=A][,sense=ccw|cw]``: N turns (default 1; a
  fraction allowed) of a circle of radius R, leaving the origin heading A, turning
  counter-clockwise (default) or clockwise; one move per full turn (and one for the rest).
* ``zigzag:corner=C,leg=L,speed=V[,legs=N][,angle=A]``: N legs (default 6) of length L
  whose heading alternates between A + C/2 and A - C/2: every corner turns by C degrees
  (the change of heading, 0 < C < 180; the angle between two legs is 180 - C), the first
  one to the right.

Example: ``--path line:angle=30,length=0.2,speed=0.028`` (the contract's G-code as a spec).
"""
from __future__ import annotations

import math

from solver.errors import ParameterError
from solver.studies.toolpath.geometry import Move, ToolPath

#: per kind: required keys, optional keys with defaults
KINDS = {
    "line": (("length", "speed"), {"angle": 0.0}),
    "circle": (("radius", "speed"), {"turns": 1.0, "angle": 0.0, "sense": "ccw"}),
    "zigzag": (("corner", "leg", "speed"), {"legs": 6, "angle": 0.0}),
}


def _fail(spec: str, msg: str):
    raise ParameterError(f"--path {spec}: {msg}")


def parse_spec(spec: str) -> dict:
    """The kind and values of a spec (checked: known kind and keys, numbers in range).

    Raises:
        ParameterError: one line naming ``--path`` and what is wrong.
    """
    kind, sep, rest = spec.partition(":")
    kind = kind.strip().lower()
    if kind not in KINDS:
        _fail(spec, f"unknown path {kind!r} (kinds: {', '.join(KINDS)}; e.g. line:length=0.2,speed=0.028)")
    need, opt = KINDS[kind]
    vals: dict = dict(opt)
    given = set()
    for item in filter(None, (x.strip() for x in rest.split(","))) if sep else ():
        key, eq, val = item.partition("=")
        key = key.strip().lower()
        if not eq:
            _fail(spec, f"expected key=value, got {item!r}")
        if key not in need and key not in opt:
            _fail(spec, f"{kind} has no {key!r} (keys: {', '.join((*need, *opt))})")
        if key in given:
            _fail(spec, f"{key} given twice")
        given.add(key)
        if key == "sense":
            v = val.strip().lower()
            if v not in ("ccw", "cw"):
                _fail(spec, f"sense must be ccw or cw, got {val!r}")
            vals[key] = v
            continue
        try:
            x = float(val)
        except ValueError:
            _fail(spec, f"{key} must be a number, got {val!r}")
        if not math.isfinite(x):
            _fail(spec, f"{key} must be finite, got {val!r}")
        vals[key] = x
    missing = [k for k in need if k not in given]
    if missing:
        _fail(spec, f"{kind} needs {', '.join(missing)} (SI: m, m/s; angles in degrees)")
    for k in ("length", "radius", "leg", "speed", "turns"):
        if k in vals and not vals[k] > 0:
            _fail(spec, f"{k} must be positive, got {vals[k]:g}")
    if kind == "zigzag":
        if not 0 < vals["corner"] < 180:
            _fail(spec, f"corner (the change of heading at each corner) must be in (0, 180) degrees, "
                        f"got {vals['corner']:g}")
        n = vals["legs"]
        if n != int(n) or not 1 <= n <= 100000:
            _fail(spec, f"legs must be a whole number in [1, 100000], got {n:g}")
        vals["legs"] = int(n)
    if kind == "circle" and vals["turns"] > 10000:
        _fail(spec, f"turns must be at most 10000, got {vals['turns']:g}")
    return {"kind": kind, **vals}


def build(spec: str, height: float | None = None) -> ToolPath:
    """The tool path of a spec (module docstring), every move at ``height`` (None: the case's)."""
    d = parse_spec(spec)
    kind, V = d["kind"], d["speed"]
    src = f"--path {spec}"
    moves = []
    if kind == "line":
        a = math.radians(d["angle"])
        moves.append(Move("line", (0.0, 0.0), (d["length"] * math.cos(a), d["length"] * math.sin(a)), V, height,
                          0, "line"))
    elif kind == "circle":
        R, a = d["radius"], math.radians(d["angle"])
        sgn = 1.0 if d["sense"] == "ccw" else -1.0
        c = (-sgn * R * math.sin(a), sgn * R * math.cos(a))   # the centre on the side the path turns to
        left = d["turns"]
        phi0 = math.atan2(-c[1], -c[0])
        while left > 1e-12:
            turn = min(1.0, left)
            sweep = sgn * 2 * math.pi * turn
            start = (c[0] + R * math.cos(phi0), c[1] + R * math.sin(phi0))
            end = (c[0] + R * math.cos(phi0 + sweep), c[1] + R * math.sin(phi0 + sweep))
            moves.append(Move("arc", start, end, V, height, 0, "circle", center=c, sweep=sweep))
            phi0 += sweep
            left -= turn
    else:
        c, L, a = math.radians(d["corner"]), d["leg"], math.radians(d["angle"])
        p = (0.0, 0.0)
        for k in range(d["legs"]):
            h = a + (0.5 * c if k % 2 == 0 else -0.5 * c)
            q = (p[0] + L * math.cos(h), p[1] + L * math.sin(h))
            moves.append(Move("line", p, q, V, height, 0, "zigzag"))
            p = q
    return ToolPath(moves, src)
