"""The tables of the robot trials (Table 2.2): success per method and object with Wilson intervals, the
layout of Table 2.2, and the failure breakdown; from the rows of :func:`graspsr_lib.robot.trials.run_trials`."""
from __future__ import annotations

from collections.abc import Sequence

import pandas as pd

from graspsr_lib.common.proportions import wilson_interval
from graspsr_lib.robot.objects import NOVEL_OBJECTS

NOVEL_OBJECT_ORDER: tuple[str, ...] = tuple(NOVEL_OBJECTS)
"""Table 2.2's rows: toothbrush, candy, earphone cap, cable, styrofoam bowl, L-wrench."""
FAILURES: tuple[str, ...] = ("no detection", "unreachable", "missed", "slipped")
"""The failure kinds of a trial, in the breakdown's column order."""


def _check_trials(trials: pd.DataFrame, columns: Sequence[str]) -> None:
    missing = [c for c in columns if c not in trials.columns]
    if missing:
        raise ValueError(f"trials table lacks columns {missing}; expected run_trials' rows")


def success_table(trials: pd.DataFrame, z: float = 1.96) -> pd.DataFrame:
    """Per method and object (and ``average`` over the method's trials): ``successes``, ``n``,
    ``success_pct`` and the Wilson interval ``ci_low_pct``, ``ci_high_pct`` (``z`` = 1.96: 95%).
    Objects in the order of Table 2.2; the average is over trials (equal repetitions: the thesis's mean)."""
    _check_trials(trials, ["method", "object", "success"])
    rows = []
    order = [o for o in NOVEL_OBJECT_ORDER if o in set(trials["object"])]
    order += [o for o in dict.fromkeys(trials["object"]) if o not in order]
    for method, group in trials.groupby("method", sort=False):
        parts = [(name, group[group["object"] == name]) for name in order] + [("average", group)]
        for name, part in parts:
            if not len(part):
                continue
            k, n = int(part["success"].sum()), len(part)
            low, high = wilson_interval(k, n, z)
            rows.append({"method": method, "object": name, "successes": k, "n": n, "success_pct": 100.0 * k / n,
                         "ci_low_pct": 100.0 * low, "ci_high_pct": 100.0 * high})
    return pd.DataFrame(rows)


def success_matrix(table: pd.DataFrame) -> pd.DataFrame:
    """Table 2.2's layout of a :func:`success_table`: objects (then ``average``) by methods, success %."""
    wide = table.pivot(index="object", columns="method", values="success_pct")
    objects = list(dict.fromkeys(table["object"]))
    return wide.loc[objects, list(dict.fromkeys(table["method"]))]


def failure_breakdown(trials: pd.DataFrame, *, by_object: bool = False) -> pd.DataFrame:
    """Counts of successes and of each failure (:data:`FAILURES`) per method (and object when ``by_object``),
    with ``n``."""
    _check_trials(trials, ["method", "object", "failure"])
    keys = ["method", "object"] if by_object else ["method"]
    outcome = trials["failure"].replace("", "success")
    counts = pd.crosstab([trials[k] for k in keys], outcome)
    for column in ("success", *FAILURES):
        if column not in counts.columns:
            counts[column] = 0
    counts = counts[["success", *FAILURES]]
    counts["n"] = counts.sum(axis=1)
    counts = counts.reset_index()
    counts.columns.name = None
    method_order = {m: i for i, m in enumerate(dict.fromkeys(trials["method"]))}
    object_order = {o: i for i, o in enumerate(NOVEL_OBJECT_ORDER)}
    sort = counts["method"].map(method_order)
    if by_object:
        counts = counts.assign(_m=sort, _o=counts["object"].map(object_order).fillna(len(object_order)))
        return counts.sort_values(["_m", "_o"]).drop(columns=["_m", "_o"]).reset_index(drop=True)
    return counts.assign(_m=sort).sort_values("_m").drop(columns="_m").reset_index(drop=True)


MISS_CAUSES: tuple[str, ...] = ("object under the open jaws", "nothing between the jaws", "between the jaws")
"""Why a ``missed`` grasp failed, read from the depth the plan was made from (what the robot saw, before it
moved): material under an open finger (the fingers come down on the object: it is wider than the open
gripper there, or the grasp is off-centre on its edge), no material between the open jaws (the grasp is off
the object), or material between the jaws and none under them (the grasp was feasible as seen; it was lost
in closing or lifting)."""
UNDER_JAWS_MIN_MM = 5.0
"""Height (mm above the table) of the highest surface under an open finger from which the object counts as
under the jaws: above the table's depth noise (about 1 mm) and above a thin part lying partly under a finger
in a grasp that holds (the 4 mm cable shows up to 2.3 mm there)."""


def miss_cause(jaw_gap_mm: float, under_jaws_mm: float) -> str:
    """The :data:`MISS_CAUSES` entry of a missed grasp from its plan's ``gap_mm`` (NaN or not positive: nothing
    to squeeze) and ``under_mm`` (mm); ``ValueError`` when ``under_mm`` is NaN (a missed grasp always had a
    plan: the row is not from :func:`graspsr_lib.robot.trials.run_trials` of this code)."""
    if not under_jaws_mm == under_jaws_mm:  # NaN
        raise ValueError("miss_cause: under_jaws_mm is NaN; expected the plan's under_mm of a missed grasp")
    if under_jaws_mm >= UNDER_JAWS_MIN_MM:
        return MISS_CAUSES[0]
    if not jaw_gap_mm > 0:  # NaN included
        return MISS_CAUSES[1]
    return MISS_CAUSES[2]


def miss_causes(trials: pd.DataFrame) -> pd.DataFrame:
    """Per method (order of appearance): ``missed`` trials and how many fall under each of
    :data:`MISS_CAUSES` (:func:`miss_cause`), with the share of the misses with the object under the jaws."""
    _check_trials(trials, ["method", "failure", "jaw_gap_mm", "under_jaws_mm"])
    rows = []
    for method, group in trials.groupby("method", sort=False):
        missed = group[group["failure"] == "missed"]
        causes = [miss_cause(float(g), float(u)) for g, u in zip(missed["jaw_gap_mm"], missed["under_jaws_mm"])]
        row = {"method": method, "missed": len(missed), **{c: causes.count(c) for c in MISS_CAUSES}}
        row["under_jaws_pct_of_missed"] = 100.0 * row[MISS_CAUSES[0]] / len(missed) if len(missed) else float("nan")
        rows.append(row)
    return pd.DataFrame(rows)
