"""Every Table 2.1 row can learn: it fits 16 training images (>= 95% top-1, Jaccard 25%) within
:data:`MAX_STEPS` Adam steps at the default profile's learning rate (issue 11, item 1).

Each row as 03 defines it (``experiments.THESIS_ROWS``: backbone, input size, offset, RGB or RG-D) at width
0.125, on 16 synthetic bar images (:func:`graspsr_lib.grasp.fit_check.bar_images`), no augmentation, batches
of 8, scored on the same crops in eval mode. Before ``graspsr_lib.grasp.initialisation`` AlexNet 224 no offset
stayed at 0% (its features at init had a standard deviation of 0.02 and its rectangles zero size).
Slow: 8 trainings of up to 300 steps (marked ``slow``).
"""
from __future__ import annotations

import pytest

from graspsr_lib.grasp import experiments as ex
from graspsr_lib.grasp.fit_check import bar_images, fit_images

MAX_STEPS = 300
"""The stated budget: Adam steps (batches of 8) within which every row must fit the 16 images."""
LEARNING_RATE = 2e-3
"""The default profile's learning rate (notebooks/profiles/default.yaml, 03)."""
WIDTH = 0.125


@pytest.mark.slow
@pytest.mark.parametrize("row", ex.THESIS_ROWS, ids=[r.label() for r in ex.THESIS_ROWS])
def test_row_fits_sixteen_training_images(row: ex.RowSpec) -> None:
    images = bar_images(16, seed=0)
    result = fit_images(row.detector(WIDTH), images, steps=MAX_STEPS, learning_rate=LEARNING_RATE,
                        batch_size=8, check_every=25, target=95.0, seed=0)
    assert result.reached, f"{row.label()}: {result.final_accuracy:.0f}% after {result.steps} steps; curve {result.curve}"
