"""Claims judged on paired per-image outcomes: McNemar's test, the effect in points, and every verdict."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from graspsr_lib.grasp import claims as cl
from graspsr_lib.grasp import experiments as ex

NO_OFFSET = ex.RowSpec(360, False, "darknet19", "rgb")
RESNET = ex.RowSpec(360, True, "resnet50", "rgb")
ALEXNET = ex.RowSpec(360, True, "alexnet", "rgb")


def test_mcnemar_exact_and_chi_square() -> None:
    # exact two-sided binomial: b = 1, c = 9 -> 2 * P(X <= 1), X ~ Bin(10, 1/2) = 2 * 11 / 1024
    exact = cl.mcnemar(1, 9)
    assert exact.method == "exact binomial" and exact.p == pytest.approx(22 / 1024)
    assert cl.mcnemar(9, 1).p == pytest.approx(exact.p)  # symmetric
    assert cl.mcnemar(5, 5).p == pytest.approx(1.0)
    assert cl.mcnemar(0, 0) == cl.McNemar(1.0, "no discordant pairs")
    # from 25 discordant images on: chi-square with continuity correction, (|30 - 10| - 1)^2 / 40 = 9.025
    large = cl.mcnemar(30, 10)
    assert large.method == "chi-square, continuity corrected"
    assert large.p == pytest.approx(stats.chi2.sf(9.025, 1)) and large.p == pytest.approx(0.002663, rel=1e-3)
    assert cl.mcnemar(13, 12).method == "chi-square, continuity corrected"
    assert cl.mcnemar(12, 12).method == "exact binomial"
    with pytest.raises(ValueError, match=r"b=-1, c=3: expected non-negative integers"):
        cl.mcnemar(-1, 3)


@pytest.mark.parametrize(("effect", "p", "testable", "verdict"), [
    (5.0, 0.01, True, "holds"),
    (-5.0, 0.01, True, "contradicted"),
    (5.0, 0.2, True, "not resolved"),
    (-5.0, 0.2, True, "not resolved"),
    (0.0, 0.01, True, "not resolved"),
    (math.nan, 1.0, True, "not resolved"),
    (-30.0, 1e-9, False, "not testable at this budget"),  # never "contradicted" on an unconverged row
    (30.0, 1e-9, False, "not testable at this budget"),
])
def test_pair_verdicts(effect: float, p: float, testable: bool, verdict: str) -> None:
    assert cl.pair_verdict(effect, p, testable=testable) == verdict


def test_claim_verdict_from_its_pairs() -> None:
    assert cl.claim_verdict(["holds", "holds"]) == "holds"
    assert cl.claim_verdict(["holds", "not resolved"]) == "not resolved"
    assert cl.claim_verdict(["holds", "contradicted"]) == "contradicted"
    assert cl.claim_verdict(["contradicted", "not testable at this budget"]) == "not testable at this budget"
    assert cl.claim_verdict([]) == "not resolved"


def _outcomes(row: ex.RowSpec, correct: dict[int, list[bool]], split: str = "object",
              unscorable: tuple[int, ...] = ()) -> pd.DataFrame:
    """Per-image outcomes of ``row``: fold -> correctness of images ``100 * fold + i``."""
    lines = []
    for fold, values in correct.items():
        for i, ok in enumerate(values):
            image = 100 * fold + i
            scorable = image not in unscorable
            lines.append({"split": split, "fold": fold, "row": row.label(), "image_id": image, "scorable": scorable,
                          **{f"correct_{c}": bool(ok) and scorable for c in ("25", "30", "35", "40")}})
    return pd.DataFrame(lines)


def _per_fold(rows: dict[ex.RowSpec, dict[int, bool]], split: str = "object") -> pd.DataFrame:
    """Per-fold convergence of each row (fold -> converged)."""
    return pd.DataFrame([{"split": split, "fold": fold, "row": row.label(), "converged": ok,
                          "convergence_reason": "ok" if ok else "at the trivial level: 2.0% against 1.5%"}
                         for row, folds in rows.items() for fold, ok in folds.items()])


def _pattern(n_both: int, n_only_first: int, n_only_second: int, n_neither: int) -> tuple[list[bool], list[bool]]:
    first = [True] * n_both + [True] * n_only_first + [False] * n_only_second + [False] * n_neither
    second = [True] * n_both + [False] * n_only_first + [True] * n_only_second + [False] * n_neither
    return first, second


def test_judge_claims_on_paired_outcomes_pooled_over_folds() -> None:
    # offset vs no offset: folds 0 and 1 pooled: 7 + 6 images only the offset row gets, 1 + 0 the other
    a0, b0 = _pattern(20, 7, 1, 12)
    a1, b1 = _pattern(25, 6, 0, 9)
    # 360 vs 224: Ours(224) ran fold 0 only (fold 1 of Ours(360) stays unpaired)
    _, d0 = _pattern(20, 1, 12, 7)
    # backbone pairs: ResNet vs AlexNet only 3 vs 2 discordant (not resolved)
    e0, f0 = _pattern(10, 3, 2, 25)
    outcomes = pd.concat([
        _outcomes(ex.OURS_360, {0: a0, 1: a1}), _outcomes(NO_OFFSET, {0: b0, 1: b1}),
        _outcomes(ex.OURS_224, {0: d0}),
        _outcomes(RESNET, {0: e0}), _outcomes(ALEXNET, {0: f0}),
        _outcomes(ex.OURS_360, {0: [False] * 40}, split="image"), _outcomes(NO_OFFSET, {0: [True] * 40}, split="image"),
    ], ignore_index=True)
    per_fold = _per_fold({ex.OURS_360: {0: True, 1: True}, NO_OFFSET: {0: True, 1: True}, ex.OURS_224: {0: True},
                          RESNET: {0: True}, ALEXNET: {0: True}})
    claims = cl.judge_claims(outcomes, per_fold, split="object", threshold=0.25)
    assert len(claims) == 4
    offset = claims[claims["claim"] == "offset beats no offset"].iloc[0]
    assert offset["paired_images"] == 80 and offset["shared_folds"] == 2
    assert (offset["only_better_correct"], offset["only_worse_correct"]) == (13, 1)
    assert offset["effect_points"] == pytest.approx(100 * 12 / 80)
    assert offset["better_accuracy"] - offset["worse_accuracy"] == pytest.approx(offset["effect_points"])
    assert offset["test"] == "exact binomial" and offset["p_value"] == pytest.approx(stats.binomtest(13, 14).pvalue)
    assert offset["pair_verdict"] == offset["claim_verdict"] == "holds"

    size = claims[claims["claim"] == "360 beats 224"].iloc[0]
    assert size["paired_images"] == 40 and size["shared_folds"] == 1  # fold 1 has no Ours(224) partner
    # a0 against d0 on fold 0
    only_360 = sum(x and not y for x, y in zip(a0, d0))
    only_224 = sum(y and not x for x, y in zip(a0, d0))
    assert (size["only_better_correct"], size["only_worse_correct"]) == (only_360, only_224) == (1, 6)
    assert size["p_value"] == pytest.approx(2 * 8 / 128) and size["pair_verdict"] == "not resolved"

    backbone = claims[claims["claim"] == "Darknet-19 and ResNet-50 beat AlexNet"].set_index("better")
    assert backbone.loc[RESNET.label(), "pair_verdict"] == "not resolved"
    assert backbone.loc[RESNET.label(), "effect_points"] == pytest.approx(100 * 1 / 40)
    assert backbone.loc[ex.OURS_360.label(), "paired_images"] == 40  # fold 0 only
    assert backbone.loc[ex.OURS_360.label(), ["only_better_correct", "only_worse_correct"]].tolist() == [15, 0]
    assert backbone.loc[ex.OURS_360.label(), "pair_verdict"] == "holds"
    assert set(backbone["claim_verdict"]) == {"not resolved"}  # one of its two pairs does not hold

    # the image-wise rows are judged only when asked for: no offset better there, clearly
    image = cl.judge_claims(outcomes, per_fold.assign(split="image"), split="image", threshold=0.25)
    assert image[image["claim"] == "offset beats no offset"].iloc[0]["pair_verdict"] == "contradicted"


def test_a_claim_on_a_row_that_did_not_converge_is_not_testable_never_contradicted() -> None:
    """A flat, unconverged Ours(360) loses clearly to no offset: the claim is not testable at this budget."""
    a0, b0 = _pattern(0, 0, 30, 10)  # Ours(360) never correct where the other is: p ~ 1e-9
    outcomes = pd.concat([_outcomes(ex.OURS_360, {0: a0}), _outcomes(NO_OFFSET, {0: b0})], ignore_index=True)
    per_fold = _per_fold({ex.OURS_360: {0: False}, NO_OFFSET: {0: True}})
    claims = cl.judge_claims(outcomes, per_fold, claims=[ex.CLAIMS[0]])
    line = claims.iloc[0]
    assert line["effect_points"] == pytest.approx(-75.0) and line["p_value"] < 1e-6
    assert line["pair_verdict"] == line["claim_verdict"] == "not testable at this budget"
    assert not line["better_converged"] and line["worse_converged"]
    assert "Darknet-19 360 offset RGB fold 0: at the trivial level" in line["not_converged"]
    # converged, the same outcomes contradict the claim
    converged = cl.judge_claims(outcomes, _per_fold({ex.OURS_360: {0: True}, NO_OFFSET: {0: True}}),
                                claims=[ex.CLAIMS[0]])
    assert converged.iloc[0]["pair_verdict"] == "contradicted"


def test_unscorable_images_and_missing_rows_are_not_paired() -> None:
    a0, b0 = _pattern(5, 4, 0, 1)
    outcomes = pd.concat([_outcomes(ex.OURS_360, {0: a0}, unscorable=(0, 5)),
                          _outcomes(NO_OFFSET, {0: b0}, unscorable=(0, 5))], ignore_index=True)
    per_fold = _per_fold({ex.OURS_360: {0: True}, NO_OFFSET: {0: True}})
    line = cl.judge_claims(outcomes, per_fold, claims=[ex.CLAIMS[0]]).iloc[0]
    assert line["paired_images"] == 8 and line["only_better_correct"] == 3  # image 5 (only Ours correct) unscorable
    nothing = cl.judge_claims(outcomes, per_fold, claims=[ex.CLAIMS[1]]).iloc[0]  # no Ours(224) outcomes at all
    assert nothing["paired_images"] == 0 and math.isnan(nothing["effect_points"])
    assert nothing["pair_verdict"] == "not resolved" and math.isnan(nothing["p_value"])
    assert nothing["test"] == "no paired images" and nothing["better_converged"] is None


def test_image_outcomes_match_the_accuracy() -> None:
    from graspsr_lib.grasp.rectangles import grasp_to_corners
    from graspsr_lib.grasp.training import LoadedImage, accuracy, evaluation_samples

    def image(grasps: list[list[float]]) -> LoadedImage:
        positives = grasp_to_corners(np.array(grasps)) if grasps else np.zeros((0, 4, 2))
        return LoadedImage(0, 0, np.zeros((480, 640, 3), np.uint8), np.ones((480, 640), np.float32), positives,
                           np.zeros((0, 4, 2)))

    test = [image([[320.0, 240.0, 0.3, 50.0, 20.0]]), image([[200.0, 150.0, 1.2, 50.0, 20.0]]), image([]),
            image([[330.0, 250.0, 0.3, 50.0, 20.0]])]
    samples = evaluation_samples(test, 360)
    grasps = np.repeat([[180.0, 180.0, 0.3, 50.0, 20.0]], len(samples), axis=0)
    frame = ex.image_outcomes(grasps, samples, [11, 12, 13, 14])
    assert frame["image_id"].tolist() == [11, 12, 13, 14]
    assert frame["scorable"].tolist() == [s.scorable for s in samples]
    scores, _ = accuracy(grasps, samples)
    for t, column in ex.THRESHOLD_COLUMNS.items():
        scored = frame[frame["scorable"]]
        assert 100.0 * scored[f"correct_{column}"].mean() == pytest.approx(scores[t])
    assert not frame.loc[~frame["scorable"], "correct_25"].any()
    assert frame["correct_25"].tolist()[:2] == [True, False]
