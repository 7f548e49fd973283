"""The two halves of the real reference Cornell subset: one to tune the renderer on, one to report on.

Issue 12, item 4 ("no tuning on the test"): renderer choices (gap statistics, opening widths, looks) are
made on the *tuning* half only; results are reported on the *report* half and on all images of the subset,
with Wilson intervals where a proportion is reported.

The rule (fixed, by object, never by image): sort the distinct object ids of the subset's ``z.txt``; the
objects at even positions (0, 2, 4, ...) form the tuning half, those at odd positions the report half. On
the shared subset (images 0100-0148, objects 26-38) that is

* tuning: objects 26, 28, 30, 32, 34, 36, 38 (remote controller, sun glasses, shoe, computer mouse, marker,
  box, box): 26 images;
* report: objects 27, 29, 31, 33, 35, 37 (stapler, shoe, flashlight, tape, sun glasses, box): 23 images.

Both halves hold a shoe, a pair of sun glasses and a box, so neither is a different kind of data. The rule
reads only object ids, so it never changes with the renderer, the detector or the scores.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from graspsr_lib.common.proportions import wilson_interval
from graspsr_lib.grasp.cornell import CornellDataset, load_cornell

HALVES: tuple[str, ...] = ("tuning", "report")


def object_halves(object_ids: Sequence[int]) -> dict[str, list[int]]:
    """``{"tuning": [...], "report": [...]}``: the sorted distinct ``object_ids`` at even / odd positions.

    Raises:
        ValueError: fewer than two distinct objects (no split exists).
    """
    objects = sorted({int(i) for i in object_ids})
    if len(objects) < 2:
        raise ValueError(f"object_halves: {len(objects)} distinct object(s); expected >= 2 to split by object")
    return {"tuning": objects[0::2], "report": objects[1::2]}


def half_image_ids(dataset: CornellDataset | Path | str, half: str) -> list[int]:
    """Image ids of ``half`` (``"tuning"``, ``"report"`` or ``"all"``) of a real Cornell root, sorted."""
    data = dataset if isinstance(dataset, CornellDataset) else load_cornell(Path(dataset))
    if half == "all":
        return sorted(int(i) for i in data.image_ids)
    if half not in HALVES:
        raise ValueError(f"half_image_ids: half = {half!r}; expected one of {HALVES + ('all',)}")
    chosen = set(object_halves(data.object_ids.tolist())[half])
    return sorted(int(s.image_id) for s in data if s.object_id in chosen)


def proportion_record(successes: int, n: int) -> dict[str, float | int]:
    """``{"successes", "n", "rate", "wilson_low", "wilson_high"}`` of a proportion (rates 0-1)."""
    low, high = wilson_interval(successes, n)
    return {"successes": int(successes), "n": int(n), "rate": successes / n if n else math.nan,
            "wilson_low": low, "wilson_high": high}


def width_quartiles(widths: np.ndarray) -> dict[str, float]:
    """``{"n", "p25", "median", "p75"}`` of opening widths ``(N,)`` (pixels)."""
    widths = np.asarray(widths, dtype=np.float64).reshape(-1)
    if not len(widths):
        return {"n": 0, "p25": math.nan, "median": math.nan, "p75": math.nan}
    p25, median, p75 = np.percentile(widths, [25, 50, 75])
    return {"n": int(len(widths)), "p25": float(p25), "median": float(median), "p75": float(p75)}
