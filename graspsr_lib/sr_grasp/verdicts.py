"""The verdict rule of notebook 07: does a front end help the detector, against bicubic, on the same images?

Rule (:data:`RULE`): the row and bicubic are paired on the test images both were scored on (same camera, same
detector, same images; :func:`paired`); McNemar's test on the discordant images
(:func:`graspsr_lib.grasp.claims.mcnemar`: exact binomial below 25 discordant images, else chi-square with
continuity correction). **helps**: ``p <`` :data:`ALPHA` and a gain of more than :data:`MIN_GAIN_POINTS`
points; **not resolved** otherwise; **not testable at this budget** when a network of the row (an SR module by
Chapter III's convergence rule, or the low-resolution detector by Chapter II's) did not converge: never a
verdict then.
"""
from __future__ import annotations

from typing import NamedTuple

import pandas as pd

from graspsr_lib.grasp.claims import mcnemar

ALPHA = 0.05
"""Significance level of McNemar's test."""
MIN_GAIN_POINTS = 2.0
"""A front end helps only with a gain of more than this many accuracy points over bicubic."""
HELPS, NOT_RESOLVED, NOT_TESTABLE = "helps", "not resolved", "not testable at this budget"
VERDICTS: tuple[str, ...] = (HELPS, NOT_RESOLVED, NOT_TESTABLE)
RULE_KEY = "front-end rule"
RULE = (f"against bicubic on the same test images (same camera, detector and images): McNemar's test on the "
        f"discordant images (exact binomial below 25, else chi-square with continuity correction); helps: "
        f"p < {ALPHA} and a gain of more than {MIN_GAIN_POINTS:g} accuracy points; not resolved otherwise; not "
        "testable at this budget when a network of the row did not converge (SR modules: Chapter III's rule; "
        "detectors: Chapter II's), never a verdict then")


class Paired(NamedTuple):
    """A row against the reference on ``n`` shared scorable images: accuracies (%), ``gain_points`` (row minus
    reference), ``only_row`` / ``only_reference`` (discordant counts), McNemar's ``p`` and its ``test``."""

    n: int
    row_pct: float
    reference_pct: float
    gain_points: float
    only_row: int
    only_reference: int
    p: float
    test: str


def paired(row: pd.DataFrame, reference: pd.DataFrame, column: str) -> Paired:
    """Pair two outcome frames (:mod:`.outcomes`) on ``image_id`` (images scorable in both) at ``column``
    (e.g. ``correct_25``). ``ValueError`` when an image id repeats in either frame."""
    for name, frame in (("row", row), ("reference", reference)):
        if frame["image_id"].duplicated().any():
            raise ValueError(f"paired: image ids repeat in the {name} outcomes; expected one line per image")
    both = row.merge(reference, on="image_id", suffixes=("_row", "_ref"))
    both = both[both["scorable_row"] & both["scorable_ref"]]
    a, b = both[f"{column}_row"].astype(bool), both[f"{column}_ref"].astype(bool)
    n = len(both)
    only_row, only_ref = int((a & ~b).sum()), int((~a & b).sum())
    test = mcnemar(only_row, only_ref)
    row_pct = 100.0 * float(a.mean()) if n else float("nan")
    ref_pct = 100.0 * float(b.mean()) if n else float("nan")
    return Paired(n, row_pct, ref_pct, row_pct - ref_pct, only_row, only_ref, test.p, test.method)


def verdict(gain_points: float, p: float, *, testable: bool) -> str:
    """:data:`RULE` on one comparison: :data:`NOT_TESTABLE` unless ``testable``; :data:`HELPS` when
    ``p < ALPHA`` and ``gain_points > MIN_GAIN_POINTS``; :data:`NOT_RESOLVED` otherwise (NaN included)."""
    if not testable:
        return NOT_TESTABLE
    if p < ALPHA and gain_points > MIN_GAIN_POINTS:
        return HELPS
    return NOT_RESOLVED


def min_discordant_to_resolve(alpha: float = ALPHA) -> int:
    """The fewest discordant images, all in the row's favour, with which McNemar's test (as :func:`paired` runs
    it) gives ``p < alpha``: fewer discordant images can never give :data:`HELPS`. ``ValueError`` unless
    ``0 < alpha < 1``."""
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"min_discordant_to_resolve: alpha = {alpha}; expected 0 < alpha < 1")
    n = 1
    while mcnemar(n, 0).p >= alpha:
        n += 1
    return n
