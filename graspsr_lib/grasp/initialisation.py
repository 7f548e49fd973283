"""Random initialisation of the detector's output layer and of ResNet-50's blocks (issue 11, item 1).

At the default profile of main a0bc012 (4 epochs from random weights) ResNet-50 (RGB and RG-D) and AlexNet 224
no offset stayed at the trivial baseline (0-2%) while Darknet-19 and AlexNet 360 offset learned (41-77%).
What was found, and the remedies applied by :class:`~graspsr_lib.grasp.detector.GraspDetector` and
:class:`~graspsr_lib.grasp.backbones.ResNet50` when they are built (ImageNet weights, when given, replace the
trunk's afterwards; the output layer is always fresh):

* **Direct regression started at zero size** (AlexNet 224 no offset). Without the offset the output is
  ``x = c_x + t_x``, ``w = t_w`` (cell units, :mod:`~graspsr_lib.grasp.encoding`). PyTorch's default
  initialisation let AlexNet's signal shrink by about 6 in variance at each of its seven ReLU layers (no batch
  norm): its features at initialisation have an RMS of 0.026 (Darknet-19's 0.71, ResNet-50's 1.48, measured
  at 128 px), so the random output layer predicted rectangles of about zero size at the cells' top-left
  corners. Their Jaccard index with every ground truth is 0, so the probability target was 0 everywhere, and
  the sizes had to grow to 1-3 cells by Adam steps of about the learning rate. (AlexNet 360 *with* the
  offset learned from the same features: ``t = 0`` decodes to the cell centre at the anchor's size; Adam's
  per-parameter step size makes the small feature scale itself no obstacle.) Remedy: the output layer
  starts at the prior rectangle, bias ``t_x = t_y = 0.5`` (the cell centre) and ``t_w, t_h`` =
  :data:`NO_OFFSET_PRIOR_CELLS` (the middle thesis anchor), with weights small enough
  (:data:`OUTPUT_WEIGHT_GAIN`) that every slot starts there; with the offset the bias of ``t_x .. t_h`` stays
  0 (cell centre, anchor size).
* **AlexNet's features started near zero** (both AlexNet rows). AlexNet has no batch norm, and PyTorch's
  default convolution initialisation (uniform with a third of He's variance) shrinks the signal at every ReLU
  layer: conv5's RMS at initialisation was 0.030 for a uniform [0, 1] input at 128 px. With the prior output
  layer alone, the fit check (:mod:`~graspsr_lib.grasp.fit_check`) of AlexNet 224 no offset hovered at 0-12%
  for 150 steps, reached 93.75% at step 275 and fell back to 62.5% at step 300 (constant learning rate
  2e-3). Remedy (:func:`graspsr_lib.grasp.backbones.he_initialise`): He normal initialisation of AlexNet's
  convolutions (RMS 0.2 or more); the same row then fits the 16 images in 75 steps and AlexNet 360 offset in
  100 (width 0.125, fp32, one thread).
* **The grasp probability started at 0.5 in every slot**, so the no-object term (about 1000 empty slots per
  image at 360) made up about 85% of the first losses (246 of 289 for Darknet-19 360). Its bias starts at
  ``logit(`` :data:`PRIOR_PROBABILITY` ``)`` (RetinaNet's prior) for every backbone.
* **ResNet-50**: the cause was not established by a training experiment on this project's machines (a
  training run at the default width did not fit the time of the session on the loaded 2-core machine). What
  was measured: at initialisation its output layer reads ``layer4`` directly (the thesis adds no detection
  convolutions there), non-negative features of mean 0.96 (Darknet-19's detection input: 0.36), and one
  Adam step at the default learning rate moved ``t_w, t_h`` by 0.59 on average (Darknet-19: 0.44). Applied:
  the standard remedy for training residual networks from scratch (Goyal et al. 2017, torchvision's
  ``zero_init_residual``): the last batch norm of every bottleneck starts with scale 0, so each block
  starts as the identity and the features grow as the blocks learn. Whether every row now learns is what
  ``tests/grasp/test_rows_learn.py`` (marked slow) checks.
"""
from __future__ import annotations

import math

import torch
import torch.nn as nn

from graspsr_lib.grasp.encoding import BOX_CHANNELS

OUTPUT_WEIGHT_GAIN = 0.01
"""The output layer's weights start normal with standard deviation ``OUTPUT_WEIGHT_GAIN / sqrt(fan_in)``: its
outputs start within about a hundredth of the features' RMS of the bias."""
PRIOR_PROBABILITY = 0.01
"""Grasp probability ``z = sigmoid(t_z)`` every slot starts at."""
NO_OFFSET_PRIOR_CELLS = (1.99, 1.99)
"""``(w, h)`` in cell units a no-offset predictor starts at: the middle anchor of thesis Section 2.2.2."""


def zero_init_residuals(module: nn.Module) -> int:
    """Set the scale of the last batch norm of every torchvision ``Bottleneck`` in ``module`` to 0 (each
    residual block starts as the identity); returns how many were set."""
    from torchvision.models.resnet import Bottleneck

    count = 0
    for m in module.modules():
        if isinstance(m, Bottleneck):
            nn.init.zeros_(m.bn3.weight)
            count += 1
    return count


def init_output_layer(layer: nn.Conv2d, *, num_anchors: int, channels_per_anchor: int, offset: bool) -> None:
    """Start the 1 x 1 output layer ``(A * (5 + C), F, 1, 1)`` at the prior: weights normal with std
    ``OUTPUT_WEIGHT_GAIN / sqrt(F)`` (:data:`OUTPUT_WEIGHT_GAIN`), bias per anchor ``[t_x, t_y, t_w, t_h, t_z, logits]`` = ``[0, 0, 0, 0,
    logit(p)]`` with the offset (cell centre, anchor size) and ``[0.5, 0.5, w0, h0, logit(p)]`` without
    (:data:`NO_OFFSET_PRIOR_CELLS`); angle logits 0 (uniform)."""
    expected = num_anchors * channels_per_anchor
    if layer.out_channels != expected or layer.bias is None:
        raise ValueError(f"output layer: expected a 1 x 1 convolution with bias and {expected} = {num_anchors} x "
                         f"{channels_per_anchor} outputs, got {layer}")
    with torch.no_grad():
        nn.init.normal_(layer.weight, 0.0, OUTPUT_WEIGHT_GAIN / math.sqrt(layer.in_channels))
        bias = torch.zeros(num_anchors, channels_per_anchor)
        if not offset:
            bias[:, 0:2] = 0.5
            bias[:, 2] = NO_OFFSET_PRIOR_CELLS[0]
            bias[:, 3] = NO_OFFSET_PRIOR_CELLS[1]
        bias[:, BOX_CHANNELS - 1] = math.log(PRIOR_PROBABILITY / (1.0 - PRIOR_PROBABILITY))
        layer.bias.copy_(bias.reshape(-1))
