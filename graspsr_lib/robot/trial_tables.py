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
