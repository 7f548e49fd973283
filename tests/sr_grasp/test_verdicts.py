"""The front-end rule: helps / not resolved / not testable, and pairing on the same images."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from graspsr_lib.sr_grasp import verdicts as vd


def _outcomes(ids: list[int], correct: list[bool], scorable: list[bool] | None = None) -> pd.DataFrame:
    return pd.DataFrame({"image_id": ids, "scorable": scorable or [True] * len(ids), "correct_25": correct})


def test_verdict_rule() -> None:
    assert vd.verdict(5.0, 0.01, testable=True) == vd.HELPS
    assert vd.verdict(2.0, 0.001, testable=True) == vd.NOT_RESOLVED  # gain must exceed 2 points
    assert vd.verdict(10.0, 0.05, testable=True) == vd.NOT_RESOLVED  # p must be below 0.05
    assert vd.verdict(-10.0, 0.001, testable=True) == vd.NOT_RESOLVED
    assert vd.verdict(float("nan"), float("nan"), testable=True) == vd.NOT_RESOLVED
    assert vd.verdict(30.0, 1e-9, testable=False) == vd.NOT_TESTABLE  # never a verdict without convergence
    assert "2 accuracy points" in vd.RULE and "0.05" in vd.RULE and "not testable" in vd.RULE


def test_paired_uses_the_same_images_in_any_order() -> None:
    ids = list(range(40))
    row_correct = [True] * 30 + [False] * 10
    ref_correct = [True] * 10 + [False] * 30
    row = _outcomes(ids, row_correct)
    ref = _outcomes(ids, ref_correct).sample(frac=1.0, random_state=0)  # shuffled: joined by image id
    pair = vd.paired(row, ref, "correct_25")
    assert (pair.n, pair.only_row, pair.only_reference) == (40, 20, 0)
    assert pair.gain_points == pytest.approx(50.0)
    assert pair.p < 1e-4
    assert vd.verdict(pair.gain_points, pair.p, testable=True) == vd.HELPS


def test_paired_keeps_only_images_scored_by_both() -> None:
    row = _outcomes([1, 2, 3, 4], [True, True, False, True], [True, True, True, False])
    ref = _outcomes([2, 3, 4, 5], [False, False, False, True])  # 1 and 5 unshared, 4 unscorable for the row
    pair = vd.paired(row, ref, "correct_25")
    assert pair.n == 2 and pair.only_row == 1 and pair.only_reference == 0
    assert pair.row_pct == pytest.approx(50.0) and pair.reference_pct == pytest.approx(0.0)


def test_paired_refuses_repeated_images() -> None:
    with pytest.raises(ValueError, match="repeat in the row"):
        vd.paired(_outcomes([1, 1], [True, False]), _outcomes([1], [True]), "correct_25")


def test_no_discordant_images_is_not_resolved() -> None:
    same = _outcomes(list(range(10)), list(np.arange(10) % 2 == 0))
    pair = vd.paired(same, same.copy(), "correct_25")
    assert pair.p == 1.0 and vd.verdict(pair.gain_points, pair.p, testable=True) == vd.NOT_RESOLVED
