"""Whether a Table 2.1 training converged, by a stated rule, and its learning curve.

The rule (issue 11, item 3), applied to one fold's training; the validation accuracy (%, one value per epoch,
at the selection threshold) is noisy (80 validation images: one image is 1.25 points), so a rise counts only
when it stands out of that noise:

* **plateau**: neither test below says "still learning":
  - **trend**: over the last half of the epochs (``ceil(E / 2)``, at least :data:`MIN_TREND_EPOCHS`), the
    least-squares slope of the curve is above :data:`PLATEAU_GAIN_POINTS` (1 point per epoch) *and* above
    :data:`TREND_SE` (2) standard errors of the slope (from the fit's residuals);
  - **late gain**: the mean of the last :data:`PLATEAU_WINDOW` epochs exceeds the best epoch before the last
    quarter (``ceil(E / 4)`` epochs) by more than :data:`PLATEAU_GAIN_POINTS` (a jump at the end);
* **learned**: the row's test score is at least :data:`MARGIN_POINTS` (20 points) above the trivial
  baseline's on the same test fold (a flat curve at the trivial level is a plateau, but not a model).

A training converged when both hold. A row whose training did not converge cannot test a claim at this
budget (:mod:`graspsr_lib.grasp.claims` says "not testable at this budget", never "contradicted").
(Until this rule, a 3-epoch mean gain below 1 point at every epoch of the last quarter was required: a single
high epoch among noisy ones made a finished training "still learning".)
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np
import pandas as pd

PLATEAU_WINDOW = 3
"""Last epochs averaged by the late-gain test."""
PLATEAU_GAIN_POINTS = 1.0
"""Points of validation accuracy per epoch (trend) or in all (late gain) above which the curve still rises."""
TREND_SE = 2.0
"""Standard errors of the slope the trend must exceed, besides :data:`PLATEAU_GAIN_POINTS`."""
MIN_TREND_EPOCHS = 4
"""Fewest epochs the trend is fitted over."""
LAST_FRACTION = 0.25
"""Share of the epochs, at the end, compared with the best epoch before them (late gain)."""
MARGIN_POINTS = 20.0
"""Points above the trivial baseline a converged row must score."""
RULE = (f"converged: over the last half of the epochs the validation accuracy's least-squares slope is not "
        f"both above {PLATEAU_GAIN_POINTS:g} point per epoch and above {TREND_SE:g} standard errors, the mean of "
        f"the last {PLATEAU_WINDOW} epochs is at most {PLATEAU_GAIN_POINTS:g} point above the best epoch before the "
        f"last {LAST_FRACTION:.0%}, and the row scores at least {MARGIN_POINTS:g} points above the trivial "
        "baseline on the same test fold")


class Convergence(NamedTuple):
    """The verdict on one training: ``converged``, the ``reason`` (a sentence), ``plateau_gain`` (the trend's
    slope over the last half, points per epoch; NaN when not computable) and ``margin`` (test score minus
    trivial baseline, points)."""

    converged: bool
    reason: str
    plateau_gain: float
    margin: float


def plateau_gains(val_curve: Sequence[float]) -> np.ndarray:
    """``(E,)`` float: at epoch ``e`` (0-based) the mean of the last :data:`PLATEAU_WINDOW` gains,
    ``(v[e] - v[e - 3]) / 3`` points per epoch; NaN for the first three epochs."""
    v = np.asarray(val_curve, dtype=np.float64).reshape(-1)
    out = np.full(len(v), math.nan)
    if len(v) > PLATEAU_WINDOW:
        out[PLATEAU_WINDOW:] = (v[PLATEAU_WINDOW:] - v[:-PLATEAU_WINDOW]) / PLATEAU_WINDOW
    return out


def last_quarter(n_epochs: int) -> int:
    """Epochs in the last quarter of ``n_epochs``: ``ceil(n_epochs * LAST_FRACTION)``, at least one."""
    return max(1, math.ceil(n_epochs * LAST_FRACTION - 1e-9))


def trend(val_curve: Sequence[float]) -> tuple[float, float]:
    """``(slope, standard error)`` of the least-squares line through the last half of ``val_curve`` (``(E,)``,
    %), points per epoch; the standard error from the residuals (0 for a curve on a line)."""
    v = np.asarray(val_curve, dtype=np.float64).reshape(-1)
    n = min(len(v), max(MIN_TREND_EPOCHS, math.ceil(len(v) / 2 - 1e-9)))
    if n < 3:
        raise ValueError(f"val_curve: {len(v)} epochs; the trend needs at least 3")
    y = v[-n:]
    x = np.arange(n, dtype=np.float64) - (n - 1) / 2
    slope = float(x @ (y - y.mean()) / (x @ x))
    residual = y - y.mean() - slope * x
    se = math.sqrt(float(residual @ residual) / (n - 2) / float(x @ x))
    return slope, se


def late_gain(val_curve: Sequence[float]) -> float:
    """Mean of the last :data:`PLATEAU_WINDOW` epochs of ``val_curve`` minus the best epoch before the last
    quarter (:func:`last_quarter`), points."""
    v = np.asarray(val_curve, dtype=np.float64).reshape(-1)
    before = v[: len(v) - last_quarter(len(v))]
    return float(v[-PLATEAU_WINDOW:].mean() - before.max())


def convergence(val_curve: Sequence[float], score: float, trivial: float) -> Convergence:
    """Judge one training by the module's rule.

    ``val_curve``: validation accuracy (%) per epoch, ``(E,)``; ``score`` and ``trivial``: the row's and the
    trivial baseline's test accuracy (%) on the same fold at the same Jaccard threshold.
    """
    v = np.asarray(val_curve, dtype=np.float64).reshape(-1)
    margin = float(score) - float(trivial)
    if len(v) <= PLATEAU_WINDOW:
        return Convergence(False, f"{len(v)} epochs: the plateau test needs at least {PLATEAU_WINDOW + 1}",
                           math.nan, margin)
    if not np.isfinite(v).all():
        return Convergence(False, "validation accuracy missing (NaN) at some epoch", math.nan, margin)
    slope, se = trend(v)
    jump = late_gain(v)
    reasons = []
    if slope > PLATEAU_GAIN_POINTS and slope > TREND_SE * se:
        reasons.append(f"still learning: validation rises {slope:.2f} points per epoch (SE {se:.2f}) over the last "
                       f"{min(len(v), max(MIN_TREND_EPOCHS, math.ceil(len(v) / 2 - 1e-9)))} of {len(v)} epochs, "
                       f"expected <= {PLATEAU_GAIN_POINTS:g} or within {TREND_SE:g} SE")
    if jump > PLATEAU_GAIN_POINTS:
        reasons.append(f"still learning: the last {PLATEAU_WINDOW} of {len(v)} epochs average {jump:+.2f} points over "
                       f"the best epoch before the last quarter, expected <= {PLATEAU_GAIN_POINTS:g}")
    if not math.isfinite(margin) or not margin >= MARGIN_POINTS:
        reasons.append(f"at the trivial level: {score:.1f}% against the trivial baseline's {trivial:.1f}% "
                       f"({margin:+.1f} points, expected >= +{MARGIN_POINTS:g})")
    if reasons:
        return Convergence(False, "; ".join(reasons), slope, margin)
    return Convergence(True, f"plateau (slope {slope:+.2f} points per epoch, SE {se:.2f}, over the last half; last "
                             f"{PLATEAU_WINDOW} epochs {jump:+.2f} points against the best before the last quarter) "
                             f"and {margin:+.1f} points above the trivial baseline", slope, margin)


def learning_curves(histories: Mapping[tuple[str, str, int], pd.DataFrame]) -> pd.DataFrame:
    """The per-epoch history of every training, long format: one line per (row, split, fold, epoch) with the
    history's columns (``epoch``, ``train_loss``, ``val_25`` ... ``val_40``, ``learning_rate``, ...).

    ``histories``: ``{(row label, split, fold): history}`` (e.g. ``TrainedDetector.history`` of the
    cross-validation's models). Empty histories are skipped.
    """
    parts = [history.assign(row=label, split=split, fold=fold)
             for (label, split, fold), history in histories.items() if len(history)]
    if not parts:
        return pd.DataFrame(columns=["row", "split", "fold", "epoch"])
    curves = pd.concat(parts, ignore_index=True)
    first = ["row", "split", "fold", "epoch"]
    return curves[first + [c for c in curves.columns if c not in first]]
