"""The thesis figures ``graspsr report`` draws from the project's own objects (not from results): the grid,
anchors and Darknet-19 detector (Figs 2.1-2.3), the PyBullet workspace (Figs 1.2 right, 2.4, 2.7), the
EMBSR chains and networks (Figs 1.4, 3.1-3.4).

Each figure is drawn for a profile whose notebooks of that chapter have results (Chapter II figures when
``03_cornell_grasp_detection``, ``02_calibration`` or ``06_robot_trials`` ran; Chapter III figures when
``04_div2k_sr`` or ``05_ntire2018_tracks`` ran). Drawings are cached in the model cache under a key of the
drawing code and its inputs (:mod:`graspsr_lib.common.cache`), so a rebuild redraws only after a change.
They land in ``<profile>/figures/`` with ``manifest.json`` (read by :mod:`graspsr_lib.report.figure_list`).
"""
from __future__ import annotations

import hashlib
import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

from graspsr_lib.common.atomic import atomic_write_bytes, atomic_write_text
from graspsr_lib.common.cache import Cache, make_key
from graspsr_lib.common.figures import render_figure
from graspsr_lib.report.figure_list import FIGURES_FOLDER
from graspsr_lib.report.results import NotebookResults

CACHE_KIND = "report_figures"
CHAPTER_2 = ("02_calibration", "03_cornell_grasp_detection", "06_robot_trials")
CHAPTER_3 = ("04_div2k_sr", "05_ntire2018_tracks")
#: The modules that draw (their code fingerprint keys the cached drawings).
DRAWING_MODULES = ("graspsr_lib.report.thesis_figures", "graspsr_lib.grasp.scheme_figures",
                   "graspsr_lib.robot.scene_figures", "graspsr_lib.sr.scheme_figures")


@dataclass(frozen=True)
class DrawnFigure:
    """One figure drawn here: thesis reference, file stem, caption, chapter notebooks, drawing function.

    ``draw`` takes the ``modules.csv`` path of the EMBSR modules (``None`` when not needed)."""

    ref: str
    name: str
    caption: str
    chapter: tuple[str, ...]
    draw: Callable[[Path | None], Figure]
    needs_modules: bool = False


def _grid(_: Path | None) -> Figure:
    from graspsr_lib.grasp.scheme_figures import grid_figure
    return grid_figure()


def _reparametrisation(_: Path | None) -> Figure:
    from graspsr_lib.grasp.scheme_figures import reparametrisation_figure
    return reparametrisation_figure()


def _darknet(_: Path | None) -> Figure:
    from graspsr_lib.grasp.scheme_figures import darknet_figure
    return darknet_figure()


def _workspace(_: Path | None) -> Figure:
    from graspsr_lib.robot.scene_figures import workspace_figure
    return workspace_figure()


def _objects(_: Path | None) -> Figure:
    from graspsr_lib.robot.scene_figures import novel_objects_figure
    return novel_objects_figure()


def _side_view(_: Path | None) -> Figure:
    from graspsr_lib.robot.scene_figures import side_view_figure
    return side_view_figure()


def _modules(path: Path | None) -> Any:
    import pandas as pd
    return pd.read_csv(path, dtype={"fingerprint": str, "parent": str})


def _chains(path: Path | None) -> Figure:
    from graspsr_lib.sr.scheme_figures import embsr_chains_figure
    return embsr_chains_figure(_modules(path))


def _modules_overview(path: Path | None) -> Figure:
    from graspsr_lib.sr.scheme_figures import embsr_chains_figure
    return embsr_chains_figure(_modules(path), simplified=True)


def _edsr_pp(_: Path | None) -> Figure:
    from graspsr_lib.sr.networks.edsr_pp import edsr_pp
    from graspsr_lib.sr.scheme_figures import network_figure, network_layers
    return network_figure("EDSR-PP x2 as edsr_pp() builds it (the thesis's size): EDSR with a pyramid-pooling "
                          "upsampler", network_layers(edsr_pp()), skip_note="global skip: body output + head output")


def _dnresnet(_: Path | None) -> Figure:
    from graspsr_lib.sr.networks.dnresnet import dnresnet
    from graspsr_lib.sr.scheme_figures import network_figure, network_layers
    return network_figure("DnResNet as dnresnet() builds it: residual blocks with batch normalisation",
                          network_layers(dnresnet()), skip_note="global skip: output = input + tail(...)")


def _blocks(_: Path | None) -> Figure:
    from graspsr_lib.sr.networks.common import ResBlock
    from graspsr_lib.sr.networks.dnresnet import dnresnet
    from graspsr_lib.sr.networks.edsr_pp import edsr_pp
    from graspsr_lib.sr.scheme_figures import residual_blocks_figure
    return residual_blocks_figure({"SRResNet (ResBlock with BN, no scaling)": ResBlock(64, batch_norm=True),
                                   "EDSR (edsr_pp().body[0])": edsr_pp().body[0],
                                   "DnResNet (dnresnet().body[0])": dnresnet().body[0]})


FIGURES: tuple[DrawnFigure, ...] = (
    DrawnFigure("Fig 1.2", "fig_1_2_right_side_view", "Fig 1.2 (right): the simulated arm at its grasp above the "
                "toothbrush, seen by a side camera placed for the figure (PyBullet, robot.scene_figures)",
                CHAPTER_2, _side_view),
    DrawnFigure("Fig 1.4", "fig_1_4_modules", "Fig 1.4: module-based approach, (a) the x8 chain of Track 1, (b) the "
                "chain of a degraded track, as sr.embsr.embsr_chain composes them from the modules 05 trained",
                CHAPTER_3, _modules_overview, needs_modules=True),
    DrawnFigure("Fig 2.1", "fig_2_1_grid", "Fig 2.1: the S x S grid of grasp.encoding at 360 px; one decoded grasp "
                "per cell from a constructed raw output (all zeros but the angle logits, and one cell's grasp "
                "probability), the most probable grasp in red", CHAPTER_2, _grid),
    DrawnFigure("Fig 2.2", "fig_2_2_reparametrisation", "Fig 2.2: the 5D grasp, and the thesis's 7 anchors with a box "
                "decoded by grasp.encoding.decode_boxes from constructed offsets t", CHAPTER_2, _reparametrisation),
    DrawnFigure("Fig 2.3", "fig_2_3_darknet19", "Fig 2.3: the Darknet-19 FCNN detector as grasp.detector."
                "build_detector builds it at full width, output shapes from one forward pass at 360x360",
                CHAPTER_2, _darknet),
    DrawnFigure("Fig 2.4", "fig_2_4_workspace", "Fig 2.4: the calibration set-up rendered: arm, table with the six "
                "objects, the D435 camera and its workspace, beside the camera's frame (PyBullet)", CHAPTER_2,
                _workspace),
    DrawnFigure("Fig 2.7", "fig_2_7_novel_objects", "Fig 2.7: the six novel objects of the trials as robot.objects "
                "builds them, rendered from above in the workspace (PyBullet)", CHAPTER_2, _objects),
    DrawnFigure("Fig 3.1", "fig_3_1_embsr_chains", "Fig 3.1: the EMBSR chains as sr.embsr.embsr_chain composes them "
                "from the modules 05 trained (modules.csv), coloured by role; green dashed: fine-tuned from",
                CHAPTER_3, _chains, needs_modules=True),
    DrawnFigure("Fig 3.2", "fig_3_2_edsr_pp", "Fig 3.2: EDSR-PP as sr.networks builds it, output shapes on a 24x24 "
                "input", CHAPTER_3, _edsr_pp),
    DrawnFigure("Fig 3.3", "fig_3_3_dnresnet", "Fig 3.3: DnResNet as sr.networks builds it, output shapes on a 24x24 "
                "input", CHAPTER_3, _dnresnet),
    DrawnFigure("Fig 3.4", "fig_3_4_residual_blocks", "Fig 3.4: residual blocks of SRResNet, EDSR and DnResNet as "
                "sr.networks.common.ResBlock builds them", CHAPTER_3, _blocks),
)


def _modules_file(results: dict[str, NotebookResults]) -> Path | None:
    for notebook in ("05_ntire2018_tracks", "04_div2k_sr"):
        if notebook in results and (results[notebook].folder / "modules.csv").is_file():
            return results[notebook].folder / "modules.csv"
    return None


def draw_thesis_figures(profile_dir: Path, results: dict[str, NotebookResults],
                        cache: Cache | None = None) -> list[dict[str, str]]:
    """Draw (or take from the cache) every figure of :data:`FIGURES` whose chapter ran, into
    ``<profile_dir>/figures/``; write its ``manifest.json`` and return its entries.

    A figure whose drawing fails is listed with ``error`` (the report says why it is missing).
    """
    cache = cache or Cache()
    folder = Path(profile_dir) / FIGURES_FOLDER
    modules = _modules_file(results)
    entries = []
    for figure in FIGURES:
        if not any(nb in results for nb in figure.chapter) or (figure.needs_modules and modules is None):
            continue
        files = {"modules.csv": hashlib.sha256(modules.read_bytes()).hexdigest()} if figure.needs_modules else {}
        key = make_key(f"{CACHE_KIND}/{figure.name}", entries=DRAWING_MODULES, config={"caption": figure.caption},
                       files=files)
        png = f"{figure.name}.png"

        def build(staged: Path, _work: Path, figure: DrawnFigure = figure, png: str = png) -> None:
            atomic_write_bytes(staged / png, render_figure(figure.draw(modules), "png"))
        entry = {"ref": figure.ref, "name": figure.name, "caption": figure.caption, "file": png,
                 "cache_key": key.short}
        try:
            cached, _ = cache.get_or_build(key, build)
        except Exception as exc:  # noqa: BLE001 - a failed drawing is reported, not fatal to the report
            entries.append({**entry, "file": "", "error": f"{type(exc).__name__}: {exc}"})
            continue
        folder.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(cached / png, folder / png)
        entries.append(entry)
    if entries or folder.is_dir():
        folder.mkdir(parents=True, exist_ok=True)
        atomic_write_text(folder / "manifest.json", json.dumps({"figures": entries}, indent=1) + "\n")
    return entries
