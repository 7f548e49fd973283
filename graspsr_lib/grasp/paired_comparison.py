"""Paired per-image comparison of two detectors scored on the same images (issue 12, item 5's ablation).

Both detectors are scored on the same real images, so the comparison is paired: per image, whether each
top-1 grasp is correct. :func:`paired_comparison` gives both accuracies with their Wilson 95% intervals, the
difference in points, the discordant counts (``only_a``: images ``a`` gets right and ``b`` wrong; ``only_b``
the reverse), the exact McNemar p-value (two-sided binomial test of the discordant images at 1/2) and a
95% percentile bootstrap interval of the difference (images resampled with replacement, seeded).

Resolution on 49 images: a single accuracy near 50% has a Wilson 95% interval about +-13 points wide;
paired, McNemar rejects at 5% only with at least 6 discordant images all in one direction (12 points,
:func:`smallest_resolvable_points`), and with discordance both ways it needs more (12 against 3: 18
points). Differences under about 10 points cannot be resolved on 49 images; on a half (23-26 images) not
under about 25 (6 of 23 images is 26 points).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.stats import binomtest

from graspsr_lib.grasp.real_halves import wilson_interval

BOOTSTRAP_SAMPLES = 2000


def _as_outcomes(values: np.ndarray, name: str) -> np.ndarray:
    array = np.asarray(values)
    if array.ndim != 1 or array.dtype != bool:
        raise ValueError(f"paired_comparison: {name} of shape {array.shape} and dtype {array.dtype}; expected a "
                         "1-D bool array (per image: top-1 grasp correct)")
    return array


def mcnemar_exact_p(only_a: int, only_b: int) -> float:
    """Two-sided exact McNemar p-value of ``only_a`` against ``only_b`` discordant images (1 when none)."""
    n = only_a + only_b
    return 1.0 if n == 0 else float(binomtest(only_a, n, 0.5, alternative="two-sided").pvalue)


def paired_comparison(a: np.ndarray, b: np.ndarray, *, seed: int = 0,
                      samples: int = BOOTSTRAP_SAMPLES) -> dict[str, float | int]:
    """``a`` against ``b``: bool ``(N,)`` per-image correctness of two detectors on the same N images.

    Returns ``n``, ``accuracy_a`` / ``accuracy_b`` (%), their ``wilson_*`` bounds (%), ``difference_points``
    (a - b), ``bootstrap_low`` / ``bootstrap_high`` (95%, points), ``only_a``, ``only_b``, ``mcnemar_p``.
    """
    a, b = _as_outcomes(a, "a"), _as_outcomes(b, "b")
    if a.shape != b.shape:
        raise ValueError(f"paired_comparison: a has {a.shape[0]} images and b {b.shape[0]}; expected the same images")
    n = int(a.size)
    if n == 0:
        raise ValueError("paired_comparison: no image to compare on")
    only_a, only_b = int(np.sum(a & ~b)), int(np.sum(~a & b))
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, n, size=(samples, n))
    boot = 100.0 * (a[picks].mean(axis=1) - b[picks].mean(axis=1))
    out: dict[str, float | int] = {"n": n}
    for name, values in (("a", a), ("b", b)):
        low, high = wilson_interval(int(values.sum()), n)
        out[f"accuracy_{name}"] = 100.0 * float(values.mean())
        out[f"wilson_low_{name}"], out[f"wilson_high_{name}"] = 100.0 * low, 100.0 * high
    out.update({"difference_points": 100.0 * float(a.mean() - b.mean()),
                "bootstrap_low": float(np.percentile(boot, 2.5)), "bootstrap_high": float(np.percentile(boot, 97.5)),
                "only_a": only_a, "only_b": only_b, "mcnemar_p": mcnemar_exact_p(only_a, only_b)})
    return out


def smallest_resolvable_points(n: int, alpha: float = 0.05) -> float:
    """The smallest difference (points) McNemar can reject at ``alpha`` on ``n`` images, in the best case for
    it (every discordant image in one direction): ``100 * k / n`` for the least ``k`` with p < ``alpha``.

    It is a floor, not a power statement: with discordance both ways (the usual case) the needed
    difference is larger (on 49 images about 10 points or more)."""
    if n < 1:
        raise ValueError(f"smallest_resolvable_points: n = {n}; expected >= 1")
    for k in range(1, n + 1):
        if mcnemar_exact_p(k, 0) < alpha:
            return 100.0 * k / n
    return math.inf
