"""Chapter III figures: HR crops beside their low-resolution inputs (Fig 1.3 style)."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure

from graspsr_lib.common.figures import new_figure
from graspsr_lib.sr.protocol import bicubic_downscale, modcrop


def centre_crop_box(shape: tuple[int, ...], crop_px: int, multiple: int) -> tuple[int, int, int]:
    """``(top, left, side)`` of a centred square crop whose corner and side are multiples of ``multiple``."""
    side = min(crop_px, shape[0], shape[1]) // multiple * multiple
    if side == 0:
        raise ValueError(f"image of shape {shape} is smaller than one {multiple}x{multiple} block")
    top = (shape[0] - side) // 2 // multiple * multiple
    left = (shape[1] - side) // 2 // multiple * multiple
    return top, left, side


def lr_inputs_figure(photos: Sequence[tuple[str, np.ndarray]], *, scales: Sequence[int] = (8, 4),
                     crop_px: int = 192, panel_in: float = 1.9) -> Figure:
    """One row per photograph: the HR crop, then the same region of each MATLAB-bicubic LR input.

    ``photos``: ``(name, uint8 (H, W, 3))`` pairs. Each LR image is the bicubic downscale of the whole
    (modcropped) photograph, cropped to the region of the HR crop and shown enlarged with
    nearest-neighbour pixels so that its resolution is visible.
    """
    if not photos:
        raise ValueError("lr_inputs_figure needs at least one photograph")
    multiple = int(np.lcm.reduce(list(scales)))
    ncols = 1 + len(scales)
    fig, axes = new_figure(ncols * panel_in, len(photos) * panel_in + 0.2,
                           nrows=len(photos), ncols=ncols, squeeze=False)
    for row, (name, hr) in zip(axes, photos):
        hr = modcrop(hr, multiple)
        top, left, side = centre_crop_box(hr.shape, crop_px, multiple)
        row[0].imshow(hr[top:top + side, left:left + side])
        row[0].set_title(f"{name}: HR", fontsize=7)
        for ax, scale in zip(row[1:], scales):
            lr = bicubic_downscale(hr, scale)
            patch = lr[top // scale:(top + side) // scale, left // scale:(left + side) // scale]
            ax.imshow(patch, interpolation="nearest")
            ax.set_title(f"bicubic x{scale} input ({patch.shape[1]}x{patch.shape[0]} px)", fontsize=7)
        for ax in row:
            ax.set_axis_off()
    return fig
