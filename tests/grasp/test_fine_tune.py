"""Fine-tuning the rendered-trained detector on real training folds: starts from its weights, never trains or
selects on a test image, keyed by the start; the real reference split (skipped when the subset is absent)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from graspsr_lib.grasp import experiments as ex
from graspsr_lib.grasp.cornell import CornellDataset, find_cornell_root
from graspsr_lib.grasp.fine_tune import FINE_TUNED, RENDERED_ONLY, TRIVIAL, base_weights, fine_tune_folds, summarise_fine_tuning
from graspsr_lib.grasp.training import DetectorSpec, TrainConfig, cached_detector, load_images, run_key
from tests.grasp.test_training import write_tiny_cornell

ROW = ex.RowSpec(224, True, "darknet19", "rgb")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> tuple[CornellDataset, dict]:
    root = write_tiny_cornell(tmp_path_factory.mktemp("real") / "cornell")
    dataset = CornellDataset.from_root(root)
    return dataset, dict(enumerate(load_images(dataset, progress=False)))


def test_fine_tuning_starts_from_the_base_and_keeps_test_images_out(tmp_path: Path, tiny, monkeypatch) -> None:
    dataset, images = tiny
    config = TrainConfig(epochs=1, batch_size=2, learning_rate=1e-3, seed=1, channels_last=False)
    spec = ROW.detector(0.125)
    base = cached_detector(spec, config, dataset, [0, 1, 2], [3], tmp_path / "cache", images=images, progress=False)
    start = base_weights(base, tmp_path / "cache")
    seen: list[tuple[list[int], list[int], dict]] = []
    import graspsr_lib.grasp.fine_tune as ft

    real_cached = ft.cached_detector

    def spy(spec_, config_, dataset_, train, val, cache_root, **kwargs):
        result = real_cached(spec_, config_, dataset_, train, val, cache_root, **kwargs)
        seen.append(([int(i) for i in train], [int(i) for i in val], spec_.as_dict()))
        return result

    monkeypatch.setattr(ft, "cached_detector", spy)
    result = fine_tune_folds(base, ROW, dataset, images, config, tmp_path / "cache", k=3, seed=0, val_fraction=0.3,
                             progress=False)
    splits = ex.fold_splits(dataset, "object", k=3, seed=0, val_fraction=0.3)
    assert len(seen) == 3
    for (train, val, spec_dict), parts in zip(seen, splits):
        test = {int(i) for i in parts.test}
        assert not test & set(train) and not test & set(val) and val  # validation: training-side objects only
        assert spec_dict["init_from"] == str(start)
    per_fold = result.per_fold
    assert set(per_fold["model"]) == {FINE_TUNED, RENDERED_ONLY, TRIVIAL} and len(per_fold) == 9
    assert set(result.outcomes["model"]) == {FINE_TUNED, RENDERED_ONLY}
    summary = summarise_fine_tuning(per_fold)
    assert summary.set_index("model").loc[FINE_TUNED, "n_test"] == len(dataset)  # every image tested once
    # the fine-tuned model started at the base's weights: with a zero learning rate it stays the base
    frozen = TrainConfig(epochs=1, batch_size=2, learning_rate=1e-12, seed=1, channels_last=False, weight_decay=0.0)
    still = fine_tune_folds(base, ROW, dataset, images, frozen, tmp_path / "cache", k=3, seed=0, val_fraction=0.3,
                            progress=False)
    tuned = still.models[(ROW.label(), "object", 0)].model.state_dict()
    for name, value in base.model.state_dict().items():
        if value.is_floating_point() and "running" not in name:
            assert torch.allclose(tuned[name], value, atol=1e-6), name
    # the start is part of the cache key: another base, another key
    other = DetectorSpec(**{**spec.as_dict(), "init_from": str(start)})
    assert run_key(other, config, dataset, [0], [1]).short != run_key(spec, config, dataset, [0], [1]).short


def test_real_reference_folds_keep_test_objects_out(reference_dir: Path) -> None:
    root = find_cornell_root(reference_dir)
    if root is None:
        pytest.skip(f"no Cornell reference subset under {reference_dir}")
    dataset = CornellDataset.from_root(root)
    objects = np.array([s.object_id for s in dataset])
    for parts in ex.fold_splits(dataset, "object", k=3, seed=0, val_fraction=0.15):
        test_objects = set(objects[parts.test])
        assert len(parts.val) > 0
        assert not test_objects & set(objects[parts.train]) and not test_objects & set(objects[parts.val])
