"""MultiGrasp reimplementation: learning a known grasp, grid targets and decoding, checkpoints, input
checks, determinism, crop coordinates."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from graspsr_lib.grasp.baseline_training import evaluate_on_cornell, flip_crop
from graspsr_lib.grasp.cornell import CornellDataset
from graspsr_lib.grasp.crop import evaluation_crop
from graspsr_lib.grasp.multigrasp import (
    STRIDE_PX,
    MultiGraspConfig,
    MultiGraspModel,
    build_network,
    cached_multigrasp,
    cell_targets,
    decode,
    train_multigrasp,
)
from graspsr_lib.grasp.rectangles import angle_difference, corners_to_grasp, grasp_to_corners
from tests.grasp.test_lenz import write_bar_dataset

FAST = MultiGraspConfig(
    epochs=30, batch_size=8, width_mult=0.25, head_channels=64, input_size=128, learning_rate=2e-3,
    channels_last=False, bf16=False,
)


@pytest.fixture(scope="module")
def bars(tmp_path_factory: pytest.TempPathFactory) -> CornellDataset:
    return write_bar_dataset(tmp_path_factory.mktemp("bars"), 60, seed=2)


@pytest.fixture(scope="module")
def trained(bars: CornellDataset) -> MultiGraspModel:
    return train_multigrasp(bars, range(48), FAST, progress=False)


def test_learns_the_grasp_across_a_bar(bars: CornellDataset, trained: MultiGraspModel) -> None:
    accuracy = evaluate_on_cornell(trained, bars, range(48, 60))
    assert accuracy[0.25] >= 75.0, accuracy


def test_untrained_network_does_not_find_the_grasp(bars: CornellDataset) -> None:
    untrained = MultiGraspModel(FAST, build_network(FAST))
    assert evaluate_on_cornell(untrained, bars, range(48, 60))[0.25] < 50.0


def test_cell_targets_and_decoding_invert_each_other() -> None:
    grasp = np.array([[70.0, 40.0, 2.5, 30.0, 12.0]])
    occupied, target, weight = cell_targets(grasp_to_corners(grasp), grid=4, rng=np.random.default_rng(0))
    assert occupied.sum() == 1 and occupied[1, 2] and weight[1, 2] == 1.0
    dx, dy, s, c, w, h = target[1, 2]
    np.testing.assert_allclose([dx, dy, w, h], [70 / 32 - 2, 40 / 32 - 1, 30 / 32, 12 / 32], rtol=1e-6)
    outputs = torch.zeros(1, 7, 4, 4)
    outputs[0, 0, 1, 2] = 5.0
    outputs[0, 1:3, 1, 2] = torch.logit(torch.tensor([dx, dy]))
    outputs[0, 3:7, 1, 2] = torch.tensor([s, c, w, h])
    grasps, probability = decode(outputs)
    best = int(np.argmax(probability[0]))
    assert best == 1 * 4 + 2
    np.testing.assert_allclose(grasps[0, best, [0, 1, 3, 4]], grasp[0, [0, 1, 3, 4]], rtol=1e-5)
    assert angle_difference(grasps[0, best, 2], grasp[0, 2]) < 1e-5


def test_flips_move_rectangles_with_the_image() -> None:
    rgb = np.zeros((64, 64, 3), dtype=np.uint8)
    rgb[10, 50] = 255
    depth = np.zeros((64, 64), dtype=np.float32)
    rectangle = grasp_to_corners(np.array([[50.5, 10.5, 0.3, 8.0, 4.0]]))
    flipped, _, (moved,) = flip_crop(rgb, depth, [rectangle], horizontal=True, vertical=True)
    row, column = np.argwhere(flipped[..., 0] == 255)[0]
    np.testing.assert_allclose(corners_to_grasp(moved)[0, :2], [column + 0.5, row + 0.5])
    assert angle_difference(corners_to_grasp(moved)[0, 2], 0.3) < 1e-9  # a half turn: the same grasp
    _, _, (mirrored,) = flip_crop(rgb, depth, [rectangle], horizontal=True, vertical=False)
    assert angle_difference(corners_to_grasp(mirrored)[0, 2], np.pi - 0.3) < 1e-9


def test_save_load_round_trip_gives_identical_detections(
    bars: CornellDataset, trained: MultiGraspModel, tmp_path: Path
) -> None:
    trained.save(tmp_path / "mg.pt")
    loaded = MultiGraspModel.load(tmp_path / "mg.pt", FAST)
    window = evaluation_crop()
    rgb, depth = window.apply(bars[50].load_rgb()), window.apply(bars[50].load_depth())
    a, b = trained.detect(rgb, depth, k=5), loaded.detect(rgb, depth, k=5)
    np.testing.assert_array_equal(a.corners, b.corners)
    np.testing.assert_array_equal(a.probability, b.probability)
    assert len(a.corners) > 1 and np.all(np.diff(a.probability) <= 0)
    assert loaded.name == "MultiGrasp (ours)"


def test_checkpoint_of_another_kind_or_config_is_refused(trained: MultiGraspModel, tmp_path: Path) -> None:
    from graspsr_lib.grasp.lenz import LenzConfig, LenzModel, LenzNet

    lenz = LenzModel(LenzConfig(hidden=(4,)), LenzNet(24, (4,)), np.array([30.0]), 20.0)
    lenz.save(tmp_path / "lenz.pt")
    with pytest.raises(ValueError, match=r"lenz\.pt: a 'baseline/lenz' checkpoint; expected 'baseline/multigrasp'"):
        MultiGraspModel.load(tmp_path / "lenz.pt")
    trained.save(tmp_path / "mg.pt")
    with pytest.raises(ValueError, match=r"differs in \['seed'\]"):
        MultiGraspModel.load(tmp_path / "mg.pt", MultiGraspConfig(**{**FAST.as_dict(), "seed": 5}))
    (tmp_path / "junk.pt").write_text("not a checkpoint")
    with pytest.raises(ValueError, match=r"junk\.pt: not a readable checkpoint .*expected a graspsr "
                                         r"'baseline/multigrasp' checkpoint"):
        MultiGraspModel.load(tmp_path / "junk.pt")


@pytest.mark.parametrize(
    ("rgb", "depth", "message"),
    [
        (np.zeros((224, 224), np.uint8), np.zeros((224, 224), np.float32), r"rgb: expected .*3 channels.*\(224, 224\)"),
        (np.zeros((224, 224, 1), np.uint8), np.zeros((224, 224), np.float32), r"rgb: expected .*\(S, S, 3\)"),
        (np.zeros((224, 224, 3), np.uint8), np.zeros((224, 224, 1), np.float32), r"depth: expected .*\(224, 224\)"),
    ],
)
def test_bad_crop_shape_names_what_was_expected(trained: MultiGraspModel, rgb, depth, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        trained.detect(rgb, depth)


def test_training_is_deterministic_by_seed(bars: CornellDataset) -> None:
    config = MultiGraspConfig(epochs=1, batch_size=4, width_mult=0.1, head_channels=8, input_size=64)
    a, b = (train_multigrasp(bars, range(8), config, progress=False) for _ in range(2))
    for key, value in a.network.state_dict().items():
        torch.testing.assert_close(value, b.network.state_dict()[key], rtol=0, atol=0)
    c = train_multigrasp(bars, range(8), MultiGraspConfig(**{**config.as_dict(), "seed": 1}), progress=False)
    assert not torch.equal(a.network.head[0].weight, c.network.head[0].weight)


def test_detections_are_in_the_given_crops_pixels(bars: CornellDataset, trained: MultiGraspModel) -> None:
    # The network sees the crop at 128 whatever its size: the 360 crop's detections are those of the
    # 128 crop scaled by 360 / 128, and they land on the bar in image pixels through the window.
    sample = bars[55]
    window = evaluation_crop()
    rgb, depth = window.apply(sample.load_rgb()), window.apply(sample.load_depth())
    full = trained.detect(rgb, depth, k=1)
    small = trained.detect(cv2.resize(rgb, (128, 128), interpolation=cv2.INTER_AREA),
                           cv2.resize(depth, (128, 128), interpolation=cv2.INTER_AREA), k=1)
    np.testing.assert_allclose(small.corners * (360 / 128), full.corners, rtol=1e-5, atol=1e-3)
    on_image = window.to_image(full.corners[0]).mean(axis=0)
    assert np.min(np.linalg.norm(sample.positives.mean(axis=1) - on_image, axis=1)) < STRIDE_PX * 360 / 128


def test_cache_trains_once(bars: CornellDataset, tmp_path: Path) -> None:
    config = MultiGraspConfig(epochs=1, batch_size=4, width_mult=0.1, head_channels=8, input_size=64)
    first = cached_multigrasp(bars, range(4), config, tmp_path)
    assert len(list((tmp_path / "baseline" / "multigrasp").glob("*/model.pt"))) == 1
    again = cached_multigrasp(bars, range(4), config, tmp_path)
    assert len(list((tmp_path / "baseline" / "multigrasp").glob("*/model.pt"))) == 1
    torch.testing.assert_close(again.network.state_dict(), first.network.state_dict(), rtol=0, atol=0)
