"""The postprocess contract: pictures from results folders, re-plotting, and renders that cannot crash a run.

Cheap runs (``--cells 20`` and the like) are enough: these tests are about which files
are written and what a failure does, not about the physics in the pictures.
"""
from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from postprocess import CASES, UnknownFolder, identify, plot_folder
from postprocess.dragged_plots import heel_window, track_modes
from postprocess.render import _reason, clip_polyline, plan_panel, render_in_child
from postprocess.scenes import Scene, animation_span, belt_travel, frame_steps
from postprocess.view import corners, inside_image, overlap
from solver.framework.results import write_columns, write_json

ROOT = Path(__file__).resolve().parents[1]
PNG = b"\x89PNG\r\n\x1a\n"
GIF = b"GIF89a"

#: A cheap run of every case that has pictures.
CHEAP = {
    "steady_coiling": ["--cells", "20", "--no-compare-contact"],
    "uc_curve": ["--cells", "20", "--points", "4"],
    "dragged_thread": ["--cells", "20"],
    "dragged_sweep": ["--cells", "20", "--V-max-over-Uc", "2", "--V-min-over-Uc", "1.2", "--profiles-at", "1.5",
                      "--meanders-at="],
    "meander_onset": ["--cells", "20", "--scan-points", "4", "--no-time-check"],
    "onset_map": ["--cells", "20", "--H-min", "0.8", "--points", "1", "--scan-points", "4"],
    "gm_orbit": ["--v", "0.6"],
    "gm_sweep": ["--points", "11"],
    "gm_bifurcation": ["--depth", "0"],
    "belt": ["--V-over-Uc", "0.3", "--periods", "1.5", "--cells", "20"],
}
#: A segfaulting render child (what VTK does on a machine without off-screen OpenGL).
SEGFAULT = f"{sys.executable} -c 'import os, signal; os.kill(os.getpid(), signal.SIGSEGV)'"


def _env(**extra):
    return dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(ROOT), **extra)


def _run(module, *args, env=None, timeout=600):
    return subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, capture_output=True, text=True,
                          env=env or _env(), timeout=timeout)


def _pictures(case):
    spec = CASES[case]
    return [p for p, _ in spec.plots] + list(spec.renders)


def _is_png(path: Path) -> bool:
    return path.is_file() and path.read_bytes()[:8] == PNG and path.stat().st_size > 2000


def _is_picture(path: Path) -> bool:
    if path.suffix == ".gif":
        return path.is_file() and path.read_bytes()[:6] == GIF and path.stat().st_size > 2000
    return _is_png(path)


@pytest.fixture(scope="module")
def unplotted(tmp_path_factory):
    """One --no-plots folder of every case (written once for the module)."""
    base = tmp_path_factory.mktemp("cases")
    out = {}
    for case, args in CHEAP.items():
        p = _run("solver.case", case, *args, "--no-plots", "--no-progress", "--out", str(base / case))
        assert p.returncode == 0, (case, p.stderr)
        out[case] = base / case
    return out


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(CHEAP))
def test_replot_every_case(unplotted, case, tmp_path):
    """`python -m postprocess FOLDER` draws every picture of a --no-plots folder from its files alone."""
    folder = tmp_path / case
    subprocess.run(["cp", "-r", str(unplotted[case]), str(folder)], check=True)
    before = json.loads((folder / "summary.json").read_text())
    assert before["case"] == case and before["pictures"] == [] and not list(folder.glob("*.png"))
    assert not list(folder.glob("*.gif"))
    p = _run("postprocess", str(folder))
    assert p.returncode == 0, p.stderr
    after = json.loads((folder / "summary.json").read_text())
    # dragged_thread's a(z) picture needs the steady-coiling reference, which the default run solves;
    # belt's a(z) needs a periodic run (the time average), which 1.5 coiling periods are not
    expected = [p for p in _pictures(case)
                if not (case == "belt" and p == "radius_profile.png" and not (folder / "radius_profile.csv").exists())]
    assert after["pictures"] == expected and after["warnings"] == []
    for png in expected:
        assert _is_picture(folder / png), png
    if "files" in before:
        assert after["files"] == before["files"] + expected
    # the results themselves are untouched (only the picture bookkeeping changed)
    keep = {k: v for k, v in after.items() if k not in ("pictures", "warnings", "files")}
    assert keep == {k: v for k, v in before.items() if k not in ("pictures", "warnings", "files")}
    # a second re-plot replaces the pictures and does not repeat them in the lists
    p = _run("postprocess", str(folder))
    again = json.loads((folder / "summary.json").read_text())
    assert p.returncode == 0 and again["pictures"] == expected and again.get("files") == after.get("files")


def test_identify_without_marker(tmp_path):
    """A folder written before the case marker existed is recognised by its files."""
    folder = tmp_path / "old"
    folder.mkdir()
    write_json(folder / "summary.json", {"U_c": 0.05, "kappa_contact": 29.0})
    write_columns(folder / "profile.csv", {"s": [0.0, 1.0], "z": [1.0, 0.0]})
    assert identify(folder)[0] == "steady_coiling"
    write_json(folder / "summary.json", {"U_c": 0.05, "contact_x": 1.4})
    assert identify(folder)[0] == "dragged_thread"


@pytest.mark.parametrize("content", [None, "{not json", json.dumps({"answer": 42})])
def test_unknown_folder(tmp_path, content):
    """A folder no known case wrote: a one-line error and exit status 2, nothing written."""
    folder = tmp_path / "f"
    folder.mkdir()
    if content is not None:
        (folder / "summary.json").write_text(content)
    p = _run("postprocess", str(folder))
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "error" in lines[0] and "Traceback" not in p.stderr
    assert sorted(f.name for f in folder.iterdir()) == ([] if content is None else ["summary.json"])
    with pytest.raises(UnknownFolder):
        plot_folder(folder)


def test_missing_folder_and_list():
    p = _run("postprocess", "/nonexistent/results")
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
    p = _run("postprocess", "--list")
    assert p.returncode == 0
    for case in CHEAP:
        assert case in p.stdout


def test_render_crash_keeps_the_results(tmp_path):
    """A render child that segfaults: the whole folder is written, exit 0, the warning is in summary.json."""
    out = tmp_path / "sc"
    p = _run("solver.case", "steady_coiling", *CHEAP["steady_coiling"], "--no-progress", "--out", str(out),
             env=_env(THREADS_RENDER_COMMAND=SEGFAULT))
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["converged"] and s["U_c"] > 0
    for f in ("params.json", "profile.csv", "thread.vtu", "thread.xdmf"):
        assert (out / f).stat().st_size > 0, f
    assert _is_png(out / "radius_profile.png")              # matplotlib is not affected
    assert not (out / "thread.png").exists() and not (out / "coil.png").exists()
    assert s["pictures"] == ["radius_profile.png"]
    assert "thread.png" not in s["files"] and "radius_profile.png" in s["files"]
    assert len(s["warnings"]) == 2
    for w, png in zip(s["warnings"], ("thread.png", "coil.png")):
        assert w.startswith(f"{png} not rendered: the renderer was killed by SIGSEGV"), w
        assert w in p.stderr
    assert not list(tmp_path.glob(".sc.*"))                  # no partial folder left behind
    # the same folder, re-plotted where the renderer works, loses the warnings
    p = _run("postprocess", str(out))
    s = json.loads((out / "summary.json").read_text())
    assert p.returncode == 0 and s["warnings"] == [] and _is_png(out / "coil.png")
    # and re-plotted where it does not, reports them with exit status 1
    p = _run("postprocess", str(out), env=_env(THREADS_RENDER_COMMAND=SEGFAULT))
    assert p.returncode == 1 and "thread.png not rendered" in p.stderr


def test_render_no_vtk_noise(tmp_path):
    """A normal run draws its 3D pictures without passing on VTK's headless X-server warning."""
    out = tmp_path / "sc"
    p = _run("solver.case", "steady_coiling", *CHEAP["steady_coiling"], "--no-progress", "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert "X server" not in p.stderr and "\x1b[" not in p.stderr, p.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["warnings"] == [] and _is_png(out / "thread.png") and _is_png(out / "coil.png")


def test_render_child_failures(tmp_path, monkeypatch):
    """Each way a child can fail becomes one warning per missing picture, with its reason."""
    folder = tmp_path / "f"
    folder.mkdir()
    cases = {
        "import sys; sys.stderr.write('ModuleNotFoundError: No module named pyvista'); sys.exit(1)":
            "exited with status 1: ModuleNotFoundError: No module named pyvista",
        "import time; time.sleep(30)": "took more than 2 s",
        "print('rendered thread.png')": "the renderer did not report it",
    }
    for code, reason in cases.items():
        monkeypatch.setenv("THREADS_RENDER_COMMAND", f"{sys.executable} -c \"{code}\"")
        drawn, warnings = render_in_child(folder, "steady_coiling", ["thread.png", "coil.png"], timeout=2)
        if "did not report" in reason:
            assert drawn == ["thread.png"] and warnings == [f"coil.png not rendered: {reason}"]
        else:
            assert drawn == [] and len(warnings) == 2 and all(reason in w for w in warnings), warnings
    monkeypatch.setenv("THREADS_RENDER_COMMAND", "/nonexistent/renderer")
    drawn, warnings = render_in_child(folder, "steady_coiling", ["thread.png"])
    assert drawn == [] and "could not start" in warnings[0]


def test_reason_filters_vtk_noise():
    """The reason keeps VTK's real complaint and drops the X-server line and the colour codes."""
    err = ("\x1b[0m\x1b[33m2026-01-01 10:00:00.000 (   0.5s) [    7F00]vtkXOpenGLRenderWindow.:1452  WARN| "
           "bad X server connection. DISPLAY=\x1b[0m\n"
           "\x1b[0m\x1b[33m2026-01-01 10:00:01.000 (   1.0s) [    7F00]vtkOSOpenGLRenderWindow:150   WARN| "
           "libOSMesa not found.\x1b[0m\n")
    r = _reason(-11, err)
    assert r == "the renderer was killed by SIGSEGV: libOSMesa not found."
    assert _reason(-11, "") == "the renderer was killed by SIGSEGV"


def test_track_modes_keeps_crossing_modes_apart():
    """Two modes that swap the lead (as at the meander onset) are two curves, each continuous."""
    V = np.linspace(0.9, 1.1, 11)
    slow = -0.27 + 0.48j + 0 * V                          # a damped low-frequency mode
    meander = (-10 * (V - 0.98)) + 1j * (1.40 + 1.5 * (V - 0.98))   # crosses Re = 0 at V = 0.98
    sets = [[a, b] for a, b in zip(slow, meander)]
    modes = track_modes(V, sets)
    assert len(modes) == 2
    got = sorted(modes, key=lambda m: m[1].imag.mean())
    assert np.allclose(got[0][1], slow) and np.allclose(got[1][1], meander)
    # with only the leading value per speed (older folders) the jump from one mode to the other splits the curve
    lead = [[s if s.real > m.real else m] for s, m in zip(slow, meander)]
    assert len(track_modes(V, lead)) == 2


def test_heel_window():
    """A heel bend is framed at true scale; a tangential catenary's boundary layer is stretched (and says so)."""
    t = np.linspace(0, np.pi / 2, 200)
    # a vertical drop ending in a quarter-circle heel of radius 0.05 that lands tangentially at x = 0.05
    x = np.r_[np.zeros(200), 0.05 - 0.05 * np.cos(t)]
    z = np.r_[np.linspace(1.0, 0.05, 200), 0.05 - 0.05 * np.sin(t)]
    s = np.r_[0.0, np.cumsum(np.hypot(np.diff(x), np.diff(z)))]
    kap = np.r_[np.zeros(200), 20.0 * np.sin(2 * t) + 0.1]  # peaked inside the heel
    lo, hi, top, stretch = heel_window({"s": s, "x": x, "z": z, "curvature": kap})
    assert stretch == 1 and lo < 0.0 and hi > 0.05 and 0.05 < top < 0.2
    # a shallow exponential catenary: curvature decreasing to the contact
    xs = np.linspace(0, 1.5, 400)
    zc = 0.8 * np.exp(-4 * xs) - 0.8 * np.exp(-6.0)
    sc = np.r_[0.0, np.cumsum(np.hypot(np.diff(xs), np.diff(zc)))]
    kc = np.abs(np.gradient(np.gradient(zc, xs), xs)) * np.minimum(1.0, 20 * (1.5 - xs))
    lo, hi, top, stretch = heel_window({"s": sc, "x": xs, "z": zc, "curvature": kc})
    assert stretch > 1 and hi > 1.5 > lo > 1.0 and top < 0.01


def test_belt_contract(tmp_path):
    """The pictures of the time-dependent belt case, from the files its contract names."""
    folder = tmp_path / "belt"
    folder.mkdir()
    t = np.linspace(0, 40, 400)
    s = np.linspace(0, 1.0, 60)
    write_columns(folder / "snapshot.csv", {"s": s, "x": 0.03 * s ** 3, "y": 0.02 * s ** 2, "z": 0.8 * (1 - s),
                                            "a": 0.03 - 0.02 * s, "U": 0.003 + 0.05 * s})
    write_columns(folder / "trace.csv", {"t": t, "x": 0.02 * (40 - t), "y": 0.04 * np.sin(1.4 * t)})
    write_columns(folder / "contact.csv", {"t": t, "x": 0.03 * np.cos(1.4 * t), "y": 0.04 * np.sin(1.4 * t)})
    z = np.linspace(0, 0.8, 50)
    write_columns(folder / "radius_profile.csv", {"z": z, "a_mean": 0.01 + 0.02 * z / 0.8,
                                                  "a_steady_coiling": 0.0101 + 0.02 * z / 0.8})
    summary = {"V": 0.02, "U_c": 0.0525, "params": {"H": 0.8, "a0": 0.03, "U0": 0.003}}
    s = plot_folder(folder, "belt", summary)
    # without thread.xdmf (an older folder) there is no animation, and that is not a failure
    assert s["pictures"] == ["trace.png", "orbit.png", "radius_profile.png", "snapshot.png"], s["warnings"]
    assert s["warnings"] == [] and not (folder / "laying.gif").exists()
    for png in s["pictures"]:
        assert _is_png(folder / png), png
    assert json.loads((folder / "summary.json").read_text())["case"] == "belt"


def _belt_folder(folder: Path) -> dict:
    """A synthetic belt folder with the files of the contract: a thread coiling over a belt moving at V.

    thread.xdmf + thread.h5 are written the way the belt case writes them (meshio's time series,
    the reference line (s, 0, 0) moved by ``displacement``), at 20 snapshots per coiling period.
    """
    import meshio

    folder.mkdir()
    H, R, W, V, n = 0.8, 0.06, 1.5, 0.03, 41
    T_c = 2 * np.pi / W
    s = np.linspace(0, 1, n)
    ref = np.column_stack([s, 0 * s, 0 * s])

    def thread(t):
        r = R * s ** 4
        return np.column_stack([r * np.cos(W * t), r * np.sin(W * t), H * (1 - s)])
    t = np.linspace(0, 4 * T_c, 401)
    cx, cy = R * np.cos(W * t), R * np.sin(W * t)
    write_columns(folder / "contact.csv", {"t": t, "x": cx, "y": cy})
    write_columns(folder / "trace.csv", {"t_laid": t, "x": cx - V * t, "y": cy, "a": 0.01 + 0 * t, "event": 0 * t})
    end = thread(t[-1])
    write_columns(folder / "snapshot.csv", {"s": s, "x": end[:, 0], "y": end[:, 1], "z": end[:, 2],
                                            "a": 0.03 - 0.02 * s, "U": 0.003 + 0.05 * s})
    cells = [("line", np.column_stack([np.arange(n - 1), np.arange(1, n)]))]
    with contextlib.chdir(folder), meshio.xdmf.TimeSeriesWriter("thread.xdmf") as w:
        w.write_points_cells(ref, cells)
        for ts in np.arange(0, t[-1] + 1e-9, T_c / 20):
            pos = thread(ts)
            w.write_data(float(ts), point_data={"position": pos, "displacement": pos - ref, "a": 0.03 - 0.02 * s,
                                                "U": 0.003 + 0.05 * s, "s": s})
    return {"V": V, "U_c": 0.05, "T_c": T_c, "period": T_c, "periodic": True, "pattern": "translated_coiling",
            "simulated_time": float(t[-1]), "belt_travel": float(V * t[-1]), "R_c": R,
            "params": {"H": H, "a0": 0.03, "U0": 0.003}}


def test_belt_laying_gif(tmp_path):
    """laying.gif: skipped by --no-plots (draw=False), drawn from the folder's files, several distinct frames."""
    from PIL import Image, ImageChops

    folder = tmp_path / "belt"
    summary = _belt_folder(folder)
    s = plot_folder(folder, "belt", {**summary, "files": ["summary.json"]}, draw=False)
    assert s["pictures"] == [] and not list(folder.glob("*.gif")) and s["files"] == ["summary.json"]
    assert "laying.gif" in CASES["belt"].renders                     # drawn by `python -m postprocess`
    drawn, warnings = render_in_child(folder, "belt", ["laying.gif"])
    gif = folder / "laying.gif"
    assert drawn == ["laying.gif"] and warnings == [] and _is_picture(gif) and gif.stat().st_size < 2e6
    with Image.open(gif) as im:
        # one pattern period (T_c) is shorter than 3 T_c: three periods, 20 snapshots each, thinned to <= 48
        assert 30 <= im.n_frames <= 48 and im.info.get("loop") == 0
        box = (0, 60, im.width, im.height - 60)              # the picture, not its title (the time) nor caption
        first = im.convert("RGB").crop(box)
        im.seek(im.n_frames // 2)
        middle = im.convert("RGB").crop(box)
        assert ImageChops.difference(first, middle).getbbox() is not None     # the thread moves


@pytest.mark.slow
def test_belt_run_replot_draws_the_animation(tmp_path):
    """A real belt run: --no-plots writes no animation; `python -m postprocess` draws it from the files."""
    from PIL import Image, ImageChops

    out = tmp_path / "belt"
    p = _run("solver.case", "belt", *CHEAP["belt"], "--no-plots", "--no-progress", "--out", str(out))
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    assert not (out / "laying.gif").exists() and "laying.gif" not in s["files"] and s["pictures"] == []
    assert "laying.gif" in _pictures("belt")
    p = _run("postprocess", str(out))
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    gif = out / "laying.gif"
    assert "laying.gif" in s["pictures"] and "laying.gif" in s["files"] and s["warnings"] == []
    assert _is_picture(gif) and gif.stat().st_size < 2e6
    with Image.open(gif) as im:
        assert im.n_frames >= 10 and im.info.get("loop") == 0
        box = (0, 60, im.width, im.height - 60)              # the picture, not its title (the time) nor caption
        first = im.convert("RGB").crop(box)
        im.seek(im.n_frames // 2)
        middle = im.convert("RGB").crop(box)
        assert ImageChops.difference(first, middle).getbbox() is not None     # the thread moves
    # the snapshot beside it is the seed's view: a wide picture (the whole thread and a close-up)
    with Image.open(out / "snapshot.png") as im:
        assert im.width > 1.5 * im.height


def _scene(thread, laid=None, **kw):
    n = len(thread)
    return Scene("t", np.asarray(thread, float), np.full(n, 0.01), np.linspace(0.01, 0.1, n), laid=laid,
                 laid_radius=0.01, **kw)


@pytest.mark.parametrize("view, region", [
    ("oblique", [-0.05, 0.05, -0.05, 0.05, 0.0, 0.8]),        # a tall thin coil
    ("belt", [-0.15, 1.8, -0.2, 0.2, 0.0, 1.06]),             # the belt's whole view
    ("closeup", [-0.09, 0.45, -0.14, 0.14, 0.0, 0.38]),       # its close-up
    ("side", [-0.3, 2.2, -0.05, 0.05, 0.0, 0.85]),            # a catenary seen from the side
])
def test_panel_fills_its_frame_and_labels_never_overlap(view, region):
    """A panel at true aspect fills its frame; its axis labels are inside it, apart, 2 to 6 per axis."""
    s = np.linspace(0, 1, 50)
    sc = _scene(np.column_stack([0.02 * s, 0 * s, region[5] * (1 - s)]))
    p = plan_panel(sc, region, view)
    W, H = p.size
    q = p.cam.pixels(corners(p.box), p.size)
    fill = max(np.ptp(q[:, 0]) / W, np.ptp(q[:, 1]) / H)
    assert 0.6 < fill <= 1.0 and q.min() >= 0 and q[:, 0].max() <= W and q[:, 1].max() <= H
    labs = p.axes.labels
    assert all(inside_image(lab, p.size) for lab in labs)
    for i, a in enumerate(labs):
        for b in labs[i + 1:]:
            assert not overlap(a.bbox(), b.bbox()), (a.text, b.text)
    ticks = [lab for lab in labs if "[" not in lab.text]
    titles = [lab for lab in labs if "[" in lab.text]
    assert titles and 2 * len(titles) <= len(ticks) <= 6 * len(titles)
    assert any(t.text.startswith("z ") for t in titles)                   # the height is always labelled
    # the same scale on the three axes: the panel's shape follows the region's, not a fixed frame
    assert (W > H) == (view in ("belt", "side")) or view == "closeup"


def test_clip_polyline_cuts_at_the_sides():
    box = [0, 1, 0, 1, -1, 1]
    runs = clip_polyline([[-1, 0.5, 0], [0.5, 0.5, 0], [0.6, 0.6, 0], [2, 0.6, 0], [3, 3, 0], [0.5, 0.2, 0]], box)
    assert len(runs) == 2
    assert np.allclose(runs[0][[0, -1]], [[0, 0.5, 0], [1, 0.6, 0]]) and len(runs[0]) == 4
    assert np.allclose(runs[1], [[1, 0.76, 0], [0.5, 0.2, 0]])
    assert clip_polyline([[-1, -1, 0], [-2, 3, 0]], box) == []


def test_belt_travel_and_frames():
    """The belt's travel is read back from the records (a ramped belt, not V t); frames span whole periods."""
    t = np.linspace(0, 20, 201)
    travel = 0.1 * t ** 2 / (1 + t)                        # any increasing travel
    contact = {"t": t, "x": 0.05 * np.sin(t)}
    trace = {"t_laid": t, "x": contact["x"] - travel, "y": 0 * t, "event": np.zeros_like(t)}
    move = belt_travel(trace, contact, V=0.1)
    assert np.allclose(move(np.array([0.0, 7.3, 20.0])), 0.1 * np.array([0.0, 7.3, 20.0]) ** 2 / (1 + np.array(
        [0.0, 7.3, 20.0])), atol=1e-3)
    assert np.isclose(move(21.0), move(20.0) + 0.1)        # beyond the records, at V
    # one pattern period of 3 coiling periods is enough; a pattern of 1.2 T_c needs three periods for 3 T_c
    assert np.isclose(animation_span(4.0, 12.0, 100.0), 12.0) and np.isclose(animation_span(4.0, 4.8, 100.0), 14.4)
    assert animation_span(4.0, None, 100.0) == 16.0 and animation_span(4.0, 12.0, 5.0) == 5.0
    times = np.arange(0, 50.0, 0.2)
    k = frame_steps(times, 12.0, most=48)
    assert k[-1] == len(times) - 1 and len(k) <= 48 and times[k[0]] > times[-1] - 12.0
