"""Detector training: bit-exact resume, refused foreign checkpoints, model selection, cache, schedule, inputs."""
from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile
import torch

from graspsr_lib.common.cache import Cache
from graspsr_lib.common.checkpoints import load_checkpoint
from graspsr_lib.grasp import training
from graspsr_lib.grasp.cornell import CornellDataset
from graspsr_lib.grasp.crop import CroppedSample, CropWindow, crop_sample, evaluation_crop
from graspsr_lib.grasp.rectangles import grasp_to_corners
from graspsr_lib.grasp.training import (
    CHECKPOINT_NAME,
    MODEL_NAME,
    RESUME_KIND,
    DetectorSpec,
    LoadedImage,
    TrainConfig,
    accuracy,
    cached_detector,
    evaluation_samples,
    load_images,
    network_input,
    run_key,
    train_detector,
)

N_IMAGES, N_OBJECTS = 6, 3
SPEC = DetectorSpec("darknet19", 224, width_mult=0.125)


def _grasp(i: int) -> np.ndarray:
    """Grasp ``(5,)`` across the bar of image ``i``: near the image centre, angle 30 i degrees."""
    return np.array([320.0 + 12 * (i - 3), 240.0 - 8 * (i - 3), math.radians(30.0 * i), 60.0, 24.0])


def _write_rectangles(path: Path, corners: np.ndarray) -> None:
    path.write_text("".join(f"{x:.3f} {y:.3f}\n" for x, y in corners.reshape(-1, 2)))


def write_tiny_cornell(root: Path) -> Path:
    """A Cornell-layout folder: ``N_IMAGES`` 640x480 images (ids 100..) of ``N_OBJECTS`` objects, each a
    bright bar on a dark textured table with one positive grasp across it and one negative along it."""
    folder = root / "01"
    folder.mkdir(parents=True)
    lines = []
    for i in range(N_IMAGES):
        image_id, object_id = 100 + i, i % N_OBJECTS
        rgb = (np.random.default_rng(i).random((480, 640, 3)) * 50).astype(np.uint8)
        grasp = _grasp(i)
        bar = grasp_to_corners(np.array([grasp[0], grasp[1], grasp[2] + math.pi / 2, 110.0, 30.0]))
        cv2.fillPoly(rgb, [np.round(bar - 0.5).astype(np.int32)], (230, 200, 60))
        stem = folder / f"pcd{image_id:04d}"
        cv2.imwrite(f"{stem}r.png", rgb[..., ::-1])
        _write_rectangles(Path(f"{stem}cpos.txt"), grasp_to_corners(grasp))
        _write_rectangles(Path(f"{stem}cneg.txt"), grasp_to_corners(grasp + [0, 0, math.pi / 2, 0, 0]))
        depth = np.full((480, 640), 1.0, np.float32)
        depth[rgb[..., 1] == 200] = 0.96
        tifffile.imwrite(f"{stem}d.tiff", depth)
        lines.append(f"{image_id:04d} {object_id} object_{object_id} background_0")
    (root / "z.txt").write_text("\n".join(lines) + "\n")
    return root


@pytest.fixture(scope="module")
def tiny_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_tiny_cornell(tmp_path_factory.mktemp("cornell") / "cornell")


@pytest.fixture(scope="module")
def images(tiny_root: Path) -> list[LoadedImage]:
    return load_images(CornellDataset.from_root(tiny_root), progress=False)


def _config(**changes) -> TrainConfig:
    values = {"epochs": 2, "batch_size": 2, "learning_rate": 2e-3, "seed": 3, "channels_last": False}
    return TrainConfig(**{**values, **changes})


def _assert_same_state(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for name in a:
        assert torch.equal(a[name], b[name]), name


def _resume_state(run_dir: Path) -> dict:
    """The resume checkpoint of ``run_dir``, read safely (it must be a plain-data RESUME_KIND checkpoint)."""
    return load_checkpoint(run_dir / CHECKPOINT_NAME, RESUME_KIND)


class Interrupted(Exception):
    """Stands for the process being killed."""


def test_resumed_run_ends_with_the_weights_of_an_uninterrupted_one(
    tmp_path: Path, images: list[LoadedImage], monkeypatch: pytest.MonkeyPatch
) -> None:
    train, val = images[:3], images[4:5]  # steps of 2 and 1 images per epoch
    config = _config()
    initial = {k: v.clone() for k, v in SPEC.build(config.seed).state_dict().items()}
    straight = train_detector(SPEC, train, val, config, tmp_path / "straight", progress=False)

    real_epoch = training._epoch

    def killed_in_second_epoch(*args):
        result = real_epoch(*args)  # the second epoch trains, then the process dies before its checkpoint
        if args[5] == 1:
            raise Interrupted
        return result

    monkeypatch.setattr(training, "_epoch", killed_in_second_epoch)
    with pytest.raises(Interrupted):
        train_detector(SPEC, train, val, config, tmp_path / "resumed", progress=False)
    monkeypatch.setattr(training, "_epoch", real_epoch)
    after_one = _resume_state(tmp_path / "resumed")
    assert after_one["epoch"] == 0 and len(after_one["history"]) == 1
    resumed = train_detector(SPEC, train, val, config, tmp_path / "resumed", progress=False)

    last_straight = _resume_state(tmp_path / "straight")
    last_resumed = _resume_state(tmp_path / "resumed")
    _assert_same_state(last_straight["model"], last_resumed["model"])
    _assert_same_state(straight.model.state_dict(), resumed.model.state_dict())
    assert torch.equal(last_straight["optimizer"]["state"][0]["exp_avg"], last_resumed["optimizer"]["state"][0]["exp_avg"])
    timeless = ["elapsed_s"]
    assert straight.history.drop(columns=timeless).equals(resumed.history.drop(columns=timeless))
    assert straight.record["best_epoch"] == resumed.record["best_epoch"]
    # the equality is not trivial: training moved the weights, and epoch 2 moved them again
    weights = "detection.weight"
    assert not torch.equal(after_one["model"][weights], initial[weights])
    assert not torch.equal(after_one["model"][weights], last_resumed["model"][weights])

    # a checkpoint of another config or spec in the run folder is refused, naming it
    with pytest.raises(ValueError, match=rf"{CHECKPOINT_NAME}: a checkpoint of another run.*delete the folder"):
        train_detector(SPEC, train, val, _config(epochs=3), tmp_path / "straight", progress=False)
    other_spec = DetectorSpec("darknet19", 224, width_mult=0.125, channels="rgd")
    with pytest.raises(ValueError, match=r"another run.*'channels': 'rgb'"):
        train_detector(other_spec, train, val, config, tmp_path / "straight", progress=False)


def _fake_training(monkeypatch: pytest.MonkeyPatch, val_25: list[float], val_35: list[float]) -> None:
    """Epochs that set every output-layer bias to the epoch number (1-based) and validation scores
    taken in turn from the lists (25% and 35%; 30% and 40% score 0)."""

    def fake_epoch(model, optimizer, images, spec, config, epoch, progress, ctx):
        with torch.no_grad():
            model.detection.bias.fill_(epoch + 1.0)
        return {"train_loss": 1.0, "train_images": len(images), "train_skipped": 0}, [1.0]

    calls = iter(range(len(val_25)))

    def fake_accuracy(grasps, samples):
        i = next(calls)
        return {0.25: val_25[i], 0.30: 0.0, 0.35: val_35[i], 0.40: 0.0}, 0

    monkeypatch.setattr(training, "_epoch", fake_epoch)
    monkeypatch.setattr(training, "accuracy", fake_accuracy)


def test_model_selection_keeps_the_best_validation_epoch(
    tmp_path: Path, images: list[LoadedImage], monkeypatch: pytest.MonkeyPatch
) -> None:
    _fake_training(monkeypatch, [20.0, 60.0, 40.0], [50.0, 10.0, 30.0])
    result = train_detector(SPEC, images[:4], images[4:5], _config(epochs=3), tmp_path / "a", progress=False)
    assert result.history["val_25"].tolist() == [20.0, 60.0, 40.0]
    assert result.record["best_epoch"] == 2 == int(result.history["val_25"].idxmax()) + 1
    assert result.record["best_val_score"] == 60.0
    assert torch.all(result.model.detection.bias == 2.0)
    last = _resume_state(tmp_path / "a")
    assert torch.all(last["model"]["detection.bias"] == 3.0)

    _fake_training(monkeypatch, [20.0, 60.0, 40.0], [50.0, 10.0, 30.0])
    by_35 = train_detector(SPEC, images[:4], images[4:5], _config(epochs=3, selection_jaccard=0.35),
                           tmp_path / "b", progress=False)
    assert by_35.record["best_epoch"] == 1 and torch.all(by_35.model.detection.bias == 1.0)

    _fake_training(monkeypatch, [], [])
    no_val = train_detector(SPEC, images[:4], [], _config(epochs=3), tmp_path / "c", progress=False)
    assert no_val.record["best_epoch"] == 3 and torch.all(no_val.model.detection.bias == 3.0)
    with pytest.raises(ValueError, match=r"train: expected at least one training image"):
        train_detector(SPEC, [], images[4:], _config(), tmp_path / "d", progress=False)


def test_cached_detector_trains_once_and_keys_by_the_data(tmp_path: Path, tiny_root: Path) -> None:
    dataset = CornellDataset.from_root(tiny_root)
    config = _config(epochs=1, batch_size=4)
    train_idx, val_idx = [0, 1, 2, 3], [4, 5]
    first = cached_detector(SPEC, config, dataset, train_idx, val_idx, tmp_path / "cache", progress=False)
    key = run_key(SPEC, config, dataset, train_idx, val_idx)
    assert first.record["from_cache"] is False and first.record["key"] == key.short and first.key == key
    entry = Cache(tmp_path / "cache").entry_dir(key)
    assert entry == tmp_path / "cache" / "detector" / key.short
    assert (entry / MODEL_NAME).is_file() and (entry / "key.json").is_file()
    assert not (entry / CHECKPOINT_NAME).exists() and not Cache(tmp_path / "cache").work_dir(key).exists()
    stored = torch.load(entry / MODEL_NAME, weights_only=True)
    assert stored["kind"] == "grasp_detector" and stored["extra"]["cache_key"]["digest"] == key.digest

    second = cached_detector(SPEC, config, dataset, train_idx, val_idx, tmp_path / "cache", progress=False)
    assert second.record["from_cache"] is True and second.record["key"] == key.short and second.key == key
    assert second.record["best_epoch"] == first.record["best_epoch"]
    _assert_same_state(first.model.state_dict(), second.model.state_dict())
    assert second.history["val_25"].tolist() == first.history["val_25"].tolist()

    # the key's inputs: train and val files by role, the loss code in the fingerprint
    files = key.inputs["files"]
    assert f"train:{dataset[0].image_id}/{dataset[0].rgb_path.name}" in files
    assert f"val:{dataset[4].image_id}/{dataset[4].rgb_path.name}" in files
    assert not any(name.startswith(f"train:{dataset[4].image_id}/") for name in files)
    assert "graspsr_lib.grasp.loss" in key.inputs["code"] and "graspsr_lib.grasp.augment" in key.inputs["code"]

    # other config, other split, another order, train and val swapped, or one changed rectangle file: another key
    assert run_key(SPEC, _config(epochs=2, batch_size=4), dataset, train_idx, val_idx) != key
    assert run_key(SPEC, config, dataset, [0, 1, 2, 4], val_idx) != key
    assert run_key(SPEC, config, dataset, [1, 0, 2, 3], val_idx) != key
    assert run_key(SPEC, config, dataset, [0, 1, 2, 3, 4], [5]) != run_key(SPEC, config, dataset, [0, 1, 2, 3, 5], [4])
    assert run_key(SPEC, config, dataset, train_idx, val_idx, device="cuda") != key
    assert run_key(SPEC, config, dataset, train_idx, val_idx) == key
    cpos = tiny_root / "01" / "pcd0101cpos.txt"
    original = cpos.read_text()
    try:
        cpos.write_text(original.replace("\n", "1\n", 1))  # one corner moved by a thousandth of a pixel
        changed = run_key(SPEC, config, CornellDataset.from_root(tiny_root), train_idx, val_idx)
        assert changed != key
        assert [k for k in files if changed.inputs["files"][k] != files[k]] == ["train:101/pcd0101cpos.txt"]
    finally:
        cpos.write_text(original)
    assert run_key(SPEC, config, CornellDataset.from_root(tiny_root), train_idx, val_idx) == key


def test_an_entry_of_old_code_is_not_served(tmp_path: Path, tiny_root: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The same spec, config and data with another code fingerprint (the loss changed) trains again in
    another entry folder instead of serving the model of the old code."""
    import graspsr_lib.common.cache as cache_module

    dataset = CornellDataset.from_root(tiny_root)
    config = _config(epochs=1, batch_size=4)
    old = cached_detector(SPEC, config, dataset, [0, 1, 2], [4], tmp_path, progress=False)
    real = cache_module.code_fingerprint

    def loss_edited(entries):
        found = real(entries)
        return {**found, "graspsr_lib.grasp.loss": "0" * 64} if "graspsr_lib.grasp.loss" in found else found

    monkeypatch.setattr(cache_module, "code_fingerprint", loss_edited)
    new = cached_detector(SPEC, config, dataset, [0, 1, 2], [4], tmp_path, progress=False)
    assert new.record["from_cache"] is False and new.key != old.key
    assert [d for d in cache_module.key_differences(old.key.inputs, new.key.inputs)] == ["code.graspsr_lib.grasp.loss"]
    assert sorted(p.name for p in (tmp_path / "detector").iterdir() if not p.name.startswith(".")) == sorted(
        [old.key.short, new.key.short])
    monkeypatch.setattr(cache_module, "code_fingerprint", real)
    again = cached_detector(SPEC, config, dataset, [0, 1, 2], [4], tmp_path, progress=False)
    assert again.record["from_cache"] is True and again.key == old.key
    # the old entry is stale for the edited code: what `graspsr cache prune` removes
    monkeypatch.setattr(cache_module, "code_fingerprint", loss_edited)
    assert cache_module.staleness(old.key.as_record()) == ["code of graspsr_lib.grasp.loss changed"]


@pytest.mark.parametrize(("field", "value", "message"), [
    ("epochs", 0, r"TrainConfig\.epochs: expected a positive integer, got 0"),
    ("epochs", 2.5, r"TrainConfig\.epochs: expected a positive integer, got 2\.5"),
    ("batch_size", -1, r"TrainConfig\.batch_size: expected a positive integer"),
    ("learning_rate", 0.0, r"TrainConfig\.learning_rate: expected > 0, got 0\.0"),
    ("learning_rate", math.nan, r"TrainConfig\.learning_rate: expected > 0, got nan"),
    ("selection_jaccard", 0.5, r"TrainConfig\.selection_jaccard: expected one of .*0\.25.*got 0\.5"),
])
def test_train_config_bad_values(field: str, value: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        TrainConfig(**{field: value})


def test_learning_rate_schedule() -> None:
    config = TrainConfig(epochs=11, warmup_epochs=2, learning_rate=1e-3)
    assert config.learning_rate_at(0) == pytest.approx(1e-3 / 3)
    assert config.learning_rate_at(1) == pytest.approx(2e-3 / 3)
    assert config.learning_rate_at(2) == pytest.approx(1e-3)  # end of warm-up: the full rate
    assert config.learning_rate_at(2 + 9 / 2) == pytest.approx(1e-3 * (0.05 + 0.95 / 2))  # half-way down
    assert config.learning_rate_at(11) == pytest.approx(5e-5)  # the cosine ends at 5% after the last epoch
    rates = [config.learning_rate_at(e) for e in range(11)]
    assert all(a < b for a, b in zip(rates[:2], rates[1:3])) and all(a > b for a, b in zip(rates[2:], rates[3:]))
    assert TrainConfig(epochs=4, warmup_epochs=0, learning_rate=1e-3).learning_rate_at(0) == pytest.approx(1e-3)
    assert config.as_dict()["augment"]["rotation_deg"] == 180.0 and "assignment" in config.as_dict()["loss"]


def test_network_input_layouts() -> None:
    rgb = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    depth = np.tile(np.linspace(0.5, 1.5, 640, dtype=np.float32), (480, 1))
    depth[240, 320] = 0.0  # a hole
    sample = crop_sample(rgb, depth, np.zeros((0, 4, 2)), np.zeros((0, 4, 2)), evaluation_crop((480, 640)))
    x = network_input(sample, "rgb")
    assert x.shape == (3, 360, 360) and x.dtype == np.float32 and x.flags["C_CONTIGUOUS"]
    np.testing.assert_array_equal(x, sample.rgb.transpose(2, 0, 1) / np.float32(255.0))
    assert 0.0 <= x.min() and x.max() <= 1.0
    y = network_input(sample, "rgd")
    assert y.shape == (3, 360, 360) and y.dtype == np.float32
    np.testing.assert_array_equal(y[:2], x[:2])
    assert not np.array_equal(y[2], x[2])
    assert y[2].min() == 0.0 and y[2].max() == pytest.approx(1.0)
    assert y[2, 240 - 60, 320 - 140] == 0.0  # the hole
    assert y[2, 0, 0] == 0.0 and y[2, 0, -1] == pytest.approx(1.0)  # nearest and farthest valid depth
    assert np.all(np.diff(y[2, 10]) >= 0)
    with pytest.raises(ValueError, match=r"channels: expected 'rgb' or 'rgd', got 'bgr'"):
        network_input(sample, "bgr")


def _sample(positives: np.ndarray) -> CroppedSample:
    return CroppedSample(window=CropWindow(0, 0), rgb=np.zeros((360, 360, 3), np.uint8),
                         depth=np.zeros((360, 360), np.float32), positives=positives,
                         negatives=np.zeros((0, 4, 2)), positives_dropped=0, negatives_dropped=0)


def test_accuracy_counts_unscorable_samples() -> None:
    truth = np.array([180.0, 180.0, 0.3, 60.0, 20.0])
    samples = [_sample(grasp_to_corners(truth)[None]), _sample(grasp_to_corners(truth)[None]),
               _sample(np.zeros((0, 4, 2)))]
    grasps = np.stack([truth + [3.0, 0, 0, 0, 0], truth + [0, 0, math.radians(45.0), 0, 0], truth])
    scores, unscorable = accuracy(grasps, samples)
    assert unscorable == 1
    assert scores == {0.25: 50.0, 0.30: 50.0, 0.35: 50.0, 0.40: 50.0}
    # the unscorable sample is left out, not counted as a miss (2 of 3 would be 66.7 or 33.3)
    assert accuracy(grasps[[0, 2]], [samples[0], samples[2]])[0][0.25] == 100.0
    nothing, count = accuracy(grasps[2:], samples[2:])
    assert count == 1 and all(math.isnan(v) for v in nothing.values()) and len(nothing) == 4


def test_evaluation_samples_are_label_free(images: list[LoadedImage]) -> None:
    moved = images[0]._replace(positives=images[0].positives + 80.0)
    for size in (360, 224):
        a, b = evaluation_samples([images[0], moved], size)
        assert a.window == b.window == evaluation_crop((480, 640), output_size=size)
        np.testing.assert_array_equal(a.rgb, b.rgb)
        assert a.rgb.shape == (size, size, 3) and a.scorable
