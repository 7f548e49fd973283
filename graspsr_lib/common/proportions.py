"""Uncertainty of a proportion (a success rate, an accuracy over images): the Wilson score interval, shared
by the robot trials (Table 2.2) and the grasp-detection scores on the real reference images."""
from __future__ import annotations

import math


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval ``(low, high)`` of the proportion ``successes / n``, as fractions in [0, 1]
    (95% at ``z = 1.96``); ``(nan, nan)`` when ``n == 0``. ``ValueError`` unless ``0 <= successes <= n``."""
    if n < 0 or not 0 <= successes <= max(n, 0):
        raise ValueError(f"wilson_interval: successes = {successes}, n = {n}; expected 0 <= successes <= n")
    if n == 0:
        return math.nan, math.nan
    p = successes / n
    denominator = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denominator
    return max(0.0, centre - half), min(1.0, centre + half)
