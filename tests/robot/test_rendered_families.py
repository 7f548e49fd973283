"""The default generator: family objects in the Cornell scene through the Kinect colour model, written in
the Cornell layout, labels that pass the label-quality bars, and the scene's parts."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet as p
import pytest

from graspsr_lib.grasp import gap_statistics
from graspsr_lib.grasp.cornell import IMAGE_SHAPE, load_cornell
from graspsr_lib.robot import camera, cornell_scene, families, label_quality, labeller, scene
from graspsr_lib.robot import rendered_dataset as rd

TINY = rd.RenderedDatasetParams(
    n_objects=3, images_per_object=1.0, n_clutter_images=1, clutter_objects=(2, 2),
    labelling=labeller.LabellerConfig(max_candidates=24, max_positives=5, max_negatives=2),
    clutter_labelling=labeller.LabellerConfig(max_candidates=8, max_positives=2, max_negatives=1),
)


@pytest.fixture(scope="module")
def families_root(tmp_path_factory) -> Path:
    with pytest.MonkeyPatch.context() as env:
        env.setenv("GRASPSR_CACHE_DIR", str(tmp_path_factory.mktemp("cache")))
        yield rd.build_rendered_dataset(TINY, workers=1, progress=False)


def test_families_are_the_default_generator():
    assert rd.RenderedDatasetParams().generator == rd.RenderedDatasetParams.default().generator == "families"
    assert rd.RenderedDatasetParams.smoke().generator == "families"


def test_family_dataset_is_a_cornell_root_with_recorded_families(families_root):
    dataset = load_cornell(families_root)
    assert len(dataset) == rd.read_manifest(families_root)["images"] == 3
    scenes = rd.read_scenes(families_root)
    expected = families.family_pool(3, TINY.seed)
    for sample, obj in zip(dataset, expected):
        record = scenes[sample.image_id]
        assert record["object"]["family"] == obj.family and sample.object_name == obj.name
        rgb, depth = sample.load_rgb(), sample.load_depth()
        assert rgb.shape == (*IMAGE_SHAPE, 3) and np.isfinite(depth).all() and 0.7 < np.median(depth) < 1.6
        assert len(sample.positives) >= 1
        # the Cornell look: a light plate fills the middle of the frame
        assert np.median(rgb[200:300, 200:440]) > 120
    clutter = load_cornell(rd.clutter_root(families_root))
    # the scene records the objects that stayed on the plate (of the 2 dropped)
    assert len(clutter) == 1 and 1 <= len(rd.read_scenes(rd.clutter_root(families_root))[clutter[0].image_id]["objects"]) <= 2


def test_family_labels_pass_the_label_quality_bars(families_root):
    figures = label_quality.label_quality(families_root)
    assert figures["images"] == 3
    assert all(figures["passes"].values()), figures


def test_gap_statistics_read_the_rendered_root(families_root):
    frame, widths = gap_statistics.dataset_statistics(families_root)
    assert len(frame) == 3 and (frame.mask_area_px > 50).all() and len(widths) >= 3


def test_cornell_scene_has_plate_under_the_origin_and_board_behind(tmp_path, monkeypatch):
    monkeypatch.setenv("GRASPSR_CACHE_DIR", str(tmp_path))
    client = scene.connect(seed=0)
    try:
        built = cornell_scene.build_cornell_scene(client, np.random.default_rng(1))
        low, high = p.getAABB(built.plate, physicsClientId=client)
        assert low[0] < -0.3 and high[0] > 0.3 and low[1] < -0.3 and high[1] > 0.2
        assert high[2] == pytest.approx(0.0, abs=0.003)
        board = p.getBasePositionAndOrientation(built.board, physicsClientId=client)[0]
        assert board[1] >= high[1] - 0.05 and board[2] > 0.1
        floor_high = p.getAABB(built.floor, physicsClientId=client)[1][2]
        assert -0.11 < floor_high < -0.02
        assert 1 <= len(built.boxes) <= 3
    finally:
        scene.disconnect(client)


def test_colour_temperature_and_the_kinect_colour_model():
    warm, daylight = cornell_scene.colour_of_temperature(2800), cornell_scene.colour_of_temperature(6500)
    assert warm[0] > 1.3 and warm[2] < 0.7 and np.allclose(daylight, 1.0, atol=0.06)
    with pytest.raises(ValueError, match="kelvin"):
        cornell_scene.colour_of_temperature(500)
    # a grey surface rendered under the warm light
    lit = np.broadcast_to(np.rint(150 * warm).astype(np.uint8), (48, 64, 3)).copy()
    model = cornell_scene.KinectColour(white_balance=1.0, cast=(1.1, 1.0, 0.97), read_noise=2.0, shot_noise=0.0,
                                       chroma_noise=0.0, blur_sigma_px=0.0)
    out = model.apply(lit, warm, np.random.default_rng(0))
    means = out.reshape(-1, 3).mean(axis=0)
    # full white balance removes the light's cast; the camera's own cast stays
    np.testing.assert_allclose(means, [165, 150, 145.5], atol=1.5)
    assert out.std(axis=(0, 1))[1] == pytest.approx(2.0, rel=0.25)
    none = cornell_scene.KinectColour(white_balance=0.0, cast=(1, 1, 1), read_noise=0, shot_noise=0, chroma_noise=0)
    np.testing.assert_allclose(none.apply(lit, warm, np.random.default_rng(0)).reshape(-1, 3).mean(axis=0),
                               lit[0, 0], atol=1)  # no correction: the light's colour stays
    np.testing.assert_array_equal(out, model.apply(lit, warm, np.random.default_rng(0)))


def test_lighting_is_drawn_within_its_ranges():
    for seed in range(20):
        lighting, light_rgb = cornell_scene.random_lighting(np.random.default_rng(seed))
        assert isinstance(lighting, camera.Lighting) and lighting.direction[2] > 0.6 and lighting.direction[1] < 0
        assert light_rgb[1] == pytest.approx(1.0) and 0.45 <= lighting.ambient <= 0.7


def test_fig_2_6_shows_one_example_per_family_with_few_thin_rectangles(families_root):
    from graspsr_lib.grasp.figures import spread_rectangles
    from graspsr_lib.robot.rendered_figures import family_examples_figure, one_image_per_family

    chosen = one_image_per_family(families_root)
    assert [f for f, _ in chosen] == [f for f in families.FAMILIES if f in {o.family for o in families.family_pool(3, 0)}]
    fig = family_examples_figure(families_root, rectangles=2)
    titled = [ax for ax in fig.axes if ax.get_title()]
    assert len(titled) == len(chosen)
    for ax in titled:
        lines = [c for c in ax.collections]
        assert len(lines) == 2 and all(len(c.get_segments()) <= 4 for c in lines)
        assert max(c.get_linewidth()[0] for c in lines) < 1.0
    corners = np.stack([np.array([[x, 0], [x + 1, 0], [x + 1, 1], [x, 1]], float) for x in (0, 1, 50, 100)])
    np.testing.assert_array_equal(spread_rectangles(corners, 2)[:, 0, 0], [0, 100])
