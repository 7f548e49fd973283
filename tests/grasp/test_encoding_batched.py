"""The batched ``encode_targets`` gives exactly the targets (and so the losses) of the former per-ground-truth loop
on random batches (collisions, ties, off-grid ground truths, empty images, corners or grasps, both
assignments, with and without the offset)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from graspsr_lib.grasp.encoding import THESIS_ANCHORS, encode_targets
from graspsr_lib.grasp.rectangles import grasp_to_corners
from tests.grasp.reference_encoding import encode_targets_loop


def _random_batch(rng: np.random.Generator, n: int, size: int) -> list[np.ndarray]:
    batch = []
    for _ in range(n):
        m = int(rng.integers(0, 9))
        grasps = np.column_stack([rng.uniform(-20, size + 20, m), rng.uniform(-20, size + 20, m),
                                  rng.uniform(-4, 4, m), rng.uniform(0, 120, m), rng.uniform(0, 60, m)])
        if m >= 2 and rng.random() < 0.5:  # a collision: one ground truth repeated (an exact tie) or moved a little
            grasps[1] = grasps[0] if rng.random() < 0.5 else grasps[0] + [1.0, 1.0, 0.1, 5.0, 2.0]
        if m >= 3 and rng.random() < 0.3:
            grasps[2, 3] = 0.0  # zero opening: shape IoU 0 with every anchor
        batch.append(grasp_to_corners(grasps) if rng.random() < 0.5 else grasps)
    return batch


def _assert_same(a, b) -> None:
    for name in ("mask", "boxes", "theta", "angle_class"):
        assert torch.equal(getattr(a, name), getattr(b, name)), name
    assert len(a.image_grasps) == len(b.image_grasps)
    for x, y in zip(a.image_grasps, b.image_grasps):
        np.testing.assert_array_equal(x, y)
    for name in ("n_ground_truths", "n_outside", "n_unassigned", "stride", "offset", "assignment", "n_angle_classes"):
        assert getattr(a, name) == getattr(b, name), name


@pytest.mark.parametrize("offset", [True, False])
@pytest.mark.parametrize("assignment", ["best_anchor", "cell"])
def test_batched_encoding_matches_the_loop(offset: bool, assignment: str) -> None:
    rng = np.random.default_rng(11 + offset + 2 * (assignment == "cell"))
    anchors = THESIS_ANCHORS if offset else None
    collisions = 0
    for trial in range(40):
        size = int(rng.choice([224, 360]))
        grid = (-(-size // 32), -(-size // 32))
        batch = _random_batch(rng, int(rng.integers(1, 9)), size)
        fast = encode_targets(batch, grid, 32, offset=offset, anchors=anchors, assignment=assignment)
        slow = encode_targets_loop(batch, grid, 32, offset=offset, anchors=anchors, assignment=assignment)
        _assert_same(fast, slow)
        collisions += slow.n_unassigned
    assert collisions > 0, "the random batches must exercise the collision rule"


def test_batched_encoding_of_an_empty_batch_and_of_images_without_grasps() -> None:
    for batch in ([], [np.zeros((0, 5)), np.zeros((0, 4, 2))]):
        fast = encode_targets(batch, (7, 7), 32, offset=True, anchors=THESIS_ANCHORS)
        slow = encode_targets_loop(batch, (7, 7), 32, offset=True, anchors=THESIS_ANCHORS)
        _assert_same(fast, slow)
        assert not fast.mask.any() and fast.mask.shape == (len(batch), 7, 7, 7)


def test_batched_encoding_gives_the_losses_of_the_former_code() -> None:
    from graspsr_lib.grasp.loss import LossConfig, grasp_loss

    rng = np.random.default_rng(5)
    torch.manual_seed(5)
    ignored = 0
    for offset, assignment in ((True, "best_anchor"), (True, "cell"), (False, "best_anchor")):
        config = LossConfig(assignment=assignment)
        anchors = THESIS_ANCHORS if offset else None
        a = 7 if offset else 1
        batch = _random_batch(rng, 6, 360)
        raw = torch.randn(6, a, 5 + 18, 12, 12)
        fast = grasp_loss(raw, encode_targets(batch, (12, 12), 32, offset=offset, anchors=anchors,
                                              assignment=assignment), config)
        slow = grasp_loss(raw, encode_targets_loop(batch, (12, 12), 32, offset=offset, anchors=anchors,
                                                   assignment=assignment), config)
        assert torch.equal(fast.total, slow.total)
        assert fast._replace(total=None) == slow._replace(total=None)
        ignored += slow.n_ignored
    assert ignored > 0, "the batches must exercise the ignore rule inside the loss"
