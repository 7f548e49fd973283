"""The table "grasp accuracy vs camera resolution" and the conclusion its verdicts support.

:func:`resolution_table`: one line per (dataset, row, trained on), the accuracy (%) under each camera and
threshold, the rule's verdict beside it, and the SR cost (ms per frame, x2 and x4 input, this CPU).
:func:`conclusion`: the sentence the verdicts support (SR helps, helps only in some conditions, or no help
was resolved), computed, never typed in.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from graspsr_lib.sr_grasp import verdicts as vd
from graspsr_lib.sr_grasp.front_ends import BICUBIC, NONE
from graspsr_lib.sr_grasp.resolution import HIGH_RESOLUTION, LOWRES_ROW

KEYS = ["dataset", "row", "trained_on"]


def resolution_table(long: pd.DataFrame, cameras: Sequence[str], thresholds: Sequence[str]) -> pd.DataFrame:
    """The wide table of the long results of :func:`graspsr_lib.sr_grasp.resolution.evaluate_dataset`:
    ``<camera>_<t>`` accuracy, ``<camera>_<t>_verdict``, ``<camera>_n`` scored images, and
    ``sr_ms_x2`` / ``sr_ms_x4`` (the front end's cost on a 180 / 90 px frame). Rows keep their first order."""
    rows = []
    for key, group in long.groupby(KEYS, sort=False):
        entry = dict(zip(KEYS, key))
        by_camera = group.set_index("camera")
        for camera in cameras:
            present = camera in by_camera.index
            entry[f"{camera}_n"] = int(by_camera.loc[camera, "n_scored"]) if present else pd.NA
            for t in thresholds:
                entry[f"{camera}_{t}"] = float(by_camera.loc[camera, f"acc_{t}"]) if present else np.nan
                if camera != "x1":
                    entry[f"{camera}_{t}_verdict"] = str(by_camera.loc[camera, f"verdict_{t}"]) if present else ""
        for camera, label in (("x2", "sr_ms_x2"), ("x4", "sr_ms_x4")):
            entry[label] = float(by_camera.loc[camera, "sr_ms_per_frame"]) if camera in by_camera.index else np.nan
        entry["images"] = group["images"].iloc[0]
        entry["untestable_reason"] = "; ".join(dict.fromkeys(r for r in group["untestable_reason"] if r))
        rows.append(entry)
    return pd.DataFrame(rows)


def sr_rows(long: pd.DataFrame) -> pd.DataFrame:
    """The lines of SR front ends (not bicubic, not the high-resolution or low-resolution-detector rows)."""
    return long[~long["row"].isin([BICUBIC, HIGH_RESOLUTION, LOWRES_ROW]) & (long["trained_on"] != NONE)]


def conclusion(long: pd.DataFrame, threshold: str = "25") -> str:
    """What the verdicts at ``threshold`` support, over the SR rows of every dataset and low-resolution camera.

    * every SR verdict not testable: no conclusion at this budget;
    * some SR row helps on every dataset under some camera: SR helps (naming where);
    * some SR row helps somewhere only: SR helps only in some conditions (naming them);
    * none helps: no help from SR was resolved (naming the testable comparisons)."""
    rows = sr_rows(long)
    column = f"verdict_{threshold}"
    testable = rows[rows[column] != vd.NOT_TESTABLE]
    if rows.empty or testable.empty:
        return (f"No conclusion at this budget: every SR comparison rests on a network that did not converge (the "
                f"360 detector or an SR module; {len(rows)} comparisons not testable at Jaccard {threshold}%).")
    helps = testable[testable[column] == vd.HELPS]
    if helps.empty:
        return (f"SR did not measurably help: none of the {len(testable)} testable comparisons with bicubic at "
                f"Jaccard {threshold}% met the rule (McNemar p < {vd.ALPHA}, gain > {vd.MIN_GAIN_POINTS:g} points); "
                f"{len(rows) - len(testable)} were not testable.")
    where = sorted({f"{r.row} ({r.trained_on}) on {r.dataset} {r.camera}" for r in helps.itertuples()})
    datasets = set(long["dataset"])
    if set(helps["dataset"]) == datasets:
        return f"SR helps at Jaccard {threshold}% on every dataset: {'; '.join(where)}."
    return (f"SR helps only in some conditions at Jaccard {threshold}%: {'; '.join(where)} "
            f"({len(helps)} of {len(testable)} testable comparisons).")


def best_front_end(long: pd.DataFrame, *, camera: str = "x4", threshold: str = "25",
                   dataset: str = "rendered") -> tuple[str, str]:
    """``(row, trained_on)`` of the SR front end with the highest accuracy on ``dataset`` under ``camera``
    among rows run on all images (ties: first); the robot check's SR front end. ``ValueError`` with none."""
    rows = sr_rows(long)
    rows = rows[(rows["dataset"] == dataset) & (rows["camera"] == camera) & (rows["images"] == "all")]
    if rows.empty:
        raise ValueError(f"best_front_end: no SR row on {dataset!r} under camera {camera!r}")
    best = rows.iloc[int(np.argmax(rows[f"acc_{threshold}"].to_numpy(float)))]
    return str(best["row"]), str(best["trained_on"])
