"""The thesis figures drawn from the project's own objects: what the diagrams read from the built modules
and chains, the cache of drawings, and the list of every thesis figure with where it is or why not."""
from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
from matplotlib.figure import Figure

from graspsr_lib import paths
from graspsr_lib.common.cache import Cache
from graspsr_lib.report import thesis_figures
from graspsr_lib.report.figure_list import THESIS_FIGURES, figure_status
from graspsr_lib.report.results import NotebookResults
from graspsr_lib.report.thesis_figures import DrawnFigure, draw_thesis_figures
from graspsr_lib.sr.networks.common import ResBlock
from graspsr_lib.sr.networks.dnresnet import dnresnet
from graspsr_lib.sr.scheme_figures import chain_names, describe, network_layers

MODULES = paths.RESULTS_DIR / "default" / "05_ntire2018_tracks" / "modules.csv"


def test_layers_and_shapes_come_from_the_built_network() -> None:
    layers = network_layers(dnresnet(n_resblocks=3, n_feats=8, head_kernel=5), input_hw=(12, 10))
    texts = [layer.text for layer in layers]
    assert texts == ["mean shift", "conv 5x5, 3->8", "ReLU", "3 x ResBlock (conv-BN-ReLU-conv-BN, x0.1)",
                     "conv 3x3, 8->3"]
    assert layers[3].shape == (8, 12, 10) and layers[-1].shape == (3, 12, 10)
    assert describe(ResBlock(4)) == "ResBlock (conv-ReLU-conv)"


def test_chains_are_those_embsr_chain_composes() -> None:
    modules = pd.DataFrame({"module": ["sr8to4", "sr4to2", "sr2to1", "dn_mild", "sr4to2_mild", "sr2to1_mild"]})
    assert chain_names(modules) == {"EMBSR x8": ["sr8to4", "sr4to2", "sr2to1"], "EMBSR x4": ["sr4to2", "sr2to1"],
                                    "EMBSR mild": ["dn_mild", "sr4to2_mild", "sr2to1_mild"]}
    if MODULES.is_file():
        found = chain_names(pd.read_csv(MODULES))
        assert found["EMBSR x8"][0] == "sr8to4" and "EMBSR difficult" in found


def test_drawings_are_cached_by_their_code(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[int] = []

    def draw(_: Path | None) -> Figure:
        calls.append(1)
        fig = Figure(figsize=(1, 1))
        fig.add_subplot(1, 1, 1).plot([0, 1])
        return fig

    monkeypatch.setattr(thesis_figures, "FIGURES", (DrawnFigure("Fig 3.4", "fig_test", "a test drawing",
                                                                thesis_figures.CHAPTER_3, draw),))
    cache = Cache(tmp_path / "cache")
    profile = tmp_path / "profile"
    assert draw_thesis_figures(profile, {}, cache) == []  # no chapter III results: nothing drawn
    results = {"04_div2k_sr": NotebookResults("04_div2k_sr", tmp_path / "04_div2k_sr", {}, {})}
    [entry] = draw_thesis_figures(profile, results, cache)
    assert entry["ref"] == "Fig 3.4" and (profile / "figures" / "fig_test.png").is_file()
    draw_thesis_figures(profile, results, cache)
    assert calls == [1], "the second build takes the drawing from the cache"
    status = dict((f.ref, text) for f, text in figure_status(profile, {}))
    assert status["Fig 3.4"].startswith("drawn: [fig_test](figures/fig_test.png)")


def test_a_failed_drawing_is_listed_with_its_reason(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def draw(_: Path | None) -> Figure:
        raise RuntimeError("no renderer")

    monkeypatch.setattr(thesis_figures, "FIGURES", (DrawnFigure("Fig 2.7", "fig_fail", "fails",
                                                                thesis_figures.CHAPTER_2, draw),))
    results = {"06_robot_trials": NotebookResults("06_robot_trials", tmp_path / "06_robot_trials", {}, {})}
    draw_thesis_figures(tmp_path, results, Cache(tmp_path / "cache"))
    status = dict((f.ref, text) for f, text in figure_status(tmp_path, {}))
    assert status["Fig 2.7"] == "**not drawn in this build**: drawing `fig_fail` failed: RuntimeError: no renderer"


def test_every_thesis_figure_is_drawn_or_has_a_reason() -> None:
    refs = [f.ref for f in THESIS_FIGURES]
    assert refs == [f"Fig 1.{i}" for i in range(1, 5)] + [f"Fig 2.{i}" for i in range(1, 10)] + \
        [f"Fig 3.{i}" for i in range(1, 8)]
    drawn_here = {f.ref for f in thesis_figures.FIGURES}
    drawn_by_notebooks = {"Fig 1.2", "Fig 1.3", "Fig 2.5", "Fig 2.6", "Fig 2.8", "Fig 2.9", "Fig 3.5", "Fig 3.6",
                          "Fig 3.7"}
    without_reason = [f.ref for f in THESIS_FIGURES if not f.not_regenerated]
    assert set(without_reason) <= drawn_here | drawn_by_notebooks
    assert [f.ref for f in THESIS_FIGURES if f.not_regenerated] == ["Fig 1.1"]
