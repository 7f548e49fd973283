"""Backbones of the FCNN grasp detector (thesis Section 2.2.4) and their ImageNet weights.

Three feature networks, each ending at stride 32 with ``ceil(H / 32) x ceil(W / 32)`` cells, so any
input of at least 32 x 32 pixels works:

* **AlexNet** (torchvision layout, ``features.*`` names): its fully connected layers fc6 and fc7
  become 1 x 1 convolutions (256 -> 4096 -> 4096, ReLU; fresh weights, since fc6 read a 6 x 6 map);
  fc8 is the detector's 1 x 1 output layer. No skip connection (the thesis added none). To give the
  same grid as the others, conv1 is padded by 5 instead of 2 and the three max-pools by 1: the
  parameters are unchanged (ImageNet weights load), but torchvision's arithmetic would give 6 x 6 cells
  at 224 and 10 x 10 at 360, an uneven grid of 36-37 pixel cells.
* **Darknet-19** (written here, YOLO9000 layout): conv 1-18 of the classifier (3 x 3 / 1 x 1
  convolutions without bias, batch norm, leaky ReLU 0.1; 2 x 2 max-pools, ceil mode as in Darknet),
  the classifier's 1 x 1 x 1000 layer removed, then YOLO9000's detection layers: two 3 x 3 x 1024
  convolutions, the passthrough layer from the final 3 x 3 x 512 layer (conv 13, stride 16) through a
  1 x 1 x 64 convolution and space-to-depth, concatenated before the third 3 x 3 x 1024 convolution
  (the second to last convolutional layer, Fig. 2.3), then the 1 x 1 output layer.
* **ResNet-50** (torchvision's ``Bottleneck`` blocks and names): its only max-pool follows conv1, so
  "the convolutional layer right before the last max pooling layer" is read as the last layer before
  the final downsampling: the output of ``layer3`` (stride 16) passes through a 1 x 1 x 64
  convolution (batch norm, ReLU) and space-to-depth and is concatenated with ``layer4`` straight into
  the detection layer, the 1 x 1 convolution that replaces the fc layer.

Space-to-depth is ``pixel_unshuffle(2)`` (a stride-16 map of odd size is zero-padded at the bottom/right
first: at 360 the 23 x 23 map becomes 12 x 12). Darknet's ``reorg`` orders the channels differently,
which only permutes the input channels of the freshly initialised next convolution.

``width_mult`` scales every channel count (at least :data:`MIN_CHANNELS`) for CPU profiles. ImageNet
weights load only at width 1.0, from local files (never downloaded): torchvision checkpoints
(``alexnet-owt-7be5be79.pth``, ``resnet50-0676ba61.pth`` or ``resnet50-11ad3fa6.pth``, whose names
embed the first 8 hex digits of their sha256) and Darknet's ``.weights`` binary (``darknet19.weights``,
``darknet19_448.weights`` or the ``darknet19_448.conv.23`` cut).
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from torchvision.models.resnet import Bottleneck

from graspsr_lib import paths
from graspsr_lib.common.checkpoints import safe_load
from graspsr_lib.common.provenance import sha256_file
from graspsr_lib.grasp.initialisation import zero_init_residuals

BACKBONES: tuple[str, ...] = ("alexnet", "darknet19", "resnet50")
MIN_CHANNELS = 4
"""Smallest channel count a width multiplier may give."""
PASSTHROUGH_CHANNELS = 64
"""Channels of the 1 x 1 convolution on the stride-16 map before space-to-depth (YOLO9000's ``yolo-voc.cfg``)."""

TORCHVISION_CHECKPOINTS: dict[str, tuple[str, ...]] = {
    "alexnet": ("alexnet-owt-7be5be79.pth",),
    "resnet50": ("resnet50-0676ba61.pth", "resnet50-11ad3fa6.pth"),
}
"""Published torchvision ImageNet checkpoints (IMAGENET1K_V1, and V2 for ResNet-50); the hex in each
name is the prefix of its sha256 (what ``torch.hub`` checks)."""
TORCHVISION_URL = "https://download.pytorch.org/models/"
DARKNET_CHECKPOINTS: tuple[str, ...] = ("darknet19.weights", "darknet19_448.weights", "darknet19_448.conv.23")
"""Darknet-19 ImageNet weights in Darknet's format (pjreddie.com/darknet/imagenet); no hash is published
for them, so the file's layout is checked and its sha256 recorded (or checked against ``expected_sha256``)."""
DARKNET_URL = "https://pjreddie.com/media/files/"
DARKNET_CLASSES = 1000
"""Outputs of the Darknet-19 classifier layer (a 1 x 1 convolution with bias, no batch norm)."""
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
"""torchvision's input normalisation (its checkpoints expect it; Darknet's take RGB in [0, 1] as is)."""

_HASH_IN_NAME = re.compile(r"-([a-f0-9]{8,})\.")


def scaled_channels(channels: int, width_mult: float) -> int:
    """``round(channels * width_mult)``, at least :data:`MIN_CHANNELS`."""
    return max(MIN_CHANNELS, int(round(channels * width_mult)))


def check_width(width_mult: float) -> float:
    """``width_mult`` as a float in ``(0, 1]``; ``ValueError`` otherwise."""
    if not (isinstance(width_mult, (int, float)) and 0 < width_mult <= 1):
        raise ValueError(f"width_mult: expected a channel multiplier in (0, 1], got {width_mult!r}")
    return float(width_mult)


def space_to_depth(x: torch.Tensor, block: int = 2) -> torch.Tensor:
    """``(N, C, H, W)`` -> ``(N, C * block**2, ceil(H / block), ceil(W / block))``, zero-padding odd sizes."""
    pad_h, pad_w = (-x.shape[-2]) % block, (-x.shape[-1]) % block
    if pad_h or pad_w:
        x = F.pad(x, (0, pad_w, 0, pad_h))
    if x.shape[0] == 0:  # pixel_unshuffle keeps the shape of an empty batch (torch 2.14); same layout by hand
        n, c, h, w = x.shape
        return (x.reshape(n, c, h // block, block, w // block, block).permute(0, 1, 3, 5, 2, 4)
                .reshape(n, c * block * block, h // block, w // block))
    return F.pixel_unshuffle(x, block)


class ConvBNLeaky(nn.Sequential):
    """Darknet's convolution: ``k x k`` conv without bias ("same" padding), batch norm, leaky ReLU 0.1."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(in_channels, out_channels, kernel_size, padding=kernel_size // 2, bias=False)
        self.bn = nn.BatchNorm2d(out_channels)
        self.act = nn.LeakyReLU(0.1, inplace=True)


DARKNET19_LAYOUT: tuple[tuple[tuple[int, int], ...], ...] = (
    ((32, 3),),
    ((64, 3),),
    ((128, 3), (64, 1), (128, 3)),
    ((256, 3), (128, 1), (256, 3)),
    ((512, 3), (256, 1), (512, 3), (256, 1), (512, 3)),
    ((1024, 3), (512, 1), (1024, 3), (512, 1), (1024, 3)),
)
"""Darknet-19's convolutions 1-18 as (filters, size), grouped between its five max-pools."""


class Darknet19(nn.Module):
    """Darknet-19 convolutions 1-18. ``forward(x)`` -> (conv 13 at stride 16, conv 18 at stride 32)."""

    def __init__(self, width_mult: float = 1.0, in_channels: int = 3) -> None:
        super().__init__()
        stages: list[list[nn.Module]] = []
        channels = in_channels
        for index, group in enumerate(DARKNET19_LAYOUT):
            layers: list[nn.Module] = [nn.MaxPool2d(2, 2, ceil_mode=True)] if index else []
            for filters, size in group:
                out = scaled_channels(filters, width_mult)
                layers.append(ConvBNLeaky(channels, out, size))
                channels = out
            stages.append(layers)
        self.stride16 = nn.Sequential(*[layer for stage in stages[:5] for layer in stage])
        self.stride32 = nn.Sequential(*stages[5])
        self.fine_channels = scaled_channels(512, width_mult)
        self.out_channels = channels

    def convs(self) -> list[ConvBNLeaky]:
        """The 18 convolutions in Darknet's file order."""
        return [m for m in self.modules() if isinstance(m, ConvBNLeaky)]

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        fine = self.stride16(x)
        return fine, self.stride32(fine)


class ResNet50(nn.Module):
    """torchvision's ResNet-50 without avgpool and fc, channels scaled by ``width_mult``.

    At width 1.0 its ``state_dict`` is torchvision ``resnet50()``'s less ``fc.*``. ``forward(x)`` ->
    (``layer3`` at stride 16, ``layer4`` at stride 32).
    """

    def __init__(self, width_mult: float = 1.0, in_channels: int = 3) -> None:
        super().__init__()
        stem = scaled_channels(64, width_mult)
        self.conv1 = nn.Conv2d(in_channels, stem, kernel_size=7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(stem)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        self._inplanes = stem
        self.layer1 = self._make_layer(scaled_channels(64, width_mult), 3, stride=1)
        self.layer2 = self._make_layer(scaled_channels(128, width_mult), 4, stride=2)
        self.layer3 = self._make_layer(scaled_channels(256, width_mult), 6, stride=2)
        self.fine_channels = self._inplanes
        self.layer4 = self._make_layer(scaled_channels(512, width_mult), 3, stride=2)
        self.out_channels = self._inplanes
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
        zero_init_residuals(self)  # every block starts as the identity (see grasp.initialisation)

    def _make_layer(self, planes: int, blocks: int, stride: int) -> nn.Sequential:
        out = planes * Bottleneck.expansion
        downsample = None
        if stride != 1 or self._inplanes != out:
            downsample = nn.Sequential(
                nn.Conv2d(self._inplanes, out, kernel_size=1, stride=stride, bias=False), nn.BatchNorm2d(out)
            )
        layers = [Bottleneck(self._inplanes, planes, stride, downsample)]
        self._inplanes = out
        layers += [Bottleneck(out, planes) for _ in range(1, blocks)]
        return nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        fine = self.layer3(self.layer2(self.layer1(x)))
        return fine, self.layer4(fine)


def he_initialise(module: nn.Module) -> int:
    """He (Kaiming) normal initialisation of every convolution in ``module``: weights ``N(0, 2 / fan_in)``, biases 0;
    returns how many were set. For AlexNet, which has no batch norm: PyTorch's default (uniform, gain
    ``1 / sqrt(3)`` of He's) shrinks the signal's variance about 3-6 times at each ReLU layer, so its features at
    initialisation were near zero (see :mod:`graspsr_lib.grasp.initialisation`). ImageNet weights, when given,
    replace these afterwards."""
    count = 0
    for m in module.modules():
        if isinstance(m, nn.Conv2d):
            nn.init.kaiming_normal_(m.weight, mode="fan_in", nonlinearity="relu")
            if m.bias is not None:
                nn.init.zeros_(m.bias)
            count += 1
    return count


class AlexNet(nn.Module):
    """torchvision's AlexNet ``features`` (same names and parameters), padded for a ceil(H / 32) grid.

    ``forward(x)`` -> (``None``: no skip connection, the conv5 map after the last pool at stride 32).
    """

    def __init__(self, width_mult: float = 1.0, in_channels: int = 3) -> None:
        super().__init__()
        c1, c2, c3, c4 = (scaled_channels(c, width_mult) for c in (64, 192, 384, 256))
        self.features = nn.Sequential(
            nn.Conv2d(in_channels, c1, kernel_size=11, stride=4, padding=5),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(kernel_size=3, stride=2, padding=1),
            nn.Conv2d(c1, c2, kernel_size=5, padding=2),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(kernel_size=3, stride=2, padding=1),
            nn.Conv2d(c2, c3, kernel_size=3, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(c3, c4, kernel_size=3, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(c4, c4, kernel_size=3, padding=1),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(kernel_size=3, stride=2, padding=1),
        )
        self.fine_channels = 0
        self.out_channels = c4
        he_initialise(self.features)

    def forward(self, x: torch.Tensor) -> tuple[None, torch.Tensor]:
        return None, self.features(x)


class FeatureNetwork(nn.Module):
    """Backbone trunk (the ImageNet part) plus the detection layers before the 1 x 1 output layer.

    ``forward(x (N, 3, H, W))`` -> features ``(N, out_channels, ceil(H / 32), ceil(W / 32))``.
    ``passthrough`` is ``None`` for AlexNet.
    """

    def __init__(
        self,
        name: str,
        trunk: nn.Module,
        neck: nn.Module,
        passthrough: nn.Module | None,
        fuse: nn.Module,
        out_channels: int,
    ) -> None:
        super().__init__()
        self.name = name
        self.trunk = trunk
        self.neck = neck
        self.passthrough = passthrough
        self.fuse = fuse
        self.out_channels = out_channels

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        fine, coarse = self.trunk(x)
        y = self.neck(coarse)
        if self.passthrough is not None:
            y = torch.cat([space_to_depth(self.passthrough(fine)), y], dim=1)
        return self.fuse(y)


def build_features(name: str, width_mult: float = 1.0) -> FeatureNetwork:
    """The feature network of backbone ``name`` (one of :data:`BACKBONES`) at ``width_mult``."""
    width_mult = check_width(width_mult)
    wide = scaled_channels(1024, width_mult)
    skip = scaled_channels(PASSTHROUGH_CHANNELS, width_mult)
    if name == "darknet19":
        trunk = Darknet19(width_mult)
        neck = nn.Sequential(ConvBNLeaky(trunk.out_channels, wide, 3), ConvBNLeaky(wide, wide, 3))
        passthrough = ConvBNLeaky(trunk.fine_channels, skip, 1)
        fuse = ConvBNLeaky(wide + 4 * skip, wide, 3)
        return FeatureNetwork(name, trunk, neck, passthrough, fuse, wide)
    if name == "resnet50":
        trunk = ResNet50(width_mult)
        passthrough = nn.Sequential(
            nn.Conv2d(trunk.fine_channels, skip, kernel_size=1, bias=False), nn.BatchNorm2d(skip), nn.ReLU(inplace=True)
        )
        return FeatureNetwork(name, trunk, nn.Identity(), passthrough, nn.Identity(), trunk.out_channels + 4 * skip)
    if name == "alexnet":
        trunk = AlexNet(width_mult)
        hidden = scaled_channels(4096, width_mult)
        neck = nn.Sequential(
            nn.Conv2d(trunk.out_channels, hidden, kernel_size=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(hidden, hidden, kernel_size=1),
            nn.ReLU(inplace=True),
        )
        return FeatureNetwork(name, trunk, neck, None, nn.Identity(), hidden)
    raise ValueError(f"backbone: expected one of {BACKBONES}, got {name!r}")


def input_normalisation(name: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Per-channel ``(mean, std)`` applied to inputs in [0, 1]: ImageNet's for the torchvision backbones,
    none (0, 1) for Darknet-19. For RG-D the third pair applies to the depth channel."""
    if name == "darknet19":
        return (0.0, 0.0, 0.0), (1.0, 1.0, 1.0)
    return IMAGENET_MEAN, IMAGENET_STD


class DarknetWeights(NamedTuple):
    """A Darknet ``.weights`` file: header ``major.minor.revision``, images ``seen``, and the float32 values."""

    major: int
    minor: int
    revision: int
    seen: int
    values: np.ndarray


def read_darknet_weights(path: Path) -> DarknetWeights:
    """Read Darknet's binary weights format (little-endian, as ``darknet/src/parser.c`` writes it).

    Header: ``int32 major, minor, revision``, then ``seen`` as ``uint64`` when
    ``major * 10 + minor >= 2`` (and both < 1000), else ``int32``; then every layer's float32 values.
    """
    path = Path(path)
    data = path.read_bytes()
    if len(data) < 16:
        raise ValueError(f"{path}: {len(data)} bytes is too short for a Darknet .weights header (16 or 20 bytes)")
    major, minor, revision = (int(v) for v in np.frombuffer(data, dtype="<i4", count=3))
    if major * 10 + minor >= 2 and major < 1000 and minor < 1000:
        seen, start = int(np.frombuffer(data, dtype="<u8", count=1, offset=12)[0]), 20
    else:
        seen, start = int(np.frombuffer(data, dtype="<i4", count=1, offset=12)[0]), 16
    if (len(data) - start) % 4:
        raise ValueError(
            f"{path}: {len(data) - start} bytes after the {start}-byte header (version {major}.{minor}.{revision}) "
            "is not a whole number of float32 values; expected a Darknet .weights file"
        )
    values = np.frombuffer(data, dtype="<f4", offset=start).astype(np.float32)
    return DarknetWeights(major, minor, revision, seen, values)


def darknet19_value_counts(trunk: Darknet19) -> tuple[int, int]:
    """Float32 values of conv 1-18 (biases, BN scales, means, variances, weights) and of the
    1000-class classifier layer (biases, weights) for ``trunk``'s channel counts."""
    convs = sum(4 * layer.conv.out_channels + layer.conv.weight.numel() for layer in trunk.convs())
    return convs, DARKNET_CLASSES * (1 + trunk.out_channels)


def load_darknet19_weights(trunk: Darknet19, path: Path) -> DarknetWeights:
    """Copy a Darknet-19 ``.weights`` file into ``trunk`` (any width whose channel counts match the file).

    Per convolution, in order: ``n`` BN biases (beta), ``n`` BN scales (gamma), ``n`` rolling means,
    ``n`` rolling variances, then the ``n x c x k x k`` weights (same order as PyTorch's). The file must
    hold exactly conv 1-18 (the ``.conv.23`` cut) or conv 1-18 and the classifier, which is skipped.
    """
    weights = read_darknet_weights(path)
    convs, classifier = darknet19_value_counts(trunk)
    total = len(weights.values)
    if total not in (convs, convs + classifier):
        raise ValueError(
            f"{path}: holds {total} float32 values after its header; expected {convs} (Darknet-19 conv 1-18) "
            f"or {convs + classifier} (with the {DARKNET_CLASSES}-class classifier) for this network"
        )
    position = 0
    with torch.no_grad():
        for layer in trunk.convs():
            n = layer.conv.out_channels
            for target in (layer.bn.bias, layer.bn.weight, layer.bn.running_mean, layer.bn.running_var):
                target.copy_(torch.from_numpy(weights.values[position : position + n]))
                position += n
            count = layer.conv.weight.numel()
            chunk = weights.values[position : position + count]
            layer.conv.weight.copy_(torch.from_numpy(chunk.reshape(layer.conv.weight.shape)))
            position += count
    return weights


def _torchvision_state(name: str, path: Path) -> dict[str, torch.Tensor]:
    """The trunk's part of a torchvision ImageNet checkpoint (``features.*`` / all but ``fc.*``)."""
    state = safe_load(path, f"torchvision's {name} ImageNet state dict")
    if not isinstance(state, dict):
        raise ValueError(f"{path}: expected a torchvision {name} state dict, got {type(state).__name__}")
    if name == "alexnet":
        return {k: v for k, v in state.items() if k.startswith("features.")}
    return {k: v for k, v in state.items() if not k.startswith("fc.")}


def _check_hash(name: str, path: Path, digest: str, expected_sha256: str | None) -> str:
    """What the sha256 was checked against; ``ValueError`` when it does not match."""
    if expected_sha256 is not None:
        expected = expected_sha256.lower()
        if len(expected) < 8 or not digest.startswith(expected):
            raise ValueError(f"{path}: sha256 is {digest}; expected {expected_sha256} (expected_sha256)")
        return f"expected_sha256 {expected}"
    if name == "darknet19":
        return "none published: layout checked, sha256 recorded"
    prefixes = {_HASH_IN_NAME.search(f).group(1): f for f in TORCHVISION_CHECKPOINTS[name]}  # type: ignore[union-attr]
    for prefix, filename in prefixes.items():
        if digest.startswith(prefix):
            return f"published prefix {prefix} ({filename})"
    published = ", ".join(f"{p} ({f})" for p, f in prefixes.items())
    raise ValueError(
        f"{path}: sha256 is {digest}; expected one starting with {published}, torchvision's published {name} "
        "ImageNet weights. Pass expected_sha256 to use another file deliberately"
    )


def load_imagenet_weights(
    features: FeatureNetwork, path: Path, *, width_mult: float, expected_sha256: str | None = None
) -> dict[str, Any]:
    """Load local ImageNet weights into ``features.trunk``; nothing is ever downloaded.

    Args:
        features: from :func:`build_features`; only its trunk is loaded (the detection layers stay fresh).
        path: a torchvision checkpoint (AlexNet, ResNet-50) or a Darknet ``.weights`` file (Darknet-19).
        width_mult: must be 1.0: the published weights exist only at full width.
        expected_sha256: hex digest (or a prefix of at least 8 digits) the file must have; by default
            torchvision files must match a published prefix (:data:`TORCHVISION_CHECKPOINTS`) and Darknet
            files, for which none is published, only their layout.

    Returns:
        provenance ``{"backbone", "path", "sha256", "checked_against", "format"}`` to record with results.
    """
    name = features.name
    if width_mult != 1.0:
        raise ValueError(
            f"pretrained: ImageNet weights for {name} exist only at full width; expected width_mult=1.0, "
            f"got {width_mult}"
        )
    path = Path(path).expanduser()
    if not path.is_file():
        names = DARKNET_CHECKPOINTS if name == "darknet19" else TORCHVISION_CHECKPOINTS[name]
        url = DARKNET_URL if name == "darknet19" else TORCHVISION_URL
        raise FileNotFoundError(
            f"pretrained: no file at {path}; expected a local copy of the {name} ImageNet weights "
            f"({' or '.join(names)}, published under {url}). Nothing is downloaded: fetch it yourself, "
            "or pass pretrained=None to train from scratch"
        )
    digest = sha256_file(path)
    checked = _check_hash(name, path, digest, expected_sha256)
    if name == "darknet19":
        weights = load_darknet19_weights(features.trunk, path)  # type: ignore[arg-type]
        file_format = f"darknet .weights v{weights.major}.{weights.minor}.{weights.revision}"
    else:
        state = _torchvision_state(name, path)
        try:
            features.trunk.load_state_dict(state, strict=True)
        except RuntimeError as error:
            raise ValueError(f"{path}: not torchvision {name} ImageNet weights: {error}") from None
        file_format = "torchvision state dict"
    return {
        "backbone": name,
        "path": paths.display_path(path),
        "sha256": digest,
        "checked_against": checked,
        "format": file_format,
    }
