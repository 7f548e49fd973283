"""The ablation arms of the rendered dataset: named parts only, families generator only, own cache keys."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from graspsr_lib.robot import cornell_scene, rendered_dataset
from graspsr_lib.robot.rendered_views import ABLATIONS


def test_ablation_parts_are_checked_and_default_is_none():
    default = rendered_dataset.RenderedDatasetParams.default()
    assert default.ablate == () and set(ABLATIONS) == {"textures", "lighting", "colour_model", "families"}
    with pytest.raises(ValueError, match="ablate = \\('shadows',\\)"):
        replace(default, ablate=("shadows",))
    with pytest.raises(ValueError, match="'families' generator"):
        replace(default, generator="pool", ablate=("textures",))
    assert replace(default, ablate=("lighting",)).ablate == ("lighting",)


def test_fixed_lighting_is_white_and_inside_the_random_ranges():
    lighting, light_rgb = cornell_scene.fixed_lighting()
    np.testing.assert_array_equal(light_rgb, np.ones(3))
    assert 0.45 <= lighting.ambient <= 0.7 and 0.25 <= lighting.diffuse <= 0.5 and lighting.shadow
    assert lighting.direction[1] < 0 < lighting.direction[2]
