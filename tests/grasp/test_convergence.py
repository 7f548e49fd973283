"""The convergence rule on synthetic curves: no resolved trend or late gain, and 20 points over the trivial baseline."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from graspsr_lib.grasp.convergence import convergence, last_quarter, late_gain, learning_curves, plateau_gains, trend
from graspsr_lib.grasp.figures import learning_curves_figure


def test_plateau_gains_are_three_epoch_mean_gains() -> None:
    curve = [10.0, 20.0, 26.0, 31.0, 34.0, 34.0]
    gains = plateau_gains(curve)
    assert np.isnan(gains[:3]).all()
    np.testing.assert_allclose(gains[3:], [(31 - 10) / 3, (34 - 20) / 3, (34 - 26) / 3])
    assert [last_quarter(n) for n in (1, 4, 5, 8, 20, 21)] == [1, 1, 2, 2, 5, 6]


def test_a_saturating_curve_well_above_the_trivial_baseline_converged() -> None:
    epochs = np.arange(20)
    curve = 85.0 * (1.0 - np.exp(-epochs / 3.0))  # gains fall below 1 point per epoch by epoch 15
    verdict = convergence(curve, score=80.0, trivial=5.0)
    assert verdict.converged, verdict.reason
    assert verdict.plateau_gain < 1.0 and verdict.margin == pytest.approx(75.0)


def test_noise_around_a_plateau_is_a_plateau_and_a_resolved_rise_is_not() -> None:
    """One high epoch among noisy ones (03's transfer Ours(360) at 5dce06b) is not learning; a steady rise is."""
    transfer = [42, 49, 68, 55, 62, 39, 68, 71, 66, 70, 62, 69, 79, 71, 69, 74, 75, 79, 74, 74]
    assert convergence(transfer, score=77.6, trivial=0.0).converged
    rng = np.random.default_rng(0)
    rising = 30.0 + 2.0 * np.arange(20) + rng.normal(0.0, 2.0, 20)  # +2 points per epoch under 2-point noise
    verdict = convergence(rising, score=70.0, trivial=5.0)
    assert not verdict.converged and "rises" in verdict.reason
    slope, se = trend(rising)
    assert slope == pytest.approx(verdict.plateau_gain) and 1.0 < slope and se < slope / 2
    assert trend(np.linspace(10.0, 70.0, 20)) == pytest.approx((60.0 / 19, 0.0), abs=1e-9)
    with pytest.raises(ValueError, match="at least 3"):
        trend([1.0, 2.0])


def test_a_rising_curve_did_not_converge() -> None:
    curve = np.linspace(10.0, 70.0, 20)  # +3.2 points every epoch to the end
    verdict = convergence(curve, score=70.0, trivial=5.0)
    assert not verdict.converged and verdict.plateau_gain == pytest.approx(60.0 / 19)
    assert "still learning" in verdict.reason and "trivial" not in verdict.reason


def test_a_flat_curve_at_the_trivial_level_did_not_converge() -> None:
    """The synthetic flat curve of issue 11: a plateau, but no model (2% against a 1.5% trivial baseline)."""
    curve = np.full(20, 2.0)
    verdict = convergence(curve, score=2.0, trivial=1.5)
    assert not verdict.converged
    assert verdict.plateau_gain == 0.0 and "still learning" not in verdict.reason
    assert "at the trivial level" in verdict.reason and "+0.5 points" in verdict.reason
    # 20 points is the boundary: 19.9 is not enough, 20 is
    assert not convergence(curve, score=21.4, trivial=1.5).converged
    assert convergence(curve, score=21.5, trivial=1.5).converged


def test_a_late_jump_inside_the_last_quarter_fails_and_short_or_missing_curves_are_refused() -> None:
    curve = np.r_[np.full(16, 60.0), [60.0, 61.0, 64.0, 68.0]]  # flat, then +8 points in the last 3 epochs
    verdict = convergence(curve, score=70.0, trivial=5.0)
    assert not verdict.converged and "last 3 of 20 epochs average +4.33 points" in verdict.reason
    assert late_gain(curve) == pytest.approx(64.0 + 1.0 / 3 - 60.0)
    short = convergence([50.0, 60.0, 61.0], score=70.0, trivial=5.0)
    assert not short.converged and "needs at least 4" in short.reason and math.isnan(short.plateau_gain)
    missing = convergence([50.0, math.nan, 61.0, 61.0, 61.0], score=70.0, trivial=5.0)
    assert not missing.converged and "NaN" in missing.reason


def test_learning_curves_long_format_and_figure() -> None:
    history = pd.DataFrame({"epoch": [1, 2, 3], "train_loss": [3.0, 2.0, 1.5], "val_25": [10.0, 30.0, 40.0]})
    curves = learning_curves({("Darknet-19 360 offset RGB", "object", 0): history,
                              ("Darknet-19 360 offset RGB", "object", 1): history.assign(val_25=[20.0, 35.0, 45.0]),
                              ("AlexNet 360 offset RGB", "image", 0): history,
                              ("ResNet-50 360 offset RGB", "object", 0): history.iloc[:0]})
    assert list(curves.columns[:4]) == ["row", "split", "fold", "epoch"] and len(curves) == 9
    assert set(curves["row"]) == {"Darknet-19 360 offset RGB", "AlexNet 360 offset RGB"}
    fig = learning_curves_figure(curves, split="object")
    [ax] = fig.axes
    # one thin line per fold and one mean line per row
    assert len(ax.lines) == 3
    np.testing.assert_allclose(ax.lines[-1].get_ydata(), [15.0, 32.5, 42.5])
    assert ax.get_legend().get_texts()[0].get_text() == "Darknet-19 360 offset RGB (2 folds)"
    with pytest.raises(ValueError, match=r"no pixel-wise curves \(splits present: \['image', 'object'\]\)"):
        learning_curves_figure(curves, split="pixel")
