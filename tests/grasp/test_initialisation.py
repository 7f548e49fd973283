"""The detector's random initialisation: the causes that kept rows at the trivial baseline, each pinned.

Every test here failed on the initialisation of main a0bc012 (PyTorch's defaults): a no-offset detector
predicted rectangles of about zero size at the cells' corners, every slot started at grasp probability 0.5,
and ResNet-50's residual branches were live.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from graspsr_lib.grasp.detector import build_detector
from graspsr_lib.grasp.encoding import THESIS_ANCHORS
from graspsr_lib.grasp.initialisation import NO_OFFSET_PRIOR_CELLS, PRIOR_PROBABILITY, init_output_layer


def _inputs(size: int, n: int = 2) -> torch.Tensor:
    return torch.rand(n, 3, size, size, generator=torch.Generator().manual_seed(0))


@pytest.mark.parametrize("backbone", ["alexnet", "darknet19", "resnet50"])
def test_no_offset_predictions_start_at_the_prior_rectangle(backbone: str) -> None:
    torch.manual_seed(0)
    model = build_detector(backbone, input_size=96, width_mult=0.125, offset=False).eval()
    with torch.no_grad():
        raw = model(_inputs(96))
    decoded = model.decode(raw)
    grasps = decoded.grasps.reshape(2, 3, 3, 5).double()
    centres = (torch.arange(3, dtype=torch.float64) + 0.5) * 32
    # in pixels (32 per cell): centres near the cells' centres, sizes near the prior (formerly: ~0 at the corner)
    assert float((grasps[..., 0] - centres.view(1, 1, 3)).abs().median()) < 8.0
    assert float((grasps[..., 1] - centres.view(1, 3, 1)).abs().median()) < 8.0
    for channel, prior in ((3, NO_OFFSET_PRIOR_CELLS[0]), (4, NO_OFFSET_PRIOR_CELLS[1])):
        assert abs(float(grasps[..., channel].median()) / (32 * prior) - 1.0) < 0.2
    assert abs(float(decoded.probability.median()) / PRIOR_PROBABILITY - 1.0) < 0.5


def test_offset_predictions_start_at_the_anchors() -> None:
    torch.manual_seed(0)
    model = build_detector("darknet19", input_size=96, width_mult=0.125).eval()
    with torch.no_grad():
        raw = model(_inputs(96))
    sizes = model.decode(raw).grasps.reshape(2, 7, 9, 5)[..., 3:]  # (N, A, cells, [w, h])
    expected = torch.tensor(THESIS_ANCHORS * 32, dtype=torch.float32).view(1, 7, 1, 2)
    assert float((sizes / expected - 1.0).abs().median()) < 0.2


def test_resnet50_blocks_start_as_the_identity() -> None:
    torch.manual_seed(0)
    model = build_detector("resnet50", input_size=96, width_mult=0.125)
    blocks = [m for m in model.modules() if type(m).__name__ == "Bottleneck"]
    assert len(blocks) == 16
    assert all(float(b.bn3.weight.detach().abs().max()) == 0.0 for b in blocks)
    block = blocks[1]  # no downsample: the block is exactly ReLU(identity) at initialisation
    x = torch.rand(1, block.conv1.in_channels, 8, 8)
    block.eval()
    with torch.no_grad():
        assert torch.equal(block(x), torch.relu(x))


def test_output_layer_refuses_a_layer_of_another_shape() -> None:
    with pytest.raises(ValueError, match=r"expected a 1 x 1 convolution with bias and 161 = 7 x 23 outputs"):
        init_output_layer(torch.nn.Conv2d(8, 160, 1), num_anchors=7, channels_per_anchor=23, offset=True)


def test_prior_probability_bias_is_its_logit() -> None:
    layer = torch.nn.Conv2d(8, 23, 1)
    init_output_layer(layer, num_anchors=1, channels_per_anchor=23, offset=False)
    assert math.isclose(float(torch.sigmoid(layer.bias[4])), PRIOR_PROBABILITY, rel_tol=1e-5)
    assert np.allclose(layer.bias[:4].detach().numpy(), [0.5, 0.5, *NO_OFFSET_PRIOR_CELLS])
    assert float(layer.bias[5:].abs().max()) == 0.0


def test_alexnet_features_keep_the_signal_at_initialisation() -> None:
    """He initialisation: AlexNet's conv5 features at initialisation keep an RMS of the order of the input's
    (PyTorch's default left 0.026 at 128 px, so the 224 no-offset row needed all 300 steps of the fit check
    and oscillated, against 75 with He's). Pinned: RMS >= 0.2 for a uniform [0, 1] input."""
    from graspsr_lib.grasp.backbones import AlexNet

    torch.manual_seed(0)
    trunk = AlexNet(width_mult=0.25).eval()
    with torch.no_grad():
        _, features = trunk(_inputs(128))
    rms = float(features.pow(2).mean().sqrt())
    assert rms >= 0.2, f"AlexNet conv5 RMS at initialisation {rms:.3f}: the signal shrank through the ReLU layers"
