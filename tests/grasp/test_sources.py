"""Cornell-format source resolution and the Fig 2.6 drawing."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from graspsr_lib.grasp.cornell import load_cornell
from graspsr_lib.grasp.figures import cornell_examples_figure
from graspsr_lib.grasp.sources import cornell_source, dataset_files, statistics_row
from graspsr_lib.common.figures import render_figure


def test_real_cornell_under_data_dir_is_the_source(cornell_reference: Path, tmp_path: Path) -> None:
    (tmp_path / "cornell").symlink_to(cornell_reference, target_is_directory=True)
    source = cornell_source(tmp_path)
    assert source.kind == "real" and source.root == tmp_path / "cornell"
    dataset = load_cornell(source.root)
    files = dataset_files(dataset)
    assert len(files) == 4 * 49 + 1 and files[-1].name == "z.txt"
    row = statistics_row(dataset, "x", "source", "real")
    assert (row["images"], row["objects"], row["nan_rectangles_dropped"]) == (49, 13, 2)


def test_absent_and_malformed_sources(tmp_path: Path) -> None:
    assert cornell_source(tmp_path).kind == "absent"
    assert cornell_source(None).kind == "absent"
    assert cornell_source(tmp_path, embedded_root=tmp_path / "rendered").kind == "embedded"
    (tmp_path / "cornell" / "archive").mkdir(parents=True)
    with pytest.raises(FileNotFoundError, match="holds no numbered folder 01..10"):
        cornell_source(tmp_path)


def test_fig_2_6_draws_every_rectangle(cornell_reference: Path) -> None:
    dataset = load_cornell(cornell_reference)
    samples = [dataset[0], dataset[1]]
    fig = cornell_examples_figure(samples, ncols=2)
    axes = [ax for ax in fig.axes if ax.images]
    assert len(axes) == 2
    for ax, sample in zip(axes, samples):
        segments = sum(len(c.get_segments()) for c in ax.collections)
        assert segments == 4 * (len(sample.positives) + len(sample.negatives))
    assert render_figure(fig, "png")[:4] == b"\x89PNG"
    with pytest.raises(ValueError, match="at least one sample"):
        cornell_examples_figure([])
    assert np.isfinite(samples[0].positives).all()
