"""The thesis's Table 2.1 claims judged on paired per-image outcomes (McNemar's test), with the effect in points.

A claim ("offset beats no offset", ...) is one or more row pairs ``(better, worse)``. A pair is judged on
the test images both rows were scored on, pooled over the folds both ran (the same images for both: a fold's
test images do not depend on the row). Each image is a pair of outcomes (correct or not, rectangle metric at
the judged Jaccard threshold); only the discordant images count: ``b`` where only ``better`` is correct,
``c`` where only ``worse`` is. McNemar's test of ``b`` against ``c``: exact binomial (two-sided,
``Bin(b + c, 1/2)``) when ``b + c <`` :data:`EXACT_BELOW`, else the chi-square statistic with continuity
correction ``(|b - c| - 1)^2 / (b + c)`` on one degree of freedom. The effect is
``100 (b - c) / n`` points, the accuracy difference on the ``n`` paired images.

Verdict of a pair (:func:`pair_verdict`): **not testable at this budget** when either row did not converge on a
fold it is judged on (:mod:`graspsr_lib.grasp.convergence`): a row that has not learned says nothing about
the claim, so it can never contradict it; otherwise **holds** when the effect has the claimed sign (positive)
and ``p <`` :data:`ALPHA`, **contradicted** when it is negative and ``p < ALPHA``, **not resolved**
otherwise (also with no paired images: ``test`` "no paired images", convergence not stated). A claim
holds when all its pairs hold; it is not testable when any pair is not testable, else contradicted when
any pair is contradicted, else not resolved.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import pandas as pd
from scipy import stats

from graspsr_lib.grasp.experiments import CLAIMS, THRESHOLD_COLUMNS, Claim

ALPHA = 0.05
"""Significance level of the verdicts."""
EXACT_BELOW = 25
"""Discordant counts ``b + c`` below this use the exact binomial test; from it on, chi-square."""
HOLDS, CONTRADICTED, NOT_RESOLVED, NOT_TESTABLE = "holds", "contradicted", "not resolved", "not testable at this budget"
VERDICTS: tuple[str, ...] = (HOLDS, CONTRADICTED, NOT_RESOLVED, NOT_TESTABLE)
RULE = (f"per-image paired outcomes pooled over the shared folds; McNemar's test (exact binomial below {EXACT_BELOW} "
        f"discordant images, else chi-square with continuity correction); holds: effect > 0 and p < {ALPHA}; "
        f"contradicted: effect < 0 and p < {ALPHA}; not resolved otherwise; not testable at this budget when a row "
        "did not converge (never contradicted)")


class McNemar(NamedTuple):
    """McNemar's test of ``b`` (only the first correct) against ``c`` (only the second): two-sided ``p``
    and the ``method`` (``"exact binomial"``, ``"chi-square, continuity corrected"`` or ``"no discordant
    pairs"``)."""

    p: float
    method: str


def mcnemar(b: int, c: int) -> McNemar:
    """McNemar's test on the discordant counts ``b`` and ``c`` (non-negative integers); see the module."""
    if min(b, c) < 0 or int(b) != b or int(c) != c:
        raise ValueError(f"discordant counts b={b}, c={c}: expected non-negative integers")
    b, c = int(b), int(c)
    n = b + c
    if n == 0:
        return McNemar(1.0, "no discordant pairs")
    if n < EXACT_BELOW:
        return McNemar(float(stats.binomtest(b, n, 0.5).pvalue), "exact binomial")
    statistic = (abs(b - c) - 1.0) ** 2 / n
    return McNemar(float(stats.chi2.sf(statistic, df=1)), "chi-square, continuity corrected")


def pair_verdict(effect: float, p: float, *, testable: bool) -> str:
    """One of :data:`VERDICTS` for a pair with ``effect`` (points, claimed sign positive) and ``p``."""
    if not testable:
        return NOT_TESTABLE
    if math.isfinite(effect) and p < ALPHA:
        if effect > 0:
            return HOLDS
        if effect < 0:
            return CONTRADICTED
    return NOT_RESOLVED


def claim_verdict(pair_verdicts: Sequence[str]) -> str:
    """The verdict of a claim from those of its pairs (see the module docstring)."""
    if not pair_verdicts:
        return NOT_RESOLVED
    if all(v == HOLDS for v in pair_verdicts):
        return HOLDS
    for verdict in (NOT_TESTABLE, CONTRADICTED):
        if verdict in pair_verdicts:
            return verdict
    return NOT_RESOLVED


class Paired(NamedTuple):
    """The paired outcomes of two rows: ``n`` images, ``b`` / ``c`` discordant counts, the ``folds`` shared,
    and each row's accuracy (%) on the paired images."""

    n: int
    b: int
    c: int
    folds: tuple[int, ...]
    better_accuracy: float
    worse_accuracy: float


def paired_outcomes(outcomes: pd.DataFrame, better: str, worse: str, *, split: str, column: str) -> Paired:
    """Pair the per-image outcomes of rows ``better`` and ``worse`` (labels) on ``split``, at threshold
    ``column`` (``"25"`` ...), over the images scored for both.

    ``outcomes``: one line per (split, fold, row, image) with ``scorable`` and ``correct_<column>`` (see
    :func:`graspsr_lib.grasp.experiments.image_outcomes`).
    """
    data = outcomes[(outcomes["split"] == split) & outcomes["scorable"].astype(bool)]
    keys = ["fold", "image_id"]
    a = data[data["row"] == better][keys + [f"correct_{column}"]]
    z = data[data["row"] == worse][keys + [f"correct_{column}"]]
    joined = a.merge(z, on=keys, suffixes=("_better", "_worse"), validate="one_to_one")
    first = joined[f"correct_{column}_better"].to_numpy(dtype=bool)
    second = joined[f"correct_{column}_worse"].to_numpy(dtype=bool)
    n = len(joined)
    return Paired(n, int(np.sum(first & ~second)), int(np.sum(~first & second)),
                  tuple(sorted(int(f) for f in joined["fold"].unique())),
                  100.0 * float(first.mean()) if n else math.nan, 100.0 * float(second.mean()) if n else math.nan)


def _converged_on(per_fold: pd.DataFrame, label: str, split: str, folds: Sequence[int]) -> tuple[bool, str]:
    """Whether row ``label`` converged on every one of ``folds`` of ``split`` (per_fold's ``converged``
    column), and the reasons where not."""
    rows = per_fold[(per_fold["row"] == label) & (per_fold["split"] == split) & per_fold["fold"].isin(list(folds))]
    failed = rows[~rows["converged"].astype(bool)]
    reasons = [f"{label} fold {int(r.fold)}: {r.convergence_reason}" for r in failed.itertuples()]
    return len(failed) == 0, "; ".join(reasons)


def judge_claims(outcomes: pd.DataFrame, per_fold: pd.DataFrame, *, split: str = "object", threshold: float = 0.25,
                 claims: Sequence[Claim] = CLAIMS) -> pd.DataFrame:
    """Each claim judged by paired per-image outcomes (the module's rule); one line per row pair, with the
    effect in points, the discordant counts, McNemar's ``p`` and method, each row's convergence, the pair's
    and the claim's verdict.

    ``per_fold``: the cross-validation's per-fold table with ``converged`` and ``convergence_reason``
    (:func:`graspsr_lib.grasp.experiments.cross_validate`).
    """
    column = THRESHOLD_COLUMNS[threshold]
    out = []
    for claim in claims:
        lines = []
        for better, worse in claim.pairs:
            paired = paired_outcomes(outcomes, better.label(), worse.label(), split=split, column=column)
            effect = 100.0 * (paired.b - paired.c) / paired.n if paired.n else math.nan
            test = mcnemar(paired.b, paired.c) if paired.n else McNemar(math.nan, "no paired images")
            ok_better, why_better = _converged_on(per_fold, better.label(), split, paired.folds)
            ok_worse, why_worse = _converged_on(per_fold, worse.label(), split, paired.folds)
            verdict = pair_verdict(effect, test.p, testable=ok_better and ok_worse)
            if not paired.n:  # neither row judged on shared images: nothing to say about convergence either
                ok_better = ok_worse = None
            lines.append({"claim": claim.name, "better": better.label(), "worse": worse.label(), "split": split,
                          "threshold": column, "shared_folds": len(paired.folds), "paired_images": paired.n,
                          "better_accuracy": paired.better_accuracy, "worse_accuracy": paired.worse_accuracy,
                          "effect_points": effect, "only_better_correct": paired.b, "only_worse_correct": paired.c,
                          "p_value": test.p, "test": test.method,
                          "better_converged": ok_better, "worse_converged": ok_worse,
                          "not_converged": "; ".join(r for r in (why_better, why_worse) if r),
                          "pair_verdict": verdict})
        overall = claim_verdict([line["pair_verdict"] for line in lines])
        out += [{**line, "claim_verdict": overall} for line in lines]
    return pd.DataFrame(out)
