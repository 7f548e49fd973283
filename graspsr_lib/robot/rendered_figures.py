"""Figures of the rendered dataset: Fig 2.6 with one labelled example per object family (issue 12)."""
from __future__ import annotations

from pathlib import Path

from matplotlib.figure import Figure

from graspsr_lib.grasp.cornell import CornellSample, load_cornell
from graspsr_lib.grasp.figures import labelled_examples_figure
from graspsr_lib.robot import families
from graspsr_lib.robot.rendered_dataset import read_scenes


def one_image_per_family(root: Path) -> list[tuple[str, CornellSample]]:
    """``(family, sample)`` for the first image of each family of :data:`families.FAMILIES` present in a
    rendered (``families`` generator) root, in the families' order."""
    scenes = read_scenes(root)
    first: dict[str, CornellSample] = {}
    for sample in load_cornell(Path(root)):
        family = scenes[sample.image_id]["object"].get("family")
        if family in families.FAMILIES and family not in first and len(sample.positives):
            first[family] = sample
    if not first:
        raise ValueError(f"{root}: no image of a family object; expected a dataset of the 'families' generator")
    return [(family, first[family]) for family in families.FAMILIES if family in first]


def family_examples_figure(root: Path, *, rectangles: int = 3) -> Figure:
    """Fig 2.6: one labelled example per family of the rendered root, ``rectangles`` thin positives each."""
    chosen = one_image_per_family(root)
    titles = [f"{family}: {sample.object_name.split('_')[1]}" for family, sample in chosen]
    return labelled_examples_figure([s for _, s in chosen], titles, rectangles=rectangles)
