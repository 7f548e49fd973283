"""Chapter II figures: Fig 2.6 (Cornell-format images with their rectangles), Fig 2.8 (one image, the
detections of several settings), Fig 1.2 left (multigrasp on a multi-object image) and the learning curves
of the Table 2.1 trainings."""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from graspsr_lib.grasp.cornell import CornellSample
from graspsr_lib.grasp.draw import draw_grasps
from graspsr_lib.common.figures import new_figure

POSITIVE_COLOR = "tab:green"
NEGATIVE_COLOR = "tab:red"
PLATE_COLOR = "tab:blue"


def cornell_examples_figure(samples: Sequence[CornellSample], *, ncols: int = 3,
                            panel_width_in: float = 2.6) -> Figure:
    """Fig 2.6: each image with its positive (green) and negative (red) rectangles.

    Opening edges are drawn in the rectangle's colour, plate edges thicker in blue. The figure size is
    fixed by the panel count: ``ncols * panel_width_in`` wide, panels at the images' 4:3 aspect.
    """
    if not samples:
        raise ValueError("cornell_examples_figure needs at least one sample")
    nrows = math.ceil(len(samples) / ncols)
    fig, axes = new_figure(ncols * panel_width_in, nrows * panel_width_in * 0.75 + 0.3,
                           nrows=nrows, ncols=ncols, squeeze=False)
    for ax in axes.ravel():
        ax.set_axis_off()
    for ax, sample in zip(axes.ravel(), samples):
        ax.imshow(sample.load_rgb())
        draw_grasps(ax, sample.negatives, color=NEGATIVE_COLOR, plate_color=PLATE_COLOR, linewidth=0.8)
        draw_grasps(ax, sample.positives, color=POSITIVE_COLOR, plate_color=PLATE_COLOR, linewidth=0.8)
        ax.set_title(f"pcd{sample.image_id:04d}: {sample.object_name}", fontsize=7)
    return fig


def detections_figure(rgb: np.ndarray, positives: np.ndarray, panels: Sequence[tuple[str, np.ndarray]], *,
                      ncols: int = 4, panel_width_in: float = 2.2) -> Figure:
    """Fig 2.8: one crop ``(S, S, 3)`` per setting with its top-1 grasp ``(1, 4, 2)`` (red openings, blue
    plates) over the ground-truth positives ``(P, 4, 2)`` (thin green), all in crop pixels."""
    if not panels:
        raise ValueError("detections_figure needs at least one (title, corners) panel")
    nrows = math.ceil(len(panels) / ncols)
    fig, axes = new_figure(ncols * panel_width_in, nrows * (panel_width_in + 0.25), nrows=nrows, ncols=ncols,
                           squeeze=False)
    for ax in axes.ravel():
        ax.set_axis_off()
    for ax, (title, corners) in zip(axes.ravel(), panels):
        ax.imshow(rgb)
        draw_grasps(ax, positives, color=POSITIVE_COLOR, linewidth=0.5, plate_linewidth=0.8)
        draw_grasps(ax, corners, color=NEGATIVE_COLOR, plate_color=PLATE_COLOR, linewidth=1.4)
        ax.set_title(title, fontsize=6.5)
    return fig


def multigrasp_figure(rgb: np.ndarray, corners: np.ndarray, probability: np.ndarray, *, title: str,
                      width_in: float = 4.0) -> Figure:
    """Fig 1.2 (left): the multigrasp output ``(K, 4, 2)`` on a multi-object image ``(H, W, 3)``, each
    rectangle labelled with its grasp probability."""
    fig, ax = new_figure(width_in, width_in * rgb.shape[0] / rgb.shape[1] + 0.3)
    ax.imshow(rgb)
    ax.set_axis_off()
    draw_grasps(ax, corners, color=NEGATIVE_COLOR, plate_color=PLATE_COLOR, linewidth=1.2)
    for quad, p in zip(corners, probability):
        ax.text(quad[:, 0].mean(), quad[:, 1].mean(), f"{p:.2f}", color="yellow", fontsize=6, ha="center",
                va="center")
    ax.set_title(title, fontsize=8)
    return fig


def spread_rectangles(corners: np.ndarray, count: int) -> np.ndarray:
    """``count`` of the ``(N, 4, 2)`` rectangles, far apart: the first, then each time the one whose centre is
    farthest from those chosen (deterministic); all of them when ``N <= count``."""
    corners = np.asarray(corners, dtype=np.float64).reshape(-1, 4, 2)
    if count < 1:
        raise ValueError(f"spread_rectangles: count = {count}; expected >= 1")
    if len(corners) <= count:
        return corners
    centres = corners.mean(axis=1)
    chosen = [0]
    while len(chosen) < count:
        distance = np.min(np.linalg.norm(centres[:, None] - centres[chosen][None], axis=-1), axis=1)
        chosen.append(int(np.argmax(distance)))
    return corners[chosen]


def labelled_examples_figure(samples: Sequence[CornellSample], titles: Sequence[str], *, rectangles: int = 3,
                             crop_px: int = 200, ncols: int = 5, panel_width_in: float = 1.9) -> Figure:
    """Fig 2.6 for the rendered families: one image per title, cropped to a ``crop_px`` square around its
    positives (the object stays large enough to see), with ``rectangles`` of them (:func:`spread_rectangles`)
    drawn thin (green openings, blue plates) so that they do not hide the object."""
    if not samples or len(samples) != len(titles):
        raise ValueError(f"labelled_examples_figure: {len(samples)} samples and {len(titles)} titles; expected "
                         "the same non-zero number")
    nrows = math.ceil(len(samples) / ncols)
    fig, axes = new_figure(ncols * panel_width_in, nrows * (panel_width_in + 0.2), nrows=nrows, ncols=ncols,
                           squeeze=False)
    for ax in axes.ravel():
        ax.set_axis_off()
    for ax, sample, title in zip(axes.ravel(), samples, titles):
        rgb = sample.load_rgb()
        shown = spread_rectangles(sample.positives, rectangles) if len(sample.positives) else np.zeros((0, 4, 2))
        centre = sample.positives.reshape(-1, 2).mean(axis=0) if len(sample.positives) else np.array([320.0, 240.0])
        half = crop_px / 2
        x0 = int(np.clip(round(centre[0] - half), 0, rgb.shape[1] - crop_px))
        y0 = int(np.clip(round(centre[1] - half), 0, rgb.shape[0] - crop_px))
        ax.imshow(rgb[y0:y0 + crop_px, x0:x0 + crop_px])
        if len(shown):
            draw_grasps(ax, shown - [x0, y0], color=POSITIVE_COLOR, plate_color=PLATE_COLOR, linewidth=0.6,
                        plate_linewidth=0.9)
        ax.set_xlim(-0.5, crop_px - 0.5)
        ax.set_ylim(crop_px - 0.5, -0.5)
        ax.set_title(title, fontsize=7)
    return fig


def learning_curves_figure(curves: pd.DataFrame, *, split: str = "object", column: str = "val_25",
                           width_in: float = 6.5, height_in: float = 3.6) -> Figure:
    """Validation accuracy (%) against epoch: one line per row (the mean over its folds of ``split``), each
    fold's own curve thin in the same colour.

    ``curves``: :func:`graspsr_lib.grasp.convergence.learning_curves` (columns ``row``, ``split``, ``fold``,
    ``epoch`` and ``column``). ``ValueError`` naming what is missing when ``split`` has no curves.
    """
    missing = [c for c in ("row", "split", "fold", "epoch", column) if c not in curves.columns]
    if missing:
        raise ValueError(f"learning_curves_figure: curves lack the columns {missing}")
    data = curves[curves["split"] == split]
    if data.empty:
        raise ValueError(f"learning_curves_figure: no {split}-wise curves (splits present: "
                         f"{sorted(curves['split'].unique())})")
    fig, ax = new_figure(width_in, height_in)
    colours = plt_colours(data["row"].nunique())
    for colour, (label, group) in zip(colours, data.groupby("row", sort=False)):
        for _, fold in group.groupby("fold"):
            ax.plot(fold["epoch"], fold[column], color=colour, linewidth=0.6, alpha=0.35)
        mean = group.groupby("epoch")[column].mean()
        ax.plot(mean.index, mean.to_numpy(), color=colour, linewidth=1.6,
                label=f"{label} ({group['fold'].nunique()} fold{'s' if group['fold'].nunique() > 1 else ''})")
    ax.set_xlabel("epoch")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel(f"validation accuracy (%), Jaccard {column.removeprefix('val_')}%")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, loc="best")
    ax.set_title(f"Learning curves, {split}-wise", fontsize=8)
    return fig


def plt_colours(n: int) -> list[tuple[float, float, float, float]]:
    """``n`` distinct colours (tab10, then tab20 for more than 10)."""
    from matplotlib import colormaps

    cmap = colormaps["tab10" if n <= 10 else "tab20"]
    return [cmap(i % cmap.N) for i in range(n)]
