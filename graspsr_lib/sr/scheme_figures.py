"""Figures 1.4 and 3.1-3.4 of the thesis drawn from the project's own objects: the EMBSR chains as
:func:`graspsr_lib.sr.embsr.embsr_chain` composes them, and the networks as :mod:`graspsr_lib.sr.networks`
builds them (their layers read from the built ``nn.Module``, their shapes from one forward pass).

Nothing here trains; :mod:`graspsr_lib.sr.embsr` and the networks do not import this module.
"""
from __future__ import annotations

import textwrap
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import pandas as pd
import torch
from matplotlib.figure import Figure
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch
from torch import nn

from graspsr_lib.sr.embsr import DEGRADED_TRACKS, embsr_chain
from graspsr_lib.sr.networks.common import MeanShift, ResBlock
from graspsr_lib.sr.networks.edsr_pp import PyramidPooling

ROLE_COLOURS: Mapping[str, str] = {"long training": "#9ecae1", "recycled (fine-tuned)": "#a1d99b",
                                   "baseline": "#dddddd"}


@dataclass(frozen=True)
class Layer:
    """One box of a network diagram: its text and the output shape ``(C, H, W)`` of one forward pass."""

    text: str
    shape: tuple[int, ...] | None = None


def describe(module: nn.Module) -> str:
    """A short text for one layer: ``"conv 3x3, 3->64"``, ``"BN"``, ``"16 x ResBlock (...)"``, ..."""
    if isinstance(module, nn.Conv2d):
        return f"conv {module.kernel_size[0]}x{module.kernel_size[1]}, {module.in_channels}->{module.out_channels}"
    if isinstance(module, nn.BatchNorm2d):
        return "BN"
    if isinstance(module, nn.ReLU):
        return "ReLU"
    if isinstance(module, nn.PixelShuffle):
        return f"pixel shuffle x{module.upscale_factor}"
    if isinstance(module, MeanShift):
        return "mean shift"
    if isinstance(module, PyramidPooling):
        return f"pyramid pooling, bins {module.bins} -> concat {module.out_channels} ch"
    if isinstance(module, ResBlock):
        body = "-".join(describe(m).split(",")[0].replace(" 3x3", "") for m in module.body)
        scale = f", x{module.res_scale:g}" if module.res_scale != 1 else ""
        return f"ResBlock ({body}{scale})"
    if isinstance(module, nn.Sequential):
        texts = [describe(m) for m in module]
        if texts and all(t == texts[0] for t in texts):
            return f"{len(texts)} x {texts[0]}"
        return " | ".join(_runs(texts))
    return type(module).__name__


def _runs(texts: Sequence[str]) -> list[str]:
    """``["a", "a", "b"]`` -> ``["2 x a", "b"]``."""
    out: list[str] = []
    for text in texts:
        if out and out[-1].split(" x ", 1)[-1] == text:
            count = int(out[-1].split(" x ", 1)[0]) + 1 if " x " in out[-1] and out[-1][0].isdigit() else 2
            out[-1] = f"{count} x {text}"
        else:
            out.append(text)
    return out


def network_layers(model: nn.Module, input_hw: tuple[int, int] = (24, 24)) -> list[Layer]:
    """The top-level layers of ``model`` in order, each with its output shape on one ``(1, 3, H, W)`` input.

    A top-level ``nn.Sequential`` whose members differ is split into its members (e.g. EDSR-PP's upsampler).
    """
    parts: list[tuple[str, nn.Module]] = []
    for name, child in model.named_children():
        if isinstance(child, nn.Sequential) and len({describe(m) for m in child}) > 1 and \
                not all(isinstance(m, ResBlock) for m in list(child)[:-1]):
            parts += [(f"{name}.{i}", m) for i, m in enumerate(child)]
        else:
            parts.append((name, child))
    shapes: dict[str, tuple[int, ...]] = {}
    hooks = [module.register_forward_hook(lambda _m, _i, out, key=key: shapes.__setitem__(key, tuple(out.shape[1:])))
             for key, module in parts]
    try:
        model.eval()
        with torch.no_grad():
            model(torch.rand(1, 3, *input_hw))
    finally:
        for hook in hooks:
            hook.remove()
    return [Layer(describe(module), shapes.get(key)) for key, module in parts]


def _box(ax, x: float, y: float, text: str, *, width: float, height: float, colour: str = "#f0f0f0",
         fontsize: float = 7.5) -> None:
    ax.add_patch(FancyBboxPatch((x - width / 2, y - height / 2), width, height, boxstyle="round,pad=0.02",
                                facecolor=colour, edgecolor="#444444", linewidth=0.8))
    ax.text(x, y, text, ha="center", va="center", fontsize=fontsize, wrap=True)


def _arrow(ax, start: tuple[float, float], end: tuple[float, float], *, colour: str = "#444444",
           style: str = "-|>", dashed: bool = False, rad: float = 0.0) -> None:
    ax.add_patch(FancyArrowPatch(start, end, arrowstyle=style, mutation_scale=9, color=colour,
                                 linestyle="--" if dashed else "-", connectionstyle=f"arc3,rad={rad}",
                                 linewidth=1.0))


def network_figure(title: str, layers: Sequence[Layer], *, skip_note: str = "") -> Figure:
    """A left-to-right diagram of ``layers`` (text above, output shape below each box)."""
    n = len(layers)
    fig = Figure(figsize=(max(6.0, 1.55 * n), 2.6))
    ax = fig.add_axes((0, 0, 1, 0.86))
    ax.set_xlim(-0.8, n - 0.2)
    ax.set_ylim(-1.2, 1.2)
    ax.axis("off")
    fig.suptitle(title, fontsize=9)
    for i, layer in enumerate(layers):
        _box(ax, i, 0.2, textwrap.fill(layer.text, 15), width=0.86, height=1.3)
        if layer.shape:
            ax.text(i, -0.75, "x".join(str(s) for s in layer.shape), ha="center", fontsize=7, color="#555555")
        if i:
            _arrow(ax, (i - 0.56, 0.2), (i - 0.44, 0.2))
    if skip_note:
        ax.text(-0.7, -1.05, skip_note, fontsize=7, color="#555555", ha="left")
    return fig


def residual_blocks_figure(blocks: Mapping[str, ResBlock]) -> Figure:
    """Fig 3.4: each residual block's body layers top to bottom, the skip connection and its scaling."""
    fig = Figure(figsize=(2.4 * len(blocks), 3.6))
    for index, (name, block) in enumerate(blocks.items()):
        ax = fig.add_subplot(1, len(blocks), index + 1)
        ax.set_xlim(-1, 1)
        ax.set_ylim(-len(block.body) - 1.6, 1)
        ax.axis("off")
        ax.set_title(name, fontsize=9)
        layers = [describe(m).split(",")[0] for m in block.body]
        if block.res_scale != 1:
            layers.append(f"x {block.res_scale:g}")
        for i, text in enumerate(layers):
            _box(ax, 0, -i, text, width=1.1, height=0.6, colour="#fde0c5" if text == "BN" else "#f0f0f0")
            if i:
                _arrow(ax, (0, -i + 0.7), (0, -i + 0.32))
        bottom = -len(layers)
        ax.text(0, bottom - 0.1, "+", ha="center", va="center", fontsize=14)
        _arrow(ax, (0, bottom + 0.7), (0, bottom + 0.12))
        _arrow(ax, (0.6, 0.3), (0.18, bottom - 0.05), rad=-0.35, colour="#2171b5")
    return fig


def chain_names(modules: pd.DataFrame) -> dict[str, list[str]]:
    """``{chain label: [module names]}`` for the x8 chain and each degraded track, as
    :func:`graspsr_lib.sr.embsr.embsr_chain` composes them from the modules named in ``modules``
    (``modules.csv`` of ``04_div2k_sr`` / ``05_ntire2018_tracks``)."""
    stand_ins = {name: name for name in modules.module}
    sequential = bool(modules.module.str.endswith("_seq").any())
    chains = {}
    for key in (8, 4, *DEGRADED_TRACKS):
        try:
            chain = embsr_chain(stand_ins, key, sequential_retraining=sequential)  # type: ignore[arg-type]
        except KeyError:
            continue
        chains[chain.name] = chain.module_names
    return chains


def embsr_chains_figure(modules: pd.DataFrame, *, simplified: bool = False) -> Figure:
    """Fig 3.1 (or Fig 1.4 with ``simplified``): one row per chain of :func:`chain_names`, a box per module
    coloured by its ``role`` in ``modules``, dashed green arrows from the parent a recycled module was
    fine-tuned from (``parent`` = the parent's ``fingerprint``)."""
    needed = {"module", "role", "network", "scale", "fingerprint", "parent"}
    if not needed <= set(modules.columns):
        raise ValueError(f"modules table lacks columns {sorted(needed - set(modules.columns))}")
    chains = chain_names(modules)
    if not chains:
        raise ValueError(f"no EMBSR chain can be composed from modules {list(modules.module)}")
    if simplified:
        chains = {label: names for label, names in chains.items() if label in ("EMBSR x8", "EMBSR mild")}
    width = max(len(names) for names in chains.values())
    rows = modules.set_index("module")
    by_fingerprint = {str(f): name for name, f in rows.fingerprint.items()}
    fig = Figure(figsize=(8.0, 1.5 * len(chains) + 0.6))
    ax = fig.add_axes((0, 0, 1, 0.92))
    ax.set_xlim(-1.2, 3.6)
    ax.set_ylim(-len(chains) + 0.4, 0.7)
    ax.axis("off")
    places: dict[str, tuple[float, float]] = {}
    for row, (label, names) in enumerate(chains.items()):
        y = -row
        ax.text(-1.15, y, label.replace("EMBSR ", "EMBSR\n"), fontsize=8, va="center")
        for col, name in enumerate(names, start=width - len(names)):
            info = rows.loc[name]
            text = f"{name}\n{info.network} x{int(info.scale)}" + ("" if simplified else f"\n{info.role}")
            _box(ax, col, y, text, width=0.8, height=0.62, colour=ROLE_COLOURS.get(str(info.role), "#f0f0f0"))
            places.setdefault(name, (col, y))
            if col > width - len(names):
                _arrow(ax, (col - 0.58, y), (col - 0.42, y))
        _arrow(ax, (width - 0.58, y), (width - 0.3, y))
        ax.text(width - 0.25, y, f"x{int(rows.loc[names].scale.prod())}", fontsize=8, va="center")
    for name, (x, y) in places.items():
        parent = rows.loc[name].parent
        if isinstance(parent, str) and parent in by_fingerprint and by_fingerprint[parent] in places:
            px, py = places[by_fingerprint[parent]]
            _arrow(ax, (px + 0.1, py - 0.32), (x - 0.1, y + 0.32), colour="#31a354", dashed=True, rad=0.15)
    long_runs = int((modules.role == "long training").sum())
    recycled = int(modules.role.astype(str).str.startswith("recycled").sum())
    fig.suptitle(f"EMBSR modules: {long_runs} long trainings, {recycled} recycled (green dashed: fine-tuned from)",
                 fontsize=9)
    return fig
