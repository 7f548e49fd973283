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
                    same = by_camera.loc[camera, "same_as"] if present and "same_as" in by_camera.columns else ""
                    same = "" if pd.isna(same) else str(same)
                    entry[f"{camera}_{t}_verdict"] = ((f"same as {same}" if same
                                                       else str(by_camera.loc[camera, f"verdict_{t}"]))
                                                      if present else "")
        for camera, label in (("x2", "sr_ms_x2"), ("x4", "sr_ms_x4")):
            entry[label] = float(by_camera.loc[camera, "sr_ms_per_frame"]) if camera in by_camera.index else np.nan
        entry["images"] = group["images"].iloc[0]
        entry["untestable_reason"] = "; ".join(dict.fromkeys(r for r in group["untestable_reason"] if r))
        rows.append(entry)
    return pd.DataFrame(rows)


def sr_rows(long: pd.DataFrame) -> pd.DataFrame:
    """The lines of SR front ends (not bicubic, not the high-resolution or low-resolution-detector rows), each
    comparison once: a line repeating another front end's (``same_as``, EMBSR x2 = EDSR-PP) is left out."""
    rows = long[~long["row"].isin([BICUBIC, HIGH_RESOLUTION, LOWRES_ROW]) & (long["trained_on"] != NONE)]
    if "same_as" in rows.columns:
        rows = rows[rows["same_as"].isna() | (rows["same_as"] == "")]
    return rows


def ensemble_caveat(long: pd.DataFrame, threshold: str = "25") -> str:
    """What the self-ensembled rows' subset allows (empty when there are none): on ``n`` paired images McNemar's
    test needs at least :func:`~graspsr_lib.sr_grasp.verdicts.min_discordant_to_resolve` discordant images, all
    in the row's favour, for a verdict "helps"."""
    rows = sr_rows(long)
    rows = rows[rows["images"] == "ensemble subset"]
    if rows.empty:
        return ""
    n = int(rows["n_scored"].max())
    need = vd.min_discordant_to_resolve()
    names, images = ", ".join(dict.fromkeys(rows["row"])), f"{n} image{'' if n == 1 else 's'}"
    start = (f"The self-ensembled rows ({names}) run on a subset of at most {images}: McNemar's test gives "
             f"p < {vd.ALPHA} only with at least {need} discordant images all in the row's favour")
    if n < need:
        return f"{start}, more than the subset holds, so they cannot show help at Jaccard {threshold}%."
    return (f"{start}, a gain of {100.0 * need / n:.0f} points or more on those images; they can hardly show help "
            f"at Jaccard {threshold}%.")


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
