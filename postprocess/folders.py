"""The postprocess contract: every picture of a case is made from its results folder.

A case writes its CSV files (and params.json), then hands its summary to
:func:`plot_folder` with its name: ``summary = plot_folder(out, "steady_coiling", summary,
draw=p.plots)``. That writes ``summary.json`` with the name (``"case"``), draws the case's
pictures from the folder's files (matplotlib in this process; the pyvista renders in a
child process, see :mod:`postprocess.render`), and records what it drew (``"pictures"``,
and appended to ``"files"`` when the summary lists its files) and any picture that could
not be made (``"warnings"``: ``"<png> not rendered: <reason>"``). A picture that fails
never fails the run. Later, ``python -m postprocess FOLDER`` redraws the same pictures
from the same files.

:data:`CASES` lists, per case, the files that identify a folder written before the
``"case"`` marker existed, its matplotlib pictures and its 3D pictures.
"""
from __future__ import annotations

import importlib
import logging
from dataclasses import dataclass
from pathlib import Path

from postprocess.figures import summary as read_summary
from solver.framework.results import write_json

log = logging.getLogger(__name__)


class UnknownFolder(ValueError):
    """The folder is not a results folder of a case that has pictures."""


@dataclass(frozen=True)
class CasePictures:
    """The pictures of one case and the files they are made from.

    Attributes:
        signature: files (and ``summary.json`` keys, as ``"summary:KEY"``) that together
            identify an unmarked folder of this case.
        plots: (png name, "module:function" in :mod:`postprocess`) of the matplotlib
            pictures; the function takes the folder and returns the path written, or
            None when the folder lacks the optional input of that picture.
        renders: names of the 3D pictures (:data:`postprocess.scenes.BUILDERS`): PNG images and
            GIF animations (belt's ``laying.gif``), drawn in a child process.
    """

    signature: tuple[str, ...]
    plots: tuple[tuple[str, str], ...] = ()
    renders: tuple[str, ...] = ()


CASES: dict[str, CasePictures] = {
    "steady_coiling": CasePictures(("profile.csv", "summary:kappa_contact"),
                                   (("radius_profile.png", "rod_plots:plot_radius_profile"),),
                                   ("thread.png", "coil.png")),
    "uc_curve": CasePictures(("uc_curve.csv",), (("uc_curve.png", "rod_plots:plot_uc_curve"),)),
    "dragged_thread": CasePictures(("profile.csv", "summary:contact_x"),
                                   (("shape.png", "dragged_plots:plot_shape"),
                                    ("radius_profile.png", "dragged_plots:plot_dragged_radius")),
                                   ("thread.png",)),
    "dragged_sweep": CasePictures(("branch.csv", "profiles/steady_coiling.csv"),
                                  (("branch.png", "dragged_plots:plot_branch"),
                                   ("radius_profiles.png", "dragged_plots:plot_radius_profiles"))),
    "meander_onset": CasePictures(("scan.csv", "spectrum.csv", "mode.csv"),
                                  (("growth.png", "dragged_plots:plot_growth"),
                                   ("spectrum.png", "dragged_plots:plot_spectrum"),
                                   ("mode.png", "dragged_plots:plot_mode"))),
    "onset_map": CasePictures(("onset_map.csv",), (("onset_map.png", "dragged_plots:plot_onset_map"),)),
    "gm_orbit": CasePictures(("trace.csv", "summary:pattern"), (("orbit.png", "gm_plots:plot_orbit"),)),
    "gm_sweep": CasePictures(("sweep_up.csv", "intervals.json"), (("hysteresis.png", "gm_plots:plot_sweep"),)),
    "gm_bifurcation": CasePictures(("branches.csv", "bifurcations.json"),
                                   (("bifurcation_diagram.png", "gm_plots:plot_diagram"),)),
    "stitch": CasePictures(("speeds.csv", "summary:coexisting_patterns"),
                           (("stitch.png", "stitch_plots:plot_trace"), ("speeds.png", "stitch_plots:plot_speeds"))),
    "stitch_map": CasePictures(("stitch_map.csv", "coil.csv"), (("stitch_map.png", "stitch_plots:plot_map"),)),
    "kappa_fit": CasePictures(("samples.csv", "kappa_table.csv"),
                              (("collapse.png", "kappa_plots:plot_collapse"),
                               ("samples_plane.png", "kappa_plots:plot_samples"))),
    "gm_check": CasePictures(("thresholds.csv", "summary:sources"), (("gm_check.png", "kappa_plots:plot_check"),)),
    "belt": CasePictures(("snapshot.csv", "trace.csv", "contact.csv"),
                         (("trace.png", "belt_plots:plot_trace"), ("orbit.png", "belt_plots:plot_contact_orbit"),
                          ("radius_profile.png", "belt_plots:plot_mean_radius")),
                         ("snapshot.png", "laying.gif")),
    "belt_ramp": CasePictures(("ramp.csv", "gm_intervals.json"),
                              (("hysteresis.png", "belt_plots:plot_ramp"),
                               ("radius_collapse.png", "belt_plots:plot_radius_collapse"))),
    "phase_diagram": CasePictures(("phase_diagram.csv", "boundaries.json"),
                                  (("phase_diagram_V.png", "phase_plots:plot_phase_V"),
                                   ("phase_diagram_V_over_Uc.png", "phase_plots:plot_phase_scaled"))),
    "path": CasePictures(("trace.csv", "path.csv", "summary:corners"),
                         (("path.png", "path_plots:plot_path"), ("path.svg", "path_plots:plot_path_svg"),
                          ("laying.gif", "path_plots:plot_animation")),
                         ("laying3d.gif",)),
}


def _matches(folder: Path, summ: dict, signature) -> bool:
    return all(k[len("summary:"):] in summ if k.startswith("summary:") else (folder / k).exists()
               for k in signature)


def identify(folder: Path, case: str | None = None) -> tuple[str, dict]:
    """The case that wrote ``folder``, and its summary.

    ``case`` if given, else the ``"case"`` marker of ``summary.json``; a folder without
    one is matched against the cases' signature files (the longest signature wins).

    Raises:
        UnknownFolder: no summary.json, or no known case matches.
    """
    folder = Path(folder)
    if not (folder / "summary.json").is_file():
        raise UnknownFolder(f"{folder}: not a results folder (no summary.json)")
    try:
        summ = read_summary(folder)
    except ValueError as e:
        raise UnknownFolder(f"{folder}: summary.json is not valid JSON ({e})") from None
    case = case or summ.get("case")
    if case is None:
        hits = sorted((c for c, p in CASES.items() if _matches(folder, summ, p.signature)),
                      key=lambda c: -len(CASES[c].signature))
        case = hits[0] if hits else None
    if case not in CASES:
        what = f"case {case!r} has no pictures" if case else "no known case wrote it"
        raise UnknownFolder(f"{folder}: {what} (known cases: {', '.join(sorted(CASES))})")
    return case, summ


def _picture_warning(w: str, names) -> bool:
    return any(w.startswith(f"{n} not ") for n in names)


def finish_case(folder: Path, case: str, params: dict, summary: dict, *, draw: bool = True, text=None) -> dict:
    """A case's last writes: ``params.json``, then :func:`plot_folder`; prints ``text(summary)`` if given.

    Returns the summary as :func:`plot_folder` wrote it.
    """
    write_json(Path(folder) / "params.json", params)
    summary = plot_folder(folder, case, summary, draw=draw)
    if text is not None:
        print(text(summary))
    return summary


def plot_folder(folder: Path, case: str | None = None, summary: dict | None = None, *, draw: bool = True) -> dict:
    """Write a case's summary.json, draw its pictures from the folder, and record them.

    Args:
        folder: the results folder (for a running case, the folder it is writing).
        case: the case that wrote it; None: from the folder (see :func:`identify`).
        summary: the case's summary, written to ``summary.json`` (with ``"case"``) before
            the pictures are drawn from the folder; None: the folder's summary.json is used.
        draw: False writes only the summary and its case marker (a ``--no-plots`` run), so
            that the folder can be drawn later with ``python -m postprocess FOLDER``.

    Returns:
        The summary as written, with ``case``, ``pictures`` (drawn now), ``warnings`` (the
        earlier warnings about other things, then one per picture not made) and ``files``
        (the pictures appended) when the summary lists its files.

    Raises:
        UnknownFolder: as :func:`identify`.
    """
    folder = Path(folder)
    if summary is not None:
        if case not in CASES:
            raise UnknownFolder(f"case {case!r} has no pictures (known cases: {', '.join(sorted(CASES))})")
        summ = {**summary, "case": case}
        write_json(folder / "summary.json", summ)
    else:
        case, summ = identify(folder, case)
    spec = CASES[case]
    drawn, warnings = [], []
    if draw:
        for png, target in spec.plots:
            mod, fn = target.split(":")
            try:
                if getattr(importlib.import_module(f"postprocess.{mod}"), fn)(folder) is not None:
                    drawn.append(png)
            except Exception as e:   # a picture must never cost the results: report it instead
                warnings.append(f"{png} not drawn: {type(e).__name__}: {e}")
        from postprocess.render import render_in_child
        done, failed = render_in_child(folder, case, list(spec.renders))
        drawn += done
        warnings += failed
    names = [p for p, _ in spec.plots] + list(spec.renders)
    summ.update(case=case, pictures=drawn,
                warnings=[w for w in summ.get("warnings", []) if not _picture_warning(w, names)] + warnings)
    if isinstance(summ.get("files"), list):
        summ["files"] = summ["files"] + [p for p in drawn if p not in summ["files"]]
    write_json(folder / "summary.json", summ)
    for w in warnings:
        log.warning("warning: %s", w)
    return summ
