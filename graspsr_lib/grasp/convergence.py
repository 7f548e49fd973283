"""Whether a Table 2.1 training converged, by a stated rule, and its learning curve.

The rule (issue 11, item 3), applied to one fold's training:

* **plateau**: the validation accuracy (%, one value per epoch, at the selection threshold) has stopped
  rising: at every epoch of the last quarter of the epochs (``ceil(E / 4)`` epochs, at least one), the mean
  of the last :data:`PLATEAU_WINDOW` epoch-to-epoch gains, ``(v[e] - v[e - 3]) / 3``, is below
  :data:`PLATEAU_GAIN_POINTS` (1 point). This needs ``E >= 4`` epochs (three gains);
* **learned**: the row's test score is at least :data:`MARGIN_POINTS` (20 points) above the trivial
  baseline's on the same test fold (a flat curve at the trivial level is a plateau, but not a model).

A training converged when both hold. A row whose training did not converge cannot test a claim at this
budget (:mod:`graspsr_lib.grasp.claims` says "not testable at this budget", never "contradicted").
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np
import pandas as pd

PLATEAU_WINDOW = 3
"""Epoch-to-epoch gains averaged by the plateau test."""
PLATEAU_GAIN_POINTS = 1.0
"""The mean gain (points of validation accuracy per epoch) below which the curve is on its plateau."""
LAST_FRACTION = 0.25
"""Share of the epochs, at the end, over which the plateau must hold."""
MARGIN_POINTS = 20.0
"""Points above the trivial baseline a converged row must score."""
RULE = (f"converged: over the last {LAST_FRACTION:.0%} of the epochs the {PLATEAU_WINDOW}-epoch mean of the "
        f"validation-accuracy gains stays below {PLATEAU_GAIN_POINTS:g} point, and the row scores at least "
        f"{MARGIN_POINTS:g} points above the trivial baseline on the same test fold")


class Convergence(NamedTuple):
    """The verdict on one training: ``converged``, the ``reason`` (a sentence), ``plateau_gain`` (the largest
    3-epoch mean gain over the last quarter, points per epoch; NaN when not computable) and ``margin``
    (test score minus trivial baseline, points)."""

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
    gains = plateau_gains(v)[-last_quarter(len(v)):]
    worst = float(np.max(gains))
    reasons = []
    if not worst < PLATEAU_GAIN_POINTS:
        epoch = len(v) - len(gains) + int(np.argmax(gains)) + 1
        reasons.append(f"still learning: validation gains {worst:.2f} points per epoch (3-epoch mean) at epoch "
                       f"{epoch} of {len(v)}, expected < {PLATEAU_GAIN_POINTS:g} over the last quarter")
    if not math.isfinite(margin) or not margin >= MARGIN_POINTS:
        reasons.append(f"at the trivial level: {score:.1f}% against the trivial baseline's {trivial:.1f}% "
                       f"({margin:+.1f} points, expected >= +{MARGIN_POINTS:g})")
    if reasons:
        return Convergence(False, "; ".join(reasons), worst, margin)
    return Convergence(True, f"plateau (largest 3-epoch mean gain {worst:.2f} points per epoch over the last "
                             f"{len(gains)} epochs) and {margin:+.1f} points above the trivial baseline", worst, margin)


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
