"""Lenz reimplementation: learning a known grasp, checkpoints, input checks, determinism, crop coordinates."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile
import torch

from graspsr_lib.grasp.baseline_training import evaluate_on_cornell, score_on_cornell, training_key
from graspsr_lib.grasp.cornell import CornellDataset, load_cornell
from graspsr_lib.grasp.crop import evaluation_crop
from graspsr_lib.grasp.lenz import (
    LenzConfig,
    LenzModel,
    cached_lenz,
    foreground_mask,
    lenz_key,
    patch_features,
    sliding_window,
    train_lenz,
)
from graspsr_lib.grasp.rectangles import grasp_to_corners

BAR_LENGTH_PX, BAR_WIDTH_PX = 110.0, 22.0
GRASP_W_PX, GRASP_H_PX = 44.0, 20.0


def _corner_lines(corners: np.ndarray) -> str:
    return "".join(f"{x:.3f} {y:.3f}\n" for x, y in corners.reshape(-1, 2))


def write_bar_dataset(root: Path, n_images: int, seed: int) -> CornellDataset:
    """A Cornell-format set of bright bars on a dark table, one object per image.

    Each bar (random centre within 50 px of the image centre, random angle) stands 3 cm above a 1 m table.
    Positives: three grasps across the bar (at its centre and 30 px either way along it), opening
    perpendicular to the bar. Negatives: a grasp along the bar and one on the empty table.
    """
    rng = np.random.default_rng(seed)
    folder = root / "01"
    folder.mkdir(parents=True)
    lines = []
    for i in range(n_images):
        image_id = 100 + i
        centre = np.array([320.0, 240.0]) + rng.uniform(-50, 50, size=2)
        bar_angle = rng.uniform(0, np.pi)
        bar = grasp_to_corners(np.array([*centre, bar_angle, BAR_LENGTH_PX, BAR_WIDTH_PX]))
        rgb = np.full((480, 640, 3), 40, dtype=np.uint8)
        rgb += rng.integers(0, 12, size=rgb.shape, dtype=np.uint8)
        cv2.fillConvexPoly(rgb, np.round(bar).astype(np.int32), (230, 220, 120))
        depth = np.full((480, 640), 1.0, dtype=np.float32)
        cv2.fillConvexPoly(depth, np.round(bar).astype(np.int32), 0.97)
        along = np.array([np.cos(bar_angle), -np.sin(bar_angle)])
        positives = [
            grasp_to_corners(np.array([*(centre + s * along), bar_angle + np.pi / 2, GRASP_W_PX, GRASP_H_PX]))
            for s in (-30.0, 0.0, 30.0)
        ]
        far = centre + 120.0 * np.array([np.sin(bar_angle), np.cos(bar_angle)])
        negatives = [
            grasp_to_corners(np.array([*centre, bar_angle, GRASP_W_PX, GRASP_H_PX])),
            grasp_to_corners(np.array([*far, bar_angle + np.pi / 2, GRASP_W_PX, GRASP_H_PX])),
        ]
        stem = folder / f"pcd{image_id:04d}"
        cv2.imwrite(f"{stem}r.png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        tifffile.imwrite(f"{stem}d.tiff", depth)
        Path(f"{stem}cpos.txt").write_text("".join(_corner_lines(p) for p in positives))
        Path(f"{stem}cneg.txt").write_text("".join(_corner_lines(p) for p in negatives))
        lines.append(f"{image_id} {i} bar background\n")
    (root / "z.txt").write_text("".join(lines))
    return load_cornell(root)


FAST = LenzConfig(epochs=8, stride_px=16, n_angles=8, mined_negatives_per_image=6, mined_positives_per_image=2)


@pytest.fixture(scope="module")
def bars(tmp_path_factory: pytest.TempPathFactory) -> CornellDataset:
    return write_bar_dataset(tmp_path_factory.mktemp("bars"), 36, seed=1)


@pytest.fixture(scope="module")
def trained(bars: CornellDataset) -> LenzModel:
    return train_lenz(bars, range(24), FAST, progress=False)


def test_learns_the_grasp_across_a_bar(bars: CornellDataset, trained: LenzModel) -> None:
    # Held-out images: the grasp must cross the bar (a grasp along it or beside it fails the metric).
    accuracy = evaluate_on_cornell(trained, bars, range(24, 36))
    assert accuracy[0.25] >= 75.0, accuracy


def test_an_untrained_ranker_does_not_find_the_grasp(bars: CornellDataset, trained: LenzModel) -> None:
    # The same candidates scored by fresh weights: the learned ranking is what makes the first test pass.
    untrained = LenzModel(FAST, type(trained.network)(FAST.patch_px, FAST.hidden), trained.widths, trained.plate_length)
    torch.manual_seed(3)
    for layer in untrained.network.layers:
        if isinstance(layer, torch.nn.Linear):
            torch.nn.init.normal_(layer.weight, std=0.5)
    assert score_on_cornell(untrained, bars, range(24, 36)).accuracy[0.25] < 60.0


def test_save_load_round_trip_gives_identical_detections(bars: CornellDataset, trained: LenzModel, tmp_path: Path) -> None:
    trained.save(tmp_path / "lenz.pt")
    loaded = LenzModel.load(tmp_path / "lenz.pt", FAST)
    window = evaluation_crop()
    rgb, depth = window.apply(bars[30].load_rgb()), window.apply(bars[30].load_depth())
    a, b = trained.detect(rgb, depth, k=3), loaded.detect(rgb, depth, k=3)
    np.testing.assert_array_equal(a.corners, b.corners)
    np.testing.assert_array_equal(a.probability, b.probability)
    assert loaded.config == FAST and loaded.name == "Lenz (ours)"


def test_checkpoint_of_another_kind_or_config_is_refused(trained: LenzModel, tmp_path: Path) -> None:
    from graspsr_lib.grasp.multigrasp import MultiGraspConfig, MultiGraspModel, build_network

    other = MultiGraspConfig(width_mult=0.1, head_channels=8, input_size=64)
    MultiGraspModel(other, build_network(other)).save(tmp_path / "multigrasp.pt")
    with pytest.raises(ValueError, match=r"multigrasp\.pt: a 'baseline/multigrasp' checkpoint; "
                                         r"expected 'baseline/lenz'"):
        LenzModel.load(tmp_path / "multigrasp.pt")
    trained.save(tmp_path / "lenz.pt")
    with pytest.raises(ValueError, match=r"another config \(differs in \['epochs'\]\)"):
        LenzModel.load(tmp_path / "lenz.pt", LenzConfig(**{**FAST.as_dict(), "epochs": 9}))


@pytest.mark.parametrize(
    ("rgb", "depth", "message"),
    [
        (np.zeros((360, 360, 4), np.uint8), np.zeros((360, 360), np.float32), r"rgb: expected .*\(S, S, 3\).*\(360, 360, 4\)"),
        (np.zeros((360, 300, 3), np.uint8), np.zeros((360, 300), np.float32), r"rgb: expected a square"),
        (np.zeros((360, 360, 3), np.float32), np.zeros((360, 360), np.float32), r"rgb: expected .*uint8.*float32"),
        (np.zeros((360, 360, 3), np.uint8), np.zeros((360, 359), np.float32), r"depth: expected .*\(360, 360\).*\(360, 359\)"),
    ],
)
def test_bad_crop_shape_names_what_was_expected(trained: LenzModel, rgb, depth, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        trained.detect(rgb, depth)


def test_training_is_deterministic_by_seed(bars: CornellDataset) -> None:
    config = LenzConfig(epochs=2, stride_px=24, n_angles=4, hidden=(16,))
    a, b = (train_lenz(bars, range(8), config, progress=False) for _ in range(2))
    for key, value in a.network.state_dict().items():
        torch.testing.assert_close(value, b.network.state_dict()[key], rtol=0, atol=0)
    c = train_lenz(bars, range(8), LenzConfig(**{**config.as_dict(), "seed": 1}), progress=False)
    assert not torch.equal(a.network.layers[0].weight, c.network.layers[0].weight)


def test_detections_are_in_the_given_crops_pixels(bars: CornellDataset, trained: LenzModel) -> None:
    # The same crop at 360 and resized to 180: the grasps agree after scaling by 2, so the resize
    # inside is undone; and the 360 crop's grasps map back onto the image's labels through the window.
    sample = bars[25]
    window = evaluation_crop()
    rgb, depth = window.apply(sample.load_rgb()), window.apply(sample.load_depth())
    full = trained.detect(rgb, depth, k=1)
    half = trained.detect(cv2.resize(rgb, (180, 180), interpolation=cv2.INTER_AREA),
                          cv2.resize(depth, (180, 180), interpolation=cv2.INTER_AREA), k=1)
    np.testing.assert_allclose(half.corners * 2.0, full.corners, atol=1e-6)
    on_image = window.to_image(full.corners[0])
    centres = sample.positives.mean(axis=1)
    assert np.min(np.linalg.norm(centres - on_image.mean(axis=0), axis=1)) < 40.0


def test_sliding_window_covers_positions_angles_and_sizes() -> None:
    grasps = sliding_window(48, stride_px=16, n_angles=4, widths=np.array([10.0, 20.0]), plate_length=8.0, mask=None)
    assert grasps.shape == (3 * 3 * 4 * 2, 5)
    np.testing.assert_array_equal(np.unique(grasps[:, 0]), [8.0, 24.0, 40.0])
    np.testing.assert_allclose(np.unique(grasps[:, 2]), [0.0, np.pi / 4, np.pi / 2, 3 * np.pi / 4])
    mask = np.zeros((48, 48), dtype=bool)
    mask[24, 40] = True
    kept = sliding_window(48, stride_px=16, n_angles=4, widths=np.array([10.0]), plate_length=8.0, mask=mask)
    np.testing.assert_array_equal(np.unique(kept[:, :2], axis=0), [[40.0, 24.0]])


def test_patches_are_sampled_in_the_rectangles_frame() -> None:
    # Left half of the image dark, right half bright: a grasp at 0 rad opens along x, so the edge lies
    # across its columns (the opening); at pi/2 the opening points up and the plate (rows) runs along x.
    rgb = np.zeros((64, 64, 3), dtype=np.uint8)
    rgb[:, 32:] = 255
    depth = np.ones((64, 64), dtype=np.float32)
    patches = patch_features(rgb, depth, np.array([[32, 32, 0, 20, 10], [32, 32, np.pi / 2, 20, 10]]),
                             patch_px=4, depth_scale_m=0.02)
    np.testing.assert_allclose(patches[0, 0], [[0, 0, 1, 1]] * 4)
    np.testing.assert_allclose(patches[1, 0], [[0] * 4, [0] * 4, [1] * 4, [1] * 4])
    np.testing.assert_array_equal(patches[:, 3], 0.0)


def test_foreground_mask_finds_the_bar_on_a_tilted_table(bars: CornellDataset) -> None:
    window = evaluation_crop()
    rgb = window.apply(bars[0].load_rgb())
    depth = window.apply(bars[0].load_depth()) + np.linspace(0, 0.2, 360, dtype=np.float32)[None]
    mask = foreground_mask(rgb, depth, min_height_m=0.006, colour_threshold=40.0)
    bar = (rgb[..., 0] > 200)
    assert (mask & bar).sum() > 0.9 * bar.sum() and (mask & ~bar).sum() < 0.01 * (~bar).sum()


def test_cache_trains_once_and_keys_on_files(bars: CornellDataset, tmp_path: Path) -> None:
    config = LenzConfig(epochs=1, stride_px=24, n_angles=4, hidden=(8,))
    first = cached_lenz(bars, range(4), config, tmp_path)
    entries = [p.parent for p in (tmp_path / "baseline" / "lenz").glob("*/model.pt")]
    assert len(entries) == 1 and (entries[0] / "key.json").is_file()
    again = cached_lenz(bars, range(4), config, tmp_path)
    torch.testing.assert_close(again.network.state_dict(), first.network.state_dict(), rtol=0, atol=0)
    assert len(list((tmp_path / "baseline" / "lenz").glob("*/model.pt"))) == 1  # loaded, not trained again
    key = lenz_key(bars, range(4), config)
    assert key == training_key("baseline/lenz", config.as_dict(), bars, range(4), entry="graspsr_lib.grasp.lenz")
    assert entries[0].name == key.short
    assert key.inputs["code"]["graspsr_lib.grasp.lenz"]  # the baseline's own code is in its fingerprint
    assert lenz_key(bars, range(5), config) != key and lenz_key(bars, [1, 0, 2, 3], config) != key
    assert lenz_key(bars, range(4), LenzConfig(**{**config.as_dict(), "seed": 1})) != key
    assert f"train:{bars[0].image_id}/{bars[0].rgb_path.name}" in key.inputs["files"]
