"""The noise rule: each of its outcomes on synthetic per-image tables, and the untestable (not converged) case."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from graspsr_lib.sr import verdicts as vd

IMAGES = [f"im{i}" for i in range(6)]


def per_image(differences: list[float], *, base: float = 30.0, scale: int = 2, better: str = "A",
              worse: str = "B") -> pd.DataFrame:
    """Rows of ``better`` at ``base + d_i`` and ``worse`` at ``base`` over ``len(differences)`` images."""
    names = IMAGES[:len(differences)]
    b = base + np.linspace(-1.0, 1.0, len(differences))  # images differ in difficulty; the pairing removes it
    return pd.DataFrame({"scale": scale, "method": [better] * len(names) + [worse] * len(names),
                         "image": names * 2, "psnr_db": np.concatenate([b + np.asarray(differences), b])})


def test_a_consistent_gain_above_both_thresholds_holds() -> None:
    verdict = vd.paired_verdict("A", "B", per_image([0.20, 0.22, 0.18, 0.21, 0.19]))
    assert verdict.startswith("holds: A - B: mean d = +0.200 dB, SE = 0.007 dB, n = 5")
    assert vd.RULE_SHORT in verdict


def test_the_mirror_is_contradicted() -> None:
    verdict = vd.paired_verdict("A", "B", per_image([-0.20, -0.22, -0.18, -0.21, -0.19]))
    assert verdict.startswith("contradicted: A - B: mean d = -0.200 dB")


def test_a_constant_gain_under_the_minimum_is_not_resolved() -> None:
    diff = vd.paired_difference(pd.Series([30.04, 31.04, 29.04], index=list("xyz")),
                                pd.Series([30.0, 31.0, 29.0], index=list("xyz")))
    assert diff.mean_db == pytest.approx(0.04) and diff.se_db == pytest.approx(0.0, abs=1e-12)
    assert diff.outcome == "not resolved"
    assert vd.paired_verdict("A", "B", per_image([0.04] * 5)).startswith("not resolved: A - B: mean d = +0.040 dB")


def test_a_large_but_noisy_gain_is_not_resolved() -> None:
    differences = [2.5, -1.5, 3.0, -2.0, 0.5]  # mean +0.5 dB, SE about 0.98 dB
    diff = vd.paired_difference(pd.Series(differences, index=IMAGES[:5]), pd.Series(0.0, index=IMAGES[:5]))
    assert diff.mean_db > vd.MIN_GAIN_DB and diff.mean_db < vd.SE_FACTOR * diff.se_db
    assert vd.paired_verdict("A", "B", per_image(differences)).startswith("not resolved: A - B: mean d = +0.500 dB")


def test_the_standard_error_is_the_sample_sd_over_root_n() -> None:
    d = [0.1, 0.3, 0.2, 0.6]
    diff = vd.paired_difference(pd.Series(d, index=IMAGES[:4]), pd.Series(0.0, index=IMAGES[:4]))
    assert diff.se_db == pytest.approx(np.std(d, ddof=1) / 2) and diff.n == 4


def test_only_images_scored_for_both_methods_are_paired() -> None:
    a = pd.Series([31.0, 32.0, 33.0], index=["x", "y", "z"])
    b = pd.Series([30.0, 31.0, 99.0], index=["x", "y", "w"])
    diff = vd.paired_difference(a, b)
    assert (diff.n, diff.mean_db) == (2, 1.0)


def test_one_image_is_never_resolved_and_a_missing_method_is_not_run() -> None:
    assert vd.paired_verdict("A", "B", per_image([5.0])).startswith("not resolved (1 image): A - B: mean d = +5.000 dB")
    assert vd.paired_verdict("A", "C", per_image([0.2, 0.2])) == "not run: A or C missing"


def test_scales_are_judged_apart_and_must_be_named_when_several() -> None:
    table = pd.concat([per_image([0.2, 0.21, 0.19], scale=2), per_image([-0.3, -0.31, -0.29], scale=4)])
    assert vd.paired_verdict("A", "B", table, scale=2).startswith("holds")
    assert vd.paired_verdict("A", "B", table, scale=4).startswith("contradicted")
    with pytest.raises(ValueError, match="pass scale="):
        vd.paired_verdict("A", "B", table)


def test_beats_bicubic_is_judged_per_method_and_scale() -> None:
    table = pd.concat([per_image([0.3, 0.31, 0.29], scale=2, better="EDSR", worse="Bicubic"),
                       per_image([0.04, 0.04, 0.04], scale=4, better="EDSR", worse="Bicubic")])
    verdicts = vd.beats_bicubic_verdicts(table, label=" (Set5)")
    assert list(verdicts) == ["EDSR > Bicubic at x2 (Set5)", "EDSR > Bicubic at x4 (Set5)"]
    assert verdicts["EDSR > Bicubic at x2 (Set5)"].startswith("holds")
    assert verdicts["EDSR > Bicubic at x4 (Set5)"].startswith("not resolved")


@dataclass
class FakeModule:
    convergence: object | None
    fingerprint: str = "f" * 40
    config: object = field(default_factory=lambda: SimpleNamespace(network="edsr_pp", scale=2))


def converged(flag: bool) -> SimpleNamespace:
    return SimpleNamespace(converged=flag, gain_db=0.01 if flag else 0.4, final_db=31.2,
                           rule="gain under 0.05 dB over the last quarter")


def test_a_method_on_a_module_that_did_not_converge_is_not_testable() -> None:
    methods = [SimpleNamespace(name="A", scale=2, modules=[FakeModule(converged(False))]),
               SimpleNamespace(name="B", scale=2, modules=[FakeModule(converged(True)), FakeModule(None)]),
               SimpleNamespace(name="Bicubic", scale=2, modules=[])]
    untestable = vd.untestable_methods(methods)
    assert list(untestable) == [(2, "A")] and "+0.400 dB over the last quarter" in untestable[(2, "A")]
    verdict = vd.paired_verdict("A", "B", per_image([0.2, 0.21, 0.19]), untestable=untestable)
    assert verdict.startswith("not testable at this budget: A: edsr_pp x2 module ffffffffffff had not converged")
    assert "mean d = +0.200 dB" in verdict
    assert vd.paired_verdict("A", "B", per_image([0.2, 0.21, 0.19], scale=4), scale=4,
                             untestable=untestable).startswith("holds")


def test_convergence_columns_of_the_modules_tables() -> None:
    columns = vd.convergence_columns(FakeModule(converged(False)))
    assert {k: columns[k] for k in ("converged", "val_gain_last_quarter_db")} == {"converged": False,
                                                                                  "val_gain_last_quarter_db": 0.4}
    assert columns["selected_iteration"] is pd.NA
    missing = vd.convergence_columns(SimpleNamespace())
    assert missing["converged"] is pd.NA and math.isnan(missing["val_gain_last_quarter_db"])
    assert vd.convergence_columns(SimpleNamespace(selected_iteration=750))["selected_iteration"] == 750


def test_the_rule_is_stored_first_with_the_verdicts() -> None:
    stored = vd.with_rule({"A > B": "holds: ..."})
    assert list(stored) == [vd.NOISE_RULE_KEY, "A > B"] and "0.05 dB" in stored[vd.NOISE_RULE_KEY]
    assert "2 standard errors" in vd.NOISE_RULE
