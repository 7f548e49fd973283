"""Chapter III figures: HR crops beside low-resolution inputs (Fig 1.3), output crops with their own PSNR
(Figs 3.5-3.7) and validation learning curves of the trained modules.

Every crop is a centred square whose corner and side are multiples of the largest scale shown
(:func:`centre_crop_box`), so that the same region of each LR image is an exact block of pixels; LR
images are shown enlarged by pixel repetition so that their resolution is visible.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from graspsr_lib.common.figures import new_figure
from graspsr_lib.sr.metrics import psnr
from graspsr_lib.sr.protocol import bicubic_downscale, modcrop

Panel = tuple[str, np.ndarray, "float | None"]
"""``(label, uint8 (H, W, 3) image, PSNR in dB or None)`` of one panel."""

CROP_PSNR_PROTOCOL = "PSNR of the crop shown against the same HR crop (RGB, 8 bit, no shave)"
"""What the value under each output panel of :func:`comparison_figure` is."""


def centre_crop_box(shape: tuple[int, ...], crop_px: int, multiple: int) -> tuple[int, int, int]:
    """``(top, left, side)`` of a centred square crop whose corner and side are multiples of ``multiple``."""
    side = min(crop_px, shape[0], shape[1]) // multiple * multiple
    if side == 0:
        raise ValueError(f"image of shape {shape} is smaller than one {multiple}x{multiple} block")
    top = (shape[0] - side) // 2 // multiple * multiple
    left = (shape[1] - side) // 2 // multiple * multiple
    return top, left, side


def nearest_enlarged(image: np.ndarray, scale: int) -> np.ndarray:
    """``image`` enlarged ``scale`` times by pixel repetition (how LR inputs are shown)."""
    return np.repeat(np.repeat(image, scale, axis=0), scale, axis=1)


def input_crops_figure(rows: Sequence[tuple[str, np.ndarray, Sequence[tuple[str, np.ndarray]]]], *,
                       crop_px: int = 192, panel_in: float = 1.9) -> Figure:
    """One row per photograph: its HR crop, then the same region of each LR input (Fig 1.3).

    ``rows``: ``(name, HR uint8 (H, W, 3), [(label, LR uint8 (h, w, 3)), ...])``; each LR image is an
    integer fraction ``1 / s`` of the HR image cropped to a multiple of ``s`` (top-left kept), as the
    NTIRE 2018 inputs are. A size that is no such fraction is an error naming the input.
    """
    if not rows:
        raise ValueError("input_crops_figure needs at least one photograph")
    ncols = 1 + max(len(inputs) for _, _, inputs in rows)
    fig, axes = new_figure(ncols * panel_in, len(rows) * panel_in + 0.2, nrows=len(rows), ncols=ncols, squeeze=False)
    for axes_row, (name, hr, inputs) in zip(axes, rows):
        scales = [_input_scale(hr, lr, f"{name}: {label}") for label, lr in inputs]
        multiple = int(np.lcm.reduce(scales)) if scales else 1
        hr = modcrop(hr, multiple)
        top, left, side = centre_crop_box(hr.shape, crop_px, multiple)
        axes_row[0].imshow(hr[top:top + side, left:left + side])
        axes_row[0].set_title(f"{name}: HR", fontsize=7)
        for ax, (label, lr), scale in zip(axes_row[1:], inputs, scales):
            patch = lr[top // scale:(top + side) // scale, left // scale:(left + side) // scale]
            ax.imshow(patch, interpolation="nearest")
            ax.set_title(f"{label} ({patch.shape[1]}x{patch.shape[0]} px)", fontsize=7)
        for ax in axes_row:
            ax.set_axis_off()
    return fig


def lr_inputs_figure(photos: Sequence[tuple[str, np.ndarray]], *, scales: Sequence[int] = (8, 4),
                     crop_px: int = 192, panel_in: float = 1.9) -> Figure:
    """One row per photograph: the HR crop, then the same region of each MATLAB-bicubic LR input.

    ``photos``: ``(name, uint8 (H, W, 3))`` pairs; each LR image is the bicubic downscale of the whole
    photograph cropped to a multiple of all ``scales``.
    """
    if not photos:
        raise ValueError("lr_inputs_figure needs at least one photograph")
    multiple = int(np.lcm.reduce(list(scales)))
    rows = []
    for name, hr in photos:
        hr = modcrop(hr, multiple)
        rows.append((name, hr, [(f"bicubic x{s} input", bicubic_downscale(hr, s)) for s in scales]))
    return input_crops_figure(rows, crop_px=crop_px, panel_in=panel_in)


def comparison_figure(rows: Sequence[tuple[str, Sequence[Panel]]], *, crop_px: int = 128, multiple: int = 8,
                      panel_in: float = 1.7) -> Figure:
    """One row per image: the same centred HR crop of each ``(label, uint8 image, value or None)``.

    Every image of a row has the HR size, and the row's last panel is HR; the value printed under an
    output's label is the PSNR of the crop shown (:data:`CROP_PSNR_PROTOCOL`, see :func:`crop_psnr_rows`).
    """
    if not rows:
        raise ValueError("comparison_figure needs at least one row")
    ncols = max(len(panels) for _, panels in rows)
    fig, axes = new_figure(ncols * panel_in, len(rows) * (panel_in + 0.4), nrows=len(rows), ncols=ncols,
                           squeeze=False)
    for axes_row, (name, panels) in zip(axes, rows):
        top, left, side = centre_crop_box(panels[0][1].shape, crop_px, multiple)
        for ax, (label, image, value) in zip(axes_row, panels):
            ax.imshow(image[top:top + side, left:left + side], interpolation="nearest")
            title = f"{name}: {label}" if ax is axes_row[0] else label
            ax.set_title(title if value is None else f"{title}\ncrop {value:.2f} dB", fontsize=7)
        for ax in axes_row:
            ax.set_axis_off()
    return fig


def crop_psnr(image: np.ndarray, hr: np.ndarray, *, crop_px: int, multiple: int = 8) -> float:
    """PSNR (dB) of the centred crop of ``image`` that :func:`comparison_figure` shows, against HR's."""
    if image.shape != hr.shape:
        raise ValueError(f"crop_psnr: image {image.shape} and HR {hr.shape} differ in shape")
    top, left, side = centre_crop_box(hr.shape, crop_px, multiple)
    box = (slice(top, top + side), slice(left, left + side))
    return psnr(image[box], hr[box], channel="rgb", shave=0)


def figure_rows(pairs: Sequence[Any], outputs: Mapping[tuple[str, str], np.ndarray], methods: Sequence[str],
                names: Sequence[str], *, input_label: str, crop_px: int, multiple: int = 8
                ) -> list[tuple[str, list[Panel]]]:
    """Rows of :func:`comparison_figure`: the LR input enlarged, each method's output with the PSNR of its
    crop (:func:`crop_psnr`), then HR. ``pairs``: ``EvalPair``-like (``name``, ``hr``, ``lr``);
    ``outputs``: ``(method, image) -> uint8`` at the HR size (as scored)."""
    by_name = {p.name: p for p in pairs}
    rows = []
    for name in names:
        pair = by_name[name]
        panels: list[Panel] = [(input_label, nearest_enlarged(pair.lr, pair.hr.shape[0] // pair.lr.shape[0]), None)]
        panels += [(m, outputs[(m, name)], crop_psnr(outputs[(m, name)], pair.hr, crop_px=crop_px,
                                                     multiple=multiple)) for m in methods]
        rows.append((name, panels + [("HR", pair.hr, None)]))
    return rows


def psnr_summary(per_image: Any, methods: Sequence[str], names: Sequence[str]) -> str:
    """``"image: A 25.10 dB, B 25.30 dB; ..."`` (whole-image PSNR as in the tables) for figure captions."""
    values = per_image.set_index(["method", "image"])["psnr_db"]
    return "; ".join(f"{name}: " + ", ".join(f"{m} {values[(m, name)]:.2f} dB" for m in methods) for name in names)


def learning_curves_figure(panels: Mapping[str, Sequence[tuple[str, Sequence[tuple[int, float]]]]], *,
                           panel_in: tuple[float, float] = (3.2, 2.3), ncols: int = 3) -> Figure:
    """Validation PSNR (dB) against iterations done, one line per module, one panel per role/scale.

    ``panels``: ``title -> [(module name, [(iterations, PSNR dB), ...]), ...]``; modules without points
    are listed as "no curve" in the panel's legend. A panel with no point at all says so.
    """
    if not panels:
        raise ValueError("learning_curves_figure needs at least one panel")
    ncols = min(ncols, len(panels))
    nrows = -(-len(panels) // ncols)
    fig, axes = new_figure(ncols * panel_in[0], nrows * panel_in[1], nrows=nrows, ncols=ncols, squeeze=False)
    flat = list(axes.ravel())
    for ax, (title, curves) in zip(flat, panels.items()):
        drawn = 0
        for name, points in curves:
            if points:
                x, y = zip(*points)
                ax.plot(x, y, marker=".", markersize=3, linewidth=1, label=name)
                drawn += 1
            else:
                ax.plot([], [], linestyle="none", label=f"{name} (no curve)")
        if not drawn:
            ax.text(0.5, 0.5, "no validation curve recorded", ha="center", va="center", fontsize=7,
                    transform=ax.transAxes)
        ax.set_title(title, fontsize=8)
        ax.set_xlabel("iterations", fontsize=7)
        ax.set_ylabel("validation PSNR (dB)", fontsize=7)
        ax.tick_params(labelsize=6)
        ax.legend(fontsize=6)
    for ax in flat[len(panels):]:
        ax.set_axis_off()
    return fig


def curve_panels(modules: Mapping[str, Any], roles: Mapping[str, str]
                 ) -> dict[str, list[tuple[str, list[tuple[int, float]]]]]:
    """Group named modules by ``roles[name]`` (in first-appearance order) into the panels of
    :func:`learning_curves_figure`, each module with its ``validation`` points (empty when absent)."""
    panels: dict[str, list[tuple[str, list[tuple[int, float]]]]] = {}
    for name, module in modules.items():
        points = [(int(i), float(v)) for i, v in (getattr(module, "validation", None) or [])]
        panels.setdefault(roles.get(name, "other"), []).append((name, points))
    return panels


def _input_scale(hr: np.ndarray, lr: np.ndarray, what: str) -> int:
    scale = hr.shape[0] // lr.shape[0] if lr.shape[0] else 0
    if scale < 1 or modcrop(hr, scale).shape[:2] != (lr.shape[0] * scale, lr.shape[1] * scale):
        raise ValueError(f"{what}: LR image {lr.shape[1]}x{lr.shape[0]} px is not an integer fraction of HR "
                         f"{hr.shape[1]}x{hr.shape[0]} px")
    return scale
