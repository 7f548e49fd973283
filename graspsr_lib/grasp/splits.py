"""Five-fold cross-validation splits of the Cornell dataset (thesis Section 2.3.1).

* image-wise: the images are shuffled into ``k`` folds;
* object-wise: the objects (from ``z.txt``) are shuffled into ``k`` folds, all images of an object in
  the same fold, so a test fold holds only objects never seen in training.

Folds are int64 arrays of **positions** into the given ``image_ids`` (i.e. dataset indices), each sorted
ascending; together they cover every position exactly once. Everything is deterministic per ``seed``
(``numpy.random.default_rng``). Model selection uses :func:`train_val_test`, whose validation part is
carved out of the training folds only.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np


class SplitIndices(NamedTuple):
    """Positions into the dataset: ``train`` and ``val`` come from the training folds, ``test`` is one fold."""

    train: np.ndarray
    val: np.ndarray
    test: np.ndarray


def image_wise_folds(image_ids: Sequence[int] | np.ndarray, k: int = 5, *, seed: int) -> list[np.ndarray]:
    """Shuffle the images into ``k`` folds of (almost) equal size; returns ``k`` position arrays."""
    ids = _unique_ids(image_ids)
    _check_k(k, len(ids), "images")
    order = np.random.default_rng(seed).permutation(len(ids))
    return [np.sort(part) for part in np.array_split(order, k)]


def object_wise_folds(
    image_ids: Sequence[int] | np.ndarray,
    object_ids: Sequence[int] | np.ndarray,
    k: int = 5,
    *,
    seed: int,
) -> list[np.ndarray]:
    """Shuffle the objects into ``k`` folds (almost equal object counts); an image goes with its object.

    Raises:
        ValueError: mismatched lengths, repeated image ids, or fewer objects than folds.
        AssertionError: an object id found in two folds (checked on the result).
    """
    _unique_ids(image_ids)
    objects = np.asarray(object_ids, dtype=np.int64)
    if objects.shape != (len(image_ids),):
        raise ValueError(f"object_ids has shape {objects.shape}; expected ({len(image_ids)},), one per image")
    unique_objects = np.unique(objects)
    _check_k(k, len(unique_objects), "objects")
    shuffled = np.random.default_rng(seed).permutation(unique_objects)
    folds = [np.flatnonzero(np.isin(objects, group)) for group in np.array_split(shuffled, k)]
    check_disjoint_by_object(folds, objects)
    return folds


def check_disjoint_by_object(folds: Sequence[np.ndarray], object_ids: Sequence[int] | np.ndarray) -> None:
    """Raise ``AssertionError`` unless no object id occurs in two of ``folds`` (position arrays)."""
    objects = np.asarray(object_ids)
    owner: dict[int, int] = {}
    for fold_index, fold in enumerate(folds):
        for object_id in np.unique(objects[fold]).tolist():
            if owner.setdefault(object_id, fold_index) != fold_index:
                raise AssertionError(f"object {object_id} is in folds {owner[object_id]} and {fold_index}")


def train_val_test(
    folds: Sequence[np.ndarray],
    test_fold: int,
    val_fraction: float,
    *,
    seed: int,
    object_ids: Sequence[int] | np.ndarray | None = None,
    min_val_images: int = 0,
) -> SplitIndices:
    """Test = ``folds[test_fold]``; validation = a seeded ``val_fraction`` of the other folds; rest = train.

    The test fold never contributes to validation, so model selection never sees it. With ``object_ids``
    (aligned with the positions) the validation part takes whole objects (a ``val_fraction`` share of the
    training objects, at least one), keeping train and validation disjoint by object as the object-wise
    protocol requires; without it, a share of the training images.

    ``min_val_images``: when that share holds fewer images, more are taken in the same seeded order (whole
    objects with ``object_ids``, images without) until the validation part holds at least that many, always
    leaving at least one object (one image) for training. ``0`` (the default) gives exactly the
    ``val_fraction`` split, so every split made before this option is unchanged.
    """
    if isinstance(min_val_images, bool) or not isinstance(min_val_images, (int, np.integer)) or min_val_images < 0:
        raise ValueError(f"min_val_images={min_val_images!r}; expected an integer >= 0")
    if not 0 <= test_fold < len(folds):
        raise ValueError(f"test_fold={test_fold}; expected 0 <= test_fold < {len(folds)}")
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction={val_fraction}; expected 0 <= val_fraction < 1")
    test = np.sort(np.asarray(folds[test_fold], dtype=np.int64))
    pool = np.sort(np.concatenate([np.asarray(f, dtype=np.int64) for i, f in enumerate(folds) if i != test_fold]))
    rng = np.random.default_rng(seed)
    if object_ids is None:
        n_val = int(round(val_fraction * len(pool)))
        n_val = max(n_val, min(min_val_images, len(pool) - 1))
        is_val = np.zeros(len(pool), dtype=bool)
        is_val[rng.permutation(len(pool))[:n_val]] = True
    else:
        objects = np.asarray(object_ids, dtype=np.int64)[pool]
        train_objects = np.unique(objects)
        n_val = max(1, int(round(val_fraction * len(train_objects)))) if val_fraction > 0 else 0
        order = rng.permutation(train_objects)
        if min_val_images > 0:
            images_of = np.array([np.count_nonzero(objects == o) for o in order])
            enough = int(np.searchsorted(np.cumsum(images_of), min_val_images)) + 1  # objects to reach the minimum
            n_val = max(n_val, min(enough, len(order) - 1))
        is_val = np.isin(objects, order[:n_val])
    return SplitIndices(train=pool[~is_val], val=pool[is_val], test=test)


def _unique_ids(image_ids: Sequence[int] | np.ndarray) -> np.ndarray:
    ids = np.asarray(image_ids, dtype=np.int64)
    if ids.ndim != 1:
        raise ValueError(f"image_ids has shape {ids.shape}; expected (N,)")
    if len(np.unique(ids)) != len(ids):
        raise ValueError("image_ids holds repeated ids; expected each image once")
    return ids


def _check_k(k: int, n: int, what: str) -> None:
    if k < 2 or k > n:
        raise ValueError(f"k={k} folds for {n} {what}; expected 2 <= k <= {n}")
