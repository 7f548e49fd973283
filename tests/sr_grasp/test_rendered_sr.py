"""The rendered SR modules never see a test image or a test object."""
from __future__ import annotations

import numpy as np
import pytest

from graspsr_lib.grasp.training import LoadedImage
from graspsr_lib.sr_grasp import rendered_sr


def _image(image_id: int, object_id: int) -> LoadedImage:
    rgb = np.full((480, 640, 3), image_id % 256, np.uint8)
    return LoadedImage(image_id, object_id, rgb, np.zeros((480, 640), np.float32), np.zeros((0, 4, 2)),
                       np.zeros((0, 4, 2)))


def test_training_set_is_the_crops_of_train_then_validation() -> None:
    hr = rendered_sr.rendered_hr_set([_image(1, 10), _image(2, 11)], [_image(3, 12)], [_image(4, 13)])
    assert hr.names == ["rendered_1", "rendered_2", "rendered_3"]  # validation last (held apart)
    assert all(image.shape == (360, 360, 3) for image in hr.images.values())


@pytest.mark.parametrize("test", [[_image(2, 99)], [_image(77, 11)]], ids=["same image", "same object"])
def test_a_test_image_or_object_is_refused(test: list[LoadedImage]) -> None:
    with pytest.raises(rendered_sr.TestImageInTraining, match="also in the test part"):
        rendered_sr.rendered_hr_set([_image(1, 10), _image(2, 11)], [], test)


def test_a_validation_image_may_not_be_a_test_image() -> None:
    with pytest.raises(rendered_sr.TestImageInTraining):
        rendered_sr.rendered_hr_set([_image(1, 10)], [_image(5, 12)], [_image(5, 12)])
