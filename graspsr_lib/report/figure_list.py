"""Every figure of the thesis, and where the report has it: drawn by a notebook, drawn by ``graspsr report``
from the project's own objects, or not regenerated, with the reason.

Which figures the notebooks drew is read from their manifests (``thesis_ref``); which ``graspsr report``
drew is read from ``<profile>/figures/manifest.json`` (:mod:`graspsr_lib.report.thesis_figures`). Only the
reasons a figure is not regenerated are written here.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from graspsr_lib.report.results import NotebookResults

FIGURES_FOLDER = "figures"
FIGURES_ANCHOR = "figures"


@dataclass(frozen=True)
class ThesisFigure:
    """One figure of the thesis: its reference, what it shows, and why it is not regenerated (if so)."""

    ref: str
    shows: str
    not_regenerated: str = ""


#: Every figure of the thesis in its order. ``not_regenerated`` is set only for photographs of the real
#: set-up and for figures the project has no object to draw from.
THESIS_FIGURES: tuple[ThesisFigure, ...] = (
    ThesisFigure("Fig 1.1", "camera-robot configurations (eye-in-hand, two stand-alone)",
                 "an illustration of configurations from the literature; the project builds only the "
                 "stand-alone camera of the thesis's set-up (drawn in Fig 2.4)"),
    ThesisFigure("Fig 1.2", "left: multigrasp detection; right: the real robot picking up a toothbrush"),
    ThesisFigure("Fig 1.3", "NTIRE 2018 inputs (x8 bicubic, mild x4, difficult x4) and the HR image"),
    ThesisFigure("Fig 1.4", "module-based approach for Track 1 and Tracks 2, 3"),
    ThesisFigure("Fig 2.1", "the multibox approach: S x S grid, one regression per cell"),
    ThesisFigure("Fig 2.2", "the 5D grasp representation and an anchor box of a grid cell"),
    ThesisFigure("Fig 2.3", "the FCNN architecture based on Darknet-19"),
    ThesisFigure("Fig 2.4", "the learning-based vision-robot calibration set-up"),
    ThesisFigure("Fig 2.5", "calibration error against the number of samples"),
    ThesisFigure("Fig 2.6", "images of the Cornell grasp detection dataset"),
    ThesisFigure("Fig 2.7", "the six novel objects of the robot trials"),
    ThesisFigure("Fig 2.8", "one detection by each setting of Table 2.1"),
    ThesisFigure("Fig 2.9", "the candy trial and the multigrasp detections of the four methods"),
    ThesisFigure("Fig 3.1", "the EMBSR chains: 9 modules, 5 long trainings, 4 recycled"),
    ThesisFigure("Fig 3.2", "EDSR-PP: EDSR with a pyramid-pooling upsampler"),
    ThesisFigure("Fig 3.3", "DnResNet: DnCNN with residual blocks"),
    ThesisFigure("Fig 3.4", "residual blocks of SRResNet, EDSR and DnResNet"),
    ThesisFigure("Fig 3.5", "Track 1 results"),
    ThesisFigure("Fig 3.6", "Track 2 results"),
    ThesisFigure("Fig 3.7", "Track 3 results"),
)


def report_figures(profile_dir: Path) -> list[dict[str, str]]:
    """The entries of ``<profile_dir>/figures/manifest.json`` (``ref``, ``name``, ``file``, ``caption``), or []."""
    path = Path(profile_dir) / FIGURES_FOLDER / "manifest.json"
    if not path.is_file():
        return []
    try:
        return list(json.loads(path.read_text())["figures"])
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: expected {{\"figures\": [...]}} as graspsr report writes it ({exc})") from None


def figure_status(profile_dir: Path, results: dict[str, NotebookResults]) -> list[tuple[ThesisFigure, str]]:
    """``(figure, where)`` for every figure of the thesis, ``where`` as Markdown: the outputs that draw it,
    or why it is not regenerated."""
    drawn_by_notebooks: dict[str, list[str]] = {}
    for notebook in results.values():
        for entry in notebook.manifest.get("outputs", []):
            if entry.get("kind") == "figure" and entry.get("thesis_ref") and not entry.get("not_run"):
                drawn_by_notebooks.setdefault(entry["thesis_ref"], []).append(
                    f"[{entry['name']}]({notebook.notebook}/{entry['name']}.png)")
    drawn_by_report: dict[str, list[str]] = {}
    failed: dict[str, str] = {}
    for entry in report_figures(profile_dir):
        if entry.get("error"):
            failed[entry["ref"]] = f"drawing `{entry['name']}` failed: {entry['error']}"
            continue
        drawn_by_report.setdefault(entry["ref"], []).append(
            f"[{entry['name']}]({FIGURES_FOLDER}/{entry['file']})")
    status = []
    for figure in THESIS_FIGURES:
        where = drawn_by_notebooks.get(figure.ref, []) + drawn_by_report.get(figure.ref, [])
        if where:
            text = "drawn: " + ", ".join(where)
            if figure.ref == "Fig 1.2" and not drawn_by_report.get(figure.ref):
                text += "; the right half (the robot's side view) is not drawn in this build"
        elif figure.not_regenerated:
            text = "not regenerated: " + figure.not_regenerated
        elif figure.ref in failed:
            text = "**not drawn in this build**: " + failed[figure.ref]
        else:
            text = "**not drawn in this build**"
        status.append((figure, text))
    return status


def figures_section(profile_dir: Path, results: dict[str, NotebookResults]) -> list[str]:
    """``## Figures of the thesis``: one line per figure, where it is or why not."""
    lines = [f'<a id="{FIGURES_ANCHOR}"></a>', "", "## Figures of the thesis", ""]
    for figure, where in figure_status(profile_dir, results):
        lines.append(f"- **{figure.ref}** ({figure.shows}): {where}")
    drawn = [entry for entry in report_figures(profile_dir) if not entry.get("error")]
    if drawn:
        lines += ["", "Drawn by `graspsr report` from the project's own objects:", ""]
        for entry in drawn:
            lines += [f"*{entry['caption']}*", "",  # the caption starts with the figure's number
                      f"![{entry['name']}]({FIGURES_FOLDER}/{entry['file']})", ""]
    return lines + [""]
