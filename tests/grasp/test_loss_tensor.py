"""The loss (host targets on a CPU, tensor code elsewhere: torch Jaccard on the device, the batch's ignore rule
at once; both compared here) against the former numpy loss (``tests/grasp/reference_loss.py``, main a0bc012) and the torch Jaccard against the metric's."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from graspsr_lib.grasp.encoding import THESIS_ANCHORS, encode_targets
from graspsr_lib.grasp.jaccard_torch import grasp_corners, jaccard_corners, jaccard_grasps
from graspsr_lib.grasp.encoding import decode_boxes
from graspsr_lib.grasp.loss import LossConfig, grasp_loss, probability_targets
from graspsr_lib.grasp.rectangles import grasp_to_corners, jaccard
from tests.grasp import reference_loss


def _random_grasps(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.column_stack([rng.uniform(0, 40, n), rng.uniform(0, 40, n), rng.uniform(-np.pi, np.pi, n),
                            rng.uniform(0, 20, n), rng.uniform(0, 12, n)])


def test_torch_jaccard_equals_the_metric_jaccard() -> None:
    rng = np.random.default_rng(0)
    a = _random_grasps(rng, 3000)
    b = a.copy()
    b[:1000] = _random_grasps(rng, 1000)  # unrelated pairs
    b[1000:2000, :2] += rng.uniform(-4, 4, (1000, 2))  # overlapping pairs
    b[1000:2000, 2] += rng.uniform(-0.5, 0.5, 1000)
    b[2000:2100] = a[2000:2100]  # identical: every edge collinear, the careful path
    b[2100:2200, 0] += b[2100:2200, 3]  # sharing an edge (theta 0 below), touching from outside
    a[2100:2200, 2] = b[2100:2200, 2] = 0.0
    a[2200:2300, 3] = 0.0  # zero-area
    expected = jaccard(grasp_to_corners(a), grasp_to_corners(b))
    got = jaccard_grasps(torch.as_tensor(a), torch.as_tensor(b)).numpy()
    assert np.allclose(got, expected, atol=1e-9, rtol=0)
    assert np.allclose(got[2000:2100], 1.0) and np.allclose(got[2100:2200], 0.0, atol=1e-9)
    assert np.all(got[2200:2300] == 0.0)
    assert np.allclose(grasp_corners(torch.as_tensor(a)).numpy(), grasp_to_corners(a))
    with pytest.raises(ValueError, match=r"expected corners \(n, 4, 2\) of the same n"):
        jaccard_corners(torch.zeros(3, 4, 2), torch.zeros(2, 4, 2))


@pytest.mark.parametrize("offset", [True, False])
def test_tensor_loss_equals_the_former_loss(offset: bool) -> None:
    rng = np.random.default_rng(3 + offset)
    generator = torch.Generator().manual_seed(5)
    anchors = THESIS_ANCHORS if offset else None
    ignored_total = 0
    for trial in range(6):
        n, grid = int(rng.integers(1, 5)), (5, 6)
        batch = []
        for _ in range(n):
            m = int(rng.integers(0, 6))
            grasps = np.column_stack([rng.uniform(0, 190, m), rng.uniform(0, 150, m), rng.uniform(0, np.pi, m),
                                      rng.uniform(20, 100, m), rng.uniform(10, 60, m)])
            batch.append(grasps)
        targets = encode_targets(batch, grid, 32.0, offset=offset, anchors=anchors)
        a_count = 7 if offset else 1
        raw = torch.randn(n, a_count, 23, *grid, generator=generator)
        if not offset:  # direct regression: sizes of 1-3 cells, centres near the cells'
            raw[:, :, 2:4] = 1.0 + 2.0 * torch.rand(n, 1, 2, *grid, generator=generator)
            raw[:, :, 0:2] = torch.rand(n, 1, 2, *grid, generator=generator)
        for config in (LossConfig(), LossConfig(noobj_ignore_jaccard=0.2), LossConfig(noobj_ignore_jaccard=None)):
            new_raw, old_raw = raw.clone().requires_grad_(), raw.clone().requires_grad_()
            new = grasp_loss(new_raw, targets, config)
            old = reference_loss.grasp_loss(old_raw, targets, config)
            assert new.n_matched == old.n_matched and new.n_ignored == old.n_ignored, (trial, config)
            ignored_total += old.n_ignored
            for name in ("xy", "wh", "probability", "angle_class", "no_object"):
                assert getattr(new, name) == pytest.approx(getattr(old, name), rel=1e-6, abs=1e-9), name
            assert float(new.total.detach()) == pytest.approx(float(old.total.detach()), rel=1e-6)
            new.total.backward()
            old.total.backward()
            # the tensor code (what a GPU runs) gives the host's targets, here on CPU tensors
            boxes = decode_boxes(raw, offset=offset, anchors=anchors)
            z_device, ignored_device = probability_targets(raw, boxes, targets, config, on_device=True)
            z_host, ignored_host = probability_targets(raw, boxes, targets, config, on_device=False)
            assert torch.allclose(z_device, z_host, atol=1e-6) and torch.equal(ignored_device, ignored_host)
            assert torch.allclose(new_raw.grad, old_raw.grad, rtol=1e-5, atol=1e-7)
    assert ignored_total > 0, "the random batches must exercise the ignore rule"
