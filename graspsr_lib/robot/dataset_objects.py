"""The objects a rendered dataset may hold, behind one interface: family objects (the default,
:mod:`graspsr_lib.robot.families`) and the earlier pool of scaled meshes (:mod:`graspsr_lib.robot.objects`).

``scenes.jsonl`` records an object as its ``asdict``; :func:`object_from_record` tells the two apart by the
``family`` key's value (a family object's ``parts`` field), so the label-quality check rebuilds either.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from graspsr_lib.robot import families, objects

DatasetObject = objects.PoolObject | families.FamilyObject
GENERATORS: tuple[str, ...] = ("families", "pool")
"""``families``: Cornell's shape vocabulary in the Cornell scene (the default); ``pool``: scaled pybullet_data
meshes on a random table (the earlier generator, kept for the oversized-object test and comparisons)."""


def dataset_pool(generator: str, n_objects: int, seed: int) -> list[DatasetObject]:
    """The ``n_objects`` objects of ``generator`` (:data:`GENERATORS`), deterministic in ``seed``."""
    if generator == "families":
        return families.family_pool(n_objects, seed)
    if generator == "pool":
        return objects.dataset_pool(n_objects, seed)
    raise ValueError(f"rendered dataset generator {generator!r}; expected one of {GENERATORS}")


def object_from_record(record: dict) -> DatasetObject:
    """The object of a ``scenes.jsonl`` ``object`` record (either kind)."""
    if "parts" in record:
        return families.FamilyObject.from_record(record)
    return objects.PoolObject(**{k: tuple(v) if isinstance(v, list) else v for k, v in record.items()})


def load_dataset_object(client: int, obj: DatasetObject, position: Sequence[float],
                        orientation: Sequence[float] = (0, 0, 0, 1), *, rng: np.random.Generator | None = None) -> int:
    """Create ``obj`` in ``client`` (random surfaces with ``rng``); returns the body id."""
    if isinstance(obj, families.FamilyObject):
        return families.load_family_object(client, obj, position, orientation, rng=rng)
    return objects.load_pool_object(client, obj, position, orientation, rng=rng)
