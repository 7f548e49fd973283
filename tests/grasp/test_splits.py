"""Image-wise and object-wise k-fold splits: coverage, determinism, disjointness by object."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from graspsr_lib.grasp.cornell import CornellDataset
from graspsr_lib.grasp.splits import (
    check_disjoint_by_object,
    image_wise_folds,
    object_wise_folds,
    train_val_test,
)


def _synthetic(n_objects: int = 40, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Image ids 100.. with 1-7 images per object, objects numbered non-contiguously."""
    counts = np.random.default_rng(seed).integers(1, 8, size=n_objects)
    objects = np.repeat(np.arange(n_objects) * 3 + 5, counts)
    return np.arange(100, 100 + len(objects)), objects


def _assert_partition(folds: list[np.ndarray], n: int) -> None:
    joined = np.concatenate(folds)
    assert np.array_equal(np.sort(joined), np.arange(n)), "every image exactly once"


def test_image_wise_folds_cover_once_and_balance() -> None:
    ids, _ = _synthetic()
    folds = image_wise_folds(ids, k=5, seed=0)
    assert len(folds) == 5
    _assert_partition(folds, len(ids))
    sizes = [len(f) for f in folds]
    assert max(sizes) - min(sizes) <= 1
    assert all(np.array_equal(f, np.sort(f)) for f in folds)


def test_image_wise_folds_deterministic_and_seed_dependent() -> None:
    ids, _ = _synthetic()
    a, b, c = (image_wise_folds(ids, k=5, seed=s) for s in (7, 7, 8))
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))


def test_image_wise_folds_are_shuffled() -> None:
    ids, _ = _synthetic()
    first = image_wise_folds(ids, k=5, seed=0)[0]
    assert not np.array_equal(first, np.arange(len(first))), "not the sorted list cut in pieces"


def test_object_wise_folds_synthetic() -> None:
    ids, objects = _synthetic()
    folds = object_wise_folds(ids, objects, k=5, seed=1)
    _assert_partition(folds, len(ids))
    check_disjoint_by_object(folds, objects)
    per_fold = [set(objects[f].tolist()) for f in folds]
    assert all(len(s) == 8 for s in per_fold), "40 objects shuffled into 5 folds of 8"
    for fold, fold_objects in zip(folds, per_fold):
        # all images of each object of the fold are in the fold
        assert np.array_equal(fold, np.flatnonzero(np.isin(objects, list(fold_objects))))
    again = object_wise_folds(ids, objects, k=5, seed=1)
    other = object_wise_folds(ids, objects, k=5, seed=2)
    assert all(np.array_equal(x, y) for x, y in zip(folds, again))
    assert not all(np.array_equal(x, y) for x, y in zip(folds, other))


def test_object_wise_folds_on_reference_subset(cornell_reference: Path) -> None:
    dataset = CornellDataset.from_root(cornell_reference)
    for seed in range(5):
        folds = object_wise_folds(dataset.image_ids, dataset.object_ids, k=5, seed=seed)
        _assert_partition(folds, len(dataset))
        check_disjoint_by_object(folds, dataset.object_ids)
        assert sorted(len(set(dataset.object_ids[f].tolist())) for f in folds) == [2, 2, 3, 3, 3]


def test_disjointness_check_catches_a_shared_object() -> None:
    objects = np.array([1, 1, 2, 2])
    check_disjoint_by_object([np.array([0, 1]), np.array([2, 3])], objects)
    with pytest.raises(AssertionError, match="object 1 is in folds 0 and 1"):
        check_disjoint_by_object([np.array([0, 2]), np.array([1, 3])], objects)


def test_bad_inputs() -> None:
    with pytest.raises(ValueError, match="repeated ids"):
        image_wise_folds([1, 2, 2, 3, 4, 5], k=2, seed=0)
    with pytest.raises(ValueError, match="k=6 folds for 5 images"):
        image_wise_folds([1, 2, 3, 4, 5], k=6, seed=0)
    with pytest.raises(ValueError, match="k=5 folds for 3 objects"):
        object_wise_folds(range(6), [0, 0, 1, 1, 2, 2], k=5, seed=0)
    with pytest.raises(ValueError, match="one per image"):
        object_wise_folds(range(6), [0, 1], k=2, seed=0)


def test_train_val_test_never_takes_validation_from_the_test_fold() -> None:
    ids, _ = _synthetic()
    folds = image_wise_folds(ids, k=5, seed=0)
    for test_fold in range(5):
        split = train_val_test(folds, test_fold, 0.1, seed=4)
        assert np.array_equal(split.test, folds[test_fold])
        assert not set(split.val) & set(split.test) and not set(split.train) & set(split.test)
        assert not set(split.train) & set(split.val)
        _assert_partition([split.train, split.val, split.test], len(ids))
        assert len(split.val) == round(0.1 * (len(ids) - len(split.test)))
    a, b = (train_val_test(folds, 2, 0.2, seed=9) for _ in range(2))
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a.val, train_val_test(folds, 2, 0.2, seed=10).val)


def test_train_val_test_by_object() -> None:
    ids, objects = _synthetic()
    folds = object_wise_folds(ids, objects, k=5, seed=0)
    split = train_val_test(folds, 0, 0.25, seed=1, object_ids=objects)
    check_disjoint_by_object([split.train, split.val, split.test], objects)
    assert len(set(objects[split.val].tolist())) == 8, "a quarter of the 32 training objects"
    _assert_partition([split.train, split.val, split.test], len(ids))
    with pytest.raises(ValueError, match="test_fold=5"):
        train_val_test(folds, 5, 0.1, seed=0)
    with pytest.raises(ValueError, match="val_fraction=1.0"):
        train_val_test(folds, 0, 1.0, seed=0)


def test_min_val_images_takes_more_whole_objects_from_the_training_folds_only() -> None:
    ids, objects = _synthetic()
    folds = object_wise_folds(ids, objects, k=5, seed=0)
    base = train_val_test(folds, 0, 0.05, seed=1, object_ids=objects)
    assert np.array_equal(train_val_test(folds, 0, 0.05, seed=1, object_ids=objects, min_val_images=0).val, base.val)
    wanted = len(base.val) + 25
    grown = train_val_test(folds, 0, 0.05, seed=1, object_ids=objects, min_val_images=wanted)
    assert len(grown.val) >= wanted
    assert set(objects[base.val].tolist()) < set(objects[grown.val].tolist()), "the same seeded order, extended"
    np.testing.assert_array_equal(grown.test, base.test)  # the test fold is untouched
    check_disjoint_by_object([grown.train, grown.val, grown.test], objects)
    _assert_partition([grown.train, grown.val, grown.test], len(ids))
    # no object more than needed: the validation objects are a prefix of the seeded order of the training
    # objects, and without its last object the minimum is not reached
    order = np.random.default_rng(1).permutation(np.unique(objects[np.concatenate([grown.train, grown.val])]))
    n_val = len(set(objects[grown.val].tolist()))
    assert set(order[:n_val].tolist()) == set(objects[grown.val].tolist())
    assert np.isin(objects, order[:n_val - 1]).sum() < wanted
    # a minimum above the training images leaves one object for training
    most = train_val_test(folds, 0, 0.05, seed=1, object_ids=objects, min_val_images=10**6)
    assert len(set(objects[most.train].tolist())) == 1 and len(most.train) > 0
    # image-wise: images instead of objects
    image_folds = image_wise_folds(ids, k=5, seed=0)
    assert len(train_val_test(image_folds, 0, 0.01, seed=2, min_val_images=30).val) == 30
    with pytest.raises(ValueError, match=r"min_val_images=-1; expected an integer >= 0"):
        train_val_test(folds, 0, 0.1, seed=0, object_ids=objects, min_val_images=-1)
