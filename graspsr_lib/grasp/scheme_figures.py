"""Figures 2.1-2.3 of the thesis drawn from the project's own objects: the grid, anchors and
reparametrisation of :mod:`graspsr_lib.grasp.encoding`, and the Darknet-19 detector as
:func:`graspsr_lib.grasp.detector.build_detector` builds it (its layers and their output shapes read from
one forward pass).

The raw network outputs drawn in Figs 2.1 and 2.2 are constructed (stated in the captions), so that the
figure shows what :func:`graspsr_lib.grasp.encoding.decode` does with them; nothing is trained here.
"""
from __future__ import annotations

import textwrap

import numpy as np
import torch
from matplotlib.figure import Figure
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch, Polygon, Rectangle
from torch import nn

from graspsr_lib.grasp.backbones import ConvBNLeaky
from graspsr_lib.grasp.detector import build_detector
from graspsr_lib.grasp.encoding import (BOX_CHANNELS, N_ANGLE_CLASSES, STRIDE_PX, THESIS_ANCHORS, class_to_angle,
                                        decode, decode_boxes, grid_shape)
from graspsr_lib.grasp.rectangles import grasp_to_corners

#: The constructed raw output of Fig 2.1: the cell that gets a high grasp probability (column, row).
BEST_CELL = (7, 4)


def _raw(s_h: int, s_w: int, n_anchors: int) -> torch.Tensor:
    """A raw output ``(1, A, 5 + C, S_h, S_w)`` of zeros (every box the anchor's shape at its cell's centre)."""
    return torch.zeros(1, n_anchors, BOX_CHANNELS + N_ANGLE_CLASSES, s_h, s_w)


def grid_figure(input_size: int = 360) -> Figure:
    """Fig 2.1: the ``S x S`` grid of a ``input_size`` input; one decoded grasp per cell (anchor 0 of
    :data:`THESIS_ANCHORS`, angle class by cell), and the grasp of highest probability, which is the output."""
    s_h, s_w = grid_shape(input_size, input_size)
    raw = _raw(s_h, s_w, len(THESIS_ANCHORS))
    raw[:, :, 4] = -4.0  # low grasp probability everywhere ...
    col, row = BEST_CELL
    raw[0, 3, 4, row, col] = 4.0  # ... but one anchor of one cell
    rng = np.random.default_rng(0)
    classes = rng.integers(0, N_ANGLE_CLASSES, size=(s_h, s_w))
    for c in range(N_ANGLE_CLASSES):
        raw[0, :, BOX_CHANNELS + c][:, torch.from_numpy(classes == c)] = 5.0
    decoded = decode(raw, stride=STRIDE_PX, offset=True, anchors=THESIS_ANCHORS)
    grasps = decoded.grasps[0].numpy()  # (A S_h S_w, 5) in input pixels
    probability = decoded.probability[0].numpy()
    fig = Figure(figsize=(5.2, 5.2))
    ax = fig.add_subplot(1, 1, 1)
    side = s_w * STRIDE_PX
    ax.add_patch(Rectangle((0, 0), input_size, input_size, facecolor="#f7f7f7", edgecolor="black"))
    for k in range(s_w + 1):
        ax.plot([k * STRIDE_PX] * 2, [0, side], color="#bbbbbb", lw=0.6)
        ax.plot([0, side], [k * STRIDE_PX] * 2, color="#bbbbbb", lw=0.6)
    per_cell = s_h * s_w
    first_anchor = grasps[:per_cell]
    corners = grasp_to_corners(first_anchor * np.array([1, 1, 1, 0.35, 0.35]))
    for quad in corners:
        ax.add_patch(Polygon(quad, closed=True, fill=False, edgecolor="tab:blue", lw=0.6))
    best = int(np.argmax(probability))
    ax.add_patch(Polygon(grasp_to_corners(grasps[best]), closed=True, fill=False, edgecolor="tab:red", lw=2))
    ax.set_xlim(-4, side + 4)
    ax.set_ylim(side + 4, -4)
    ax.set_aspect("equal")
    ax.set_title(f"{s_h} x {s_w} grid at {input_size} px (stride {STRIDE_PX}); red: highest grasp probability "
                 f"({probability[best]:.2f})", fontsize=8)
    return fig


def reparametrisation_figure() -> Figure:
    """Fig 2.2: (a) the 5D grasp ``(x, y, theta, w, h)``; (b) cell (2, 2) with the 7 thesis anchors
    (dotted) and one box decoded from ``t = (0.4, -0.3, 0.25, -0.2)`` on anchor 3:
    ``x = sigmoid(t_x) + c_x``, ``w = p_w exp(t_w)`` (:func:`graspsr_lib.grasp.encoding.decode_boxes`)."""
    fig = Figure(figsize=(9.0, 4.4))
    ax = fig.add_subplot(1, 2, 1)
    grasp = np.array([0.0, 0.0, np.pi / 7, 3.0, 1.4])
    quad = grasp_to_corners(grasp)
    ax.add_patch(Polygon(quad, closed=True, fill=False, edgecolor="tab:blue", lw=2))
    for a, b in ((0, 1), (2, 3)):
        ax.plot(*quad[[a, b]].T, color="tab:red", lw=3)  # the gripper plates' travel: opening edges
    ax.plot(0, 0, "ko")
    ax.annotate("(x, y)", (0, 0), (0.2, -0.45), fontsize=9)
    ax.annotate("w (opening)", quad[:2].mean(0), quad[:2].mean(0) + [0.1, -0.5], fontsize=9, color="tab:red")
    ax.annotate("h (plate)", quad[1:3].mean(0), quad[1:3].mean(0) + [0.15, 0.1], fontsize=9)
    ax.annotate(r"$\theta$", (0.9, 0.15), fontsize=11)
    ax.plot([0, 1.6], [0, 0], "k--", lw=0.8)
    ax.set_xlim(-2.2, 2.2)
    ax.set_ylim(2.0, -2.0)
    ax.set_aspect("equal")
    ax.set_title("(a) 5D grasp representation", fontsize=9)

    ax = fig.add_subplot(1, 2, 2)
    raw = _raw(5, 5, len(THESIS_ANCHORS))
    anchor, cell = 3, (2, 2)
    raw[0, anchor, :4, cell[1], cell[0]] = torch.tensor([0.4, -0.3, 0.25, -0.2])
    x, y, w, h = decode_boxes(raw, offset=True, anchors=THESIS_ANCHORS)[0, anchor, cell[1], cell[0]].tolist()
    for k in range(6):
        ax.plot([k, k], [0, 5], color="#bbbbbb", lw=0.6)
        ax.plot([0, 5], [k, k], color="#bbbbbb", lw=0.6)
    ax.add_patch(Rectangle(cell, 1, 1, facecolor="#fff3bf", edgecolor="none"))
    for p_w, p_h in THESIS_ANCHORS:
        ax.add_patch(Rectangle((cell[0] + 0.5 - p_w / 2, cell[1] + 0.5 - p_h / 2), p_w, p_h, fill=False,
                               edgecolor="black", linestyle=":", lw=0.8))
    ax.add_patch(Rectangle((x - w / 2, y - h / 2), w, h, fill=False, edgecolor="tab:blue", lw=2))
    ax.plot(x, y, "o", color="tab:blue")
    ax.text(0.05, 4.9, textwrap.fill(f"x = sigmoid(t_x) + c_x = {x:.2f}, y = {y:.2f}; w = p_w exp(t_w) = {w:.2f}, "
                                     f"h = p_h exp(t_h) = {h:.2f} (cell units)", 48), fontsize=7.5)
    ax.set_xlim(0, 5)
    ax.set_ylim(5, 0)
    ax.set_aspect("equal")
    ax.set_title(f"(b) cell {cell}: the {len(THESIS_ANCHORS)} anchors (dotted), a decoded box (blue)", fontsize=9)
    _ = class_to_angle  # the angle is a class (Section 2.2.3); drawn in (a) as theta
    return fig


def _stage_texts(model: nn.Module, input_size: int) -> list[tuple[str, str]]:
    """``[(layers text, output shape text), ...]`` per stage of the detector (split at max-pools), then the
    neck, the passthrough, the fused features and the detection layer; shapes from one forward pass."""
    shapes: dict[int, tuple[int, ...]] = {}
    modules = [m for m in model.modules() if isinstance(m, (ConvBNLeaky, nn.MaxPool2d))] + [model.detection]
    hooks = [m.register_forward_hook(lambda _m, _i, out, key=id(m): shapes.__setitem__(key, tuple(out.shape[1:])))
             for m in modules]
    try:
        model.eval()
        with torch.no_grad():
            model(torch.rand(1, 3, input_size, input_size))
    finally:
        for hook in hooks:
            hook.remove()
    features = model.features
    groups: list[tuple[str, list[nn.Module]]] = []
    current: list[nn.Module] = []
    for module in [*features.trunk.stride16, *features.trunk.stride32]:
        if isinstance(module, nn.MaxPool2d) and current:
            groups.append((f"stage {len(groups) + 1}", current))
            current = []
        current.append(module)
    groups.append((f"stage {len(groups) + 1}", current))
    groups.append(("neck", list(features.neck)))
    if features.passthrough is not None:
        groups.append(("passthrough (from stage 5) + concat", [features.passthrough]))
    groups.append(("fuse", [features.fuse]))
    groups.append(("detection", [model.detection]))
    texts = []
    for name, layers in groups:
        parts = []
        for layer in layers:
            if isinstance(layer, nn.MaxPool2d):
                parts.append("maxpool 2")
            else:
                conv = layer.conv if isinstance(layer, ConvBNLeaky) else layer
                parts.append(f"conv {conv.kernel_size[0]}x{conv.kernel_size[0]} {conv.out_channels}")
        texts.append((f"{name}: " + ", ".join(parts), "x".join(str(s) for s in shapes[id(layers[-1])])))
    return texts


def darknet_figure(input_size: int = 360, width_mult: float = 1.0) -> Figure:
    """Fig 2.3: the FCNN detector on Darknet-19 as :func:`build_detector` builds it (offset, 7 anchors)."""
    model = build_detector("darknet19", input_size=input_size, width_mult=width_mult, anchors=THESIS_ANCHORS)
    stages = _stage_texts(model, input_size)
    fig = Figure(figsize=(11.0, 3.4))
    ax = fig.add_axes((0, 0, 1, 0.88))
    ax.set_xlim(-0.6, len(stages) - 0.4)
    ax.set_ylim(-1.5, 1.3)
    ax.axis("off")
    for i, (text, shape) in enumerate(stages):
        ax.add_patch(FancyBboxPatch((i - 0.44, -0.6), 0.88, 1.7, boxstyle="round,pad=0.02",
                                    facecolor="#deebf7" if "stage" in text else "#fdd0a2", edgecolor="#444444"))
        ax.text(i, 0.25, textwrap.fill(text, 14), ha="center", va="center", fontsize=6.3)
        ax.text(i, -0.85, shape, ha="center", fontsize=7, color="#555555")
        if i:
            ax.add_patch(FancyArrowPatch((i - 0.56, 0.25), (i - 0.44, 0.25), arrowstyle="-|>", mutation_scale=8))
    s = grid_shape(input_size, input_size)
    fig.suptitle(f"Darknet-19 FCNN at {input_size}x{input_size}, width {width_mult:g}: output {s[0]}x{s[1]} cells "
                 f"x {len(THESIS_ANCHORS)} anchors x ({BOX_CHANNELS} + {N_ANGLE_CLASSES} angle classes)", fontsize=9)
    return fig
